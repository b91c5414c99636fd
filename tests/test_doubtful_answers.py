"""Issue 9, section 2: valid marks never refused, implausible answers never given silently.

Each test builds a synthetic scene whose truth is known and checks what the
user is told: the answer (within its reported uncertainty), a warning that
names the doubt, or a refusal that names what to check.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest

from trapeze import core
from trapeze.core.solving import checks
from devkit import synthetic as syn


def _z(value, truth, std):
    return (value - truth) / std


# --------------------------------------------------------------------------- loose, not implausible


def test_three_telephoto_photos_with_a_free_principal_point_are_solved_not_refused():
    """f = 20000 px (20 image sizes): the views are nearly affine and the principal point is loose. Every
    replica is solved; the focal length is within 3 reported std of the truth, and where the principal point
    lands outside the photo the warning says it is loose and how to firm it up."""
    for seed in range(8):
        K = syn.K_matrix(20000.0, u0=512, v0=384)
        proj, _ = syn.box_scene(seed, n_photos=3, K=K, distance=70.0).project(noise_px=0.5, rng=seed)
        r = core.solve(proj)
        p = r.photos["photo0"]
        assert abs(_z(p.K[0, 0], 20000.0, p.std["fu"])) < 3.0, seed
        outside = not (0 <= p.K[0, 2] <= 1024 and 0 <= p.K[1, 2] <= 768)
        if not (-1024 < p.K[0, 2] < 2048 and -768 < p.K[1, 2] < 1536):
            assert any("within its uncertainty" in w and 'principal_point to "center"' in w for w in r.warnings)
        assert outside or not any("principal point" in w for w in r.warnings)


# --------------------------------------------------------------------------- priors no camera has


def _box_with_skew(seed, skew):
    proj, truth = syn.box_scene(seed, n_photos=1).project(noise_px=0.5, rng=seed)
    proj.cameras[0].skew = skew
    return proj


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_an_absurd_skew_prior_is_never_answered_silently(seed):
    """`skew: 5000` gave f = -108 px with exit 0; `skew: 2000` f = 2e8 px. Now each is refused naming the
    skew, or answered with a warning that names it."""
    for skew in (5000.0, 2000.0):
        try:
            r = core.solve(_box_with_skew(seed, skew))
        except core.TrapezeError as e:
            assert f"skew {skew:g} px" in str(e)
            continue
        assert r.photos["photo0"].K[0, 0] > 0
        assert any(f"known skew {skew:g} px" in w for w in r.warnings), r.warnings


def test_a_negative_focal_length_is_refused():
    proj, _ = syn.box_scene(1, n_photos=1).project(noise_px=0.5, rng=1)
    r = core.solve(proj)
    r.photos["photo0"].K = r.photos["photo0"].K @ np.diag([-1.0, -1.0, 1.0])  # a mirrored camera
    problem = core.solving.solver.build_problem(proj)
    verdict = checks.camera_plausibility(r, problem, core.solving.solver._body_name)
    assert verdict.refusal and "mirrors the photo" in verdict.refusal


def test_an_implausible_focal_length_is_refused_unless_its_uncertainty_reaches_plausible_values():
    proj, _ = syn.box_scene(1, n_photos=1).project(noise_px=0.5, rng=1)
    problem = core.solving.solver.build_problem(proj)
    r = core.solve(proj)
    p = r.photos["photo0"]
    p.K = p.K.copy()
    p.K[0, 0] = p.K[1, 1] = 2e8
    p.std = dict(p.std, fu=1e6)
    assert "no real camera has" in checks.camera_plausibility(r, problem, core.solving.solver._body_name).refusal
    p.std = dict(p.std, fu=1e9)  # 2e8 +- 1e9 reaches 50 image sizes: loose, not impossible
    v = checks.camera_plausibility(r, problem, core.solving.solver._body_name)
    assert v.refusal is None and any("focal length" in w and "loosely" in w for w in v.warnings)


# --------------------------------------------------------------------------- marks that do not fit


def _two_box_project(seed):
    return syn.box_scene(seed, n_photos=2, n_boxes=2).project(noise_px=0.5, rng=seed)[0]


def _swap_first_and_last(proj):
    m = proj.shapes[0].marks["photo0"]
    labs = list(m)
    m[labs[0]], m[labs[-1]] = m[labs[-1]].copy(), m[labs[0]].copy()


def _to_left_border(proj):
    m = proj.shapes[0].marks["photo0"]
    lab = list(m)[1]
    m[lab] = np.array([0.5, m[lab][1]])


def _contradictory_lengths(proj):
    proj.shapes[0].lengths = {"a": 1.0, "b": 3.0}


def _one_mark_off(proj):
    m = proj.shapes[1].marks["photo1"]
    lab = list(m)[2]
    m[lab] = m[lab] + np.array([25.0, -10.0])


@pytest.mark.parametrize("spoil", [_swap_first_and_last, _to_left_border, _contradictory_lengths, _one_mark_off])
def test_marks_that_do_not_fit_are_warned_about_or_refused(spoil):
    """RMS errors of 17-72 px gave no warning. A spoiled mark or prior now gives a warning naming the worst
    mark, or a refusal; a clean project of the same scene gives neither."""
    told = 0
    for seed in range(3):
        proj = _two_box_project(seed)
        assert not any("do not fit" in w or "does not fit" in w for w in core.solve(proj).warnings)
        spoil(proj)
        try:
            r = core.solve(proj)
        except core.TrapezeError:
            told += 1
            continue
        if any("do not fit one consistent scene" in w or "one mark does not fit" in w for w in r.warnings):
            told += 1
    assert told == 3


def test_the_fit_warning_weighs_the_marking_noise_the_user_gives():
    """Clicks with 2 px of noise fit badly for a 1 px marking noise only if the user says 1 px: the chi-square
    test uses the given noise, and sloppy but honest clicks (sigma given as 2 px) raise nothing."""
    proj, _ = syn.box_scene(3, n_photos=3, n_boxes=2).project(noise_px=2.0, rng=3)
    assert not any("do not fit" in w for w in core.solve(proj, sigma_px=2.0).warnings)
    assert any("do not fit" in w for w in core.solve(proj, sigma_px=0.25).warnings)


# --------------------------------------------------------------------------- refusals in the right words


def test_the_refusal_without_refinement_reads_as_one_sentence():
    """The advice was sliced at a fixed offset ("solve with refinement, or marks, or add priors ...")."""
    for seed in range(10):
        proj, _ = syn.paper_simulation(seed).project(noise_px=0.5, rng=seed)
        try:
            core.solve(proj, refine=False)
        except core.UnderdeterminedError as e:
            assert "solve with refinement (without --no-refine), or check the marks, or add priors" in str(e)
            return
    pytest.fail("no replica needed the fallback")


def test_skew_prior_hints_lead_refusals():
    proj = _box_with_skew(0, 5000.0)
    with pytest.raises(core.TrapezeError, match=r"check the priors \((camera .cam.: )?skew 5000 px"):
        core.solve(proj)


def test_the_check_leaves_a_plausible_well_determined_camera_alone():
    for seed in range(4):
        proj, _ = syn.box_scene(seed, n_photos=2).project(noise_px=0.5, rng=seed)
        r = core.solve(proj)
        assert not [w for w in r.warnings if "camera" in w and ("loosely" in w or "skew" in w)], r.warnings


def test_copy_of_project_is_untouched_by_solving():
    proj = _two_box_project(0)
    before = copy.deepcopy(proj)
    core.solve(proj)
    assert core.project_to_dict(proj) == core.project_to_dict(before)


# --------------------------------------------------------------------------- sizes held that the photos fix


def test_a_held_size_that_the_photos_determine_is_released(monkeypatch):
    """Issue 9: a size held fixed that the photos determine over-constrained the fit silently (rms 3.2 px on
    exact marks, f +5.7 %). Whatever the placement holds, a held size is tested at the solution: if scaling
    that shape is not a free direction of the fit, it becomes a parameter again and the fit is redone."""
    from trapeze.core.solving import poses
    from trapeze.core.solving import solver

    proj, truth = syn.box_scene(4, n_photos=2, n_boxes=2).project()
    real_place = poses.place

    def place_holding_box1_too(problem, K):
        out = real_place(problem, K)
        model = out.models["box1"]
        if model.scale_is_free():  # hold box1 at a wrong size, as a wrong clustering would
            lengths = model.describe(out.x_shape["box1"])["lengths"]
            model.fix_scale(1.3 * lengths["a"])
            values = dict(zip(model.free, out.x_shape["box1"]))
            out.x_shape["box1"] = np.array([values.get(n, 1.0) for n in model.free])
            out.gauge_shapes.append("box1")
        return out

    monkeypatch.setattr(solver, "place", place_holding_box1_too)
    assert "box1" in place_holding_box1_too(solver.build_problem(proj), {"cam": truth.body_K["cam"]}).gauge_shapes
    r = core.solve(proj)
    assert r.rms_px < 1e-6
    assert np.abs(r.photos["photo0"].K - truth.body_K["cam"]).max() < 1e-6 * truth.body_K["cam"][0, 0]


def test_sizes_the_photos_leave_free_stay_held():
    """box1 is seen from one photo only: its size is as free as the world's scale. Both held sizes pass the
    test (scaling either is a free direction of the fit), nothing is released, and the fit is exact."""
    from trapeze.core.solving import solver
    from trapeze.core.solving.poses import place

    sc = syn.box_scene(4, n_photos=2, n_boxes=2)
    sc.shapes[1].corners = {"photo1": sc.visible_labels(sc.photos[1], sc.shapes[1])}
    proj, truth = sc.project()
    problem = solver.build_problem(proj)
    K = {"cam": truth.body_K["cam"]}
    placement = place(problem, K)
    bundle = solver.Bundle(problem, K, placement)
    x, _ = bundle.solve(bundle.x0())
    assert sorted(placement.gauge_shapes) == ["box0", "box1"]
    assert solver._held_sizes_the_photos_fix(bundle, x) == []
    r = core.solve(proj)
    assert r.rms_px < 1e-6


# --------------------------------------------------------------------------- little perspective


def _tiny_box_scene(seed, n_photos, distance=100.0):
    """A box about 10-25 px across: at 100 m a 1100 px lens shows almost no perspective."""
    rng = np.random.default_rng(seed)
    sc = syn.Scene()
    sc.add_body("cam", syn.K_matrix(1100.0, u0=512, v0=384), (1024, 768), principal_point="center")
    sc.add_box("box", rng.uniform(0.6, 1.6, 3), origin=(-0.5, -0.4, 0))
    for j in range(n_photos):
        R, t = syn.orbit_camera(rng, (0, 0, 0.4), distance)
        sc.add_photo(f"photo{j}", "cam", R, t)
    return sc


@pytest.mark.parametrize("n_photos", [1, 3])
def test_a_tiny_box_gives_a_focal_range_that_holds_the_truth(n_photos):
    """A 10-25 px box gave f = 110 against 1100 with a 10-13 % std. With the marking noise known (so that
    only the linearisation is on trial), f +- 2 std holds the truth in >= 85 % of the solved replicas; each
    widened std says so in a warning with the range; a refusal says the marks show no perspective."""
    inside, solved, widened = 0, 0, 0
    for seed in range(24):
        proj, _ = _tiny_box_scene(seed, n_photos).project(noise_px=0.5, rng=seed)
        try:
            r = core.solve(proj, sigma_px=0.5)
        except core.UnderdeterminedError as e:
            assert "no measurable perspective" in str(e) or "not fixed" in str(e)
            continue
        p = r.photos["photo0"]
        solved += 1
        inside += abs(p.K[0, 0] - 1100.0) <= 2 * p.std["fu"]
        widened += any("poorly determined" in w and "fits the marks about as well" in w for w in r.warnings)
    assert solved >= 16
    assert inside >= 0.85 * solved
    assert widened >= solved // 2  # the linear std alone is what was wrong


def test_the_profile_leaves_a_well_determined_focal_length_alone():
    for seed in range(3):
        proj, _ = syn.box_scene(seed, n_photos=2).project(noise_px=0.5, rng=seed)
        r = core.solve(proj, sigma_px=0.5)
        assert not any("poorly determined" in w for w in r.warnings)


def test_a_camera_turned_upside_down_is_the_same_camera():
    """Both focal lengths negative is the camera turned half a turn about its axis: the same image. The
    solution is reported with positive focal lengths and the half-turned rotation, and reprojects the same."""
    from trapeze.core.solving import solver
    from trapeze.core.solving.poses import place

    proj, truth = syn.box_scene(2, n_photos=2).project()
    problem = solver.build_problem(proj)
    K = {"cam": truth.body_K["cam"]}
    bundle = solver.Bundle(problem, K, place(problem, K))
    x, _ = bundle.solve(bundle.x0())
    o = bundle.layout.offsets[("body", "cam")]
    flipped = x.copy()
    flipped[o + bundle.layout.bodies[0].free.index("f")] *= -1
    for j, pid in enumerate(bundle.layout.photos):  # turn every photo half a turn: the same images
        op = bundle.layout.offsets[("photo", pid)]
        flipped[op : op + 3] = solver._HALF_TURN @ flipped[op : op + 3]
        bundle.R0_photo[j] = solver._HALF_TURN @ bundle.R0_photo[j]
    bundle._memo = None
    assert np.abs(bundle.residuals(flipped)).max() < 1e-6
    assert bundle.K(flipped, "cam")[0, 0] < 0
    back = solver._turn_negative_focal(bundle, flipped)
    assert bundle.K(back, "cam")[0, 0] > 0 and np.abs(bundle.residuals(back)).max() < 1e-6
    assert np.allclose(bundle.K(back, "cam"), truth.body_K["cam"], atol=1e-6 * 1100)
