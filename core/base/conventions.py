"""Trapeze's conventions, stated once; the rest of core imports them from here.

Camera model (OpenCV calib3d's, and the project format's)
---------------------------------------------------------
A world point X (3,) goes to the camera frame by ``x_cam = R @ X + t``
(``R``, ``t``: camera_from_world) and to the image by
``[u, v, 1] ~ K @ x_cam`` with ``K = [[fu, s, u0], [0, fv, v0], [0, 0, 1]]``.
Camera axes are OpenCV's: x right, y down, z forward (Blender's camera looks
down its local -Z with +Y up: :data:`CV_TO_BLENDER`). Image pixels have their
origin at the top-left corner of the image, u right, v down, and the centre
of the top-left pixel at ``(PIXEL_CENTRE, PIXEL_CENTRE) = (0.5, 0.5)``, so an
image of W x H pixels spans ``[0, W] x [0, H]``. The image of the absolute
conic is ``omega = K^-T K^-1``.

Corner labels
-------------
A parallelepiped's corners are ``X_ijk = O + i a + j b + k c``, labelled
"ijk" (:data:`BOX_LABELS`, "000".."111"). A trapezium's corners are the
paper's X1..X4 (:data:`TRAPEZIUM_LABELS`: X1X2 parallel to X3X4, pointing the
same way); the user clicks them round the shape, X1, X2, X4, X3
(:data:`TRAPEZIUM_CYCLIC_LABELS`). Two co-hemline trapezia add X5, X6
(:data:`COHEMLINE_LABELS`).

File formats
------------
The project (``trapeze.project``) and the result (``trapeze.result``), each
with its version; a photo that names no camera body gets an implicit body
whose id is :data:`IMPLICIT_BODY_PREFIX` + the photo's id (user ids never
start with it, so the two cannot collide).
"""

from __future__ import annotations

import numpy as np

#: The image coordinate of the centre of the first pixel row/column.
PIXEL_CENTRE = 0.5

#: OpenCV camera axes (x right, y down, z forward) to Blender's (x right, y up,
#: z backward) and back (its own inverse).
CV_TO_BLENDER = np.diag([1.0, -1.0, -1.0])

#: Corner labels of a parallelepiped, "ijk" for X = O + i a + j b + k c.
BOX_LABELS = tuple(f"{i}{j}{k}" for i in (0, 1) for j in (0, 1) for k in (0, 1))
#: A trapezium's corners in the paper's order (the project file's mark order).
TRAPEZIUM_LABELS = ("X1", "X2", "X3", "X4")
#: A trapezium's corners in the order a user clicks them round the shape.
TRAPEZIUM_CYCLIC_LABELS = ("X1", "X2", "X4", "X3")
#: Two trapezia sharing X1X2: X1..X4 one, X1 X2 X5 X6 the other.
COHEMLINE_LABELS = ("X1", "X2", "X3", "X4", "X5", "X6")

#: The id prefix of the camera body made for a photo that names none.
IMPLICIT_BODY_PREFIX = "@photo:"

PROJECT_FORMAT = "trapeze.project"
PROJECT_VERSION = 1
RESULT_FORMAT = "trapeze.result"
RESULT_VERSION = 1
#: A shape's optional field of snapped marks' covariances, {photo: {label: [c_uu, c_uv, c_vv]}} in px^2.
MARK_COV_FIELD = "mark_cov_px2"


def implicit_body_id(photo_id: str) -> str:
    """The id of the implicit camera body of a photo that names none."""
    return IMPLICIT_BODY_PREFIX + photo_id


def photo_of_implicit_body(body_id: str) -> str:
    """The photo id an implicit body was made for (inverse of :func:`implicit_body_id`)."""
    return body_id[len(IMPLICIT_BODY_PREFIX):]
