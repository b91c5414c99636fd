"""Snapped marks weighted by their covariance in the bundle (core.solving.mark_weights, issue 14).

A synthetic scene with known cameras where some marks are "snapped" (a
small, anisotropic covariance in ``mark_cov_px2``, noise drawn from it) and
the others clicked (1 px per coordinate, the default a-priori marking noise):
the reported std stay honest, weighting beats ignoring the covariances, a
project without covariances solves exactly as before, and the residuals
reported stay in pixels.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from trapeze import core
from trapeze.core.solving import mark_weights
from devkit import synthetic as syn
from trapeze.core.solving.checks import fit_quality
from trapeze.core.base.conventions import MARK_COV_FIELD
from trapeze.core.solving.solver import solve_full

CLICK_SIGMA_PX = 1.0  # the default a-priori marking noise: the clicked marks are exactly that noisy
TRIALS = 60


def random_cov(rng) -> np.ndarray:
    """A snapped mark's covariance: std 0.05-0.3 px along a random direction, 1-3 times less across it."""
    a = rng.uniform(0, math.pi)
    major = rng.uniform(0.05, 0.3)
    minor = major / rng.uniform(1.0, 3.0)
    e = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    return e @ np.diag([major**2, minor**2]) @ e.T


def noisy(project, rng, snapped_fraction=0.5, snapped=None):
    """A copy of the noise-free `project` with its marks moved: snapped ones by their covariance (recorded),
    clicked ones by CLICK_SIGMA_PX. A mark is snapped with probability `snapped_fraction`, or where
    `snapped(shape)` says so when given (it may draw from `rng` itself)."""
    out = copy.deepcopy(project)
    for shape in out.shapes:
        covs = {}
        for pid, marks in shape.marks.items():
            for lab in marks:
                if snapped(shape) if snapped is not None else rng.uniform() < snapped_fraction:
                    C = random_cov(rng)
                    marks[lab] = marks[lab] + np.linalg.cholesky(C) @ rng.normal(size=2)
                    covs.setdefault(pid, {})[lab] = [float(C[0, 0]), float(C[0, 1]), float(C[1, 1])]
                else:
                    marks[lab] = marks[lab] + CLICK_SIGMA_PX * rng.normal(size=2)
        if covs:
            shape.extra[MARK_COV_FIELD] = covs
    return out


def without_covariances(project):
    out = copy.deepcopy(project)
    for shape in out.shapes:
        shape.extra.pop(MARK_COV_FIELD, None)
    return out


@pytest.fixture(scope="module")
def trials():
    """(z of fu, |error| of fu weighted, |error| of fu unweighted) over TRIALS noisy copies of a two-photo box."""
    scene = syn.box_scene(3, n_photos=2, n_boxes=1)
    project, truth = scene.project()
    f_true = truth.K["photo0"][0, 0]
    rng = np.random.default_rng(21)
    z, err_w, err_u = [], [], []
    for _ in range(TRIALS):
        p = noisy(project, rng)
        r = core.solve(p)
        f, s = r.photos["photo0"].K[0, 0], r.photos["photo0"].std["fu"]
        z.append((f - f_true) / s)
        err_w.append(abs(f - f_true))
        err_u.append(abs(core.solve(without_covariances(p), uncertainty=False).photos["photo0"].K[0, 0] - f_true))
    return np.array(z), np.array(err_w), np.array(err_u)


def test_std_stay_honest_with_snapped_and_clicked_marks(trials):
    """RMS(error / std) of the focal length is 1 within what TRIALS trials allow (chi-square, p about 0.3 %)."""
    z, _, _ = trials
    rms = float(np.sqrt(np.mean(z**2)))
    lo, hi = math.sqrt(1 - 3 * math.sqrt(2 / TRIALS)), math.sqrt(1 + 3 * math.sqrt(2 / TRIALS))
    assert lo <= rms <= hi, (rms, lo, hi)


def test_weighting_lowers_the_focal_error(trials):
    """The same marks without their covariances (all at the clicks' 1 px) give a worse focal length (measured:
    RMS 10.8 px against 14.3 px of f = 1126 px; the clicked half still fixes what the snapped half leaves)."""
    _, err_w, err_u = trials
    assert np.sqrt(np.mean(err_w**2)) < 0.85 * np.sqrt(np.mean(err_u**2)), (err_w.mean(), err_u.mean())


def test_a_project_without_covariances_solves_as_before():
    """No covariance anywhere: no weights (bit for bit the unweighted solve); a covariance of sigma0^2 I: the same
    solution, as it is a clicked mark's own."""
    scene = syn.box_scene(4, n_photos=2, n_boxes=1)
    project, _ = scene.project()
    rng = np.random.default_rng(2)
    p = noisy(project, rng, snapped_fraction=0.0)
    sol = solve_full(p)
    assert sol.bundle.W is None and sol.bundle.line_w is None
    same = copy.deepcopy(p)
    sigma0 = mark_weights.scale_px(same)
    shape = same.shapes[0]
    shape.extra[MARK_COV_FIELD] = {pid: {lab: [sigma0**2, 0.0, sigma0**2] for lab in marks}
                                   for pid, marks in shape.marks.items()}
    r0, r1 = sol.result, core.solve(same)
    for pid in r0.photos:
        assert np.allclose(r1.photos[pid].K, r0.photos[pid].K, rtol=1e-9, atol=1e-9)
        assert r1.photos[pid].std["fu"] == pytest.approx(r0.photos[pid].std["fu"], rel=1e-6)
    assert r1.sigma_px == pytest.approx(r0.sigma_px, rel=1e-9)


def test_residuals_stay_in_pixels_and_the_noise_is_of_the_whitened_ones():
    """The reported residuals are marked minus solved, in pixels; sigma_residuals_px is the whitened RSS's."""
    scene = syn.box_scene(5, n_photos=2, n_boxes=1)
    project, _ = scene.project()
    p = noisy(project, np.random.default_rng(8))
    sol = solve_full(p)
    uv = sol.bundle.project_marks(sol.x)
    for o, sl in zip(sol.bundle.observations, sol.bundle.obs_slices):
        got = sol.result.shapes[o.shape.id].residuals_px[o.photo.id]
        assert np.allclose(np.array([got[lab] for lab in o.labels]), uv[sl] - o.uv)
    w = sol.bundle.residuals(sol.x)
    assert sol.result.sigma_residuals_px == pytest.approx(math.sqrt(w @ w / sol.result.dof))
    # A snapped mark's whitened residual is its pixel residual over its std (sigma0 = 1 px).
    shape = p.shapes[0]
    pid, covs = next(iter(shape.extra[MARK_COV_FIELD].items()))
    lab, c = next(iter(covs.items()))
    C = np.array([[c[0], c[1]], [c[1], c[2]]])
    r = sol.result.shapes[shape.id].residuals_px[pid][lab]
    white = mark_weights.whitened(shape.kind, C, r, 1.0)
    assert white @ white == pytest.approx(r @ np.linalg.solve(C, r))


def test_the_fit_is_judged_by_the_whitened_residuals():
    """Marks scattered by 0.5 px fit 1 px clicks well; claimed as snapped to 0.05 px they do not fit (the check
    sees them as 10 clicked pixels each, and names the worst in pixels, as snapped)."""
    scene = syn.box_scene(6, n_photos=3, n_boxes=1)
    project, _ = scene.project()
    rng = np.random.default_rng(4)
    p = copy.deepcopy(project)
    for shape in p.shapes:
        for marks in shape.marks.values():
            for lab in marks:
                marks[lab] = marks[lab] + 0.5 * rng.normal(size=2)
    clicked = core.solve(p)
    assert not fit_quality(clicked, 1.0, p) and not any("fit" in w for w in clicked.warnings), clicked.warnings
    for shape in p.shapes:
        shape.extra[MARK_COV_FIELD] = {pid: {lab: [0.0025, 0.0, 0.0025] for lab in marks}
                                       for pid, marks in shape.marks.items()}
    snapped = core.solve(p)
    misfit = [w for w in snapped.warnings if "do not fit one consistent scene" in w]
    assert misfit and "(snapped, known to 0.05 px)" in misfit[0], snapped.warnings
    # The same result judged without the project (every mark a click) passes: the weights make the difference.
    assert not fit_quality(snapped, 1.0)


def test_snapped_box_marks_beside_points_keep_the_house_exact():
    """Points' marks follow the corners' rows in the bundle: weighting the box's snapped marks must still
    line the rows up (points unweighted, as clicked marks), and the noise-free house stays exact."""
    from trapeze.core.model.project_model import Parallelepiped

    project, truth = syn.house_scene(0).project(noise_px=0.0)
    rng = np.random.default_rng(3)
    for shape in project.shapes:
        if isinstance(shape, Parallelepiped):
            shape.extra[MARK_COV_FIELD] = {
                pid: {lab: [float(v) for v in random_cov(rng)[[0, 0, 1], [0, 1, 1]]] for lab in marks}
                for pid, marks in shape.marks.items()}
    assert any(MARK_COV_FIELD in s.extra for s in project.shapes)
    result = core.solve(project)
    for pid, ph in result.photos.items():
        assert np.abs(ph.K - truth.K[pid]).max() < 1e-6 * truth.K[pid][0, 0]
    for sid, X in truth.points.items():
        assert np.abs(result.shapes[sid].position - X).max() < 1e-6, sid


POINT_TRIALS = 60


@pytest.fixture(scope="module")
def house_trials():
    """Over POINT_TRIALS noisy copies of the house (devkit.synthetic.house_scene: the box's corners snapped, each
    point's marks snapped or clicked at random, half and half): per trial the points' position errors / their
    reported std (every axis with a std), and per point the position error with the points' covariances used and
    with them dropped (the points' marks as clicks: how the bundle treated them before)."""
    from trapeze.core.model.project_model import Point

    project, truth = syn.house_scene(0).project(noise_px=0.0)
    rng = np.random.default_rng(11)
    z, err_w, err_u = [], [], []
    for _ in range(POINT_TRIALS):
        # the box's corners snapped, each point's marks half snapped, half clicked
        p = noisy(project, rng, snapped=lambda shape: not isinstance(shape, Point) or rng.uniform() < 0.5)
        unweighted = copy.deepcopy(p)
        for shape in unweighted.shapes:
            if isinstance(shape, Point):
                shape.extra.pop(MARK_COV_FIELD, None)
        rw, ru = core.solve(p), core.solve(unweighted, uncertainty=False)
        zt = []
        for sid, X in truth.points.items():
            e, std = rw.shapes[sid].position - X, np.array(rw.shapes[sid].position_std)
            zt += list(e[std > 0] / std[std > 0])
            err_w.append(float(np.linalg.norm(e)))
            err_u.append(float(np.linalg.norm(ru.shapes[sid].position - X)))
        z.append(zt)
    n = len(truth.points)
    return (np.array(z), np.array(err_w).reshape(-1, n), np.array(err_u).reshape(-1, n), list(truth.points))


def test_snapped_points_marks_are_weighted_and_lower_the_points_error(house_trials):
    """The ridge's two points, marked in all three photos (half their marks snapped), land nearer the truth with
    their marks weighted (measured: RMS 0.011 against 0.018 world units, the box 6 long); a point marked once (a
    window's corner on a wall: two parameters, two residuals) is where its one mark puts it either way."""
    _, err_w, err_u, names = house_trials
    rms_w, rms_u = np.sqrt(np.mean(err_w**2, axis=0)), np.sqrt(np.mean(err_u**2, axis=0))
    for k, sid in enumerate(names):
        if sid.startswith("ridge"):
            assert rms_w[k] < 0.8 * rms_u[k], (sid, rms_w[k], rms_u[k])
        if sid.startswith("window"):
            assert rms_w[k] == pytest.approx(rms_u[k], rel=0.05), (sid, rms_w[k], rms_u[k])


def test_weighted_points_std_stay_honest(house_trials):
    """RMS(error / std) of the points' coordinates is 1 within what POINT_TRIALS trials allow (chi-square, p about
    0.3 %; a trial's errors are correlated through its cameras, so the band counts one value a trial)."""
    z = house_trials[0]
    rms = float(np.sqrt(np.mean(z**2)))
    lo, hi = math.sqrt(1 - 3 * math.sqrt(2 / POINT_TRIALS)), math.sqrt(1 + 3 * math.sqrt(2 / POINT_TRIALS))
    assert lo <= rms <= hi, (rms, lo, hi)


def test_a_points_covariance_alone_weights_the_bundle_and_sigma0_squared_changes_nothing():
    """Only the points' marks snapped: the bundle weighs them (its W no longer None; the points' own Jacobian
    columns whitened alike, so the noise-free house stays exact); a covariance of sigma0^2 I on every point's
    mark gives the unweighted solution."""
    from trapeze.core.model.project_model import Point

    project, truth = syn.house_scene(0).project(noise_px=0.0)
    rng = np.random.default_rng(6)
    exact = copy.deepcopy(project)
    for shape in exact.shapes:
        if isinstance(shape, Point):
            shape.extra[MARK_COV_FIELD] = {pid: {lab: [float(v) for v in random_cov(rng)[[0, 0, 1], [0, 1, 1]]]
                                                 for lab in marks} for pid, marks in shape.marks.items()}
    sol = solve_full(exact)
    assert sol.bundle.W is not None and sol.bundle.points.mark_W is not None
    for sid, X in truth.points.items():
        assert np.abs(sol.result.shapes[sid].position - X).max() < 1e-6, sid
    # The Jacobian is the residuals' (whitened alike): a finite-difference check on the weighted rows.
    x = sol.x + 1e-3 * rng.normal(size=len(sol.x))
    J = sol.bundle.jacobian(x, sparse=False)
    k = sol.bundle.layout.offsets[("point", "ridge_w")]
    h = 1e-6
    dx = np.zeros_like(x)
    dx[k] = h
    fd = (sol.bundle.residuals(x + dx) - sol.bundle.residuals(x - dx)) / (2 * h)
    assert np.allclose(J[:, k], fd, atol=1e-5 * np.abs(fd).max())
    noisy_p = noisy(project, np.random.default_rng(9), snapped_fraction=0.0)
    same = copy.deepcopy(noisy_p)
    sigma0 = mark_weights.scale_px(same)
    for shape in same.shapes:
        if isinstance(shape, Point):
            shape.extra[MARK_COV_FIELD] = {pid: {lab: [sigma0**2, 0.0, sigma0**2] for lab in marks}
                                           for pid, marks in shape.marks.items()}
    r0, r1 = core.solve(noisy_p), core.solve(same)
    for sid in truth.points:
        assert np.allclose(r1.shapes[sid].position, r0.shapes[sid].position, atol=1e-9)
        assert r1.shapes[sid].position_std == pytest.approx(r0.shapes[sid].position_std, rel=1e-6)
