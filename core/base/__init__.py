"""What every stage stands on: the conventions (pixels, cameras, labels, the file formats' names), the
errors core raises, small geometry (rotations, homogeneous points, normalisation), union-find and the
repeated-value finder. Imports nothing from the rest of core.
"""

from . import conventions, errors, geometry, repeats, unionfind

__all__ = ['conventions', 'errors', 'geometry', 'repeats', 'unionfind']
