"""The inlier test at the vanishing-point stage: lines far off their direction dropped before any solve.

Every point of a grouped segment is measured across the line from the segment's centroid towards its
direction's vanishing point (the grouping's camera), in units of the point's own std across its edge (the
detector's `var_across`). The common noise scale is robust over all of them (1.4826 x the median absolute
whitened distance: the inliers' noise, which clutter and curved edges do not inflate); a segment whose RMS
whitened distance exceeds CUT_SIGMAS of that scale is no member of its direction (a curved edge, a line of
another direction, clutter). The grouping's camera is the robust (soft-L1) fit of the same lines, so this is
the test the maximum-likelihood stage would make, without a solve to make it: one solve then suffices.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ...solving.robust import MIN_SET_LINES, Robust, robust_scale

#: A line is an outlier when its RMS whitened distance exceeds this many noise scales (the solver's test's).
CUT_SIGMAS = Robust.cut_sigmas


def _camera_vps(directions):
    f, c = directions.focal_px, directions.principal_point
    K = np.array([[f, 0, c[0]], [0, f, c[1]], [0, 0, 1.0]])
    return [K @ d.vector for d in directions.directions]


def whitened_distances(segments, directions) -> list:
    """Per direction, per member: the members' points' distances across the line from their centroid to
    the vanishing point, each over its own std across: [[(k,) array, ...], ...]."""
    out = []
    for d, v in zip(directions.directions, _camera_vps(directions)):
        idx = np.asarray(d.members, int)
        if idx.size == 0:
            out.append([])
            continue
        counts = np.array([len(segments.points[i]) for i in idx])
        pts = np.concatenate([np.asarray(segments.points[i], float).reshape(-1, 2) for i in idx])
        var = np.concatenate([np.asarray(segments.var_across[i], float).ravel() for i in idx])
        seg = np.repeat(np.arange(idx.size), counts)
        m = np.column_stack([np.bincount(seg, pts[:, k], idx.size) for k in (0, 1)]) / np.maximum(counts, 1)[:, None]
        w = v[:2] - m * v[2]
        w = w / np.maximum(np.hypot(*w.T), 1e-300)[:, None]
        dist = ((pts - m[seg]) * np.column_stack([-w[:, 1], w[:, 0]])[seg]).sum(1)
        out.append(np.split(dist / np.sqrt(var), np.cumsum(counts)[:-1]))
    return out


def vp_inliers(segments, directions, *, cut: float = CUT_SIGMAS):
    """(directions with the outlying members dropped, the noise scale): the scale is robust over all
    grouped points (what the sets' covariances are scaled by, so that the solver's a-priori 1 px stands for
    the inliers' noise). A direction left with fewer than MIN_SET_LINES lines goes."""
    z = whitened_distances(segments, directions)
    flat = [a for per in z for a in per if a.size >= 2]  # one point: no distance to measure
    if not flat:
        return directions, 1.0
    scale = robust_scale(np.concatenate(flat))
    kept = []
    for d, per in zip(directions.directions, z):
        # a segment with fewer than two points (refine: its edge crowded) cannot be a mark
        ok = np.array([a.size >= 2 and np.sqrt(np.mean(a * a)) <= cut * scale for a in per], bool)
        if ok.sum() >= MIN_SET_LINES:
            kept.append(replace(d, members=np.asarray(d.members)[ok]))
    return replace(directions, directions=kept), scale
