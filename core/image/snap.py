"""Sub-pixel snapping: a mark clicked near a corner (or on an edge) moves onto it.

A corner is where straight edges meet: two of them at an L (a box's outline
against the background), three at a Y (three faces of a box), two crossing
lines at an X (a chessboard, a window grid). :func:`snap_corner` finds those
edges around the click and returns their least-squares intersection with its
covariance; :func:`snap_line_points` moves the points of a marked line across onto the
one straight edge they lie on, fitted along the line's whole length, all its
points together (a line that bends, piece by piece); where two parallel edges
are in reach (a thin band: a frame, a mullion), or no single straight edge is
there, the line stays, with a note. The steps: :func:`snap_lines._piece_edge`.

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

Where each part lives: this module snaps a corner at a click (the method below) and is the face of the
others: `snap_lines` (points on an edge), `snap_shape` (a corner of a known shape), `snap_base` (what they
share: the result and its notes, the prepared image, gradients and structure tensors).

Pixel convention (core.base.conventions): the centre of the top-left pixel is
(0.5, 0.5), so array element ``image[i, j]`` is at ``(u, v) = (j + 0.5, i + 0.5)``.
Images are float arrays, ``(H, W)`` grey or ``(H, W, C)``, any scale (edge
strength is judged relative to the image's own range).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.ndimage

from ..base.conventions import PIXEL_CENTRE
from .snap_base import (
    BY_EYE, BY_HAND, DEFAULT_MAX_MOVE_PX, DEFAULT_RADIUS_PX, EDGE_BAND_PX, EFFICIENCY_FACTOR, LONG_EDGE_ALIGN_DEG,
    LONG_EDGE_CENTROID_PX, MIN_CONTRAST, MIN_EDGE_STRENGTH, MODEL_SIGMA_PX, NEARER, NOISE_DISAGREEMENT_SIGMAS,
    SnapResult, angle_between, as_image, bilinear, eig2, inv2, kept_result, noise_variance, stays_note,
    tensor_images, too_far)
from .snap_shape import robust_line, snap_hinted
# snap is the face of the four snapping modules (addon/, cli/, snap_project and the benchmarks import it): the
# corner at a click is here, the rest is re-exported from the modules beside it.
from .snap_base import SnapImage  # noqa: F401  (re-exported)
from .snap_lines import LINE_MODEL_SIGMA_PX, snap_line_point, snap_line_points  # noqa: F401  (re-exported)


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


#: The check along the edges (:func:`_long_edges`): each half-edge is followed from LONG_EDGE_START_PX to
#: LONG_EDGE_PX from the corner, one slice a pixel, and its position across found in each slice within
#: LONG_EDGE_ACROSS_PX of the window's line; a texture's stripes along an edge and a ground's lines running
#: into a corner pull the window's fit but are not straight over that length (measured on the synthetic
#: example's Cycles renders, bench/snapping.py).
LONG_EDGE_PX = 16.0
LONG_EDGE_START_PX = 4.0
LONG_EDGE_ACROSS_PX = 3.5
#: The window's corner and the one along the edges may differ by this much (px): on clean renders and
#: chessboards they differ by under 0.25 px (90 %), on textured faces by up to 1.4 px.
MAX_LONG_DISAGREEMENT_PX = 0.5
_ON_IT = "check that it is on the corner you meant"


def _cond2(a: float, b: float, c: float) -> float:
    """Condition number of the symmetric positive semi-definite [[a, b], [b, c]] (inf when singular)."""
    (lo, hi) = eig2(a, b, c)[0]
    return hi / lo if lo > 0 else math.inf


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
    return _window(tensor_images(img, centre, half), img.shape[:2], centre, half)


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
        q = inv2(A[0, 0], A[0, 1], A[1, 1]) @ b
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
        if all(angle_between(t, c) >= math.radians(MIN_EDGE_ANGLE_DEG) for c in chosen):
            chosen.append(t)
    return chosen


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
        n_new = eig2(Js[0], Js[1], Js[2])[1]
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
        p = inv2(A[0, 0], A[0, 1], A[1, 1]) @ ((N.T * inv_var) @ dvec)
    return p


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
    return EFFICIENCY_FACTOR * noise_sq * inv2(Js[0], Js[1], Js[2]) + MODEL_SIGMA_PX**2 * np.eye(2)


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
        return snap_hinted(img.pixels, img.value_range, np.asarray(uv, float).reshape(2),
                            np.asarray(neighbours, float).reshape(-1, 2), max_move_px)
    return _snap_corner(img.pixels, img.value_range, uv, radius_px, max_move_px)


def _snap_corner(img, value_range, uv, radius_px, max_move_px) -> SnapResult:
    uv = np.asarray(uv, dtype=float).reshape(2)
    H, W = img.shape[:2]
    if not (np.all(np.isfinite(uv)) and 0.0 <= uv[0] <= W and 0.0 <= uv[1] <= H):
        return kept_result(uv, f"the mark is outside the image ({W} x {H} px), where there is nothing to snap to: it stays "
                         "as marked")
    if value_range <= 0.0:
        return kept_result(uv, "the image is blank (one colour), with no edges to snap to: it stays as marked")
    half = int(math.ceil(radius_px + max_move_px)) + 2
    # One set of gradients for the window and for the check along the edges (which reaches further).
    tensors = tensor_images(img, uv, max(half, _LONG_HALF + int(math.ceil(max_move_px))))
    patch = _window(tensors, img.shape[:2], uv, half)
    strength = patch.J[:, 0] + patch.J[:, 2]
    if math.sqrt(float(strength.max()) / img.shape[2]) < MIN_CONTRAST * value_range:
        return kept_result(uv, stays_note("no edges near the mark (a flat part of the image)", _ON_IT))
    p0, A = _forstner(patch, uv, radius_px)
    if p0 is None:
        return kept_result(uv, stays_note("no corner near the mark (one edge only)", BY_HAND))
    ev = eig2(A[0, 0], A[0, 1], A[1, 1])[0]
    if ev[0] < MIN_CORNERNESS * ev[1]:
        return kept_result(uv, stays_note("no corner near the mark (one edge only, or two meeting almost in a straight line)",
                                BY_HAND))
    if float(np.hypot(*(p0 - uv))) > max_move_px + radius_px / 2:
        return kept_result(uv, stays_note(f"no corner within {max_move_px:g} px of the mark", NEARER))
    p = p0
    lines: list[_Line] = []
    for _ in range(2):  # the second pass centres the window on the first pass's corner
        lines, edge_x, edge_J = _edge_lines(patch, p, radius_px)
        if len(lines) < 2:
            return kept_result(uv, stays_note("no corner near the mark (fewer than two straight edges meet there)", BY_HAND))
        q = _intersect(lines, p)
        if q is None:
            return kept_result(uv, stays_note("no corner near the mark (the edges found are nearly parallel)", BY_HAND))
        if float(np.hypot(*(q - p))) > radius_px / 2:
            return kept_result(uv, stays_note("no corner near the mark (the edges found do not meet there)", BY_HAND))
        p = q
    moved = float(np.hypot(*(p - uv)))
    if moved > max_move_px:
        return too_far(uv, moved, max_move_px)
    # Two estimates of one corner must agree: the edges' intersection, and the
    # point where the gradients round it are orthogonal to (p - x). Where
    # texture or a hidden corner crowds the window they part.
    check, _ = _forstner(patch, p, radius_px, iterations=3)
    if check is None or float(np.hypot(*(check - p))) > MAX_DISAGREEMENT_PX:
        return kept_result(uv, stays_note("no clear corner near the mark (its edges and its gradients disagree: texture or "
                                "clutter)", BY_EYE))
    used = np.unique(np.concatenate([ln.members for ln in lines]))
    cov = _corner_covariance(edge_J[used], noise_variance(img, value_range, p, int(math.ceil(radius_px))))
    if cov is None:
        return kept_result(uv, stays_note("no corner near the mark (its edges are too short to measure)", BY_EYE))
    # The same corner again, from each edge followed along its length: where they part, the window's fit was
    # texture's or clutter's. Both are estimates of one corner (the window's is the more precise on a clean
    # edge, the long one the more robust): the answer is their mean, and their difference is evidence of the
    # error beyond the image noise, so it goes into the covariance.
    along = _long_edges(tensors, p, lines)
    if along is None:
        return kept_result(uv, stays_note("no clear corner near the mark (its edges are not straight along their length: "
                                "texture or clutter)", BY_EYE))
    q, cov_along = along
    d = q - p
    # Under image noise the two part by chance too: allowed NOISE_DISAGREEMENT_SIGMAS std of the image noise's
    # share on top (the window's covariance, from the noise measured in the window, counted for both; not the
    # along-edge fit's scatter, which a texture inflates).
    both = 2.0 * (cov - MODEL_SIGMA_PX**2 * np.eye(2))  # (without the model floor: it is no noise)
    noise_px = math.sqrt(max(eig2(both[0, 0], both[0, 1], both[1, 1])[0][1], 0.0))
    if float(np.hypot(*d)) > MAX_LONG_DISAGREEMENT_PX + NOISE_DISAGREEMENT_SIGMAS * noise_px:
        return kept_result(uv, stays_note("no clear corner near the mark (its edges near it and along their length disagree: "
                                "texture or clutter)", BY_EYE))
    p = 0.5 * (p + q)
    moved = float(np.hypot(*(p - uv)))
    if moved > max_move_px:
        return too_far(uv, moved, max_move_px)
    # The noise parts of two estimates averaged, and the disagreement as the evidence of their errors beyond
    # the noise (a mean of two independent errors has a quarter of their difference's square; doubled, as one
    # difference is often small by chance). Measured (bench/snapping.py): mean chi^2/2 0.2-0.5 on clean and
    # noisy numpy renders (conservative), 2.2 on the Cycles renders' textured boxes.
    cov = 0.25 * (cov + cov_along) + 0.5 * np.outer(d, d)
    return SnapResult(uv=p, cov=cov, moved_px=moved, ok=True)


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
    Jxx, Jxy, Jyy = bilinear(J, pts[..., 1] - PIXEL_CENTRE - i0, pts[..., 0] - PIXEL_CENTRE - j0)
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
    fit = robust_line(s, y, ok, iterations=5)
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
    cov = inv2(A[0, 0], A[0, 1], A[1, 1])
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
        gaps = [float(angle_between(t, o)) for o in directions if o != t]
        tolerance = min([math.radians(DIRECTION_TOLERANCE_DEG)] + [0.5 * g for g in gaps])
        member = np.flatnonzero(angle_between(theta, t) <= tolerance)
        n0 = np.array([math.cos(t), math.sin(t)])
        line = _fit_line(x[member], J[member], n0, p, radius_px)
        if line is None:
            continue
        line.members = member[line.members]
        # Two directions may have converged on one edge (one split in two by noise): keep the first.
        angle = math.atan2(line.n[1], line.n[0])
        if all(angle_between(angle, math.atan2(o.n[1], o.n[0])) >= math.radians(MIN_EDGE_ANGLE_DEG) for o in lines):
            lines.append(line)
    return lines, x, J
