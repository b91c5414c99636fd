"""Full-resolution refinement of searched segments: the edge's position slice by slice, a robust fit, points.

For each candidate (found on the reduced copy, `factor` times smaller), slices across it every `step` px:
each slice's grey profile (bilinear samples, averaged over a short stretch along the edge), its derivative
of Gaussian along the candidate's normal (signed: the candidate's polarity, so a neighbouring edge of the
other polarity does not pull it), the derivative's peak to a fraction of a sample (parabola). Then one
robust fit per segment of the offsets against the position along it, a quadratic (a lens bends long edges:
`distortion: null` needs the points on the curve, not on a chord), all segments at once (weighted normal
equations summed by np.bincount, IRLS with 3-sigma rejection). Slices off the fit are dropped; a segment
with too few on it is dropped. The points handed on are the kept slices, binned into at most MAX_POINTS
per segment (their mean; the variance across of the mean: the scatter about the fit / count).

The same job as core.snap.snap_line_points (a line's points onto its edge across), vectorised over
hundreds of segments and their slices (snap's per-point windows cost about 5 ms each).
"""

from __future__ import annotations

import numpy as np
import scipy.ndimage as ndi

from .segments_model import Segments
from .noise import noise_sigma

#: Profile sample spacing across the edge (px, full resolution).
ACROSS_STEP = 0.5
#: Points handed on per segment (consecutive kept slices averaged in that many bins): 2 carry a straight
#: line's offset and 75 % of its angle's information and keep a solve of hundreds of lines fast; a lens
#: (distortion: null) needs more along each line, e.g. 6.
MAX_POINTS = 2
#: A segment is kept when this fraction of its slices lie on its fit, and at least MIN_SLICES of them.
MIN_ON_FIT = 0.6
MIN_SLICES = 4
#: Floor of the scatter about a fit (px): the method's own error on clean renders.
MODEL_SIGMA = 0.05
#: A slice's edge counts as isolated when no opposite-polarity lobe of its derivative within CROWD_SIGMAS
#: derivative scales (where it shifts the peak: by about D exp(-D^2 / 2 sigma^2), 0.19 px at D = 2 sigma
#: with sigma 0.7 px) exceeds CROWD_RATIO of the peak.
CROWD_SIGMAS = 3.0
CROWD_RATIO = 0.25
#: Slices sampled at once (bounds the memory of the coordinates at 24 MP).
CHUNK = 20000


def _profiles(grey, origins, t, n, offsets, along, tick=None):
    """Grey profiles (S, len(offsets)) at origins + o n, each averaged over `along` shifts along t.
    `tick(fraction)`: called after each chunk (the slow part of a large photo)."""
    out = np.empty((len(origins), len(offsets)), np.float32)
    for a in range(0, len(origins), CHUNK):
        if tick is not None:
            tick(a / max(len(origins), 1))
        o, tt, nn = origins[a:a + CHUNK], t[a:a + CHUNK], n[a:a + CHUNK]
        pts = (o[:, None, None, :] + along[None, :, None, None] * tt[:, None, None, :]
               + offsets[None, None, :, None] * nn[:, None, None, :])
        v = ndi.map_coordinates(grey, [pts[..., 1].ravel() - 0.5, pts[..., 0].ravel() - 0.5], order=1,
                                mode="nearest").reshape(pts.shape[:3])
        out[a:a + CHUNK] = v.mean(axis=1)
    return out


def _peaks(profiles, sigma_samples):
    """Per profile: sub-sample offset index of the largest signed derivative (along +n), and its value."""
    d = ndi.gaussian_filter1d(profiles, sigma_samples, axis=1, order=1, mode="nearest")
    k = np.argmax(d, axis=1)
    m = d.shape[1]
    kk = np.clip(k, 1, m - 2)
    r = np.arange(len(d))
    y0, y1, y2 = d[r, kk - 1], d[r, kk], d[r, kk + 1]
    den = y0 - 2 * y1 + y2
    frac = np.where(den < 0, 0.5 * (y0 - y2) / np.where(den < 0, den, -1.0), 0.0)
    interior = (k > 1) & (k < m - 2)
    # An edge of the other polarity near by (a thin stripe, a far checker row) pulls the peak off the edge:
    # the profile must show no opposite lobe within CROWD_SIGMAS derivative scales of the peak stronger
    # than CROWD_RATIO of it (an isolated step's derivative of Gaussian has none).
    near = np.abs(np.arange(m)[None, :] - k[:, None]) <= CROWD_SIGMAS * sigma_samples
    opposite = np.where(near, -d, 0.0).max(axis=1)
    isolated = opposite <= CROWD_RATIO * np.maximum(y1, 1e-12)
    return kk + np.clip(frac, -0.5, 0.5), y1 / ACROSS_STEP * 1.0, interior, isolated


def _fit(seg, s, y, w, nseg):
    """Weighted least squares y = a + b s + c s^2 per segment (s scaled per segment); returns (coef, residual)."""
    A = np.stack([np.ones_like(s), s, s * s], axis=1)
    M = np.zeros((nseg, 3, 3))
    v = np.zeros((nseg, 3))
    for i in range(3):
        v[:, i] = np.bincount(seg, w * A[:, i] * y, nseg)
        for j in range(i, 3):
            M[:, i, j] = M[:, j, i] = np.bincount(seg, w * A[:, i] * A[:, j], nseg)
    M += np.eye(3) * 1e-9
    coef = np.linalg.solve(M, v[..., None])[..., 0]
    return coef, y - (A * coef[seg]).sum(1)


def refine_segments(grey, p0, p1, g, factor, *, step_px=None, noise=None, points=MAX_POINTS, tick=None) -> Segments:
    """Refine candidates (p0, p1: (N, 2) full-res pixels; g: (N, 2) their gradient directions) on `grey`.
    `tick(fraction)`: progress through the slices (see `_profiles`)."""
    H, W = grey.shape
    step = float(step_px) if step_px else 2.0 * factor
    reach = 1.5 * factor + 1.5  # how far across the full-res edge may be from the scaled-up candidate
    offsets = np.arange(-reach, reach + 1e-9, ACROSS_STEP)
    along = np.array([-step / 3, 0.0, step / 3])
    L = np.hypot(*(p1 - p0).T)
    t = (p1 - p0) / np.maximum(L, 1e-12)[:, None]
    n = np.column_stack([-t[:, 1], t[:, 0]])
    n *= np.sign((n * g).sum(1) + 1e-12)[:, None]
    ext = float(factor)  # the search copy's ends are known to a block: look a block beyond them
    counts = np.maximum(np.floor((L + 2 * ext) / step).astype(int) + 1, 2)
    seg = np.repeat(np.arange(len(L)), counts)
    first = np.concatenate([[0], np.cumsum(counts)[:-1]])
    j = np.arange(len(seg)) - first[seg]
    s_along = -ext + j * ((L + 2 * ext) / (counts - 1))[seg]
    origins = p0[seg] + s_along[:, None] * t[seg]
    inside = (origins[:, 0] > 1) & (origins[:, 0] < W - 1) & (origins[:, 1] > 1) & (origins[:, 1] < H - 1)
    prof = _profiles(grey, origins, t[seg], n[seg], offsets, along, tick)
    sigma_d = max(0.7, 0.5 * factor) / ACROSS_STEP
    pos, strength, interior, isolated = _peaks(prof, sigma_d)
    y = offsets[0] + pos * ACROSS_STEP
    if noise is None:
        noise = noise_sigma(grey[:: max(1, factor), :: max(1, factor)])
    # The derivative of Gaussian (sigma_d samples) of a profile of noise std noise/sqrt(3) (three averaged).
    noise_d = noise / np.sqrt(3.0) / (ACROSS_STEP * np.sqrt(4 * np.sqrt(np.pi) * sigma_d**3)) * 1.0
    ok = inside & interior & (strength > max(1.0, 4.0 * noise_d))
    nseg = len(L)
    sc = np.maximum(L + 2 * ext, 1.0)[seg]
    u = s_along / sc  # scaled for a well-conditioned fit
    w = ok.astype(float)
    for _ in range(4):
        coef, r = _fit(seg, u, y, w, nseg)
        cnt = np.maximum(np.bincount(seg, w, nseg), 1)
        mad = np.zeros(nseg)
        # robust scale per segment: the weighted RMS of the kept, floored
        rms = np.sqrt(np.bincount(seg, w * r * r, nseg) / cnt)
        scale = np.maximum(rms, MODEL_SIGMA)[seg]
        w = (ok & (np.abs(r) <= np.maximum(2.5 * scale, 0.3))).astype(float)
    kept = w > 0
    nk = np.bincount(seg, kept, nseg)
    on_fit = nk / counts
    good = (nk >= MIN_SLICES) & (on_fit >= MIN_ON_FIT)
    var_pt = np.maximum(np.bincount(seg, kept * r * r, nseg) / np.maximum(nk - 3, 1), MODEL_SIGMA**2)
    # The kept slices' own peaks (not the fit's values: means of raw peaks over disjoint bins are
    # independent, as the solver takes its marks); the fit's ends for the segment's ends.
    pts_all = origins + y[:, None] * n[seg]
    ends_all = origins + (y - r)[:, None] * n[seg]
    # Bin the kept slices of each good segment into `points` consecutive groups, all segments at once.
    # The ends: the first and last kept slices of each good segment.
    goods = np.flatnonzero(good)
    ends_sel = np.flatnonzero(kept & good[seg])
    start_e = np.searchsorted(seg[ends_sel], np.arange(nseg))
    out_p0 = ends_all[ends_sel[start_e[goods]]]
    out_p1 = ends_all[ends_sel[start_e[goods] + nk[goods].astype(np.int64) - 1]]
    # The points: the kept slices whose edge is isolated (see _peaks: a crowded slice's position is pulled
    # off its edge), binned into `points` consecutive groups, all segments at once. A segment without two
    # such bins is still detected (its ends) but carries too few points to be marked.
    use = kept & good[seg] & isolated
    n_use = np.bincount(seg, use, nseg)
    sel = np.flatnonzero(use)
    sseg = seg[sel]
    start = np.searchsorted(sseg, np.arange(nseg))
    rank = np.arange(len(sel)) - start[sseg]
    nk_s = n_use[sseg].astype(np.int64)
    b = np.minimum(rank * points // np.maximum(nk_s, 1), points - 1)
    key = sseg * points + b
    cnt = np.bincount(key, None, nseg * points)
    sx = np.bincount(key, pts_all[sel, 0], nseg * points)
    sy = np.bincount(key, pts_all[sel, 1], nseg * points)
    cnt = cnt.reshape(nseg, points)[goods]
    mean = np.stack([sx.reshape(nseg, points)[goods], sy.reshape(nseg, points)[goods]], -1) / np.maximum(cnt, 1)[..., None]
    var = var_pt[goods, None] / np.maximum(cnt, 1) + MODEL_SIGMA**2
    has = cnt > 0
    out_pts = [mean[i][has[i]] for i in range(len(goods))]
    out_var = [var[i][has[i]] for i in range(len(goods))]
    out_n = n[goods]
    if len(goods):
        return Segments(out_p0, out_p1, out_pts, out_var, out_n, (W, H), factor)
    empty = np.zeros((0, 2))
    return Segments(empty, empty, [], [], empty, (W, H), factor)
