"""Trapeze's solver: cameras and shapes from marked photos. numpy and scipy only.

Typical use::

    from trapeze import core
    project = core.load_project("house.json")
    result = core.solve(project)
    core.write_json_atomic("house.result.json", core.result_to_dict(result))

Everything here is importable without Blender; nothing here imports bpy,
mathutils or gpu (a test checks it).
"""

from .base.errors import (DegenerateInputError, DetectionCancelled, ImageRejected, NoSolutionError, NoStructure,
                          ProjectFormatError, TrapezeError, UnderdeterminedError)
from .io import (
    BOX_FACES,
    BOX_LABELS,
    CameraBody,
    Parallelepiped,
    Photo,
    Project,
    Trapezium,
    load_project,
    parse_project,
    parse_project_text,
    project_to_dict,
    save_project,
    trapezium_from_cyclic,
    trapezium_to_cyclic,
    write_json_atomic,
)
from .io.result_file import (
    load_result,
    result_from_dict,
    result_from_text,
    result_to_dict,
    result_to_json,
)
from .model.result_model import PhotoResult, Result, ShapeResult
from .image.detection import LENS_MIN_PHOTOS, LENS_POINTS, Detection, detect_lines, lens_from_detections, lens_photos
from .solving.robust import Robust, RobustReport
from .solving.solver import solve

__all__ = [
    "BOX_FACES",
    "BOX_LABELS",
    "CameraBody",
    "DegenerateInputError",
    "Detection",
    "DetectionCancelled",
    "ImageRejected",
    "NoSolutionError",
    "NoStructure",
    "Parallelepiped",
    "Photo",
    "PhotoResult",
    "Project",
    "ProjectFormatError",
    "Result",
    "Robust",
    "RobustReport",
    "ShapeResult",
    "Trapezium",
    "TrapezeError",
    "UnderdeterminedError",
    "detect_lines",
    "lens_from_detections",
    "LENS_POINTS",
    "LENS_MIN_PHOTOS",
    "lens_photos",
    "load_project",
    "load_result",
    "parse_project",
    "parse_project_text",
    "project_to_dict",
    "result_from_dict",
    "result_from_text",
    "result_to_dict",
    "result_to_json",
    "save_project",
    "solve",
    "trapezium_from_cyclic",
    "trapezium_to_cyclic",
    "write_json_atomic",
]
