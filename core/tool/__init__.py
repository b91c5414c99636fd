"""The marking tool's mathematics (the add-on's interactive tool draws and handles events; the geometry is
here, tested without Blender): the image region, click order, guides, epipolar lines (``marking``); a hand
segment on a detected one (``segments``). Imports base, camera and model.
"""

from . import marking, segments

__all__ = ['marking', 'segments']
