"""core.image.undistort_image against ground truth: a pattern rendered through a known distortion comes back straight."""

import cv2  # the bench extra's OpenCV: a reference in tests only, never in core
import numpy as np
import pytest
from scipy import ndimage

from trapeze.core.camera import distortion as dist
from trapeze.core.base.errors import TrapezeError
from trapeze.core.image.undistort_image import source_coordinates, undistort_image

W, H = 320, 240
# f = 400: the corners lie 0.5 focal lengths out, inside k1 = -0.3's fold (0.70).
K = np.array([[400.0, 0.0, 163.0], [0.0, 405.0, 118.5], [0.0, 0.0, 1.0]])
SIGMA = 2.0  # the lines' Gaussian profile, in undistorted pixels
AMPLITUDE = 110.0
BACKGROUND = 20.0
# Straight lines n . (u, v) = d in the undistorted image: horizontal, vertical and slanted families.
LINES = [(np.array([np.cos(a), np.sin(a)]), d) for a in (0.0, np.pi / 2) for d in range(8, 320, 29)]
LINES += [(np.array([np.cos(a), np.sin(a)]), d) for a in (np.pi / 3,) for d in range(10, 400, 41)]


def _lines_pattern(uv):
    """Straight lines with a Gaussian profile: a band-limited pattern, so point samples are its exact image."""
    value = np.full(uv.shape[:-1], BACKGROUND)
    for n, d in LINES:
        value += AMPLITUDE * np.exp(-((uv @ n - d) ** 2) / (2 * SIGMA**2))
    return value


def _pixel_centres(w, h):
    u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    return np.stack([u, v], axis=-1)


def _render_distorted(pattern, k1, k2, supersample=1):
    """The photo a lens with k1, k2 takes of `pattern` (a function of undistorted pixels), box-filtered
    over `supersample`^2 points a pixel."""
    offsets = (np.arange(supersample) + 0.5) / supersample - 0.5
    image = np.zeros((H, W))
    for du in offsets:
        for dv in offsets:
            uv_d = _pixel_centres(W, H) + [du, dv]
            image += pattern(dist.undistort_pixels(uv_d, K, k1, k2))
    return image / supersample**2


def _local_scale(k1, k2):
    """The smallest factor by which the lens shrinks lengths inside the photo: min(g'(r), g(r)/r)."""
    r = np.linalg.norm(dist.pixels_to_normalised(dist.undistort_pixels(_pixel_centres(W, H), K, k1, k2), K), axis=-1)
    g_prime = 1 + 3 * k1 * r**2 + 5 * k2 * r**4
    radial_factor = 1 + k1 * r**2 + k2 * r**4
    # fv / fu scales vertical lengths a little differently; the smaller of the two counts.
    return float(min(g_prime.min(), radial_factor.min()) * min(1.0, K[0, 0] / K[1, 1]))


def _interior(k1, k2, margin):
    """Output pixels whose source lies `margin` pixels or more inside the photo's border."""
    uv_d, valid = source_coordinates(K, (W, H), k1, k2)
    return valid & np.all((uv_d >= margin) & (uv_d <= np.array([W, H]) - margin), axis=-1)


@pytest.mark.parametrize("k1, k2", [(-0.3, 0.0), (-0.15, 0.02), (0.1, 0.0)])
@pytest.mark.parametrize("order", [3, 1])
def test_undistorted_lines_are_the_straight_pattern_within_the_interpolation_bound(k1, k2, order):
    photo = _render_distorted(_lines_pattern, k1, k2)
    truth = _lines_pattern(_pixel_centres(W, H))
    back = undistort_image(photo, K, k1, k2, order=order)
    # The error bound of the interpolation, per axis of the tensor-product spline and summed over both,
    # with the lines as thin as the lens makes them in the photo (sigma_d = sigma x the smallest scale):
    # cubic spline interpolation |f - s| <= 5/384 h^4 max|f''''|, a Gaussian's max|f''''| = 3 A / sigma^4;
    # linear interpolation |f - s| <= h^2 / 8 max|f''|, a Gaussian's max|f''| = A / sigma^2. Two lines
    # cross at most, so A is twice one line's amplitude.
    sigma_d = SIGMA * _local_scale(k1, k2)
    peak = 2 * AMPLITUDE
    bound = 2 * (5 / 384 * 3 * peak / sigma_d**4 if order == 3 else peak / (8 * sigma_d**2))
    inner = _interior(k1, k2, margin=4)  # the border's reflection is not the pattern's continuation
    error = np.abs(back - truth)[inner]
    assert inner.mean() > 0.8
    assert error.max() < bound, (error.max(), bound)
    # negative control: undistorting with a k1 off by 0.01 moves the lines by more than the bound
    wrong = undistort_image(photo, K, k1 + 0.01, k2, order=order)
    assert np.abs(wrong - truth)[inner].max() > bound


def test_a_supersampled_chessboard_comes_back_square():
    k1, k2 = -0.3, 0.0
    square = 20.0

    def chessboard(uv):
        return np.where((np.floor(uv[..., 0] / square) + np.floor(uv[..., 1] / square)) % 2 == 0, 230.0, 25.0)

    photo = np.rint(_render_distorted(chessboard, k1, k2, supersample=8)).astype(np.uint8)
    truth = np.zeros((H, W))
    offsets = (np.arange(8) + 0.5) / 8 - 0.5
    for du in offsets:
        for dv in offsets:
            truth += chessboard(_pixel_centres(W, H) + [du, dv]) / 64
    back = undistort_image(photo, K, k1, k2)
    assert back.dtype == np.uint8 and back.shape == photo.shape
    # Away from the squares' edges both are flat: equal up to the rounding of the photo and of the result
    # once the cubic spline's ringing has died out (it decays by 2 - sqrt(3) = 0.27 a pixel: 4 px here,
    # 2.9 photo pixels where the lens shrinks lengths by 0.71).
    uv = _pixel_centres(W, H)
    to_edge = np.min(np.abs((uv + square / 2) % square - square / 2), axis=-1)
    flat = (to_edge > 4.0) & _interior(k1, k2, margin=4)
    assert np.abs(back.astype(float) - truth)[flat].max() <= 1.0
    # The geometry: the squares' corners are found where the straight grid has them, to a tenth of a
    # pixel (cornerSubPix's own accuracy on an 8x8-supersampled board is a few hundredths).
    grid = np.array([[i * square, j * square] for i in range(1, 16) for j in range(1, 12)])
    grid = grid[_interior(k1, k2, margin=12)[(grid[:, 1] - 0.5).astype(int), (grid[:, 0] - 0.5).astype(int)]]

    def corners(image):
        criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-4)
        start = (grid - 0.5).astype(np.float32).reshape(-1, 1, 2)  # OpenCV pixels: top-left centre at (0, 0)
        return cv2.cornerSubPix(image, start, (5, 5), (-1, -1), criteria).reshape(-1, 2) + 0.5

    assert len(grid) > 100
    assert np.abs(corners(back) - grid).max() < 0.1
    # negative control: the photo itself, and a k1 off by 0.02, put the corners elsewhere
    assert np.abs(corners(photo) - grid).max() > 2.0
    assert np.abs(corners(undistort_image(photo, K, k1 + 0.02, k2)) - grid).max() > 0.3


def test_dtypes_shapes_and_the_outside_are_kept():
    rng = np.random.default_rng(5)
    smooth = ndimage.gaussian_filter(rng.uniform(0, 1, (H, W, 4)), (4, 4, 0))
    smooth = (smooth - smooth.min()) / np.ptp(smooth)
    # A strong pincushion pulls the photo's border inward: the undistorted image's corners see outside it.
    k1, k2 = 0.1, 0.05
    _, valid = source_coordinates(K, (W, H), k1, k2)
    assert not valid.all() and valid[H // 2, W // 2]
    for image in (smooth, smooth[..., :3], smooth[..., 0], smooth[..., :1], (smooth * 255).astype(np.uint8),
                  (smooth * 65535).astype(np.uint16), smooth.astype(np.float32)):
        out = undistort_image(image, K, k1, k2)
        assert out.dtype == image.dtype and out.shape == image.shape
        channels = out.reshape(H, W, -1)
        assert np.all(channels[~valid] == 0)  # outside the photo: black, and transparent where there is alpha
        assert np.all(channels[valid].max(axis=-1) > 0)
    # Integer types are rounded and clipped, never wrapped round: a white frame edge stays white.
    white = np.full((H, W), 65535, np.uint16)
    white[::2] = 0
    assert undistort_image(white, K, k1, k2).max() == 65535
    for bad in (np.zeros((H, W, 5)), np.zeros((H, W), bool), np.zeros((0, W)), np.zeros((H, W), np.int16)):
        with pytest.raises(TrapezeError, match="image to undistort"):
            undistort_image(bad, K, k1, k2)


def test_no_distortion_is_the_identity():
    rng = np.random.default_rng(6)
    image = rng.uniform(0, 1, (H, W, 3))
    assert np.abs(undistort_image(image, K, 0.0, 0.0) - image).max() < 1e-12
    assert np.abs(undistort_image(image, K, 0.0, 0.0, order=1) - image).max() < 1e-12


@pytest.mark.parametrize("k1, k2", [(-0.3, 0.0), (-0.28, 0.09), (0.1, 0.0)])
def test_agrees_with_opencv(k1, k2):
    rng = np.random.default_rng(7)
    # A smooth photo (gradients of a few grey levels a pixel), where two bilinear samplers can agree
    # closely: cv2.remap rounds its coordinates to 1/32 px, a difference of ~0.1 grey level here.
    image = ndimage.gaussian_filter(rng.uniform(0, 255, (H, W, 3)), (6, 6, 0))
    image = np.rint((image - image.min()) / np.ptp(image) * 255).astype(np.uint8)
    K_cv = K.copy()
    K_cv[:2, 2] -= 0.5  # OpenCV's pixels have the top-left centre at (0, 0)
    coefficients = np.array([k1, k2, 0.0, 0.0])
    map_u, map_v = cv2.initUndistortRectifyMap(K_cv, coefficients, None, K_cv, (W, H), cv2.CV_32FC1)
    uv_d, valid = source_coordinates(K, (W, H), k1, k2)
    # float32 maps: ~1e-5 px of rounding at a few hundred pixels
    assert np.abs(map_u + 0.5 - uv_d[..., 0]).max() < 1e-3 and np.abs(map_v + 0.5 - uv_d[..., 1]).max() < 1e-3
    ours = undistort_image(image, K, k1, k2, order=1).astype(float)
    theirs = cv2.undistort(image, K_cv, coefficients).astype(float)
    inner = _interior(k1, k2, margin=2)  # cv2 pads with black where we reflect
    assert np.abs(ours - theirs)[inner].max() <= 1.0  # both round to integers
    assert np.abs(ours - theirs)[inner].mean() < 0.1
    # the cubic spline differs from bilinear only by the interpolation error of this smooth image
    assert np.abs(undistort_image(image, K, k1, k2).astype(float) - theirs)[inner].max() <= 2.0
