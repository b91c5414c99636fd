"""The marking tool and the overlay on a camera whose background is a build's undistorted copy of its photo.

After a solve with lens distortion, Build Scene shows each such photo's undistorted copy in the camera
view; a mark (photo pixels, the file's) is drawn where the copy has it, at undistort(mark), and a click or
a drag on the copy is mapped back through distort before it is stored. The expected region pixels here are
computed without the add-on's lens mapping: the plain frame map of core.camera.distortion.undistort_pixels.
"""

from __future__ import annotations

import numpy as np
import pytest

import scenes
from test_mark_tool import Tool, make_context, undo_log  # noqa: F401 (undo_log: the autouse fixture Tool needs)
from trapeze import core
from trapeze.core.camera.distortion import undistort_pixels

LENS = (-0.15, 0.02)


@pytest.fixture
def lensed(bscene, tmp_path):
    """The box scene through a barrel lens, solved with distortion and built: (project, result)."""
    import json

    import bpy

    sc = scenes.box_scene(photos=("land", "port"))
    for b in sc.bodies:
        b.priors["distortion"] = None
        b.lens = LENS
    path, project, _ = scenes.write_project(str(tmp_path), sc, images=True)
    assert bpy.ops.trapeze.import_project(filepath=path) == {"FINISHED"}
    assert bpy.ops.trapeze.build_scene() == {"FINISHED"}
    return project, core.result_from_dict(json.loads(bscene.trapeze.result))


def plain_region(tool, lens, uv):
    """Region pixels of photo pixel `uv` on the undistorted copy, by the frame map without a lens."""
    m = tool.map()
    plain = type(m)(border=m.border, image_size=m.image_size)
    return plain.image_to_region(undistort_pixels(np.asarray(uv, float), lens.K, lens.k1, lens.k2))


def exact_marks(extmod, bscene, shape, photo):
    """{label: the stored mark as a double} of `shape` in `photo` (what the project file gets)."""
    get_exact = extmod("addon.properties").get_exact
    return {mk.label: get_exact(mk, "co") for mk in bscene.trapeze.shapes[shape].marks if mk.photo == photo}


def test_the_build_records_the_lens_of_each_undistorted_copy(bscene, extmod, lensed):
    _, result = lensed
    camera_view = extmod("addon.camera_view")
    for p in bscene.trapeze.photos:
        lens = camera_view.shown_lens(p)
        pr = result.photos[p.name]
        assert np.array_equal(lens.K, pr.K) and (lens.k1, lens.k2) == (pr.distortion.k1, pr.distortion.k2)
    p = bscene.trapeze.photos["land"]
    p.object.data.background_images[0].image = None  # the photo itself (or nothing) shown: no lens
    assert camera_view.shown_lens(p) is None


def test_a_mark_clicked_where_the_copy_shows_it_stores_the_photo_pixel(bscene, extmod, lensed):
    project, _ = lensed
    # four of the box's corners, farther from the principal point than the window's: photo pixels (through the lens)
    marks = project.shape("house").marks["land"]
    X = [marks[lab] for lab in ("000", "100", "001", "101")]
    ctx = make_context(bscene, zoom=30.0)
    tool = Tool(extmod, ctx, "RECTANGLE")
    lens = extmod("addon.camera_view").shown_lens(bscene.trapeze.photos["land"])
    shown = [plain_region(tool, lens, p) for p in X]
    linear = [tool.map().__class__(border=tool.map().border, image_size=tool.map().image_size).image_to_region(p)
              for p in X]
    moves = [np.hypot(*(a - b)) for a, b in zip(shown, linear)]
    assert min(moves) > 0.1 and max(moves) > 1.0  # the lens moves them, far beyond the 1e-6 asserted below
    for i in (0, 1, 3, 2):  # round the shape as X1, X2, X4, X3; Alt: no snapping, the click is the mark
        xy = tuple(shown[i])
        tool.send("MOUSEMOVE", "NOTHING", xy)
        tool.send("LEFTMOUSE", "PRESS", xy, alt=True)
        tool.send("LEFTMOUSE", "RELEASE", xy, alt=True)
    name = bscene.trapeze.shapes[-1].name
    got = exact_marks(extmod, bscene, name, "land")
    for lab, want in zip(("X1", "X2", "X3", "X4"), X):
        np.testing.assert_allclose(got[lab], want, atol=1e-6)
    # the overlay draws each mark where it was clicked (from the float32 property: to ~1e-4 region px)
    items = extmod("addon.overlay").overlay_items(bscene, tool.session.region, ctx.space_data.region_3d, tool.session)
    drawn = [p for p, _col, _size in items["points"]]
    for xy in shown:
        assert min(np.hypot(*(np.asarray(p) - xy)) for p in drawn) < 1e-3


def test_a_dragged_mark_stays_under_the_cursor_on_the_copy(bscene, extmod, lensed):
    ctx = make_context(bscene)
    tool = Tool(extmod, ctx, "EDIT")
    lens = extmod("addon.camera_view").shown_lens(bscene.trapeze.photos["land"])
    start = np.array(exact_marks(extmod, bscene, "house", "land")["100"])
    xy = plain_region(tool, lens, start)
    tool.send("MOUSEMOVE", "NOTHING", tuple(xy))
    tool.send("LEFTMOUSE", "PRESS", tuple(xy), alt=True)
    assert tool.session.state == "DRAG"
    tool.send("MOUSEMOVE", "NOTHING", tuple(xy + (30, -20)), alt=True)
    tool.send("MOUSEMOVE", "NOTHING", tuple(xy + (130, -20)), shift=True, alt=True)  # 100 px with Shift: 10 px worth
    tool.send("LEFTMOUSE", "RELEASE", tuple(xy + (130, -20)), alt=True)
    moved = np.array(exact_marks(extmod, bscene, "house", "land")["100"])
    np.testing.assert_allclose(plain_region(tool, lens, moved), xy + (40, -20), atol=1e-6)
    assert np.hypot(*(moved - start)) > 1.0


def test_line_extensions_run_straight_on_the_copy_to_the_vanishing_point(bscene, extmod, tmp_path):
    """The solved vanishing point is the pinhole camera's: on the undistorted copy a marked line's extension
    starts at its point nearest the vanishing point, undistorted, and runs straight towards it."""
    import bpy

    from devkit import synthetic as syn

    sc = syn.lines_scene(5, counts={"x": 3, "c": 2, None: 2}, box=True, n_photos=3,
                         priors={"principal_point": None, "distortion": None}, K=syn.K_matrix(1000.0, u0=530, v0=370))
    sc.bodies[0].lens = (-0.2, 0.03)
    path, project, _ = scenes.write_project(str(tmp_path), scenes.AsScene(sc.project(noise_px=0.0, rng=1)[0]), images=True)
    assert bpy.ops.trapeze.import_project(filepath=path) == {"FINISHED"}
    assert bpy.ops.trapeze.build_scene() == {"FINISHED"}
    ctx = make_context(bscene, zoom=-25.0, offset=(0.0, 0.0))
    region, rv3d = ctx.area.regions[0], ctx.space_data.region_3d
    rv3d.view_perspective = "CAMERA"
    overlay = extmod("addon.overlay")
    items = overlay.overlay_items(bscene, region, rv3d)
    photo = bscene.trapeze.photos[items["photo"]]
    m = extmod("addon.camera_view").image_region_map(bscene, region, rv3d, photo)
    assert m.lens is not None
    result = extmod("addon.result_io").stored_result(bscene)
    colours = overlay.lines_colours(bscene.trapeze.shapes)
    checked = 0
    for s in project.shapes:
        if s.kind != "lines" or photo.name not in s.marks:
            continue
        vp = result.lines[s.id].vanishing_points[photo.name]
        ext = [e for e in items["extensions"] if e[2][:3] == colours[s.id][:3]]
        assert len(ext) == len(s.marks[photo.name]) and vp is not None
        for (p, q, _col, _w), line in zip(ext, s.marks[photo.name]):
            shown = m.shown(np.asarray(line, float))  # no noise: the marks lie on the solved lines
            near = shown[np.argmin(np.hypot(*(shown - vp).T))]
            p, q = m.frame.region_to_image(p), m.frame.region_to_image(q)
            assert np.allclose(p, near, atol=1e-3)
            t = (q - p) / np.linalg.norm(q - p)
            assert abs(t[0] * (vp - p)[1] - t[1] * (vp - p)[0]) < 1e-6 * np.linalg.norm(vp - p)
            checked += 1
    assert checked >= 7
