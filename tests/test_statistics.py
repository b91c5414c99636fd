"""Statistical accuracy of the refined solution, and honesty of its standard deviations, on seeded synthetic scenes.

The scenes, their Cramér-Rao bounds and the Monte-Carlo runner are the
benchmarks' (``bench/scenes.py``): the bound of the solver's own model is
what ``core.solve(noise-free project, sigma_px=sigma)`` reports at the truth.

How the bands are chosen. Over N independent trials of a standard normal z,
N * mean(z^2) is chi-square with N degrees of freedom, so RMS(z) falls
between sqrt(chi2.ppf(p/2, N) / N) and sqrt(chi2.ppf(1 - p/2, N) / N) with
probability 1 - p; ``rms_band`` uses p = 0.27 % (the two-sided 3-sigma
probability) and adds an allowance for what a first-order (linearised)
covariance cannot know. At N = 1200 that band is 0.939-1.062, with the
allowance 0.929-1.072. A reported std off by the factor sqrt(1.25) = 1.118
(every variance 25 % too large) moves RMS(z) to 0.894: it passes only if a
quantity's RMS sat 1.9 of its standard deviations (1 / sqrt(2N) = 0.020)
high, p < 3 %, and for all five quantities at once far less.
`test_the_bands_reject_variances_25_percent_off` checks that on the same
trials; running this file once with `MarginalCovariance.block` scaled by
1.25 (and by 0.8) failed 3 (and 4) of its tests. The 210 trials of three
photos alone (band about +- 0.16) could not tell a 12 % error in the std.
Every trial is seeded, so the tests are deterministic; they assert accuracy,
never time. About 30 s in all.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.stats

from trapeze import core
from bench.honesty import GOAL_COVERAGE, GOAL_RMS, pooled_z_moments, rescaled
from bench.scenes import crb, monte_carlo, scenes
from devkit import synthetic as syn
from trapeze.core.io import DEFAULT_MARKING_SIGMA_PX

pytestmark = pytest.mark.slow

N_SCENES, N_TRIALS = 3, 70  # 210 trials of three photos of two cuboids
CUBOID_SCENES, CUBOID_TRIALS = 12, 100  # 1200 trials of one photo of a cuboid (5 ms each)
SIGMA = 0.5
P_OUTSIDE = 0.0027  # probability that a correct statistic falls outside its band (per quantity)
LINEARISED = 0.01  # the first-order covariance with the true sigma: RMS(z) within 0.025 of 1 over 2 x 1200 trials


def rms_band(n: int, model: float = 0.0, p: float = P_OUTSIDE) -> tuple[float, float]:
    """Where the RMS of n standard normals falls with probability 1 - p (chi-square quantiles), widened by model."""
    lo = math.sqrt(scipy.stats.chi2.ppf(p / 2, n) / n)
    hi = math.sqrt(scipy.stats.chi2.ppf(1 - p / 2, n) / n)
    return lo - model, hi + model


def outside(values: dict[str, float], band: tuple[float, float]) -> dict[str, float]:
    return {k: round(v, 3) for k, v in values.items() if not band[0] <= v <= band[1]}


@pytest.fixture(scope="module")
def cuboid_trials():
    """One photo of a cuboid, 7 corners, square pixels, zero skew, principal point free; true sigma given."""
    return monte_carlo("cuboid-1", SIGMA, CUBOID_SCENES, CUBOID_TRIALS, uncertainty=True, sigma_known=True, seed=11)


@pytest.fixture(scope="module")
def two_cuboid_trials():
    """Three photos of two cuboids sharing a body; the default sigma (about 50 dof pooled with the prior)."""
    return monte_carlo("cuboids-3x2", SIGMA, N_SCENES, N_TRIALS, uncertainty=True, sigma_known=False, seed=12)


@pytest.mark.parametrize("which", ["cuboid_trials", "two_cuboid_trials"])
def test_focal_error_at_half_a_pixel_is_within_15_percent_of_the_cramer_rao_bound(which, request):
    """Issue 2: the refinement is statistically efficient on the two well-posed scenes."""
    tr = request.getfixturevalue(which)
    assert tr.failures == 0, f"{tr.failures} of {tr.n} noisy solves failed"
    ratio = tr.ratio("fu")
    print(f"{which}: RMS fu error {tr.rms_err('fu'):.3f} px, bound {tr.rms_crb('fu'):.3f} px, ratio {ratio:.3f}")
    assert abs(ratio - 1.0) <= 0.15, (tr.rms_err("fu"), tr.rms_crb("fu"))


@pytest.mark.parametrize("which", ["cuboid_trials", "two_cuboid_trials"])
def test_every_intrinsic_and_length_is_efficient(which, request):
    """Principal point and box lengths too, within the spread N trials allow (p = 0.27 %, + 5 % of inefficiency)."""
    tr = request.getfixturevalue(which)
    assert len(tr.err["fu"]) == tr.n
    ratios = {k: tr.ratio(k) for k in tr.names}
    assert set(ratios) >= {"fu", "u0", "v0"}
    assert any("." in k for k in ratios), "no box length was tested"
    band = rms_band(tr.n, model=0.05)
    assert not outside(ratios, band), f"efficiency ratios outside {band}: {outside(ratios, band)}"


def test_reported_std_matches_the_spread_when_sigma_is_known(cuboid_trials):
    """RMS of error / reported std near 1 for every quantity (the covariance at the estimate, true sigma)."""
    band = rms_band(cuboid_trials.n, model=LINEARISED)
    z = {k: cuboid_trials.z_rms(k) for k in cuboid_trials.names}
    assert not outside(z, band), f"RMS(error / std) outside {band}: {outside(z, band)}"


def pooled_band(tr, sigma: float, model: float, k: float = 3.0) -> tuple[float, float]:
    """The band of RMS(error / std) the default sigma gives (`pooled_z_moments`), for these trials' dof.

    mean(z^2) over N trials has mean m2 and variance (m4 - m2^2) / N (its
    terms are independent; each trial's moments from its own dof); the band
    is m2 +- k of its standard deviations, as an RMS, widened by `model`
    relative to the centre (what the first-order covariance cannot know).
    """
    moments = [pooled_z_moments(sigma, DEFAULT_MARKING_SIGMA_PX, d) for d in tr.dof]
    m2 = float(np.mean([m for m, _ in moments]))
    var = float(np.mean([m4 - m**2 for m, m4 in moments]))
    sd = math.sqrt(var / len(moments))
    centre = math.sqrt(m2)
    return math.sqrt(max(m2 - k * sd, 0.0)) - model * centre, math.sqrt(m2 + k * sd) + model * centre


def test_reported_std_matches_the_spread_with_the_default_sigma(two_cuboid_trials):
    """The default with about 50 dof: the residuals dominate the 1 px prior (expected RMS 0.99 at 0.5 px)."""
    tr = two_cuboid_trials
    assert min(tr.dof) >= 50
    band = pooled_band(tr, SIGMA, model=LINEARISED)
    z = {k: tr.z_rms(k) for k in tr.names}
    assert not outside(z, band), f"RMS(error / std) outside {band}: {outside(z, band)}"


def test_the_bands_reject_variances_25_percent_off(cuboid_trials, two_cuboid_trials):
    """The tests above have the power they claim: every std x sqrt(1.25) (or / sqrt(1.25)) fails them."""
    for factor in (math.sqrt(1.25), 1 / math.sqrt(1.25)):
        tr = rescaled(cuboid_trials, np.full(cuboid_trials.n, factor))
        z = {k: tr.z_rms(k) for k in tr.names}
        assert len(outside(z, rms_band(tr.n, model=LINEARISED))) >= 3, (factor, z)


# --------------------------------------------------------------------------- few residual degrees of freedom

#: (kind, scenes, trials, first seed): one photo with 1, 3, 5 and 0 residual dof. Scenes from seed 5 on for
#: cuboid-6: seed 4 is a near-degenerate view where the fallback runs (2 s a solve); it is in bench/honesty.py.
FEW_DOF_CASES = [("cuboid-6", 4, 20, 5), ("cuboid-1", 4, 50, 0), ("cuboid-8", 4, 40, 0), ("rect-1", 4, 40, 0)]


@pytest.mark.parametrize("kind, n_scenes, n_trials, start", FEW_DOF_CASES, ids=[c[0] for c in FEW_DOF_CASES])
def test_std_are_honest_with_few_residual_degrees_of_freedom(kind, n_scenes, n_trials, start):
    """Issue 9: at 0.5 px (not told to the solver) RMS(error / std) <= 1.3 and |error| <= 2 std in >= 85 %.

    Also no more cautious than the statistics say: with the 1 px prior the std
    are too large by a known factor (RMS(z) 0.65 with 1 dof, 0.79 with 3,
    0.86 with 5, 0.5 with none), checked within its sampling band and the
    first-order covariance's accuracy on these views (12 %: bench section 6).
    """
    tr = monte_carlo(kind, SIGMA, n_scenes, n_trials, uncertainty=True, seed=31,
                     scene_list=scenes(kind, n_scenes, start=start))
    assert tr.failures <= 0.05 * tr.n
    z = {k: tr.z_rms(k) for k in tr.names}
    cover = {k: tr.coverage(k) for k in tr.names}
    assert max(z.values()) <= GOAL_RMS, z
    assert min(cover.values()) >= GOAL_COVERAGE, cover
    band = pooled_band(tr, SIGMA, model=0.12)
    assert not outside(z, band), f"RMS(error / std) outside {band}: {outside(z, band)}"


def test_several_photos_meet_the_goal_too(two_cuboid_trials):
    tr = two_cuboid_trials
    assert max(tr.z_rms(k) for k in tr.names) <= GOAL_RMS
    assert min(tr.coverage(k) for k in tr.names) >= GOAL_COVERAGE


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
