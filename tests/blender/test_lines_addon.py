"""Lines sets in Blender: the scene's storage and the project round trip, the overlay of a solved set,
the marking tool's Lines mode (stand-in events, as test_mark_tool.py), and File > Import > fSpy project."""

from __future__ import annotations

import importlib
import json
import os
from types import SimpleNamespace

import numpy as np
import pytest

import scenes
from panel_layout import PanelLayout
from test_mark_tool import Tool, make_context, undo_log  # noqa: F401  (the fixture records the tool's undo steps)
from test_operators import snapshot
from trapeze import core
from devkit import synthetic as syn

#: Every kind of direction a set may have: the three axes, an edge of the box, a free one.
ALL_DIRECTIONS = {"x": 3, "y": 3, "z": 3, None: 3, "b": 2}


def write_lines_project(folder, counts=ALL_DIRECTIONS, box=True, seed=3, n_photos=1, priors=None, frame=None):
    """A synthetic lines project (no noise) with images; returns (path, project, truth)."""
    sc = syn.lines_scene(seed, counts, n_photos=n_photos, box=box, priors=priors)
    project, truth = sc.project(noise_px=0.0)
    if frame is not None:
        project.photos[0].frame = frame
    path, loaded, _ = scenes.write_project(str(folder), scenes.AsScene(project), images=True)
    return path, loaded, truth


# ----------------------------------------------------------------------------- storage and round trip


def test_lines_round_trip_is_the_same_document(bscene, extmod, tmp_path):
    """A project with lines sets of every direction kind (and a photo frame) loads into the scene and exports as
    the same document, bit for bit: labels "i.j", the directions, the exact doubles."""
    from trapeze.core.model.project_model import Frame, FrameReference

    frame = Frame(origin=np.array([400.25, 300.125]),
                  reference=FrameReference(axis="z", anchor=np.array([400.25, 300.125]),
                                           handles=np.array([[400.0, 300.0], [401.5, 200.0 + 1e-9]]), distance=2.5))
    path, project, _ = write_lines_project(tmp_path, frame=frame)
    scenes.import_project(path)
    tz = bscene.trapeze
    kinds = {s.name: (s.kind, s.line_direction) for s in tz.shapes}
    assert kinds == {"box": ("PARALLELEPIPED", "X"), "lines_x": ("LINES", "X"), "lines_y": ("LINES", "Y"),
                     "lines_z": ("LINES", "Z"), "free": ("LINES", "FREE"), "edge_b": ("LINES", "EDGE")}
    edge = tz.shapes["edge_b"]
    assert (edge.line_edge_shape, edge.line_edge) == ("box", "b")
    labels = [m.label for m in tz.shapes["lines_x"].marks]
    n = [len(line) for line in project.shape("lines_x").marks["p0"]]
    assert labels == [f"{i + 1}.{j + 1}" for i, k in enumerate(n) for j in range(k)]
    scenes.assert_exports_the_same(path, tmp_path)


def test_every_lines_property_invalidates_the_result(bscene, extmod, tmp_path):
    path, *_ = write_lines_project(tmp_path)
    tz = scenes.import_and_solve(bscene, path)
    s = tz.shapes["edge_b"]
    scenes.assert_each_change_invalidates(tz, [(s, "line_direction", "FREE"), (s, "line_edge_shape", "other"),
                                               (s, "line_edge", "c"),
                                               (tz.photos[0], "frame", json.dumps({"origin": [10.0, 20.0]}))])


def test_scene_with_lines_solves_to_the_truth(bscene, extmod, tmp_path):
    """The scene's lines go to the solver as the file's do: the photo's camera is the truth."""
    import bpy

    path, project, truth = write_lines_project(tmp_path)
    scenes.import_project(path)
    assert bpy.ops.trapeze.solve() == {"FINISHED"}
    res = extmod("addon.result_io").stored_result(bscene)
    assert np.allclose(res.photos["p0"].K, truth.K["p0"], rtol=1e-6, atol=1e-6)
    assert set(res.lines) == {"lines_x", "lines_y", "lines_z", "free", "edge_b"}
    assert np.allclose(res.lines["free"].direction, truth.directions["free"], atol=1e-6)


# ----------------------------------------------------------------------------- overlay


def test_overlay_of_a_solved_lines_project(bscene, extmod, tmp_path):
    """Each marked line in its direction's colour, its points with their residuals, and after the solve each
    line's extension on the line to the set's vanishing point (clipped to the region); a stale solve shows none."""
    import bpy

    overlay, scene_io = extmod("addon.overlay"), extmod("addon.scene_io")
    path, project, truth = write_lines_project(tmp_path)
    scenes.import_project(path)
    assert bpy.ops.trapeze.solve() == {"FINISHED"}
    ctx = make_context(bscene, zoom=-25.0, offset=(0.0, 0.0))
    region, rv3d = ctx.area.regions[0], ctx.space_data.region_3d
    rv3d.view_perspective = "CAMERA"
    items = overlay.overlay_items(bscene, region, rv3d)
    assert items["photo"] == "p0"
    colours = overlay.lines_colours(bscene.trapeze.shapes)
    assert colours["lines_x"] == overlay.LINES_AXIS_COL["X"] and colours["lines_y"] == overlay.LINES_AXIS_COL["Y"]
    assert colours["lines_z"] == overlay.LINES_AXIS_COL["Z"]
    assert len(set(colours.values())) == 5  # free and edge-tied sets: two more colours, none an axis's
    result = extmod("addon.result_io").stored_result(bscene)
    m = extmod("addon.camera_view").image_region_map(bscene, region, rv3d, bscene.trapeze.photos["p0"])
    corners = m.region_to_image([(0.0, 0.0), (region.width, region.height)])
    lo, hi = corners.min(axis=0), corners.max(axis=0)
    for s in project.shapes:
        if s.kind != "lines":
            continue
        lines = s.marks["p0"]
        drawn = [ln for ln in items["lines"] if ln[2] == colours[s.id]]
        assert len(drawn) == sum(len(line) - 1 for line in lines), s.id
        ext = [e for e in items["extensions"] if e[2][:3] == colours[s.id][:3]]
        assert len(ext) == len(lines), s.id  # every vanishing point of these views is finite
        vp = result.lines[s.id].vanishing_points["p0"]
        for (p, q, _col, _w), line in zip(ext, lines):
            p, q = m.region_to_image(p), m.region_to_image(q)
            near = line[np.argmin(np.hypot(*(line - vp).T))]
            assert np.allclose(p, near, atol=1e-3)  # from the mark nearest the vanishing point (no noise: on it)
            if np.all((lo <= vp) & (vp <= hi)):
                assert np.allclose(q, vp, atol=1e-3)
            else:  # stops at the region's edge, on the way to the vanishing point
                assert np.min(np.abs(np.concatenate([q - lo, q - hi]))) < 1e-3
                t = (q - p) / np.linalg.norm(q - p)
                assert abs(t[0] * (vp - p)[1] - t[1] * (vp - p)[0]) < 1e-6 * np.linalg.norm(vp - p)
    # residual labels on every line point: no noise, so all zero and drawn in the good colour
    labels = [text for _p, text, _c in items["labels"]]
    n_points = sum(len(line) for s in project.shapes if s.kind == "lines" for line in s.marks["p0"])
    line_labels = [t for t in labels if "." in t.split()[-2]]  # "[set ]i.j residual": the lines' points
    assert len(line_labels) == n_points and all(t.endswith(" 0.00px") for t in line_labels)
    assert "lines_x 1.1 0.00px" in labels
    good = extmod("core.tool.marking").residual_colour(0.0)
    assert sum(1 for _p, c, _s in items["points"] if c == good) == n_points + len(project.shape("box").marks["p0"])
    # a moved point makes the solve stale: no residuals, no extensions
    scene_io.set_marks(bscene.trapeze.shapes["lines_y"], "p0", {"1.1": (300.0, 300.0), "1.2": (400.0, 310.0)})
    scene_io.invalidate(bscene.trapeze)
    items = overlay.overlay_items(bscene, region, rv3d)
    assert items["extensions"] == [] and not any(t.endswith("px") for _p, t, _c in items["labels"])


# ----------------------------------------------------------------------------- the Lines tool


@pytest.fixture
def axes_project(bscene, tmp_path):
    """Lines of x, y and z in one photo (principal point at the centre), imported; lines_y then cleared."""
    import bpy

    path, project, truth = write_lines_project(tmp_path, counts={"x": 3, "y": 3, "z": 3}, box=False,
                                               priors={"principal_point": "center"})
    scenes.import_project(path)
    assert bpy.ops.trapeze.clear_marks(name="lines_y", photo_id="p0") == {"FINISHED"}
    return project, truth


def draw_segment(tool, a, b, shift_at=None):
    """Press at image point a, move to b, release there."""
    m = tool.map()
    xa, xb = tuple(m.image_to_region(a)), tuple(m.image_to_region(b))
    tool.send("MOUSEMOVE", "NOTHING", xa)
    tool.send("LEFTMOUSE", "PRESS", xa)
    assert tool.session.state == "SEGMENT"
    tool.send("MOUSEMOVE", "NOTHING", ((xa[0] + xb[0]) / 2, (xa[1] + xb[1]) / 2))
    tool.send("MOUSEMOVE", "NOTHING", xb)
    return tool.send("LEFTMOUSE", "RELEASE", xb)


def line_marks(scene, name, photo="p0"):
    return {m.label: tuple(m.co) for m in scene.trapeze.shapes[name].marks if m.photo == photo}


def test_lines_tool_marks_segments_with_live_solve_and_one_undo_step_each(bscene, extmod, axes_project, ui):
    """Each segment (press, drag, release) is a line of the set of the tool's direction, one undo step, and
    re-solves live: the camera follows, and undo takes the segment back."""
    import bpy

    project, truth = axes_project
    tz = bscene.trapeze
    tz.live_solve = True
    tz.result = ""
    cam = tz.photos["p0"].object.data
    cam.lens = 10.0
    want = project.shape("lines_y").marks["p0"]
    with bpy.context.temp_override(**ui):
        bpy.ops.ed.undo_push(message="before the tool")
        tool = Tool(extmod, make_context(bscene), "LINES", line_direction="Y")
        assert "Lines y into 'lines_y'" in tool.ctx.area.headers[-1]  # the set of that direction exists
        for n, line in enumerate(want[:2], start=1):
            draw_segment(tool, line[0], line[-1])
            got = line_marks(bscene, "lines_y")
            assert len(got) == 2 * n and np.allclose(got[f"{n}.1"], line[0], atol=1e-3)
            assert np.allclose(got[f"{n}.2"], line[-1], atol=1e-3)
            assert len(tool.undo_steps) == n and f"line {n} of lines_y" in tool.undo_steps[-1]
            assert tool.session.live_error == "" and not tz.result_stale
            res = extmod("addon.result_io").stored_result(bscene)
            assert len(res.lines["lines_y"].distances_px["p0"]) == n  # the live solve has the new line
        # the camera followed: the solve's focal length is the truth's (float32 marks: to 1e-3 px or so)
        assert res.photos["p0"].K[0, 0] == pytest.approx(truth.K["p0"][0, 0], rel=1e-4)
        assert cam.lens != 10.0
        assert tool.send("RET") == {"FINISHED"}
        bpy.ops.ed.undo()  # the second segment goes
        assert sorted(line_marks(bpy.context.scene, "lines_y")) == ["1.1", "1.2"]


def test_lines_tool_new_set_precision_short_click_and_cancel(bscene, extmod, axes_project):
    tz = bscene.trapeze
    n_sets = len(tz.shapes)
    tool = Tool(extmod, make_context(bscene), "LINES", line_direction="FREE")
    assert "into a new set" in tool.ctx.area.headers[-1]
    m = tool.map()
    a, b = np.array([200.0, 300.0]), np.array([420.0, 330.0])
    # a click without a drag marks nothing
    xa = tuple(m.image_to_region(a))
    tool.send("LEFTMOUSE", "PRESS", xa)
    tool.send("LEFTMOUSE", "RELEASE", xa)
    assert len(tz.shapes) == n_sets and "drag from one end" in tool.ctx.area.headers[-1]
    # Esc while drawing: nothing
    tool.send("LEFTMOUSE", "PRESS", xa)
    tool.send("MOUSEMOVE", "NOTHING", (xa[0] + 50, xa[1]))
    tool.send("ESC")
    assert tool.session.state == "IDLE" and len(tz.shapes) == n_sets and tool.undo_steps == []
    # Shift: the free end moves a tenth of the mouse's way, the magnifier shows it
    tool.send("LEFTMOUSE", "PRESS", xa)
    tool.send("MOUSEMOVE", "NOTHING", (xa[0] + 100, xa[1]))
    items = extmod("addon.overlay").overlay_items(bscene, tool.session.region, tool.ctx.space_data.region_3d,
                                                  tool.session)
    assert items["magnifier"] is not None and len(items["lines"]) > 0
    tool.send("MOUSEMOVE", "NOTHING", (xa[0] + 200, xa[1]), shift=True)
    tool.send("LEFTMOUSE", "RELEASE", (xa[0] + 200, xa[1]), shift=True)
    s = tz.shapes[-1]
    assert s.kind == "LINES" and s.line_direction == "FREE" and s.name == "lines_free"
    got = line_marks(bscene, s.name)
    sx = m.scale[0]
    assert np.allclose(got["1.2"], a + (110.0 / sx, 0.0), atol=1e-3)
    # N: the next segment makes another free set
    tool.send("N")
    draw_segment(tool, (100.0, 600.0), (300.0, 500.0))
    assert len(tz.shapes) == n_sets + 2 and tz.shapes[-1].name == "lines_free.2"
    assert len(tool.undo_steps) == 2


def test_lines_tool_ctrl_click_adds_a_point_in_order_and_points_drag(bscene, extmod, axes_project):
    project, _ = axes_project
    tool = Tool(extmod, make_context(bscene), "LINES", line_direction="X")
    line = project.shape("lines_x").marks["p0"][0]
    before = line_marks(bscene, "lines_x")
    first, last = np.array(before["1.1"]), np.array(before[f"1.{len(line)}"])
    # Ctrl+click on the line between its first two points: the new point is 1.2, the others move up one
    mid = first + 0.3 * (np.array(before["1.2"]) - first)
    xy = tool.map().image_to_region(mid) + (0.0, 2.0)  # 2 px off the line: still on it for the hit test
    tool.send("LEFTMOUSE", "PRESS", tuple(xy), ctrl=True)
    got = line_marks(bscene, "lines_x")
    assert len(got) == len(before) + 1
    assert np.allclose(got["1.2"], tool.map().region_to_image(xy), atol=1e-3)
    assert np.allclose(got["1.1"], first) and np.allclose(got[f"1.{len(line) + 1}"], last)
    assert len(tool.undo_steps) == 1 and "point 1.2 of lines_x" in tool.undo_steps[0]
    # Ctrl+click away from every line: a message, nothing added
    tool.send("LEFTMOUSE", "PRESS", (5.0, 5.0), ctrl=True)
    assert len(line_marks(bscene, "lines_x")) == len(got) and "Ctrl+click on a marked line" in tool.ctx.area.headers[-1]
    # a point drags as any mark does
    xy = tool.map().image_to_region(last)
    tool.send("LEFTMOUSE", "PRESS", tuple(xy))
    assert tool.session.state == "DRAG"
    tool.send("MOUSEMOVE", "NOTHING", tuple(xy + (10.0, 0.0)))
    tool.send("LEFTMOUSE", "RELEASE", tuple(xy + (10.0, 0.0)))
    moved = line_marks(bscene, "lines_x")[f"1.{len(line) + 1}"]
    assert np.allclose(moved, last + (10.0 / tool.map().scale[0], 0.0), atol=1e-3)
    # the project has the line with its new point, in order
    doc = extmod("addon.scene_io").project_dict_from_scene(bscene)
    pts = next(s for s in doc["shapes"] if s["id"] == "lines_x")["marks"]["p0"][0]
    assert len(pts) == len(line) + 1 and np.allclose(pts[1], got["1.2"])


def test_sidebar_shows_each_set_with_its_direction_and_std(bscene, extmod, tmp_path):
    """The Solve panel: a heading, the direction (with its std, or "known axis") and the counts per set, the
    texts of core.io.summary; the Shapes panel: the set's direction and its lines in the photo."""
    import bpy

    panels, summary = extmod("addon.panels"), extmod("core.io.summary")
    path, *_ = write_lines_project(tmp_path)
    scenes.import_project(path)
    assert bpy.ops.trapeze.solve() == {"FINISHED"}
    res = extmod("addon.result_io").stored_result(bscene)
    assert res.lines["edge_b"].axis == {"shape": "box", "edge": "b"} and res.lines["lines_x"].axis == "x"
    layout = PanelLayout()
    panels.TRAPEZE_PT_solve.draw(SimpleNamespace(layout=layout), SimpleNamespace(scene=bscene))
    labels = layout.labels
    for sid, lr in res.lines.items():
        assert summary.lines_heading(sid, lr) in labels and f"  {summary.lines_counts(lr)}" in labels
        assert f"  {summary.lines_direction(lr)}" in labels
    assert "lines edge_b (edge b of box)" in labels and "lines free (free direction)" in labels
    free = next(t for t in labels if t.startswith("  direction") and "±" in t)  # the free set's std
    assert "known axis" not in free
    assert sum("(known axis)" in t for t in labels) == 3


def test_shapes_panel_edits_a_sets_direction(bscene, extmod, tmp_path):
    panels = extmod("addon.panels")
    path, project, _ = write_lines_project(tmp_path)
    scenes.import_project(path)
    tz = bscene.trapeze
    tz.active_shape = list(tz.shapes.keys()).index("edge_b")
    layout = PanelLayout()
    panels.TRAPEZE_PT_shapes.draw(SimpleNamespace(layout=layout), SimpleNamespace(scene=bscene))
    assert layout.props == ["line_direction", "line_edge_shape", "line_edge"]
    n = len(project.shape("edge_b").marks["p0"])
    assert any(t.startswith(f"{n} lines in this photo") for t in layout.labels)
    tz.active_shape = list(tz.shapes.keys()).index("lines_x")
    layout = PanelLayout()
    panels.TRAPEZE_PT_shapes.draw(SimpleNamespace(layout=layout), SimpleNamespace(scene=bscene))
    assert layout.props == ["line_direction"]  # an axis: no shape or edge to name
    import bpy

    assert bpy.ops.trapeze.add_shape(kind="LINES") == {"FINISHED"}
    s = tz.shapes[tz.active_shape]
    assert (s.name, s.kind, s.line_direction, len(s.marks)) == ("lines", "LINES", "X", 0)


# ----------------------------------------------------------------------------- File > Import > fSpy project


def fspy_scene():
    from bench import fspy_files as ff

    K, R, t = ff.camera(f=900.0, pp=(512.0, 384.0), size=(1024, 768))
    return ff, ff.Scene(K, R, t, (1024, 768))


def test_fspy_import_into_an_unsaved_blend_packs_the_photo_and_solves_to_fspys_camera(bscene, extmod, tmp_path):
    import bpy

    from trapeze.core.io import fspy

    ff, sc = fspy_scene()
    src = tmp_path / "room.fspy"
    src.write_bytes(ff.fspy_file(sc, reference=("z", (0.0, 1.5), (1.0, 1.0, 0.0))))
    assert bpy.data.filepath == ""
    assert bpy.ops.trapeze.import_fspy(filepath=str(src)) == {"FINISHED"}
    assert sorted(os.listdir(tmp_path)) == ["room.fspy"]  # nothing beside the .fspy: the photo went to a temp folder
    tz = bscene.trapeze
    p = tz.photos[fspy.PHOTO_ID]
    image = p.object.data.background_images[0].image
    assert image.packed_file is not None and image.size[:] == (1024, 768)
    assert os.path.basename(p.filepath) == "room.png" and p.frame  # the origin and reference distance kept
    assert sorted(s.line_direction for s in tz.shapes) == ["X", "Y"] and all(s.kind == "LINES" for s in tz.shapes)
    # the scene's project is the importer's document, and it solves to the camera fSpy stored (the truth here)
    imported = fspy.import_fspy(fspy.read_fspy(src.read_bytes(), str(src)), str(src), "room.png")
    want = core.project_to_dict(core.parse_project(imported.document, source="t"))
    assert extmod("addon.scene_io").project_dict_from_scene(bscene) == want
    assert bpy.ops.trapeze.solve() == {"FINISHED"}
    res = extmod("addon.result_io").stored_result(bscene)
    np.testing.assert_allclose(res.photos[fspy.PHOTO_ID].K, sc.K, atol=1e-6)
    np.testing.assert_allclose(res.photos[fspy.PHOTO_ID].R, sc.R, atol=1e-9)
    assert "UNDO" in extmod("operators.import_fspy").TRAPEZE_OT_import_fspy.bl_options


def test_fspy_import_beside_a_saved_blend(bscene, extmod, tmp_path):
    import bpy

    ff, sc = fspy_scene()
    blend = tmp_path / "work" / "scene.blend"
    blend.parent.mkdir()
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    src = tmp_path / "room.fspy"
    src.write_bytes(ff.fspy_file(sc))
    (blend.parent / "room.png").write_bytes(b"another picture")  # not the photo: kept, the photo gets another name
    assert bpy.ops.trapeze.import_fspy(filepath=str(src)) == {"FINISHED"}
    assert (blend.parent / "room.png").read_bytes() == b"another picture"
    assert (blend.parent / "room.2.png").read_bytes() == ff.png_bytes(1024, 768)
    p = bpy.context.scene.trapeze.photos[0]
    image = p.object.data.background_images[0].image
    assert image.packed_file is None and os.path.samefile(bpy.path.abspath(image.filepath), blend.parent / "room.2.png")
    assert bpy.ops.trapeze.import_fspy(filepath=str(src)) == {"FINISHED"}  # again: the same photo, used again
    assert sorted(os.listdir(blend.parent)) == ["room.2.png", "room.png", "scene.blend"]


@pytest.mark.parametrize("case", ["truncated", "version", "not fspy", "missing"])
def test_a_refused_fspy_file_changes_nothing(bscene, extmod, tmp_path, case):
    import bpy

    ff, sc = fspy_scene()
    (tmp_path / "before").mkdir()
    path, *_ = write_lines_project(tmp_path / "before")
    scenes.import_project(path)
    good = ff.fspy_file(sc)
    data = {"truncated": good[:-20], "version": ff.fspy_file(sc, version=2), "not fspy": b"PK\x03\x04 a zip"}.get(case)
    src = tmp_path / "bad.fspy"
    if data is not None:
        src.write_bytes(data)
    before, files = snapshot(bscene), sorted(os.listdir(tmp_path))
    with pytest.raises(RuntimeError) as e:
        bpy.ops.trapeze.import_fspy(filepath=str(src))
    message = str(e.value).strip().splitlines()[-1]
    assert str(src) in message and {"truncated": "truncated", "version": "version 2", "not fspy": "fspy",
                                    "missing": "no such file"}[case] in message
    assert snapshot(bscene) == before and sorted(os.listdir(tmp_path)) == files


# ----------------------------------------------------------------------------- Build Scene of a lines-only project


def test_build_scene_of_an_imported_fspy_file_gives_fspys_camera_with_its_photo_and_nothing_else(bscene, extmod,
                                                                                                  tmp_path):
    """Lines measure no shape: Build Scene on an imported .fspy (solving first) builds the photo's camera where
    fSpy's stored solution has it (pose and lens to round-off), the photo as its background, and no mesh; a
    second build updates it in place."""
    import bpy

    from trapeze.core.camera import camera_conversion as cc
    from trapeze.core.io import fspy

    ff, sc = fspy_scene()
    src = tmp_path / "room.fspy"
    src.write_bytes(ff.fspy_file(sc, reference=("z", (0.0, 1.5), (1.0, 1.0, 0.0))))
    assert bpy.ops.trapeze.import_fspy(filepath=str(src)) == {"FINISHED"}
    stored = fspy.import_fspy(fspy.read_fspy(src.read_bytes(), str(src)), str(src), "room.png").stored
    for _ in range(2):
        assert bpy.ops.trapeze.build_scene() == {"FINISHED"}
        coll = bpy.data.collections["Trapeze"]
        p = bscene.trapeze.photos[fspy.PHOTO_ID]
        assert [o.name for o in coll.objects] == [p.object.name] and p.object.name not in bscene.collection.objects
        assert not [o for o in bpy.data.objects if o.type == "MESH"]
        # (Blender keeps matrices and lenses in single precision)
        np.testing.assert_allclose(np.array(p.object.matrix_world), cc.matrix_world_from_pose(stored.R, stored.t),
                                   rtol=0, atol=1e-5)
        want = cc.blender_camera_from_opencv(stored.K, stored.R, stored.t, (1024, 768), p.object.data.sensor_width)
        assert p.object.data.lens == pytest.approx(want.lens, rel=1e-6)
        assert p.object.data.background_images[0].image.size[:] == (1024, 768)


def test_trapeze_build_of_a_lines_only_project_writes_the_cameras(bscene, extmod, tmp_path):
    """`trapeze build` (its in-Blender code path, addon.batch) of a lines-only project: a .blend with a camera
    a photo at the solved pose (the true camera: lines fix its rotation, not its position), and no shape."""
    from trapeze.core.camera import camera_conversion as cc

    path, project, truth = write_lines_project(tmp_path, counts={"x": 3, "y": 3, "z": 2}, box=False, n_photos=2,
                                               priors={"principal_point": "center"})
    blend = tmp_path / "lines.blend"
    batch = importlib.import_module(extmod("addon").__name__ + ".batch")  # what `trapeze build` runs in bpy
    report = batch.build_project(str(path), str(blend))
    assert blend.is_file() and report.build.objects == [] and sorted(report.build.cameras) == ["p0", "p1"]
    import bpy

    for pid in ("p0", "p1"):
        ob = bpy.data.objects[pid]
        got = report.result.photos[pid]
        np.testing.assert_allclose(got.K, truth.body_K["cam"], atol=1e-6)
        np.testing.assert_allclose(np.array(ob.matrix_world), cc.matrix_world_from_pose(got.R, got.t), rtol=0, atol=1e-5)
        np.testing.assert_allclose(got.R, truth.R[pid], atol=1e-8)  # the axes are the lines' own
        assert ob.data.background_images[0].image is not None


def test_a_missing_image_in_a_lines_only_build_speaks_of_the_camera_not_of_faces(bscene, extmod, tmp_path):
    """A lines-only project builds no face: its missing image's warning says what is lost, the camera's picture
    (not "faces stay neutral", which a face project's warning says: tests/blender/test_build.py)."""
    path, project, truth = write_lines_project(tmp_path, counts={"x": 3, "y": 3, "z": 2}, box=False,
                                               priors={"principal_point": "center"})
    sb = importlib.import_module(extmod("addon").__name__ + ".scene_builder")
    import bpy

    assert bpy.ops.trapeze.import_project(filepath=str(path)) == {"FINISHED"}
    p = bscene.trapeze.photos["p0"]
    os.remove(bpy.path.abspath(p.filepath))
    bpy.data.images[os.path.basename(p.filepath)].reload()
    assert bpy.ops.trapeze.solve() == {"FINISHED"}
    report = sb.build_scene(bscene)
    missing = [w for w in report.warnings if "missing or unreadable" in w]
    assert len(missing) == 1 and "its camera shows no picture" in missing[0] and "faces" not in missing[0], missing
