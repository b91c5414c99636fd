"""The marking tool's logic, driven by stand-in events and context (background mode draws nothing).

The tool runs on the real scene data of the loaded extension; only the window
parts (area, region, region_3d, window manager, events) are stand-ins. Clicks
are placed where the camera view shows the ground-truth image points, by the
camera-view maths that test_camera_view_border_matches_blender checks against
Blender's own view_center_camera.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from devkit.oracles import zoom_from_fac

import scenes
from conftest import view3d_override


class Area:
    type = "VIEW_3D"

    def __init__(self, regions=()):
        self.headers = []
        self.regions = list(regions)

    def header_text_set(self, text):
        self.headers.append(text)

    def tag_redraw(self):
        pass


class WM:
    def __init__(self):
        self.handlers = []

    def modal_handler_add(self, op):
        self.handlers.append(op)
        return True


def make_context(scene, zoom=12.0, offset=(0.03, -0.02), size=(1300, 900)):
    """As when the tool is started from the sidebar: context.region is the UI region,
    the photo is in the area's WINDOW region (at x=0, y=0 in the window here)."""
    import bpy

    window_region = SimpleNamespace(type="WINDOW", width=size[0], height=size[1], x=0, y=0)

    rv3d = SimpleNamespace(view_perspective="PERSP", view_camera_zoom=zoom, view_camera_offset=offset)
    return SimpleNamespace(
        area=Area([window_region]),
        region=SimpleNamespace(type="UI", width=300, height=size[1], x=size[0] - 300, y=0),  # the sidebar

        space_data=SimpleNamespace(type="VIEW_3D", region_3d=rv3d),
        scene=scene,
        window_manager=WM(),
        preferences=bpy.context.preferences,
    )


def ev(type, value="PRESS", xy=(0.0, 0.0), shift=False, ctrl=False, alt=False):
    # window coordinates; the WINDOW region sits at the window's origin in make_context
    return SimpleNamespace(type=type, value=value, mouse_x=xy[0], mouse_y=xy[1],
                           mouse_region_x=xy[0], mouse_region_y=xy[1], shift=shift, ctrl=ctrl, alt=alt)


@pytest.fixture(autouse=True)
def undo_log(request, monkeypatch):
    """The undo steps the tool pushes, recorded by wrapping ``addon.mark_edits.push_undo`` (Blender's own
    undo stack has no window here to push to)."""
    log: list = []
    if "extmod" in request.fixturenames:
        mod = request.getfixturevalue("extmod")("addon.mark_edits")
        real = mod.push_undo

        def record(message):
            log.append(message)
            real(message)

        record.log = log
        monkeypatch.setattr(mod, "push_undo", record)
    return log


class Tool:
    """Runs TRAPEZE_OT_mark's invoke/modal on a stand-in operator."""

    def __init__(self, extmod, ctx, shape_type="EDIT", shape="", line_direction="X"):
        self.mod = extmod("operators.mark")
        self.edits = extmod("addon.mark_edits")
        self.ctx = ctx
        self.reports = []
        self.op = SimpleNamespace(shape_type=shape_type, shape=shape, line_direction=line_direction,
                                  report=lambda kinds, msg: self.reports.append((kinds, msg)))
        self.log = self.edits.push_undo.log  # the undo_log fixture's recorder
        self.undo_before = len(self.log)
        self.last = self.mod.TRAPEZE_OT_mark.invoke(self.op, ctx, ev("MOUSEMOVE"))

    @property
    def session(self):
        return self.op._session

    @property
    def undo_steps(self):
        return self.log[self.undo_before:]

    def map(self):
        return self.edits.region_map(self.ctx, self.session)

    def send(self, *a, **k):
        self.last = self.mod.TRAPEZE_OT_mark.modal(self.op, self.ctx, ev(*a, **k))
        return self.last

    def click_image(self, uv, alt=False):
        xy = tuple(self.map().image_to_region(uv))
        self.send("MOUSEMOVE", "NOTHING", xy)
        return self.send("LEFTMOUSE", "PRESS", xy, alt=alt), self.send("LEFTMOUSE", "RELEASE", xy, alt=alt)


@pytest.fixture
def project(bscene, tmp_path):
    import bpy

    path, project, truth = scenes.write_project(str(tmp_path), images=True)
    bpy.ops.trapeze.import_project(filepath=path)
    return project


def test_invoke_sets_camera_view_and_header(bscene, extmod, project):
    ctx = make_context(bscene)
    tool = Tool(extmod, ctx, "BOX")
    assert tool.last == {"RUNNING_MODAL"} and ctx.window_manager.handlers == [tool.op]
    assert ctx.space_data.region_3d.view_perspective == "CAMERA"
    assert bscene.camera.name == "land"
    assert "click corner 000" in ctx.area.headers[-1]
    assert tool.send("ESC") == {"RUNNING_MODAL"}  # cancels the shape
    assert tool.send("ESC") == {"CANCELLED"}  # leaves; nothing was edited
    assert ctx.area.headers[-1] is None and tool.undo_steps == []


def test_the_overlay_draws_the_running_tool_and_only_it(bscene, extmod, project):
    """The tool owns its session: the overlay draws it from invoke to finish, and a tool that ends
    after another has started (two 3D views) does not take the other's session away."""
    overlay = extmod("addon.overlay")
    first = Tool(extmod, make_context(bscene), "BOX")
    assert overlay.current_session() is first.session
    second = Tool(extmod, make_context(bscene), "BOX")
    assert overlay.current_session() is second.session
    assert first.send("ESC") == {"RUNNING_MODAL"} and first.send("ESC") == {"CANCELLED"}  # the shape, then the tool
    assert overlay.current_session() is second.session
    assert second.send("ESC") == {"RUNNING_MODAL"} and second.send("ESC") == {"CANCELLED"}
    assert overlay.current_session() is None


def test_mark_existing_box_in_photo(bscene, extmod, project):
    """Clear the box's marks in one photo, mark them again with the tool: the same marks come back."""
    import bpy

    want = {lab: tuple(uv) for lab, uv in project.shape("house").marks["land"].items()}
    bpy.ops.trapeze.clear_marks(name="house", photo_id="land")
    ctx = make_context(bscene)
    tool = Tool(extmod, ctx, shape="house")
    order = extmod("core.tool.marking").BOX_CLICK_ORDER
    for lab in order:
        header = ctx.area.headers[-1]
        assert f"click corner {lab}" in header, header
        if lab in want:
            tool.click_image(want[lab])
        else:
            assert "S skip" in header
            tool.send("S")
        if tool.session.state == "IDLE":
            break
    s = bscene.trapeze.shapes["house"]
    got = {m.label: tuple(m.co) for m in s.marks if m.photo == "land"}
    assert set(got) == set(want)
    for lab in want:
        assert np.allclose(got[lab], want[lab], atol=1e-3)  # float32 storage of the region<->image round trip
    assert len(tool.undo_steps) == 1 and "house" in tool.undo_steps[0]
    assert tool.send("RET") == {"FINISHED"}


def test_new_rectangle_clicked_cyclically(bscene, extmod, project):
    X = project.shape("window").marked_points("port")[1]  # X1..X4
    bscene.trapeze.active_photo = 1
    ctx = make_context(bscene, zoom=-5.0, offset=(-0.05, 0.04), size=(900, 1200))
    tool = Tool(extmod, ctx, "RECTANGLE")
    for i, p in enumerate((X[0], X[1], X[3], X[2])):  # round the shape: X1, X2, X4, X3
        assert f"click corner {i + 1} of 4" in ctx.area.headers[-1]
        tool.click_image(p)
    s = bscene.trapeze.shapes[-1]
    assert s.name == "rectangle" and s.kind == "TRAPEZIUM" and s.preset == "RECTANGLE"
    got = [tuple(m.co) for m in sorted(s.marks_in("port"), key=lambda m: m.label)]
    assert np.allclose(got, X, atol=1e-3)
    assert len(tool.undo_steps) == 1


def test_cancel_and_backspace(bscene, extmod, project):
    ctx = make_context(bscene)
    n = len(bscene.trapeze.shapes)
    tool = Tool(extmod, ctx, "TRAPEZIUM")
    tool.click_image((100, 100))
    tool.click_image((300, 110))
    tool.send("BACK_SPACE")
    assert len(tool.session.marking.cyclic) == 1
    tool.send("RIGHTMOUSE")
    assert tool.session.state == "IDLE" and len(bscene.trapeze.shapes) == n and tool.undo_steps == []
    tool.send("N")
    assert tool.session.state == "MARK"
    tool.send("LEFTMOUSE", "PRESS", (-50, -50))  # outside the region: Blender's
    assert tool.last == {"PASS_THROUGH"}
    xy = tuple(tool.map().image_to_region((-40, 10)))  # inside the region, outside the photo
    tool.send("LEFTMOUSE", "PRESS", xy)
    assert "inside the photo" in ctx.area.headers[-1] and tool.session.marking.cyclic == []


def test_navigation_passes_through(bscene, extmod, project):
    tool = Tool(extmod, make_context(bscene), "BOX")
    for t in ("WHEELUPMOUSE", "WHEELDOWNMOUSE", "MIDDLEMOUSE", "NUMPAD_PLUS", "TRACKPADPAN", "NDOF_MOTION"):
        assert tool.send(t) == {"PASS_THROUGH"}, t
    assert tool.session.state == "MARK"


def test_drag_precision_cancel_and_undo(bscene, extmod, project):
    ctx = make_context(bscene)
    tool = Tool(extmod, ctx, "EDIT")
    s = bscene.trapeze.shapes["house"]
    mk = next(m for m in s.marks if m.photo == "land" and m.label == "100")
    start = np.array(mk.co)
    m = tool.map()
    sx, sy = m.scale
    xy = m.image_to_region(start) + 3.0  # within the grab radius
    tool.send("MOUSEMOVE", "NOTHING", tuple(xy))
    assert tool.session.hover is not None
    tool.send("LEFTMOUSE", "PRESS", tuple(xy))
    assert tool.session.state == "DRAG" and "Moving 100" in ctx.area.headers[-1]
    tool.send("MOUSEMOVE", "NOTHING", tuple(xy + (30, -20)))
    assert np.allclose(np.array(mk.co), start + (30 / sx, 20 / sy), atol=1e-3)
    tool.send("MOUSEMOVE", "NOTHING", tuple(xy + (130, -20)), shift=True)  # 100 px with Shift: 10 px worth
    assert np.allclose(np.array(mk.co), start + (40 / sx, 20 / sy), atol=1e-3)
    tool.send("LEFTMOUSE", "RELEASE", tuple(xy + (130, -20)))
    assert tool.session.state == "IDLE" and len(tool.undo_steps) == 1
    moved = np.array(mk.co)
    # a second drag, put back with Esc: no undo step, the mark where it was
    xy2 = m.image_to_region(moved)
    tool.send("LEFTMOUSE", "PRESS", tuple(xy2))
    tool.send("MOUSEMOVE", "NOTHING", tuple(xy2 + (50, 50)))
    tool.send("ESC")
    assert np.allclose(np.array(mk.co), moved) and len(tool.undo_steps) == 1
    assert tool.send("ESC") == {"FINISHED"}
    # the exported project has the moved mark (a double again)
    doc = extmod("addon.scene_io").project_dict_from_scene(bscene)
    u, v = next(x for x in doc["shapes"] if x["id"] == "house")["marks"]["land"]["100"]
    assert (u, v) == pytest.approx(tuple(moved), abs=1e-3)


def test_live_solve_while_dragging(bscene, extmod, project):
    import bpy

    assert bpy.ops.trapeze.solve() == {"FINISHED"}
    bscene.trapeze.live_solve = True
    lens0 = bscene.trapeze.photos["land"].object.data.lens
    tool = Tool(extmod, make_context(bscene), "EDIT")
    mk = next(m for m in bscene.trapeze.shapes["house"].marks if m.photo == "land" and m.label == "111")
    xy = tool.map().image_to_region(np.array(mk.co))
    tool.send("LEFTMOUSE", "PRESS", tuple(xy))
    tool.send("MOUSEMOVE", "NOTHING", tuple(xy + (15, 10)))
    assert tool.session.live_error == ""
    assert bscene.trapeze.photos["land"].object.data.lens != lens0  # the camera followed the mark
    tool.send("LEFTMOUSE", "RELEASE", tuple(xy + (15, 10)))


def test_overlay_items_during_box_marking(bscene, extmod, project):
    import bpy

    bpy.ops.trapeze.clear_marks(name="house", photo_id="land")
    ctx = make_context(bscene)
    tool = Tool(extmod, ctx, shape="house")
    want = project.shape("house").marks["land"]
    for lab in ("000", "100", "010", "001"):
        tool.click_image(want[lab])
    items = extmod("addon.overlay").overlay_items(bscene, tool.session.region, ctx.space_data.region_3d, tool.session)
    assert items["photo"] == "land"
    guide = [ln for ln in items["lines"] if ln[2] == extmod("addon.overlay").COL_GUIDE]
    assert len(guide) == 12 - 3  # three edges are clicked, the other nine are guessed
    assert any("next: 110" in lab[1] for lab in items["labels"])


def _camera_view(bscene, extmod, photo, operator):
    """Camera view of ``photo`` in the file's 3D view after ``view3d.<operator>``: (settings, region size, border)."""
    import bpy

    marking, camera_view, compat = extmod("core.tool.marking"), extmod("addon.camera_view"), extmod("addon.compat")
    ui = view3d_override()
    rv3d = ui["area"].spaces.active.region_3d
    rv3d.view_perspective = "CAMERA"
    bscene.trapeze.active_photo = list(bscene.trapeze.photos.keys()).index(photo)
    cam = bscene.trapeze.photos[photo].object
    cam.data.shift_x = cam.data.shift_y = 0.0
    with bpy.context.temp_override(**ui):
        getattr(bpy.ops.view3d, operator)()
    cs = camera_view.camera_settings(bscene, cam)
    size = (ui["region"].width, ui["region"].height)
    fit = compat.camera_view_fits_render_aspect()
    border = marking.camera_border(cs, size, rv3d.view_camera_zoom, tuple(rv3d.view_camera_offset), fit)
    return cs, size, border, fit


@pytest.mark.parametrize("photo", ["land", "port", "aniso"])
def test_camera_view_border_matches_blender(bscene, extmod, project, photo):
    """Blender's view_center_camera zooms so the frame fills the region less 4 px: check our border maths."""
    marking = extmod("core.tool.marking")
    cs, size, (x0, y0, x1, y1), fit = _camera_view(bscene, extmod, photo, "view_center_camera")
    b1 = marking.camera_border(cs, size, zoom_from_fac(1.0), (0, 0), fit)
    w1, h1 = b1[2] - b1[0], b1[3] - b1[1]
    fac = min(size[0] / (w1 + 4), size[1] / (h1 + 4))
    assert (x1 - x0, y1 - y0) == pytest.approx((w1 * fac, h1 * fac), rel=1e-4)
    assert ((x0 + x1) / 2, (y0 + y1) / 2) == pytest.approx((size[0] / 2, size[1] / 2), abs=1e-3)
    assert min(size[0] - (x1 - x0), size[1] - (y1 - y0)) == pytest.approx(4 * fac, rel=1e-3)


@pytest.mark.parametrize("photo", ["land", "port", "aniso"])
def test_camera_view_one_to_one_matches_blender(bscene, extmod, project, photo):
    """view3d.zoom_camera_1_to_1 zooms so that one render pixel is one region pixel (width-wise):
    the border we compute at Blender's resulting zoom is the render's width, and the other
    Blender rule (4.2 to 5.2 against 5.3) gives another width."""
    marking = extmod("core.tool.marking")
    cs, size, (x0, y0, x1, y1), fit = _camera_view(bscene, extmod, photo, "zoom_camera_1_to_1")
    # Blender clamps the zoom to RV3D_CAMZOOM_MIN..MAX; the photos here stay inside.
    assert x1 - x0 == pytest.approx(cs.resolution_x, rel=1e-5)
    ui = view3d_override()
    rv3d = ui["area"].spaces.active.region_3d
    other = marking.camera_border(cs, size, rv3d.view_camera_zoom, tuple(rv3d.view_camera_offset), not fit)
    # The rules differ where the render frame fitted in the region is narrower than the region
    # (all three photos in the default file's landscape 3D view): the test tells them apart.
    narrower = size[1] / marking.render_aspect(cs) < 0.95 * size[0]
    assert narrower == (abs((other[2] - other[0]) / cs.resolution_x - 1.0) > 0.05)


def test_messages_stay_until_the_next_action(bscene, extmod, project):
    """A message ("cancelled 'box'", "marked ...") is not wiped by the key's own
    release, a mouse move, a modifier or an unbound key; the next action replaces it."""
    ctx = make_context(bscene)
    tool = Tool(extmod, ctx, "BOX")
    marks = project.shape("house").marks["land"]
    tool.click_image(marks["000"])
    tool.click_image(marks["100"])
    tool.send("ESC", "PRESS")
    assert tool.session.state == "IDLE"
    name = tool.session.message.split("'")[1]
    for event in [("ESC", "RELEASE"), ("MOUSEMOVE", "NOTHING", (400.0, 300.0)), ("LEFT_SHIFT", "PRESS"),
                  ("LEFT_SHIFT", "RELEASE"), ("S", "PRESS"), ("S", "RELEASE"), ("BACK_SPACE", "PRESS"), ("A", "PRESS"),
                  ("LEFTMOUSE", "RELEASE", (400.0, 300.0))]:
        assert tool.send(*event) == {"RUNNING_MODAL"}
        assert ctx.area.headers[-1].startswith(f"cancelled '{name}' | "), (event, ctx.area.headers[-1])
    tool.send("N")  # the next action: a new box, and its prompt alone
    assert tool.session.state == "MARK" and "cancelled" not in ctx.area.headers[-1]
    assert "click corner 000" in ctx.area.headers[-1]

    # The message after committing a shape survives the last click's release.
    bscene.trapeze.shapes.remove(bscene.trapeze.shapes.find("house"))
    tool.send("ESC")
    tool.send("N")
    for lab in extmod("core.tool.marking").BOX_CLICK_ORDER:
        if tool.session.state != "MARK":
            break
        if lab in marks:
            tool.click_image(marks[lab])  # press and release
        else:
            tool.send("S")
            tool.send("S", "RELEASE")
    assert tool.session.state == "IDLE"
    tool.send("MOUSEMOVE", "NOTHING", (10.0, 10.0))
    assert ctx.area.headers[-1].startswith("marked 'box"), ctx.area.headers[-1]
    # "put back" after Esc during a drag stays too; a click replaces it.
    mk = next(m for m in bscene.trapeze.shapes[-1].marks if m.label == "100")
    xy = tuple(tool.map().image_to_region((mk.co[0], mk.co[1])))
    tool.send("LEFTMOUSE", "PRESS", xy)
    assert tool.session.state == "DRAG" and not tool.session.message
    tool.send("MOUSEMOVE", "NOTHING", (xy[0] + 20, xy[1]))
    tool.send("ESC")
    tool.send("ESC", "RELEASE")
    tool.send("LEFTMOUSE", "RELEASE", (xy[0] + 20, xy[1]))
    assert ctx.area.headers[-1].startswith("put back | ")
    tool.send("LEFTMOUSE", "PRESS", (5.0, 5.0))  # a click on nothing: an action all the same
    assert not ctx.area.headers[-1].startswith("put back")


# ----------------------------------------------------------------------------- snapping


@pytest.fixture
def rendered(bscene, tmp_path):
    """The box project with photo 'land' showing the box (numpy-rendered, exact anti-aliasing) instead of grey."""
    import bpy
    from PIL import Image

    from bench.snapping import BoxView

    path, project, truth = scenes.write_project(str(tmp_path), images=True)
    view = BoxView(truth.K["land"], truth.R["land"], truth.t["land"], (2.0, 1.5, 1.0), size=(1024, 768))
    # the render's corners are the project's (exact) marks: one truth for both
    for lab, uv in view.corners.items():
        assert np.allclose(project.shape("house").marks["land"][lab], uv, atol=1e-6)
    Image.fromarray(np.clip(view.image * 255 + 0.5, 0, 255).astype(np.uint8)).save(tmp_path / "images" / "land.png")
    bpy.ops.trapeze.import_project(filepath=path)
    return view


def core_parse(doc):
    from trapeze import core

    return core.parse_project(doc)


def _marks_at_each_undo_step(monkeypatch, extmod, scene, shape):
    """[(message, {label: (u, v)} of `shape` in 'land' when the step was pushed)]: what each undo restores."""
    mod = extmod("addon.mark_edits")
    steps = []
    recorder = mod.push_undo

    def record(message):
        s = scene.trapeze.shapes[shape]
        steps.append((message, {m.label: np.array(m.co) for m in s.marks if m.photo == "land"}))
        recorder(message)

    record.log = recorder.log  # Tool reads the undo_log fixture's recorder through it
    monkeypatch.setattr(mod, "push_undo", record)
    return steps


def _remark_house(bscene, extmod, clicks, alt=False):
    """Mark the box again in 'land' by clicking `clicks` ({label: uv}), skipping the corners it lacks."""
    import bpy

    bpy.ops.trapeze.clear_marks(name="house", photo_id="land")
    tool = Tool(extmod, make_context(bscene), shape="house")
    for lab in extmod("core.tool.marking").BOX_CLICK_ORDER:
        if tool.session.state != "MARK":
            break
        if lab in clicks:
            tool.click_image(clicks[lab], alt=alt)
        else:
            tool.send("S")
    return tool


def test_clicks_snap_to_the_photo_corners_and_undo_puts_back_the_clicks(bscene, extmod, rendered, monkeypatch):
    rng = np.random.default_rng(0)
    clicks = {lab: uv + rng.uniform(-1.5, 1.5, 2) for lab, uv in rendered.corners.items()}
    steps = _marks_at_each_undo_step(monkeypatch, extmod, bscene, "house")
    _remark_house(bscene, extmod, clicks)
    assert [m.split(":")[1].split()[0] for m, _ in steps] == ["mark", "snap"]
    (_, clicked), (_, snapped) = steps
    for lab, uv in rendered.corners.items():
        assert np.allclose(clicked[lab], clicks[lab], atol=1e-3)  # the step before the snap: the clicks
        assert np.hypot(*(snapped[lab] - uv)) < 0.3  # the snap: the corners
    # the snaps' covariances go to the project file, as `trapeze snap` writes them
    doc = extmod("addon.scene_io").project_dict_from_scene(bscene)
    house = next(x for x in doc["shapes"] if x["id"] == "house")
    assert set(house["mark_cov_px2"]["land"]) == set(rendered.corners)
    assert core_parse(doc).shape("house").extra["mark_cov_px2"] == house["mark_cov_px2"]


def test_alt_or_the_sidebar_toggle_places_marks_without_snapping(bscene, extmod, rendered, monkeypatch):
    rng = np.random.default_rng(1)
    clicks = {lab: uv + rng.uniform(-1.5, 1.5, 2) for lab, uv in rendered.corners.items()}
    for alt, toggle in ((True, True), (False, False)):
        bscene.trapeze.snap_marks = toggle
        steps = _marks_at_each_undo_step(monkeypatch, extmod, bscene, "house")
        _remark_house(bscene, extmod, clicks, alt=alt)
        assert len(steps) == 1
        for lab in clicks:
            assert np.allclose(steps[0][1][lab], clicks[lab], atol=1e-3)


def test_the_magnifier_shows_where_a_dragged_mark_snaps_before_it_is_dropped(bscene, extmod, rendered, monkeypatch):
    ctx = make_context(bscene)
    tool = Tool(extmod, ctx, "EDIT")
    steps = _marks_at_each_undo_step(monkeypatch, extmod, bscene, "house")
    mk = next(m for m in bscene.trapeze.shapes["house"].marks if m.photo == "land" and m.label == "111")
    truth = rendered.corners["111"]
    m = tool.map()
    xy = m.image_to_region(truth)
    tool.send("LEFTMOUSE", "PRESS", tuple(xy))
    offset = np.array([2.0 * m.scale[0], -1.0 * m.scale[1]])  # 2 px right, 1 px down in the image
    tool.send("MOUSEMOVE", "NOTHING", tuple(xy + offset))
    dropped = np.array(mk.co)
    assert np.hypot(*(dropped - truth - (2.0, 1.0))) < 1e-3
    items = extmod("addon.overlay").overlay_items(bscene, tool.session.region, ctx.space_data.region_3d, tool.session)
    uv, _, snap = items["magnifier"]
    assert np.allclose(uv, dropped, atol=1e-3) and np.hypot(*(np.array(snap) - truth)) < 0.3
    tool.send("LEFTMOUSE", "RELEASE", tuple(xy + offset))
    assert np.hypot(*(np.array(mk.co) - truth)) < 0.3
    assert [msg.split(":")[1].split()[0] for msg, _ in steps] == ["move", "snap"]
    assert np.allclose(steps[0][1]["111"], dropped, atol=1e-3)  # undo puts the mark back where it was dropped
    # Alt held when dropping: no snap, one undo step
    xy2 = m.image_to_region(np.array(mk.co))
    tool.send("LEFTMOUSE", "PRESS", tuple(xy2))
    tool.send("MOUSEMOVE", "NOTHING", tuple(xy2 + offset), alt=True)
    items = extmod("addon.overlay").overlay_items(bscene, tool.session.region, ctx.space_data.region_3d, tool.session)
    assert items["magnifier"][2] is None
    tool.send("LEFTMOUSE", "RELEASE", tuple(xy2 + offset), alt=True)
    assert len(steps) == 3 and np.allclose(np.array(mk.co), steps[2][1]["111"])
    # a mark moved without a snap has no snap covariance any more
    doc = extmod("addon.scene_io").project_dict_from_scene(bscene)
    house = next(x for x in doc["shapes"] if x["id"] == "house")
    assert "111" not in house.get("mark_cov_px2", {}).get("land", {})


def test_a_marked_box_snaps_along_its_edges_as_trapeze_snap_does(bscene, extmod):
    """The shipped example's Cycles render (textured faces, a checkered ground): a box marked by clicks 1.5 px off
    ends where `trapeze snap` puts the same clicks (its corners snapped along the box's edges, once all are
    clicked), each moved corner within the issue's 0.3 px of its true projection, the others where clicked."""
    import json
    import os

    import bpy

    from bench.snapping import project_points, read_image

    core = extmod("core")
    marking = extmod("core.tool.marking")
    snap_project = extmod("core.image.snap_project").snap_project
    base = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))),
                        "examples", "synthetic")
    bpy.ops.trapeze.import_project(filepath=os.path.join(base, "project.json"))
    tz = bscene.trapeze
    tz.active_photo = list(tz.photos.keys()).index("front")
    with open(os.path.join(base, "truth.json"), encoding="utf-8") as f:
        truth = json.load(f)
    K, R, t = (np.array(truth["photos"]["front"][k], float) for k in ("K", "R", "t"))
    project = core.load_project(os.path.join(base, "project.json"))
    rng = np.random.default_rng(4)
    true_uv, clicks = {}, {}
    for shape in project.shapes:
        # The example's marks, and a guess at a hidden corner the tool cannot skip (one of the first four).
        for lab in marking.BOX_CLICK_ORDER:
            if lab in shape.marks["front"] or marking.BOX_CLICK_ORDER.index(lab) < marking.BOX_REQUIRED:
                X = np.array(truth["shapes"][shape.id]["corners"][lab], float)
                true_uv[shape.id, lab] = project_points(K, R, t, X[None])[0]
                clicks[shape.id, lab] = true_uv[shape.id, lab] + rng.uniform(-1.5, 1.5, 2)
        shape.marks["front"] = {lab: uv for (sid, lab), uv in clicks.items() if sid == shape.id}
    expected, _ = snap_project(project, {"front": read_image(os.path.join(base, "images", "front.png"))})
    moved = 0
    for shape in project.shapes:
        bpy.ops.trapeze.clear_marks(name=shape.id, photo_id="front")
        tool = Tool(extmod, make_context(bscene), shape=shape.id)
        while tool.session.state == "MARK":
            lab = tool.session.marking.next_corner()
            if (shape.id, lab) in clicks:
                tool.click_image(clicks[shape.id, lab])
            else:
                tool.send("S")
        marks = {m.label: np.array(m.co) for m in tz.shapes[shape.id].marks if m.photo == "front"}
        assert set(marks) == set(shape.marks["front"])
        for lab, uv in marks.items():
            assert np.allclose(uv, expected.shape(shape.id).marks["front"][lab], atol=1e-3), (shape.id, lab)
            if np.hypot(*(uv - clicks[shape.id, lab])) > 1e-3:  # m.co is float32
                moved += 1
                assert np.hypot(*(uv - true_uv[shape.id, lab])) < 0.3, (shape.id, lab)
    assert moved >= 3  # the render shows some of its corners clearly (bench section 8: about 4 in 10)


def test_photos_without_pixels_are_not_snapped(bscene, extmod, project):
    """The grey placeholder photos of the other tests: a click stays where it was (no corner there)."""
    snapping = extmod("addon.snapping")
    photo = bscene.trapeze.photos["land"]
    pixels = snapping.photo_pixels(photo)
    assert pixels is not None and pixels.pixels.shape == (768, 1024, 3)
    assert np.allclose(pixels.pixels[0, 0], np.array([120, 130, 140]) / 255, atol=1e-6)  # the PNG's grey, as stored
    assert snapping.snapped(bscene, photo, (500.0, 400.0)) is None
    photo.object.data.background_images[0].image = None
    assert snapping.photo_pixels(photo) is None


def _house_edge(rendered, frac=(0.25, 0.75), off=(1.5, 1.5)):
    """Points at fractions `frac` along an edge of the house both of whose faces' corners are seen, pushed `off` px
    off it (along its normal); and the edge's end points and unit normal."""
    from bench.snapping import BOX_FACES

    face = next(f for f in BOX_FACES.values() if all(lab in rendered.corners for lab in f))
    a, b = rendered.corners[face[0]], rendered.corners[face[1]]
    d = (b - a) / np.linalg.norm(b - a)
    n = np.array([-d[1], d[0]])
    return [a + f * (b - a) + o * n for f, o in zip(frac, off)], (a, b, n)


def test_a_segment_and_an_added_point_snap_across_onto_the_edge(bscene, extmod, rendered, monkeypatch):
    """Lines: a segment drawn 1.5 px off an edge of the photo lands on it (its ends moved along the edge's normal
    only), as an undo step after the segment's own; a point added with Ctrl+click lands on it too, and the
    covariances follow the points' labels; Alt draws without snapping."""
    from test_lines_addon import draw_segment, line_marks

    (p, q), (a, b, n) = _house_edge(rendered)
    tool = Tool(extmod, make_context(bscene), "LINES", line_direction="FREE")
    draw_segment(tool, p, q)
    name = tool.session.lines_set
    assert [m.split(":")[1].split()[:2] for m in tool.undo_steps] == [["line", "1"], ["snap", "line"]]
    got = line_marks(bscene, name, "land")
    for lab, placed in (("1.1", p), ("1.2", q)):
        assert abs((np.array(got[lab]) - a) @ n) < 0.1  # on the edge
        assert abs((np.array(got[lab]) - placed) @ (b - a) / np.linalg.norm(b - a)) < 0.05  # moved across only
    # Ctrl+click between them, 1 px off: the new 1.2 is on the edge, the old 1.2 is 1.3 with its covariance
    covs_before = json_extra(bscene, name)["mark_cov_px2"]["land"]
    mid = a + 0.5 * (b - a) - 1.0 * n
    tool.send("LEFTMOUSE", "PRESS", tuple(tool.map().image_to_region(mid)), ctrl=True)
    got = line_marks(bscene, name, "land")
    assert abs((np.array(got["1.2"]) - a) @ n) < 0.1
    covs = json_extra(bscene, name)["mark_cov_px2"]["land"]
    assert sorted(covs) == ["1.1", "1.2", "1.3"] and covs["1.3"] == covs_before["1.2"]
    # the file takes them, and the solver's reader with it
    doc = extmod("addon.scene_io").project_dict_from_scene(bscene)
    core_parse(doc)
    # Alt: the segment stays where it was drawn, one undo step
    n_steps = len(tool.undo_steps)
    (p2, q2), _ = _house_edge(rendered, frac=(0.38, 0.62), off=(-1.5, -1.5))  # away from the marked points
    m = tool.map()
    xa, xb = tuple(m.image_to_region(p2)), tuple(m.image_to_region(q2))
    tool.send("N")
    tool.send("LEFTMOUSE", "PRESS", xa, alt=True)
    tool.send("MOUSEMOVE", "NOTHING", xb, alt=True)
    tool.send("LEFTMOUSE", "RELEASE", xb, alt=True)
    assert len(tool.undo_steps) == n_steps + 1
    got = line_marks(bscene, tool.session.lines_set, "land")
    assert np.allclose(got["1.1"], p2, atol=1e-3) and np.allclose(got["1.2"], q2, atol=1e-3)


def test_a_dragged_line_point_snaps_across_onto_the_edge(bscene, extmod, rendered, monkeypatch):
    from test_lines_addon import draw_segment, line_marks

    (p, q), (a, b, n) = _house_edge(rendered, off=(0.0, 0.0))
    tool = Tool(extmod, make_context(bscene), "LINES", line_direction="FREE")
    draw_segment(tool, p, q)
    name = tool.session.lines_set
    m = tool.map()
    start = np.array(line_marks(bscene, name, "land")["1.2"])
    xy = m.image_to_region(start)
    tool.send("LEFTMOUSE", "PRESS", tuple(xy))
    assert tool.session.state == "DRAG"
    target = start + 2.0 * n + 3.0 * (b - a) / np.linalg.norm(b - a)
    tool.send("MOUSEMOVE", "NOTHING", tuple(m.image_to_region(target)))
    tool.send("LEFTMOUSE", "RELEASE", tuple(m.image_to_region(target)))
    got = np.array(line_marks(bscene, name, "land")["1.2"])
    assert abs((got - a) @ n) < 0.1  # on the edge
    assert abs((got - target) @ (b - a) / np.linalg.norm(b - a)) < 0.05
    assert "to the edge" in tool.undo_steps[-1]


def json_extra(scene, name):
    import json

    raw = scene.trapeze.shapes[name].extra
    return json.loads(raw) if raw else {}


# ----------------------------------------------------------------------------- a script changes the scene under the tool


def _press_on(tool, shape, label, photo="land"):
    """Start dragging mark ``label`` of ``shape`` (in the tool's photo); returns where the mouse is."""
    mk = next(m for m in tool.ctx.scene.trapeze.shapes[shape].marks if m.photo == photo and m.label == label)
    xy = tuple(tool.map().image_to_region(tuple(mk.co)))
    tool.send("LEFTMOUSE", "PRESS", xy)
    assert tool.session.state == "DRAG"
    return xy


@pytest.mark.parametrize("how", ["deleted", "unlinked", "a mesh"])
def test_the_tool_stops_saying_why_when_its_photo_loses_its_camera(bscene, extmod, project, how):
    """The photo's camera deleted (or unlinked, or the photo pointed at a mesh) while the tool runs, then a mouse
    move or a drag: the tool ends with a warning naming the photo and the fix, the dragged mark put back."""
    import bpy

    ctx = make_context(bscene)
    tool = Tool(extmod, ctx, "EDIT")
    mk = next(m for m in bscene.trapeze.shapes["house"].marks if m.photo == "land" and m.label == "100")
    before = tuple(mk.co)
    xy = _press_on(tool, "house", "100")
    tool.send("MOUSEMOVE", "NOTHING", (xy[0] + 25, xy[1]))
    assert tuple(mk.co) != before
    p = bscene.trapeze.photos["land"]
    if how == "deleted":
        bpy.data.objects.remove(p.object)
    elif how == "unlinked":
        bscene.collection.objects.unlink(p.object)
    else:
        p.object = bpy.data.objects.new("not a camera", bpy.data.meshes.new("m"))
    assert tool.send("MOUSEMOVE", "NOTHING", (xy[0] + 40, xy[1])) == {"CANCELLED"}
    assert tuple(mk.co) == before  # the drag was put back, not left half-way
    (kinds, msg), = tool.reports
    assert kinds == {"WARNING"} and "photo 'land'" in msg and "Restore Photo Camera" in msg, msg
    assert ("not a camera" in msg) == (how == "a mesh")
    assert ctx.area.headers[-1] is None and extmod("addon.overlay").current_session() is None
    # started again on that photo: refused in one line, nothing runs
    again = Tool(extmod, ctx, "BOX")
    assert again.last == {"CANCELLED"} and again.reports[0][0] == {"ERROR"} and "photo 'land'" in again.reports[0][1]


def test_a_shape_removed_during_a_drag_ends_the_drag_not_the_tool(bscene, extmod, project):
    import bpy

    ctx = make_context(bscene)
    tool = Tool(extmod, ctx, "EDIT")
    xy = _press_on(tool, "window", "X2")
    bpy.ops.trapeze.remove_shape(name="window")  # a script (or the sidebar's button, with the tool on)
    for event in (("MOUSEMOVE", "NOTHING", (xy[0] + 10, xy[1])), ("LEFTMOUSE", "RELEASE", (xy[0] + 10, xy[1]))):
        assert tool.send(*event) == {"RUNNING_MODAL"}
    assert tool.session.state == "IDLE" and tool.session.drag is None
    assert "the dragged mark's shape was removed" in ctx.area.headers[-1]
    # the same with the marks cleared (the index now points at another mark, or at none)
    xy = _press_on(tool, "house", "111")
    bpy.ops.trapeze.clear_marks(name="house", photo_id="land")
    assert tool.send("LEFTMOUSE", "RELEASE", xy) == {"RUNNING_MODAL"} and tool.session.state == "IDLE"
    assert all(m.photo != "land" for m in bscene.trapeze.shapes["house"].marks)
    assert tool.send("ESC") in ({"FINISHED"}, {"CANCELLED"})


def test_a_shape_removed_while_it_is_marked_cancels_its_marking(bscene, extmod, project):
    import bpy

    bpy.ops.trapeze.clear_marks(name="house", photo_id="land")
    ctx = make_context(bscene)
    tool = Tool(extmod, ctx, shape="house")
    want = project.shape("house").marks["land"]
    tool.click_image(want["000"])
    bpy.ops.trapeze.remove_shape(name="house")
    for lab in ("100", "010", "001", "110", "101", "011"):
        if lab in want:
            tool.click_image(want[lab])
    assert "house" not in bscene.trapeze.shapes and tool.session.state == "IDLE"
    assert tool.undo_steps == []


def test_a_cancelled_drag_leaves_the_result_current(bscene, extmod, project):
    """Dragging a mark marks the result stale as it moves; putting it back (Esc) puts the flag back too."""
    import bpy

    tz = bscene.trapeze
    assert bpy.ops.trapeze.solve() == {"FINISHED"} and not tz.result_stale
    tool = Tool(extmod, make_context(bscene), "EDIT")
    uv = tuple(tz.shapes["house"].marks[0].co)
    xy = _press_on(tool, "house", tz.shapes["house"].marks[0].label, tz.shapes["house"].marks[0].photo)
    tool.send("MOUSEMOVE", "NOTHING", (xy[0] + 20, xy[1] + 5))
    assert tz.result_stale
    tool.send("ESC")
    assert not tz.result_stale and tuple(tz.shapes["house"].marks[0].co) == uv
    assert extmod("addon.result_io").result_is_current(bscene)


def test_a_mark_whose_label_is_not_a_lines_point_drags_without_a_traceback(bscene, extmod, project):
    """A box switched to Lines by a script: its marks are drawn, dragged and dropped (not snapped: no line)."""
    tz = bscene.trapeze
    tz.shapes["house"].kind = "LINES"
    tool = Tool(extmod, make_context(bscene), "LINES")
    xy = _press_on(tool, "house", "100")
    tool.send("MOUSEMOVE", "NOTHING", (xy[0] + 8, xy[1]))
    tool.send("LEFTMOUSE", "RELEASE", (xy[0] + 8, xy[1]))
    assert tool.session.state == "IDLE"
    tool.send("LEFTMOUSE", "PRESS", (xy[0] + 200, xy[1] + 120), ctrl=True)  # Ctrl+click: a point on a line
    assert tool.session.state == "IDLE"
