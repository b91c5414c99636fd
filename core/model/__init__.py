"""The data: a project (photos, camera bodies, shapes, lines sets, points, faces and their marks), the
shapes' forms (known lengths, repeats) and a solve's result (cameras, shapes, lines sets). The six box
faces are defined here (``project_model.BOX_QUADS``). Imports :mod:`..base` and :mod:`..camera`.
"""

from . import project_model, result_model, shapes

__all__ = ['project_model', 'result_model', 'shapes']
