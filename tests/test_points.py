"""Points and faces (kinds "point" and "face", issue 15): exact recovery, honest uncertainty, constraints, refusals.

The scene is `synthetic.house_scene`: a cuboid house (a = 6 known, right angles), a gable roof's two ridge
points seen in three photos (triangulated), four window corners on the front wall seen in one photo (on face
j0), a pole whose foot is on the ground (face k0's plane) and whose top is above it (along z), both seen in
one photo. Without noise every point, camera and corner is recovered to round-off (1e-6 asserted); with
0.5 px of noise the errors divided by the reported standard deviations have an RMS near 1.
"""

from __future__ import annotations

import copy
import json
import math
import os

import numpy as np
import pytest
import scipy.stats

from cli_checks import assert_solve_refuses  # tests/cli_checks.py, on sys.path through tests/conftest.py
from trapeze import cli, core
from devkit import synthetic as syn
from trapeze.core.solving import points
from trapeze.core import scene as tx
from trapeze.core.base.errors import DegenerateInputError, ProjectFormatError
from trapeze.core.scene.meshes import meshes_from_result
from trapeze.core.io import parse_project, project_to_dict
from trapeze.core.model.project_model import Face, Frame, FrameReference, Point
from trapeze.core.io.result_file import result_from_dict, result_to_dict
from trapeze.core.solving.solver import solve_full
from trapeze.core.io.summary import summary_lines


def _house(seed=0, noise=0.0, rng=None, **kw):
    return syn.house_scene(seed, **kw).project(noise_px=noise, rng=rng)


def _band(n, model=0.05, p=0.0027):
    return (math.sqrt(scipy.stats.chi2.ppf(p / 2, n) / n) - model, math.sqrt(scipy.stats.chi2.ppf(1 - p / 2, n) / n)
            + model)


def _assert_honest(z: dict, n: int) -> None:
    """Each point's z-scores (error / std, one a trial) have an RMS inside the band of n trials, none beyond 5."""
    lo, hi = _band(n)
    for sid, scores in z.items():
        rms = float(np.sqrt(np.mean(np.square(scores))))
        print(f"{sid}: RMS z {rms:.3f} (band {lo:.3f}-{hi:.3f})")
        assert lo <= rms <= hi, sid
        assert np.abs(scores).max() < 5.0


def _coplanarity(P: np.ndarray) -> float:
    """The smallest singular value of the centred points over the largest: 0 for points in one plane."""
    s = np.linalg.svd(P - P.mean(axis=0), compute_uv=False)
    return float(s[-1] / s[0])


# --------------------------------------------------------------------------- exact


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_noise_free_the_house_gives_every_point_camera_and_corner_to_round_off(seed):
    project, truth = _house(seed)
    result = core.solve(project)
    assert result.rms_px < 1e-6
    for pid, ph in result.photos.items():
        assert np.abs(ph.K - truth.K[pid]).max() < 1e-6 * truth.K[pid][0, 0]
        assert np.abs(ph.R - truth.R[pid]).max() < 1e-6
        assert np.abs(ph.t - truth.t[pid]).max() < 1e-6
    got = np.array([result.shapes["house"].corners[lab] for lab in core.BOX_LABELS])
    assert np.abs(got - truth.corners["house"]).max() < 1e-6
    assert set(truth.points) == {s.id for s in project.shapes if s.kind == "point"}
    for sid, X in truth.points.items():
        assert np.abs(result.shapes[sid].position - X).max() < 1e-6, sid
    # the faces' vertices are the points' and the corners' positions, in the project's order
    roof = result.shapes["roof_s"]
    assert list(roof.corners) == ["house:001", "house:101", "ridge_e", "ridge_w"]
    assert np.allclose(roof.corners["ridge_e"], truth.points["ridge_e"], atol=1e-6)
    assert np.allclose(roof.corners["house:101"], truth.corners["house"][core.BOX_LABELS.index("101")], atol=1e-6)


def test_a_points_marks_refine_the_cameras_and_count_in_the_degrees_of_freedom():
    project, _ = _house(0, noise=0.5, rng=3)
    with_points = solve_full(project)
    boxes_only = copy.deepcopy(project)
    boxes_only.shapes = [s for s in boxes_only.shapes if s.kind not in ("point", "face")]
    alone = solve_full(boxes_only)
    # 6 coordinates each of the ridge points, less 3 unknowns (ridge_e) or 2 (ridge_w: in the planar roof's
    # plane); a window corner or the pole's foot: 2 coordinates, 2 unknowns on its face; the pole's top: 1
    assert with_points.result.dof - alone.result.dof == (6 - 3) + (6 - 2) + 4 * 0 + 0 + (2 - 1)
    # with noise the points' marks move the cameras: the focal length is not the boxes-only one
    assert abs(with_points.result.photos["photo0"].K[0, 0] - alone.result.photos["photo0"].K[0, 0]) > 1e-6


def test_a_known_point_is_a_control_point_with_no_unknowns():
    sc = syn.house_scene(4)
    sc.points[0].known = True  # ridge_w: its position is given
    project, truth = sc.project(noise_px=0.5, rng=8)
    sol = solve_full(project)
    assert ("point", "ridge_w") not in sol.bundle.layout.offsets and sol.bundle.points.specs["ridge_w"].n == 0
    r = sol.result.shapes["ridge_w"]
    assert np.array_equal(r.position, truth.points["ridge_w"]) and r.position_std == [0.0, 0.0, 0.0]
    assert set(r.residuals_px) == {"photo0", "photo1", "photo2"}  # its marks are residuals: they tie the cameras
    project.shape("ridge_w").position = None  # the same marks, the position unknown: three more unknowns
    assert sol.result.dof == solve_full(project).result.dof + 3


# --------------------------------------------------------------------------- constraints


def test_the_height_of_a_point_from_one_photo_is_along_the_axis_through_its_foot():
    project, truth = _house(5, noise=0.5, rng=11)
    result = core.solve(project)
    foot, top = result.shapes["pole_foot"], result.shapes["pole_top"]
    assert foot.position[2] == pytest.approx(0.0, abs=1e-12)  # on the ground face k0 (the frame's plane z = 0)
    assert np.abs(top.position[:2] - foot.position[:2]).max() < 1e-12  # straight above it, with noise too
    height = top.position[2] - foot.position[2]
    std = top.position_std[2]
    assert 0 < std < 0.05 and abs(height - 4.0) < 5 * std
    assert foot.position_std[2] == 0.0  # fixed on the ground
    lines = summary_lines(result, "m")
    assert any(line.startswith("point pole_top: (") and "(fixed)" not in line for line in lines)
    assert any(line.startswith("point pole_foot: (") and line.endswith("0 (fixed)) m") for line in lines)


def test_points_on_a_face_stay_on_it_with_noise():
    project, _ = _house(6, noise=0.5, rng=12)
    result = core.solve(project)
    for i in range(1, 5):
        r = result.shapes[f"window{i}"]
        assert abs(r.position[1]) < 1e-12 and r.position_std[1] == 0.0  # the wall y = 0 (face j0)
        assert set(r.residuals_px) == {"photo0"} and r.residuals_px["photo0"]["P"].shape == (2,)


@pytest.mark.parametrize("planar", [True, False])
def test_a_planar_face_is_exactly_planar_with_noise(planar):
    project, _ = _house(7, noise=0.5, rng=13, planar_roof=planar)
    result = core.solve(project)
    roof = np.array(list(result.shapes["roof_s"].corners.values()))
    if planar:
        assert _coplanarity(roof) < 1e-12
    else:  # the check can fail: without the constraint, noise takes the four points off one plane
        assert _coplanarity(roof) > 1e-6


def test_a_single_photo_point_of_a_planar_face_is_placed_in_its_plane():
    """A planar face's plane fixes a point marked once, when three other members span it (here: the roof's
    two eave corners and the east ridge point, seen in three photos)."""
    sc = syn.house_scene(8)
    sc.points[0].photos = ["photo1"]  # ridge_w, now in one photo only
    project, truth = sc.project()
    result = core.solve(project)
    assert np.abs(result.shapes["ridge_w"].position - truth.points["ridge_w"]).max() < 1e-6
    sc.faces[0].planar = False  # without the face's plane, one photo gives a ray: refused
    with pytest.raises(ProjectFormatError, match="marked in one photo only"):
        parse_project(project_to_dict(sc.project()[0]))


def test_a_point_on_a_trapeziums_plane_from_one_photo():
    sc = syn.house_scene(0)
    sc.add_trapezium("door", (3.5, 0.0, 0.0), (1, 0, 0), (0, 0, 1), 1.0, 1.0, 2.0, 90.0,
                     known={"r": 1.0, "angle_deg": 90.0})
    sc.add_point("handle", (4.3, 0.0, 1.0), ["photo2"], on={"shape": "door"})
    project, truth = sc.project()
    result = core.solve(project)
    handle = result.shapes["handle"]
    assert np.abs(handle.position - truth.points["handle"]).max() < 1e-6
    assert min(handle.position_std) > 0  # the door is a shape of its own: its plane is solved, not the frame's


def test_points_marked_only_where_lines_alone_place_the_photos_are_left_out_with_one_warning_saying_what_to_add():
    sc = syn.lines_scene(5, counts={"x": 3, "y": 3}, n_photos=2, priors={"principal_point": "center"})
    project, _ = sc.project()
    project.shapes.append(Point(id="lamp", marks={"p0": {"P": np.array([500.0, 300.0])},
                                                               "p1": {"P": np.array([520.0, 310.0])}}))
    project.shapes.append(Point(id="sign", marks={"p1": {"P": np.array([400.0, 200.0])}}))
    result = core.solve(project)
    assert "lamp" not in result.shapes and "sign" not in result.shapes
    said = [w for w in result.warnings if "marked only in photos that lines alone place" in w]
    assert len(said) == 1 and said[0].startswith("points 'lamp', 'sign':") and "give photo 'p0' a frame" in said[0]
    # with a frame on p1, they are told to mark the points there (p0's position is not measured)
    project.photos[1].frame = Frame(origin=np.array([512.0, 384.0]))
    project.shapes = [s for s in project.shapes if s.id != "sign"]
    project.shape("lamp").marks.pop("p1")
    said = [w for w in core.solve(project).warnings if "marked only in photos that lines alone place" in w]
    assert len(said) == 1 and "mark them in photo 'p1', whose frame places its group" in said[0]


#: Points of the framed lines photo (`_framed_lines`), in the world its lines and frame fix (the scene's own).
FRAMED_POINTS = {"foot": (0.8, -0.6, 0.0), "top": (0.8, -0.6, 1.2), "beacon": (0.2, 0.3, 0.9), "lamp": (-0.5, 0.4, 0.7)}


def _framed_lines(seed, noise=0.0, rng=None):
    """One photo of lines along x, y, z (`synthetic.lines_scene`) with a frame: the origin at the scene's, 1 unit
    up along z from (0.5, 0.5, 0) as the reference, so the world is the scene's. Three known points span the ground
    (unmarked); a foot on it (a planar face with them), a top above the foot, a known beacon (a control point) and
    a lamp with no form, each marked once, with `noise` px like every click of the frame."""
    rng = np.random.default_rng(rng)
    sc = syn.lines_scene(seed, counts={"x": 6, "y": 6, "z": 6})
    project, _ = sc.project(noise_px=noise, rng=rng)

    def click(X):
        return sc.pixels(sc.photos[0], np.atleast_2d(np.asarray(X, float)))[0] + noise * rng.standard_normal(2)

    A = np.array([0.5, 0.5, 0.0])
    project.photos[0].frame = Frame(origin=click((0, 0, 0)), reference=FrameReference(
        axis="z", anchor=click(A), handles=np.array([click(A), click(A + [0, 0, 1.0])]), distance=1.0))
    for pid, X in (("o", (0, 0, 0)), ("ex", (1, 0, 0)), ("ey", (0, 1, 0))):
        project.shapes.append(Point(id=pid, position=np.array(X, float), marks={}))
    project.shapes.append(Point(id="foot", marks={"p0": {"P": click(FRAMED_POINTS["foot"])}}))
    project.shapes.append(Point(id="top", on={"point": "foot", "direction": "z"},
                                marks={"p0": {"P": click(FRAMED_POINTS["top"])}}))
    project.shapes.append(Point(id="beacon", position=np.array(FRAMED_POINTS["beacon"]),
                                marks={"p0": {"P": click(FRAMED_POINTS["beacon"])}}))
    project.shapes.append(Point(id="lamp", marks={"p0": {"P": click(FRAMED_POINTS["lamp"])}}))
    project.shapes.append(Face(id="ground", points=["o", "ex", "ey", "foot"], planar=True))
    return project


def test_points_of_a_framed_lines_photo_are_placed_exactly_from_it():
    """The frame fixes the lines photo's camera; a point on the ground (a planar face through known points) and a
    top above it are placed from one mark each, a known point's mark is its residual, and a point with nothing to
    put it at a depth is named with what to add."""
    result = core.solve(_framed_lines(0))
    for sid in ("foot", "top", "beacon"):
        assert np.abs(result.shapes[sid].position - FRAMED_POINTS[sid]).max() < 1e-6, sid
    assert result.shapes["foot"].position_std[2] == 0.0 and result.shapes["beacon"].position_std == [0.0] * 3
    assert np.abs(result.shapes["beacon"].residuals_px["p0"]["P"]).max() < 1e-6
    assert list(result.shapes["ground"].corners) == ["o", "ex", "ey", "foot"]
    assert "lamp" not in result.shapes
    assert any(w.startswith("point 'lamp' in photo 'p0': a frame photo gives a point's ray") for w in result.warnings)


def test_the_std_of_points_placed_from_a_frame_photo_is_honest():
    """With 0.5 px on every mark and click (the lines, the frame, the points), the errors of the foot's x and the
    top's height over their std have an RMS within the band of 60 trials: the std carry the camera's uncertainty,
    the frame's clicks and the points' own marks."""
    n = 60
    z = {"foot": [], "top": []}
    for trial in range(n):
        result = core.solve(_framed_lines(trial % 10, noise=0.5, rng=100 + trial))
        for sid, axis in (("foot", 0), ("top", 2)):
            r = result.shapes[sid]
            z[sid].append((r.position[axis] - FRAMED_POINTS[sid][axis]) / r.position_std[axis])
    _assert_honest(z, n)


def _slopes(result):
    return [np.array(list(result.shapes[f].corners.values())) for f in ("roof_s", "roof_n")]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_gable_roof_of_two_planar_slopes_sharing_the_ridge_is_solved_exactly(seed):
    """Both roof slopes planar: they share the two ridge points. One spans both planes (three unknowns), the other
    lies on the line where they meet (one unknown): both slopes are exactly planar and the ridge is in both."""
    project, truth = _house(seed, gable=True)
    sol = solve_full(project)
    result = sol.result
    assert result.rms_px < 1e-6
    for sid, X in truth.points.items():
        assert np.abs(result.shapes[sid].position - X).max() < 1e-6, sid
    for roof in _slopes(result):
        assert _coplanarity(roof) < 1e-12
    specs = sol.bundle.points.specs
    assert {specs["ridge_e"].mode, specs["ridge_w"].mode} == {"free", "crease"}
    # against one planar slope, the second slope's plane leaves the ridge one unknown fewer
    one_slope = solve_full(_house(seed)[0])
    assert result.dof == one_slope.result.dof + 1  # ridge_e 3 + ridge_w 1 unknowns, against 3 + 2


def test_a_gable_roof_stays_exact_with_noise_and_its_ridge_std_is_honest():
    """With 0.5 px of noise both slopes stay exactly planar, and the ridge points' errors over their std have an
    RMS within the band that 80 trials allow (one score a trial and point: the ridge's height at ridge_e, and
    ridge_w's place along the ridge, its own unknown; the eaves run along x, so the ridge is level and both
    points have the same height error)."""
    n = 80
    z = {"ridge_w": [], "ridge_e": []}
    axis = {"ridge_w": 0, "ridge_e": 2}
    for trial in range(n):
        project, truth = _house(300 + trial, noise=0.5, rng=7000 + trial, gable=True)
        result = core.solve(project)
        if trial < 5:
            for roof in _slopes(result):
                assert _coplanarity(roof) < 1e-12
        for sid in z:
            r = result.shapes[sid]
            z[sid].append((r.position[axis[sid]] - truth.points[sid][axis[sid]]) / r.position_std[axis[sid]])
    _assert_honest(z, n)


def test_a_point_in_three_planar_faces_is_refused_naming_them():
    doc = project_to_dict(_house(0, gable=True)[0])
    doc["shapes"].append({"id": "dormer", "kind": "face", "planar": True,
                          "points": ["house:000", "house:100", "house:110", "ridge_w"]})
    with pytest.raises(DegenerateInputError, match="ridge_w' is in 3 planar faces"):
        core.solve(parse_project(doc))


def test_a_planar_face_with_more_than_three_fixed_points_off_one_plane_is_refused():
    doc = project_to_dict(_house(0)[0])
    doc["shapes"].append({"id": "slab", "kind": "face", "planar": True,
                          "points": ["house:000", "house:100", "house:111", "house:011", "ridge_w"]})
    with pytest.raises(DegenerateInputError, match="need not lie in one plane"):
        core.solve(parse_project(doc))
    # four corners of one box face are in one plane by construction: accepted
    doc["shapes"][-1]["points"] = ["house:000", "house:100", "house:101", "house:001", "window1"]
    result = core.solve(parse_project(doc))
    assert _coplanarity(np.array(list(result.shapes["slab"].corners.values()))) < 1e-12


# --------------------------------------------------------------------------- honesty


def test_with_half_a_pixel_of_noise_the_position_std_is_honest():
    """One z-score per trial and point kind (the ridge's x, a window's z, the pole's height), so that the
    scores of one trial are not the same error counted twice."""
    n = 80
    z = {"ridge_w": [], "window3": [], "pole_top": []}
    axis = {"ridge_w": 0, "window3": 2, "pole_top": 2}
    for trial in range(n):
        project, truth = _house(100 + trial, noise=0.5, rng=5000 + trial)
        result = core.solve(project)
        for sid in z:
            r = result.shapes[sid]
            z[sid].append((r.position[axis[sid]] - truth.points[sid][axis[sid]]) / r.position_std[axis[sid]])
    _assert_honest(z, n)


# --------------------------------------------------------------------------- the bundle


@pytest.mark.parametrize("gable", [False, True])
def test_the_analytic_jacobian_of_points_matches_finite_differences(gable):
    project, _ = _house(2, noise=0.3, rng=1, gable=gable)
    sol = solve_full(project, uncertainty=False)
    b = sol.bundle
    x = sol.x + 1e-3 * np.random.default_rng(7).standard_normal(len(sol.x))
    J = b.jacobian(x, sparse=False)
    h = 1e-6
    Jn = np.empty_like(J)
    for j in range(len(x)):
        xp, xm = x.copy(), x.copy()
        xp[j] += h
        xm[j] -= h
        Jn[:, j] = (b.residuals(xp) - b.residuals(xm)) / (2 * h)
    scale = np.abs(Jn).max(axis=0)
    assert np.all(scale > 0)
    assert np.all(np.abs(J - Jn) <= 1e-5 * scale[None, :] + 1e-7)
    assert np.array_equal(J, b.jacobian(x, sparse=True).toarray())
    # the points' columns are there: three for a ridge point, two on a plane (one on the gable's ridge), one along
    # an axis
    n = {sid: b.points.specs[sid].n for sid in ("ridge_e", "ridge_w", "window1", "pole_top")}
    assert n == {"ridge_e": 3, "ridge_w": 1 if gable else 2, "window1": 2, "pole_top": 1}


def _crease_move(sol, sid):
    """d X / d log(size of the house) of a point on the gable's ridge: the crease of the two slopes, their corners
    scaled about the world origin (the house's), the other ridge point and the point's own parameter held."""
    spec = sol.bundle.points.specs[sid]
    h = sol.x[spec.col : spec.col + 1]
    corners, shapes = sol.result.shapes["house"].corners, sol.result.shapes

    def at(e):
        A = [(1 + e) * corners[sol.bundle.models["house"].labels[r[2]]] if r[0] == "corner" else shapes[r[1]].position
             for r in spec.anchors]
        X0, E = points.affine_form(spec, A)
        return X0 + E @ h

    return (at(1e-6) - at(-1e-6)) / 2e-6


@pytest.mark.parametrize("gable", [False, True])
def test_the_scale_column_moves_the_points_on_a_shape_with_it(gable):
    """Scaling the house about its origin (the world origin) with every parameter held moves a point on its
    face to (1 + e) X, a point above such a foot by the foot's move, a triangulated point not at all, and a point
    on the gable's ridge (the crease of two slopes through the house's eaves) along the crease as it moves."""
    project, _ = _house(3, gable=gable)
    sol = solve_full(project, uncertainty=False)
    b, x, result = sol.bundle, sol.x, sol.result
    g = b.scale_column(x, "house")
    pos = {sid: result.shapes[sid].position for sid in ("window2", "pole_foot", "pole_top", "ridge_e", "ridge_w")}
    moves = {"window2": pos["window2"], "pole_foot": pos["pole_foot"], "pole_top": pos["pole_foot"],
             "ridge_e": np.zeros(3)}
    if gable:  # the eaves run along x, so the crease stays the line through ridge_e along x: a sum of six
        moves["ridge_w"] = _crease_move(sol, "ridge_w")  # anchors' moves that cancel
    e = 1e-6
    for k, (pid, sid) in enumerate(zip(b.points.mark_photo_id, [b.points.order[i].id for i in b.points.mark_point])):
        if sid not in moves:
            continue
        ph = result.photos[pid]
        want = (ph.project((pos[sid] + e * moves[sid])[None]) - ph.project((pos[sid] - e * moves[sid])[None]))[0] / (2 * e)
        row = 2 * (b.n_corner_marks + k)
        assert np.allclose(g[row : row + 2], want, atol=1e-5 * max(1.0, np.abs(want).max())), sid


def test_a_warm_re_solve_with_a_moved_mark_gives_the_cold_answer():
    project, _ = _house(9, noise=0.5, rng=4)
    cold = core.solve(project)
    moved = copy.deepcopy(project)
    moved.shape("ridge_w").marks["photo1"]["P"] += [1.5, -0.7]  # a mark dragged a little
    warm, again = core.solve(moved, warm_start=cold), core.solve(moved)
    for sid in ("ridge_w", "ridge_e", "pole_top"):
        assert np.allclose(warm.shapes[sid].position, again.shapes[sid].position, atol=1e-8)
    assert not np.allclose(warm.shapes["ridge_w"].position, cold.shapes["ridge_w"].position, atol=1e-6)


def test_a_badly_misplaced_point_mark_is_named_in_a_warning():
    project, _ = _house(10, noise=0.3, rng=6)
    project.shape("ridge_e").marks["photo2"]["P"] += [60.0, 0.0]
    result = core.solve(project)
    assert any("the mark of 'ridge_e' in photo 'photo2'" in w for w in result.warnings), result.warnings


def test_a_point_on_a_box_of_unknown_size_keeps_that_size_a_gauge():
    """One photo of two boxes: the second box's size is a gauge (held, with a warning). A point on its face
    adds no information on that size (it scales with the box: see the scale column's test), so the size stays
    held, the solve goes on, and the point is on the face of the box as solved."""
    sc = syn.box_scene(0, n_photos=1, n_boxes=2)
    P = sc.shapes[1].points
    sc.add_point("q", 0.5 * P[0] + 0.3 * P[4] + 0.2 * P[1], ["photo0"], on={"shape": "box1", "face": "j0"})
    project, _ = sc.project()
    sol = solve_full(project)
    assert "box1" in sol.bundle.placement.gauge_shapes
    assert any("shape 'box1': its size is not fixed" in w for w in sol.result.warnings)
    box = sol.result.shapes["box1"].corners
    face = np.array([box["000"], box["100"], box["001"], sol.result.shapes["q"].position])
    assert _coplanarity(face) < 1e-9


# --------------------------------------------------------------------------- the files


def test_a_points_project_round_trips_through_its_file():
    project, _ = _house(0)
    doc = project_to_dict(project)
    again = project_to_dict(parse_project(json.loads(json.dumps(doc))))
    assert again == doc
    point = next(s for s in doc["shapes"] if s["id"] == "pole_top")
    assert point["on"] == {"point": "pole_foot", "direction": "z"} and len(point["marks"]["photo0"]) == 2
    face = next(s for s in doc["shapes"] if s["id"] == "roof_s")
    assert face == {"id": "roof_s", "kind": "face", "points": ["house:001", "house:101", "ridge_e", "ridge_w"],
                    "planar": True}


def test_the_result_file_keeps_positions_stds_residuals_and_faces():
    project, _ = _house(0, noise=0.5, rng=2)
    result = core.solve(project)
    d = json.loads(json.dumps(result_to_dict(result)))
    p = d["shapes"]["ridge_w"]
    assert p["kind"] == "point" and len(p["position"]) == 3 and len(p["position_std"]) == 3
    assert set(p["residuals_px"]) == {"photo0", "photo1", "photo2"} and len(p["residuals_px"]["photo0"]) == 2
    back = result_from_dict(d)
    assert np.allclose(back.shapes["ridge_w"].position, result.shapes["ridge_w"].position)
    assert back.shapes["ridge_w"].position_std == pytest.approx(result.shapes["ridge_w"].position_std)
    assert list(back.shapes["gable_w"].corners) == ["house:011", "house:001", "ridge_w"]
    broken = copy.deepcopy(d)
    broken["shapes"]["ridge_w"]["corners"] = [1.0, 2.0]
    with pytest.raises(ProjectFormatError, match=r"shapes\['ridge_w'\].corners"):
        result_from_dict(broken)


def test_faces_become_two_sided_meshes_and_points_none():
    project, _ = _house(0)
    result = core.solve(project)
    meshes = {m.id: m for m in meshes_from_result(result)}
    assert set(meshes) == {"house", "roof_s", "roof_n", "gable_w", "gable_e", "window"}
    roof = meshes["roof_s"]
    assert roof.kind == "face" and roof.two_sided and roof.faces == ((0, 1, 2, 3),)
    assert np.allclose(roof.vertices, list(result.shapes["roof_s"].corners.values()))
    assert len(meshes["gable_w"].vertices) == 3


def test_the_texturing_stage_takes_faces_and_hides_the_far_roof_slope():
    """Faces go through the same per-pixel photo choice as the boxes' faces: the south slope, the gables and the
    window get a photo; the north slope (turned away from every camera, its back hidden by the south slope,
    though faces are two-sided) and the box's top (under the roof) get none."""
    project, _ = _house(0)
    result = core.solve(project)
    assignment = tx.assign_faces(tx.meshes_from_result(result), tx.views_from_result(result, project))
    for face in ("roof_s", "gable_w", "gable_e", "window"):
        assert assignment.photos[face][0] is not None, face
    assert assignment.photos["roof_n"] == [None]
    assert assignment.photos["house"][1] is None  # k1, the top


def test_the_shipped_house_example_solves_to_its_truth():
    folder = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "examples", "house")
    with open(os.path.join(folder, "truth.json"), encoding="utf-8") as f:
        truth = json.load(f)
    result = core.solve(core.load_project(os.path.join(folder, "project.json")))  # marks with 0.3 px of noise
    assert set(truth["points"]) <= set(result.shapes)
    for sid, X in truth["points"].items():
        r = result.shapes[sid]
        err, std = np.abs(r.position - X), np.array(r.position_std)
        assert np.all((err <= 5 * std) | (std == 0)) and np.all(err[std == 0] < 1e-9), sid


# --------------------------------------------------------------------------- refusals


def _doc():
    return project_to_dict(_house(0)[0])


def _shape(doc, sid):
    return next(s for s in doc["shapes"] if s["id"] == sid)


BAD = {
    "a point in one photo with no on": (
        lambda d: _shape(d, "pole_foot").pop("on"), "shapes['pole_foot'].marks: the point is marked in one photo only"),
    "a face of two points": (
        lambda d: _shape(d, "window").__setitem__("points", ["window1", "window2"]), "three or more points"),
    "a point on a missing shape": (
        lambda d: _shape(d, "window1").__setitem__("on", {"shape": "barn", "face": "j0"}), "names 'barn', which is no shape"),
    "a point on a missing face": (
        lambda d: _shape(d, "window1").__setitem__("on", {"shape": "house", "face": "front"}), "not a face of box 'house'"),
    "a point on a point that is no point": (
        lambda d: _shape(d, "pole_top").__setitem__("on", {"point": "house", "direction": "z"}), "which is a parallelepiped"),
    "a point along no axis": (
        lambda d: _shape(d, "pole_top").__setitem__("on", {"point": "pole_foot", "direction": "up"}), "on.direction"),
    "a face naming a missing point": (
        lambda d: _shape(d, "window").__setitem__("points", ["window1", "window2", "chimney"]),
        "names 'chimney', which is no shape"),
    "a face naming a corner of a missing box": (
        lambda d: _shape(d, "roof_s").__setitem__("points", ["barn:001", "house:101", "ridge_e"]),
        "names corner 001 of 'barn', which is no shape"),
    "a known point with a constraint": (
        lambda d: _shape(d, "window1").__setitem__("known", {"position": [1.0, 0.0, 1.2]}), "whose position is known"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_the_command_line_refuses_bad_points_and_faces_in_one_line_and_writes_nothing(case, tmp_path, capsys):
    doc = _doc()
    BAD[case][0](doc)
    assert_solve_refuses(doc, tmp_path, "house.json", BAD[case][1], capsys)


def test_the_command_line_solves_the_house_and_prints_a_line_per_point(tmp_path, capsys):
    path = tmp_path / "house.json"
    path.write_text(json.dumps(_doc()))
    code = cli.main(["solve", str(path), "-o", str(tmp_path / "r.json")])
    _, summary = capsys.readouterr()
    assert code == 0
    lines = [line.strip() for line in summary.splitlines()]
    assert "3 photos, 1 box, 8 points, 5 faces, linear+bundle" in lines[0]
    assert sum(line.startswith("point ") for line in lines) == 8, summary
    assert "point pole_foot: (7.5 ± " in summary and "0 (fixed)) m" in summary
    assert json.loads((tmp_path / "r.json").read_text())["shapes"]["pole_top"]["position"][2] == pytest.approx(4.0)
