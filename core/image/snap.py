"""Sub-pixel snapping: a mark clicked near a corner (or on an edge) moves onto it.

A corner is where straight edges meet: two of them at an L (a box's outline
against the background), three at a Y (three faces of a box), two crossing
lines at an X (a chessboard, a window grid). :func:`snap_corner` finds those
edges around the click and returns their least-squares intersection with its
covariance; :func:`snap_line_points` moves the points of a marked line across onto the
one straight edge they lie on, fitted along the line's whole length, all its
points together (a line that bends, piece by piece); where two parallel edges
are in reach (a thin band: a frame, a mullion), or no single straight edge is
there, the line stays, with a note. The steps: :func:`_piece_edge`.

The method, for one corner:

1. Gradients of a small patch (Gaussian derivatives, scipy.ndimage), kept as
   each pixel's structure tensor ``J = sum over channels of g g^T`` so colour
   edges of equal brightness count too.
2. A start: the Förstner / OpenCV ``cornerSubPix`` point, where every
   gradient is orthogonal to (p - x), i.e. ``p = (sum w J)^-1 sum w J x``,
   iterated from the click. Its tensor also says whether there is a corner
   at all (two strong, different gradient directions) or one edge, or none.
3. The edges: the gradient directions of the window around p, pooled in a
   histogram of the doubled angle (an edge's two sides have opposite
   gradients), give 2 or 3 dominant directions. Each direction's pixels in a
   band along a line through p make one edge: its normal is the principal
   direction of their summed tensors, its offset their gradient-weighted
   mean position across the band (pixels next to the corner, where two
   edges blur into each other, are left out). A chessboard's X gives two
   lines, each through both of its half-edges; a Y gives three.
4. The corner: the weighted least-squares intersection of those lines, each
   weighted by how well its position at the corner is known (its offset's
   and its angle's spread). Its covariance is the Cramér-Rao bound of the
   corner's position from the edge pixels, sigma^2 (sum g g^T)^-1, with the
   image noise sigma measured in the window itself.
5. The check along the edges: each edge is followed from the corner for
   LONG_EDGE_PX, its position across found slice by slice (the centroid of
   the gradient energy along its normal only), and a robust straight line
   fitted to where it ends; the half-edges' intersection is the corner
   again. A texture's stripes along an edge, or a ground's lines running
   into a corner, pull the window's fit but are not one straight line over
   that length: where the two corners part by more than
   MAX_LONG_DISAGREEMENT_PX the mark stays. Otherwise the answer is their
   mean, and their difference goes into the covariance (the error beyond
   the image noise that the textured faces of the synthetic example's
   Cycles renders show).

Shape-aware snapping (``snap_corner(..., neighbours=...)``): a mark that is a
corner of a known shape has its edges' directions from the shape's other
marks. Each is followed along a strip from the corner toward its neighbour
(HINT_START_PX to HINT_FRACTION of the way): a search for the straight line
most slices' anisotropic gradient energy votes for, then, slice by slice, the
step's position across from a blurred-step model of the colour's derivative
(which a texture's slope on one side does not pull), and a robust straight
fit. An edge counts when it is straight, present from near the corner on and
along most of the strip, and stands out from the strip beside it; two or more
such edges (not near-parallel) are intersected, with the covariance of their
fits. The window's method above is kept for marks without neighbours.

Never moves a mark more than ``max_move_px``; when there is no clear corner
the mark stays where it was, ``ok`` is False and ``note`` says why.

Pixel convention (core.base.conventions): the centre of the top-left pixel is
(0.5, 0.5), so array element ``image[i, j]`` is at ``(u, v) = (j + 0.5, i + 0.5)``.
Images are float arrays, ``(H, W)`` grey or ``(H, W, C)``, any scale (edge
strength is judged relative to the image's own range).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.ndimage
import scipy.special

from ..base.conventions import PIXEL_CENTRE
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
#: Edges whose directions differ by less than this are one edge (degrees).
MIN_EDGE_ANGLE_DEG = 10.0
#: A pixel belongs to a direction when its gradient is within this of it (degrees).
DIRECTION_TOLERANCE_DEG = 14.0
#: Pixels closer than this to the corner are left out of the line fits (px):
#: there the edges blur into each other and their gradients point in between.
CORNER_EXCLUSION_PX = 2.5
#: A corner's window must have gradients in two directions: the smaller
#: eigenvalue of its summed structure tensor at least this fraction of the
#: larger (0.01: two equal edges through a Gaussian window meeting at about 170 degrees).
MIN_CORNERNESS = 0.01
#: The edges' intersection and the gradients' corner (Förstner's) may differ
#: by this much (px); more means the window holds more than one corner's edges.
#: (On the clean corners of bench/snapping.py's renders and chessboards they differ
#: by at most about 0.35 px: a blurred L pulls Förstner's point inwards.)
MAX_DISAGREEMENT_PX = 0.5
#: Pixels within this distance of an edge line belong to it (px): the edge's blurred profile.
EDGE_BAND_PX = 2.2
#: The weakest gradient, relative to the strongest in the window, that still counts as an edge pixel.
MIN_EDGE_STRENGTH = 0.2
#: Below this gradient (per pixel, relative to the image's range) the window is flat.
MIN_CONTRAST = 0.01


#: The check along the edges (:func:`_long_edges`): each half-edge is followed from LONG_EDGE_START_PX to
#: LONG_EDGE_PX from the corner, one slice a pixel, and its position across found in each slice within
#: LONG_EDGE_ACROSS_PX of the window's line; a texture's stripes along an edge and a ground's lines running
#: into a corner pull the window's fit but are not straight over that length (measured on the synthetic
#: example's Cycles renders, bench/snapping.py).
LONG_EDGE_PX = 16.0
LONG_EDGE_START_PX = 4.0
LONG_EDGE_ACROSS_PX = 3.5
#: A slice's edge position is the centroid of n^T J n within this of its peak (px): a centroid of bilinear
#: samples is not pulled to pixel centres as a peak's parabola is.
LONG_EDGE_CENTROID_PX = 1.5
#: A slice is of the edge when its gradient is within this of the edge's normal (degrees).
LONG_EDGE_ALIGN_DEG = 15.0
#: The window's corner and the one along the edges may differ by this much (px): on clean renders and
#: chessboards they differ by under 0.25 px (90 %), on textured faces by up to 1.4 px.
MAX_LONG_DISAGREEMENT_PX = 0.5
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
        return float(math.sqrt(max(_eig2(self.cov[0, 0], self.cov[0, 1], self.cov[1, 1])[0][1], 0.0)))


#: What a user can do about a mark that stays (the end of its note, :func:`_stays`).
_BY_HAND = "move it onto the corner by hand if the photo shows one"
_BY_EYE = "check by eye that it is on the corner"
_ON_IT = "check that it is on the corner you meant"
_NEARER = "click nearer the corner, or allow a longer move"
_HIDDEN = "a hidden corner stays where you put it; otherwise check it by eye"


def _stays(why: str, advice: str) -> str:
    """A kept mark's note: why it stays, that it stays, and what to do."""
    return f"{why}: it stays as marked; {advice}"


def _too_far(uv: np.ndarray, moved: float, max_move_px: float) -> SnapResult:
    return _kept(uv, _stays(f"the nearest corner is {moved:.1f} px away, more than the {max_move_px:g} px a snap may "
                            "move", _NEARER))


def _kept(uv: np.ndarray, note: str) -> SnapResult:
    return SnapResult(uv=uv.copy(), cov=None, moved_px=0.0, ok=False, note=note)


# 2 x 2 symmetric algebra in closed form: LAPACK's per-call overhead (and a
# multi-threaded BLAS waking its threads) would cost more than the whole snap.


def _eig2(a: float, b: float, c: float):
    """Eigenvalues (ascending) and the unit eigenvector of the larger one of [[a, b], [b, c]]."""
    mean, half_diff = 0.5 * (a + c), 0.5 * (a - c)
    r = math.hypot(half_diff, b)
    angle = 0.5 * math.atan2(2.0 * b, a - c)
    return (mean - r, mean + r), np.array([math.cos(angle), math.sin(angle)])


def _cond2(a: float, b: float, c: float) -> float:
    """Condition number of the symmetric positive semi-definite [[a, b], [b, c]] (inf when singular)."""
    (lo, hi) = _eig2(a, b, c)[0]
    return hi / lo if lo > 0 else math.inf


def _inv2(a: float, b: float, c: float) -> np.ndarray:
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
        """The whole image's gradient and tensor images (:func:`_gradients_and_tensors`, made on first use and
        kept) when it has at most WHOLE_GRADIENTS_PX pixels, else None (a big photo's are made crop by crop)."""
        H, W = self.shape
        if H * W > WHOLE_GRADIENTS_PX:
            return None
        if not self._gradients:
            self._gradients.append(_gradients_and_tensors(self.pixels, np.array([W / 2, H / 2]), max(H, W)))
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


@dataclass
class _Patch:
    """Pixel centres and structure tensors of the part of the image around a point."""

    x: np.ndarray  # (N, 2) pixel centres (u, v)
    J: np.ndarray  # (N, 3): Jxx, Jxy, Jyy per pixel


def _patch(img: np.ndarray, centre: np.ndarray, half: int) -> _Patch:
    """Gradients of the window of `half` pixels around `centre` (clipped at the image border).

    The derivatives are taken on a slightly larger crop and its margin
    dropped, so the filter's border handling never invents an edge, except
    at the image's own border (replicated: no gradient across it).
    """
    return _window(_tensor_images(img, centre, half), img.shape[:2], centre, half)


def _window(tensors, shape, centre: np.ndarray, half: int) -> _Patch:
    """The window of `half` pixels round `centre` (clipped at the image) of tensor images (J, i0, j0) that hold it."""
    J, i0, j0 = tensors
    H, W = shape
    cj, ci = int(math.floor(centre[0])), int(math.floor(centre[1]))
    ki0, ki1 = max(ci - half, 0) - i0, min(ci + half + 1, H) - i0
    kj0, kj1 = max(cj - half, 0) - j0, min(cj + half + 1, W) - j0
    ii, jj = np.mgrid[ki0:ki1, kj0:kj1]
    x = np.column_stack([(jj + j0).ravel() + PIXEL_CENTRE, (ii + i0).ravel() + PIXEL_CENTRE])
    return _Patch(x=x, J=J[:, ii, jj].reshape(3, -1).T)


def _forstner(patch: _Patch, start: np.ndarray, radius: float, iterations: int = 12):
    """The point where the window's gradients are orthogonal to (p - x), iterated from `start`.

    Returns (p, A): A is the summed tensor of the last window (its eigenvalues
    say whether the window holds a corner), or (None, None) when it is singular.
    """
    p = start.copy()
    A = None
    s2 = (radius / 2.0) ** 2
    for _ in range(iterations):
        d2 = np.sum((patch.x - p) ** 2, axis=1)
        w = np.where(d2 <= radius * radius, np.exp(-d2 / (2 * s2)), 0.0)
        Jw = patch.J * w[:, None]
        A = np.array([[Jw[:, 0].sum(), Jw[:, 1].sum()], [Jw[:, 1].sum(), Jw[:, 2].sum()]])
        b = np.array([
            (Jw[:, 0] * patch.x[:, 0] + Jw[:, 1] * patch.x[:, 1]).sum(),
            (Jw[:, 1] * patch.x[:, 0] + Jw[:, 2] * patch.x[:, 1]).sum(),
        ])
        if _cond2(A[0, 0], A[0, 1], A[1, 1]) > 1e8:
            return None, None
        q = _inv2(A[0, 0], A[0, 1], A[1, 1]) @ b
        step = float(np.hypot(*(q - p)))
        p = q
        if step < 1e-3:
            break
    return p, A


def _directions(theta: np.ndarray, weight: np.ndarray) -> list[float]:
    """The dominant gradient directions (radians, modulo pi), strongest first, at most three.

    A weighted histogram of the doubled angle (so a gradient and its opposite
    are one direction), smoothed round the circle; its peaks above a fraction
    of the highest, no two closer than MIN_EDGE_ANGLE_DEG.
    """
    bins = 90  # 2 degrees of theta a bin
    hist, _ = np.histogram(np.mod(2 * theta, 2 * np.pi), bins=bins, range=(0, 2 * np.pi), weights=weight)
    hist = scipy.ndimage.gaussian_filter1d(hist, 1.5, mode="wrap")
    peaks = [k for k in range(bins) if hist[k] >= hist[k - 1] and hist[k] > hist[(k + 1) % bins]]
    peaks.sort(key=lambda k: -hist[k])
    if not peaks:
        return []
    top = hist[peaks[0]]
    chosen: list[float] = []
    for k in peaks:
        if hist[k] < 0.1 * top or len(chosen) == 3:
            break
        t = (k + 0.5) * np.pi / bins  # back to theta, in [0, pi)
        if all(_angle_between(t, c) >= math.radians(MIN_EDGE_ANGLE_DEG) for c in chosen):
            chosen.append(t)
    return chosen


def _angle_between(a, b):
    """The angle between two directions modulo pi (radians, in [0, pi/2])."""
    d = np.mod(np.asarray(a) - b, np.pi)
    return np.minimum(d, np.pi - d)


@dataclass
class _Line:
    n: np.ndarray  # unit normal
    d: float  # n . x = d
    centroid: np.ndarray  # weighted centre of its pixels
    var_offset: float  # relative variance of d
    var_angle: float  # relative variance of the line's angle
    members: np.ndarray  # indices (into the pixels given to the fit) of its pixels

    def var_at(self, p: np.ndarray) -> float:
        """Relative variance of the line's position across itself at the point p (weights the intersection)."""
        t = np.array([-self.n[1], self.n[0]])
        along = float(t @ (p - self.centroid))
        return self.var_offset + along * along * self.var_angle


def _fit_line(x: np.ndarray, J: np.ndarray, n0: np.ndarray, p: np.ndarray, radius: float, *,
              exclude: float = CORNER_EXCLUSION_PX, band: float = EDGE_BAND_PX) -> _Line | None:
    """The straight edge near the line through `p` with normal `n0`, from the pixels `x` and their tensors `J`.

    The edge's pixels are those within `band` of the line (its blurred
    profile) and between `exclude` and `radius` from p along it: a region
    symmetric across the line, so the profile's centre is not pulled to one
    side. Its normal is the principal direction of their summed gradient
    tensors (exact on a straight edge, whatever the region's shape) and its
    offset the gradient-energy-weighted mean of n . x across the profile.
    Three passes, each gathering the pixels round the previous fit (an edge
    the start missed by a pixel is still found; a parallel edge further away
    is left out).
    """
    n, d = n0, float(n0 @ p)
    energy = J[:, 0] + J[:, 2]
    members = None
    for _ in range(3):
        t = np.array([-n[1], n[0]])
        along = np.abs((x - p) @ t)
        near = (np.abs(x @ n - d) <= band) & (along <= radius) & (along >= exclude)
        if np.count_nonzero(near) < 6:
            return None
        Js = J[near].sum(0)
        n_new = _eig2(Js[0], Js[1], Js[2])[1]
        if n_new @ n0 < 0:
            n_new = -n_new
        # Turned far from the starting direction: these pixels are not one edge of that direction.
        if math.degrees(math.acos(min(1.0, abs(float(n_new @ n0))))) > DIRECTION_TOLERANCE_DEG:
            return None
        # Tapered across the band, so the profile's centre does not depend on
        # where the band's edge falls between pixel centres.
        w = energy[near] * np.exp(-0.5 * ((x[near] @ n - d) / (0.6 * band)) ** 2)
        n, d = n_new, float((w * (x[near] @ n_new)).sum() / w.sum())
        members = np.flatnonzero(near)
    w = energy[members]
    c = (w[:, None] * x[members]).sum(0) / w.sum()
    t = np.array([-n[1], n[0]])
    along = (x[members] - c) @ t
    spread = (w * along * along).sum() / w.sum()
    if spread < 1.0:  # the pixels are a blob, not a stretch of edge
        return None
    return _Line(n=n, d=d, centroid=c, var_offset=1.0 / w.sum(), var_angle=1.0 / (w * along * along).sum(),
                 members=members)


def _intersect(lines: list[_Line], p_ref: np.ndarray) -> np.ndarray | None:
    """Weighted least-squares intersection of the lines (None if they do not cross)."""
    p = p_ref
    for _ in range(2):  # the weights depend (a little) on where the corner is
        inv_var = np.array([1.0 / ln.var_at(p) for ln in lines])
        N = np.array([ln.n for ln in lines])
        dvec = np.array([ln.d for ln in lines])
        A = (N.T * inv_var) @ N
        if _cond2(A[0, 0], A[0, 1], A[1, 1]) > 1e6:
            return None
        p = _inv2(A[0, 0], A[0, 1], A[1, 1]) @ ((N.T * inv_var) @ dvec)
    return p


def _noise_variance(img: np.ndarray, value_range: float, centre: np.ndarray, half: int) -> float:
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


def _corner_covariance(J: np.ndarray, noise_sq: float) -> np.ndarray | None:
    """The covariance (px^2) of a corner located from edge pixels with tensors `J` under image noise.

    A shift delta of the corner changes each pixel's value by -g . delta, so
    with pixel noise of variance sigma^2 the least-squares shift has
    covariance sigma^2 (sum g g^T)^-1: the Cramér-Rao bound of the corner's
    position from those pixels, which the line fits approach. (The fits' own
    residuals are not used: across an edge they measure its blur, not noise.)
    """
    Js = J.sum(0)
    if len(J) < 4 or _cond2(Js[0], Js[1], Js[2]) > 1e8:
        return None
    return EFFICIENCY_FACTOR * noise_sq * _inv2(Js[0], Js[1], Js[2]) + MODEL_SIGMA_PX**2 * np.eye(2)


def snap_corner(image, uv, *, radius_px: float = DEFAULT_RADIUS_PX, max_move_px: float = DEFAULT_MAX_MOVE_PX,
                neighbours=None) -> SnapResult:
    """Refine the mark `uv` (pixels) to the corner of the image near it.

    See the module's docstring for the method. Returns the intersection of
    the 2 or 3 edges that meet near the click, with its covariance; or the
    mark unchanged with a note when the window shows no edges, one edge only,
    edges that do not meet in one point, or a corner further than
    `max_move_px` from the click.

    `neighbours` ((N, 2) pixels, optional): the marks the corner has an edge
    to in its shape (a box corner's three, a trapezium corner's two; see
    core.image.snap_project.corner_neighbours). Then each edge is fitted along a
    strip toward its neighbour instead (:func:`_hinted_edge`: far longer than
    the window, its direction known to a degree or two), only edges present
    from the corner on are kept, and two or more of them are intersected; the
    mark stays when fewer are clear (a corner hidden behind something: its
    edges start beyond what hides it).
    """
    img = as_image(image)
    if neighbours is not None and len(neighbours):
        return _snap_hinted(img.pixels, img.value_range, np.asarray(uv, float).reshape(2),
                            np.asarray(neighbours, float).reshape(-1, 2), max_move_px)
    return _snap_corner(img.pixels, img.value_range, uv, radius_px, max_move_px)


def _snap_corner(img, value_range, uv, radius_px, max_move_px) -> SnapResult:
    uv = np.asarray(uv, dtype=float).reshape(2)
    H, W = img.shape[:2]
    if not (np.all(np.isfinite(uv)) and 0.0 <= uv[0] <= W and 0.0 <= uv[1] <= H):
        return _kept(uv, f"the mark is outside the image ({W} x {H} px), where there is nothing to snap to: it stays "
                         "as marked")
    if value_range <= 0.0:
        return _kept(uv, "the image is blank (one colour), with no edges to snap to: it stays as marked")
    half = int(math.ceil(radius_px + max_move_px)) + 2
    # One set of gradients for the window and for the check along the edges (which reaches further).
    tensors = _tensor_images(img, uv, max(half, _LONG_HALF + int(math.ceil(max_move_px))))
    patch = _window(tensors, img.shape[:2], uv, half)
    strength = patch.J[:, 0] + patch.J[:, 2]
    if math.sqrt(float(strength.max()) / img.shape[2]) < MIN_CONTRAST * value_range:
        return _kept(uv, _stays("no edges near the mark (a flat part of the image)", _ON_IT))
    p0, A = _forstner(patch, uv, radius_px)
    if p0 is None:
        return _kept(uv, _stays("no corner near the mark (one edge only)", _BY_HAND))
    ev = _eig2(A[0, 0], A[0, 1], A[1, 1])[0]
    if ev[0] < MIN_CORNERNESS * ev[1]:
        return _kept(uv, _stays("no corner near the mark (one edge only, or two meeting almost in a straight line)",
                                _BY_HAND))
    if float(np.hypot(*(p0 - uv))) > max_move_px + radius_px / 2:
        return _kept(uv, _stays(f"no corner within {max_move_px:g} px of the mark", _NEARER))
    p = p0
    lines: list[_Line] = []
    for _ in range(2):  # the second pass centres the window on the first pass's corner
        lines, edge_x, edge_J = _edge_lines(patch, p, radius_px)
        if len(lines) < 2:
            return _kept(uv, _stays("no corner near the mark (fewer than two straight edges meet there)", _BY_HAND))
        q = _intersect(lines, p)
        if q is None:
            return _kept(uv, _stays("no corner near the mark (the edges found are nearly parallel)", _BY_HAND))
        if float(np.hypot(*(q - p))) > radius_px / 2:
            return _kept(uv, _stays("no corner near the mark (the edges found do not meet there)", _BY_HAND))
        p = q
    moved = float(np.hypot(*(p - uv)))
    if moved > max_move_px:
        return _too_far(uv, moved, max_move_px)
    # Two estimates of one corner must agree: the edges' intersection, and the
    # point where the gradients round it are orthogonal to (p - x). Where
    # texture or a hidden corner crowds the window they part.
    check, _ = _forstner(patch, p, radius_px, iterations=3)
    if check is None or float(np.hypot(*(check - p))) > MAX_DISAGREEMENT_PX:
        return _kept(uv, _stays("no clear corner near the mark (its edges and its gradients disagree: texture or "
                                "clutter)", _BY_EYE))
    used = np.unique(np.concatenate([ln.members for ln in lines]))
    cov = _corner_covariance(edge_J[used], _noise_variance(img, value_range, p, int(math.ceil(radius_px))))
    if cov is None:
        return _kept(uv, _stays("no corner near the mark (its edges are too short to measure)", _BY_EYE))
    # The same corner again, from each edge followed along its length: where they part, the window's fit was
    # texture's or clutter's. Both are estimates of one corner (the window's is the more precise on a clean
    # edge, the long one the more robust): the answer is their mean, and their difference is evidence of the
    # error beyond the image noise, so it goes into the covariance.
    along = _long_edges(tensors, p, lines)
    if along is None:
        return _kept(uv, _stays("no clear corner near the mark (its edges are not straight along their length: "
                                "texture or clutter)", _BY_EYE))
    q, cov_along = along
    d = q - p
    # Under image noise the two part by chance too: allowed NOISE_DISAGREEMENT_SIGMAS std of the image noise's
    # share on top (the window's covariance, from the noise measured in the window, counted for both; not the
    # along-edge fit's scatter, which a texture inflates).
    both = 2.0 * (cov - MODEL_SIGMA_PX**2 * np.eye(2))  # (without the model floor: it is no noise)
    noise_px = math.sqrt(max(_eig2(both[0, 0], both[0, 1], both[1, 1])[0][1], 0.0))
    if float(np.hypot(*d)) > MAX_LONG_DISAGREEMENT_PX + NOISE_DISAGREEMENT_SIGMAS * noise_px:
        return _kept(uv, _stays("no clear corner near the mark (its edges near it and along their length disagree: "
                                "texture or clutter)", _BY_EYE))
    p = 0.5 * (p + q)
    moved = float(np.hypot(*(p - uv)))
    if moved > max_move_px:
        return _too_far(uv, moved, max_move_px)
    # The noise parts of two estimates averaged, and the disagreement as the evidence of their errors beyond
    # the noise (a mean of two independent errors has a quarter of their difference's square; doubled, as one
    # difference is often small by chance). Measured (bench/snapping.py): mean chi^2/2 0.2-0.5 on clean and
    # noisy numpy renders (conservative), 2.2 on the Cycles renders' textured boxes.
    cov = 0.25 * (cov + cov_along) + 0.5 * np.outer(d, d)
    return SnapResult(uv=p, cov=cov, moved_px=moved, ok=True)


def _crop(img: np.ndarray, centre: np.ndarray, half: int):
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
    crop, i0, j0 = _crop(img, centre, half)
    G = np.empty((crop.shape[2], 2) + crop.shape[:2])
    for c in range(crop.shape[2]):
        G[c, 0] = scipy.ndimage.gaussian_filter(crop[:, :, c], GRADIENT_SIGMA_PX, order=(0, 1), mode="nearest")
        G[c, 1] = scipy.ndimage.gaussian_filter(crop[:, :, c], GRADIENT_SIGMA_PX, order=(1, 0), mode="nearest")
    return G, i0, j0


def _tensor_images(img: np.ndarray, centre: np.ndarray, half: int):
    """(Jxx, Jxy, Jyy) images of the crop of `half` px round `centre` and the crop's first row and column."""
    G, i0, j0 = _gradient_images(img, centre, half)
    gx, gy = G[:, 0], G[:, 1]
    return np.stack([(gx * gx).sum(0), (gx * gy).sum(0), (gy * gy).sum(0)]), i0, j0


def _bilinear(J: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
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


def _edge_slices(J, i0, j0, p, n, sides=(1, -1)) -> list[tuple]:
    """Along the half-edges from p in directions ``side * t`` (t the tangent of normal n), one tuple a side: per
    slice (one a pixel, from LONG_EDGE_START_PX to LONG_EDGE_PX), its distance s from p, the edge's offset across
    (along n), whether that slice shows one edge aligned with n, the strongest slice's gradient energy and each
    slice's (whether a slice is strong enough is :func:`_strong`'s to say)."""
    t = np.array([-n[1], n[0]])
    s = np.arange(LONG_EDGE_START_PX, LONG_EDGE_PX + 1e-9, 1.0)
    signed = np.concatenate([side * s for side in sides])  # every side's slices in one pass
    o = np.arange(-LONG_EDGE_ACROSS_PX, LONG_EDGE_ACROSS_PX + 1e-9, 0.25)
    pts = p + signed[:, None, None] * t + o[None, :, None] * n
    Jxx, Jxy, Jyy = _bilinear(J, pts[..., 1] - PIXEL_CENTRE - i0, pts[..., 0] - PIXEL_CENTRE - j0)
    nJn = Jxx * n[0] ** 2 + 2 * Jxy * n[0] * n[1] + Jyy * n[1] ** 2  # the gradient's energy along the normal only
    rows = np.arange(len(signed))
    k = np.argmax(nJn, axis=1)
    window = np.abs(o[None, :] - o[k][:, None]) <= LONG_EDGE_CENTROID_PX
    w = np.where(window, nJn, 0.0)
    offset = (w * o).sum(1) / np.maximum(w.sum(1), 1e-300)
    peak = nJn[rows, k]
    inside = (o[k] - LONG_EDGE_CENTROID_PX >= o[0]) & (o[k] + LONG_EDGE_CENTROID_PX <= o[-1])
    aligned = peak >= math.cos(math.radians(LONG_EDGE_ALIGN_DEG)) ** 2 * (Jxx + Jyy)[rows, k]
    ok = inside & aligned
    out = []
    for i in range(len(sides)):
        part = slice(i * len(s), (i + 1) * len(s))
        out.append((s, offset[part], ok[part], float(peak[part].max()), peak[part]))
    return out


def _strong(slices, ref: float):
    """:func:`_edge_slices`'s slices, those weaker than MIN_EDGE_STRENGTH of `ref` (a gradient energy) no edge."""
    s, offset, ok, top, peak = slices
    return s, offset, ok & (peak >= MIN_EDGE_STRENGTH**2 * ref) & (peak > 0), top, peak


def _straight_fit(s, y, ok):
    """A line y = a + b s through the slices' offsets, the slices off it by more than 3 robust std left out.

    Returns (a, b, var of a) or None when fewer than 5 slices or under 60 % of them are on one straight line.
    """
    fit = _robust_line(s, y, ok, iterations=5)
    if fit is None or np.count_nonzero(fit[3]) < 0.6 * len(s):
        return None
    return fit[:3]


#: How far round the corner the check along the edges reads the gradients (px).
_LONG_HALF = int(math.ceil(LONG_EDGE_PX + LONG_EDGE_ACROSS_PX)) + 2


def _long_edges(tensors, p, lines: list[_Line]):
    """The corner again from its edges followed along their length (see LONG_EDGE_PX), and its covariance.

    Each edge of the window's fit is followed on the side(s) of p where it is (an X's lines on both): in each
    slice across it, the centroid of the gradient energy along its normal, along its arm (:func:`_arm`: to
    where the edge ends); one robust straight line through the slices of both its arms where it has two (an
    X's line runs through the corner: fitted across it, not extrapolated to it from each side), else through
    its one arm; the corner is the weighted least-squares intersection of those lines, its covariance from
    their scatter about them. None when an edge is not one straight line along its length.
    """
    J, i0, j0 = tensors  # (round the click: they reach _LONG_HALF round p, within max_move of it)
    N, dvec, inv_var = [], [], []
    for ln in lines:
        n = ln.n / np.linalg.norm(ln.n)
        # Strong against the edge's own strength, whichever side it is on: beyond an L's corner the
        # line's continuation has only faint gradients, which must not count as an edge of their own.
        both = _edge_slices(J, i0, j0, p, n)
        ref = max(sl[3] for sl in both)
        sides = [(side, sl) for side, sl in zip((1, -1), (_strong(sl, ref) for sl in both)) if sl[2].mean() >= 0.5]
        if not sides:
            return None
        arms = []
        for side, (s, offset, ok, *_) in sides:
            arm = _arm(s, ok)
            if arm is None:
                return None
            arms.append((side * s[arm], offset[arm], ok[arm]))
        fits = [_straight_fit(*arm) for arm in arms]
        if len(fits) == 2 and None not in fits and _angle_deg(fits[0][1], fits[1][1]) <= LONG_EDGE_MAX_BEND_DEG:
            # An X's line, straight through the corner: fitted across it, not extrapolated to it from each side.
            fits = [_straight_fit(*(np.concatenate(x) for x in zip(*arms)))]
        for fit in fits:
            if fit is None:
                return None
            a, b, var_a = fit
            t = np.array([-n[1], n[0]])
            direction = (t + b * n) / math.hypot(1.0, b)
            normal = np.array([-direction[1], direction[0]])
            N.append(normal)
            dvec.append(float(normal @ (p + a * n)))
            inv_var.append(1.0 / max(var_a, 1e-8))
    N, dvec, inv_var = np.array(N), np.array(dvec), np.array(inv_var)
    A = (N.T * inv_var) @ N
    if _cond2(A[0, 0], A[0, 1], A[1, 1]) > 1e6:
        return None
    cov = _inv2(A[0, 0], A[0, 1], A[1, 1])
    return cov @ ((N.T * inv_var) @ dvec), cov + MODEL_SIGMA_PX**2 * np.eye(2)


def _angle_deg(b1: float, b2: float) -> float:
    """The angle (degrees) between two arms' directions from their slopes across (each against the signed s)."""
    return abs(math.degrees(math.atan(b1) - math.atan(b2)))


#: Two arms on either side of a corner, from one of the window's lines, are one straight line when their
#: directions differ by at most this (degrees): a Y's two edges merged in the window (under MIN_EDGE_ANGLE_DEG
#: apart) bend more, a lens's curve over an arm far less.
LONG_EDGE_MAX_BEND_DEG = 4.0


#: An arm of a junction (:func:`_arm`) that ends before LONG_EDGE_PX (the next corner, or a chessboard's outer
#: squares meeting its white margin) loses its last LONG_EDGE_END_TRIM slices, where the edge turns into the
#: square's own corner and its centroid is pulled; what is left must reach LONG_EDGE_MIN_ARM_PX from the corner.
LONG_EDGE_END_TRIM = 2
LONG_EDGE_MIN_ARM_PX = 8.0


def _arm(s, ok) -> slice | None:
    """The slices of one arm of a junction: from the first slice of edge (next to the corner a stronger edge may
    hide this one) to where the edge ends (three slices in a row without it), trimmed where it ends (see
    LONG_EDGE_END_TRIM); None when the arm is shorter than LONG_EDGE_MIN_ARM_PX."""
    first = int(np.argmax(ok))
    gap = np.convolve(~ok[first:], np.ones(3), mode="valid") >= 3
    end = first + int(np.argmax(gap)) - LONG_EDGE_END_TRIM if gap.any() else len(s)
    if end <= first or s[end - 1] < LONG_EDGE_MIN_ARM_PX:
        return None
    return slice(first, end)


def _edge_lines(patch: _Patch, p: np.ndarray, radius_px: float):
    """The straight edges of the window of `radius_px` around p that pass near p.

    Returns (lines, x, J): the lines, and the edge pixels and tensors their
    ``members`` index.
    """
    d = np.hypot(*(patch.x - p).T)
    ring = (d <= radius_px + EDGE_BAND_PX) & (d >= CORNER_EXCLUSION_PX)
    J, x = patch.J[ring], patch.x[ring]
    strength = J[:, 0] + J[:, 2]
    if strength.size == 0 or strength.max() <= 0:
        return [], x, J
    strong = strength >= MIN_EDGE_STRENGTH**2 * strength.max()
    J, x, strength = J[strong], x[strong], strength[strong]
    theta = 0.5 * np.arctan2(2 * J[:, 1], J[:, 0] - J[:, 2])  # gradient direction, modulo pi
    lines = []
    directions = _directions(theta, np.sqrt(strength))
    for t in directions:
        # Each pixel goes to one direction only: the tolerance shrinks when two directions are close.
        gaps = [float(_angle_between(t, o)) for o in directions if o != t]
        tolerance = min([math.radians(DIRECTION_TOLERANCE_DEG)] + [0.5 * g for g in gaps])
        member = np.flatnonzero(_angle_between(theta, t) <= tolerance)
        n0 = np.array([math.cos(t), math.sin(t)])
        line = _fit_line(x[member], J[member], n0, p, radius_px)
        if line is None:
            continue
        line.members = member[line.members]
        # Two directions may have converged on one edge (one split in two by noise): keep the first.
        angle = math.atan2(line.n[1], line.n[0])
        if all(_angle_between(angle, math.atan2(o.n[1], o.n[0])) >= math.radians(MIN_EDGE_ANGLE_DEG) for o in lines):
            lines.append(line)
    return lines, x, J


# --------------------------------------------------------------------------- points on an edge


#: A marked line's edge is followed in slices across it, one a pixel along the line (or along each piece between
#: two of its points), leaving out LINE_END_PX round each marked point (a segment ends where other edges meet it:
#: a corner, a crossing, the next square of a chessboard), and reaching across as far as a point may move plus
#: LINE_ACROSS_MARGIN_PX (the search window).
LINE_END_PX = 3.0
LINE_ACROSS_MARGIN_PX = 1.5
#: A piece's edge is one straight line through at least LINE_MIN_SLICES of its slices and LINE_MIN_FRACTION of
#: them, scattering about it by at most LINE_MAX_SCATTER_PX (robust std): else it is not one straight edge there.
LINE_MIN_SLICES = 8
LINE_MIN_FRACTION = 0.6
LINE_MAX_SCATTER_PX = 0.5
#: A second edge in the window (:func:`_second_edge`): parallel to the one found, at least
#: LINE_PARALLEL_SEPARATION_PX from it, with LINE_PARALLEL_RATIO of its energy or more (LINE_FAINT_RATIO when it
#: lies nearer the marks), or a rise and a fall of the brightness in the same slices, the smaller LINE_BAND_RATIO
#: of the larger: the line lies on a thin band (a window frame, a mullion, a kerb), and which of its edges was
#: meant is not the snap's to guess.
LINE_PARALLEL_SEPARATION_PX = 1.5
LINE_PARALLEL_RATIO = 0.4
LINE_FAINT_RATIO = 0.1
LINE_BAND_RATIO = 0.25
#: A piece between two of a line's points, fitted on its own, must agree with the line's one straight fit within
#: this (px) plus NOISE_DISAGREEMENT_SIGMAS std of the two (:func:`_bends`), else the line is fitted piece by piece.
LINE_MAX_DISAGREEMENT_PX = 0.25
#: The error of a line's points about the camera model on a real photo, beyond what its image shows (px, across):
#: a lens's bend, an edge not quite straight or not quite parallel to its set, the edge's own profile. Measured
#: on the 54 York Urban photos of bench/snapping.py (the scatter of the snapped lines about their vanishing
#: points, 0.33 px, against the 0.12 px their images claimed); every snapped line point's variance includes it.
LINE_MODEL_SIGMA_PX = 0.3
#: The slices' positions across are sampled this finely (px).
_ACROSS_STEP_PX = 0.25


@dataclass(frozen=True)
class _PieceEdge:
    """The straight edge along one piece of a marked line, from p (s = 0) to q (s = length) along t, in offsets
    across it along n: y(s) = a + b (s - s_mean), a and b independent with variances var_a and var_b."""

    p: np.ndarray
    t: np.ndarray
    n: np.ndarray
    a: float
    b: float
    s_mean: float
    var_a: float
    var_b: float

    def foot(self, x: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
        """Where the point x goes on the edge (across only), the variance of that place across, and the normal."""
        s = float(self.t @ (x - self.p))
        normal = (self.n - self.b * self.t) / math.hypot(1.0, self.b)
        on = self.p + self.s_mean * self.t + self.a * self.n  # a point of the edge
        return x - normal * float(normal @ (x - on)), self.var_a + (s - self.s_mean) ** 2 * self.var_b, normal

    def coefficients(self, x: np.ndarray) -> tuple[float, float]:
        """The weights of (a, b) in the edge's offset at the point x (for the points' joint covariance)."""
        return 1.0, float(self.t @ (x - self.p)) - self.s_mean


def snap_line_points(image, points, *, max_move_px: float = DEFAULT_MAX_MOVE_PX) -> list[SnapResult]:
    """Move the points of one marked line ((N, 2) pixels, N >= 2, in order along it) across onto the edge it lies on.

    The line's edge is fitted as one straight line from its first point to its last (its slices across,
    :func:`_piece_edge`), all its points together, and each point moves to its foot on it; a line of three or more
    points whose pieces between them part from that straight line (a lens's curve) is fitted piece by piece
    instead, each point to its foot on its pieces' edges (an inner point: the mean of its two pieces', which must
    agree). The line snaps as a whole or not at all: where it shows no single straight edge (none, or two parallel
    edges of a thin band within the window), where a point would move further than `max_move_px` or off the
    photo, every point stays, with a note saying why. The covariance across the edge
    is the fit's own (from the slices' scatter about it, never below the image noise's bound), scaled so that the
    points, which share their pieces' fits, are not counted as more independent than they are; along the edge a
    point is where it was clicked (a line's residual is its distance across), given 1 px^2 there.
    """
    image = as_image(image)
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    if not np.all(np.isfinite(pts)):
        return [_kept(p, "a point of the line is not a number: mark it again") for p in pts]
    n0, why = _line_normal(pts)
    if n0 is None:
        return [_kept(p, why) for p in pts]
    if image.value_range <= 0.0:
        return [_kept(p, "the image is blank: there is no edge to snap to") for p in pts]
    # Along the line (a line's points marked out of order still make one line): one straight edge from its first
    # point to its last, unless the line has more points and its pieces bend (a lens's curve): then each piece.
    order = np.argsort(pts @ np.array([-n0[1], n0[0]]), kind="stable")
    ordered = pts[order]
    whole, why = _piece_edge(image, ordered[0], ordered[-1], max_move_px, inner=ordered[1:-1])
    if whole is not None and not (len(pts) > 2 and _bends(image, ordered, whole, max_move_px)):
        snapped = _line_feet(image, ordered, [whole], [[0]] * len(pts), max_move_px)
    elif len(pts) == 2:
        return [_kept(p, why.format(where="")) for p in pts]
    else:
        pieces = []
        for k in range(len(pts) - 1):
            edge, piece_why = _piece_edge(image, ordered[k], ordered[k + 1], max_move_px)
            if edge is None:  # (the whole line's reason where it had no straight edge, else this piece's)
                i, j = sorted((int(order[k]) + 1, int(order[k + 1]) + 1))
                where = f" between its points {i} and {j}"
                note = why.format(where="") if whole is None else piece_why.format(where=where)
                return [_kept(p, note) for p in pts]
            pieces.append(edge)
        owners = [[k for k in (i - 1, i) if 0 <= k < len(pieces)] for i in range(len(pts))]
        snapped = _line_feet(image, ordered, pieces, owners, max_move_px)
    out = [snapped[0]] * len(pts)
    for k, r in zip(order, snapped):
        out[k] = r if r.ok else _kept(pts[k], r.note)
    return out


def _bends(image: SnapImage, ordered: np.ndarray, whole, max_move_px: float) -> bool:
    """Whether the line's points leave its one straight edge `whole` (fitted from its first point to its last): a
    piece between two of them, long enough to fit on its own, whose edge parts from `whole` at one of its ends by
    more than LINE_MAX_DISAGREEMENT_PX and NOISE_DISAGREEMENT_SIGMAS std (a lens bends the line, or its points
    follow two edges)."""
    for k in range(len(ordered) - 1):
        piece, _ = _piece_edge(image, ordered[k], ordered[k + 1], max_move_px)
        if piece is None:
            continue
        for x in ordered[k:k + 2]:
            (f1, v1, n1), (f2, v2, _) = whole.foot(x), piece.foot(x)
            if abs(n1 @ (f1 - f2)) > LINE_MAX_DISAGREEMENT_PX + NOISE_DISAGREEMENT_SIGMAS * math.sqrt(v1 + v2):
                return True
    return False


def snap_line_point(image, points, index: int, *, max_move_px: float = DEFAULT_MAX_MOVE_PX) -> SnapResult:
    """Point `index` of a marked line through `points` snapped as :func:`snap_line_points` snaps the line (the
    marking tool, as one point of a line is placed: the others are left where they are)."""
    return snap_line_points(image, points, max_move_px=max_move_px)[index]


def _line_normal(pts: np.ndarray):
    """(the unit normal of the line through the points, None) or (None, why there is no line)."""
    if len(pts) < 2:
        return None, "a line needs two or more points: mark its other end"
    c = pts.mean(0)
    _, _, vt = np.linalg.svd(pts - c)
    direction = vt[0]
    if float(np.ptp((pts - c) @ direction)) < 2.0:
        return None, "the line's points are too close together to give its direction: mark them further apart"
    return np.array([-direction[1], direction[0]]), None


def _line_feet(image: SnapImage, pts: np.ndarray, pieces: list, owners: list, max_move_px: float) -> list[SnapResult]:
    """Every point of a line on its pieces' edges (point i on those of `owners[i]`, one or two: see
    snap_line_points), with covariances, or all of them kept."""
    H, W = image.shape
    feet, variances, normals = [], [], []
    rows = np.zeros((len(pts), 2 * len(pieces)))  # each point's offset as a combination of the pieces' (a, b)
    for i, x in enumerate(pts):
        own = owners[i]
        got = [pieces[k].foot(x) for k in own]
        if len(got) == 2:
            (f1, v1, n1), (f2, v2, n2) = got
            # On a real photo two pieces part by more than their fits say (a piece's edge is biased by its
            # polarity, LINE_MODEL_SIGMA_PX: a chessboard row's alternate): their parting is allowed that, and
            # goes into the point's variance as the evidence of their errors.
            gap = float(abs(n1 @ (f1 - f2)))
            if gap > NOISE_DISAGREEMENT_SIGMAS * math.sqrt(v1 + v2 + 2 * LINE_MODEL_SIGMA_PX**2):
                return [_kept(p, f"the edge bends or breaks at its point {i + 1} (the pieces either side of it "
                                 f"place it {gap:.1f} px apart): add a point where it bends, or move this one")
                        for p in pts]
            w1, w2 = v2 / (v1 + v2), v1 / (v1 + v2)
            got = [(w1 * f1 + w2 * f2, v1 * v2 / (v1 + v2) + 0.25 * gap * gap, (n1 + n2) / np.linalg.norm(n1 + n2))]
            weights = (w1, w2)
        else:
            weights = (1.0,)
        foot, var, normal = got[0]
        for k, w in zip(own, weights):
            rows[i, 2 * k:2 * k + 2] = w * np.array(pieces[k].coefficients(x))
        feet.append(foot)
        variances.append(var)
        normals.append(normal)
    # The points share their pieces' fits: as independent marks (the solver's view) they would claim more than
    # the fits know. Their variances are scaled until the diagonal covers the joint covariance.
    piece_var = np.concatenate([[e.var_a, e.var_b] for e in pieces])
    joint = (rows * piece_var) @ rows.T
    d = 1.0 / np.sqrt(np.diag(joint))
    scale = max(1.0, float(np.linalg.eigvalsh(joint * np.outer(d, d))[-1]))
    out = []
    for x, foot, var, normal in zip(pts, feet, variances, normals):
        t = np.array([-normal[1], normal[0]])
        # A foot off the photo slides along the edge onto its border (along the edge a line's point carries no
        # information): a snapped mark is always in the photo.
        foot = _slid_inside(foot, t, W, H)
        moved = math.inf if foot is None else float(np.hypot(*(foot - x)))
        if foot is None:
            return [_kept(p, "the line's edge runs off the photo at one of its ends: it stays as marked") for p in pts]
        if moved > max_move_px:
            return [_kept(p, f"the line's edge is {moved:.1f} px from one of its points, more than the "
                             f"{max_move_px:g} px a snap may move: it stays as marked") for p in pts]
        cov = (scale * var + MODEL_SIGMA_PX**2 + LINE_MODEL_SIGMA_PX**2) * np.outer(normal, normal) + np.outer(t, t)
        out.append(SnapResult(uv=foot, cov=cov, moved_px=moved, ok=True))
    return out


def _slid_inside(x: np.ndarray, t: np.ndarray, W: int, H: int) -> np.ndarray | None:
    """x, or the point of the line through x along t nearest it inside [0, W] x [0, H] when that is at most
    LINE_END_PX away; None when there is none that near."""
    lo, hi = -LINE_END_PX, LINE_END_PX
    for c, size in ((0, W), (1, H)):
        if abs(t[c]) < 1e-12:
            if not 0.0 <= x[c] <= size:
                return None
            continue
        a, b = (0.0 - x[c]) / t[c], (size - x[c]) / t[c]
        lo, hi = max(lo, min(a, b)), min(hi, max(a, b))
    if lo > hi:
        return None
    y = x + min(max(0.0, lo), hi) * t
    return np.clip(y, 0.0, [W, H])  # (round-off at the border)


def _gradients_and_tensors(img: np.ndarray, centre: np.ndarray, half: int):
    """(G, J, i0, j0): the gradient images (:func:`_gradient_images`) of the crop round `centre`, its tensor images
    (as :func:`_tensor_images`'s) and its first row and column."""
    G, i0, j0 = _gradient_images(img, centre, half)
    gx, gy = G[:, 0], G[:, 1]
    return G, np.stack([(gx * gx).sum(0), (gx * gy).sum(0), (gy * gy).sum(0)]), i0, j0


def _strip_gradients(image: SnapImage, p, t, n, s, o) -> tuple[np.ndarray, np.ndarray]:
    """At p + s t + o n: nJn, tJt and nJt ((3, len(s), len(o)), as :func:`_strip` samples them) and every channel's
    signed derivative across (along n; (C, len(s), len(o))), from the image's gradients (SnapImage.gradients) or,
    for a big photo, those of crops along the strip (one for each _LINE_CHUNK px of it: a long diagonal line needs
    no crop of its whole bounding box)."""
    C = image.pixels.shape[2]
    tensors, across = np.zeros((3, len(s), len(o))), np.zeros((C, len(s), len(o)))
    reach = float(np.max(np.abs(o))) + 2.0
    whole = image.gradients()
    chunk = len(s) if whole is not None else _LINE_CHUNK
    for start in range(0, len(s), chunk):
        part = slice(start, start + chunk)
        sp = s[part]
        centre = p + 0.5 * (sp[0] + sp[-1]) * t
        half = int(math.ceil(0.5 * (sp[-1] - sp[0]) + reach)) + 1
        G, J, i0, j0 = whole or _gradients_and_tensors(image.pixels, centre, half)
        tensors[:, part] = _strip(J, i0, j0, p, t, n, sp, o)
        pts = p + sp[:, None, None] * t + o[None, :, None] * n
        g = _bilinear(G.reshape(2 * C, *G.shape[2:]), pts[..., 1] - PIXEL_CENTRE - i0, pts[..., 0] - PIXEL_CENTRE - j0)
        across[:, part] = g[0::2] * n[0] + g[1::2] * n[1]
    return tensors, across


#: Slices of a line's edge read from one crop's tensor images (px along the line).
_LINE_CHUNK = 48


def _piece_edge(image: SnapImage, p: np.ndarray, q: np.ndarray, max_move_px: float, inner=()):
    """The straight edge along the piece of a marked line from p to q, or the reason there is none.

    1. Slices across the piece (one a pixel, LINE_END_PX clear of its ends, inside the photo); in each, the
       anisotropic gradient energy across (n^T J n less t^T J t: an edge's gradients are all across it, a
       texture's are not) at offsets up to the window's reach.
    2. The search: the straight line, its two ends each within `max_move_px` of the marked ones, that most
       slices vote for (each slice's energy normalised: one strong blob is one vote).
    3. Thin bands: the energy along that line shifted parallel to itself across the window; a second peak
       LINE_PARALLEL_SEPARATION_PX away or more, LINE_PARALLEL_RATIO as strong or stronger, is a second edge.
    4. The fit: in each slice, the centroid of the energy within LONG_EDGE_CENTROID_PX of the line; a robust
       straight line through them (:func:`_robust_line`), repeated round the new line.
    5. Its variance: from the slices' scatter about it (neighbouring slices share pixels: counted as
       1 / LONG_EDGE_CORRELATION independent ones), never below the image noise's bound (Cramér-Rao, as a
       corner's, times EFFICIENCY_FACTOR).

    Returns (_PieceEdge, None) or (None, why): `why` has a ``{where}`` for the caller to name the piece.
    """
    img, rng = image.pixels, image.value_range
    H, W = image.shape
    length = float(np.hypot(*(q - p)))
    t = (q - p) / max(length, 1e-12)
    n = np.array([-t[1], t[0]])
    s = np.arange(LINE_END_PX, length - LINE_END_PX + 1e-9, 1.0)
    for x in np.asarray(inner, float).reshape(-1, 2):  # the line's other marked points: corners, crossings too
        s = s[np.abs(s - float(t @ (x - p))) > LINE_END_PX]
    reach = max_move_px + LINE_ACROSS_MARGIN_PX
    o = np.arange(-reach - LONG_EDGE_CENTROID_PX, reach + LONG_EDGE_CENTROID_PX + 1e-9, _ACROSS_STEP_PX)
    if len(s):
        ends = [p + s[:, None] * t + sign * o[-1] * n for sign in (-1.0, 1.0)]
        inside = np.all([(e[:, 0] >= 1.0) & (e[:, 0] <= W - 1.0) & (e[:, 1] >= 1.0) & (e[:, 1] <= H - 1.0)
                         for e in ends], axis=0)
        s = s[inside]
    if len(s) < LINE_MIN_SLICES:
        return None, ("the line{where} is too short inside the photo to follow its edge (it needs "
                      f"{LINE_MIN_SLICES + 2 * LINE_END_PX:g} px or more): it stays as marked")
    tensors, across = _strip_gradients(image, p, t, n, s, o)
    nJn, tJt = tensors[0], tensors[1]
    e = np.maximum(nJn - tJt, 0.0)
    if math.sqrt(float(e.max()) / img.shape[2]) < MIN_CONTRAST * rng:
        return None, "no edge near the line{where} (a flat part of the photo): it stays as marked"
    a_end, b_end = _vote_ends(e, s, o, length, max_move_px)
    y = a_end + (b_end - a_end) * s / length
    second = _second_edge(e, across, s, o, y, a_end, b_end, max_move_px)
    if second is not None:
        return None, (f"the line{{where}} lies on a thin band ({second}: a frame, a mullion, a kerb), and the snap "
                      "cannot tell which of its edges you meant: it stays as marked; zoom in and place it on that "
                      "edge by hand if it is not there already")
    fit = _fit_piece(tensors, s, o, y)
    if fit is None:
        return None, ("no single straight edge along the line{where} (the edge there is broken, curved or "
                      "textured): it stays as marked")
    a, b, var_r, count, s_mean, sxx = fit
    # The image noise's bound on the edge's offset: the energy within the edge's band over every slice.
    band = np.abs(o[None, :] - (a + b * (s - s_mean))[:, None]) <= EDGE_BAND_PX
    energy = float((nJn * band).sum()) * _ACROSS_STEP_PX
    noise = _noise_variance(img, rng, p + 0.5 * length * t, int(math.ceil(DEFAULT_RADIUS_PX)))
    var_slice = max(var_r, EFFICIENCY_FACTOR * noise * count / max(energy, 1e-300))
    return _PieceEdge(p=p, t=t, n=n, a=a, b=b, s_mean=s_mean, var_a=var_slice / count, var_b=var_slice / sxx), None


def _vote_ends(e, s, o, length, max_move_px):
    """The offsets across at the piece's two ends (s = 0 and length) of the straight line most slices vote for."""
    vote = e / np.maximum(e.max(1, keepdims=True), 1e-300)
    grid = np.arange(-max_move_px, max_move_px + 1e-9, _ACROSS_STEP_PX)
    frac = s / length
    pos = (grid[:, None, None] * (1 - frac) + grid[None, :, None] * frac - o[0]) / _ACROSS_STEP_PX  # (na, nb, ns)
    k0 = np.clip(np.floor(pos).astype(int), 0, len(o) - 2)
    f = np.clip(pos - k0, 0.0, 1.0)
    rows = np.arange(len(s))
    score = ((1 - f) * vote[rows, k0] + f * vote[rows, k0 + 1]).sum(-1)
    ia, ib = np.unravel_index(int(np.argmax(score)), score.shape)
    return float(grid[ia]), float(grid[ib])


def _second_edge(e, across, s, o, y, a_end, b_end, max_move_px) -> str | None:
    """Why the line y(s) found is not the one edge in the window, or None.

    Summed over the slices along the line shifted parallel to itself across the window, the edge energy `e` and
    each channel's signed derivative across (`across`) are profiles across the band:
    - a second peak of the energy LINE_PARALLEL_SEPARATION_PX away or more, of LINE_PARALLEL_RATIO of the line's
      strength or more, or a fainter one (LINE_FAINT_RATIO) nearer the marked points than the line found (the
      marks are on that edge: the snap must not take them to its stronger neighbour);
    - in some channel, a rise and a fall both in the window, the smaller LINE_BAND_RATIO of the larger or more: a
      thin band (a frame, a mullion) whose two edges lie too close together for the energy to show two peaks.
    """
    shifts = np.arange(-max_move_px - min(a_end, b_end), max_move_px - max(a_end, b_end) + 1e-9, _ACROSS_STEP_PX)
    pos = (y[:, None] + shifts[None, :] - o[0]) / _ACROSS_STEP_PX
    k0 = np.clip(np.floor(pos).astype(int), 0, len(o) - 2)
    f = np.clip(pos - k0, 0.0, 1.0)
    rows = np.arange(len(s))[:, None]
    profile = ((1 - f) * e[rows, k0] + f * e[rows, k0 + 1]).sum(0)
    at = int(np.argmin(np.abs(shifts)))
    top = float(profile[max(at - 2, 0):at + 3].max())
    found = abs(a_end) + abs(b_end)  # how far the line found lies from the marks (at the piece's ends)
    for k in range(1, len(shifts) - 1):
        if abs(shifts[k]) < LINE_PARALLEL_SEPARATION_PX or profile[k] < max(profile[k - 1], profile[k + 1]):
            continue
        nearer = abs(a_end + shifts[k]) + abs(b_end + shifts[k]) < found
        if profile[k] >= (LINE_FAINT_RATIO if nearer else LINE_PARALLEL_RATIO) * top:
            return f"two parallel edges {abs(float(shifts[k])):.1f} px apart"
    # Slice by slice (a chessboard's row changes from a rise to a fall at every square: summed, they would look
    # like a band), each channel's largest rise and fall in the window; the band shows both in the same slices.
    signed = (1 - f) * across[:, rows, k0] + f * across[:, rows, k0 + 1]  # (C, slices, shifts)
    rise, fall = np.maximum(signed.max(2), 0.0), np.maximum(-signed.min(2), 0.0)
    c = int(np.argmax(np.maximum(rise, fall).sum(1)))  # the channel of the strongest edge
    if np.minimum(rise[c], fall[c]).sum() >= LINE_BAND_RATIO * np.maximum(rise[c], fall[c]).sum():
        both = signed[c].sum(0) * np.sign(rise[c].sum() - fall[c].sum())
        gap = abs(float(shifts[np.argmax(both)] - shifts[np.argmin(both)]))
        return f"a rise and a fall of the brightness {gap:.1f} px apart"
    return None


def _fit_piece(tensors, s, o, y, iterations: int = 3):
    """A robust straight line through the slices' edge positions near y(s) (see _piece_edge, step 4): (a, b, the
    variance of one slice about it, the slices on it, their mean s, their sum of squares about it), or None when
    the slices are not one straight edge.

    A slice with a second edge beside its own (a local peak of LINE_CROWDED_RATIO of its energy or more, between
    LINE_CROWDED_PX and twice LONG_EDGE_CENTROID_PX away: a texture's stripe along part of the line) is left out:
    its centroid would be pulled. The variance of a slice is the larger of its scatter about the line (times
    LONG_EDGE_CORRELATION) and what the scatter of runs of LINE_BLOCK slices says (a texture's edge beside a
    stretch of the line shifts a run of neighbours together, which the slices' own scatter does not show).
    The line must run as its gradients say (:func:`_turned_deg`): a straight fit through two stretches of
    different edges (a step where the line passes from one to the other) is not one edge, though it may fit
    their slices closely.
    """
    nJn, tJt = tensors[0], tensors[1]
    rows = np.arange(len(s))
    local_max = np.zeros(nJn.shape, bool)
    local_max[:, 1:-1] = (nJn[:, 1:-1] >= nJn[:, :-2]) & (nJn[:, 1:-1] > nJn[:, 2:])
    for _ in range(iterations):
        near = np.abs(o[None, :] - y[:, None]) <= LONG_EDGE_CENTROID_PX
        k = np.argmax(np.where(near, nJn, -1.0), axis=1)
        gap = np.abs(o[None, :] - o[k][:, None])
        window = gap <= LONG_EDGE_CENTROID_PX
        wk = np.where(window, nJn, 0.0)
        offset = (wk * o).sum(1) / np.maximum(wk.sum(1), 1e-300)
        peak = nJn[rows, k]
        beside = local_max & (gap >= LINE_CROWDED_PX) & (gap <= 2 * LONG_EDGE_CENTROID_PX + _ACROSS_STEP_PX)
        crowded = (np.where(beside, nJn, 0.0).max(1) >= LINE_CROWDED_RATIO * peak)
        aligned = peak >= math.cos(math.radians(LONG_EDGE_ALIGN_DEG)) ** 2 * (nJn + tJt)[rows, k]
        strong = peak >= MIN_EDGE_STRENGTH**2 * float(np.median(peak))
        ok = aligned & strong & ~crowded & (peak > 0)
        fit = _robust_line(s, offset, ok, start=_consensus(s, offset, ok))
        if fit is None:
            return None
        a0, b, _, keep, scatter = fit
        y = a0 + b * s
    count = int(np.count_nonzero(keep))
    if count < max(LINE_MIN_SLICES, LINE_MIN_FRACTION * len(s)) or scatter > LINE_MAX_SCATTER_PX:
        return None
    sk = s[keep]
    s_mean = float(sk.mean())
    sxx = float(((sk - s_mean) ** 2).sum())
    r = offset[keep] - (a0 + b * sk)
    var_r = LONG_EDGE_CORRELATION * float(r @ r) / max(count - 2, 1)
    turned = _turned_deg(tensors[:, keep], o, y[keep], b)
    if turned > LINE_MAX_TURN_DEG + NOISE_DISAGREEMENT_SIGMAS * math.degrees(math.sqrt(var_r / sxx)):
        return None
    blocks = count // LINE_BLOCK
    if blocks >= 3:
        means = r[:blocks * LINE_BLOCK].reshape(blocks, LINE_BLOCK).mean(1)
        var_r = max(var_r, LINE_BLOCK * float(means @ means) / (blocks - 1))
    return a0 + b * s_mean, b, var_r, count, s_mean, sxx


def _consensus(s, y, ok, blocks: int = 6):
    """The ok slices within LINE_CONSENSUS_PX of the straight line most of them lie on: the lines through every
    two of `blocks` runs' medians tried (a straight fit through all of them would split the difference where
    the line passes from one edge to a parallel one beside it, and fit neither)."""
    idx = np.flatnonzero(ok)
    if len(idx) < 2 * blocks:
        return ok
    runs = np.array_split(idx, blocks)
    ms, my = np.array([np.median(s[r]) for r in runs]), np.array([np.median(y[r]) for r in runs])
    best, best_count = ok, -1
    for i in range(blocks):
        for j in range(i + 1, blocks):
            b = (my[j] - my[i]) / (ms[j] - ms[i])
            near = ok & (np.abs(y - (my[i] + b * (s - ms[i]))) <= LINE_CONSENSUS_PX)
            if np.count_nonzero(near) > best_count:
                best, best_count = near, np.count_nonzero(near)
    return best


def _turned_deg(tensors, o, y, b) -> float:
    """The angle (degrees) between the fitted edge o = y(s) (slope b across per px along) and the edge its slices'
    gradients within EDGE_BAND_PX of it show (each slice's summed tensor's principal direction; their median, so
    that a crossing edge in a few slices does not turn it)."""
    band = np.abs(o[None, :] - y[:, None]) <= EDGE_BAND_PX
    nn, tt, nt = ((c * band).sum(1) for c in tensors)
    half_angle = float(np.median(0.5 * np.arctan2(2.0 * nt, nn - tt)))  # the gradients' turn from n toward t
    return abs(math.degrees(math.atan(b) + half_angle))


#: See :func:`_fit_piece`.
LINE_CROWDED_PX = 1.25
#: The slices' band about a candidate line in the consensus search (px): a clean edge's slices lie within it.
LINE_CONSENSUS_PX = 0.3
#: A fitted edge may run this far from its gradients' direction (degrees), plus NOISE_DISAGREEMENT_SIGMAS std of its
#: slope.
LINE_MAX_TURN_DEG = 1.0
LINE_CROWDED_RATIO = 0.25
LINE_BLOCK = 8


# --------------------------------------------------------------------------- corners of a known shape


#: Shape-aware snapping (:func:`snap_corner`'s ``neighbours``): each edge from the corner toward a neighbouring
#: mark of its shape is fitted along a strip from HINT_START_PX to HINT_FRACTION of the way (at most
#: HINT_MAX_PX), away from the neighbour's own corner; a neighbour so close that the strip would be shorter
#: than HINT_MIN_PX gives no edge.
HINT_START_PX = 4.0
HINT_FRACTION = 0.4
HINT_MAX_PX = 60.0
HINT_MIN_PX = 10.0
#: The edge's direction is known from two clicks each up to this far off (px): the search's angular range.
HINT_CLICK_PX = 3.0
#: A hinted edge is present when at least this fraction of its slices lie on one straight line ...
HINT_MIN_INLIERS = 0.5
#: ... and at least this many of its first HINT_START_SLICES slices: an edge that starts further out (a
#: hidden corner's edge, emerging from behind what hides the corner) is not this corner's.
HINT_START_SLICES = 10
HINT_START_INLIERS = 4
#: The robust scatter of the slices about the fitted line (px) beyond which the strip is not one edge.
HINT_MAX_SCATTER_PX = 0.4
#: The edge's anisotropic energy on its line against the strip's beside it (a stretch of texture is not an edge).
HINT_MIN_CONTRAST = 3.0
#: A slice is of the edge when its gradient is within this of the edge's normal (degrees).
HINT_ALIGN_DEG = 30.0
#: A corner from its edges is kept only when its larger std is under this (px): two edges crossing at a
#: shallow angle, or short and ragged ones, place it too loosely to be worth a move.
HINT_MAX_SIGMA_PX = 0.12
#: Two accepted edges must cross at this angle at least (degrees).
HINT_MIN_CROSSING_DEG = 12.0


def _strip(J, i0, j0, p, t, n, s, o):
    """nJn, tJt and nJt of the tensor images at p + s t + o n (arrays (len(s), len(o)))."""
    o = np.broadcast_to(o, (len(s),) + o.shape[-1:])
    pts = p + s[:, None, None] * t + o[..., None] * n
    Jxx, Jxy, Jyy = _bilinear(J, pts[..., 1] - PIXEL_CENTRE - i0, pts[..., 0] - PIXEL_CENTRE - j0)
    nJn = Jxx * n[0] ** 2 + 2 * Jxy * n[0] * n[1] + Jyy * n[1] ** 2
    nJt = (Jxx - Jyy) * n[0] * t[0] + Jxy * (n[0] * t[1] + n[1] * t[0])
    return nJn, Jxx + Jyy - nJn, nJt


def _spline_crop(img: np.ndarray, centre: np.ndarray, half: int):
    """Cubic-spline coefficients (C, h, w) of the crop of `half` px round `centre` (as :func:`_tensor_images` crops)
    and the crop's first row and column: the image between pixel centres, smooth enough to find a peak on."""
    crop, i0, j0 = _crop(img, centre, half)
    return np.stack([scipy.ndimage.spline_filter(crop[:, :, c], order=3, mode="nearest")
                     for c in range(crop.shape[2])]), i0, j0


#: Across a hinted edge its position in a slice is the peak of the colour's derivative across (sampled this
#: finely from the cubic spline, smoothed by PROFILE_SIGMA_PX) within PROFILE_HALF_PX of the line.
PROFILE_STEP_PX = 0.125
PROFILE_SIGMA_PX = 0.5
PROFILE_HALF_PX = 2.0
#: The photo's own blur of an edge (px, std): Cycles' 1.5 px filter and the pixel's area.
PROFILE_EDGE_BLUR_PX = 0.5


def _profile_peaks(spline, p, t, n, s, centre):
    """Per slice p + s t, the offset (along n, from `centre`) of the strongest colour step across."""
    coeffs, i0, j0 = spline
    pad = 4 * PROFILE_SIGMA_PX
    o = np.arange(-PROFILE_HALF_PX - pad, PROFILE_HALF_PX + pad + 1e-9, PROFILE_STEP_PX)
    pts = p + s[:, None, None] * t + (centre[:, None] + o[None, :])[..., None] * n
    rows, cols = pts[..., 1] - PIXEL_CENTRE - i0, pts[..., 0] - PIXEL_CENTRE - j0
    derivs = []
    for c in coeffs:
        v = scipy.ndimage.map_coordinates(c, [rows.ravel(), cols.ravel()], order=3, mode="nearest",
                                          prefilter=False).reshape(rows.shape)
        derivs.append(scipy.ndimage.gaussian_filter1d(v, PROFILE_SIGMA_PX / PROFILE_STEP_PX, axis=1, order=1))
    # Each channel's derivative across as a blurred step's (a Gaussian) plus the two sides' own slopes (a
    # texture's, smoothed: a ramp on each side of the step): the step's position is where that model fits
    # best, the slopes not pulling it as they pull the derivative's peak.
    centres = np.arange(-PROFILE_HALF_PX, PROFILE_HALF_PX + 1e-9, PROFILE_STEP_PX)
    width = math.hypot(PROFILE_SIGMA_PX, PROFILE_EDGE_BLUR_PX)
    z = (o[None, :] - centres[:, None]) / width
    cdf = 0.5 * (1.0 + scipy.special.erf(z / math.sqrt(2.0)))
    basis = np.stack([np.exp(-0.5 * z * z), 1.0 - cdf, cdf], axis=1)  # (centres, 3, len(o))
    q, _ = np.linalg.qr(np.transpose(basis, (0, 2, 1)))  # orthonormal bases (centres, len(o), 3)
    fit = np.zeros((len(s), len(centres)))
    for d in derivs:  # the energy the model explains, summed over channels
        fit += (np.einsum("so,cok->sck", d, q) ** 2).sum(-1)
    k = np.clip(np.argmax(fit, axis=1), 1, len(centres) - 2)
    r = np.arange(len(s))
    y0, y1, y2 = fit[r, k - 1], fit[r, k], fit[r, k + 1]
    den = y0 - 2 * y1 + y2
    frac = np.where(den < 0, 0.5 * (y0 - y2) / np.where(den < 0, den, -1.0), 0.0)
    inside = (centres[k] > -PROFILE_HALF_PX + PROFILE_STEP_PX) & (centres[k] < PROFILE_HALF_PX - PROFILE_STEP_PX)
    return centres[k] + np.clip(frac, -1.0, 1.0) * PROFILE_STEP_PX, inside


def _hinted_edge(tensors, spline, p, toward, max_move_px):
    """The edge from corner p (near it) toward the neighbouring mark `toward`, fitted along a strip, or a reason.

    Returns ((normal, d, var_d), None) with the edge as the line normal . x = d and var_d the variance of
    its position across itself at p, or (None, why it is not there).
    """
    J, i0, j0 = tensors
    v = np.asarray(toward, float) - p
    length = float(np.hypot(*v))
    s1 = min(HINT_FRACTION * length, HINT_MAX_PX)
    if s1 < HINT_MIN_PX:
        return None, "too short"
    t = v / length
    n = np.array([-t[1], t[0]])
    s = np.arange(HINT_START_PX, s1 + 1e-9, 1.0)
    # 1. Search: the straight line through the strip that most slices' anisotropic energy (along the normal,
    # less along the edge: an edge's gradients are all across it, a texture's and a crossing line's are not)
    # votes for, each slice's vote normalised (one strong blob of texture is one vote).
    slope_max = math.tan(math.atan(2 * HINT_CLICK_PX / length) + math.radians(1.0))
    reach = max_move_px + 1.0
    o = np.arange(-reach - slope_max * s1 - 1.0, reach + slope_max * s1 + 1.0 + 1e-9, 0.25)
    nJn, tJt, _ = _strip(J, i0, j0, p, t, n, s, o)
    e = np.maximum(nJn - tJt, 0.0)
    vote = e / np.maximum(e.max(1, keepdims=True), 1e-300)
    a_grid = np.arange(-reach, reach + 1e-9, 0.25)
    b_grid = np.linspace(-slope_max, slope_max, max(3, int(math.ceil(2 * slope_max * s1 / 0.25)) + 1))
    pos = (a_grid[None, :, None] + b_grid[:, None, None] * s[None, None, :] - o[0]) / 0.25  # (nb, na, ns)
    k0 = np.clip(np.floor(pos).astype(int), 0, len(o) - 2)
    f = np.clip(pos - k0, 0.0, 1.0)
    rows = np.arange(len(s))[None, None, :]
    score = ((1 - f) * vote[rows, k0] + f * vote[rows, k0 + 1]).sum(-1)
    ib, ia = np.unravel_index(int(np.argmax(score)), score.shape)
    a, b = float(a_grid[ia]), float(b_grid[ib])
    # 2. Refine: in each slice the step's position near the line (_profile_peaks); a robust straight fit.
    # (Across is measured along n, not the line's own normal: they differ by under a degree or two.)
    o2 = np.arange(-2.0, 2.0 + 1e-9, 0.25)  # across, for the contrast beside the line
    for _ in range(3):
        across, inside = _profile_peaks(spline, p, t, n, s, a + b * s)
        offset = a + b * s + across
        nJn, tJt, _ = _strip(J, i0, j0, p, t, n, s, offset[:, None])
        nJn, tJt = nJn[:, 0], tJt[:, 0]
        peak = np.maximum(nJn - tJt, 0.0)
        aligned = nJn >= math.cos(math.radians(HINT_ALIGN_DEG)) ** 2 * (nJn + tJt)
        strong = peak >= MIN_EDGE_STRENGTH**2 * float(np.median(peak))
        ok = inside & aligned & strong & (peak > 0)
        fit = _robust_line(s, offset, ok)
        if fit is None:
            return None, "not straight"
        a_new, b_new, var_a, inliers, scatter = fit
        done = abs(a_new - a) < 0.01 and abs(b_new - b) * s[-1] < 0.01
        a, b = a_new, b_new
        if done:
            break
    if np.count_nonzero(inliers) < HINT_MIN_INLIERS * len(s):
        return None, "gaps"
    if np.count_nonzero(inliers[:HINT_START_SLICES]) < HINT_START_INLIERS:
        return None, "starts late"
    if scatter > HINT_MAX_SCATTER_PX:
        return None, "scatter"
    on = float(np.median(peak[inliers]))
    nJn, tJt, _ = _strip(J, i0, j0, p, t, n, s, (a + b * s)[:, None] + o2[None, np.abs(o2) >= 1.75])
    beside = float(np.median(np.maximum(nJn - tJt, 0.0)))
    contrast = on / max(beside, 1e-300)
    if contrast < HINT_MIN_CONTRAST:
        return None, f"contrast {contrast:.1f}"
    direction = (t + b * n) / math.hypot(1.0, b)
    normal = np.array([-direction[1], direction[0]])
    return (normal, float(normal @ (p + a * n)), var_a), None


def _robust_line(s, y, ok, iterations: int = 6, start=None):
    """y = a + b s through the ok slices, outliers (over 3 robust std) left out: (a, b, var of a, inliers, scatter),
    or None when fewer than 5 slices are left. `start`: the slices of the first fit (default: every ok one)."""
    keep = ok.copy() if start is None else ok & start
    for _ in range(iterations):
        if np.count_nonzero(keep) < 5:
            return None
        sk, yk = s[keep], y[keep]
        b = float(((sk - sk.mean()) * (yk - yk.mean())).sum() / ((sk - sk.mean()) ** 2).sum())
        a = float(yk.mean() - b * sk.mean())
        r = y - (a + b * s)
        scale = max(1.4826 * float(np.median(np.abs(r[keep]))), 0.05)
        new = ok & (np.abs(r) <= 3 * scale)
        if np.array_equal(new, keep):
            break
        keep = new
    n = np.count_nonzero(keep)
    if n < 5:
        return None
    r = y[keep] - (a + b * s[keep])
    var_r = float(r @ r) / max(n - 2, 1)
    mean = float(s[keep].mean())
    sxx = float(((s[keep] - mean) ** 2).sum())
    return a, b, LONG_EDGE_CORRELATION * var_r * (1.0 / n + mean * mean / sxx), keep, 1.4826 * float(np.median(np.abs(r)))


def _snap_hinted(img, value_range, uv, neighbours, max_move_px):
    """The corner at uv from the edges toward its shape's neighbouring marks (see snap_corner), or a SnapResult kept."""
    reach = min(max((HINT_FRACTION * float(np.hypot(*(np.asarray(nb) - uv))) for nb in neighbours), default=0.0),
                HINT_MAX_PX)
    half = int(math.ceil(reach + 2 * HINT_CLICK_PX + max_move_px + 4))
    tensors = _tensor_images(img, uv, half)
    spline = _spline_crop(img, uv, half)
    lines, why = [], []
    for nb in neighbours:
        edge, reason = _hinted_edge(tensors, spline, uv, nb, max_move_px)
        if edge is None:
            why.append(reason)
        else:
            lines.append(edge)
    if len(lines) < 2:
        return _kept(uv, _stays("no corner near the mark (fewer than two of its shape's edges toward its neighbours "
                                f"are clear straight edges in the photo: {', '.join(why)})", _HIDDEN))
    N = np.array([ln[0] for ln in lines])
    dvec = np.array([ln[1] for ln in lines])
    inv_var = np.array([1.0 / max(ln[2], 1e-8) for ln in lines])
    A = (N.T * inv_var) @ N
    crossing = max(float(_angle_between(math.atan2(*N[i][::-1]), math.atan2(*N[j][::-1])))
                   for i in range(len(N)) for j in range(i + 1, len(N)))
    if crossing < math.radians(HINT_MIN_CROSSING_DEG):
        return _kept(uv, _stays("no corner near the mark (its clear edges are nearly parallel)", _BY_HAND))
    inv_A = _inv2(A[0, 0], A[0, 1], A[1, 1])
    p = inv_A @ ((N.T * inv_var) @ dvec)
    cov = inv_A + MODEL_SIGMA_PX**2 * np.eye(2)
    moved = float(np.hypot(*(p - uv)))
    if moved > max_move_px:
        return _too_far(uv, moved, max_move_px)
    result = SnapResult(uv=p, cov=cov, moved_px=moved, ok=True)
    if result.sigma_px > HINT_MAX_SIGMA_PX:
        return _kept(uv, _stays("no clear corner near the mark (its edges are faint, short or meet at a shallow "
                                f"angle: they would place it only to {result.sigma_px:.2f} px, and a snap needs "
                                f"{HINT_MAX_SIGMA_PX:g} px or better)", _BY_EYE))
    return result
