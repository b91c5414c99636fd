"""Lines sets in Blender: the scene's storage and the project round trip, the overlay of a solved set,
the marking tool's Lines mode (stand-in events, as test_mark_tool.py), and File > Import > fSpy project."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

import scenes
from test_mark_tool import Tool, make_context, undo_log  # noqa: F401  (the fixture records the tool's undo steps)
from test_operators import snapshot
from trapeze import core
from trapeze.core import synthetic as syn

#: Every kind of direction a set may have: the three axes, an edge of the box, a free one.
ALL_DIRECTIONS = {"x": 3, "y": 3, "z": 3, None: 3, "b": 2}


def write_lines_project(folder, counts=ALL_DIRECTIONS, box=True, seed=3, n_photos=1, priors=None, frame=None):
    """A synthetic lines project (no noise) with images; returns (path, project, truth)."""
    sc = syn.lines_scene(seed, counts, n_photos=n_photos, box=box, priors=priors)
    project, truth = sc.project(noise_px=0.0)
    if frame is not None:
        project.photos[0].frame = frame
    path, loaded, _ = scenes.write_project(str(folder), _Written(project), images=True)
    return path, loaded, truth


class _Written:
    """scenes.write_project takes a synthetic scene; this hands it a project already made."""

    def __init__(self, project):
        self._project = project

    def project(self, noise_px=0.0):
        return self._project, None


def _import(path):
    import bpy

    assert bpy.ops.trapeze.import_project(filepath=str(path)) == {"FINISHED"}


# ----------------------------------------------------------------------------- storage and round trip


def test_lines_round_trip_is_the_same_document(bscene, extmod, tmp_path):
    """A project with lines sets of every direction kind (and a photo frame) loads into the scene and exports as
    the same document, bit for bit: labels "i.j", the directions, the exact doubles."""
    import bpy

    from trapeze.core.project_model import Frame, FrameReference

    frame = Frame(origin=np.array([400.25, 300.125]),
                  reference=FrameReference(axis="z", anchor=np.array([400.25, 300.125]),
                                           handles=np.array([[400.0, 300.0], [401.5, 200.0 + 1e-9]]), distance=2.5))
    path, project, _ = write_lines_project(tmp_path, frame=frame)
    _import(path)
    tz = bscene.trapeze
    kinds = {s.name: (s.kind, s.line_direction) for s in tz.shapes}
    assert kinds == {"box": ("PARALLELEPIPED", "X"), "lines_x": ("LINES", "X"), "lines_y": ("LINES", "Y"),
                     "lines_z": ("LINES", "Z"), "free": ("LINES", "FREE"), "edge_b": ("LINES", "EDGE")}
    edge = tz.shapes["edge_b"]
    assert (edge.line_edge_shape, edge.line_edge) == ("box", "b")
    labels = [m.label for m in tz.shapes["lines_x"].marks]
    n = [len(line) for line in project.shape("lines_x").marks["p0"]]
    assert labels == [f"{i + 1}.{j + 1}" for i, k in enumerate(n) for j in range(k)]
    out = tmp_path / "again.json"
    assert bpy.ops.trapeze.export_project(filepath=str(out)) == {"FINISHED"}
    assert scenes.load_json(out) == scenes.load_json(path)


def test_every_lines_property_invalidates_the_result(bscene, extmod, tmp_path):
    import bpy

    path, *_ = write_lines_project(tmp_path)
    _import(path)
    tz = bscene.trapeze
    assert bpy.ops.trapeze.solve() == {"FINISHED"} and not tz.result_stale
    s = tz.shapes["edge_b"]
    for prop, value in (("line_direction", "FREE"), ("line_edge_shape", "other"), ("line_edge", "c")):
        tz.result_stale = False
        setattr(s, prop, value)
        assert tz.result_stale, prop
    tz.result_stale = False
    tz.photos[0].frame = json.dumps({"origin": [10.0, 20.0]})
    assert tz.result_stale


def test_scene_with_lines_solves_to_the_truth(bscene, extmod, tmp_path):
    """The scene's lines go to the solver as the file's do: the photo's camera is the truth."""
    import bpy

    path, project, truth = write_lines_project(tmp_path)
    _import(path)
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
    _import(path)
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
    good = extmod("core.marking").residual_colour(0.0)
    assert sum(1 for _p, c, _s in items["points"] if c == good) == n_points + len(project.shape("box").marks["p0"])
    # a moved point makes the solve stale: no residuals, no extensions
    scene_io.set_marks(bscene.trapeze.shapes["lines_y"], "p0", {"1.1": (300.0, 300.0), "1.2": (400.0, 310.0)})
    scene_io.invalidate(bscene.trapeze)
    items = overlay.overlay_items(bscene, region, rv3d)
    assert items["extensions"] == [] and not any(t.endswith("px") for _p, t, _c in items["labels"])
