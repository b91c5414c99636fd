"""Line segments of a photo: regions of one gradient orientation on a reduced copy, refined at full resolution.

1. Search (on the copy of at most SEARCH_SIDE px, `image.reduce`): Gaussian derivatives; pixels whose
   gradient is well above the image's noise; their gradient orientation (with polarity, as LSD: the two
   sides of a thin stripe are two edges) quantised into 16 bins of 22.5 degrees, twice, the second
   quantisation offset by half a bin so that every straight edge lies well inside a bin of one of them.
   Connected regions of one bin (scipy.ndimage.label), their gradient-weighted moments (np.bincount):
   a region is a segment candidate when it is long and thin and its gradients are across its length.
   A pixel counted by both quantisations goes to the larger region; a region keeps only if it wins most
   of its pixels (one edge, one candidate).
2. Refinement (`refine.refine_segments`): at full resolution, slice by slice across each candidate, the
   sub-pixel position of its edge; a robust fit; the edge's points every few pixels, with their variance
   across, and its ends.

Output in the project's pixels (the top-left pixel's centre at (0.5, 0.5)) of the full image.
"""

from __future__ import annotations

import numpy as np
import scipy.ndimage as ndi
import scipy.sparse
import scipy.sparse.csgraph

from .image import as_grey, reduce
from .noise import noise_sigma
from .refine import refine_segments
from .segments_model import Segments

#: The search runs on a copy whose longer side is at most this (px): 640 x 480 as it is, 12 MP at 1/4.
SEARCH_SIDE = 1100
#: Gaussian derivative scale on the search copy (px): smooths JPEG noise, keeps edges 3 px apart apart.
GRADIENT_SIGMA = 0.8
#: Orientation bins (with polarity) per turn, and how far a region's gradients may lean off its normal.
BINS = 16
#: The weakest gradient that counts (grey levels per px on 0..255; LSD's 2 / sin(22.5 deg) for its quantisation
#: noise, its gradient of a step being half the step as this one's is), and how many noise std above the noise.
MIN_GRADIENT = 5.2
NOISE_FACTOR = 4.0
#: A candidate is at least this long on the search copy (px) ...
MIN_LENGTH = 9.0
#: ... at most this wide (RMS across its fit, px: a blurred edge's gradient band is about 0.8 px RMS) ...
MAX_WIDTH_RMS = 1.25
#: ... and at least this full (pixels per px of length: a dotted texture is not an edge).
MIN_DENSITY = 1.2


def _region_stats(labels: np.ndarray, n: int, x, y, w):
    """Per region (1..n): weight, centroid, second moments (np.bincount over the labels)."""
    lab = labels
    W = np.bincount(lab, w, n + 1)[1:]
    W = np.maximum(W, 1e-12)
    mx = np.bincount(lab, w * x, n + 1)[1:] / W
    my = np.bincount(lab, w * y, n + 1)[1:] / W
    cxx = np.bincount(lab, w * x * x, n + 1)[1:] / W - mx * mx
    cxy = np.bincount(lab, w * x * y, n + 1)[1:] / W - mx * my
    cyy = np.bincount(lab, w * y * y, n + 1)[1:] / W - my * my
    count = np.bincount(lab, None, n + 1)[1:]
    return W, np.column_stack([mx, my]), cxx, cxy, cyy, count


def _components(index, ii, jj, b):
    """Connected regions (8-neighbours) of strong pixels of one bin: (label 1..n per pixel, n), one
    scipy.sparse.csgraph call for all bins (an edge joins two neighbouring strong pixels of the same bin).
    The neighbour pairs come from shifted views of the image-shaped bin map (no gathers)."""
    H, W = index.shape
    bins = np.full((H, W), -1, np.int32)
    bins[ii, jj] = b
    src, dst = [], []
    for di, dj in ((0, 1), (1, 0), (1, 1), (1, -1)):
        j0, j1 = max(0, -dj), W - max(0, dj)  # columns of the first pixel of each pair
        a_bins, o_bins = bins[:H - di, j0:j1], bins[di:, j0 + dj:j1 + dj]
        same = (a_bins >= 0) & (a_bins == o_bins)
        src.append(index[:H - di, j0:j1][same])
        dst.append(index[di:, j0 + dj:j1 + dj][same])
    src, dst = np.concatenate(src), np.concatenate(dst)
    graph = scipy.sparse.coo_matrix((np.ones(src.size, bool), (src, dst)), shape=(ii.size, ii.size))
    n, labels = scipy.sparse.csgraph.connected_components(graph, directed=False)
    return labels.astype(np.int64) + 1, n


def _candidates(small: np.ndarray):
    """Segment candidates on the search copy: (p0, p1, normal) arrays in its project pixels."""
    gx = ndi.gaussian_filter(small, GRADIENT_SIGMA, order=(0, 1))
    gy = ndi.gaussian_filter(small, GRADIENT_SIGMA, order=(1, 0))
    mag = np.hypot(gx, gy)
    # A Gaussian derivative of white noise of std s has std s / (2 sqrt(2 pi) sigma^2)^(1/2) per component.
    noise_g = noise_sigma(small) / np.sqrt(4.0 * np.sqrt(np.pi) * GRADIENT_SIGMA**3) * np.sqrt(2.0) * 0.5
    strong = mag > max(MIN_GRADIENT, NOISE_FACTOR * noise_g)
    ii, jj = np.nonzero(strong)
    if ii.size == 0:
        return np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2))
    ang = np.arctan2(gy[ii, jj], gx[ii, jj])
    x, y, w = jj + 0.5, ii + 0.5, mag[ii, jj].astype(float)
    index = np.full(small.shape, -1, np.int64)
    index[ii, jj] = np.arange(ii.size)
    per_quant = []
    for offset in (0.0, 0.5):
        b = np.floor((ang / (2 * np.pi) * BINS + offset) % BINS).astype(np.int32)
        per_quant.append(_components(index, ii, jj, b))
    # Each pixel goes to the larger of its two regions; a region stays if it wins most of its pixels.
    (la, na), (lb, nb) = per_quant
    size_a, size_b = np.bincount(la, None, na + 1), np.bincount(lb, None, nb + 1)
    a_wins = size_a[la] >= size_b[lb]
    keep_a = np.bincount(la, a_wins, na + 1) >= 0.5 * size_a
    keep_b = np.bincount(lb, ~a_wins, nb + 1) > 0.5 * size_b
    out = []
    for lab, n, keep in ((la, na, keep_a), (lb, nb, keep_b)):
        W, c, cxx, cxy, cyy, count = _region_stats(lab, n, x, y, w)
        half = 0.5 * (cxx - cyy)
        r = np.hypot(half, cxy)
        lam1, lam2 = 0.5 * (cxx + cyy) + r, np.maximum(0.5 * (cxx + cyy) - r, 0.0)
        theta = 0.5 * np.arctan2(2 * cxy, cxx - cyy)
        d = np.column_stack([np.cos(theta), np.sin(theta)])
        # Extent along the axis from the unweighted spread (a digital line's pixels are uniform along it:
        # half-length sqrt(3 var)), its width across from the weighted one.
        _, cu, uxx, uxy, uyy, _ = _region_stats(lab, n, x, y, np.ones_like(w))
        var_along = uxx * d[:, 0] ** 2 + 2 * uxy * d[:, 0] * d[:, 1] + uyy * d[:, 1] ** 2
        half_len = np.sqrt(3.0 * np.maximum(var_along, 0.0)) + 0.5
        smin = -half_len + ((cu - c) * d).sum(1)
        smax = half_len + ((cu - c) * d).sum(1)
        length = smax - smin
        # The mean gradient direction (with polarity) must be across the axis.
        gxm = np.bincount(lab, w * np.cos(ang), n + 1)[1:]
        gym = np.bincount(lab, w * np.sin(ang), n + 1)[1:]
        g = np.column_stack([gxm, gym]) / np.maximum(np.hypot(gxm, gym), 1e-12)[:, None]
        across = np.abs(g[:, 0] * d[:, 1] - g[:, 1] * d[:, 0])  # |sin| of the angle between g and the axis
        ok = (keep[1:] & (length >= MIN_LENGTH) & (np.sqrt(lam2) <= MAX_WIDTH_RMS)
              & (count >= MIN_DENSITY * length) & (across >= np.cos(np.radians(22.5))))
        p0 = c[ok] + d[ok] * smin[ok, None]
        p1 = c[ok] + d[ok] * smax[ok, None]
        out.append((p0, p1, g[ok]))
    return tuple(np.vstack([o[i] for o in out]) for i in range(3))


def detect_segments(image, *, search_side: int = SEARCH_SIDE, step_px: float | None = None,
                    refine: bool = True, points: int = 2, tick=None) -> Segments:
    """Line segments of `image` (H x W grey or colour, any real dtype), in full-resolution project pixels.

    `step_px`: spacing of the points along each edge (default 2 px on the search copy, in full-res px).
    `points`: points handed on per segment (bins of its edge's slices; 2 for a camera, more for a lens).
    `refine`: False keeps the search's segments (scaled up) unrefined, each with its two ends as points.
    `tick(fraction)`: called as the work goes (the search is the first 0.3, the refinement the rest).
    """
    tick = tick or (lambda fraction: None)
    grey = as_grey(image)
    small, factor = reduce(grey, search_side)
    tick(0.1)
    p0, p1, g = _candidates(small)
    tick(0.3)
    p0, p1 = p0 * factor, p1 * factor
    size = (grey.shape[1], grey.shape[0])
    if not refine or len(p0) == 0:
        s = Segments.from_endpoints(p0, p1, size, factor)
        s.normal = g
        return s
    return refine_segments(grey, p0, p1, g, factor, step_px=step_px, points=points,
                           tick=lambda f: tick(0.3 + 0.6 * f))
