"""The lens distortion's part of the solver's start: is it measured, its linear start, the undistorted marks.

A body whose prior ``distortion`` is null estimates OpenCV's k1, k2 in the
bundle; the bundle needs a start near them, and the linear method (a
pinhole camera's) needs marks without them. So, for every body with a
distortion (estimated or known):

1. the pinhole K of the linear method (distortion ignored) comes first;
2. an estimated distortion starts from the plumb-line fit
   (:func:`trapeze.core.solving.plumbline.plumb_line`) of the body's marked lines
   with three or more points (no such line: from no distortion, the bundle
   finds it from the corners); a known one is itself;
3. the marks are undistorted with that K and distortion, and the linear
   method runs again on them: a better K (and, from it, the placement);
4. an estimated k1, k2 are rescaled to the new focal length: straightness
   fixes the distortion in pixels, k1 / f^2 and k2 / f^4.

Four corners of a planar shape are fitted exactly by a homography of the
photo, whatever the distortion, and a line's two points by a straight line,
so a body whose photos show nothing else (no line of three or more points,
no shape of more than four corners) leaves its distortion free:
:func:`check_distortion_measured` refuses it up front with the advice that
fixes it, in the terms of what the body's photos show (lines, corners).
"""

from __future__ import annotations

import copy

import numpy as np

from ..camera.distortion import undistort_pixels
from ..base.errors import DistortionRangeError, UnderdeterminedError
from .plumbline import plumb_line
from ..model.project_model import NO_DISTORTION, RadialDistortion

#: The advice of a refusal of an estimated distortion the marks do not measure.
DISTORTION_ADVICE = "mark lines with 3+ points along them, or more corners near the image's edges"
#: The same for photos marked with lines only.
LINES_DISTORTION_ADVICE = ("mark 3 or more points along lines (a curved edge bends between its ends), on lines "
                           "near the image's edges, where the lens bends them most")


def has_distortion(body) -> bool:
    """Whether a body's photos go through a lens distortion (estimated or known)."""
    return body.distortion != NO_DISTORTION


def check_distortion_measured(problem, body_name) -> None:
    """Refuse a body that estimates its distortion where no photo of it can show one (see the module)."""
    for b in problem.bodies:
        if b.distortion is not None:
            continue
        pids = {p.id for p in problem.photos if p.camera == b.id}
        lines = [points for o in problem.line_observations if o.photo.id in pids for points in o.shape.marks[o.photo.id]]
        corners = [o for o in problem.observations if o.photo.id in pids]
        curved = any(len(points) >= 3 for points in lines)
        beyond_homography = any(len(o.labels) > 4 for o in corners)
        if not (curved or beyond_homography):
            why = (["four corners a photo fit any distortion"] if corners else []) + (
                ["a line's two points fit a straight line under any distortion"] if lines else [])
            advice = LINES_DISTORTION_ADVICE if lines and not corners else DISTORTION_ADVICE
            raise UnderdeterminedError(
                f"camera {body_name(b)}: the lens distortion (distortion null) is not measured by these marks: "
                f"{' and '.join(why)}: {advice}, or remove the distortion prior"
            )


def _lines_of_body(problem, body_id: str) -> list[np.ndarray]:
    pids = {p.id for p in problem.photos if p.camera == body_id}
    return [np.asarray(points, float) for o in problem.line_observations if o.photo.id in pids
            for points in o.shape.marks[o.photo.id] if len(points) >= 3]


def plumb_line_start(problem, K: dict) -> dict[str, tuple[float, float]]:
    """(k1, k2) per body with a distortion: a known one's values; an estimated one's plumb-line fit on the
    pinhole K, or (0, 0) when its lines do not measure it (the bundle then finds it from the corners)."""
    start = {}
    for b in problem.bodies:
        if isinstance(b.distortion, RadialDistortion):
            start[b.id] = (float(b.distortion.k1), float(b.distortion.k2))
        elif b.distortion is None:
            k = (0.0, 0.0)
            lines = _lines_of_body(problem, b.id)
            if lines and b.id in K:
                try:
                    fit = plumb_line(lines, K[b.id])
                    k = (fit.k1, fit.k2)
                except UnderdeterminedError:
                    pass  # lines through the centre, or too short: the corners' bundle decides
            start[b.id] = k
    return start


def undistorted_project(project, K: dict, distortion: dict):
    """A copy of `project` with every mark of a photo of a body in `distortion` undistorted (K, k1, k2) and
    the bodies' distortion priors removed: what the pinhole linear method and the placement take. None when
    a mark lies beyond a distortion's fold (the start is then the distorted marks themselves)."""
    photos = {p.id: p for p in project.photos}

    def undistort(pid, uv):
        body = photos[pid].camera
        if body not in distortion or body not in K:
            return np.asarray(uv, float)
        return undistort_pixels(np.asarray(uv, float), K[body], *distortion[body])

    out = copy.copy(project)
    out.cameras = [copy.copy(c) for c in project.cameras]
    for c in out.cameras:
        c.distortion = NO_DISTORTION
    out.shapes = []
    try:
        for s in project.shapes:
            s = copy.copy(s)
            marks = {}
            for pid, m in s.marks.items():
                if isinstance(m, dict):  # corners by label
                    marks[pid] = {lab: undistort(pid, uv) for lab, uv in m.items()}
                elif isinstance(m, list):  # lines: a list of point arrays
                    marks[pid] = [undistort(pid, points) for points in m]
                else:  # one point
                    marks[pid] = undistort(pid, m)
            s.marks = marks
            out.shapes.append(s)
    except DistortionRangeError:
        return None
    return out


def rescale(distortion: dict, problem, K_old: dict, K_new: dict) -> dict:
    """Estimated (k1, k2) moved to a new focal length, keeping the distortion in pixels (k1 f^-2, k2 f^-4)."""
    out = dict(distortion)
    for b in problem.bodies:
        if b.distortion is None and b.id in out and b.id in K_old and b.id in K_new:
            ratio = K_new[b.id][0, 0] / K_old[b.id][0, 0]
            k1, k2 = out[b.id]
            out[b.id] = (k1 * ratio**2, k2 * ratio**4)
    return out
