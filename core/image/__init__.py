"""Pixels: snapping marks to the photo's edges and corners (and the evidence for each), photo-to-render
alignment, undistorting a photo, automatic line detection (`detection`). Imports the stages below it
(base, camera, model, io, solving).
"""

from . import (alignment, detection, snap, snap_base, snap_evidence, snap_lines, snap_project, snap_shape,
               undistort_image)

__all__ = ['alignment', 'detection', 'snap', 'snap_base', 'snap_evidence', 'snap_lines', 'snap_project',
           'snap_shape', 'undistort_image']
