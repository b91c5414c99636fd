"""The marking tool's mathematics (the add-on's interactive tool draws and handles events; the geometry is
here, tested without Blender): the image region, click order, guides, epipolar lines. Imports base,
camera and model.
"""

from . import marking

__all__ = ['marking']
