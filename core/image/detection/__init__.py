"""Automatic lines (issue 24): a photo's straight edges found, grouped into vanishing directions, written as
the format's lines sets (`source: "detected"`). numpy and scipy only.

image -> segments (search on a reduced copy) -> refine (full resolution) -> vanishing (RANSAC over the
minimal solver, consensus) -> inliers (the test against the grouping's camera, the noise scale) ->
project_sets (the sets) ; pipeline.detect_lines runs them all. lens.lens_from_detections: a camera body's lens
from several photos' detections (chains joins a direction's collinear pieces).
"""

from .lens import LENS_MIN_PHOTOS, LENS_POINTS, lens_from_detections, lens_photos
from .pipeline import Detection, detect_lines
from .segments import detect_segments
from .segments_model import Segments
from .vanishing import CameraPrior, Directions, NoDirections, find_directions

__all__ = ["LENS_MIN_PHOTOS", "LENS_POINTS", "CameraPrior", "Detection", "Directions", "NoDirections", "Segments", "detect_lines", "detect_segments",
           "find_directions", "lens_from_detections",
           "lens_photos"]
