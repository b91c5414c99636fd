"""The Lines tool's geometry of detected segments: which one lies under a hand-drawn segment, and where the
hand segment's ends fall on it. numpy only (the add-on's tool calls these; tests call them directly).

A detected segment is a line's points in image pixels, in order (two: its ends; more: points along a long
edge). Its line is the total-least-squares fit through them (for two points, the line through both).
"""

from __future__ import annotations

import numpy as np

#: A press and release of the mouse this close (region pixels) is a click, not a drawn segment.
CLICK_PX = 3.0
#: A hand segment lies on a detected one when both its ends are this close to the detected line (pixels) ...
SNAP_PX = 2.0
#: ... and the two directions differ by at most this (degrees).
SNAP_DEG = 2.0


def is_click(press_xy, release_xy, limit: float = CLICK_PX) -> bool:
    """Whether the mouse released at ``release_xy`` after a press at ``press_xy`` (region pixels) clicked."""
    return float(np.hypot(*np.subtract(release_xy, press_xy))) <= limit


def fitted_line(points):
    """(a point on it, its unit direction) of the line through ``points`` (n x 2, n >= 2), least squares across it."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    c = pts.mean(axis=0)
    _, _, vt = np.linalg.svd(pts - c)
    d = vt[0]
    if (pts[-1] - pts[0]) @ d < 0:  # along the points' own order
        d = -d
    return c, d


def distances_across(points, line) -> np.ndarray:
    """Signed distances of ``points`` from ``line`` = (point, unit direction), along its left normal."""
    c, d = line
    n = np.array([-d[1], d[0]])
    return (np.asarray(points, dtype=float).reshape(-1, 2) - c) @ n


def project_across(points, line) -> np.ndarray:
    """``points`` moved onto ``line`` along its normal only (their positions along it kept)."""
    c, d = line
    n = np.array([-d[1], d[0]])
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    return pts - np.outer(distances_across(pts, line), n)


def angle_deg(d1, d2) -> float:
    """The angle between two lines' directions, 0..90 degrees (a line has no orientation)."""
    d1, d2 = np.asarray(d1, dtype=float), np.asarray(d2, dtype=float)
    c = abs(float(d1 @ d2)) / (np.linalg.norm(d1) * np.linalg.norm(d2))
    return float(np.degrees(np.arccos(min(c, 1.0))))


def overlaps(p, q, points) -> bool:
    """Whether segment p-q, seen along the detected segment through ``points``, overlaps it (and is not a
    separate stretch of the same straight line)."""
    c, d = fitted_line(points)
    s = (np.asarray(points, dtype=float).reshape(-1, 2) - c) @ d
    a, b = sorted(((np.asarray(p, dtype=float) - c) @ d, (np.asarray(q, dtype=float) - c) @ d))
    return a <= s.max() and b >= s.min()


def lies_on(p, q, points, max_px: float = SNAP_PX, max_deg: float = SNAP_DEG) -> float | None:
    """How far (pixels, the larger end's distance) hand segment p-q is from the detected segment through
    ``points`` when it lies on it: both ends within ``max_px`` of its line, the directions within ``max_deg``,
    the two overlapping along it. None when it does not."""
    line = fitted_line(points)
    dist = np.abs(distances_across([p, q], line))
    hand = np.asarray(q, dtype=float) - np.asarray(p, dtype=float)
    if not hand.any() or dist.max() > max_px or angle_deg(hand, line[1]) > max_deg or not overlaps(p, q, points):
        return None
    return float(dist.max())


def segment_under(p, q, candidates, max_px: float = SNAP_PX, max_deg: float = SNAP_DEG) -> int | None:
    """Index of the detected segment (``candidates``: each its points, n x 2) hand segment p-q lies on, the
    nearest when several do; None when it lies on none."""
    best, best_d = None, np.inf
    for i, points in enumerate(candidates):
        d = lies_on(p, q, points, max_px, max_deg)
        if d is not None and d < best_d:
            best, best_d = i, d
    return best
