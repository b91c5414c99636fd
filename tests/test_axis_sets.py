"""One axis's lines in two sets of a photo (a hand-marked set beside a detected one) are that axis's lines: the
scene's direction error, shared by every line of an axis, is modelled over all of them (core/solving/robust.py
`axis_sets`). Splitting a set in two must change neither the per-axis sets nor the camera nor its focal std."""

import copy
import dataclasses

import numpy as np

from devkit import synthetic as syn
from trapeze import core
from trapeze.core.solving.robust import axis_sets


def _project(split: bool):
    sc = syn.lines_scene(5, {"x": 8, "y": 8, "z": 6}, priors={"principal_point": (512.0, 384.0)})
    project, _ = sc.project(noise_px=0.3, rng=5)
    project = copy.deepcopy(project)
    for s in project.shapes:
        s.source = "detected"
    if split:
        x = project.shape("lines_x")
        lines = x.marks["p0"]
        x.marks["p0"] = lines[:5]
        project.shapes.append(dataclasses.replace(x, id="lines_x_more", marks={"p0": lines[5:]}))
    return project


def test_two_sets_of_one_axis_are_that_axiss_lines():
    whole, split = _project(False), _project(True)
    a, b = axis_sets(whole, "p0"), axis_sets(split, "p0")
    assert sorted(a) == sorted(b) == ["x", "y", "z"]
    assert len(b["x"][0]) == len(a["x"][0]) == 8  # the second x set adds to the first, not in its place
    for axis in a:
        assert all(np.array_equal(p, q) for p, q in zip(a[axis][0], b[axis][0]))


def test_a_set_split_in_two_gives_the_same_camera_and_focal_std():
    r1, r2 = core.solve(_project(False)), core.solve(_project(True))
    f1, f2 = r1.photos["p0"], r2.photos["p0"]
    np.testing.assert_allclose(f2.K, f1.K, rtol=1e-7)
    np.testing.assert_allclose(f2.std["fu"], f1.std["fu"], rtol=1e-6)
