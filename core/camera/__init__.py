"""The camera model beyond the pinhole: radial lens distortion (k1, k2) and Blender's camera (lens, sensor,
shift, pixel aspect) to and from K, R, t. Imports only :mod:`..base`.
"""

from . import camera_conversion, distortion

__all__ = ['camera_conversion', 'distortion']
