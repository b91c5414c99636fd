"""The project file: its model, its reader and its writer, under one name.

:mod:`.project_model` holds the dataclasses, :mod:`.project_reader` reads and
validates a file (``load_project`` / ``parse_project``), :mod:`.project_writer`
writes one back (``project_to_dict`` / ``save_project``); the JSON file
handling both formats share is :mod:`.jsonio`. This module re-exports them so
``trapeze.core.io`` keeps its names.
"""

from __future__ import annotations

from ..base.conventions import BOX_LABELS
from ..base.conventions import PROJECT_FORMAT as FORMAT
from ..base.conventions import PROJECT_VERSION as VERSION
from .jsonio import (
    MAX_FILE_BYTES,
    MAX_JSON_DEPTH,
    BadNumber,
    check_json_tree,
    decode_json,
    json_depth,
    read_text_file,
    write_json_atomic,
)
from ..model.project_model import BOX_ANGLES, BOX_FACES, BOX_LENGTHS, BOX_RATIOS, DEFAULT_MARKING_SIGMA_PX, MARKING_SIGMA_RANGE
from ..model.project_model import MIN_SEPARATION_PX, SHAPE_KINDS, CameraBody, CoHemline, Parallelepiped, Photo, Project
from ..model.project_model import LINE_AXES, LINE_EDGES, Lines, Shape, Trapezium, trapezium_from_cyclic, trapezium_to_cyclic
from .project_reader import MAX_IMAGE_PX, MAX_PRIOR, load_project, parse_project, parse_project_text
from ..model.project_model import NO_DISTORTION, RadialDistortion
from .project_writer import distortion_to_file, project_to_dict, save_project

__all__ = [
    "BOX_ANGLES", "BOX_FACES", "BOX_LABELS", "BOX_LENGTHS", "BOX_RATIOS", "DEFAULT_MARKING_SIGMA_PX", "FORMAT",
    "LINE_AXES", "LINE_EDGES", "Lines", "MARKING_SIGMA_RANGE", "MAX_FILE_BYTES", "MAX_IMAGE_PX", "MAX_JSON_DEPTH", "MAX_PRIOR", "MIN_SEPARATION_PX",
    "NO_DISTORTION", "RadialDistortion", "distortion_to_file",
    "SHAPE_KINDS", "VERSION", "BadNumber", "CameraBody", "CoHemline", "Parallelepiped", "Photo", "Project", "Shape",
    "Trapezium", "check_json_tree", "decode_json", "json_depth", "load_project", "parse_project",
    "parse_project_text", "project_to_dict", "read_text_file", "save_project", "trapezium_from_cyclic",
    "trapezium_to_cyclic", "write_json_atomic",
]
