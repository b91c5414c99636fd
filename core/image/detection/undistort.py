"""Segments through a known lens: their points undistorted (trapeze.core's radial model), for the grouping.

The grouping assumes straight lines through vanishing points, so it runs on the undistorted copy; the sets
are written from the segments' own points (the photo's pixels: the format's marks are where the photo shows
them) and the solve is given the lens.
"""

from __future__ import annotations

import numpy as np
from ...camera.distortion import undistort_pixels

from .segments_model import Segments


def undistorted(segments: Segments, K, k1: float, k2: float) -> Segments:
    """A copy of `segments` (same order) with every point and end undistorted through K, k1, k2."""
    def u(a):
        a = np.asarray(a, float)
        return undistort_pixels(a, K, k1, k2) if len(a) else a
    return Segments(u(segments.p0), u(segments.p1), [u(p) for p in segments.points], segments.var_across,
                    segments.normal, segments.size, segments.factor)
