"""Lines sets (kind "lines", issue 12): exact recovery, honest uncertainty, refusals, the file forms.

Scenes come from `synthetic.lines_scene`: known 3D lines along the world axes (and a direction of their
own, and a box's edges) projected through known cameras, 2 to 5 points along each segment. Without noise
every quantity is recovered to round-off (1e-6 asserted); with 0.5 px of noise the errors, divided by the
reported standard deviations, have an RMS near 1 (a chi-square band, as tests/test_statistics.py does for
corners).
"""

from __future__ import annotations

import copy
import json
import math

import numpy as np
import pytest
import scipy.stats

from cli_checks import assert_solve_refuses  # tests/cli_checks.py, on sys.path through tests/conftest.py
from trapeze import cli, core
from devkit import synthetic as syn
from trapeze.core.base.errors import DegenerateInputError, ProjectFormatError, UnderdeterminedError
from trapeze.core.solving.solver import solve_full

SIZE = (1024, 768)
K_OFF_CENTRE = syn.K_matrix(1000.0, u0=530.0, v0=370.0)

EXACT = {
    "one direction, focal and principal point known, one line of a second": dict(
        counts={"z": 3, "x": 1}, priors={"principal_point": "center", "focal_px": 1000.0}),
    "two directions, principal point centre": dict(counts={"x": 3, "y": 2}, priors={"principal_point": "center"}),
    "three directions, principal point free": dict(counts={"x": 3, "y": 3, "z": 3}, K=K_OFF_CENTRE,
                                                   priors={"principal_point": None}),
    "lines and a box in one photo": dict(counts={"x": 3, "y": 2, "c": 2}, box=True, K=K_OFF_CENTRE,
                                         priors={"principal_point": None}),
    "lines across three photos of one body, a direction of its own": dict(
        counts={"x": 3, "y": 3, "z": 2, None: 3}, n_photos=3, K=K_OFF_CENTRE, priors={"principal_point": None}),
}


@pytest.mark.parametrize("name", list(EXACT))
def test_noise_free_lines_give_every_quantity_to_round_off(name):
    sc = syn.lines_scene(3, **EXACT[name])
    project, truth = sc.project(noise_px=0.0)
    result = core.solve(project)
    assert result.rms_px < 1e-6
    for pid, ph in result.photos.items():
        assert np.abs(ph.K - truth.K[pid]).max() < 1e-6 * truth.K[pid][0, 0], pid
        assert np.abs(ph.R - truth.R[pid]).max() < 1e-6, pid
    for sid, lr in result.lines.items():
        assert np.abs(lr.direction - truth.directions[sid]).max() < 1e-6, sid
        assert set(lr.vanishing_points) == {pid for pid in project.shape(sid).marks}
    for sid, corners in truth.corners.items():  # the box of the mixed scene
        got = np.array([result.shapes[sid].corners[lab] for lab in core.BOX_LABELS])
        assert np.abs(got - corners).max() < 1e-6


def test_a_lines_only_group_is_at_the_first_photos_centre_with_the_sets_as_axes():
    sc = syn.lines_scene(5, counts={"x": 3, "y": 3}, n_photos=2, priors={"principal_point": "center"})
    project, truth = sc.project()
    result = core.solve(project)
    for pid in ("p0", "p1"):
        assert np.allclose(result.photos[pid].position, 0.0)  # lines measure no position
        assert result.photos[pid].position_std is None
    assert np.allclose(result.lines["lines_x"].direction, [1, 0, 0]) and np.allclose(result.photos["p0"].t, 0)
    # the third axis by the right-hand rule: the camera's rotation is a rotation, equal to the truth
    assert np.abs(result.photos["p1"].R - truth.R["p1"]).max() < 1e-6
    # p0's centre is the origin by choice; p1's is not measured, and the user is told
    assert [w for w in result.warnings if "position" in w] == [
        "photo 'p1': lines fix its rotation but not its position (it is put where photo 'p0' is): mark a box or "
        "trapezium in it and in 'p0' for a position"]


def test_a_photo_with_only_lines_beside_a_box_gets_its_rotation_and_a_warning_for_its_position():
    """p0 sees the box and the lines, p1 the lines only: the box places p0, the shared sets rotate p1 (exactly,
    without noise); p1 has no measured position (no std) and a warning says what to mark."""
    sc = syn.lines_scene(0, {"x": 4, "y": 4, "z": 4}, n_photos=2, box=True)
    project, truth = sc.project()
    project.shape("box").marks.pop("p1")
    result = core.solve(project)
    assert np.abs(result.photos["p1"].R - truth.R["p1"]).max() < 1e-6
    assert np.abs(result.photos["p0"].K - truth.K["p0"]).max() < 1e-6 * 1000.0
    assert result.photos["p1"].position_std is None and result.photos["p0"].position_std is not None
    assert any(w.startswith("photo 'p1': only lines place it") for w in result.warnings)


def test_the_vanishing_points_are_where_the_true_camera_sends_the_directions():
    sc = syn.lines_scene(3, **EXACT["three directions, principal point free"])
    project, truth = sc.project()
    result = core.solve(project)
    for axis, d in zip("xyz", np.eye(3)):
        v = truth.K["p0"] @ truth.R["p0"] @ d
        assert np.allclose(result.lines[f"lines_{axis}"].vanishing_points["p0"], v[:2] / v[2], atol=1e-6)


def test_residuals_are_perpendicular_distances_to_the_model_lines():
    """With noise, a point's residual vector (mark -> line) has the length of its signed distance and lands on
    the image line of its 3D line; the result keeps them under the labels i.j of the marks."""
    sc = syn.lines_scene(4, counts={"x": 3, "y": 3, "z": 3}, K=K_OFF_CENTRE, priors={"principal_point": None})
    project, _ = sc.project(noise_px=0.5, rng=3)
    sol = solve_full(project)
    lr = sol.result.lines["lines_y"]
    labels, uv = project.shape("lines_y").marked_points("p0")
    assert list(lr.residuals_px["p0"]) == labels
    vp = np.append(lr.vanishing_points["p0"], 1.0)
    for lab, m in zip(labels, uv):
        i, _ = (int(k) - 1 for k in lab.split("."))
        foot = m + lr.residuals_px["p0"][lab]
        n = lr.line_normals["p0"][i]
        # the foot lies on the line through the vanishing point with normal n
        assert abs(n @ (foot - vp[:2])) < 1e-6
        assert np.isclose(np.linalg.norm(lr.residuals_px["p0"][lab]), abs(lr.distances_px["p0"][i][int(lab[-1]) - 1]))
    assert 0.2 < sol.result.rms_px < 0.8


# --------------------------------------------------------------------------- noise: honest std


def _z_scores(counts, priors, n_trials, seed, K=None, sigma_known=True):
    z, errors = [], []
    for trial in range(n_trials):
        sc = syn.lines_scene(seed + trial, counts=counts, priors=priors, K=K)
        exact, truth = sc.project()
        project, _ = sc.project(noise_px=0.5, rng=1000 + trial)
        result = core.solve(project, sigma_px=0.5 if sigma_known else None)
        ph = result.photos["p0"]
        err = ph.K[0, 0] - truth.K["p0"][0, 0]
        errors.append(err)
        z.append(err / ph.std["fu"])
    return np.array(z), np.array(errors)


def _band(n, model=0.05, p=0.0027):
    return (math.sqrt(scipy.stats.chi2.ppf(p / 2, n) / n) - model, math.sqrt(scipy.stats.chi2.ppf(1 - p / 2, n) / n)
            + model)


@pytest.mark.parametrize("counts, priors, K, sigma_known", [
    ({"x": 4, "y": 4, "z": 4}, {"principal_point": None}, K_OFF_CENTRE, True),
    ({"x": 4, "y": 3}, {"principal_point": "center"}, None, False),
], ids=["three directions, sigma given", "two directions, sigma estimated"])
def test_with_half_a_pixel_of_noise_the_focal_std_is_honest(counts, priors, K, sigma_known):
    n = 120
    z, errors = _z_scores(counts, priors, n, 100, K=K, sigma_known=sigma_known)
    rms_z = float(np.sqrt(np.mean(z**2)))
    lo, hi = _band(n)
    print(f"RMS z {rms_z:.3f} (band {lo:.3f}-{hi:.3f}), RMS focal error {np.sqrt(np.mean(errors**2)):.2f} px")
    assert lo <= rms_z <= hi
    assert np.abs(z).max() < 5.0  # errors bounded by a few std


# --------------------------------------------------------------------------- the file forms


def test_a_lines_project_round_trips_through_its_file():
    sc = syn.lines_scene(3, **EXACT["lines and a box in one photo"])
    project, _ = sc.project(noise_px=0.3, rng=2)
    doc = core.project_to_dict(project)
    lines = next(s for s in doc["shapes"] if s["id"] == "edge_c")
    assert lines["direction"] == {"shape": "box", "edge": "c"}
    assert isinstance(lines["marks"]["p0"][0][0], list)  # [[[u, v], ...], ...]: lines of points
    again = core.parse_project(json.loads(json.dumps(doc)))
    for s in project.shapes:
        if s.kind == "lines":
            t = again.shape(s.id)
            assert t.direction == s.direction
            assert all(np.array_equal(a, b) for a, b in zip(t.marks["p0"], s.marks["p0"]))
    assert core.solve(again).rms_px == pytest.approx(core.solve(project).rms_px, rel=1e-9)


def test_the_result_file_keeps_directions_vanishing_points_and_signed_distances():
    sc = syn.lines_scene(4, counts={"x": 3, "y": 3, None: 2}, n_photos=2, priors={"principal_point": "center"})
    project, _ = sc.project(noise_px=0.5, rng=5)
    result = core.solve(project)
    d = json.loads(core.result_to_json(result))
    free = d["lines"]["free"]
    assert len(free["direction_std"]) == 3 and max(free["direction_std"]) > 0
    assert d["lines"]["lines_x"]["direction_std"] == [0.0, 0.0, 0.0]
    assert [len(x) for x in free["residuals_px"]["p1"]] == [len(line) for line in project.shape("free").marks["p1"]]
    back = core.result_from_dict(d)
    for sid, lr in result.lines.items():
        assert np.allclose(back.lines[sid].direction, lr.direction)
        for pid, res in lr.residuals_px.items():
            assert set(back.lines[sid].residuals_px[pid]) == set(res)
            for lab, r in res.items():
                assert np.allclose(back.lines[sid].residuals_px[pid][lab], r, atol=1e-12)
    text = "\n".join(core.io.summary.summary_lines(result, "m"))
    assert "lines free" in text and "lines lines_x" in text


# --------------------------------------------------------------------------- bad input


def _doc(counts=None, **kw):
    sc = syn.lines_scene(3, counts=counts or {"x": 3, "y": 2}, priors={"principal_point": "center"}, **kw)
    return json.loads(json.dumps(core.project_to_dict(sc.project()[0])))


def _set(doc, sid):
    return next(s for s in doc["shapes"] if s["id"] == sid)


def test_a_line_of_one_point_is_refused_naming_it():
    doc = _doc()
    _set(doc, "lines_y")["marks"]["p0"][1] = _set(doc, "lines_y")["marks"]["p0"][1][:1]
    with pytest.raises(ProjectFormatError, match=r"shapes\['lines_y'\]\.marks\['p0'\] line 2: expected a line of two or more"):
        core.parse_project(doc)


def test_coincident_points_on_a_line_are_refused():
    doc = _doc()
    line = _set(doc, "lines_x")["marks"]["p0"][0]
    line[1] = [line[0][0] + 0.3, line[0][1]]
    with pytest.raises(DegenerateInputError, match=r"points 1\.1 and 1\.2 are at the same point"):
        core.parse_project(doc)


def test_a_direction_naming_a_missing_shape_or_edge_is_refused():
    doc = _doc()
    _set(doc, "lines_x")["direction"] = {"shape": "roof", "edge": "a"}
    with pytest.raises(ProjectFormatError, match=r"direction\.shape: names 'roof', which is no shape"):
        core.parse_project(doc)
    doc = _doc(box=True, counts={"x": 2, "c": 2})
    _set(doc, "edge_c")["direction"]["edge"] = "X1X2"
    with pytest.raises(ProjectFormatError, match=r"not an edge of parallelepiped 'box'"):
        core.parse_project(doc)
    doc = _doc()
    _set(doc, "lines_x")["direction"] = "w"
    with pytest.raises(ProjectFormatError, match=r'direction: is "w"'):
        core.parse_project(doc)


def test_one_line_where_two_are_needed_names_the_line_to_add():
    doc = _doc(counts={"x": 3, "y": 1})  # principal point centre, focal free: y needs its vanishing point
    with pytest.raises(UnderdeterminedError, match=r"mark a second line for direction y"):
        core.solve(core.parse_project(doc))


def test_two_directions_with_the_principal_point_free_ask_for_a_third_or_the_centre():
    sc = syn.lines_scene(3, counts={"x": 3, "y": 3}, priors={"principal_point": None})
    with pytest.raises(UnderdeterminedError, match=r'mark a third direction or set principal_point "center"'):
        core.solve(sc.project()[0])


def test_one_direction_only_asks_for_a_second():
    sc = syn.lines_scene(3, counts={"z": 3}, priors={"principal_point": "center", "focal_px": 1000.0})
    with pytest.raises(UnderdeterminedError, match=r"mark lines of a second direction"):
        core.solve(sc.project()[0])


BAD = {
    "one line where two are needed": (lambda d: _set(d, "lines_y")["marks"]["p0"].__delitem__(slice(1, None)),
                                      "mark a second line for direction y"),
    "coincident points": (lambda d: _set(d, "lines_x")["marks"]["p0"][0].__setitem__(
        1, list(_set(d, "lines_x")["marks"]["p0"][0][0])), "are at the same point"),
    "a direction naming a missing shape": (lambda d: _set(d, "lines_x").__setitem__(
        "direction", {"shape": "roof", "edge": "a"}), "which is no shape"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_the_command_line_refuses_bad_lines_in_one_line_and_writes_nothing(case, tmp_path, capsys):
    doc = _doc()
    BAD[case][0](doc)
    assert_solve_refuses(doc, tmp_path, "lines.json", BAD[case][1], capsys)


def test_the_command_line_solves_a_lines_project(tmp_path, capsys):
    path = tmp_path / "lines.json"
    path.write_text(json.dumps(_doc()))
    out = tmp_path / "lines.result.json"
    assert cli.main(["solve", str(path), "-o", str(out)]) == 0
    result = core.load_result(str(out))
    assert result.photos["p0"].K[0, 0] == pytest.approx(1000.0, rel=1e-6)
    assert set(result.lines) == {"lines_x", "lines_y"}
    capsys.readouterr()


def test_a_warm_re_solve_of_lines_gives_the_same_answer():
    sc = syn.lines_scene(3, counts={"x": 4, "y": 3, "z": 3}, K=K_OFF_CENTRE, priors={"principal_point": None})
    project, _ = sc.project(noise_px=0.5, rng=8)
    cold = core.solve(project)
    moved = copy.deepcopy(project)
    moved.shape("lines_x").marks["p0"][0][0] += [0.4, -0.3]
    warm = core.solve(moved, warm_start=cold)
    again = core.solve(moved)
    assert warm.photos["p0"].K == pytest.approx(again.photos["p0"].K, rel=1e-7, abs=1e-6)


def test_a_misplaced_point_on_a_line_is_named_in_a_warning():
    sc = syn.lines_scene(3, counts={"x": 4, "y": 4, "z": 4}, K=K_OFF_CENTRE, priors={"principal_point": None})
    project, _ = sc.project(noise_px=0.3, rng=4)
    lines = project.shape("lines_x").marks["p0"]
    i = next(k for k, line in enumerate(lines) if len(line) >= 4)  # a middle point: the fit moves little
    line = lines[i]
    d = (line[-1] - line[0]) / np.linalg.norm(line[-1] - line[0])
    line[1] = line[1] + 30.0 * np.array([-d[1], d[0]])  # 30 px across the line
    result = core.solve(project)
    assert any(f"point {i + 1}.2 of 'lines_x' in photo 'p0'" in w for w in result.warnings), result.warnings


def test_a_result_file_with_a_broken_lines_entry_is_refused_naming_it():
    sc = syn.lines_scene(3, counts={"x": 3, "y": 2}, priors={"principal_point": "center"})
    d = json.loads(core.result_to_json(core.solve(sc.project(noise_px=0.3, rng=1)[0])))
    bad = copy.deepcopy(d)
    bad["lines"]["lines_x"]["direction"] = [1.0, None, 0.0]
    with pytest.raises(ProjectFormatError, match=r"lines\['lines_x'\]\.direction"):
        core.result_from_dict(bad)
    bad = copy.deepcopy(d)
    bad["lines"]["lines_y"]["line_normals"]["p0"] = bad["lines"]["lines_y"]["line_normals"]["p0"][:1]
    with pytest.raises(ProjectFormatError, match=r"lines\['lines_y'\]\.line_normals\['p0'\]"):
        core.result_from_dict(bad)


def test_the_marks_order_signs_the_axes_and_the_right_hand_rule_the_third():
    """Lines only, three axes: reversing z's lines changes nothing (z follows x and y by the right-hand rule);
    reversing x's turns the frame half a turn about y (x and z change sign)."""
    sc = syn.lines_scene(3, **EXACT["three directions, principal point free"])
    project, truth = sc.project()
    flipped_z = copy.deepcopy(project)
    flipped_z.shape("lines_z").marks["p0"] = [line[::-1] for line in flipped_z.shape("lines_z").marks["p0"]]
    assert np.abs(core.solve(flipped_z).photos["p0"].R - truth.R["p0"]).max() < 1e-6
    flipped_x = copy.deepcopy(project)
    flipped_x.shape("lines_x").marks["p0"] = [line[::-1] for line in flipped_x.shape("lines_x").marks["p0"]]
    got = core.solve(flipped_x)
    assert np.abs(got.photos["p0"].R - truth.R["p0"] @ np.diag([-1.0, 1.0, -1.0])).max() < 1e-6
    assert np.allclose(got.lines["lines_x"].direction, [1, 0, 0])


def test_a_direction_of_its_own_seen_in_two_photos_has_an_honest_std():
    """Two photos of one body, three axes and a direction of their own, 0.5 px, sigma given: each component
    of the unit direction's error over its reported std has an RMS near 1 (and no trial lands a half turn
    away: lines cannot tell a direction from its opposite, the rotation must not take the wrong one)."""
    z = []
    for trial in range(80):
        sc = syn.lines_scene(200 + trial, counts={"x": 3, "y": 3, "z": 3, None: 3}, n_photos=2, K=K_OFF_CENTRE,
                             priors={"principal_point": None})
        project, truth = sc.project(noise_px=0.5, rng=trial)
        lr = core.solve(project, sigma_px=0.5).lines["free"]
        z.append((lr.direction - truth.directions["free"]) / lr.direction_std)
    z = np.array(z)
    rms = np.sqrt((z**2).mean(axis=0))
    lo, hi = _band(len(z))
    print("RMS z of the direction's components", rms)
    assert np.all((lo <= rms) & (rms <= hi)), rms
    assert np.abs(z).max() < 5.0


def test_photos_that_share_only_a_body_calibrate_it_together():
    """Three photos, each with lines of two axes of its own (no set shared: three groups), one body with the
    principal point free: no photo alone fixes the camera (two directions need a known principal point), the
    three together do, exactly; each photo's rotation in its own frame."""
    sc = syn.lines_scene(6, counts={"x": 3, "y": 3}, n_photos=3, K=K_OFF_CENTRE, priors={"principal_point": None})
    shared = list(sc.line_sets)
    sc.line_sets = [syn.SynLines(f"{ls.id}_{p.id}", ls.direction, ls.d, ls.segments, [p.id])
                    for p in sc.photos for ls in shared]
    project, truth = sc.project()
    result = core.solve(project)
    assert len(result.groups) == 3
    for pid, ph in result.photos.items():
        assert np.abs(ph.K - K_OFF_CENTRE).max() < 1e-6 * 1000.0, pid
        assert np.abs(ph.R - truth.R[pid]).max() < 1e-6, pid
    alone = core.project_to_dict(project)
    alone["photos"] = alone["photos"][:1]
    alone["shapes"] = [s for s in alone["shapes"] if "p0" in s["marks"]]
    with pytest.raises(UnderdeterminedError, match=r'mark a third direction or set principal_point "center"'):
        core.solve(core.parse_project(alone))


# --------------------------------------------------------------------------- doubtful answers of lines (issue 12's loose ends)


def _fspy_two_vp(pp_mode, axes_index):
    """An exact fSpy 2-VP project (two segments a vanishing point, 0 residual dof), f = 900 px."""
    from bench import fspy_files as ff
    from bench.fspy_parity import AXES
    from trapeze.core.io import fspy

    axes = AXES[axes_index]
    kw = {"pp_mode": pp_mode} if pp_mode else {}
    K, R, t = ff.camera(axes=axes, pp=(540.0, 360.0) if pp_mode else (512.0, 384.0))
    data = ff.fspy_file(ff.Scene(K, R, t, SIZE, axes=axes), **kw)
    return fspy.import_fspy(fspy.read_fspy(data, "t.fspy"), "t.fspy", "t.png").document, K[0, 0]


def _closed_form_focal(doc, rng, sigma):
    """fSpy's 2-VP focal length from the document's two segments a direction, noise `sigma` on every end point
    (None where the vanishing points admit no real focal length)."""
    cam = doc["cameras"][0]
    pp = np.array(cam["principal_point"] if isinstance(cam["principal_point"], list) else [SIZE[0] / 2, SIZE[1] / 2])
    vps = []
    for s in doc["shapes"][:2]:
        (a0, a1), (b0, b1) = (np.array(line) + rng.normal(0, sigma, (2, 2)) for line in list(s["marks"].values())[0])
        x = np.cross(np.cross([*a0, 1], [*a1, 1]), np.cross([*b0, 1], [*b1, 1]))
        vps.append(x[:2] / x[2])
    f2 = -np.dot(vps[0] - pp, vps[1] - pp)
    return math.sqrt(f2) if f2 > 0 else None


@pytest.mark.parametrize("pp_mode,axes_index", [("Manual", 0), (None, 0)])
def test_an_exact_two_vanishing_point_focal_range_is_what_the_spread_of_noisy_marks_shows(pp_mode, axes_index):
    """Two segments a vanishing point, no redundancy, the a-priori 1 px: the profile likelihood's 95 % range
    is "anything above lo". Monte Carlo (1 px on every end point; the closed form, which is the exact fit these
    projects have): the fraction of focal lengths below lo is the 2.3 % a 2-sigma bound leaves out, and so
    many noisy photos admit no real focal length at all (f^2 < 0, a focal length beyond infinity) that no
    finite upper bound holds 95 %. The std is then the plausible lenses' reach (f + 2 std = 50 image sizes).
    (The walk once interpolated the bound linearly in the cost, giving lo = 844 px here against the 572 px
    of the profile, and a refit thrown into another basin stopped it at a false upper bound.)"""
    doc, f_true = _fspy_two_vp(pp_mode, axes_index)
    result = core.solve(core.parse_project(doc))
    f = result.photos["photo"].K[0, 0]
    assert f == pytest.approx(f_true, abs=1e-6)
    warning = next(w for w in result.warnings if "poorly determined" in w)
    lo = float(warning.split("anything above ")[1].split(" px")[0])
    assert result.photos["photo"].std["fu"] == pytest.approx((50 * SIZE[0] - f) / 2, rel=1e-9)
    rng = np.random.default_rng(7)
    n = 400
    fs = [_closed_form_focal(doc, rng, 1.0) for _ in range(n)]
    below = sum(x is not None and x < lo for x in fs)
    lo_band = scipy.stats.binom.ppf([0.001, 0.999], n, scipy.stats.norm.sf(2.0))
    assert lo_band[0] <= below <= lo_band[1], (below, lo_band, lo)
    unreal = sum(x is None for x in fs)
    assert unreal > scipy.stats.binom.ppf(0.999, n, 0.025), unreal  # beyond any finite 97.5 % upper bound


def test_a_noisy_three_photo_fit_that_falls_towards_a_camera_at_infinity_is_refused():
    """bench fspy parity, "3 photos of one body, 2 lines a VP", seed 9116: two of the three photos' vanishing
    points admit no real focal length (f^2 < 0 in fSpy's closed form), and together the cost falls all the
    way to the affine limit; the fit stopped at f = 5.4e5 px with a std of 9e10 px, which the plausibility
    check could only warn about. It is refused, saying what the marks do measure: a lower bound below the
    true 1000 px."""
    K = syn.K_matrix(1000.0, u0=512.0, v0=384.0)
    sc = syn.lines_scene(9116, K=K, priors={"principal_point": "center"}, counts={"x": 2, "y": 2}, n_photos=3)
    project, _ = sc.project(0.5, np.random.default_rng(9116))
    for shape in project.shapes:  # end points only, as fSpy's segments
        shape.marks = {pid: [line[[0, -1]] for line in lines] for pid, lines in shape.marks.items()}
    with pytest.raises(UnderdeterminedError, match="camera infinitely far away") as e:
        core.solve(project, sigma_px=0.5)
    assert float(str(e.value).split("above ")[1].split(" px")[0]) < 1000.0
    assert "give focal_px" in str(e.value) and "\n" not in str(e.value)


@pytest.mark.parametrize("axes_index", [0, 1])
def test_the_profile_of_a_third_vanishing_point_solve_takes_few_refits(axes_index, monkeypatch):
    """fSpy's FromThirdVanishingPoint mode (three directions, principal point free): refits started a
    doubling step away wandered off (a 600-evaluation refit each, 0.5-1 s a solve) and, towards long
    lenses, followed the principal point thousands of image sizes out. Steps are capped, a wandering refit
    is cut short and retried closer, and the walk stops where the principal point leaves the photo."""
    from trapeze.core.solving import profile

    evaluations = []
    real = profile.scipy.optimize.least_squares

    def counted(*a, **kw):
        res = real(*a, **kw)
        evaluations.append(res.nfev)
        return res

    monkeypatch.setattr(profile.scipy.optimize, "least_squares", counted)
    doc, f_true = _fspy_two_vp("FromThirdVanishingPoint", axes_index)
    result = core.solve(core.parse_project(doc))
    assert result.photos["photo"].K[0, 0] == pytest.approx(f_true, abs=1e-6)
    assert sum(evaluations) <= 400, evaluations


def test_a_misplaced_end_of_a_short_line_is_named_when_no_camera_fits():
    """Three directions, principal point free, three two-point lines a direction: 12 px at the end of the
    shortest line leaves no real camera for the three vanishing points. The degenerate best fit spreads the
    error over every line, so the refusal names the line the others' camera misses, not the focal length."""
    sc = syn.lines_scene(0, counts={"x": 3, "y": 3, "z": 3}, K=K_OFF_CENTRE, priors={"principal_point": None})
    project, _ = sc.project()
    for shape in project.shapes:
        shape.marks = {pid: [line[[0, -1]] for line in lines] for pid, lines in shape.marks.items()}
    lines = project.shape("lines_x").marks["p0"]
    assert min(np.linalg.norm(line[-1] - line[0]) for line in lines) == np.linalg.norm(lines[2][-1] - lines[2][0])
    named = 0
    for a in np.radians([30.0, 75.0, 160.0, 250.0, 300.0]):
        moved = copy.deepcopy(project)
        moved.shape("lines_x").marks["p0"][2][-1] += 12.0 * np.array([math.cos(a), math.sin(a)])
        try:
            core.solve(moved)
        except core.NoSolutionError as e:
            msg = str(e)
            assert "line 3 of 'lines_x' in photo 'p0'" in msg and "check that line's points" in msg, msg
            assert "leaves the focal length free" not in msg and "\n" not in msg
            named += 1
    assert named >= 2  # the directions that leave no real camera (the others solve, with a misfit warning)


@pytest.mark.parametrize("priors,free", [({"principal_point": "center"}, ("lines_x", "lines_y")),
                                         ({"principal_point": "center", "focal_px": 1000.0}, ("lines_x", "lines_y")),
                                         ({"principal_point": None}, ("lines_x", "lines_y")),
                                         ({"principal_point": "center"}, ("lines_y",))])
def test_lines_of_directions_of_their_own_ask_for_an_axis(priors, free):
    """Sets marked along the axes but given no axis (direction null): the refusal names the fix, setting a
    set's direction to x, y or z, not "mark lines of a second direction" (two are marked)."""
    sc = syn.lines_scene(3, counts={"x": 3, "y": 3}, priors=priors)
    project, _ = sc.project()
    for s in project.shapes:
        if s.id in free:
            s.direction = None
    with pytest.raises(UnderdeterminedError) as e:
        core.solve(project)
    msg = str(e.value)
    if len(free) == 2:
        assert 'set the direction of one set to "x", "y" or "z"' in msg, msg
    else:
        assert "set the direction of 'lines_y' to a second axis" in msg, msg
