"""What every snap stands on: its answer (`SnapResult`) and notes, the photo prepared once (`SnapImage`,
`as_image`), gradients and structure tensors of a patch, and the limits the snaps share.

The snaps themselves: `snap` (a corner at a click; the face of the four modules), `snap_lines` (points
on an edge), `snap_shape` (a corner of a known shape, its edges' directions from the shape's other marks).
Pixel convention (core.base.conventions): the centre of the top-left pixel is (0.5, 0.5).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.ndimage

from ..base.errors import TrapezeError


#: Half-size (px) of the window whose edges define a corner: big enough for a
#: few pixels of each edge beyond the blur at the corner, small against a
#: chessboard square (20-50 px in a 640 x 480 photo).
DEFAULT_RADIUS_PX = 8.0
#: A snap never moves a mark further than this (px): a careful click is 1-3 px off.
DEFAULT_MAX_MOVE_PX = 3.0
#: Gaussian derivative scale (px): enough to smooth JPEG noise, small enough
#: that edges a few pixels apart stay apart.
GRADIENT_SIGMA_PX = 1.0
#: Pixels within this distance of an edge line belong to it (px): the edge's blurred profile.
EDGE_BAND_PX = 2.2
#: The weakest gradient, relative to the strongest in the window, that still counts as an edge pixel.
MIN_EDGE_STRENGTH = 0.2
#: Below this gradient (per pixel, relative to the image's range) the window is flat.
MIN_CONTRAST = 0.01
#: A slice's edge position is the centroid of n^T J n within this of its peak (px): a centroid of bilinear
#: samples is not pulled to pixel centres as a peak's parabola is.
LONG_EDGE_CENTROID_PX = 1.5
#: A slice is of the edge when its gradient is within this of the edge's normal (degrees).
LONG_EDGE_ALIGN_DEG = 15.0
#: ... plus this many std of the image noise's share of their difference, so that noise alone seldom parts them.
NOISE_DISAGREEMENT_SIGMAS = 3.0
#: Neighbouring slices share pixels (the gradients' smoothing) and texture: their residuals count as
#: 1 / LONG_EDGE_CORRELATION independent ones.
LONG_EDGE_CORRELATION = 2.0

#: The line-fit corner is not the bound's efficient estimator (it uses each
#: edge's pixels away from the corner only, smoothed): its variance under noise
#: is about this many times the Cramér-Rao bound (measured: bench/snapping.py).
EFFICIENCY_FACTOR = 3.0
#: The method's own error on noise-free anti-aliased renders (px, per coordinate;
#: bench/snapping.py measures it): the floor of every covariance.
MODEL_SIGMA_PX = 0.06


@dataclass(frozen=True)
class SnapResult:
    """Where a mark went, how well that is known, and why when it stayed.

    ``uv``: the refined mark (or the original one when ``ok`` is False);
    ``cov``: its 2x2 covariance in px^2 (None when it stayed); ``moved_px``:
    the distance moved; ``note``: empty when ``ok``, else one line saying why
    the mark stayed.
    """

    uv: np.ndarray
    cov: np.ndarray | None
    moved_px: float
    ok: bool
    note: str = ""

    @property
    def sigma_px(self) -> float | None:
        """The larger standard deviation of the snapped position (px), or None."""
        if self.cov is None:
            return None
        return float(math.sqrt(max(eig2(self.cov[0, 0], self.cov[0, 1], self.cov[1, 1])[0][1], 0.0)))


#: What a user can do about a mark that stays (the end of its note, :func:`stays_note`).
BY_HAND = "move it onto the corner by hand if the photo shows one"
BY_EYE = "check by eye that it is on the corner"
NEARER = "click nearer the corner, or allow a longer move"
HIDDEN = "a hidden corner stays where you put it; otherwise check it by eye"


def stays_note(why: str, advice: str) -> str:
    """A kept mark's note: why it stays, that it stays, and what to do."""
    return f"{why}: it stays as marked; {advice}"


def too_far(uv: np.ndarray, moved: float, max_move_px: float) -> SnapResult:
    return kept_result(uv, stays_note(f"the nearest corner is {moved:.1f} px away, more than the {max_move_px:g} px a snap may "
                            "move", NEARER))


def kept_result(uv: np.ndarray, note: str) -> SnapResult:
    return SnapResult(uv=uv.copy(), cov=None, moved_px=0.0, ok=False, note=note)


# 2 x 2 symmetric algebra in closed form: LAPACK's per-call overhead (and a
# multi-threaded BLAS waking its threads) would cost more than the whole snap.


def eig2(a: float, b: float, c: float):
    """Eigenvalues (ascending) and the unit eigenvector of the larger one of [[a, b], [b, c]]."""
    mean, half_diff = 0.5 * (a + c), 0.5 * (a - c)
    r = math.hypot(half_diff, b)
    angle = 0.5 * math.atan2(2.0 * b, a - c)
    return (mean - r, mean + r), np.array([math.cos(angle), math.sin(angle)])


def inv2(a: float, b: float, c: float) -> np.ndarray:
    det = a * c - b * b
    return np.array([[c, -b], [-b, a]]) / det


@dataclass(frozen=True)
class SnapImage:
    """An image ready for snapping: its pixels as ``(H, W, C)`` (any real dtype, not copied) and its value range.

    Made once per photo by :func:`as_image`; every snap function takes one in
    place of an array, so a caller that snaps often on one photo (the marking
    tool, while a mark is dragged) does the whole-image work once.
    """

    pixels: np.ndarray
    value_range: float
    _gradients: list = field(default_factory=list, compare=False, repr=False)  # the whole image's, once made

    @property
    def shape(self) -> tuple[int, int]:
        return self.pixels.shape[:2]

    def gradients(self):
        """The whole image's gradient and tensor images (:func:`gradients_and_tensors`, made on first use and
        kept) when it has at most WHOLE_GRADIENTS_PX pixels, else None (a big photo's are made crop by crop)."""
        H, W = self.shape
        if H * W > WHOLE_GRADIENTS_PX:
            return None
        if not self._gradients:
            self._gradients.append(gradients_and_tensors(self.pixels, np.array([W / 2, H / 2]), max(H, W)))
        return self._gradients[0]


#: A photo up to this many pixels has its gradients made once, whole (48 MB for 1 MP of RGB), for its lines.
WHOLE_GRADIENTS_PX = 1_000_000


def as_image(image) -> SnapImage:
    """`image` (an ``(H, W)`` or ``(H, W, C)`` array, or a SnapImage) ready for snapping; a TrapezeError if it is
    not an image."""
    if isinstance(image, SnapImage):
        return image
    a = np.asarray(image)
    if a.ndim == 2:
        a = a[:, :, None]
    if a.ndim != 3 or a.shape[0] < 3 or a.shape[1] < 3 or a.shape[2] < 1:
        raise TrapezeError(
            f"an image to snap to must be H x W or H x W x channels with at least 3 x 3 pixels, got shape {a.shape}: "
            "pass the photo's pixels as a numpy array"
        )
    if not (np.issubdtype(a.dtype, np.integer) or np.issubdtype(a.dtype, np.floating)):
        raise TrapezeError(f"an image to snap to must hold real numbers, got {a.dtype}: pass its pixel values")
    lo, hi = float(np.min(a)), float(np.max(a))
    span = hi - lo
    return SnapImage(pixels=a, value_range=span if math.isfinite(span) else 0.0)


def angle_between(a, b):
    """The angle between two directions modulo pi (radians, in [0, pi/2])."""
    d = np.mod(np.asarray(a) - b, np.pi)
    return np.minimum(d, np.pi - d)


def noise_variance(img: np.ndarray, value_range: float, centre: np.ndarray, half: int) -> float:
    """The image noise (variance of one pixel value, channels averaged) in the window round `centre`.

    Immerkaer's estimator: the window convolved with a kernel that cancels
    every plane and every straight edge's linear part, whose output on pure
    noise has standard deviation 6 sigma; the median of its magnitude keeps
    the edges themselves (a minority of the window) out. Never below the
    rounding of an 8-bit image of the same range (a noise-free render still
    has that).
    """
    H, W = img.shape[:2]
    cj, ci = int(math.floor(centre[0])), int(math.floor(centre[1]))
    crop = img[max(ci - half, 0):min(ci + half + 1, H), max(cj - half, 0):min(cj + half + 1, W)].astype(np.float64)
    kernel = np.array([[1.0, -2.0, 1.0], [-2.0, 4.0, -2.0], [1.0, -2.0, 1.0]])
    floor = (value_range / 255.0) ** 2 / 12.0
    if min(crop.shape[:2]) < 3:
        return floor
    var = []
    for c in range(crop.shape[2]):
        r = scipy.ndimage.convolve(crop[:, :, c], kernel, mode="nearest")[1:-1, 1:-1]
        var.append((float(np.median(np.abs(r))) / 0.6745 / 6.0) ** 2)
    return max(float(np.mean(var)), floor)


def crop_around(img: np.ndarray, centre: np.ndarray, half: int):
    """The image round `centre`, `half` px each way plus the derivative filters' margin (clipped to the image), as
    float64, and its first row and column."""
    H, W = img.shape[:2]
    margin = int(math.ceil(3 * GRADIENT_SIGMA_PX)) + 1
    cj, ci = int(math.floor(centre[0])), int(math.floor(centre[1]))
    j0, j1 = max(cj - half - margin, 0), min(cj + half + margin + 1, W)
    i0, i1 = max(ci - half - margin, 0), min(ci + half + margin + 1, H)
    return img[i0:i1, j0:j1].astype(np.float64), i0, j0


def _gradient_images(img: np.ndarray, centre: np.ndarray, half: int):
    """(C, 2, h, w) Gaussian derivatives (d/du, d/dv) of each channel of the crop of `half` px round `centre`, and
    the crop's first row and column."""
    crop, i0, j0 = crop_around(img, centre, half)
    G = np.empty((crop.shape[2], 2) + crop.shape[:2])
    for c in range(crop.shape[2]):
        G[c, 0] = scipy.ndimage.gaussian_filter(crop[:, :, c], GRADIENT_SIGMA_PX, order=(0, 1), mode="nearest")
        G[c, 1] = scipy.ndimage.gaussian_filter(crop[:, :, c], GRADIENT_SIGMA_PX, order=(1, 0), mode="nearest")
    return G, i0, j0


def tensor_images(img: np.ndarray, centre: np.ndarray, half: int):
    """(Jxx, Jxy, Jyy) images of the crop of `half` px round `centre` and the crop's first row and column."""
    G, i0, j0 = _gradient_images(img, centre, half)
    gx, gy = G[:, 0], G[:, 1]
    return np.stack([(gx * gx).sum(0), (gx * gy).sum(0), (gy * gy).sum(0)]), i0, j0


def bilinear(J: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """The images J (k, H, W) at the fractional array positions (rows, cols), bilinear (edge values outside):
    map_coordinates's order 1, for the k images at once."""
    H, W = J.shape[1:]
    rows, cols = np.clip(rows, 0, H - 1), np.clip(cols, 0, W - 1)
    r0 = np.minimum(np.floor(rows).astype(int), max(H - 2, 0))
    c0 = np.minimum(np.floor(cols).astype(int), max(W - 2, 0))
    fr, fc = rows - r0, cols - c0
    r1, c1 = np.minimum(r0 + 1, H - 1), np.minimum(c0 + 1, W - 1)
    return (J[:, r0, c0] * ((1 - fr) * (1 - fc)) + J[:, r0, c1] * ((1 - fr) * fc)
            + J[:, r1, c0] * (fr * (1 - fc)) + J[:, r1, c1] * (fr * fc))


def gradients_and_tensors(img: np.ndarray, centre: np.ndarray, half: int):
    """(G, J, i0, j0): the gradient images (:func:`_gradient_images`) of the crop round `centre`, its tensor images
    (as :func:`tensor_images`'s) and its first row and column."""
    G, i0, j0 = _gradient_images(img, centre, half)
    gx, gy = G[:, 0], G[:, 1]
    return G, np.stack([(gx * gx).sum(0), (gx * gy).sum(0), (gy * gy).sum(0)]), i0, j0
