"""Snapping every mark of a project to its photo's corners (what ``trapeze snap`` does).

:func:`snap_project` takes a Project and the photos' pixels (arrays: core
reads no image files) and returns a new Project whose marks are the snapped
ones, with their covariances in each shape's optional ``mark_cov_px2`` field
(docs/project-format.md), and one :class:`MarkSnap` per mark saying where it
went or why it stayed. The input Project is not changed.

Marks are read through each shape's ``marked_points(photo)`` and written back
by :func:`set_mark`, the same way for every kind (``marks[photo]`` is
``{label: (u, v)}``, or for a lines set a list of lines, labels "i.j"). A
corner snaps to the corner near it (core.snap.snap_corner), as does a point's
(kind "point") mark, by the window round it alone; a line's points
snap perpendicularly onto the edge the line lies on
(core.snap.snap_line_points), each line of a photo on its own.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np

from .conventions import BOX_LABELS, MARK_COV_FIELD
from .project_model import Project
from .snap import DEFAULT_MAX_MOVE_PX, DEFAULT_RADIUS_PX, SnapResult, as_image, snap_corner, snap_line_points

__all__ = ["MARK_COV_FIELD", "MarkSnap", "corner_neighbours", "set_mark", "snap_project", "snap_shape_corner"]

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
    (u, v), the shape's marks in one photo): where its edges go in the photo (core.snap.snap_corner's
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
    marked neighbour, else by the window round it alone (core.snap.snap_corner)."""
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
    """
    out = copy.deepcopy(project)
    snaps: list[MarkSnap] = []
    ready: dict = {}  # photo id -> its image prepared once (core.snap.as_image), or the reason there is none

    def image_of(photo_id):
        if photo_id not in ready:
            v = images.get(photo_id)
            ready[photo_id] = v if v is None or isinstance(v, str) else as_image(v)
        return ready[photo_id]

    for shape in out.shapes:
        covs = {}
        for photo_id in list(shape.marks):
            labels, points = shape.marked_points(photo_id)
            results = _snap_photo(out, shape, photo_id, image_of(photo_id), points, radius_px, max_move_px)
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


def _snap_photo(project: Project, shape, photo_id: str, image, points, radius_px, max_move_px) -> list[SnapResult]:
    def kept(note: str) -> list[SnapResult]:
        return [SnapResult(uv=np.array(p, float), cov=None, moved_px=0.0, ok=False, note=note) for p in points]

    photo = project.photo(photo_id)
    if image is None:
        return kept("the photo has no image to snap to")
    if isinstance(image, str):
        return kept(image)
    img = as_image(image)
    h, w = img.shape
    if (w, h) != tuple(photo.size):
        return kept(f"the image is {w} x {h} px but the photo's size is {photo.width} x {photo.height}: "
                    "check the photo's size or its image")
    if shape.kind == "lines":  # each line onto its own edge, in the order marked_points lists them
        return [r for line in shape.marks[photo_id]
                for r in snap_line_points(img, line, radius_px=radius_px, max_move_px=max_move_px)]
    # A corner of a shape snaps along the shape's edges toward its marked neighbours (the shape-aware snap);
    # one without marked neighbours by the window round it alone.
    marks = dict(zip(shape.marked_points(photo_id)[0], points))
    return [snap_shape_corner(img, shape.kind, label, p, marks, radius_px=radius_px, max_move_px=max_move_px)
            for label, p in marks.items()]
