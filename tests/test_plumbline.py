"""core.solving.plumbline against ground truth: distortion from straight lines alone."""

import os

import numpy as np
import pytest

from bench import datasets as ds
from trapeze.core.camera import distortion as dist
from trapeze.core.base.errors import UnderdeterminedError
from trapeze.core.base.geometry import rotvec_to_matrix
from trapeze.core.solving.plumbline import plumb_line

W, H = 1024, 768
# f = 1000: the photo's corners lie 0.64 focal lengths out, inside k1 = -0.3's fold (0.70).
K = np.array([[1000.0, 0.0, 515.0], [0.0, 1000.0, 380.0], [0.0, 0.0, 1.0]])


def _straight_lines(k1, k2, seed=0, n_lines=12, n_points=10):
    """Photo pixels of points along random 3D straight lines in front of a camera with distortion k1, k2."""
    rng = np.random.default_rng(seed)
    R = rotvec_to_matrix(np.array([0.3, -0.4, 0.1]))
    lines = []
    while len(lines) < n_lines:
        D = rng.normal(size=3)
        X = rng.uniform([-2, -1.5, -1], [2, 1.5, 2]) + np.linspace(-4, 4, 400)[:, None] * D / np.linalg.norm(D)
        x = X @ R.T + [0.0, 0.0, 6.0]
        x = x[x[:, 2] > 0.5]
        xy = x[:, :2] / x[:, 2:]
        xy = xy[np.linalg.norm(xy, axis=1) < dist.fold_radius(k1, k2)]
        uv = dist.normalised_to_pixels(dist.distort(xy, k1, k2), K)
        uv = uv[(uv[:, 0] > 0) & (uv[:, 0] < W) & (uv[:, 1] > 0) & (uv[:, 1] < H)]
        if len(uv) >= 100:  # a line crossing a good part of the photo
            lines.append(uv[np.linspace(0, len(uv) - 1, n_points).astype(int)])
    return lines


@pytest.mark.parametrize("k1, k2", [(-0.3, 0.0), (-0.2, 0.0), (-0.1, 0.0), (0.05, 0.0), (0.1, 0.0), (-0.3, 0.1), (-0.25, 0.05)])
def test_exact_lines_give_the_exact_distortion(k1, k2):
    fit = plumb_line(_straight_lines(k1, k2), K)
    assert abs(fit.k1 - k1) < 1e-9 and abs(fit.k2 - k2) < 1e-9
    assert fit.rms_px < 1e-9
    if k2 == 0.0:
        one = plumb_line(_straight_lines(k1, k2), K, estimate_k2=False)
        assert abs(one.k1 - k1) < 1e-9 and one.k2 == 0.0


@pytest.mark.parametrize(
    "k1, k2, within", [(-0.3, 0.0, 0.08), (-0.3, 0.1, 0.01), (-0.2, 0.0, 0.03), (-0.1, 0.0, 0.01), (0.1, 0.0, 0.01)]
)
def test_the_linear_stage_alone_is_within_a_few_percent(k1, k2, within):
    # Stage 1's inverse model, x = x_d (1 + a1 r_d^2 + a2 r_d^4), turned into OpenCV's k1, k2, is stage 2's
    # start; what it misses is the truncation of the inverse's series, worst near the fold (measured:
    # 6.7 % for k1 = -0.3 with points out to 0.64 focal lengths, its fold at 0.70; 2.6 % for -0.2;
    # 0.4-0.6 % for -0.3 with k2 = 0.1, -0.1 and +0.1).
    fit = plumb_line(_straight_lines(k1, k2), K)
    assert fit.linear[0] == pytest.approx(k1, rel=within) and fit.iterations > 0
    a1, a2 = fit.inverse
    assert a1 * k1 < 0  # the inverse bends the other way


def test_a_wrong_focal_length_scales_k_as_the_maths_says():
    # Straightness fixes k1 / f^2 and k2 / f^4: a K with f 5 % long gives k1 x 1.05^2, k2 x 1.05^4 exactly.
    k1, k2 = -0.25, 0.05
    long = K.copy()
    long[0, 0] = long[1, 1] = 1050.0
    fit = plumb_line(_straight_lines(k1, k2), long)
    assert fit.k1 == pytest.approx(k1 * 1.05**2, rel=1e-8) and fit.k2 == pytest.approx(k2 * 1.05**4, rel=1e-8)


@pytest.mark.parametrize("k1, k2", [(-0.3, 0.1), (-0.1, 0.0)])
def test_with_noise_the_scatter_is_the_one_the_fit_predicts(k1, k2):
    # 0.5 px of noise on every point, 40 trials: the spread of k1, k2 is the one the fit's own
    # sigma^2 (J^T J)^-1 states (the sample std of 40 trials is within 0.76..1.27 of the true one 99 %
    # of the time; the linearisation and the residuals' slightly anisotropic scaling add ~10 %).
    rng = np.random.default_rng(11)
    lines = _straight_lines(k1, k2)
    fits = [plumb_line([p + rng.normal(scale=0.5, size=p.shape) for p in lines], K) for _ in range(40)]
    estimates = np.array([(f.k1, f.k2) for f in fits])
    predicted = np.array([f.std for f in fits]).mean(axis=0)
    spread = estimates.std(axis=0, ddof=1)
    assert np.all((spread > 0.7 * predicted) & (spread < 1.4 * predicted)), (spread, predicted)
    # and the estimate is centred on the truth: a bias below half the scatter (measured 0.18-0.28)
    assert np.all(np.abs(estimates.mean(axis=0) - [k1, k2]) < 0.5 * spread)
    # The exact fit has no scatter to judge by; no redundancy, no std.
    exact = plumb_line(lines, K)
    assert exact.std[0] < 1e-9
    line = lines[0][[0, 4, 9]]
    assert np.isnan(plumb_line([line], K, estimate_k2=False).std[0])


def test_lines_that_cannot_show_curvature_are_refused():
    centre = K[:2, 2]
    # Lines through the principal point stay straight under any radial distortion.
    radial = [centre + np.outer(np.linspace(-300, 300, 7), [np.cos(a), np.sin(a)]) for a in (0.1, 0.9, 2.0)]
    with pytest.raises(UnderdeterminedError, match="away from the photo's centre"):
        plumb_line(radial, K)
    # Two points a line are segments: they fix no curvature.
    segments = [line[[0, -1]] for line in _straight_lines(-0.2, 0.0)]
    with pytest.raises(UnderdeterminedError, match="three or more points"):
        plumb_line(segments, K)
    # One line of three points has one curvature: enough for k1 alone, not for k1 and k2.
    line = _straight_lines(-0.2, 0.0)[0][[0, 4, 9]]
    with pytest.raises(UnderdeterminedError, match="or estimate k1 alone"):
        plumb_line([line], K)
    assert plumb_line([line], K, estimate_k2=False).k1 == pytest.approx(-0.2, abs=1e-9)
    # negative control: the same lines, with their points, are enough
    assert plumb_line(_straight_lines(-0.2, 0.0), K).k1 == pytest.approx(-0.2, abs=1e-9)


# --------------------------------------------------------------------------- the real chessboard

REQUIRE_ENV = "TRAPEZE_REQUIRE_SHARED_DATA"


@pytest.fixture(scope="module")
def chessboard():
    ok, why = ds.available(ds.CHESSBOARD)
    if not ok:
        if os.environ.get(REQUIRE_ENV):
            pytest.fail(why)
        pytest.skip(why)
    corners = ds.chessboard_corners("raw")
    lines = []
    for points in corners.values():
        grid = points.reshape(ds.CB_ROWS, ds.CB_COLS, 2)
        lines += [grid[r] for r in range(ds.CB_ROWS)] + [grid[:, c] for c in range(ds.CB_COLS)]
    return corners, lines, ds.chessboard_reference("default_5dist")


def test_the_chessboards_rows_and_columns_give_opencvs_distortion(chessboard):
    cv2 = pytest.importorskip("cv2")
    corners, lines, ref = chessboard
    # OpenCV's own calibration with the same two coefficients (k3 and the tangential terms fixed at 0)
    # is the like-for-like reference: default_5dist's k1 (-0.281) comes with a k3 of +0.16.
    board = np.array([[c * ds.CB_SQUARE_M, r * ds.CB_SQUARE_M, 0.0] for r in range(ds.CB_ROWS) for c in range(ds.CB_COLS)])
    image_points = [(p - 0.5).astype(np.float32).reshape(-1, 1, 2) for p in corners.values()]
    _, K_cv, d_cv, _, _ = cv2.calibrateCamera(
        [board.astype(np.float32)] * len(image_points), image_points, ds.CB_SIZE, None, None,
        flags=cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST,
    )
    k1_cv, k2_cv = d_cv.ravel()[:2]
    assert k1_cv == pytest.approx(-0.29, abs=0.01)  # measured -0.2914, k2 +0.108
    fit = plumb_line(lines, ref.K)
    # measured: k1 -0.305, k2 +0.118 (5 % and 9 % from OpenCV's), straightness 0.097 px rms
    assert fit.k1 == pytest.approx(k1_cv, rel=0.08)
    assert fit.k2 == pytest.approx(k2_cv, rel=0.2)
    assert fit.rms_px < 0.15
    # The displacement the two models predict at the observed corners (OpenCV's with all five
    # coefficients): up to 25 px, 3.1 px on average; they agree to 0.31 px rms, 1.9 px at worst.
    uv = np.concatenate(list(corners.values()))
    x_d = dist.pixels_to_normalised(uv, ref.K)
    K_opencv = ref.K.copy()
    K_opencv[:2, 2] -= 0.5
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-15)
    x_ref = cv2.undistortPointsIter((uv - 0.5).reshape(-1, 1, 2), K_opencv, ref.dist, None, None, criteria).reshape(-1, 2)
    displacement_ref = np.linalg.norm(x_d - x_ref, axis=1) * ref.K[0, 0]
    difference = np.linalg.norm(dist.undistort(x_d, fit.k1, fit.k2) - x_ref, axis=1) * ref.K[0, 0]
    assert displacement_ref.max() > 20.0
    assert np.sqrt(np.mean(difference**2)) < 0.5 and difference.max() < 3.0
    # negative control: no distortion misses OpenCV's model by the whole displacement
    assert np.sqrt(np.mean(displacement_ref**2)) > 5 * np.sqrt(np.mean(difference**2))


@pytest.mark.parametrize("k1, k2", [(-0.35, 0.05), (-0.3, 0.1)])
def test_a_step_beyond_the_fold_is_halved_not_a_crash(k1, k2):
    """Gauss-Newton on OpenCV's model from no distortion towards a strong barrel: the first full steps fold the
    model inside the points (no undistorted position: NaN); the step is halved until it does not, and the exact
    lines give the exact k1, k2. (A per-line SVD of the NaN points raised LinAlgError, which a detected
    chessboard's solve reported as an internal error.)"""
    from trapeze.core.solving import plumbline as pl

    curves = pl._Lines([dist.pixels_to_normalised(p, K) for p in _straight_lines(k1, k2)])
    k, *_ = pl._gauss_newton(curves, pl._forward_model, np.zeros(2), "advice")
    np.testing.assert_allclose(k, [k1, k2], atol=1e-9)


def _bowed_segments(n=300, bow_px=0.15, seed=0):
    """Short segments (24 px, 6 points) all over a 640 x 480 photo, each bowed towards the centre by `bow_px` in
    its middle: a pincushion's curvature, as the short detected segments of a chessboard bias it (no lens does
    this to segments that short)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        c, a = rng.uniform([20, 20], [620, 460]), rng.uniform(0, np.pi)
        d = np.array([np.cos(a), np.sin(a)])
        normal = np.array([-d[1], d[0]])
        t = np.linspace(-12, 12, 6)
        towards = np.sign(normal @ (c - [320.0, 240.0])) or 1.0
        out.append(c + t[:, None] * d - (towards * bow_px * (1 - (t / 12) ** 2))[:, None] * normal)
    return out


@pytest.mark.parametrize("case", ["bowed short segments", "a real barrel"])
def test_the_solvers_start_takes_a_plumb_line_fit_only_when_it_is_a_lens(case):
    """core.solving.distortion_start.plumb_line_start: the fit of short bowed segments is k1 ~ 28, k2 ~ 97 (each
    term alone moves the photo's corner by 12 and 19 times its radius: no lens), and the start is then no
    distortion; exact lines of a real barrel start from their own fit."""
    from trapeze import core
    from trapeze.core.solving.distortion_start import MAX_START_TERM, plumb_line_start
    from trapeze.core.solving.problem import build_problem

    if case == "a real barrel":
        lines, size, Kc = _straight_lines(-0.2, 0.0), (W, H), K
    else:
        lines, size = _bowed_segments(), (640, 480)
        Kc = np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]])
    doc = {"format": "trapeze.project", "version": 1,
           "cameras": [{"id": "c", "skew": 0, "aspect": 1.0, "principal_point": Kc[:2, 2].tolist(),
                        "focal_px": float(Kc[0, 0]), "distortion": None}],
           "photos": [{"id": "p", "size": list(size), "camera": "c"}],
           "shapes": [{"id": "l", "kind": "lines", "direction": None, "marks": {"p": [p.tolist() for p in lines]}}]}
    problem = build_problem(core.parse_project(doc))
    fit = plumb_line(lines, Kc)
    corner = (np.hypot(*np.subtract(size, Kc[:2, 2])) / Kc[0, 0]) ** 2
    start = plumb_line_start(problem, {"c": Kc})["c"]
    if case == "a real barrel":
        assert start == (fit.k1, fit.k2) and fit.k1 == pytest.approx(-0.2, abs=1e-6)
    else:
        assert max(abs(fit.k1) * corner, abs(fit.k2) * corner**2) > 5 * MAX_START_TERM  # measured 12, 19
        assert start == (0.0, 0.0)
