"""The camera model: :class:`Camera` (K, R, t and the lens: project, back-project, centre, Blender's view
plane), radial lens distortion (k1, k2) and Blender's camera (lens, sensor, shift, pixel aspect) to and
from K, R, t. Imports only :mod:`..base`.
"""

from . import camera, camera_conversion, distortion
from .camera import Camera

__all__ = ['Camera', 'camera', 'camera_conversion', 'distortion']
