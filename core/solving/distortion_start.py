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

from ..camera.distortion import image_radius, undistort_pixels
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


#: A plumb-line start whose k1 r^2 or k2 r^4 at the photo's corners exceeds this is no lens (each term alone would
#: move the corner by more than its own radius, the two cancelling): the fit followed a bias, not a bend.
MAX_START_TERM = 1.0


def plumb_line_start(problem, K: dict) -> dict[str, tuple[float, float]]:
    """(k1, k2) per body with a distortion: a known one's values; an estimated one's plumb-line fit on the
    pinhole K, or (0, 0) when its lines do not measure it (the bundle then finds it from the corners) or the fit
    is no lens (`MAX_START_TERM`: short detected segments' common curvature bias took it to k1 1e29, and the
    marks undistorted with such a start were warped out of all their directions)."""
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
                    k = (fit.k1, fit.k2) if _is_a_lens(fit, problem, b.id, K[b.id]) else k
                except UnderdeterminedError:
                    pass  # lines through the centre, or too short: the corners' bundle decides
            start[b.id] = k
    return start


def _is_a_lens(fit, problem, body_id: str, K: np.ndarray) -> bool:
    s = max(image_radius(K, p.size) for p in problem.photos if p.camera == body_id) ** 2
    return bool(np.isfinite([fit.k1, fit.k2]).all() and abs(fit.k1) * s <= MAX_START_TERM
                and abs(fit.k2) * s * s <= MAX_START_TERM)


def undistorted_project(project, K: dict, distortion: dict):
    """A copy of `project` with every mark of a photo of a body in `distortion` undistorted (K, k1, k2) and
    the bodies' distortion priors removed: what the pinhole linear method and the placement take. None when
    a mark lies beyond a distortion's fold (the start is then the distorted marks themselves)."""
    body_of = {p.id: p.camera for p in project.photos}
    # Every mark of a photo is undistorted in one call (a photo's detected lines are thousands of points): the
    # marks are flattened into one array a body, undistorted, and cut back into their shapes' places.
    pieces = {}  # body -> [(uv array, where it goes)]
    out = copy.copy(project)
    out.cameras = [copy.copy(c) for c in project.cameras]
    for c in out.cameras:
        c.distortion = NO_DISTORTION
    out.shapes = []
    for shape in project.shapes:
        s = copy.copy(shape)
        s.marks = marks = {}
        for pid, m in shape.marks.items():
            body = body_of.get(pid)
            # corners by label (a dict), lines (a list of point arrays), or one point
            if isinstance(m, dict):
                marks[pid], keys = dict(m), list(m)
            elif isinstance(m, list):
                marks[pid], keys = list(m), range(len(m))
            else:
                keys = [None]
            for key in keys:
                uv = np.asarray(m if key is None else m[key], float)
                if body in distortion and body in K:
                    pieces.setdefault(body, []).append((uv, (marks, pid, key)))
                elif key is None:
                    marks[pid] = uv
                else:
                    marks[pid][key] = uv
        out.shapes.append(s)
    try:
        for body, items in pieces.items():
            flat = np.concatenate([uv.reshape(-1, 2) for uv, _ in items])
            moved = undistort_pixels(flat, K[body], *distortion[body])
            at = 0
            for uv, (marks, pid, key) in items:
                n = uv.size // 2
                value = moved[at:at + n].reshape(uv.shape)
                at += n
                if key is None:
                    marks[pid] = value
                else:
                    marks[pid][key] = value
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
