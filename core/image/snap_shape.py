"""Corners of a known shape: a mark whose shape's other marks give its edges' directions
(``snap.snap_corner(..., neighbours=...)``; the method in `snap`'s module docstring).
"""

from __future__ import annotations

import math

import numpy as np
import scipy.ndimage
import scipy.special

from ..base.conventions import PIXEL_CENTRE
from .snap_base import (
    BY_EYE, BY_HAND, HIDDEN, LONG_EDGE_CORRELATION, MIN_EDGE_STRENGTH, MODEL_SIGMA_PX, SnapResult, angle_between,
    bilinear, crop_around, inv2, kept_result, stays_note, tensor_images, too_far)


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


def strip_tensors(J, i0, j0, p, t, n, s, o):
    """nJn, tJt and nJt of the tensor images at p + s t + o n (arrays (len(s), len(o)))."""
    o = np.broadcast_to(o, (len(s),) + o.shape[-1:])
    pts = p + s[:, None, None] * t + o[..., None] * n
    Jxx, Jxy, Jyy = bilinear(J, pts[..., 1] - PIXEL_CENTRE - i0, pts[..., 0] - PIXEL_CENTRE - j0)
    nJn = Jxx * n[0] ** 2 + 2 * Jxy * n[0] * n[1] + Jyy * n[1] ** 2
    nJt = (Jxx - Jyy) * n[0] * t[0] + Jxy * (n[0] * t[1] + n[1] * t[0])
    return nJn, Jxx + Jyy - nJn, nJt


def _spline_crop(img: np.ndarray, centre: np.ndarray, half: int):
    """Cubic-spline coefficients (C, h, w) of the crop of `half` px round `centre` (as :func:`tensor_images` crops)
    and the crop's first row and column: the image between pixel centres, smooth enough to find a peak on."""
    crop, i0, j0 = crop_around(img, centre, half)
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
    nJn, tJt, _ = strip_tensors(J, i0, j0, p, t, n, s, o)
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
        nJn, tJt, _ = strip_tensors(J, i0, j0, p, t, n, s, offset[:, None])
        nJn, tJt = nJn[:, 0], tJt[:, 0]
        peak = np.maximum(nJn - tJt, 0.0)
        aligned = nJn >= math.cos(math.radians(HINT_ALIGN_DEG)) ** 2 * (nJn + tJt)
        strong = peak >= MIN_EDGE_STRENGTH**2 * float(np.median(peak))
        ok = inside & aligned & strong & (peak > 0)
        fit = robust_line(s, offset, ok)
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
    nJn, tJt, _ = strip_tensors(J, i0, j0, p, t, n, s, (a + b * s)[:, None] + o2[None, np.abs(o2) >= 1.75])
    beside = float(np.median(np.maximum(nJn - tJt, 0.0)))
    contrast = on / max(beside, 1e-300)
    if contrast < HINT_MIN_CONTRAST:
        return None, f"contrast {contrast:.1f}"
    direction = (t + b * n) / math.hypot(1.0, b)
    normal = np.array([-direction[1], direction[0]])
    return (normal, float(normal @ (p + a * n)), var_a), None


def robust_line(s, y, ok, iterations: int = 6, start=None):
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


def snap_hinted(img, value_range, uv, neighbours, max_move_px):
    """The corner at uv from the edges toward its shape's neighbouring marks (see snap_corner), or a SnapResult kept."""
    reach = min(max((HINT_FRACTION * float(np.hypot(*(np.asarray(nb) - uv))) for nb in neighbours), default=0.0),
                HINT_MAX_PX)
    half = int(math.ceil(reach + 2 * HINT_CLICK_PX + max_move_px + 4))
    tensors = tensor_images(img, uv, half)
    spline = _spline_crop(img, uv, half)
    lines, why = [], []
    for nb in neighbours:
        edge, reason = _hinted_edge(tensors, spline, uv, nb, max_move_px)
        if edge is None:
            why.append(reason)
        else:
            lines.append(edge)
    if len(lines) < 2:
        return kept_result(uv, stays_note("no corner near the mark (fewer than two of its shape's edges toward its neighbours "
                                f"are clear straight edges in the photo: {', '.join(why)})", HIDDEN))
    N = np.array([ln[0] for ln in lines])
    dvec = np.array([ln[1] for ln in lines])
    inv_var = np.array([1.0 / max(ln[2], 1e-8) for ln in lines])
    A = (N.T * inv_var) @ N
    crossing = max(float(angle_between(math.atan2(*N[i][::-1]), math.atan2(*N[j][::-1])))
                   for i in range(len(N)) for j in range(i + 1, len(N)))
    if crossing < math.radians(HINT_MIN_CROSSING_DEG):
        return kept_result(uv, stays_note("no corner near the mark (its clear edges are nearly parallel)", BY_HAND))
    inv_A = inv2(A[0, 0], A[0, 1], A[1, 1])
    p = inv_A @ ((N.T * inv_var) @ dvec)
    cov = inv_A + MODEL_SIGMA_PX**2 * np.eye(2)
    moved = float(np.hypot(*(p - uv)))
    if moved > max_move_px:
        return too_far(uv, moved, max_move_px)
    result = SnapResult(uv=p, cov=cov, moved_px=moved, ok=True)
    if result.sigma_px > HINT_MAX_SIGMA_PX:
        return kept_result(uv, stays_note("no clear corner near the mark (its edges are faint, short or meet at a shallow "
                                f"angle: they would place it only to {result.sigma_px:.2f} px, and a snap needs "
                                f"{HINT_MAX_SIGMA_PX:g} px or better)", BY_EYE))
    return result
