"""Marks to cameras and shapes: the problem and its invariants, the linear start (shapes, lines, the lens
start by plumb lines), the poses, the frame, the bundle adjustment with its weights, covariance and checks,
and :func:`.solver.solve` that runs them. Imports :mod:`..base`, :mod:`..camera`, :mod:`..model`, :mod:`..io`.
"""

from . import bundle, checks, contradiction, covariance, distortion_start, frame, frame_points, invariants
from . import linear, lines, mark_weights, plumbline, points, poses, problem, profile, solver

__all__ = [
    "bundle", "checks", "contradiction", "covariance", "distortion_start", "frame", "frame_points", "invariants",
    "linear", "lines", "mark_weights", "plumbline", "points", "poses", "problem", "profile", "solver",
]
