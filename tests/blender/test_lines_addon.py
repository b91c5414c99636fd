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
