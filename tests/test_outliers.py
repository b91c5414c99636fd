"""Marks that do not fit the others, and priors the marks contradict (issue 21, section 3).

Each mark is tested against the noise of the other marks: its residual over the std its leverage leaves it,
with the noise estimated from the other marks (an externally studentized residual, F-distributed for good
marks with Gaussian noise), at a level of 1 % over all the marks of a project (Bonferroni) and 10 sigma at
least (real marks have heavier tails). Each fixable prior is freed one Gauss-Newton step from the solution and
the freed estimate's distance from the prior in its own std tested the same way (chi-square). Synthetic scenes
check the calibration of both on clean trials (their false-alarm rates) and that a mark or prior far off is
named; the York photos check the real cases of the issue. Tolerances are binomial bands over the trial count.
"""

from __future__ import annotations

import copy
import json
import math
import os

import numpy as np
import pytest
import scipy.stats

from bench import datasets as ds
from bench.doubt import moved_across, named_outliers, relabelled
from test_real_data import _need  # tests/, on sys.path through tests/conftest.py
from trapeze import core
from trapeze.core.solving import checks
from trapeze.core.solving import contradiction
from trapeze.core.solving import lines as lines_mod
from devkit import line_renders
from devkit import synthetic as syn
from trapeze.core.base.conventions import MARK_COV_FIELD
from trapeze.core.base.geometry import normalizer
from trapeze.core.solving.solver import _covariance, _jacobian, marking_sigma, mark_tests, solve_full


def _binomial_max(n: int, p: float, tail: float = 1e-3) -> int:
    """The largest count of events of chance p in n trials that is not improbable (upper tail `tail`)."""
    return int(scipy.stats.binom.isf(tail, n, p))


_outlier_warnings = named_outliers


def _prior_tests(sol):
    J = _jacobian(sol.bundle, sol.x)
    return contradiction.test_priors(sol.bundle, sol.x, J, _covariance(sol.bundle, J),
                                     lambda rss, dof: marking_sigma(rss, dof, 1.0)[0])


# --------------------------------------------------------------------------- the hat matrix


@pytest.mark.parametrize("scene", ["boxes", "lines", "street"])
def test_the_hat_blocks_are_the_blocks_of_the_hat_matrix(scene):
    """Through the covariance's Schur complement (a photo's block eliminated, or each line's parameter) the blocks
    are those of J (J^T J)^-1 J^T formed densely, and their traces add up to the number of parameters."""
    project = {"boxes": lambda: syn.box_scene(0, n_photos=3, n_boxes=2),
               "lines": lambda: syn.lines_scene(1, counts={"x": 25, "y": 25, "z": 25}),
               "street": lambda: syn.street_scene(0, n_photos=40, n_boxes=20)}[scene]().project(noise_px=0.5, rng=1)[0]
    sol = solve_full(project, uncertainty=False)
    J = _jacobian(sol.bundle, sol.x)
    cov = _covariance(sol.bundle, J)
    groups = [m.rows for m in sol.bundle.mark_rows()]
    H = cov.hat_blocks(J, groups)
    Jd = J.toarray() if hasattr(J, "toarray") else J
    full = Jd @ np.linalg.solve(Jd.T @ Jd, Jd.T)
    assert max(np.abs(h - full[np.ix_(g, g)]).max() for g, h in zip(groups, H)) < 1e-9
    assert sum(np.trace(h) for h in H) == pytest.approx(sol.bundle.layout.n, rel=1e-9)
    assert scene != "lines" or len(cov.elim) > 0  # the lines' parameters were eliminated


# --------------------------------------------------------------------------- clean marks: false alarms


def _clean_trials(n_trials: int, make):
    """Per trial, the p-values of its marks' tests."""
    out = []
    for trial in range(n_trials):
        sol = solve_full(make(trial))
        assert not _outlier_warnings(sol.result), sol.result.warnings
        out.append(mark_tests(sol.bundle, sol.x, None, None, sol.result)[1].p)
    return out


@pytest.mark.parametrize("kind", ["boxes", "lines"])
def test_the_normalised_residuals_of_clean_marks_are_calibrated(kind):
    """With clean marks (0.5 px of Gaussian noise) each mark's p-value is uniform: the share below 5 % and 1 % is
    within a binomial band (widened twofold for the marks of one trial sharing a fit); a project has any mark
    below 1 % / n (the Bonferroni level) in at most 1 % of the trials (within a binomial band); and no clean mark
    is ever named (10 sigma)."""
    n = 60 if kind == "boxes" else 40

    def make(trial):
        if kind == "boxes":
            return syn.box_scene(100 + trial, n_photos=3, n_boxes=2).project(noise_px=0.5, rng=trial)[0]
        sc = syn.lines_scene(200 + trial, counts={"x": 8, "y": 8, "z": 8}, priors={"principal_point": "center"})
        return sc.project(noise_px=0.5, rng=trial)[0]

    p = _clean_trials(n, make)
    every = np.concatenate(p)
    for level in (0.05, 0.01):
        share, spread = float(np.mean(every < level)), 2 * 4 * math.sqrt(level * (1 - level) / len(every))
        print(f"{kind}: {len(every)} marks, share below {level}: {share:.4f} (band {level - spread:.4f}-{level + spread:.4f})")
        assert abs(share - level) <= spread
    family = sum(bool(np.any(q < checks.OUTLIER_FALSE_ALARM / len(q))) for q in p)
    print(f"{kind}: {family} of {n} projects with a mark below the Bonferroni level")
    assert family <= _binomial_max(n, checks.OUTLIER_FALSE_ALARM)


# --------------------------------------------------------------------------- a mark far off


def _moved_corner():
    project, _ = syn.box_scene(3, n_photos=3, n_boxes=2).project(noise_px=0.3, rng=4)
    marks = project.shape("box1").marks["photo1"]
    label = sorted(marks)[2]
    marks[label] = marks[label] + np.array([6.0, -5.0])
    return project, f"corner {label} of 'box1' in photo 'photo1'"


def _moved_line_end():
    project, _ = syn.lines_scene(6, counts={"x": 6, "y": 6, "z": 6},
                                 priors={"principal_point": "center"}).project(noise_px=0.3, rng=2)
    project.shape("lines_y").marks["p0"][2] = moved_across(project.shape("lines_y").marks["p0"][2], 8.0)
    return project, "line 3 of 'lines_y' in photo 'p0'"


def _moved_point():
    project, _ = syn.house_scene(10).project(noise_px=0.3, rng=6)
    project.shape("ridge_e").marks["photo2"]["P"] += np.array([8.0, 4.0])
    return project, "the mark of 'ridge_e' in photo 'photo2'"


@pytest.mark.parametrize("case", [_moved_corner, _moved_line_end, _moved_point])
def test_a_mark_far_off_is_named_as_the_sidebar_names_it_with_the_advice_to_drop_it(case):
    project, name = case()
    result = core.solve(project)
    warned = _outlier_warnings(result)
    assert len(warned) == 1 and name in warned[0] and "drop it" in warned[0], result.warnings
    assert result.warnings[0] == warned[0]  # a wrong mark comes first: the other doubts may follow from it


def test_a_snapped_mark_far_off_is_named_with_its_miss_in_pixels():
    """A snapped mark (known to 0.1 px: its covariance) weighs ten clicks; moved 6 px, the warning gives the 6 px
    it misses by, not the 60 of its whitened residual."""
    project, name = _moved_corner()
    marks = project.shape("box1").marks["photo1"]
    label = name.split()[1]
    project.shape("box1").extra[MARK_COV_FIELD] = {"photo1": {lab: [0.01, 0.0, 0.01] for lab in marks}}
    warned = _outlier_warnings(core.solve(project))
    assert len(warned) == 1 and name in warned[0], warned
    miss = float(warned[0].split(f"corner {label} of 'box1' in photo 'photo1' is ")[1].split(" px")[0])
    assert 5.0 < miss < 9.0  # the 7.8 px it was moved, less what the fit gave it


def test_a_mark_twenty_sigma_off_is_named_in_nearly_every_trial():
    """A corner moved by 20 times the noise (0.5 px) is named in at least 95 % of 40 trials: its normalised
    residual is about 20 times the square root of one less its leverage, which for a corner seen in three photos
    (h up to 0.7) is 11 to 16."""
    named = 0
    for trial in range(40):
        project, _ = syn.box_scene(100 + trial, n_photos=3, n_boxes=2).project(noise_px=0.5, rng=trial)
        marks = project.shape("box0").marks["photo0"]
        label = sorted(marks)[trial % len(marks)]
        marks[label] = marks[label] + 10.0 * np.array([math.cos(trial), math.sin(trial)])
        warned = _outlier_warnings(core.solve(project))
        named += bool(warned) and f"corner {label} of 'box0' in photo 'photo0'" in warned[0]
    assert named >= 38


def test_a_given_marking_noise_judges_each_mark_by_a_chi_square():
    """With the caller's sigma the others' noise is not estimated: the test is against that sigma."""
    project, name = _moved_corner()
    sol = solve_full(project, sigma_px=0.3)
    tests = mark_tests(sol.bundle, sol.x, None, None, sol.result)[1]
    assert np.all(tests.others_px == 0.3)
    assert any(name in w for w in _outlier_warnings(sol.result))


# --------------------------------------------------------------------------- priors


def _priors_scene(seed, pp_offset=(0.0, 0.0), focal_factor=None, bc=90.0):
    """Three photos of two boxes, f 1126 px, the true principal point offset from the centre by `pp_offset`;
    priors: principal_point "center", and focal_px (times `focal_factor`) when given; box0's angle bc `bc`."""
    w, h = 1024, 768
    K = syn.K_matrix(1.1 * w, u0=w / 2 + pp_offset[0], v0=h / 2 + pp_offset[1])
    priors = {"principal_point": "center"}
    if focal_factor is not None:
        priors["focal_px"] = focal_factor * K[0, 0]
    sc = syn.box_scene(seed, n_photos=3, n_boxes=2, K=K, priors=priors)
    if bc != 90.0:
        old = sc.shapes[0]
        sc.shapes[0] = syn.Scene().add_box(old.id, tuple(old.params["lengths"].values()), angles_deg=(90.0, bc, 90.0),
                                           R=old.frame[0], origin=old.frame[1],
                                           known={"angles_deg": {"ab": 90.0, "bc": 90.0, "ca": 90.0}})
    return sc.project(noise_px=0.5, rng=seed)[0]


def test_true_priors_are_rarely_said_to_be_contradicted_and_their_distances_are_calibrated():
    """Clean trials with true priors (the centre, a known focal length, right angles): a prior is named in at
    most 1 % of them (a binomial band), and each freed estimate's squared distance from its prior in its own std
    has the mean of a chi-square (2 for the principal point, 1 for the others) within four standard errors."""
    n = 60
    flagged, d2 = 0, {}
    for trial in range(n):
        sol = solve_full(_priors_scene(600 + trial, focal_factor=1.0 if trial % 2 else None))
        tests = _prior_tests(sol)
        flagged += any(t.flagged for t in tests)
        for t in tests:
            d2.setdefault(t.prior, []).append(t.d**2)
    assert flagged <= _binomial_max(n, contradiction.ALPHA)
    assert set(d2) >= {"principal_point", "focal_px", "ab", "bc", "ca"}
    for prior, values in d2.items():
        k = 2 if prior == "principal_point" else 1
        mean, se = float(np.mean(values)), math.sqrt(2 * k / len(values))
        print(f"{prior}: mean d^2 {mean:.2f} over {len(values)} (chi-square {k}: {k} ± {4 * se:.2f})")
        assert abs(mean - k) <= 4 * se, prior


@pytest.mark.parametrize("wrong, words", [
    ({"pp_offset": (60.0, -45.0)}, "contradict principal_point \"center\" (512, 384)"),
    ({"focal_factor": 1.06}, "contradict focal_px"),
    ({"bc": 94.0}, "shape 'box0': the marks contradict its known angle bc"),
])
def test_a_prior_the_marks_contradict_is_named_with_what_they_say(wrong, words):
    result = core.solve(_priors_scene(5, **wrong))
    said = [w for w in result.warnings if "the marks contradict" in w]
    assert len(said) == 1 and words in said[0], result.warnings
    assert "freed, they put" in said[0] and "std from it" in said[0]


def test_a_prior_the_marks_do_not_measure_is_not_tested():
    """One photo of a rectangle needs the principal point at the centre: freed, nothing fixes it."""
    sc = syn.Scene()
    sc.add_body("cam", syn.K_matrix(1000.0, u0=512, v0=384), (1024, 768), principal_point="center")
    sc.add_trapezium("sheet", (0, 0, 0), (1, 0, 0), (0, 1, 0), 1.0, 1.0, 0.7, 90.0, known={"r": 1.0, "angle_deg": 90.0,
                                                                                            "t": 0.7})
    sc.add_photo("photo0", "cam", *syn.look_at((0.8, -1.6, 1.5), (0.5, 0.35, 0.0)))
    sol = solve_full(sc.project(noise_px=0.3, rng=1)[0])
    assert not [t for t in _prior_tests(sol) if t.prior == "principal_point"]


# --------------------------------------------------------------------------- the principal point's advice


def _long_lens(u0: float, f: float = 4000.0, seed: int = 2):
    """Three photos of a box from 14 m with a long lens (f = 4000 px) whose principal point is at u0, each
    camera turned so that the box is in the middle of its photo: nearly affine views, a loose principal point."""
    rng = np.random.default_rng(seed)
    sc = syn.Scene()
    sc.add_body("cam", syn.K_matrix(f, u0=u0, v0=384.0), (1024, 768), principal_point=None)
    sc.add_box("box", (1.2, 0.9, 0.7), origin=(-0.6, -0.45, 0.0))
    th = math.atan((512.0 - u0) / f)
    turn = np.array([[math.cos(th), 0, math.sin(th)], [0, 1, 0], [-math.sin(th), 0, math.cos(th)]])
    for j, az in enumerate((20.0, 50.0, 80.0)):
        a, el = math.radians(az + rng.uniform(-5, 5)), math.radians(25 + rng.uniform(-5, 5))
        C = 14.0 * np.array([math.cos(el) * math.cos(a), math.cos(el) * math.sin(a), math.sin(el)]) + [0, 0, 0.35]
        R, t = syn.look_at(C, (0.0, 0.0, 0.35))
        sc.add_photo(f"photo{j}", "cam", turn @ R, turn @ t)
    return sc.project(noise_px=0.5, rng=3)[0]


def test_a_free_principal_point_outside_the_photo_gets_the_advice_to_set_it_at_the_centre():
    """A long lens leaves the principal point loose; here the marks put it outside the photo (at -296 ± 107 px;
    it is at -300): the warning says so and advises "center" for a photo that is not cropped. Inside the photo
    and firmly placed (its std a fraction of the photo), it gets no such warning."""
    result = core.solve(_long_lens(-300.0))
    said = [w for w in result.warnings if "principal point" in w and "outside the photo" in w]
    assert len(said) == 1 and 'set principal_point to "center"' in said[0], result.warnings
    firm = core.solve(syn.box_scene(0, n_photos=3, n_boxes=2).project(noise_px=0.5, rng=1)[0])
    assert not [w for w in firm.warnings if "principal point" in w]


# --------------------------------------------------------------------------- a mislabelled line


def test_one_line_far_from_its_sets_vanishing_point_is_left_out_of_it():
    """A set of near-parallel lines with one line across them: least squares drags their point into the photo;
    left out, the point is the other lines' own."""
    sc = syn.lines_scene(3, counts={"x": 6, "y": 12, "z": 6})
    project, _ = sc.project(noise_px=0.3, rng=1)
    good = [np.asarray(p, float) for p in project.shape("lines_y").marks["p0"]]
    wrong = [np.asarray(p, float) for p in project.shape("lines_z").marks["p0"]][:1]
    N = normalizer((1024, 768))
    clean = lines_mod.vanishing_point(lines_mod.fit_lines(good), N)
    dirty = lines_mod.vanishing_point(lines_mod.fit_lines(good + wrong), N)
    assert abs(float(clean @ dirty)) == pytest.approx(1.0, abs=1e-12)  # the same point: the wrong line left out
    L = np.array([lines_mod.homogeneous_line(f, N) for f in lines_mod.fit_lines(good + wrong)])
    least_squares = np.linalg.eigh(L.T @ L)[1][:, 0]
    assert abs(float(clean @ least_squares)) < 1.0 - 1e-4  # which it was not, all lines in


@pytest.mark.parametrize("seed", [0, 3])
def test_a_mislabelled_line_is_named_and_its_solve_stays_short(seed):
    """One z line labelled y on a synthetic photo of 30 lines: it is named, and the linear start stands (the y
    point leaves the line out), so one refinement of a few evaluations finds the camera. Before, the dragged point
    left the linear method no camera and the sweep refined 19 starts, about 500 evaluations."""
    sc = syn.lines_scene(seed, counts={"x": 10, "y": 10, "z": 10})
    project, _ = sc.project(noise_px=0.3, rng=2)
    for s in project.shapes:  # named as a York photo's sets are
        s.id = {"lines_x": "p0_x", "lines_y": "p0_y", "lines_z": "p0_z"}[s.id]
    project, line = relabelled(project, "p0")
    result = core.solve(project)
    assert any(f"line {line} of 'p0_y' in photo 'p0'" in w for w in _outlier_warnings(result)), result.warnings
    assert result.method == "linear+bundle" and result.iterations <= 20


# --------------------------------------------------------------------------- York Urban


def _york(pid, pp):
    _need(ds.YORK)  # skips saying where it looked (fails where TRAPEZE_REQUIRE_SHARED_DATA is set)
    return ds.york_project([pid], principal_point=pp)


def test_york_a_line_end_moved_15_px_is_named_and_the_clean_photo_is_not():
    _need(ds.YORK)
    project = _york("P1080018", ds.york_reference()[:2, 2])
    assert not _outlier_warnings(core.solve(project))
    lines = project.shape("P1080018_y").marks["P1080018"]
    lines[4] = moved_across(lines[4], 15.0)
    warned = _outlier_warnings(core.solve(project))
    assert len(warned) == 1 and "line 5 of 'P1080018_y' in photo 'P1080018'" in warned[0], warned


def test_york_a_z_line_labelled_y_is_named_with_the_principal_points_advice():
    """The issue's case (principal point free, one z segment in the y set): the principal point ends outside
    the photo, loose; the warnings name the line and advise principal_point "center"."""
    project, line = relabelled(_york("P1080111", None), "P1080111")
    result = core.solve(project)
    assert any(f"line {line} of 'P1080111_y'" in w for w in _outlier_warnings(result)), result.warnings
    assert any('set principal_point to "center"' in w for w in result.warnings), result.warnings


#: How far the wrong principal point is put off the reference (px), in a random direction a photo.
YORK_PP_OFF_PX = 80.0
#: A photo is expected to name that prior when the offset is this many std of the freed estimate.
YORK_PP_OFF_STDS = 4.0


@pytest.fixture(scope="module")
def york_pp_tests():
    """Per York photo: (the true principal point's test, the test with it YORK_PP_OFF_PX off, the solver warned)."""
    _need(ds.YORK)
    ref = ds.york_reference()[:2, 2]
    rng = np.random.default_rng(0)
    out = []
    for pid in ds.york_ids((ds.YORK, ds.YORK_TRAIN) if ds.available(ds.YORK_TRAIN)[0] else (ds.YORK,)):
        a = rng.uniform(0.0, 2 * math.pi)
        row = []
        for off in (0.0, YORK_PP_OFF_PX):
            try:
                sol = solve_full(_york(pid, ref + off * np.array([math.cos(a), math.sin(a)])))
            except core.TrapezeError:
                row = None
                break
            t = next((t for t in _prior_tests(sol) if t.prior == "principal_point"), None)
            row.append((t, any("the marks contradict principal_point" in w for w in sol.result.warnings)))
        if row is not None and row[0][0] is not None:
            out.append((row, YORK_PP_OFF_PX * np.array([math.cos(a), math.sin(a)])))
    return out


def test_york_the_true_principal_point_is_rarely_said_to_be_contradicted(york_pp_tests):
    """Labelled York lines with the reference's principal point: the scene's own departure from orthogonal
    directions is in the freed estimate's std (`direction_noise`), so the test names it in about ALPHA of the
    photos (a binomial band; 25 of 54 without that term)."""
    warned = sum(row[0][1] for row, _ in york_pp_tests)
    assert len(york_pp_tests) >= 8
    assert warned <= max(_binomial_max(len(york_pp_tests), contradiction.ALPHA), 3), warned


def test_york_a_principal_point_80_px_off_is_named_at_least_as_often_as_its_std_says(york_pp_tests):
    """Put 80 px off (a random direction a photo), the prior is named at least as often as the freed estimate's
    covariance at the truth says: a photo is named with the chance a chi-square of 2 degrees of freedom and
    noncentrality o^T C^-1 o passes the 1 % bar; the count at least the lower binomial band of that mean
    (measured: named on 18 of 52, the std says 19.7). The
    freed principal point's std on York is tens of px in v0 and hundreds in u0 (far vanishing points): 80 px is
    under 4 std on every photo, so most photos cannot tell it."""
    bar = scipy.stats.chi2.isf(contradiction.ALPHA, 2)
    chance = [float(scipy.stats.ncx2.sf(bar, 2, o @ np.linalg.solve(row[0][0].cov, o))) for row, o in york_pp_tests]
    named = sum(row[1][1] for row, _ in york_pp_tests)
    n = len(york_pp_tests)
    print(f"80 px off: named on {named} of {n}; the std says {sum(chance):.1f}")
    assert sum(chance) >= 2
    assert named >= scipy.stats.binom.ppf(1e-3, n, float(np.mean(chance)))


# --------------------------------------------------------------------------- detected lines on renders


EXAMPLE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "examples", "synthetic")


def _render(name):
    """(image, its true K): the devkit's render (clean, or 3 px of noise) or an example's Cycles render."""
    if name.startswith("render"):
        K, R, t = line_renders.camera()
        return line_renders.render(K, R, t, **({"noise": 3.0, "seed": 2} if name == "render noisy" else {})), K
    Image = pytest.importorskip("PIL.Image")
    with open(os.path.join(EXAMPLE, "truth.json"), encoding="utf-8") as f:
        K = np.array(json.load(f)["photos"][name]["K"])
    return np.asarray(Image.open(os.path.join(EXAMPLE, "images", name + ".png")).convert("RGB")), K


@pytest.mark.parametrize("name", ["render", "render noisy", "front", "left", "right"])
def test_detected_lines_do_not_contradict_the_true_principal_point(name):
    """Detected on renders of known cameras and solved with the true principal point given: no warning that the
    marks contradict it (the scene's direction error is in the freed estimate's std; without it, 'left' was
    named at 9.5 std and 'right' at 5.1)."""
    img, K = _render(name)
    d = core.detect_lines(img, "p", principal_point=K[:2, 2])
    h, w = img.shape[:2]
    project = core.parse_project({
        "format": "trapeze.project", "version": 1, "photos": [{"id": "p", "size": [w, h], "camera": "c"}],
        "cameras": [{"id": "c", "skew": 0, "aspect": 1.0, "principal_point": [float(v) for v in K[:2, 2]],
                     "focal_px": None}], "shapes": d.sets})
    result = core.solve(project)
    assert not [x for x in result.warnings if "the marks contradict" in x], result.warnings
