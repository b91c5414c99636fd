"""The project model: photos, camera bodies and marked shapes (format version 1).

Plain dataclasses, no reading or writing: :mod:`.project_reader` builds them
from a file and validates it, :mod:`.project_writer` writes them back, and
:mod:`.project` gathers the three. Marks are image pixels in the conventions
of :mod:`.conventions`.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Union

import numpy as np

from ..base.conventions import BOX_LABELS, COHEMLINE_LABELS, TRAPEZIUM_LABELS
from ..base.conventions import PROJECT_VERSION as VERSION

BOX_ANGLES = ("ab", "bc", "ca")
BOX_LENGTHS = ("a", "b", "c")
BOX_RATIOS = ("b/a", "c/a", "c/b")
#: The six box faces, named by the axis across them and its side (``k0``: the face ab at the origin,
#: the bottom of a box standing on the ground), each as its corner labels wound so that the normal
#: points OUT of a box whose edges (a, b, c) are right-handed (det [a b c] > 0); for a left-handed
#: box :func:`trapeze.core.scene.meshes.box_mesh` reverses them. The one definition of the faces.
BOX_QUADS = {
    "k0": ("000", "010", "110", "100"),  # face ab at the origin (bottom of a box standing on the ground)
    "k1": ("001", "101", "111", "011"),  # face ab opposite (top)
    "j0": ("000", "100", "101", "001"),  # face ac at the origin
    "j1": ("010", "011", "111", "110"),
    "i0": ("000", "001", "011", "010"),  # face bc at the origin
    "i1": ("100", "110", "111", "101"),
}
_FACE_EDGES = {"k": "ab", "j": "ac", "i": "bc"}  # the two box edges that span the face across each axis


def box_face_title(name: str) -> str:
    """A face of :data:`BOX_QUADS` as people read it: ``"k0"`` -> ``"ab (k=0)"``."""
    return f"{_FACE_EDGES[name[0]]} ({name[0]}={name[1]})"


def _ascending(quad: tuple[str, ...]) -> tuple[str, ...]:
    """A quad's corners from its lowest corner, first towards the lower of its two neighbours."""
    index = [int(lab[0]) + 2 * int(lab[1]) + 4 * int(lab[2]) for lab in quad]
    s = index.index(min(index))
    turned = quad[s:] + quad[:s]
    return turned if index[(s + 1) % 4] < index[(s - 1) % 4] else (turned[0],) + turned[:0:-1]


#: The six faces of a box by title (``"ab (k=0)"``), each as its four corner labels in cyclic order
#: from the face's lowest corner (winding aside, the faces of :data:`BOX_QUADS`, in its order).
BOX_FACES = {box_face_title(name): _ascending(quad) for name, quad in BOX_QUADS.items()}

#: Marks closer than this (pixels) are the same point; a corner closer than
#: this to the line through two others makes the three collinear.
MIN_SEPARATION_PX = 1.0


def trapezium_from_cyclic(points):
    """Paper order X1, X2, X3, X4 from four corners clicked in cyclic order.

    The user clicks P0, P1, P2, P3 around the shape with P0P1 parallel to P3P2;
    the paper wants X1X2 and X3X4 as the parallel sides pointing the same way,
    so X1, X2, X3, X4 = P0, P1, P3, P2.
    """
    p = np.asarray(points, dtype=float)
    return p[[0, 1, 3, 2]]


def trapezium_to_cyclic(points):
    """Inverse of :func:`trapezium_from_cyclic` (the same permutation)."""
    return trapezium_from_cyclic(points)


#: ``CameraBody.distortion`` when the file gives none: a pinhole camera, nothing to estimate.
NO_DISTORTION = "none"
#: The lens-distortion models the format knows; the first is the default of a value without ``model``.
DISTORTION_MODELS = ("radial",)


@dataclass
class RadialDistortion:
    """OpenCV's radial model on normalised coordinates, x_d = x (1 + k1 r^2 + k2 r^4) (see core.camera.distortion)."""

    k1: float
    k2: float = 0.0
    model: str = "radial"
    extra: dict = field(default_factory=dict)


@dataclass
class CameraBody:
    """One intrinsic matrix K shared by the photos that name it, and its priors.

    A value means known, ``None`` means unknown (to be solved). ``distortion``
    has a third state, :data:`NO_DISTORTION` (the field absent: a pinhole
    camera), beside ``None`` (estimate it) and a :class:`RadialDistortion` (known).
    """

    id: str
    skew: float | None = 0.0
    aspect: float | None = 1.0  # fv / fu
    principal_point: Union[str, tuple[float, float], None] = None  # "center" | (u0, v0) | None
    focal_px: float | None = None  # fu
    distortion: Union[str, RadialDistortion, None] = NO_DISTORTION
    implicit: bool = False  # made for a photo that names no camera; not written back
    extra: dict = field(default_factory=dict)


@dataclass
class FrameReference:
    """A known distance along a world axis, marked in a photo (fSpy's reference distance)."""

    axis: str  # "x", "y" or "z"
    anchor: np.ndarray  # (2,) pixels: a point of the plane through the origin perpendicular to the axis
    handles: np.ndarray  # (2, 2) pixels: two points of the axis line through the anchor
    distance: float  # between the two handles, in the project's units


@dataclass
class Frame:
    """Where a lines-only group's world origin is and what its scale is, marked in one photo (see core.solving.frame)."""

    origin: np.ndarray  # (2,) pixels: the world origin lies on this photo's ray through it
    reference: FrameReference | None = None  # None: the origin is DEFAULT_FRAME_DEPTH units in front of the camera
    extra: dict = field(default_factory=dict)


@dataclass
class Photo:
    id: str
    size: tuple[int, int]  # (width, height) in pixels
    camera: str  # id of a CameraBody (an implicit one when the file names none)
    image: str | None = None
    extra: dict = field(default_factory=dict)
    frame: Frame | None = None  # a lines-only group's origin and scale, when this photo states them

    @property
    def width(self) -> int:
        return self.size[0]

    @property
    def height(self) -> int:
        return self.size[1]


@dataclass
class MarkedShape:
    """What every marked shape holds besides its kind's own fields: its id, its marks by photo (each kind says
    their form) and, kept to be written back, the fields of the file's item (``extra``) and of its ``known``
    (``known_extra``) that this version does not know.

    ``marks``, ``extra`` and ``known_extra`` are keyword-only: in each kind's constructor its own fields
    follow ``id`` in their order (``Trapezium("t", 1.0)`` has r = 1.0).
    """

    id: str
    marks: dict = field(default_factory=dict, kw_only=True)
    extra: dict = field(default_factory=dict, kw_only=True)
    known_extra: dict = field(default_factory=dict, kw_only=True)


class CornerShape(MarkedShape):
    """A shape marked by labelled corners, the same way for every kind.

    ``marks[photo]`` is ``{label: (u, v) array}`` in the kind's label order
    (:attr:`corner_labels`); a trapezium or co-hemline pair has all its
    corners in every photo that marks it, a box those that are seen. The
    file forms differ (a trapezium's marks are a list there): the reader and
    writer convert.
    """

    corner_labels: tuple[str, ...] = ()

    @classmethod
    def labels(cls) -> tuple[str, ...]:
        return cls.corner_labels

    def marked_points(self, photo_id: str) -> tuple[list[str], np.ndarray]:
        """The labels marked in a photo (in label order) and their pixels, n x 2."""
        marks = self.marks[photo_id]
        labels = [lab for lab in self.corner_labels if lab in marks]
        return labels, np.array([marks[lab] for lab in labels], dtype=float).reshape(-1, 2)


def labelled(labels, points) -> dict[str, np.ndarray]:
    """``{label: point}`` from points listed in the order of ``labels`` (a file's list form)."""
    return {lab: np.asarray(p, dtype=float) for lab, p in zip(labels, points)}


@dataclass
class Trapezium(CornerShape):
    """X1X2 parallel to X3X4, same direction, X4 - X3 = r (X2 - X1)."""

    r: float | None = None
    angle_deg: float | None = None  # angle between X1->X3 and X1->X2
    t: float | None = None  # |X1X3| / |X1X2|
    isosceles: bool = False  # |X1X3| = |X2X4|
    length: float | None = None  # |X1X2|

    kind = "trapezium"
    corner_labels = TRAPEZIUM_LABELS


@dataclass
class Parallelepiped(CornerShape):
    """A box with corners X_ijk = O + i a + j b + k c."""

    angles_deg: dict[str, float] = field(default_factory=dict)  # "ab", "bc", "ca"
    lengths: dict[str, float] = field(default_factory=dict)  # "a", "b", "c"
    ratios: dict[str, float] = field(default_factory=dict)  # "b/a", "c/a", "c/b"

    kind = "parallelepiped"
    corner_labels = BOX_LABELS


@dataclass
class CoHemline(CornerShape):
    """Two trapezia sharing the side X1X2, not in one plane (paper §1.3).

    X1X2 || X3X4 || X5X6, all pointing the same way, X4 - X3 = r1 (X2 - X1),
    X6 - X5 = r2 (X2 - X1); X1 X2 X3 X4 is one trapezium, X1 X2 X5 X6 the
    other. With r1 = r2 = 1 it is two adjacent faces of a parallelepiped.
    The edges from X1 are named like a box's: a = X1X2, b = X1X3, c = X1X5,
    so the priors read as a box's (angles ab, bc, ca; lengths; ratios b/a = t1,
    c/a = t2).
    """

    r1: float | None = None
    r2: float | None = None
    angles_deg: dict[str, float] = field(default_factory=dict)
    lengths: dict[str, float] = field(default_factory=dict)
    ratios: dict[str, float] = field(default_factory=dict)

    kind = "cohemline"
    corner_labels = COHEMLINE_LABELS


@dataclass
class Lines(MarkedShape):
    """A family of parallel 3D lines (format: kind "lines"), marked as lines through points in photos.

    ``direction``: "x", "y" or "z" (an axis of the group's world frame),
    ``{"shape": id, "edge": e}`` (parallel to that shape's edge) or None (a
    direction of its own, solved). Each marked line is two or more points on
    the image of one 3D line of the set; lines are not matched across photos:
    ``marks[photo]`` is that photo's lines, each an (n_i, 2) array.
    """

    direction: Union[str, dict, None] = None
    #: Who placed the lines: None (the field absent: by hand, as every file before it) or one of LINE_SOURCES.
    source: str | None = field(default=None, kw_only=True)

    kind = "lines"

    def labels(self) -> tuple[str, ...]:
        """No fixed labels: a set's points are named per photo (see `marked_points`)."""
        return ()

    def marked_points(self, photo_id: str) -> tuple[list[str], np.ndarray]:
        """Labels "i.j" (line i, point j, 1-based) and the stacked (n, 2) points of one photo."""
        lines = self.marks[photo_id]
        labels = [f"{i + 1}.{j + 1}" for i, line in enumerate(lines) for j in range(len(line))]
        return labels, np.vstack(lines).reshape(-1, 2)


#: The label of a point's one mark (and its one "corner"), so that every front end handles a point as corners.
POINT_LABEL = "P"
#: The world axes a point may follow from another point (`on: {"point": ID, "direction": D}`).
POINT_DIRECTIONS = ("x", "y", "z")


@dataclass
class Point(CornerShape):
    """A point of the scene (format: kind "point"), marked once in each photo that shows it.

    ``marks[photo]`` is ``{"P": (u, v)}``. ``position`` is its known world position (a control point) or None.
    ``on`` constrains it (see core.solving.points): ``{"shape": id, "face": F}`` (a box face, F as core.scene.meshes.BOX_QUADS
    names them), ``{"shape": id}`` (a trapezium's plane) or ``{"point": id, "direction": "x" | "y" | "z"}``
    (on the line through another point along a world axis); None: free (triangulated).
    """

    position: np.ndarray | None = None
    on: dict | None = None

    kind = "point"
    corner_labels = (POINT_LABEL,)


@dataclass
class Face:
    """A polygon through points and box corners (format: kind "face"), in order; ``planar``: one plane.

    ``points`` are point ids or ``"box:ijk"`` corner references (:func:`corner_reference`). A face has no
    marks of its own (``marks`` stays empty, so code that walks every shape's marks passes over it).
    """

    id: str
    points: list[str] = field(default_factory=list)
    planar: bool = False
    marks: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)

    kind = "face"

    def labels(self) -> tuple[str, ...]:
        return ()


def corner_reference(ref: str) -> tuple[str, str] | None:
    """("box", "ijk") for a face's corner reference "box:ijk", None for a point id (no colon and a label)."""
    sid, sep, label = ref.rpartition(":")
    return (sid, label) if sep and sid and label in BOX_LABELS else None


Shape = Union[Trapezium, Parallelepiped, CoHemline, Lines, Point, Face]
#: the a-priori marking noise (px per coordinate) when a project gives none: careful hand clicks
DEFAULT_MARKING_SIGMA_PX = 1.0
#: the marking_sigma_px a project may give (below: sub-pixel detectors at best; above: not marks)
MARKING_SIGMA_RANGE = (0.01, 100.0)

SHAPE_KINDS = {"trapezium": Trapezium, "parallelepiped": Parallelepiped, "cohemline": CoHemline, "lines": Lines,
               "point": Point, "face": Face}
#: The values of a lines set's `source`: "hand" (marked by a person), "detected" (found by core.detect_lines; the
#: solver may drop such a set's lines that miss their direction, see core.solving.robust).
LINE_SOURCES = ("hand", "detected")
#: The directions a lines set may name by letter: the axes of its group's world frame.
LINE_AXES = ("x", "y", "z")
#: The edges a lines set may follow, by the kind of the shape it names.
LINE_EDGES = {"parallelepiped": ("a", "b", "c"), "cohemline": ("a", "b", "c"), "trapezium": ("X1X2", "X1X3")}
#: Kinds whose files give marks, corners and residuals as an object by label; the others' files list
#: them in label order (a trapezium's X1..X4).
LABELLED_IN_FILES = ("parallelepiped",)


def points_to_file(kind: str, points: dict) -> list | dict:
    """A shape's labelled points (marks, corners or residuals) in its file form, in label order.

    A point's file form is its one row ([u, v], [du, dv] or [X, Y, Z]), not a list of one.
    """
    if kind == "point":
        return [float(v) for v in points[POINT_LABEL]]
    rows = {lab: [float(v) for v in points[lab]] for lab in SHAPE_KINDS[kind].labels() if lab in points}
    return rows if kind in LABELLED_IN_FILES else list(rows.values())


def points_from_file(kind: str, value) -> dict[str, np.ndarray]:
    """The inverse of :func:`points_to_file` (of a value already checked)."""
    if kind == "point":
        return {POINT_LABEL: np.array(value, dtype=float)}
    labels = SHAPE_KINDS[kind].labels()
    if kind in LABELLED_IN_FILES:
        return {lab: np.array(value[lab], dtype=float) for lab in labels if lab in value}
    return labelled(labels, value)


@dataclass
class Project:
    photos: list[Photo]
    cameras: list[CameraBody]  # every body, implicit ones included
    shapes: list[Shape]
    units: str = "m"
    marking_sigma_px: float | None = None  # a-priori marking noise (px per coordinate); None: the default
    version: int = VERSION
    warnings: list[str] = field(default_factory=list)  # unknown fields that were ignored
    base_dir: str | None = None  # folder the image paths are relative to
    extra: dict = field(default_factory=dict)

    def photo(self, photo_id: str) -> Photo:
        for p in self.photos:
            if p.id == photo_id:
                return p
        raise KeyError(photo_id)

    def camera(self, camera_id: str) -> CameraBody:
        for c in self.cameras:
            if c.id == camera_id:
                return c
        raise KeyError(camera_id)

    def shape(self, shape_id: str) -> Shape:
        for s in self.shapes:
            if s.id == shape_id:
                return s
        raise KeyError(shape_id)

    def image_path(self, photo: Photo) -> str | None:
        """The photo's image file, resolved against the project's folder."""
        if not photo.image:
            return None
        if os.path.isabs(photo.image) or self.base_dir is None:
            return photo.image
        return os.path.normpath(os.path.join(self.base_dir, photo.image))
