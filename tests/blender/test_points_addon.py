"""Points and faces in Blender (issue 15): the scene's storage and the project round trip, Solve and Build Scene
of the house, the Point tool (stand-in events, as test_mark_tool.py) and its epipolar guide."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest

import scenes
from panel_layout import PanelLayout
from test_mark_tool import Tool, make_context, undo_log  # noqa: F401  (the fixture records the tool's undo steps)
from trapeze import core
from devkit import synthetic as syn
from trapeze.core.model.project_model import Point


def write_house(folder, seed=5):
    """The synthetic house (a cuboid, ridge points in every photo, window and pole in the first) with images."""
    return scenes.write_project(str(folder), syn.house_scene(seed), images=True)


# ----------------------------------------------------------------------------- storage and round trip


def test_house_round_trip_is_the_same_document(bscene, extmod, tmp_path):
    """Every point constraint (free, box face, along an axis), a known position and the faces load into the scene
    and export as the same document, bit for bit."""
    sc = syn.house_scene(5)
    project, _ = sc.project(noise_px=0.0)
    project.shapes.append(Point(id="control", position=np.array([1.0 / 3, 2.5, 1e-9]),
                                     marks={"photo0": {"P": np.array([100.125, 200.5])}}))
    path, _, _ = scenes.write_project(str(tmp_path), scenes.AsScene(project), images=True)
    scenes.import_project(path)
    tz = bscene.trapeze
    kinds = {s.name: s.kind for s in tz.shapes}
    assert kinds["house"] == "PARALLELEPIPED" and kinds["ridge_w"] == "POINT" and kinds["roof_s"] == "FACE"
    w1, top, ridge = tz.shapes["window1"], tz.shapes["pole_top"], tz.shapes["ridge_w"]
    assert (w1.point_on, w1.point_on_shape, w1.point_on_face) == ("BOX_FACE", "house", "j0")
    assert (top.point_on, top.point_on_point, top.point_on_direction) == ("AXIS", "pole_foot", "z")
    assert ridge.point_on == "NONE" and not ridge.use_position
    assert [m.label for m in ridge.marks] == ["P"] * 3
    assert tz.shapes["control"].use_position
    assert extmod("addon.scene_io").face_points(tz.shapes["roof_s"]) == ["house:001", "house:101", "ridge_e", "ridge_w"]
    assert tz.shapes["roof_s"].face_planar and not tz.shapes["roof_n"].face_planar
    scenes.assert_exports_the_same(path, tmp_path)


def test_a_trapezium_plane_round_trips(bscene, extmod, tmp_path):
    """`on: {"shape": trapezium}` (no face) is the PLANE constraint, and goes back to the file as it came."""
    sc = scenes.box_scene()
    project, truth = sc.project(noise_px=0.0)
    project.shapes.append(Point(id="on_window", on={"shape": "window"},
                                     marks={"land": {"P": np.array([321.5, 222.25])}}))
    path, _, _ = scenes.write_project(str(tmp_path), scenes.AsScene(project), images=True)
    scenes.import_project(path)
    s = bscene.trapeze.shapes["on_window"]
    assert (s.point_on, s.point_on_shape) == ("PLANE", "window")
    scenes.assert_exports_the_same(path, tmp_path)


def test_every_point_and_face_property_invalidates_the_result(bscene, extmod, tmp_path):
    path, *_ = write_house(tmp_path)
    tz = scenes.import_and_solve(bscene, path)
    point, face = tz.shapes["window1"], tz.shapes["roof_n"]
    changes = [(point, "point_on", "PLANE"), (point, "point_on_shape", "other"), (point, "point_on_face", "k1"),
               (point, "point_on_point", "ridge_w"), (point, "point_on_direction", "x"),
               (point, "use_position", True), (point, "position", (1.0, 2.0, 3.0)),
               (face, "face_points", json.dumps(["ridge_w", "ridge_e", "house:011"])), (face, "face_planar", True)]
    scenes.assert_each_change_invalidates(tz, changes)


def test_house_solves_and_builds_in_blender(bscene, extmod, tmp_path):
    """Import, Solve and Build Scene on the house: every point at the truth (1e-6, no noise), each face a mesh
    through its points and corners as core.scene.meshes.face_mesh gives (one polygon, vertices in order)."""
    import bpy

    path, project, truth = write_house(tmp_path)
    scenes.import_project(path)
    assert bpy.ops.trapeze.solve() == {"FINISHED"}
    res = extmod("addon.result_io").stored_result(bscene)
    for s in project.shapes:
        if s.kind == "point":
            assert np.allclose(res.shapes[s.id].points()[0], truth.points[s.id], atol=1e-6), s.id
    assert bpy.ops.trapeze.build_scene() == {"FINISHED"}
    meshes = extmod("core.scene.meshes")
    for s in project.shapes:
        if s.kind != "face":
            continue
        ob = bpy.data.objects[s.id]
        want = meshes.face_mesh(s.id, res.shapes[s.id].corners.values())
        got = np.array([np.array(ob.matrix_world @ v.co) for v in ob.data.vertices])
        assert np.allclose(got, want.vertices, atol=1e-5), s.id
        assert [list(p.vertices) for p in ob.data.polygons] == [list(f) for f in want.faces], s.id
        # the face's corners are the truth's: points and box corners in the face's order
        at = {**dict(truth.points),
              **{f"house:{lab}": X for lab, X in zip(core.BOX_LABELS, truth.corners["house"])}}
        assert np.allclose(got, [at[r] for r in s.points], atol=1e-5), s.id


# ----------------------------------------------------------------------------- the epipolar guide's maths


def _two_cameras():
    K1, K2 = syn.K_matrix(900.0, u0=500, v0=380), syn.K_matrix(1300.0, u0=640, v0=470)
    R1, t1 = syn.look_at((-3.0, -6.0, 2.5), (0.6, 0.5, 0.4))
    R2, t2 = syn.look_at((4.0, -5.0, 3.0), (0.6, 0.5, 0.4))
    return (K1, R1, t1), (K2, R2, t2)


def _project(cam, X):
    K, R, t = cam
    x = (np.atleast_2d(X) @ R.T + t) @ K.T
    return x[:, :2] / x[:, 2:3]


@pytest.mark.nobpy
def test_epipolar_line_passes_through_the_point_in_the_other_photo():
    """Each world point's image in photo 2 lies on the epipolar line of its image in photo 1 (to 1e-6 px), and
    the segment reaches the rectangle's edges; a different point's image is off the line."""
    from trapeze.core.tool import marking

    c1, c2 = _two_cameras()
    F = marking.fundamental_matrix(*c1, *c2)
    X = np.random.default_rng(4).uniform(-1.0, 2.0, (20, 3))
    uv1, uv2 = _project(c1, X), _project(c2, X)
    rect = (-2000.0, -2000.0, 3000.0, 3000.0)
    for a, b in zip(uv1, uv2):
        p, q = marking.epipolar_segment(F, a, rect)
        d = q - p
        off = abs(d[0] * (b[1] - p[1]) - d[1] * (b[0] - p[0])) / np.hypot(*d)
        assert off < 1e-6
        for e in (p, q):  # clipped at the rectangle, not short of it
            assert min(abs(e[0] - rect[0]), abs(e[0] - rect[2]), abs(e[1] - rect[1]), abs(e[1] - rect[3])) < 1e-6
    p, q = marking.epipolar_segment(F, uv1[0], rect)
    d = q - p
    others = [abs(d[0] * (b[1] - p[1]) - d[1] * (b[0] - p[0])) / np.hypot(*d) for b in uv2[1:]]
    assert max(others) > 1.0  # the line is specific to the point


@pytest.mark.nobpy
def test_epipolar_line_outside_the_rectangle_is_none():
    from trapeze.core.tool import marking

    c1, c2 = _two_cameras()
    F = marking.fundamental_matrix(*c1, *c2)
    uv1 = _project(c1, np.array([0.5, 0.5, 0.5]))[0]
    p, q = marking.epipolar_segment(F, uv1, (-1e4, -1e4, 1e4, 1e4))
    far = (p + q) / 2 + 1e5 * np.array([-(q - p)[1], (q - p)[0]]) / np.hypot(*(q - p))  # well off the line
    assert marking.epipolar_segment(F, uv1, (far[0] - 10, far[1] - 10, far[0] + 10, far[1] + 10)) is None


# ----------------------------------------------------------------------------- the Point tool


def _pixels(truth, pid, X):
    x = truth.K[pid] @ (truth.R[pid] @ X + truth.t[pid])
    return x[:2] / x[2]


def _distance_to_line(p, q, x):
    d = np.subtract(q, p)
    return abs(d[0] * (x[1] - p[1]) - d[1] * (x[0] - p[0])) / np.hypot(*d)


def test_point_tool_marks_a_point_in_two_photos_guided_by_its_epipolar_line(bscene, extmod, tmp_path):
    """A click in photo0 makes a new point (one undo step); the live solve says why one photo is not enough;
    in photo1 the overlay draws the point's epipolar line through the point's true image there; the click
    there marks the same point, and the live solve puts it at the truth. A click in a photo where the active
    point is marked makes a new point; N does too."""
    import bpy

    overlay = extmod("addon.overlay")
    path, project, truth = write_house(tmp_path)
    scenes.import_project(path)
    tz = bscene.trapeze
    tz.snap_marks = False  # the test images are flat grey: nothing to snap to, and the clicks are the truth's
    assert bpy.ops.trapeze.solve() == {"FINISHED"}
    tz.live_solve = True
    X = 0.5 * (truth.points["ridge_w"] + truth.corners["house"][core.BOX_LABELS.index("001")])  # on the roof
    uv0, uv1 = _pixels(truth, "photo0", X), _pixels(truth, "photo1", X)
    n_shapes = len(tz.shapes)

    tool = Tool(extmod, make_context(bscene), "POINT")
    assert "a new point" in tool.ctx.area.headers[-1]
    tool.click_image(uv0)
    s = tz.shapes[tz.active_shape]
    assert len(tz.shapes) == n_shapes + 1 and s.kind == "POINT" and s.name == "point"
    assert [(m.photo, m.label) for m in s.marks] == [("photo0", "P")]
    assert np.allclose(extmod("addon.properties").get_exact(s.marks[0], "co"), uv0, atol=1e-6)
    assert tool.undo_steps == ["Trapeze: mark point in photo0"]
    assert "one photo only" in tool.session.live_error and tz.result_stale  # the reader's refusal, named
    assert tool.send("ESC") == {"FINISHED"}

    tz.active_photo = 1
    ctx = make_context(bscene)
    tool = Tool(extmod, ctx, "POINT")
    assert tool.session.point_id == "point" and "point 'point'" in ctx.area.headers[-1]
    region, rv3d = ctx.area.regions[0], ctx.space_data.region_3d
    items = overlay.overlay_items(bscene, region, rv3d, tool.session)
    assert items["photo"] == "photo1" and len(items["epipolar"]) == 1
    p, q, *_ = items["epipolar"][0]
    m = tool.map()
    assert _distance_to_line(p, q, m.image_to_region(uv1)) < 1e-3  # region pixels
    ridge = m.image_to_region(_pixels(truth, "photo1", truth.points["ridge_w"]))
    assert _distance_to_line(p, q, ridge) > 5.0  # the line is this point's, not any point's
    tool.click_image(uv1)
    assert sorted(m.photo for m in s.marks) == ["photo0", "photo1"] and len(tz.shapes) == n_shapes + 1
    assert tool.undo_steps == ["Trapeze: mark point in photo1"]
    assert tool.session.live_error == "" and not tz.result_stale
    res = extmod("addon.result_io").stored_result(bscene)
    assert np.allclose(res.shapes["point"].points()[0], X, atol=1e-5)
    # marked here already: the next click is a new point; N as well
    tool.click_image(uv1 + 40.0)
    assert tz.shapes[tz.active_shape].name == "point.2" and len(tz.shapes) == n_shapes + 2
    tool.send("N")
    assert tool.session.point_id == "" and "a new point" in ctx.area.headers[-1]
    # a point's mark is dragged like any other (the drag path is the corner tools')
    xy = tuple(m.image_to_region(uv1))
    tool.send("LEFTMOUSE", "PRESS", xy)
    assert tool.session.state == "DRAG" and tool.session.drag["shape"] == "point"
    tool.send("ESC")
    assert tool.send("ESC") == {"FINISHED"}


def test_epipolar_guide_needs_a_solved_other_photo(bscene, extmod, tmp_path):
    """Without a stored solve, or for a point marked only in this photo, the overlay draws no epipolar line."""
    overlay = extmod("addon.overlay")
    path, *_ = write_house(tmp_path)
    scenes.import_project(path)
    tz = bscene.trapeze
    tz.active_shape = list(tz.shapes).index(tz.shapes["window1"])  # marked in photo0 only
    ctx = make_context(bscene)
    tool = Tool(extmod, ctx, "EDIT")
    region, rv3d = ctx.area.regions[0], ctx.space_data.region_3d
    assert overlay.overlay_items(bscene, region, rv3d, tool.session)["epipolar"] == []  # no solve yet
    tool.send("ESC")
    import bpy

    assert bpy.ops.trapeze.solve() == {"FINISHED"}
    assert overlay.overlay_items(bscene, region, rv3d)["epipolar"] == []  # photo0: its own photo
    tz.active_photo = 1
    ctx = make_context(bscene)
    Tool(extmod, ctx, "EDIT").send("ESC")
    assert len(overlay.overlay_items(bscene, ctx.area.regions[0], ctx.space_data.region_3d)["epipolar"]) == 1


# ----------------------------------------------------------------------------- the Face tool and the sidebar


def _click_mark(tool, tz, shape, label):
    mk = next(m for m in tz.shapes[shape].marks if m.photo == tool.session.photo_id and m.label == label)
    return tool.click_image((mk.co[0], mk.co[1]))


def test_face_tool_joins_points_and_corners_into_a_face_that_builds(bscene, extmod, tmp_path):
    """Clicks on two ridge points' marks and two box corners' make, at Enter, a face of them in click order
    (one undo step); Build Scene makes it a mesh through the true positions. A click off the marks, a repeat,
    Backspace, too few corners and Esc are each refused or undone without a face."""
    import bpy

    path, project, truth = write_house(tmp_path)
    scenes.import_project(path)
    tz = bscene.trapeze
    for name in ("roof_s", "roof_n", "gable_w", "gable_e", "window"):  # the house's own faces go: ours is new
        tz.shapes.remove(list(tz.shapes).index(tz.shapes[name]))
    n_shapes = len(tz.shapes)
    tool = Tool(extmod, make_context(bscene), "FACE")
    assert "0 so far" in tool.ctx.area.headers[-1]
    tool.click_image((3.0, 3.0))  # nowhere near a mark
    assert tool.session.face_refs == [] and "click the mark" in tool.ctx.area.headers[-1]
    _click_mark(tool, tz, "house", "001")
    _click_mark(tool, tz, "house", "001")
    assert tool.session.face_refs == ["house:001"] and "in the face already" in tool.ctx.area.headers[-1]
    _click_mark(tool, tz, "house", "101")
    tool.send("RET")
    assert len(tz.shapes) == n_shapes and "three corners or more (2 so far)" in tool.ctx.area.headers[-1]
    _click_mark(tool, tz, "ridge_e", "P")
    tool.send("BACK_SPACE")
    assert tool.session.face_refs == ["house:001", "house:101"]
    tool.send("ESC")
    assert tool.session.face_refs == [] and "cancelled the face" in tool.ctx.area.headers[-1]
    for shape, label in (("house", "001"), ("house", "101"), ("ridge_e", "P"), ("ridge_w", "P")):
        _click_mark(tool, tz, shape, label)
    overlay = extmod("addon.overlay")
    items = overlay.overlay_items(bscene, tool.ctx.area.regions[0], tool.ctx.space_data.region_3d, tool.session)
    assert sum(1 for ln in items["lines"] if ln[2] == overlay.COL_ACTIVE) == 4  # three joins and the rubber band
    _click_mark(tool, tz, "house", "001")  # back at the first: closed
    s = tz.shapes[tz.active_shape]
    assert s.kind == "FACE" and len(tz.shapes) == n_shapes + 1
    refs = ["house:001", "house:101", "ridge_e", "ridge_w"]
    assert extmod("addon.scene_io").face_points(s) == refs
    assert tool.undo_steps == [f"Trapeze: face {s.name}"]
    assert tool.send("ESC") == {"FINISHED"}
    assert bpy.ops.trapeze.build_scene(solve=True) == {"FINISHED"}
    ob = bpy.data.objects[s.name]
    got = np.array([np.array(ob.matrix_world @ v.co) for v in ob.data.vertices])
    at = {**truth.points, **{f"house:{lab}": X for lab, X in zip(core.BOX_LABELS, truth.corners["house"])}}
    assert np.allclose(got, [at[r] for r in refs], atol=1e-5) and len(ob.data.polygons) == 1


def test_face_tool_refuses_marks_of_other_shapes(bscene, extmod, tmp_path):
    path, *_ = scenes.write_project(str(tmp_path), scenes.box_scene(), images=True)
    scenes.import_project(path)
    tz = bscene.trapeze
    tool = Tool(extmod, make_context(bscene), "FACE")
    _click_mark(tool, tz, "window", "X1")
    assert tool.session.face_refs == [] and "'window' is a trapezium" in tool.ctx.area.headers[-1]


def test_shapes_panel_shows_a_points_constraint_and_a_faces_corners(bscene, extmod, tmp_path):
    panels = extmod("addon.panels")
    path, *_ = write_house(tmp_path)
    scenes.import_project(path)
    tz = bscene.trapeze

    def shown(name):
        tz.active_shape = list(tz.shapes.keys()).index(name)
        layout = PanelLayout()
        panels.TRAPEZE_PT_shapes.draw(SimpleNamespace(layout=layout), SimpleNamespace(scene=bscene))
        return layout

    assert shown("window1").props == ["point_on", "point_on_shape", "point_on_face", "use_position", "position"]
    assert shown("pole_top").props == ["point_on", "point_on_point", "point_on_direction", "use_position", "position"]
    assert shown("ridge_w").props == ["point_on", "use_position", "position"]
    face = shown("roof_s")
    assert face.props == ["face_planar"] and "Corners: house:001, house:101, ridge_e, ridge_w" in face.labels


def test_undo_takes_back_a_point_click_and_a_face(bscene, extmod, tmp_path, ui):
    """Blender's own undo: each Point tool click and each Face tool face is one step."""
    import bpy

    path, *_ = write_house(tmp_path)
    scenes.import_project(path)
    tz = bscene.trapeze
    tz.snap_marks = False
    n_shapes = len(tz.shapes)
    with bpy.context.temp_override(**ui):
        bpy.ops.ed.undo_push(message="before the tools")
        tool = Tool(extmod, make_context(bscene), "POINT")
        tool.click_image((300.0, 200.0))
        tool.click_image((340.0, 220.0))
        assert tool.send("ESC") == {"FINISHED"}
        tool = Tool(extmod, make_context(bpy.context.scene), "FACE")
        for shape, label in (("point", "P"), ("point.2", "P"), ("house", "000")):
            mk = next(m for m in tz.shapes[shape].marks if m.photo == "photo0" and m.label == label)
            tool.click_image((mk.co[0], mk.co[1]))
        tool.send("RET")
        assert tool.send("ESC") == {"FINISHED"}
        assert [s.kind for s in bpy.context.scene.trapeze.shapes][n_shapes:] == ["POINT", "POINT", "FACE"]
        bpy.ops.ed.undo()  # the face goes
        assert [s.name for s in bpy.context.scene.trapeze.shapes][n_shapes:] == ["point", "point.2"]
        bpy.ops.ed.undo()  # the second point goes
        assert [s.name for s in bpy.context.scene.trapeze.shapes][n_shapes:] == ["point"]
