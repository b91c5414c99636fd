"""Snapping every mark of a project to its photo's corners (what ``trapeze snap`` does).

:func:`snap_project` takes a Project and the photos' pixels (arrays: core
reads no image files) and returns a new Project whose marks are the snapped
ones, with their covariances in each shape's optional ``mark_cov_px2`` field
(docs/project-format.md), and one :class:`MarkSnap` per mark saying where it
went or why it stayed. The input Project is not changed.

Marks are read through each shape's ``marked_points(photo)`` and written back
by :func:`set_mark`, the same way for every kind (``marks[photo]`` is
``{label: (u, v)}``, or for a lines set a list of lines, labels "i.j"). A
corner snaps to the corner near it (core.image.snap.snap_corner), as does a point's
(kind "point") mark, by the window round it alone; a line's points
snap perpendicularly onto the edge the line lies on
(core.image.snap.snap_line_points), each line of a photo on its own.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np

from ..base.conventions import BOX_LABELS, MARK_COV_FIELD
from ..solving.distortion_start import has_distortion
from ..solving.mark_weights import scale_px
from ..model.project_model import Project
from .snap import DEFAULT_MAX_MOVE_PX, DEFAULT_RADIUS_PX, SnapResult, as_image, snap_corner, snap_line_points
from .snap_evidence import click_scale, line_evidence

__all__ = ["MARK_COV_FIELD", "MarkSnap", "corner_neighbours", "image_problem", "set_mark", "snap_project",
           "snap_shape_corner"]

#: The edges of each corner shape between its corner labels (a box's 12: labels differing in one digit; a
#: trapezium's 4 sides, X1X2 and X3X4 the parallel ones; a co-hemline's two trapezia sharing X1X2).
_TRAPEZIUM_SIDES = (("X1", "X2"), ("X2", "X4"), ("X4", "X3"), ("X3", "X1"))
SHAPE_EDGES = {
    "parallelepiped": tuple((a, b) for a in BOX_LABELS for b in BOX_LABELS
                            if a < b and sum(x != y for x, y in zip(a, b)) == 1),
    "trapezium": _TRAPEZIUM_SIDES,
    "cohemline": _TRAPEZIUM_SIDES + (("X2", "X6"), ("X6", "X5"), ("X5", "X1")),
}
#: The kinds whose corners snap along their edges: a box's. (A trapezium's sides on a chessboard run through
#: the grid's X junctions and bend with the lens: there the strips' fits claimed a precision they did not
#: have, and weighted by it the solve got worse, bench section 8; those corners keep the window's snap.)
SHAPE_AWARE_KINDS = ("parallelepiped",)


def corner_neighbours(kind: str, label: str, marks: dict) -> list:
    """The marked corners (pixels) a corner `label` of a shape of `kind` has an edge to, from `marks` (label ->
    (u, v), the shape's marks in one photo): where its edges go in the photo (core.image.snap.snap_corner's
    ``neighbours``). Empty for a kind without edges (a point) or when none of its neighbours is marked."""
    out = []
    for a, b in SHAPE_EDGES.get(kind, ()):
        other = b if a == label else a if b == label else None
        if other is not None and other in marks:
            out.append(np.asarray(marks[other], float))
    return out


def snap_shape_corner(image, kind: str, label: str, uv, marks: dict, *, radius_px: float = DEFAULT_RADIUS_PX,
                      max_move_px: float = DEFAULT_MAX_MOVE_PX) -> SnapResult:
    """Corner `label` (clicked at `uv`) of a shape of `kind` snapped as ``trapeze snap`` snaps it: along its edges
    toward the shape's other marks in the photo (`marks`, label -> (u, v)) for a kind in SHAPE_AWARE_KINDS with a
    marked neighbour, else by the window round it alone (core.image.snap.snap_corner)."""
    neighbours = corner_neighbours(kind, label, marks) if kind in SHAPE_AWARE_KINDS else []
    return snap_corner(image, uv, radius_px=radius_px, max_move_px=max_move_px, neighbours=neighbours or None)


@dataclass(frozen=True)
class MarkSnap:
    """One mark's snap: which mark, where it was, and the result."""

    shape: str
    photo: str
    label: str
    before: np.ndarray
    result: SnapResult
    on_edge: bool = False  # a line's point: it moved across its edge only, and only that direction is known

    @property
    def sigma_px(self) -> float | None:
        """The std that matters (px): a corner's larger one; a line point's across its edge (its smaller)."""
        cov = self.result.cov
        if cov is None:
            return None
        return float(np.sqrt(np.linalg.eigvalsh(cov)[0])) if self.on_edge else self.result.sigma_px


def set_mark(shape, photo_id: str, label: str, uv) -> None:
    """Move one mark of `shape` (the counterpart of ``marked_points``: a lines set's "i.j" is line i, point j)."""
    uv = np.asarray(uv, dtype=float).reshape(2).copy()
    if shape.kind == "lines":
        i, j = (int(k) - 1 for k in label.split("."))
        shape.marks[photo_id][i][j] = uv
    else:
        shape.marks[photo_id][label] = uv


def snap_project(project: Project, images: dict, *, radius_px: float = DEFAULT_RADIUS_PX,
                 max_move_px: float = DEFAULT_MAX_MOVE_PX) -> tuple[Project, list[MarkSnap]]:
    """Snap every mark of every photo that has pixels in `images` (photo id -> array or a reason string).

    A photo absent from `images` keeps its marks with the note "no image";
    a string in place of an array is the reason the image could not be had
    (unreadable, ...), noted on each of its marks; an image whose size is not
    the photo's keeps its marks too (their pixels would not be the image's).
    A photo's snapped lines are then checked against the project's own
    evidence (core.image.snap_evidence): they stay as marked where snapping them does
    not clearly make each set's lines meet better, and are never weighted
    above what that check supports.
    """
    out = copy.deepcopy(project)
    ready: dict = {}  # photo id -> its image prepared once (core.image.snap.as_image), or the reason there is none

    def image_of(photo_id):
        if photo_id not in ready:
            v = images.get(photo_id)
            ready[photo_id] = v if v is None or isinstance(v, str) else as_image(v)
        return ready[photo_id]

    found = {}  # (shape index, photo id) -> (labels, points, results)
    for k, shape in enumerate(out.shapes):
        for photo_id in list(shape.marks):
            labels, points = shape.marked_points(photo_id)
            found[(k, photo_id)] = (labels, points, _snap_photo(out, shape, photo_id, image_of(photo_id), points,
                                                                radius_px, max_move_px))
    _weigh_lines(out, found)
    snaps: list[MarkSnap] = []
    for k, shape in enumerate(out.shapes):
        covs = {}
        for photo_id in list(shape.marks):
            labels, points, results = found[(k, photo_id)]
            for label, before, res in zip(labels, points, results):
                snaps.append(MarkSnap(shape.id, photo_id, label, np.array(before, float), res, shape.kind == "lines"))
                if res.ok:
                    set_mark(shape, photo_id, label, res.uv)
                    covs.setdefault(photo_id, {})[label] = [float(res.cov[0, 0]), float(res.cov[0, 1]),
                                                            float(res.cov[1, 1])]
        # Covariances describe these marks as snapped now: an older entry for a mark that stayed is dropped.
        if covs:
            shape.extra[MARK_COV_FIELD] = covs
        else:
            shape.extra.pop(MARK_COV_FIELD, None)
    return out, snaps


def _weigh_lines(project: Project, found: dict) -> None:
    """Each photo's snapped lines weighed by the evidence (core.image.snap_evidence), in `found` (see snap_project):
    kept as marked where the snap does not clearly make the lines meet better, else their covariances raised to
    what the clicks' own error and the lines' scatter support."""
    sigma0 = scale_px(project)
    for photo_id, sets in _snapped_lines(project, found).items():
        points = [(key, j) for key, whole in sets for idx in whole for j in idx]
        claimed = {pt: _across(found[pt[0]][2][pt[1]]) for pt in points}
        moves = [float(claimed[(key, j)][1] @ (found[key][2][j].uv - found[key][1][j])) ** 2 for key, j in points]
        scale = click_scale(moves, sigma0)
        evidence = None
        if not has_distortion(project.camera(project.photo(photo_id).camera)):  # (a lens bends the lines)
            evidence = line_evidence([[np.array([found[key][1][j] for j in idx], float) for idx in whole]
                                      for key, whole in sets],
                                     [[np.array([found[key][2][j].uv for j in idx]) for idx in whole]
                                      for key, whole in sets])
        if evidence is not None and not evidence.improved:
            note = (f"snapped, this photo's lines would meet at their vanishing points not clearly better than as "
                    f"marked ({math.sqrt(evidence.after):.2f} px of scatter against {math.sqrt(evidence.before):.2f} "
                    "px): they were on their edges already, and the snap would shift the answer more than improve "
                    "it; it stays as marked")
            for key, j in points:
                found[key][2][j] = SnapResult(uv=np.array(found[key][1][j], float), cov=None, moved_px=0.0, ok=False,
                                              note=note)
            continue
        mean_claimed = float(np.mean([v for v, _ in claimed.values()]))
        for (key, j), (var, normal) in claimed.items():
            r = found[key][2][j]
            raised = var * scale
            if evidence is not None:
                raised = max(raised, evidence.variance_across(var, mean_claimed, sigma0))
            t = np.array([-normal[1], normal[0]])
            cov = raised * np.outer(normal, normal) + float(t @ r.cov @ t) * np.outer(t, t)
            found[key][2][j] = SnapResult(uv=r.uv, cov=cov, moved_px=r.moved_px, ok=True)


def _snapped_lines(project: Project, found: dict) -> dict:
    """photo id -> [((shape index, photo id), [each snapped line's indices into its results])] of the lines sets."""
    out: dict = {}
    for (k, photo_id), (labels, _, results) in found.items():
        if project.shapes[k].kind != "lines":
            continue
        lines: dict = {}
        for j, label in enumerate(labels):
            lines.setdefault(label.split(".")[0], []).append(j)
        whole = [idx for idx in lines.values() if all(results[j].ok for j in idx)]
        if whole:
            out.setdefault(photo_id, []).append(((k, photo_id), whole))
    return out


def _across(result: SnapResult) -> tuple[float, np.ndarray]:
    """A line point's variance across its edge and the edge's normal (the covariance's smaller eigenpair)."""
    w, V = np.linalg.eigh(result.cov)
    return float(w[0]), V[:, 0]


def image_problem(photo, image) -> str | None:
    """Why no mark of `photo` can be snapped on `image` (as snap_project takes it: None, the reason it could not be
    had, or its pixels), or None when they can."""
    if image is None:
        return "the photo has no image to snap to: give it an `image` (a file next to the project)"
    if isinstance(image, str):
        return image
    h, w = as_image(image).shape
    if (w, h) != tuple(photo.size):
        return (f"the image is {w} x {h} px but the photo's size is {photo.width} x {photo.height}: check the "
                "photo's size or its image")
    return None


def _snap_photo(project: Project, shape, photo_id: str, image, points, radius_px, max_move_px) -> list[SnapResult]:
    def kept(note: str) -> list[SnapResult]:
        return [SnapResult(uv=np.array(p, float), cov=None, moved_px=0.0, ok=False, note=note) for p in points]

    problem = image_problem(project.photo(photo_id), image)
    if problem is not None:
        return kept(problem)
    img = as_image(image)
    if shape.kind == "lines":  # each line onto its own edge, in the order marked_points lists them
        return [r for line in shape.marks[photo_id]
                for r in snap_line_points(img, line, max_move_px=max_move_px)]
    # A corner of a shape snaps along the shape's edges toward its marked neighbours (the shape-aware snap);
    # one without marked neighbours by the window round it alone.
    marks = dict(zip(shape.marked_points(photo_id)[0], points))
    return [snap_shape_corner(img, shape.kind, label, p, marks, radius_px=radius_px, max_move_px=max_move_px)
            for label, p in marks.items()]
