"""The project file: photos, camera bodies and marked shapes (format version 1).

`load_project` / `parse_project` read and validate a project, `project_to_dict`
/ `save_project` write it back. The contract is
``shared/design/project-format.md``; this module is its only reader, so every
message about a malformed file comes from here and names the offending field.

Conventions (from the contract): image pixels, origin at the top-left corner
of the image, u right, v down, the centre of the top-left pixel at (0.5, 0.5).
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from dataclasses import dataclass, field
from typing import Any, Union

import numpy as np

from .errors import DegenerateInputError, ProjectFormatError

FORMAT = "trapeze.project"
VERSION = 1

#: Corner labels of a parallelepiped, "ijk" for X = O + i a + j b + k c.
BOX_LABELS = tuple(f"{i}{j}{k}" for i in (0, 1) for j in (0, 1) for k in (0, 1))
BOX_ANGLES = ("ab", "bc", "ca")
BOX_LENGTHS = ("a", "b", "c")
BOX_RATIOS = ("b/a", "c/a", "c/b")
#: The six faces of a box, each as its four corner labels in cyclic order.
BOX_FACES = {
    "ab (k=0)": ("000", "100", "110", "010"),
    "ab (k=1)": ("001", "101", "111", "011"),
    "ac (j=0)": ("000", "100", "101", "001"),
    "ac (j=1)": ("010", "110", "111", "011"),
    "bc (i=0)": ("000", "010", "011", "001"),
    "bc (i=1)": ("100", "110", "111", "101"),
}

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


@dataclass
class CameraBody:
    """One intrinsic matrix K shared by the photos that name it, and its priors.

    A value means known, ``None`` means unknown (to be solved).
    """

    id: str
    skew: float | None = 0.0
    aspect: float | None = 1.0  # fv / fu
    principal_point: Union[str, tuple[float, float], None] = None  # "center" | (u0, v0) | None
    focal_px: float | None = None  # fu
    implicit: bool = False  # made for a photo that names no camera; not written back
    extra: dict = field(default_factory=dict)


@dataclass
class Photo:
    id: str
    size: tuple[int, int]  # (width, height) in pixels
    camera: str  # id of a CameraBody (an implicit one when the file names none)
    image: str | None = None
    extra: dict = field(default_factory=dict)

    @property
    def width(self) -> int:
        return self.size[0]

    @property
    def height(self) -> int:
        return self.size[1]


@dataclass
class Trapezium:
    """X1X2 parallel to X3X4, same direction, X4 - X3 = r (X2 - X1)."""

    id: str
    r: float | None = None
    angle_deg: float | None = None  # angle between X1->X3 and X1->X2
    t: float | None = None  # |X1X3| / |X1X2|
    isosceles: bool = False  # |X1X3| = |X2X4|
    length: float | None = None  # |X1X2|
    marks: dict[str, np.ndarray] = field(default_factory=dict)  # photo -> (4, 2)
    extra: dict = field(default_factory=dict)
    known_extra: dict = field(default_factory=dict)

    kind = "trapezium"

    def labels(self) -> tuple[str, ...]:
        return ("X1", "X2", "X3", "X4")

    def marked_points(self, photo_id: str) -> tuple[list[str], np.ndarray]:
        return list(self.labels()), self.marks[photo_id]


@dataclass
class Parallelepiped:
    """A box with corners X_ijk = O + i a + j b + k c."""

    id: str
    angles_deg: dict[str, float] = field(default_factory=dict)  # "ab", "bc", "ca"
    lengths: dict[str, float] = field(default_factory=dict)  # "a", "b", "c"
    ratios: dict[str, float] = field(default_factory=dict)  # "b/a", "c/a", "c/b"
    marks: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)  # photo -> label -> (2,)
    extra: dict = field(default_factory=dict)
    known_extra: dict = field(default_factory=dict)

    kind = "parallelepiped"

    def labels(self) -> tuple[str, ...]:
        return BOX_LABELS

    def marked_points(self, photo_id: str) -> tuple[list[str], np.ndarray]:
        marks = self.marks[photo_id]
        labels = [lab for lab in BOX_LABELS if lab in marks]
        return labels, np.array([marks[lab] for lab in labels], dtype=float).reshape(-1, 2)


@dataclass
class CoHemline:
    """Two trapezia sharing the side X1X2, not in one plane (paper §1.3).

    X1X2 || X3X4 || X5X6, all pointing the same way, X4 - X3 = r1 (X2 - X1),
    X6 - X5 = r2 (X2 - X1); X1 X2 X3 X4 is one trapezium, X1 X2 X5 X6 the
    other. With r1 = r2 = 1 it is two adjacent faces of a parallelepiped.
    The edges from X1 are named like a box's: a = X1X2, b = X1X3, c = X1X5,
    so the priors read as a box's (angles ab, bc, ca; lengths; ratios b/a = t1,
    c/a = t2).
    """

    id: str
    r1: float | None = None
    r2: float | None = None
    angles_deg: dict[str, float] = field(default_factory=dict)
    lengths: dict[str, float] = field(default_factory=dict)
    ratios: dict[str, float] = field(default_factory=dict)
    marks: dict[str, np.ndarray] = field(default_factory=dict)  # photo -> (6, 2), X1..X6
    extra: dict = field(default_factory=dict)
    known_extra: dict = field(default_factory=dict)

    kind = "cohemline"

    def labels(self) -> tuple[str, ...]:
        return ("X1", "X2", "X3", "X4", "X5", "X6")

    def marked_points(self, photo_id: str) -> tuple[list[str], np.ndarray]:
        return list(self.labels()), self.marks[photo_id]


Shape = Union[Trapezium, Parallelepiped, CoHemline]
#: the a-priori marking noise (px per coordinate) when a project gives none: careful hand clicks
DEFAULT_MARKING_SIGMA_PX = 1.0
#: the marking_sigma_px a project may give (below: sub-pixel detectors at best; above: not marks)
MARKING_SIGMA_RANGE = (0.01, 100.0)

SHAPE_KINDS = {"trapezium": Trapezium, "parallelepiped": Parallelepiped, "cohemline": CoHemline}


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


# --------------------------------------------------------------------------- reading


def load_project(path: str) -> Project:
    """Read and validate a project file; raises :class:`ProjectFormatError`."""
    try:
        with open(path, encoding="utf-8") as f:
            text = f.read()
    except FileNotFoundError:
        raise ProjectFormatError(f"{path}: no such file: check the path") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ProjectFormatError(f"{path}: cannot be read ({e}): check the file") from None
    return parse_project_text(text, source=path, base_dir=os.path.dirname(os.path.abspath(path)))


def parse_project_text(text: str, source: str = "project", base_dir: str | None = None) -> Project:
    try:
        data = json.loads(text, object_pairs_hook=_no_duplicate_keys)
    except _DuplicateKey as e:
        raise ProjectFormatError(
            f"{source}: the key {e.args[0]!r} appears twice in one object: keep only one of them"
        ) from None
    except json.JSONDecodeError as e:
        raise ProjectFormatError(
            f"{source}: not valid JSON (line {e.lineno}, column {e.colno}: {e.msg}): "
            "fix the syntax or re-export the project"
        ) from None
    return parse_project(data, source=source, base_dir=base_dir)


class _DuplicateKey(ValueError):
    pass


def _no_duplicate_keys(pairs):
    out = {}
    for k, v in pairs:
        if k in out:
            raise _DuplicateKey(k)
        out[k] = v
    return out


class _Reader:
    """Walks the JSON tree, naming each field by its path for messages."""

    def __init__(self, source: str):
        self.source = source
        self.warnings: list[str] = []

    def fail(self, where: str, what: str, fix: str) -> None:
        raise ProjectFormatError(f"{self.source}: {where}: {what}: {fix}", field=where)

    def unknown(self, where: str, obj: dict, known: set[str]) -> dict:
        extra = {k: v for k, v in obj.items() if k not in known}
        for k in extra:
            self.warnings.append(f"{where}.{k}: unknown field ignored")
        return extra

    def obj(self, where: str, value: Any) -> dict:
        if not isinstance(value, dict):
            self.fail(where, f"expected an object, got {_kind(value)}", "see the project format")
        return value

    def string(self, where: str, value: Any) -> str:
        if not isinstance(value, str) or not value:
            self.fail(where, f"expected a non-empty string, got {_kind(value)}", "give it a name")
        return value

    def number(self, where: str, value: Any, *, positive: bool = False, nullable: bool = True):
        if value is None:
            if nullable:
                return None
            self.fail(where, "is required", "give a number")
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(where, f"expected a number, got {_kind(value)}", "give a number or null")
        value = float(value)
        if not math.isfinite(value):
            self.fail(where, f"is {value}", "give a finite number")
        if positive and value <= 0:
            self.fail(where, f"is {value:g}", "it must be positive")
        return value

    def point(self, where: str, value: Any, size: tuple[int, int]) -> np.ndarray:
        if (
            not isinstance(value, (list, tuple))
            or len(value) != 2
            or any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in value)
        ):
            self.fail(where, f"expected a point [u, v], got {_short(value)}", "give two numbers in pixels")
        u, v = float(value[0]), float(value[1])
        if not (math.isfinite(u) and math.isfinite(v)):
            self.fail(where, f"is [{u}, {v}]", "mark the point again: its coordinates are not numbers")
        w, h = size
        if not (0.0 <= u <= w and 0.0 <= v <= h):
            self.fail(
                where,
                f"[{u:g}, {v:g}] is outside the {w}x{h} image",
                "mark it inside the photo (pixels from the top-left corner) or check the photo's size",
            )
        return np.array([u, v])


def _kind(value: Any) -> str:
    if value is None:
        return "null"
    return {dict: "an object", list: "a list", str: "a string", bool: "a boolean"}.get(
        type(value), f"{type(value).__name__} {_short(value)}"
    )


def _short(value: Any) -> str:
    s = json.dumps(value) if not isinstance(value, float) else repr(value)
    return s if len(s) <= 40 else s[:37] + "..."


def parse_project(data: Any, source: str = "project", base_dir: str | None = None) -> Project:
    """Validate a decoded project (a dict) and build a :class:`Project`."""
    rd = _Reader(source)
    top = rd.obj("project", data)
    fmt = top.get("format")
    if fmt != FORMAT:
        rd.fail("format", f"is {_short(fmt)}, expected {FORMAT!r}", "is this a Trapeze project file?")
    version = top.get("version")
    if isinstance(version, bool) or not isinstance(version, int):
        rd.fail("version", f"expected an integer, got {_kind(version)}", f"set it to {VERSION}")
    if version > VERSION:
        rd.fail("version", f"is {version}, newer than this Trapeze reads ({VERSION})", "update Trapeze")
    if version < 1:
        rd.fail("version", f"is {version}", f"set it to {VERSION}")
    units = top.get("units", "m")
    units = rd.string("units", units)
    # How precisely the marks were placed (px, per coordinate): the prior the
    # standard deviations pool with the residuals (core.solver.marking_sigma).
    marking_sigma = rd.number("marking_sigma_px", top.get("marking_sigma_px"), positive=True)
    if marking_sigma is not None and not MARKING_SIGMA_RANGE[0] <= marking_sigma <= MARKING_SIGMA_RANGE[1]:
        rd.fail("marking_sigma_px", f"is {marking_sigma:g}",
                f"give the marking noise in pixels, {MARKING_SIGMA_RANGE[0]:g} to {MARKING_SIGMA_RANGE[1]:g} "
                f"(about {DEFAULT_MARKING_SIGMA_PX:g} for hand clicks), or leave it out")
    extra = rd.unknown("project", top, {"format", "version", "units", "marking_sigma_px", "photos", "cameras", "shapes"})

    cameras = _read_cameras(rd, top.get("cameras", []))
    photos = _read_photos(rd, top.get("photos"), cameras)
    shapes = _read_shapes(rd, top.get("shapes", []), {p.id: p for p in photos})
    return Project(
        photos=photos,
        cameras=cameras,
        shapes=shapes,
        units=units,
        marking_sigma_px=marking_sigma,
        version=version,
        warnings=rd.warnings,
        base_dir=base_dir,
        extra=extra,
    )


def _items(rd: _Reader, value: Any, plural: str, what: str):
    """(where, item, id) for each object of a list field, refusing duplicate ids."""
    seen: set[str] = set()
    for n, item in enumerate(value):
        item = rd.obj(f"{plural}[{n}]", item)
        iid = rd.string(f"{plural}[{n}].id", item.get("id"))
        where = f"{plural}[{iid!r}]"
        if iid in seen:
            rd.fail(f"{where}.id", f"{iid!r} is used by two {plural}", f"give each {what} its own id")
        seen.add(iid)
        yield where, item, iid


def _read_cameras(rd: _Reader, value: Any) -> list[CameraBody]:
    if not isinstance(value, list):
        rd.fail("cameras", f"expected a list, got {_kind(value)}", "give a list of camera bodies (or leave it out)")
    bodies: list[CameraBody] = []
    for where, item, cid in _items(rd, value, "cameras", "camera body"):
        if cid.startswith("@"):
            rd.fail(f"{where}.id", "ids starting with '@' are reserved", "rename the camera body")
        body = CameraBody(id=cid)
        if "skew" in item:
            body.skew = rd.number(f"{where}.skew", item["skew"])
        if "aspect" in item:
            body.aspect = rd.number(f"{where}.aspect", item["aspect"], positive=True)
        if "focal_px" in item:
            body.focal_px = rd.number(f"{where}.focal_px", item["focal_px"], positive=True)
        if "principal_point" in item:
            pp = item["principal_point"]
            if pp is None or pp == "center":
                body.principal_point = pp
            elif (
                isinstance(pp, list)
                and len(pp) == 2
                and all(not isinstance(x, bool) and isinstance(x, (int, float)) and math.isfinite(x) for x in pp)
            ):
                body.principal_point = (float(pp[0]), float(pp[1]))
            else:
                rd.fail(
                    f"{where}.principal_point",
                    f"is {_short(pp)}",
                    'use "center", [u0, v0] in pixels, or null (unknown)',
                )
        body.extra = rd.unknown(where, item, {"id", "skew", "aspect", "principal_point", "focal_px"})
        bodies.append(body)
    return bodies


def _read_photos(rd: _Reader, value: Any, cameras: list[CameraBody]) -> list[Photo]:
    if not isinstance(value, list) or not value:
        rd.fail("photos", f"expected a non-empty list, got {_kind(value)}", "add at least one photo")
    bodies = {c.id: c for c in cameras}
    photos: list[Photo] = []
    for where, item, pid in _items(rd, value, "photos", "photo"):
        size = item.get("size")
        if (
            not isinstance(size, list)
            or len(size) != 2
            or any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in size)
            or any(not math.isfinite(x) or x <= 0 or x != int(x) for x in size)
        ):
            rd.fail(f"{where}.size", f"is {_short(size)}", "give [width, height] in whole pixels")
        image = item.get("image")
        if image is not None and not isinstance(image, str):
            rd.fail(f"{where}.image", f"expected a path, got {_kind(image)}", "give the image path or leave it out")
        cam = item.get("camera")
        if cam is None:
            # A camera of its own with every default; its id cannot clash with a
            # user's because user ids never start with "@photo:".
            body = CameraBody(id=f"@photo:{pid}", implicit=True)
            cameras.append(body)
            bodies[body.id] = body
            cam = body.id
        elif not isinstance(cam, str) or cam not in bodies:
            rd.fail(
                f"{where}.camera",
                f"names camera {_short(cam)}, which `cameras` does not define",
                "add that camera body to `cameras` or remove the field",
            )
        photo = Photo(id=pid, size=(int(size[0]), int(size[1])), camera=cam, image=image)
        photo.extra = rd.unknown(where, item, {"id", "size", "image", "camera"})
        photos.append(photo)
    # Photos sharing a body share K in pixels, so they must be the same size.
    first_size: dict[str, Photo] = {}
    for p in photos:
        other = first_size.setdefault(p.camera, p)
        if other.size != p.size:
            rd.fail(
                f"photos[{p.id!r}].camera",
                f"shares camera {p.camera!r} with photo {other.id!r} but is {p.width}x{p.height}, not "
                f"{other.width}x{other.height}",
                "photos of one camera body must have the same size: give this photo its own camera",
            )
    return photos


def _read_shapes(rd: _Reader, value: Any, photos: dict[str, Photo]) -> list[Shape]:
    if not isinstance(value, list):
        rd.fail("shapes", f"expected a list, got {_kind(value)}", "give a list of shapes")
    shapes: list[Shape] = []
    for where, item, sid in _items(rd, value, "shapes", "shape"):
        kind = item.get("kind")
        if kind not in SHAPE_KINDS:
            rd.fail(f"{where}.kind", f"unknown kind {_short(kind)}", "use 'trapezium', 'parallelepiped' or 'cohemline'")
        known = rd.obj(f"{where}.known", item.get("known", {}))
        marks = rd.obj(f"{where}.marks", item.get("marks", {}))
        for pid in marks:
            if pid not in photos:
                rd.fail(
                    f"{where}.marks[{pid!r}]",
                    f"names photo {pid!r}, which `photos` does not define",
                    "add the photo or remove these marks",
                )
        if kind == "trapezium":
            shape: Shape = _read_trapezium(rd, where, sid, known, marks, photos)
        elif kind == "cohemline":
            shape = _read_cohemline(rd, where, sid, known, marks, photos)
        else:
            shape = _read_box(rd, where, sid, known, marks, photos)
        shape.extra = rd.unknown(where, item, {"id", "kind", "known", "marks"})
        from .shapes import make_model  # late: shapes builds on this module

        make_model(shape)  # refuses priors that contradict each other
        shapes.append(shape)
    return shapes


def _read_trapezium(rd, where, sid, known, marks, photos) -> Trapezium:
    tz = Trapezium(id=sid)
    tz.r = rd.number(f"{where}.known.r", known.get("r"), positive=True)
    tz.angle_deg = rd.number(f"{where}.known.angle_deg", known.get("angle_deg"))
    if tz.angle_deg is not None and not 0.0 < tz.angle_deg < 180.0:
        rd.fail(f"{where}.known.angle_deg", f"is {tz.angle_deg:g}", "an angle between the sides is between 0 and 180")
    tz.t = rd.number(f"{where}.known.t", known.get("t"), positive=True)
    iso = known.get("isosceles", False)
    if iso is None:
        iso = False
    if not isinstance(iso, bool):
        rd.fail(f"{where}.known.isosceles", f"is {_short(iso)}", "use true or false")
    tz.isosceles = iso
    tz.length = rd.number(f"{where}.known.length", known.get("length"), positive=True)
    tz.known_extra = rd.unknown(f"{where}.known", known, {"r", "angle_deg", "t", "isosceles", "length"})
    if tz.r is None:
        rd.fail(
            f"{where}.known.r",
            "is missing: the ratio |X3X4| / |X1X2| of the parallel sides is needed",
            "give it (1 for a rectangle, parallelogram, rhombus or square)",
        )
    if tz.isosceles and tz.angle_deg is not None and tz.t is not None:
        # Over-specified shapes are fine as long as they agree.
        x = tz.t * math.cos(math.radians(tz.angle_deg))
        if abs(x - (1.0 - tz.r) / 2.0) > 1e-6 * max(1.0, tz.t) and abs(tz.r - 1.0) > 1e-12:
            rd.fail(f"{where}.known", "isosceles, t and angle_deg contradict each other", "drop one of them")
    for pid, pts in marks.items():
        w = f"{where}.marks[{pid!r}]"
        if not isinstance(pts, list) or len(pts) != 4:
            rd.fail(w, f"expected 4 points X1, X2, X3, X4, got {_short(pts)}", "mark all four corners")
        arr = np.array([rd.point(f"{w}[{i}]", p, photos[pid].size) for i, p in enumerate(pts)])
        _check_separated(w, arr, ["X1", "X2", "X3", "X4"])
        # Any three of the four corners on one line leave [-m1, m2, m3] singular.
        for tri in ((0, 1, 2), (0, 1, 3), (0, 2, 3), (1, 2, 3)):
            _check_not_collinear(w, arr, [f"X{i + 1}" for i in tri], tri)
        if not _convex(arr[[0, 1, 3, 2]]):
            raise DegenerateInputError(
                f"{w}: X1 X2 X4 X3 is not a convex quadrilateral, so these are not the corners of a trapezium "
                "in the file's order: X1->X2 and X3->X4 are the parallel sides pointing the same way (the four "
                "points go X1, X2, X4, X3 around the shape)",
                field=w,
            )
        tz.marks[pid] = arr
    return tz


def _read_edge_priors(rd, where, shape, known) -> None:
    """angles_deg, lengths, ratios of a box (or of a co-hemline pair, named alike)."""
    box = shape
    for key, names, positive in (
        ("angles_deg", BOX_ANGLES, True),
        ("lengths", BOX_LENGTHS, True),
        ("ratios", BOX_RATIOS, True),
    ):
        sub = rd.obj(f"{where}.known.{key}", known.get(key, {}) or {})
        out = {}
        for name, v in sub.items():
            if name not in names:
                rd.fail(f"{where}.known.{key}.{name}", "is not a known name", f"use one of {', '.join(names)}")
            val = rd.number(f"{where}.known.{key}.{name}", v, positive=positive)
            if val is not None:
                out[name] = val
        setattr(box, key, out)
    for name, ang in box.angles_deg.items():
        if not 0.0 < ang < 180.0:
            rd.fail(f"{where}.known.angles_deg.{name}", f"is {ang:g}", "an angle between edges is between 0 and 180")
    if len(box.angles_deg) == 3:
        g = [math.radians(box.angles_deg[k]) for k in BOX_ANGLES]
        c = [math.cos(x) for x in g]
        gram = 1 - c[0] ** 2 - c[1] ** 2 - c[2] ** 2 + 2 * c[0] * c[1] * c[2]
        if gram <= 0:
            rd.fail(f"{where}.known.angles_deg", "no box has these three angles", "check the values")
    _check_box_lengths(rd, where, box)


def _read_cohemline(rd, where, sid, known, marks, photos) -> CoHemline:
    ch = CoHemline(id=sid)
    _read_edge_priors(rd, where, ch, known)
    for name in ("r1", "r2"):
        setattr(ch, name, rd.number(f"{where}.known.{name}", known.get(name), positive=True))
        if getattr(ch, name) is None:
            rd.fail(
                f"{where}.known.{name}",
                f"is missing: the ratio |X{'34' if name == 'r1' else '56'}| / |X1X2| of the parallel sides is needed",
                "give it (1 for two faces of a box)",
            )
    ch.known_extra = rd.unknown(f"{where}.known", known, {"angles_deg", "lengths", "ratios", "r1", "r2"})
    labels = list(ch.labels())
    for pid, pts in marks.items():
        w = f"{where}.marks[{pid!r}]"
        if not isinstance(pts, list) or len(pts) != 6:
            rd.fail(w, f"expected 6 points X1 ... X6, got {_short(pts)}", "mark all six corners")
        arr = np.array([rd.point(f"{w}[{i}]", p, photos[pid].size) for i, p in enumerate(pts)])
        _check_separated(w, arr, labels)
        for quad, name in (([0, 1, 3, 2], "X1 X2 X4 X3"), ([0, 1, 5, 4], "X1 X2 X6 X5")):
            for tri in ((quad[0], quad[1], quad[2]), (quad[0], quad[1], quad[3]), (quad[0], quad[2], quad[3]), (quad[1], quad[2], quad[3])):
                _check_not_collinear(w, arr, [labels[i] for i in tri], tri)
            if not _convex(arr[quad]):
                raise DegenerateInputError(
                    f"{w}: {name} is not a convex quadrilateral: X1->X2, X3->X4 and X5->X6 are the parallel sides, "
                    "pointing the same way",
                    field=w,
                )
        ch.marks[pid] = arr
    return ch


def _read_box(rd, where, sid, known, marks, photos) -> Parallelepiped:
    box = Parallelepiped(id=sid)
    _read_edge_priors(rd, where, box, known)
    box.known_extra = rd.unknown(f"{where}.known", known, {"angles_deg", "lengths", "ratios"})
    for pid, pts in marks.items():
        w = f"{where}.marks[{pid!r}]"
        pts = rd.obj(w, pts)
        corners: dict[str, np.ndarray] = {}
        for lab, p in pts.items():
            if lab not in BOX_LABELS:
                rd.fail(f"{w}.{lab}", "is not a corner label", 'use "000" ... "111" (i, j, k of O + i a + j b + k c)')
            corners[lab] = rd.point(f"{w}.{lab}", p, photos[pid].size)
        labels = [lab for lab in BOX_LABELS if lab in corners]
        full_face = any(all(lab in corners for lab in face) for face in BOX_FACES.values())
        if len(labels) < 6 and not full_face:
            rd.fail(
                w,
                f"{len(labels)} corners marked ({' '.join(labels) or 'none'})",
                "mark at least six corners covering two adjacent faces (e.g. 000 100 010 110 001 101), "
                "or the four corners of one face",
            )
        arr = np.array([corners[lab] for lab in labels])
        _check_separated(w, arr, labels)
        for face_name, face in BOX_FACES.items():
            present = [lab for lab in face if lab in corners]
            if len(present) >= 3:
                idx = [labels.index(lab) for lab in present]
                for tri in _triples(idx):
                    _check_not_collinear(
                        w,
                        arr,
                        [labels[i] for i in tri],
                        tri,
                        why=f"face {face_name} is seen edge-on",
                        fix="use a photo that shows the face at an angle, or leave one of its corners unmarked",
                    )
            if len(present) == 4 and not _convex(np.array([corners[lab] for lab in face])):
                raise DegenerateInputError(
                    f"{w}: face {face_name} ({' '.join(face)} around it) crosses itself in the photo: two corner "
                    "labels are swapped; check which corner is which",
                    field=w,
                )
        box.marks[pid] = corners
    if box.marks and not any(len(c) >= 6 for c in box.marks.values()):
        rd.fail(
            f"{where}.marks",
            "no photo shows six corners of this box",
            "mark six or more corners (two adjacent faces) in at least one photo",
        )
    return box


def _check_box_lengths(rd: _Reader, where: str, box: Parallelepiped) -> None:
    """Known lengths and ratios must agree where they overlap."""
    lens = dict(box.lengths)
    for name, val in box.ratios.items():
        num, den = name.split("/")
        if num in lens and den in lens and abs(lens[num] / lens[den] - val) > 1e-6 * val:
            rd.fail(f"{where}.known.ratios.{name}", f"contradicts the known lengths {num} and {den}", "drop one of them")


def _convex(quad: np.ndarray) -> bool:
    """Whether four points in cyclic order make a convex, non-self-intersecting quadrilateral."""
    d = np.roll(quad, -1, axis=0) - quad
    cross = d[:, 0] * np.roll(d, -1, axis=0)[:, 1] - d[:, 1] * np.roll(d, -1, axis=0)[:, 0]
    return bool(np.all(cross > 0) or np.all(cross < 0))


def _triples(idx):
    n = len(idx)
    return [(idx[a], idx[b], idx[c]) for a in range(n) for b in range(a + 1, n) for c in range(b + 1, n)]


def _check_separated(where: str, arr: np.ndarray, labels: list[str]) -> None:
    for a in range(len(arr)):
        for b in range(a + 1, len(arr)):
            if np.hypot(*(arr[a] - arr[b])) < MIN_SEPARATION_PX:
                raise DegenerateInputError(
                    f"{where}: corners {labels[a]} and {labels[b]} are at the same point: mark each corner "
                    "where it is in the photo",
                    field=where,
                )


def _check_not_collinear(where, arr, names, tri, why=None, fix=None) -> None:
    p, q, s = (arr[i] for i in tri)
    d = [np.hypot(*(q - p)), np.hypot(*(s - q)), np.hypot(*(p - s))]
    area2 = abs((q[0] - p[0]) * (s[1] - p[1]) - (q[1] - p[1]) * (s[0] - p[0]))
    height = area2 / max(d)  # the smallest height of the triangle
    if height < MIN_SEPARATION_PX:
        why = why or f"corners {' '.join(names)} lie on one line"
        fix = fix or "no three corners of a trapezium may be collinear: check the marks"
        raise DegenerateInputError(f"{where}: {why} ({' '.join(names)}): {fix}", field=where)


# --------------------------------------------------------------------------- writing


def project_to_dict(project: Project) -> dict:
    """The project as the JSON object of the file format (implicit bodies omitted)."""
    cameras = []
    for c in project.cameras:
        if c.implicit:
            continue
        d: dict[str, Any] = {"id": c.id, "skew": c.skew, "aspect": c.aspect}
        pp = c.principal_point
        d["principal_point"] = [pp[0], pp[1]] if isinstance(pp, tuple) else pp
        d["focal_px"] = c.focal_px
        d.update(c.extra)
        cameras.append(d)
    implicit = {c.id for c in project.cameras if c.implicit}
    photos = []
    for p in project.photos:
        d = {"id": p.id}
        if p.image is not None:
            d["image"] = p.image
        d["size"] = [p.width, p.height]
        if p.camera not in implicit:
            d["camera"] = p.camera
        d.update(p.extra)
        photos.append(d)
    shapes = []
    for s in project.shapes:
        if isinstance(s, Trapezium):
            known: dict[str, Any] = {"r": s.r, "angle_deg": s.angle_deg, "t": s.t, "isosceles": s.isosceles}
            if s.length is not None:
                known["length"] = s.length
            marks: dict[str, Any] = {pid: [[float(u), float(v)] for u, v in pts] for pid, pts in s.marks.items()}
        elif isinstance(s, CoHemline):
            known = {"r1": s.r1, "r2": s.r2, "angles_deg": dict(s.angles_deg), "lengths": dict(s.lengths), "ratios": dict(s.ratios)}
            marks = {pid: [[float(u), float(v)] for u, v in pts] for pid, pts in s.marks.items()}
        else:
            known = {"angles_deg": dict(s.angles_deg), "lengths": dict(s.lengths), "ratios": dict(s.ratios)}
            marks = {
                pid: {lab: [float(c[lab][0]), float(c[lab][1])] for lab in BOX_LABELS if lab in c}
                for pid, c in s.marks.items()
            }
        known.update(s.known_extra)
        d = {"id": s.id, "kind": s.kind, "known": known, "marks": marks}
        d.update(s.extra)
        shapes.append(d)
    out: dict[str, Any] = {"format": FORMAT, "version": VERSION, "units": project.units}
    if project.marking_sigma_px is not None:
        out["marking_sigma_px"] = project.marking_sigma_px
    out.update({"photos": photos, "cameras": cameras, "shapes": shapes})
    out.update(project.extra)
    return out


def write_json_atomic(path: str, data: Any) -> None:
    """Write JSON next to `path` and move it into place: never a half-written file."""
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix=".trapeze-", suffix=".json.tmp", dir=folder)
    try:
        # mkstemp makes the file private (0600); give it the mode a plain open would.
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            json.dump(data, f, indent=1, allow_nan=False)
            f.write("\n")
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def save_project(project: Project, path: str) -> None:
    write_json_atomic(path, project_to_dict(project))
