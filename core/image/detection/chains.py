"""Segments of one direction that continue each other joined into one line (their points concatenated).

A lens bends a whole 3D line, which only the whole line's points show, but the detector often finds it in
pieces (a chessboard's row square by square: its edge changes polarity at every corner; a facade's edge
broken by a sign). Two segments of one set are joined when an end of one is within MAX_GAP_PX of an end of
the other, they are within MAX_ANGLE_DEG of parallel, each one's ends lie within MAX_OFFSET_PX (plus 2 % of
the gap) of the other's line extended, and they do not overlap along it (continuation, not parallel
neighbours); chains by connected components (scipy.sparse.csgraph), each chain ordered along its axis.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse
import scipy.sparse.csgraph

MAX_GAP_PX = 12.0
MAX_OFFSET_PX = 1.5
MAX_ANGLE_DEG = 4.0


def _continues(ends, p0, t, nrm, a, b, gap) -> bool:
    """Segment b continues segment a: on each other's line, not side by side."""
    tol = MAX_OFFSET_PX + 0.02 * gap
    off_b = np.abs((ends[b] - p0[a]) @ nrm[a]).max()
    off_a = np.abs((ends[a] - p0[b]) @ nrm[b]).max()
    sa = np.sort((ends[a] - p0[a]) @ t[a])
    sb = np.sort((ends[b] - p0[a]) @ t[a])
    overlap = min(sa[1], sb[1]) - max(sa[0], sb[0])
    return bool(off_b <= tol and off_a <= tol and overlap < 2.0)


def chains(segments, members) -> list[list[int]]:
    """Lists of segment indices (from `members`), each list one continued line, ordered along it."""
    m = np.asarray(members, int)
    if len(m) < 2:
        return [[int(i)] for i in m]
    p0, p1 = segments.p0[m], segments.p1[m]
    t = (p1 - p0) / np.maximum(np.hypot(*(p1 - p0).T), 1e-12)[:, None]
    nrm = np.column_stack([-t[:, 1], t[:, 0]])
    ends = np.stack([p0, p1], axis=1)  # (n, 2, 2)
    gap = np.linalg.norm(ends[:, None, :, None, :] - ends[None, :, None, :, :], axis=-1).min(axis=(2, 3))
    cand = (gap <= MAX_GAP_PX) & (np.abs(t @ t.T) >= np.cos(np.radians(MAX_ANGLE_DEG)))
    np.fill_diagonal(cand, False)
    i, j = np.nonzero(np.triu(cand))
    keep = np.array([_continues(ends, p0, t, nrm, a, b, gap[a, b]) for a, b in zip(i, j)], bool)
    i, j = (i[keep], j[keep]) if len(keep) else (i, j)
    g = scipy.sparse.coo_matrix((np.ones(len(i)), (i, j)), shape=(len(m), len(m)))
    n, lab = scipy.sparse.csgraph.connected_components(g, directed=False)
    out = []
    for k in range(n):
        idx = np.flatnonzero(lab == k)
        c = 0.5 * (p0[idx] + p1[idx])
        axis = np.linalg.svd(c - c.mean(0))[2][0] if len(idx) > 1 else t[idx[0]]
        out.append([int(m[q]) for q in idx[np.argsort(c @ axis)]])
    return out


def merged_points(segments, chain):
    """The chain's points and their variances across, ordered along it."""
    pts = np.vstack([np.asarray(segments.points[i], float).reshape(-1, 2) for i in chain])
    var = np.concatenate([np.asarray(segments.var_across[i], float).ravel() for i in chain])
    if len(pts) < 2:  # pieces whose edges are crowded (refine) carry no points
        return pts, var
    axis = np.linalg.svd(pts - pts.mean(0))[2][0]
    order = np.argsort(pts @ axis)
    return pts[order], var[order]
