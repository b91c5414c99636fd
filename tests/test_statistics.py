"""Statistical accuracy of the refined solution on seeded synthetic scenes with noise.

The scenes, their Cramér-Rao bounds and the Monte-Carlo runner are the
benchmarks' (``bench/scenes.py``): the bound of the solver's own model is
what ``core.solve(noise-free project, sigma_px=sigma)`` reports at the truth.

How the bounds were chosen. Over N independent trials, the RMS of N standard
normals is sqrt(chi2_N / N), whose standard deviation is about 1 / sqrt(2N)
(0.049 for N = 210, 0.05 for N = 200). An estimator that reaches the bound
therefore gives an efficiency ratio (RMS error / bound) of 1 within
+- 3 / sqrt(2N) in 99.7 % of seeds; issue 2's criterion (within 15 % of the
bound) is 3 such standard deviations at N = 210. The reported standard
deviations are checked the same way, with 0.05 more for what a first-order
(linearised) covariance cannot know. Every trial is seeded, so the tests are
deterministic; they assert accuracy, never time. About 20 s in all.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from trapeze import core
from trapeze.bench.scenes import crb, monte_carlo, scenes
from trapeze.core import synthetic as syn

pytestmark = pytest.mark.slow

N_SCENES, N_TRIALS = 3, 70  # 210 trials per scene kind
SIGMA = 0.5


def _band(n: int, k: float = 3.0, model: float = 0.0) -> float:
    return k / math.sqrt(2 * n) + model


@pytest.fixture(scope="module")
def cuboid_trials():
    """One photo of a cuboid, 7 corners, square pixels, zero skew, principal point free; true sigma given."""
    return monte_carlo("cuboid-1", SIGMA, N_SCENES, N_TRIALS, uncertainty=True, sigma_known=True, seed=11)


@pytest.fixture(scope="module")
def two_cuboid_trials():
    """Three photos of two cuboids sharing a body; sigma estimated from the residuals (about 50 dof)."""
    return monte_carlo("cuboids-3x2", SIGMA, N_SCENES, N_TRIALS, uncertainty=True, sigma_known=False, seed=12)


@pytest.mark.parametrize("which", ["cuboid_trials", "two_cuboid_trials"])
def test_focal_error_at_half_a_pixel_is_within_15_percent_of_the_cramer_rao_bound(which, request):
    """Issue 2: the refinement is statistically efficient on the two well-posed scenes."""
    tr = request.getfixturevalue(which)
    assert tr.failures == 0, f"{tr.failures} of {tr.n} noisy solves failed"
    n = len(tr.err["fu"])
    assert n == N_SCENES * N_TRIALS
    ratio = tr.ratio("fu")
    print(f"{which}: RMS fu error {tr.rms_err('fu'):.3f} px, bound {tr.rms_crb('fu'):.3f} px, ratio {ratio:.3f}")
    assert abs(ratio - 1.0) <= 0.15, (tr.rms_err("fu"), tr.rms_crb("fu"))


@pytest.mark.parametrize("which", ["cuboid_trials", "two_cuboid_trials"])
def test_every_intrinsic_and_length_is_efficient(which, request):
    """Principal point and box lengths too, within the spread N trials allow (3 sigma + 5 %)."""
    tr = request.getfixturevalue(which)
    band = _band(N_SCENES * N_TRIALS, model=0.05)
    ratios = {k: tr.ratio(k) for k in tr.names}
    assert set(ratios) >= {"fu", "u0", "v0"}
    assert any("." in k for k in ratios), "no box length was tested"
    bad = {k: round(r, 3) for k, r in ratios.items() if abs(r - 1.0) > band}
    assert not bad, f"efficiency ratios outside 1 +- {band:.3f}: {bad}"


def test_reported_std_matches_the_spread_when_sigma_is_known(cuboid_trials):
    """RMS of error / reported std near 1 for every quantity (the covariance at the estimate, true sigma)."""
    band = _band(N_SCENES * N_TRIALS, model=0.05)
    z = {k: cuboid_trials.z_rms(k) for k in cuboid_trials.names}
    bad = {k: round(v, 3) for k, v in z.items() if abs(v - 1.0) > band}
    assert not bad, f"RMS(error / std) outside 1 +- {band:.3f}: {bad}"


def test_reported_std_matches_the_spread_with_sigma_from_the_residuals(two_cuboid_trials):
    """The default: sigma estimated from about 50 residual degrees of freedom (Student t: RMS ~ 1.02)."""
    tr = two_cuboid_trials
    dof_inflation = math.sqrt(50 / 48)
    band = _band(N_SCENES * N_TRIALS, model=0.05)
    z = {k: tr.z_rms(k) for k in tr.names}
    bad = {k: round(v, 3) for k, v in z.items() if abs(v - dof_inflation) > band}
    assert not bad, f"RMS(error / std) outside {dof_inflation:.3f} +- {band:.3f}: {bad}"


@pytest.mark.parametrize("kind", ["cuboid-1", "rect-5"])
def test_errors_are_bounded_and_unbiased_at_one_pixel(kind):
    """No outlier beyond 5 bounds in 100 trials (p ~ 6e-5 for a Gaussian), and no bias beyond 3 standard errors."""
    n_scenes, n_trials = 2, 50
    tr = monte_carlo(kind, 1.0, n_scenes, n_trials, seed=13)
    assert tr.failures == 0
    for k in ("fu", "u0", "v0"):
        e, b = np.asarray(tr.err[k]), np.asarray(tr.crb[k])
        z = e / b
        assert np.max(np.abs(z)) < 5.0, (k, float(np.max(np.abs(z))))
        n = len(z)
        assert abs(z.mean()) < 3.0 / math.sqrt(n) + 0.1, (k, float(z.mean()))


def test_the_bound_is_the_noise_free_solution_std():
    """The bound used above is sigma-linear and computed where the solve lands exactly on the truth."""
    _, sc = scenes("cuboid-1", 1)[0]
    b = crb(sc)  # raises if the noise-free solve misses the truth
    project, _ = sc.project(noise_px=0.0)
    r2 = core.solve(project, sigma_px=2.0)
    assert r2.photos["photo0"].std["fu"] == pytest.approx(2.0 * b.std["fu"], rel=1e-6)


def two_photo_scene():
    """A box in photo p0 only (the world frame), three rectangles seen in both p0 and p1 (2 m apart)."""
    sc = syn.Scene()
    sc.add_body("cam", syn.K_matrix(1100.0, u0=512.0, v0=384.0), (1024, 768), principal_point="center")
    for j, C in enumerate([(-2.5, -5.0, 3.0), (-0.5, -5.5, 3.2)]):
        R, t = syn.look_at(C, (0.8, 1.0, 0.5))
        sc.add_photo(f"p{j}", "cam", R, t)
    sc.add_box("box", (1.0, 0.8, 0.6), corners={"p0": None})
    for i in range(3):
        yaw = math.radians(20 * i - 20)
        sc.add_trapezium(f"rect{i}", (-0.5 + 1.0 * i, 2.0, 0.1), (math.cos(yaw), math.sin(yaw), 0), (0, 0, 1), 0.7,
                         1.0, 1.1, 90.0, known={"r": 1.0, "angle_deg": 90.0}, corners={"p0": None, "p1": None})
    return sc


def test_noise_free_two_photo_scene_tied_by_rectangles_is_recovered_exactly():
    """Regression: a shape seen by two photos of different rigid clusters was never triangulated and kept a
    fixed size in the bundle (noise-free: rms 1.1 px, fu 1313 instead of 1100)."""
    project, truth = two_photo_scene().project(noise_px=0.0)
    r = core.solve(project)
    assert r.rms_px < 1e-6
    assert r.photos["p0"].K[0, 0] == pytest.approx(truth.K["p0"][0, 0], rel=1e-6)
