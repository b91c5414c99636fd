"""Detected directions as the project format's lines sets (`kind: "lines"`, `source: "detected"`).

One set per direction and photo: its segments' points (every few px along the edge, as detected) as the
set's lines, each point's variance across its edge as `mark_cov_px2` (n n^T var + t t^T 1 px^2: across
only is measured, as `trapeze snap` writes a snapped line point). Axis sets get `direction` "x"/"y"/"z";
the others `direction: null` (a direction of their own).
"""

from __future__ import annotations

import numpy as np


DIGITS = 3  # pixels to a thousandth: far below any edge's precision


def _separated(pts, min_px=1.05):
    """Indices of points each at least min_px from the last one kept (in order)."""
    keep, last = [], None
    for k, p in enumerate(pts):
        if last is None or np.hypot(*(p - last)) >= min_px:
            keep.append(k)
            last = p
    return np.array(keep, int)


def lines_sets(segments, directions, photo_id: str, *, scale: float, prefix: str = "detected") -> list[dict]:
    """The photo's sets; every point's variance across times `scale`^2 (the inliers' noise, `inliers.vp_inliers`:
    so that the solver's a-priori 1 px stands for it, as its fit check expects)."""
    scale2 = scale**2
    sets = []
    extra = 0
    for d in directions.directions:
        if d.axis is None:
            extra += 1
            name, direction = f"{prefix}_{photo_id}_{extra}", None
        else:
            name, direction = f"{prefix}_{photo_id}_{d.axis}", d.axis
        marks, cov = _set_marks(segments, d.members, scale2)
        sets.append({"id": name, "kind": "lines", "direction": direction, "source": "detected",
                     "marks": {photo_id: marks}, "mark_cov_px2": {photo_id: cov}})
    return sets


def _set_marks(segments, members, scale2):
    """One set's lines (rounded points) and `mark_cov_px2` entries: each point's covariance
    scale2 var n n^T + t t^T (1 px^2 along: only the position across is measured). All members at once."""
    W, H = segments.size
    idx = np.asarray(members, int)
    if idx.size == 0:
        return [], {}
    pts = np.concatenate([np.asarray(segments.points[i], float).reshape(-1, 2) for i in idx])
    var = np.concatenate([np.asarray(segments.var_across[i], float).ravel() for i in idx])
    seg = np.repeat(np.arange(idx.size), [len(segments.points[i]) for i in idx])
    inside = (pts[:, 0] >= 0) & (pts[:, 0] <= W) & (pts[:, 1] >= 0) & (pts[:, 1] <= H)
    pts, var, seg = pts[inside], var[inside], seg[inside]  # the format refuses a mark outside the photo
    keep = np.ones(len(pts), bool)  # ... and two points of a line closer than 1 px
    close = (seg[1:] == seg[:-1]) & (np.hypot(*(pts[1:] - pts[:-1]).T) < 1.05)
    for s in np.unique(seg[1:][close]):
        rows = np.flatnonzero(seg == s)
        keep[rows] = False
        keep[rows[_separated(pts[rows])]] = True
    pts, var, seg = pts[keep], var[keep], seg[keep]
    first = np.flatnonzero(np.r_[True, seg[1:] != seg[:-1]])
    last = np.r_[first[1:], len(seg)] - 1
    chord = pts[last] - pts[first]
    clen = np.hypot(*chord.T)
    good = (last > first) & (clen >= 2.0)
    t = chord / np.maximum(clen, 1e-12)[:, None]
    n_pts = last - first + 1
    tx, ty = np.repeat(t[:, 0], n_pts), np.repeat(t[:, 1], n_pts)
    v = scale2 * var
    c = np.round(np.column_stack([v * ty * ty + tx * tx, (1.0 - v) * tx * ty, v * tx * tx + ty * ty]), 6)
    on = np.repeat(good, n_pts)
    bounds = np.cumsum(n_pts[good])[:-1]
    marks = [m.tolist() for m in np.split(np.round(pts[on], DIGITS), bounds)]
    line_no = np.repeat(np.arange(1, good.sum() + 1), n_pts[good])
    pos = np.arange(on.sum()) - np.repeat(np.r_[0, bounds], n_pts[good]) + 1
    cov = {f"{li}.{pj}": row for li, pj, row in zip(line_no.tolist(), pos.tolist(), c[on].tolist())}
    return marks, cov
