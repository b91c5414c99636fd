"""core.camera.distortion against ground truth: exact round trips, the fold, Jacobians, OpenCV's own model."""

import cv2  # the bench extra's OpenCV: a reference in tests only, never in core
import numpy as np
import pytest

from trapeze.core.camera import distortion as dist
from trapeze.core.base.errors import DistortionRangeError, TrapezeError

# k1 over the range (-0.3 barrel to +0.1 pincushion), with and without k2.
COEFFICIENTS = [(-0.3, 0.0), (-0.3, 0.1), (-0.2, 0.02), (-0.05, 0.0), (0.0, 0.0), (0.1, 0.0), (0.1, -0.02)]
# A 1024x768 photo with a short lens (corners ~0.8 focal lengths out), skew and non-square pixels included.
K = np.array([[800.0, 1.5, 515.0], [0.0, 790.0, 380.0], [0.0, 0.0, 1.0]])
SIZE = (1024, 768)


def _points_within(radius, n, rng):
    """n points uniformly in the disc of the given radius."""
    angle = rng.uniform(0, 2 * np.pi, n)
    r = radius * np.sqrt(rng.uniform(0, 1, n))
    return np.column_stack([r * np.cos(angle), r * np.sin(angle)])


@pytest.mark.parametrize("k1, k2", COEFFICIENTS)
def test_round_trips_are_exact(k1, k2):
    rng = np.random.default_rng(1)
    # Up to the fold (or a wide lens's corner radius, 1.5, where the model never folds).
    r_max = min(dist.fold_radius(k1, k2), 1.5) * 0.999
    x = _points_within(r_max, 5000, rng)
    x_d = dist.distort(x, k1, k2)
    assert np.abs(dist.undistort(x_d, k1, k2) - x).max() < 1e-12
    x_d = _points_within(min(dist.max_distorted_radius(k1, k2), 1.5) * 0.999, 5000, rng)
    assert np.abs(dist.distort(dist.undistort(x_d, k1, k2), k1, k2) - x_d).max() < 1e-12
    # The same through K, in pixels.
    uv = rng.uniform([0, 0], SIZE, size=(2000, 2))
    if dist.image_radius(K, SIZE) < dist.max_distorted_radius(k1, k2):
        back = dist.distort_pixels(dist.undistort_pixels(uv, K, k1, k2), K, k1, k2)
        assert np.abs(back - uv).max() < 1e-9  # 1e-12 relative of ~1000 px


def test_zero_and_the_centre_are_fixed_points():
    assert np.array_equal(dist.undistort(np.zeros((3, 2)), -0.3, 0.0), np.zeros((3, 2)))
    x = np.array([[0.3, -0.2], [0.0, 0.7]])
    assert np.array_equal(dist.distort(x, 0.0, 0.0), x) and np.array_equal(dist.undistort(x, 0.0, 0.0), x)


@pytest.mark.parametrize("k1, k2", [(-0.3, 0.0), (-0.2, 0.01), (0.1, -0.02)])
def test_the_fold_is_where_the_radius_stops_growing(k1, k2):
    r = dist.fold_radius(k1, k2)
    g = lambda r: r * (1 + k1 * r**2 + k2 * r**4)  # noqa: E731
    assert np.isfinite(r)
    assert abs(1 + 3 * k1 * r**2 + 5 * k2 * r**4) < 1e-12
    assert g(r * 0.999) < g(r) and g(r * 1.001) < g(r)  # a maximum of r_d: the model folds back
    assert dist.max_distorted_radius(k1, k2) == pytest.approx(g(r), rel=1e-15)
    # below it g is increasing: its derivative is positive all the way
    s = np.linspace(0, r, 1000)[:-1]
    assert np.all(1 + 3 * k1 * s**2 + 5 * k2 * s**4 > 0)


def test_k1_minus_0_3_folds_at_0_70_focal_lengths():
    assert dist.fold_radius(-0.3, 0.0) == pytest.approx(np.sqrt(1 / 0.9), rel=1e-14)
    assert dist.max_distorted_radius(-0.3, 0.0) == pytest.approx(0.70273, abs=1e-5)
    # Models that never fold: pincushion, or barrel with enough k2 (9 k1^2 < 20 k2).
    assert dist.fold_radius(0.1, 0.0) == np.inf and dist.fold_radius(-0.3, 0.1) == np.inf
    assert dist.max_distorted_radius(0.0, 0.0) == np.inf


def test_undistort_refuses_or_flags_points_beyond_the_fold():
    x_d = np.array([[0.1, 0.2], [0.69, 0.0], [0.5, 0.5], [0.0, 0.9]])  # radii 0.22, 0.69, 0.71, 0.9
    with pytest.raises(DistortionRangeError, match="folds over") as info:
        dist.undistort(x_d, -0.3, 0.0)
    assert isinstance(info.value, TrapezeError) and "0.9" in str(info.value)
    x = dist.undistort(x_d, -0.3, 0.0, beyond_fold="nan")
    assert np.isnan(x[2:]).all() and np.isfinite(x[:2]).all()
    assert np.abs(dist.distort(x[:2], -0.3, 0.0) - x_d[:2]).max() < 1e-14
    with pytest.raises(ValueError):
        dist.undistort(x_d, -0.3, 0.0, beyond_fold="clip")


def test_a_wide_photo_refuses_a_distortion_that_folds_inside_it():
    wide = np.array([[500.0, 0.0, 512.0], [0.0, 500.0, 384.0], [0.0, 0.0, 1.0]])  # corners at 1.28
    assert dist.image_radius(wide, SIZE) == pytest.approx(np.hypot(512, 384) / 500)
    with pytest.raises(DistortionRangeError, match="inside the photo"):
        dist.check_distortion_covers(wide, SIZE, -0.3, 0.0)
    dist.check_distortion_covers(wide, SIZE, -0.3, 0.1)  # k2 unfolds it
    long = np.array([[1000.0, 0.0, 512.0], [0.0, 1000.0, 384.0], [0.0, 0.0, 1.0]])  # corners at 0.64
    dist.check_distortion_covers(long, SIZE, -0.3, 0.0)


@pytest.mark.parametrize("k1, k2", COEFFICIENTS)
def test_jacobians_match_finite_differences(k1, k2):
    rng = np.random.default_rng(2)
    x = _points_within(0.9, 50, rng)
    h = 1e-6
    numeric = np.stack(
        [(dist.distort(x + h * e, k1, k2) - dist.distort(x - h * e, k1, k2)) / (2 * h) for e in np.eye(2)], axis=-1
    )
    assert np.abs(dist.distort_jacobian(x, k1, k2) - numeric).max() < 1e-8
    numeric_k = np.stack(
        [
            (dist.distort(x, k1 + h, k2) - dist.distort(x, k1 - h, k2)) / (2 * h),
            (dist.distort(x, k1, k2 + h) - dist.distort(x, k1, k2 - h)) / (2 * h),
        ],
        axis=-1,
    )
    assert np.abs(dist.distort_coefficient_jacobian(x) - numeric_k).max() < 1e-8


@pytest.mark.parametrize("k1, k2", COEFFICIENTS)
def test_undistort_jacobians_match_finite_differences(k1, k2):
    rng = np.random.default_rng(4)
    x_d = _points_within(0.6, 50, rng)  # inside every fold here
    x = dist.undistort(x_d, k1, k2)
    by_point, by_k = dist.undistort_jacobians(x, k1, k2)
    h = 1e-6
    numeric = np.stack(
        [(dist.undistort(x_d + h * e, k1, k2) - dist.undistort(x_d - h * e, k1, k2)) / (2 * h) for e in np.eye(2)],
        axis=-1,
    )
    assert np.abs(by_point - numeric).max() < 1e-8
    numeric_k = np.stack(
        [
            (dist.undistort(x_d, k1 + h, k2) - dist.undistort(x_d, k1 - h, k2)) / (2 * h),
            (dist.undistort(x_d, k1, k2 + h) - dist.undistort(x_d, k1, k2 - h)) / (2 * h),
        ],
        axis=-1,
    )
    assert np.abs(by_k - numeric_k).max() < 1e-8


@pytest.mark.parametrize("k1", [-0.3, -0.2, -0.1, 0.0, 0.05, 0.1])
@pytest.mark.parametrize("k2", [0.0, 0.03])
def test_agrees_with_opencv(k1, k2):
    rng = np.random.default_rng(3)
    K0 = K.copy()
    K0[0, 1] = 0.0  # cv2.undistortPoints ignores skew
    coefficients = np.array([k1, k2, 0.0, 0.0])
    # Forward: cv2.projectPoints of camera-frame points (x, y, 1).
    x = _points_within(0.69, 500, rng)
    uv_cv, _ = cv2.projectPoints(np.column_stack([x, np.ones(len(x))]), np.zeros(3), np.zeros(3), K0, coefficients)
    uv = dist.distort_pixels(dist.normalised_to_pixels(x, K0), K0, k1, k2)
    assert np.abs(uv_cv.reshape(-1, 2) - uv).max() < 1e-9
    # Inverse: OpenCV's fixed-point iteration, run to convergence, against Newton's.
    uv_d = rng.uniform([0, 0], SIZE, size=(500, 2))
    # k1 = -0.3 folds at 0.70 focal lengths, inside this photo's corners (0.80): only points it reaches.
    r_d = np.linalg.norm(dist.pixels_to_normalised(uv_d, K0), axis=1)
    uv_d = uv_d[r_d < 0.99 * dist.max_distorted_radius(k1, k2)]
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 500, 1e-15)
    x_cv = cv2.undistortPointsIter(uv_d.reshape(-1, 1, 2), K0, coefficients, None, None, criteria).reshape(-1, 2)
    assert np.abs(x_cv - dist.pixels_to_normalised(dist.undistort_pixels(uv_d, K0, k1, k2), K0)).max() < 1e-9
