"""The solver on seeded synthetic scenes: every case of the paper, exact without noise.

Without noise every recovered quantity must match the truth to 1e-6 relative
(the solver works in double precision; 1e-6 leaves room for the
conditioning of each scene). The truth from `devkit.synthetic` is expressed in
the format's frames, so results compare field by field.
"""

import json
import math

import numpy as np
import pytest

from trapeze import core
from devkit import synthetic as syn
from trapeze.core.base.geometry import normalizer
from devkit.oracles import omega_from_K
from trapeze.core.solving.invariants import COHEMLINE_LABELS, box_view_dlt, cohemline_M, planar_view
from trapeze.core.solving.problem import build_problem

EXACT = 1e-6


def assert_matches_truth(result, truth, tol=EXACT, shapes=True):
    assert set(result.photos) == set(truth.K)
    for pid, p in result.photos.items():
        K = truth.K[pid]
        assert np.abs(p.K - K).max() / K[0, 0] < tol, (pid, p.K, K)
        assert np.abs(p.R - truth.R[pid]).max() < tol, pid
        scale = max(1.0, np.linalg.norm(truth.t[pid]))
        assert np.abs(p.t - truth.t[pid]).max() / scale < tol, pid
    if shapes:
        for sid, s in result.shapes.items():
            P = s.points()  # in label order, like the truth
            T = truth.corners[sid]
            assert np.abs(P - T).max() / max(1.0, np.abs(T).max()) < tol, sid


# --------------------------------------------------------------------------- 1. trapezia (§1.2, §2.1)


def trapezium_invariants(omega: np.ndarray, view) -> tuple[float, float]:
    """The paper's similarity invariants t = |X1X3|/|X1X2| and theta (degrees) from omega.

    Eqs. (4) and (5), with the erratum of eq. (5) corrected: the angle is
    between X1->X3 and X1->X2, so the second factor is (q2 m2 - q1 m1). The
    solver reaches t and theta through the poses; this is the paper's route,
    an independent check of the same invariants.
    """
    a, b = view.v13, view.v12
    aa, bb, ab = a @ omega @ a, b @ omega @ b, a @ omega @ b
    t = float(np.sqrt(aa / bb))
    cos = ab / np.sqrt(aa * bb)
    return t, float(np.degrees(np.arccos(np.clip(cos, -1, 1))))


def test_trapezium_invariants_from_omega_use_the_corrected_eq_5():
    sc = syn.facade_scene(0, shapes=(("t", dict(r=0.55, t=0.9, angle_deg=70.0), {"r": 0.55}),))
    proj, truth = sc.project()
    obs = build_problem(proj).observations[0]
    N = obs.N
    m = np.column_stack([obs.uv, np.ones(4)]) @ N.T
    view = planar_view(m, 0.55)
    omega = omega_from_K(N @ truth.body_K["cam"])
    t, theta = trapezium_invariants(omega, view)
    assert t == pytest.approx(0.9, rel=1e-9) and theta == pytest.approx(70.0, rel=1e-9)
    # The printed eq. (5), with (r q2 m2 - q1 m1), gets the angle wrong when r != 1.
    q = np.linalg.solve(np.column_stack([-m[0], m[1], m[2]]), m[3])
    a, b = 0.55 * q[2] * m[2] - q[0] * m[0], 0.55 * q[1] * m[1] - q[0] * m[0]
    printed_cos_over_t = (a @ omega @ b) / (a @ omega @ a)
    assert abs(printed_cos_over_t * t - math.cos(math.radians(70.0))) > 0.05


TRAPEZIUM_CASES = {
    "right trapezium": (dict(r=0.6, t=0.8, angle_deg=90.0), {"r": 0.6, "angle_deg": 90}),
    "isosceles, known t": (dict(r=0.6, t=0.8, angle_deg=math.degrees(math.acos(0.2 / 0.8))), {"r": 0.6, "isosceles": True, "t": 0.8}),
    "known t and angle": (dict(r=0.7, t=0.9, angle_deg=65.0), {"r": 0.7, "t": 0.9, "angle_deg": 65}),
    "rectangle": (dict(r=1.0, t=0.7, angle_deg=90.0), {"r": 1, "angle_deg": 90}),
    "parallelogram, known t and angle": (dict(r=1.0, t=0.8, angle_deg=60.0), {"r": 1, "t": 0.8, "angle_deg": 60}),
    "rhombus, known angle": (dict(r=1.0, t=1.0, angle_deg=70.0), {"r": 1, "t": 1, "angle_deg": 70}),
    "square": (dict(r=1.0, t=1.0, angle_deg=90.0), {"r": 1, "t": 1, "angle_deg": 90}),
}


@pytest.mark.parametrize("refine", [False, True])
@pytest.mark.parametrize("case", list(TRAPEZIUM_CASES))
def test_one_trapezium_in_one_photo_calibrates_the_focal_length(case, refine):
    prm, known = TRAPEZIUM_CASES[case]
    sc = syn.facade_scene(11, shapes=(("t", prm, known),))
    proj, truth = sc.project()
    res = core.solve(proj, refine=refine)
    assert_matches_truth(res, truth)
    assert res.shapes["t"].t == pytest.approx(prm["t"], rel=EXACT)
    assert res.shapes["t"].angle_deg == pytest.approx(prm["angle_deg"], rel=EXACT)


@pytest.mark.parametrize("refine", [False, True])
def test_rectangles_in_three_photos_give_the_principal_point(refine):
    # Zhang-like: one right angle a photo, square pixels, zero skew; three photos fix f, u0, v0.
    sc = syn.facade_scene(1, n_photos=3, priors={"principal_point": None}, K=syn.K_matrix(1150.0, u0=530.0, v0=371.0))
    proj, truth = sc.project()
    assert_matches_truth(core.solve(proj, refine=refine), truth)


def test_a_square_in_two_photos_gives_the_principal_point():
    shapes = (("sq", dict(r=1.0, t=1.0, angle_deg=90.0), {"r": 1, "t": 1, "angle_deg": 90}),)
    sc = syn.facade_scene(2, n_photos=2, priors={"principal_point": None}, shapes=shapes, K=syn.K_matrix(1000.0, u0=500.0, v0=400.0))
    proj, truth = sc.project()
    assert_matches_truth(core.solve(proj, refine=False), truth)


def test_a_trapezium_with_only_quadratic_priors_is_solved_by_the_fallback():
    # A known angle alone is quadratic in omega: the linear method has nothing,
    # the focal sweep starts the bundle adjustment, which finds the solution.
    shapes = (("t", dict(r=0.8, t=0.9, angle_deg=72.0), {"r": 0.8, "angle_deg": 72}),)
    sc = syn.facade_scene(4, n_photos=2, shapes=shapes)
    proj, truth = sc.project()
    res = core.solve(proj)
    assert res.method == "sweep+bundle"
    assert_matches_truth(res, truth)


# --------------------------------------------------------------------------- 2. boxes (§1.3, §2.2)


def test_M_from_six_corners_by_the_paper_equals_the_dlt():
    proj, _ = syn.box_scene(0).project(visible_only=False)
    obs = build_problem(proj).observations[0]
    marks = proj.shapes[0].marks["photo0"]
    labels = list(COHEMLINE_LABELS)
    m = np.column_stack([np.array([marks[lab] for lab in labels]), np.ones(6)]) @ obs.N.T
    M_paper = cohemline_M(m)
    M_dlt = box_view_dlt(labels, m).M
    k = np.sum(M_paper * M_dlt) / np.sum(M_dlt * M_dlt)
    assert np.abs(M_paper - k * M_dlt).max() / np.abs(M_paper).max() < 1e-9


@pytest.mark.parametrize("refine", [False, True])
@pytest.mark.parametrize(
    "priors",
    [{"principal_point": "center"}, {"principal_point": None}, {"principal_point": None, "aspect": None}],
)
def test_one_photo_of_a_cuboid(priors, refine):
    K = syn.K_matrix(1100.0, 1100.0 * (1.07 if priors.get("aspect", 1) is None else 1.0), 530.0, 371.0)
    if priors["principal_point"] == "center":
        K = syn.K_matrix(1100.0, u0=512.0, v0=384.0)
    proj, truth = syn.box_scene(2, priors=priors, K=K).project()
    if priors.get("aspect", 1) is None:
        # three vanishing points give four equations on omega: not five
        with pytest.raises(core.UnderdeterminedError, match="aspect|focal|principal"):
            core.solve(proj, refine=refine)
        return
    assert_matches_truth(core.solve(proj, refine=refine), truth)


@pytest.mark.parametrize("refine", [False, True])
def test_photos_sharing_a_body_and_boxes(refine):
    proj, truth = syn.box_scene(5, n_photos=3, n_boxes=2, priors={"principal_point": None}).project()
    res = core.solve(proj, refine=refine)
    assert_matches_truth(res, truth)
    for sid in ("box0", "box1"):
        for n, v in truth.params[sid]["lengths"].items():
            assert res.shapes[sid].lengths[n] == pytest.approx(v, rel=EXACT)


def test_infinite_homographies_tie_photos_of_different_bodies():
    # Each photo its own body: the only link is the boxes (eq. 37 across bodies).
    proj, truth = syn.box_scene(8, n_photos=3, n_boxes=2, shared_body=False, priors={"principal_point": "center"}).project()
    assert_matches_truth(core.solve(proj, refine=False), truth)


def test_a_box_with_unknown_angles_is_self_calibrated_from_a_shared_body():
    # No prior on the box at all: the infinite homographies between photos of
    # one body (H^T w H = w) and the camera priors calibrate, then the box's
    # angles come out.
    sc = syn.Scene()
    K = syn.K_matrix(1000.0, u0=512, v0=384)
    sc.add_body("cam", K, (1024, 768), principal_point="center")
    sc.add_box("b", (1.0, 0.8, 0.6), angles_deg=(80.0, 75.0, 95.0), origin=(-0.5, -0.4, 0.0), known={})
    rng = np.random.default_rng(3)
    for j, az in enumerate((200.0, 250.0, 300.0)):
        R, t = syn.look_at(4.0 * np.array([math.cos(math.radians(az)), math.sin(math.radians(az)), 0.6]), (0, 0, 0.3))
        sc.add_photo(f"p{j}", "cam", R, t)
    proj, truth = sc.project()
    res = core.solve(proj)
    assert_matches_truth(res, truth)
    for k, v in (("ab", 80.0), ("bc", 75.0), ("ca", 95.0)):
        assert res.shapes["b"].angles_deg[k] == pytest.approx(v, rel=EXACT)
    del rng


def test_known_ratios_and_angles_other_than_right():
    known = {"angles_deg": {"ab": 90, "bc": 90, "ca": 90}, "ratios": {"b/a": None}}
    sc = syn.box_scene(6, priors={"principal_point": None, "aspect": None}, K=syn.K_matrix(1050.0, 1120.0, 520.0, 380.0))
    true = sc.shapes[0].params["lengths"]
    sc.shapes[0].known = {"angles_deg": {"ab": 90, "bc": 90, "ca": 90}, "ratios": {"b/a": true["b"] / true["a"]}}
    proj, truth = sc.project()
    assert_matches_truth(core.solve(proj, refine=False), truth)  # the ratio is the fifth equation
    del known


# --------------------------------------------------------------------------- 3. mixed projects


def _mixed_scene():
    """Two boxes, a window on box 0, two bodies, and a photo tied to the rest by its body only."""
    sc = syn.Scene()
    Ka, Kb = syn.K_matrix(1100.0, u0=512, v0=384), syn.K_matrix(800.0, u0=320, v0=240)
    sc.add_body("a", Ka, (1024, 768), principal_point="center")
    sc.add_body("b", Kb, (640, 480), principal_point="center")
    sc.add_box("house", (1.2, 0.9, 0.8), origin=(-1.4, -0.45, 0.0))
    sc.add_box("shed", (0.7, 0.6, 0.5), origin=(0.6, -0.3, 0.0))
    sc.add_trapezium("window", (-1.1, -0.45, 0.3), (1, 0, 0), (0, 0, 1), 0.4, 1.0, 0.8, 90.0, known={"r": 1, "angle_deg": 90})
    # a sign far away, seen by one photo of body a only
    sc.add_trapezium("sign", (10.0, 5.0, 0.5), (0, 1, 0), (0, 0, 1), 0.8, 1.0, 0.5, 90.0, known={"r": 1, "angle_deg": 90})
    sc.shapes[-1].corners = {"p3": None}
    for j, (az, body) in enumerate(((230.0, "a"), (270.0, "a"), (300.0, "b"))):
        R, t = syn.look_at(6.0 * np.array([math.cos(math.radians(az)), math.sin(math.radians(az)), 0.5]), (-0.3, 0, 0.3))
        sc.add_photo(f"p{j}", body, R, t)
        for s in sc.shapes[:3]:
            s.corners = (s.corners or {}) | {f"p{j}": None}
    R, t = syn.look_at((10.0 - 3.0, 5.0 + 0.7, 1.5), (10.0, 5.4, 0.7))
    sc.add_photo("p3", "a", R, t)
    return sc


def test_mixed_project_groups_bodies_and_frames():
    proj, truth = _mixed_scene().project()
    res = core.solve(proj)
    assert_matches_truth(res, truth)
    assert [g["frame"] for g in res.groups] == ["house", "sign"]
    assert res.photos["p3"].group == 1 and res.photos["p0"].group == 0
    assert any("share no shape" in w and "'p3'" in w and "'sign'" in w for w in res.warnings)
    # the window, seen in several photos, is placed in the house's frame
    assert res.shapes["window"].group == 0


def test_photos_tied_by_a_body_only_share_its_intrinsics_under_noise():
    proj, truth = _mixed_scene().project(noise_px=0.3, rng=4)
    res = core.solve(proj)
    assert np.array_equal(res.photos["p3"].K, res.photos["p0"].K)


# --------------------------------------------------------------------------- 4. frames and scale


def test_the_world_frame_follows_the_format():
    proj, _ = syn.box_scene(7, n_photos=2).project(noise_px=0.5, rng=1)
    res = core.solve(proj)
    c = res.shapes["box0"].corners
    a, b, cc = c["100"] - c["000"], c["010"] - c["000"], c["001"] - c["000"]
    assert np.allclose(c["000"], 0) and abs(a[1]) < 1e-12 and abs(a[2]) < 1e-12 and a[0] > 0
    assert abs(b[2]) < 1e-12 and cc[2] > 0
    assert np.linalg.norm(a) == pytest.approx(1.0)  # no known length: edge a is the unit
    proj, _ = syn.facade_scene(3).project(noise_px=0.5, rng=1)
    X = core.solve(proj).shapes["rect"].points()
    assert np.allclose(X[0], 0) and np.allclose(X[:, 1], 0, atol=1e-12) and X[1, 0] > 0 and X[2, 2] > 0
    assert np.linalg.norm(X[1] - X[0]) == pytest.approx(1.0)


def test_a_known_length_fixes_the_scale_in_units():
    sc = syn.box_scene(9, n_photos=2)
    true = sc.shapes[0].params["lengths"]
    sc.shapes[0].known = {"angles_deg": {"ab": 90, "bc": 90, "ca": 90}, "lengths": {"c": true["c"]}}
    proj, truth = sc.project()
    for refine in (False, True):
        res = core.solve(proj, refine=refine)
        assert_matches_truth(res, truth)
        for n in "abc":
            assert res.shapes["box0"].lengths[n] == pytest.approx(true[n], rel=EXACT)


def test_a_shape_seen_from_one_place_only_is_placed_with_a_warning():
    shapes = (("r1", dict(r=1, t=0.7, angle_deg=90), {"r": 1, "angle_deg": 90}), ("r2", dict(r=1, t=1.2, angle_deg=90), {"r": 1, "angle_deg": 90}))
    proj, truth = syn.facade_scene(5, shapes=shapes).project()
    res = core.solve(proj)
    assert_matches_truth(res, truth, shapes=False)
    assert any("'r2'" in w and "size is not fixed" in w for w in res.warnings)
    assert res.shapes["r2"].t == pytest.approx(1.2, rel=EXACT)  # its form is still exact


# --------------------------------------------------------------------------- 5, 6. refinement, uncertainty


def test_the_refinement_lowers_the_error_of_the_linear_start():
    errs = {False: [], True: []}
    for seed in range(8):
        proj, truth = syn.box_scene(seed, n_photos=3, n_boxes=2, priors={"principal_point": None}).project(noise_px=1.0, rng=seed)
        for refine in (False, True):
            f = core.solve(proj, refine=refine, uncertainty=False).photos["photo0"].K[0, 0]
            errs[refine].append(abs(f / truth.body_K["cam"][0, 0] - 1))
    assert np.sqrt(np.mean(np.square(errs[True]))) < 0.7 * np.sqrt(np.mean(np.square(errs[False])))


def test_noisy_paper_simulation_is_solved_or_refused_in_words():
    # The paper's minimal setting: four equations for four intrinsics. With
    # noise the linear omega is often not positive definite, and then no camera
    # fits exactly: the best fit may sit where the aspect is free. The solver
    # must then say which prior to add, never fail otherwise.
    outcomes = {"linear failed": 0, "solved": 0, "refused": 0}
    for seed in range(10):
        proj, truth = syn.paper_simulation(seed).project(noise_px=0.5, rng=seed)
        try:
            core.solve(proj, refine=False)
        except core.UnderdeterminedError:
            outcomes["linear failed"] += 1
        try:
            core.solve(proj)
            outcomes["solved"] += 1
        except core.NoSolutionError as e:
            # As many coordinates as unknowns and an indefinite linear omega: no camera fits, not "add priors".
            assert str(e).startswith("camera 'cam': no camera fits these marks")
            assert "as many coordinates as there are unknowns" in str(e) and "check the marks" in str(e)
            outcomes["refused"] += 1
        except core.UnderdeterminedError as e:
            assert str(e).startswith("camera 'cam': the linear estimate of omega is not positive definite")
            assert "add priors" in str(e)
            outcomes["refused"] += 1
    assert outcomes["linear failed"] >= 2 and outcomes["solved"] >= 5


def test_the_fallback_finds_the_solution_where_the_linear_method_has_none():
    # Known angles of 70, 80 and 100 degrees with no known ratio are quadratic
    # in omega: the linear method has no equation from the box, yet one photo
    # of it fixes the focal length. The focal sweep must find that solution.
    sc = syn.Scene()
    sc.add_body("cam", syn.K_matrix(1300.0, u0=512, v0=384), (1024, 768), principal_point="center")
    sc.add_box("b", (1.0, 0.8, 0.6), angles_deg=(70.0, 80.0, 100.0), origin=(-0.5, -0.4, 0.0),
               known={"angles_deg": {"ab": 70, "bc": 80, "ca": 100}})
    R, t = syn.look_at(4.5 * np.array([math.cos(math.radians(230)), math.sin(math.radians(230)), 0.6]), (0, 0, 0.3), roll_deg=3.0)
    sc.add_photo("p0", "cam", R, t)
    proj, truth = sc.project()
    res = core.solve(proj)
    assert res.method == "sweep+bundle"
    assert_matches_truth(res, truth)
    proj, truth = sc.project(noise_px=0.5, rng=1)
    res = core.solve(proj)
    f, std = res.photos["p0"].K[0, 0], res.photos["p0"].std["fu"]
    assert abs(f - 1300.0) < 5 * std and std < 0.05 * 1300.0


def test_std_is_reported_and_scales_with_the_noise():
    stds = []
    for sigma in (0.25, 1.0):
        proj, _ = syn.box_scene(3, n_photos=3, n_boxes=2, priors={"principal_point": None}).project(noise_px=sigma, rng=2)
        res = core.solve(proj, sigma_px=sigma)
        p = res.photos["photo0"]
        assert p.std["s"] == 0.0 and p.std["fu"] == p.std["fv"] > 0 and p.std["u0"] > 0
        assert all(v > 0 for v in res.shapes["box1"].std["lengths"].values())
        assert res.shapes["box0"].std["lengths"]["a"] == 0.0  # the unit of length
        stds.append(p.std["fu"])
    assert stds[1] / stds[0] == pytest.approx(4.0, rel=0.1)


def test_residuals_point_at_a_bad_mark():
    proj, _ = syn.box_scene(4, n_photos=3, n_boxes=2).project(noise_px=0.2, rng=0)
    proj.shapes[0].marks["photo1"]["100"] = proj.shapes[0].marks["photo1"]["100"] + np.array([12.0, -9.0])
    res = core.solve(proj)
    r = res.shapes["box0"].residuals_px["photo1"]
    size = {lab: np.linalg.norm(v) for lab, v in r.items()}
    # Least squares spreads an outlier over its neighbours (leverage), but it stands out.
    assert max(size, key=size.get) == "100" and size["100"] > 2 * np.median(list(size.values()))
    assert res.photos["photo1"].rms_px > 3 * res.photos["photo0"].rms_px


def test_a_warm_start_gives_the_same_solution():
    proj, _ = syn.box_scene(2, n_photos=2, n_boxes=2).project(noise_px=0.5, rng=3)
    cold = core.solve(proj)
    lab = next(iter(proj.shapes[1].marks["photo0"]))
    proj.shapes[1].marks["photo0"][lab] = proj.shapes[1].marks["photo0"][lab] + 0.8
    warm, again = core.solve(proj, warm_start=cold), core.solve(proj)
    for pid in again.photos:  # both converged to the same minimum (to the solver's tolerance)
        assert np.abs(warm.photos[pid].K - again.photos[pid].K).max() / again.photos[pid].K[0, 0] < 1e-8
        assert np.abs(warm.photos[pid].t - again.photos[pid].t).max() < 1e-7


def test_the_result_file_round_trips():
    proj, _ = _mixed_scene().project(noise_px=0.4, rng=2)
    res = core.solve(proj)
    d = json.loads(core.result_to_json(res))
    back = core.result_from_dict(d)
    assert back.warnings == res.warnings and back.groups == res.groups
    for pid in res.photos:
        assert np.array_equal(back.photos[pid].K, res.photos[pid].K) and back.photos[pid].std == res.photos[pid].std
    assert {s.kind for s in res.shapes.values()} == {"parallelepiped", "trapezium"}
    for sid, sr in res.shapes.items():
        assert back.shapes[sid].lengths == sr.lengths
        # in memory every kind is labelled; the file keeps its forms: a box's by label, a trapezium's a list X1..X4
        assert list(back.shapes[sid].corners) == list(sr.corners) == list(proj.shape(sid).labels())
        assert all(np.array_equal(back.shapes[sid].corners[lab], X) for lab, X in sr.corners.items())
        for pid, r in sr.residuals_px.items():
            assert list(r) == proj.shape(sid).marked_points(pid)[0]
            assert all(np.array_equal(back.shapes[sid].residuals_px[pid][lab], v) for lab, v in r.items())
            file_form = d["shapes"][sid]["residuals_px"][pid]
            if sr.kind == "trapezium":
                assert np.array_equal(np.array(file_form), np.array(list(r.values())))
                assert np.array_equal(np.array(d["shapes"][sid]["corners"]), sr.points())
            else:
                assert list(file_form) == list(r) and list(d["shapes"][sid]["corners"]) == list(core.BOX_LABELS)


def test_large_problems_take_the_sparse_path_and_agree_with_the_dense_one(monkeypatch):
    from trapeze.core.solving import bundle

    proj, truth = syn.street_scene(1, n_photos=12, n_boxes=6).project(noise_px=0.5, rng=1)
    dense = core.solve(proj)
    monkeypatch.setattr(bundle, "DENSE_LIMIT", 10)
    sparse = core.solve(proj)
    for pid in dense.photos:
        assert np.abs(dense.photos[pid].K - sparse.photos[pid].K).max() < 1e-6
        assert np.abs(dense.photos[pid].t - sparse.photos[pid].t).max() < 1e-7
    assert sparse.photos["photo3"].std["fu"] == pytest.approx(dense.photos["photo3"].std["fu"], rel=1e-6)
    del truth


def test_a_long_street_is_solved_exactly_and_with_noise():
    proj, truth = syn.street_scene(0, n_photos=60, n_boxes=30).project()
    assert_matches_truth(core.solve(proj, uncertainty=False), truth)
    proj, truth = syn.street_scene(0, n_photos=60, n_boxes=30, per_photo=4).project(noise_px=0.5, rng=0)
    res = core.solve(proj, uncertainty=False)
    assert abs(res.photos["photo0"].K[0, 0] / truth.body_K["cam"][0, 0] - 1) < 0.01


# --------------------------------------------------------------------------- degenerate inputs


def test_an_under_determined_project_names_what_to_add():
    proj, _ = syn.facade_scene(12, priors={"principal_point": None}).project()
    with pytest.raises(core.UnderdeterminedError, match=r"camera 'cam'.*(focal|principal).*principal_point|focal_px"):
        core.solve(proj)
    sc = syn.box_scene(1)
    sc.shapes[0].known = {}  # a box with no prior at all, one photo
    proj, _ = sc.project()
    with pytest.raises(core.UnderdeterminedError) as e:
        core.solve(proj)
    assert "shape 'box0'" in str(e.value) or "camera 'cam'" in str(e.value)


def test_nothing_marked_is_refused():
    proj, _ = syn.box_scene(1).project()
    proj.shapes[0].marks = {}
    with pytest.raises(core.UnderdeterminedError, match="nothing is marked"):
        core.solve(proj)


def test_a_trapezium_whose_corners_cannot_be_one_is_refused():
    proj, _ = syn.facade_scene(0).project()
    m = proj.shapes[0].marks["photo0"]
    proj.shapes[0].marks["photo0"] = {**m, "X3": m["X4"], "X4": m["X3"]}  # X3 and X4 swapped
    with pytest.raises(core.DegenerateInputError, match="order"):
        core.solve(proj)


def _edge_on_face_scene():
    sc = syn.Scene()
    sc.add_body("cam", syn.K_matrix(1000.0, u0=512, v0=384), (1024, 768), principal_point="center")
    sc.add_box("b", (1.0, 1.0, 1.0), origin=(-0.5, -0.5, -0.5))
    R, t = syn.look_at((3.0, -0.5, 2.0), (0.0, 0.0, 0.0))  # the camera lies in the plane y = -0.5 of face j=0
    sc.add_photo("p", "cam", R, t)
    return sc


def test_a_box_face_seen_edge_on_is_used_with_a_warning():
    """Issue 9: marks are data. Face j=0 projects onto one line, but the eight corners still fix the box's
    projective camera (a DLT over all of them): the solve is exact, with a warning naming the face."""
    sc = _edge_on_face_scene()
    sc.shapes[0].corners = {"p": list(core.BOX_LABELS)}
    proj, truth = sc.project(visible_only=False)
    proj = core.parse_project(core.project_to_dict(proj))
    assert any("edge-on" in w and "ac (j=0)" in w for w in proj.warnings), proj.warnings
    r = core.solve(proj)
    assert r.rms_px < 1e-6
    assert np.allclose(r.photos["p"].K, truth.K["p"], atol=1e-6 * 1000)
    assert any("edge-on" in w for w in r.warnings)


def test_noisy_photos_of_a_box_top_seen_at_a_grazing_angle_are_solved():
    """Issue 9: 18 of 120 noisy replicas of well-posed scenes were refused as "edge-on". A camera 0.05-0.4
    degrees above the box's top face sees it within a pixel of a line; every replica is read and solved."""
    rng = np.random.default_rng(5)
    grazing = 0
    for _ in range(12):
        sc = syn.Scene()
        sc.add_body("cam", syn.K_matrix(1100.0, u0=512, v0=384), (1024, 768), principal_point="center")
        sc.add_box("box", (1.0, 0.8, 0.6), origin=(-0.5, -0.4, 0))
        az, el = np.radians(rng.uniform(25, 65)), np.radians(rng.uniform(0.05, 0.4))
        target = np.array([0, 0, 0.6])
        R, t = syn.look_at(target + 4.0 * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)]), target)
        sc.add_photo("p", "cam", R, t)
        proj, _ = sc.project(noise_px=0.5, rng=rng)
        proj = core.parse_project(json.loads(json.dumps(core.project_to_dict(proj), default=lambda a: a.tolist())))
        grazing += any("edge-on" in w for w in proj.warnings)
        r = core.solve(proj)
        assert abs(r.photos["p"].K[0, 0] / 1100.0 - 1) < 0.2
    assert grazing >= 6  # the replicas do test what they say


def test_a_box_seen_only_by_one_face_edge_on_is_refused():
    """Four corners on one image line carry nothing about the face: refused, saying what to mark."""
    sc = _edge_on_face_scene()
    sc.shapes[0].corners = {"p": ["000", "100", "001", "101"]}  # face j=0 alone
    proj, _ = sc.project(visible_only=False)
    with pytest.raises(core.DegenerateInputError, match="edge-on.*six corners"):
        core.parse_project(core.project_to_dict(proj))


# --------------------------------------------------------------------------- co-hemline trapezia (§1.3)


def _cohemline_scene(priors):
    sc = syn.Scene()
    sc.add_body("cam", syn.K_matrix(1000.0, u0=530, v0=370), (1024, 768), **priors)
    sc.add_cohemline("ch", (1.2, 0.8, 0.7), angles_deg=(90, 90, 90), r1=0.6, r2=1.4, origin=(-0.6, -0.4, 0.0))
    for j, az in enumerate((215.0, 250.0, 290.0)):
        R, t = syn.look_at(4.0 * np.array([math.cos(math.radians(az)), math.sin(math.radians(az)), 0.5]), (0, 0, 0.3), roll_deg=3.0 * j - 3)
        sc.add_photo(f"p{j}", "cam", R, t)
    return sc


@pytest.mark.parametrize("refine", [False, True])
def test_cohemline_trapezia_calibrate_like_a_box(refine):
    # Eqs. (9)-(17): M(r1, r2) from the six points, its columns the edges; three
    # photos of one body with three right angles give omega with the principal point free.
    proj, truth = _cohemline_scene({"principal_point": None}).project()
    proj = core.parse_project(core.project_to_dict(proj))  # through the file format
    res = core.solve(proj, refine=refine)
    assert_matches_truth(res, truth)
    for n, v in truth.params["ch"]["lengths"].items():
        assert res.shapes["ch"].lengths[n] == pytest.approx(v, rel=EXACT)


def test_cohemline_marks_in_the_wrong_order_are_refused():
    proj, _ = _cohemline_scene({"principal_point": "center"}).project()
    d = core.project_to_dict(proj)
    m = d["shapes"][0]["marks"]["p0"]
    m[2], m[3] = m[3], m[2]
    with pytest.raises(core.DegenerateInputError, match="X1 X2 X4 X3"):
        core.parse_project(d)


# --------------------------------------------------------------------------- rigid clusters


def _rect_chain_scene():
    """Rectangles tying photos in a loop: A sees r1, r2, r3; B sees r2, r4; C sees r3, r4.

    r1 (the frame) is seen from A only, so the rest's size is free relative to
    it; but r2, r3, r4 are tied to one another through B and C. Placement
    meets both rules: A, the pivot of r2's cluster, counts in it; r4 joins the
    clusters of B and C, fixing their relative scale.
    """
    sc = syn.Scene()
    sc.add_body("cam", syn.K_matrix(1000.0, u0=512, v0=384), (1024, 768), principal_point="center")
    rect = {"r": 1, "angle_deg": 90}
    sc.add_trapezium("r1", (-2.0, 0.0, 0.0), (1, 0, 0), (0, 0, 1), 0.8, 1.0, 0.7, 90.0, known=rect)
    sc.add_trapezium("r2", (-0.6, 0.3, 0.0), (1, 0.2, 0), (0, 0, 1), 0.7, 1.0, 0.9, 90.0, known=rect)
    sc.add_trapezium("r3", (0.8, 0.0, 0.1), (0.9, -0.4, 0), (0, 0, 1), 0.9, 1.0, 0.6, 90.0, known=rect)
    sc.add_trapezium("r4", (0.2, 1.5, 0.2), (1, 0.5, 0), (0, 0.1, 1), 0.8, 1.0, 0.8, 90.0, known=rect)
    seen = {"A": ("r1", "r2", "r3"), "B": ("r2", "r4"), "C": ("r3", "r4")}
    views = {"A": ((-0.3, -6.0, 1.5), (-0.4, 0.2, 0.3)), "B": ((-2.5, -4.5, 1.8), (-0.2, 0.8, 0.4)), "C": ((3.0, -4.0, 1.2), (0.5, 0.7, 0.4))}
    for pid, (C, target) in views.items():
        R, t = syn.look_at(C, target, roll_deg=2.0)
        sc.add_photo(pid, "cam", R, t)
    for s in sc.shapes:
        s.corners = {pid: None for pid, ids in seen.items() if s.id in ids}
    return sc


def test_shapes_seen_from_two_rigid_clusters_are_placed_not_held():
    proj, truth = _rect_chain_scene().project()
    res = core.solve(proj)
    assert res.rms_px < 1e-6  # nothing over-constrained
    for pid, p in res.photos.items():
        assert np.abs(p.K - truth.K[pid]).max() / 1000.0 < EXACT
        assert np.abs(p.R - truth.R[pid]).max() < EXACT
    size = {s: np.linalg.norm(res.shapes[s].corners["X2"] - res.shapes[s].corners["X1"]) for s in ("r2", "r3", "r4")}
    true = {"r2": 0.7, "r3": 0.9, "r4": 0.8}
    for s in ("r3", "r4"):  # sizes relative to r2 are fixed by the loop A-B-C
        assert size[s] / size["r2"] == pytest.approx(true[s] / true["r2"], rel=EXACT)
    assert any("size is not fixed" in w and "'r2'" in w for w in res.warnings)


# --------------------------------------------------------------------------- sigma: residuals pooled with a prior


def _rss(result) -> float:
    total = 0.0
    for s in result.shapes.values():
        for r in s.residuals_px.values():
            vals = np.array(list(r.values()))
            total += float((vals**2).sum())
    return total


def _one_photo_cuboid(noise=0.5, seed=3):
    proj, truth = syn.box_scene(2, priors={"principal_point": None}).project(noise_px=noise, rng=seed)
    return proj, truth


def test_sigma_pools_the_residuals_with_the_a_priori_marking_noise():
    proj, _ = _one_photo_cuboid()
    res = core.solve(proj)
    assert res.dof == 3 and res.sigma_source == "prior+residuals" and res.sigma_prior_px == 1.0
    rss = _rss(res)
    assert res.sigma_residuals_px == pytest.approx(math.sqrt(rss / 3), rel=1e-9)
    assert res.sigma_px == pytest.approx(math.sqrt((1.0 + rss) / (1 + 3)), rel=1e-9)
    warning = [w for w in res.warnings if "residual degrees of freedom" in w]
    assert len(warning) == 1 and "only 3 residual degrees of freedom" in warning[0]
    assert "marking_sigma_px" in warning[0]
    # Every std is proportional to the sigma it was computed with.
    given = core.solve(proj, sigma_px=0.25)
    assert given.sigma_source == "given" and given.sigma_px == 0.25
    assert not any("residual degree" in w for w in given.warnings)
    ratio = res.sigma_px / 0.25
    assert res.photos["photo0"].std["fu"] == pytest.approx(ratio * given.photos["photo0"].std["fu"], rel=1e-9)
    assert res.shapes["box0"].std["lengths"]["b"] == pytest.approx(ratio * given.shapes["box0"].std["lengths"]["b"],
                                                                   rel=1e-9)


def test_the_project_sets_the_a_priori_marking_noise():
    proj, _ = _one_photo_cuboid()
    d = core.project_to_dict(proj)
    d["marking_sigma_px"] = 3.0
    proj3 = core.parse_project(d)
    assert proj3.marking_sigma_px == 3.0
    assert core.project_to_dict(proj3)["marking_sigma_px"] == 3.0  # written back
    res = core.solve(proj3)
    assert res.sigma_prior_px == 3.0
    assert res.sigma_px == pytest.approx(math.sqrt((9.0 + _rss(res)) / 4), rel=1e-9)
    assert "3 px" in next(w for w in res.warnings if "residual degrees" in w)


def test_an_old_project_without_the_field_stays_valid_and_is_written_as_it_was():
    proj, _ = _one_photo_cuboid()
    d = core.project_to_dict(proj)
    assert "marking_sigma_px" not in d
    again = core.parse_project(d)
    assert again.marking_sigma_px is None and not again.warnings


@pytest.mark.parametrize("value", [0, -1.0, 0.001, 1e3, "1", True, [1.0], float("inf")])
def test_a_bad_marking_noise_is_refused_in_one_line(value):
    proj, _ = _one_photo_cuboid()
    d = core.project_to_dict(proj)
    d["marking_sigma_px"] = value
    with pytest.raises(core.ProjectFormatError) as e:
        core.parse_project(d)
    msg = str(e.value)
    assert "marking_sigma_px" in msg and "\n" not in msg


def test_without_redundancy_the_std_rest_on_the_prior_and_say_so():
    shapes = (("rect", dict(r=1.0, t=0.7, angle_deg=90.0), {"r": 1.0, "angle_deg": 90.0}),)
    proj, truth = syn.facade_scene(2, n_photos=1, shapes=shapes).project(noise_px=0.5, rng=1)
    res = core.solve(proj)
    assert res.dof == 0 and res.sigma_source == "prior" and res.sigma_px == 1.0 and res.sigma_residuals_px is None
    std = res.photos["photo0"].std["fu"]
    assert std > 0
    assert any("no redundancy" in w and "assume" in w for w in res.warnings)
    d = core.project_to_dict(proj)
    d["marking_sigma_px"] = 2.0
    res2 = core.solve(core.parse_project(d))
    widened = [any("poorly determined" in w for w in r.warnings) for r in (res, res2)]
    if not any(widened):
        assert res2.photos["photo0"].std["fu"] == pytest.approx(2.0 * std, rel=1e-9)
    else:  # the profile likelihood's range grows faster than sigma where the cost is not quadratic
        assert res2.photos["photo0"].std["fu"] >= 2.0 * std * (1 - 1e-9)
    # The std is what sigma = 1 px gives: the solve with that sigma known reports the same.
    assert core.solve(proj, sigma_px=1.0).photos["photo0"].std["fu"] == pytest.approx(std, rel=1e-12)


def test_many_residual_degrees_of_freedom_follow_the_residuals_without_a_warning():
    proj, _ = syn.box_scene(5, n_photos=3, n_boxes=2, priors={"principal_point": None}).project(noise_px=0.5, rng=4)
    res = core.solve(proj)
    d, s = res.dof, res.sigma_residuals_px
    assert d >= 40
    assert not any("residual degree" in w or "no redundancy" in w for w in res.warnings)
    assert res.sigma_px == pytest.approx(math.sqrt((1.0 + d * s**2) / (1 + d)), rel=1e-9)
    # the prior moves sigma by (1 - s^2) / (2 s^2 (1 + d)) relative: 3 % here, at s ~ 0.5 px
    assert res.sigma_px == pytest.approx(s, rel=0.05)


def test_the_sigma_fields_round_trip_and_old_results_still_read():
    proj, _ = _one_photo_cuboid()
    res = core.solve(proj)
    d = json.loads(core.result_to_json(res))
    assert {d[k] for k in ("sigma_source",)} == {"prior+residuals"}
    back = core.result_from_dict(d)
    for k in ("dof", "sigma_px", "sigma_source", "sigma_residuals_px", "sigma_prior_px"):
        assert getattr(back, k) == getattr(res, k), k
    for k in ("sigma_source", "sigma_residuals_px", "sigma_prior_px"):
        del d[k]
    old = core.result_from_dict(d)
    assert old.sigma_source is None and old.sigma_px == res.sigma_px
    assert "from the residuals" in core.model.result_model.describe_sigma(old)


def test_the_command_line_summary_shows_the_dof_and_the_warning(tmp_path, capsys):
    from trapeze import cli

    proj, _ = _one_photo_cuboid()
    path = tmp_path / "box.json"
    path.write_text(json.dumps(core.project_to_dict(proj)))
    assert cli.main(["solve", str(path), "-o", str(tmp_path / "box.result.json")]) == 0
    err = capsys.readouterr().err.splitlines()
    assert "; 3 residual dof, marking noise " in err[0] and "pooled with the a-priori 1 px" in err[0]
    assert any(line.startswith("  warning: only 3 residual degrees of freedom") for line in err)
    saved = json.loads((tmp_path / "box.result.json").read_text())
    assert saved["dof"] == 3 and saved["sigma_source"] == "prior+residuals"
    assert any("residual degrees of freedom" in w for w in saved["warnings"])
