"""The project file's reader: :func:`load_project` / :func:`parse_project`.

The contract is the project format page; this module is its only reader, so
every message about a malformed file comes from here and names the offending
field. It builds the dataclasses of :mod:`.project_model`.
"""

from __future__ import annotations

import difflib
import math
import os
from typing import Any

import numpy as np

from ..base.conventions import BOX_LABELS, MARK_COV_FIELD, TRAPEZIUM_LABELS, implicit_body_id
from ..base.conventions import PROJECT_FORMAT as FORMAT
from ..base.conventions import PROJECT_VERSION as VERSION
from ..camera.distortion import max_distorted_radius
from ..base.errors import DegenerateInputError, ProjectFormatError, carry_warnings, printable
from .image_border import SIZE_OR_CONVENTION, border_verdict
from .jsonio import BadNumber, check_json_tree, decode_json, json_kind, read_text_file, short_repr
from ..model.project_model import (
    BOX_ANGLES,
    BOX_QUADS,
    BOX_FACES,
    BOX_LENGTHS,
    BOX_RATIOS,
    DEFAULT_MARKING_SIGMA_PX,
    LINE_AXES,
    LINE_SOURCES,
    LINE_EDGES,
    MARKING_SIGMA_RANGE,
    MIN_SEPARATION_PX,
    DISTORTION_MODELS,
    SHAPE_KINDS,
    CameraBody,
    CoHemline,
    Frame,
    FrameReference,
    Lines,
    Parallelepiped,
    Photo,
    POINT_DIRECTIONS,
    POINT_LABEL,
    Face,
    Point,
    corner_reference,
    Project,
    RadialDistortion,
    Shape,
    Trapezium,
    labelled,
)
from ..model.shapes import make_model


def load_project(path: str) -> Project:
    """Read and validate a project file; raises :class:`ProjectFormatError`."""
    text = read_text_file(path, "project")
    return parse_project_text(text, source=path, base_dir=os.path.dirname(os.path.abspath(path)))


def parse_project_text(text: str, source: str = "project", base_dir: str | None = None) -> Project:
    return parse_project(decode_json(text, source), source=source, base_dir=base_dir)


class _Reader:
    """Walks the JSON tree, naming each field by its path for messages."""

    def __init__(self, source: str):
        self.source = source
        self.warnings: list[str] = []

    def fail(self, where: str, what: str, fix: str) -> None:
        raise ProjectFormatError(f"{self.source}: {where}: {what}: {fix}", field=where)

    def unknown(self, where: str, obj: dict, known: set[str], names: set[str] | None = None) -> dict:
        """The fields of `obj` not in `known`: refused when the name is a misspelling of one of `names` (the
        object's field names, `known` by default), else kept (written back as they came) with a warning.
        Called before the known fields are read, so that a misspelt one is named before anything its absence
        leads to."""
        names = known if names is None else names
        extra = {k: v for k, v in obj.items() if k not in known}
        for k, v in extra.items():
            meant = misspelt(k, names)
            if meant is not None and meant != k:
                self.fail(f"{where}.{k}", f"is not a field of this object (its fields: {', '.join(sorted(names))})",
                          f"did you mean {meant!r}?")
            # Kept and written back as they came, so they must be valid JSON.
            check_json_tree(v, self.source, f"{where}.{k}")
            self.warnings.append(printable(f"{where}.{k}: unknown field ignored"))
        return extra

    def misspelling_of(self, where: str, obj: dict, name: str) -> None:
        """Refuse a field of `obj` that misspells the required `name` when `name` itself is absent (before
        "is missing" names the wrong cause)."""
        if name in obj:
            return
        for k in obj:
            if misspelt(k, {name}):
                self.fail(f"{where}.{k}" if where else k, f"is not a field of this object, and {name!r} is missing",
                          f"did you mean {name!r}?")

    def obj(self, where: str, value: Any) -> dict:
        if not isinstance(value, dict):
            self.fail(where, f"expected an object, got {json_kind(value)}", "see the project format")
        return value

    def string(self, where: str, value: Any) -> str:
        if not isinstance(value, str) or not value:
            self.fail(where, f"expected a non-empty string, got {json_kind(value)}", "give it a name")
        _check_text(self, where, value)
        return value

    def number(self, where: str, value: Any, *, positive: bool = False, nullable: bool = True):
        if value is None:
            if nullable:
                return None
            self.fail(where, "is required", "give a number")
        if isinstance(value, BadNumber):
            self.fail(where, f"is {value.describe()}", "give a finite number")
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(where, f"expected a number, got {json_kind(value)}", "give a number or null")
        value = float(value)  # ints past a double's range came as BadNumber
        if not math.isfinite(value):
            self.fail(where, f"is {value}", "give a finite number")
        if positive and value <= 0:
            self.fail(where, f"is {value:g}", "it must be positive")
        if abs(value) > MAX_PRIOR or (positive and value < 1 / MAX_PRIOR):
            self.fail(
                where,
                f"is {value:g}, beyond what a photo can determine",
                f"give a value between {1 / MAX_PRIOR:g} and {MAX_PRIOR:g} in magnitude (change the units if needed)",
            )
        return value

    def point(self, where: str, value: Any, size: tuple[int, int], *, mark: bool = True) -> np.ndarray:
        """[u, v] in pixels. A `mark` follows the border rule (core.io.image_border); a point that only lies on a
        line (a frame's handles) may be anywhere a prior may."""
        if not isinstance(value, (list, tuple)) or len(value) != 2 or any(isinstance(x, bool) for x in value):
            self.fail(where, f"expected a point [u, v], got {short_repr(value)}", "give two numbers in pixels")
        bad = [x for x in value if isinstance(x, BadNumber) or (isinstance(x, float) and not math.isfinite(x))]
        if bad:
            why = bad[0].describe() if isinstance(bad[0], BadNumber) else f"{bad[0]}, not a finite number"
            self.fail(where, f"is {short_repr(value)} ({why})", "mark the point again: its coordinates are not numbers")
        if not all(isinstance(x, (int, float)) for x in value):
            self.fail(where, f"expected a point [u, v], got {short_repr(value)}", "give two numbers in pixels")
        u, v = float(value[0]), float(value[1])
        if not mark:
            for x in (u, v):
                self.number(where, x)  # within what a photo can determine
            return np.array([u, v])
        verdict = border_verdict((u, v), size)
        if verdict.refusal:
            self.fail(where, f"[{u:g}, {v:g}] {verdict.refusal}", SIZE_OR_CONVENTION)
        if verdict.warning:
            self.warnings.append(printable(f"{where}: [{u:g}, {v:g}] {verdict.warning}; check it if it belongs on the photo"))
        return np.array([u, v])


#: How alike a field's name and a known one of its object must be to be taken for a misspelling of it
#: (difflib's ratio, 2 x matches / total length): one or two letters dropped, added, swapped or changed in a
#: name of five letters or more ("principle_point", "directon", "mark", "know", "ancher" are 0.83 to 0.94),
#: while names of a tool's own ("lens", "exif", "focal_length") stay below (0.6 at most).
MISSPELLING_CUTOFF = 0.8
#: Unit suffixes of known names: a name without one ("angle", "focal") is compared with the name's stem too.
_UNIT_SUFFIXES = ("_deg", "_px2", "_px")
#: A prefix that marks a tool's own field: never taken for a misspelling.
TOOL_PREFIX = "x_"


def misspelt(name: str, known) -> str | None:
    """The known field `name` is a misspelling of, or None (see :data:`MISSPELLING_CUTOFF`)."""
    if name.startswith(TOOL_PREFIX):
        return None
    candidates = {k.lower(): k for k in known}  # "ID" and "Size" are misspellings too
    for k in known:
        for suffix in _UNIT_SUFFIXES:
            if k.endswith(suffix) and len(k) > len(suffix):
                candidates.setdefault(k[: -len(suffix)].lower(), k)
                break
    close = difflib.get_close_matches(name.lower(), list(candidates), n=1, cutoff=MISSPELLING_CUTOFF)
    return candidates[close[0]] if close else None


#: The largest photo side, in pixels: what Blender's render resolution takes
#: (a 32-bit int), and far past any camera.
MAX_IMAGE_PX = 2**31 - 1
#: The largest magnitude of a prior (and the reciprocal of the smallest
#: positive one). Focal lengths and skews are pixels (photos end below 2^31),
#: aspects, ratios, r and t compare sizes seen in one photo, and the lengths
#: of a scene are compared with each other: no photo measures fifteen orders
#: of magnitude, so such a value is a typing mistake, and in the solver it
#: would sit at the edge of a double's range (1e15 squared is 1e30).
MAX_PRIOR = 1e15


def _check_text(rd: _Reader, where: str, value: str) -> None:
    """Refuse text that cannot be stored in a file name or a Blender name."""
    if "\0" in value:
        rd.fail(where, f"{short_repr(value)} contains a NUL character", "remove it: names and paths cannot hold one")
    try:
        value.encode("utf-8")
    except UnicodeEncodeError:
        rd.fail(
            where,
            f"{short_repr(value)} contains a lone surrogate (half of a UTF-16 pair), which is not text",
            "retype it or re-export the project",
        )


#: The fields of the project object.
PROJECT_FIELDS = {"format", "version", "units", "marking_sigma_px", "photos", "cameras", "shapes"}


def parse_project(data: Any, source: str = "project", base_dir: str | None = None) -> Project:
    """Validate a decoded project (a dict) and build a :class:`Project`.

    A refusal carries the warnings read before it (``error.warnings``).
    """
    rd = _Reader(source)
    with carry_warnings(rd.warnings):
        return _parse_project(rd, data, base_dir)


def _parse_project(rd: _Reader, data: Any, base_dir: str | None) -> Project:
    source = rd.source
    top = rd.obj("project", data)
    check_json_tree(top, source, numbers=False)  # the reader below recurses, and names bad numbers itself
    rd.misspelling_of("", top, "format")
    if "format" not in top:
        rd.fail("format", "is missing", f'add "format": "{FORMAT}" (is this a Trapeze project file?)')
    fmt = top.get("format")
    if fmt != FORMAT:
        rd.fail("format", f"is {short_repr(fmt)}, expected {FORMAT!r}", "is this a Trapeze project file?")
    rd.misspelling_of("", top, "version")
    if "version" not in top:
        rd.fail("version", "is missing", f'add "version": {VERSION}')
    version = top.get("version")
    if isinstance(version, bool) or not isinstance(version, int):
        rd.fail("version", f"expected an integer, got {json_kind(version)}", f"set it to {VERSION}")
    if version > VERSION:
        rd.fail("version", f"is {short_repr(version)}, newer than this Trapeze reads ({VERSION})", "update Trapeze")
    if version < 1:
        rd.fail("version", f"is {short_repr(version)}", f"set it to {VERSION}")
    extra = rd.unknown("project", top, PROJECT_FIELDS)
    units = top.get("units", "m")
    units = rd.string("units", units)
    # How precisely the marks were placed (px, per coordinate): the prior the
    # standard deviations pool with the residuals (core.solving.solver.marking_sigma).
    marking_sigma = rd.number("marking_sigma_px", top.get("marking_sigma_px"), positive=True)
    if marking_sigma is not None and not MARKING_SIGMA_RANGE[0] <= marking_sigma <= MARKING_SIGMA_RANGE[1]:
        rd.fail("marking_sigma_px", f"is {marking_sigma:g}",
                f"give the marking noise in pixels, {MARKING_SIGMA_RANGE[0]:g} to {MARKING_SIGMA_RANGE[1]:g} "
                f"(about {DEFAULT_MARKING_SIGMA_PX:g} for hand clicks), or leave it out")

    cameras = _read_cameras(rd, top.get("cameras", []))
    photos = _read_photos(rd, top.get("photos"), cameras)
    _check_distortion_reach(rd, cameras, photos)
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
        rd.misspelling_of(f"{plural}[{n}]", item, "id")
        iid = rd.string(f"{plural}[{n}].id", item.get("id"))
        where = f"{plural}[{iid!r}]"
        if iid in seen:
            rd.fail(f"{where}.id", f"{iid!r} is used by two {plural}", f"give each {what} its own id")
        seen.add(iid)
        yield where, item, iid


#: The fields of a camera body object.
CAMERA_FIELDS = {"id", "skew", "aspect", "principal_point", "focal_px", "distortion"}


def _read_cameras(rd: _Reader, value: Any) -> list[CameraBody]:
    if not isinstance(value, list):
        rd.fail("cameras", f"expected a list, got {json_kind(value)}", "give a list of camera bodies (or leave it out)")
    bodies: list[CameraBody] = []
    for where, item, cid in _items(rd, value, "cameras", "camera body"):
        if cid.startswith("@"):
            rd.fail(f"{where}.id", "ids starting with '@' are reserved", "rename the camera body")
        body = CameraBody(id=cid)
        body.extra = rd.unknown(where, item, CAMERA_FIELDS)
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
                    f"is {short_repr(pp)}",
                    'use "center", [u0, v0] in pixels, or null (unknown)',
                )
        if "distortion" in item:
            body.distortion = _read_distortion(rd, f"{where}.distortion", item["distortion"])
        bodies.append(body)
    return bodies


def _read_distortion(rd: _Reader, where: str, value: Any) -> RadialDistortion | None:
    """``null``: estimate it; an object: a known distortion of one of :data:`DISTORTION_MODELS`."""
    if value is None:
        return None
    if not isinstance(value, dict):
        rd.fail(where, f"expected an object or null, got {json_kind(value)}",
                'give {"model": "radial", "k1": ..., "k2": ...}, null to estimate it, or leave it out for none')
    extra = rd.unknown(where, value, {"model", "k1", "k2"})
    model = value.get("model", DISTORTION_MODELS[0])
    if model not in DISTORTION_MODELS:
        rd.fail(f"{where}.model", f"is {short_repr(model)}", f'use "radial" (OpenCV\'s k1, k2)')
    if "k1" not in value:
        rd.fail(f"{where}.k1", "is missing", "give k1 (and k2), or make the whole distortion null to estimate it")
    coefficients = {}
    for name in ("k1", "k2"):
        if value.get(name, 0.0) is None:
            rd.fail(f"{where}.{name}", "is null", "give both numbers, or make the whole distortion null to estimate it")
        coefficients[name] = rd.number(f"{where}.{name}", value.get(name, 0.0), nullable=False)
    return RadialDistortion(k1=coefficients["k1"], k2=coefficients["k2"], model=model, extra=extra)


def _check_distortion_reach(rd: _Reader, cameras: list[CameraBody], photos: list[Photo]) -> None:
    """A known distortion must not fold over inside the photos of its body; checked where the focal
    length is known too (the principal point, when not given, taken at the image centre)."""
    for body in cameras:
        d = body.distortion
        if not isinstance(d, RadialDistortion) or body.focal_px is None:
            continue
        reach = max_distorted_radius(d.k1, d.k2)
        fu = body.focal_px
        fv = fu * (body.aspect if body.aspect is not None else 1.0)
        for photo in (p for p in photos if p.camera == body.id):
            w, h = photo.size
            u0, v0 = body.principal_point if isinstance(body.principal_point, tuple) else (w / 2, h / 2)
            radius = max(math.hypot((u - u0) / fu, (v - v0) / fv) for u in (0, w) for v in (0, h))
            if radius >= reach:
                where = f"cameras[{body.id!r}].distortion"
                rd.fail(
                    where,
                    f"k1={d.k1:g}, k2={d.k2:g} folds over {reach:.3g} focal lengths from the principal point, "
                    f"inside photo {photo.id!r} (its corners are at {radius:.3g}): straight lines would bend back",
                    "check k1 and k2 (a strong barrel distortion needs a positive k2), or make it null to estimate it",
                )


def _read_photos(rd: _Reader, value: Any, cameras: list[CameraBody]) -> list[Photo]:
    if not isinstance(value, list) or not value:
        rd.fail("photos", f"expected a non-empty list, got {json_kind(value)}", "add at least one photo")
    bodies = {c.id: c for c in cameras}
    photos: list[Photo] = []
    for where, item, pid in _items(rd, value, "photos", "photo"):
        extra = rd.unknown(where, item, {"id", "size", "image", "camera", "frame"})
        size = item.get("size")
        if (
            not isinstance(size, list)
            or len(size) != 2
            or any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in size)
            or any(not math.isfinite(x) or x <= 0 or x != int(x) for x in size)
        ):
            rd.fail(f"{where}.size", f"is {short_repr(size)}", "give [width, height] in whole pixels")
        if max(size) > MAX_IMAGE_PX:
            rd.fail(
                f"{where}.size",
                f"is {short_repr(size)}, more than {MAX_IMAGE_PX} pixels on a side",
                "give the photo's real [width, height] in pixels",
            )
        image = item.get("image")
        if image is not None and not isinstance(image, str):
            rd.fail(f"{where}.image", f"expected a path, got {json_kind(image)}", "give the image path or leave it out")
        if image is not None:
            _check_text(rd, f"{where}.image", image)
        cam = item.get("camera")
        if cam is None:
            # A camera of its own with every default; its id cannot clash with a
            # user's because user ids never start with IMPLICIT_BODY_PREFIX.
            body = CameraBody(id=implicit_body_id(pid), implicit=True)
            cameras.append(body)
            bodies[body.id] = body
            cam = body.id
        elif not isinstance(cam, str) or cam not in bodies:
            rd.fail(
                f"{where}.camera",
                f"names camera {short_repr(cam)}, which `cameras` does not define",
                "add that camera body to `cameras` or remove the field",
            )
        photo = Photo(id=pid, size=(int(size[0]), int(size[1])), camera=cam, image=image, extra=extra)
        if item.get("frame") is not None:
            photo.frame = _read_frame(rd, f"{where}.frame", item["frame"], photo.size)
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


def _read_frame(rd: _Reader, where: str, value: Any, size: tuple[int, int]) -> Frame:
    """A photo's `frame`: the origin point and an optional reference distance along an axis.

    The origin and the anchor are marks (the border rule); the handles are points of the axis's line
    through the anchor, which may run off the photo (fSpy's do): anywhere a number may be.
    """
    item = rd.obj(where, value)
    extra = rd.unknown(where, item, {"origin", "reference"})
    if "origin" not in item:
        rd.fail(f"{where}.origin", "is missing", "mark the world origin: [u, v] in pixels")
    frame = Frame(origin=rd.point(f"{where}.origin", item["origin"], size), extra=extra)
    ref = item.get("reference")
    if ref is not None:
        at = f"{where}.reference"
        ref = rd.obj(at, ref)
        rd.unknown(at, ref, {"axis", "anchor", "handles", "distance"})
        axis = ref.get("axis")
        if axis not in ("x", "y", "z"):
            rd.fail(f"{at}.axis", f"is {short_repr(axis)}", 'give the axis the distance runs along: "x", "y" or "z"')
        for key in ("anchor", "handles", "distance"):
            if key not in ref:
                rd.fail(f"{at}.{key}", "is missing", "give the anchor, the two handles and their distance")
        handles = ref["handles"]
        if not isinstance(handles, list) or len(handles) != 2:
            rd.fail(f"{at}.handles", f"expected two points, got {short_repr(handles)}", "give [[u, v], [u, v]] in pixels")
        pts = np.array([rd.point(f"{at} handle {i + 1}", h, size, mark=False) for i, h in enumerate(handles)])
        if np.linalg.norm(pts[1] - pts[0]) < MIN_SEPARATION_PX:
            rd.fail(f"{at}.handles", "the two handles coincide", "place them at the two ends of the known distance")
        distance = rd.number(f"{at}.distance", ref["distance"], positive=True, nullable=False)
        frame.reference = FrameReference(axis=axis, anchor=rd.point(f"{at}.anchor", ref["anchor"], size),
                                         handles=pts, distance=distance)
    return frame


def _read_shapes(rd: _Reader, value: Any, photos: dict[str, Photo]) -> list[Shape]:
    if not isinstance(value, list):
        rd.fail("shapes", f"expected a list, got {json_kind(value)}", "give a list of shapes")
    shapes: list[Shape] = []
    for where, item, sid in _items(rd, value, "shapes", "shape"):
        rd.misspelling_of(where, item, "kind")
        kind = item.get("kind")
        if not isinstance(kind, str) or kind not in SHAPE_KINDS:
            rd.fail(f"{where}.kind", f"unknown kind {short_repr(kind)}",
                    "use 'trapezium', 'parallelepiped', 'cohemline', 'lines', 'point' or 'face'")
        extra = rd.unknown(where, item, SHAPE_FIELDS.get(kind, SHAPE_FIELDS[None]))
        if kind == "lines":
            shape: Shape = _read_lines(rd, where, sid, item, photos)
        elif kind == "point":
            shape = _read_point(rd, where, sid, item, photos)
        elif kind == "face":
            shape = _read_face(rd, where, sid, item)
        else:
            shape = _read_corners_shape(rd, where, sid, kind, item, photos)
        shape.extra = {**extra, **shape.extra}  # the unknown fields, then the snapped marks' covariances
        shapes.append(shape)
    _check_line_directions(rd, shapes)
    _check_points_and_faces(rd, shapes)
    return shapes


#: The fields of a shape object, by kind (None: the kinds with corners).
SHAPE_FIELDS = {
    None: {"id", "kind", "known", "marks", MARK_COV_FIELD},
    "lines": {"id", "kind", "direction", "source", "marks", MARK_COV_FIELD},
    "point": {"id", "kind", "known", "on", "marks", MARK_COV_FIELD},
    "face": {"id", "kind", "points", "planar"},
}


def _read_corners_shape(rd, where, sid, kind, item, photos) -> Shape:
    """A trapezium, co-hemline or box: its known priors, its corners' marks, their covariances."""
    known = rd.obj(f"{where}.known", item.get("known", {}))
    marks = _marks_by_photo(rd, where, item, photos)
    if kind == "trapezium":
        shape: Shape = _read_trapezium(rd, where, sid, known, marks, photos)
    elif kind == "cohemline":
        shape = _read_cohemline(rd, where, sid, known, marks, photos)
    else:
        shape = _read_box(rd, where, sid, known, marks, photos)
    _read_mark_cov(rd, where, item, shape)
    make_model(shape)  # refuses priors that contradict each other
    return shape


def _marks_by_photo(rd: _Reader, where: str, item: dict, photos, remove: str = "remove these marks") -> dict:
    """A shape's ``marks`` object, each key checked to be a photo of the project (every kind's marks are by photo)."""
    marks = rd.obj(f"{where}.marks", item.get("marks", {}))
    for pid in marks:
        if pid not in photos:
            rd.fail(f"{where}.marks[{pid!r}]", f"names photo {pid!r}, which `photos` does not define",
                    f"add the photo or {remove}")
    return marks


def _read_point(rd, where, sid, item, photos) -> Point:
    """A point: one mark per photo, an optional known position, an optional `on` (checked once all are read)."""
    pt = Point(id=sid)
    known = rd.obj(f"{where}.known", item.get("known", {}))
    pt.known_extra = rd.unknown(f"{where}.known", known, {"position"})
    position = known.get("position")
    if position is not None:
        if not isinstance(position, list) or len(position) != 3:
            rd.fail(f"{where}.known.position", f"expected [X, Y, Z], got {short_repr(position)}",
                    "give the point's world position as three numbers, or null when it is unknown")
        pt.position = np.array([rd.number(f"{where}.known.position[{i}]", v, nullable=False)
                                for i, v in enumerate(position)])
    on = item.get("on")
    if on is not None:
        on = rd.obj(f"{where}.on", on)
        rd.unknown(f"{where}.on", on, {"point", "direction"} if "point" in on else {"shape", "face"},
                   {"point", "direction", "shape", "face"})
        if "point" in on:
            rd.string(f"{where}.on.point", on["point"])
            if on.get("direction") not in POINT_DIRECTIONS:
                rd.fail(f"{where}.on.direction", f"is {short_repr(on.get('direction'))}",
                        'use "x", "y" or "z": the world axis along which the point lies from the other point')
            on = {"point": on["point"], "direction": on["direction"]}
        elif "shape" in on:
            rd.string(f"{where}.on.shape", on["shape"])
            if "face" in on:
                rd.string(f"{where}.on.face", on["face"])
            on = {k: on[k] for k in ("shape", "face") if k in on}
        else:
            rd.fail(f"{where}.on", "names neither a shape nor a point",
                    'give {"shape": ID, "face": F} (a box face), {"shape": ID} (a trapezium\'s plane) or '
                    '{"point": ID, "direction": "z"}')
        if pt.position is not None:
            rd.fail(f"{where}.on", "is given for a point whose position is known",
                    "remove `on` or the known position: a known point needs no constraint")
    pt.on = on
    marks = _marks_by_photo(rd, where, item, photos, "remove this mark")
    for pid, uv in marks.items():
        w = f"{where}.marks[{pid!r}]"
        pt.marks[pid] = {POINT_LABEL: rd.point(w, uv, photos[pid].size)}
    _read_mark_cov(rd, where, item, pt)
    return pt


def _read_face(rd, where, sid, item) -> Face:
    """A face: three or more point ids and box corners ("box:ijk"), in order round it; optionally planar."""
    refs = item.get("points")
    if not isinstance(refs, list) or len(refs) < 3:
        rd.fail(f"{where}.points", f"expected a list of three or more points, got {short_repr(refs)}",
                'list the face\'s points and box corners ("house:011") in order round it')
    refs = [rd.string(f"{where}.points[{i}]", r) for i, r in enumerate(refs)]
    if len(set(refs)) < len(refs):
        twice = next(r for r in refs if refs.count(r) > 1)
        rd.fail(f"{where}.points", f"names {twice!r} twice", "list each corner of the face once")
    planar = item.get("planar", False)
    if not isinstance(planar, bool):
        rd.fail(f"{where}.planar", f"expected true or false, got {short_repr(planar)}", "give true, false or leave it out")
    return Face(id=sid, points=refs, planar=planar)


def _check_points_and_faces(rd, shapes) -> None:
    """What points and faces name must exist: the shape and face a point is on, the points and corners of a face;
    a point seen in one photo needs a constraint (`on`, a known position, or a planar face)."""
    by_id = {s.id: s for s in shapes}
    in_planar = {r for s in shapes if s.kind == "face" and s.planar for r in s.points}
    for s in shapes:
        if s.kind == "point" and s.on is not None:
            w = f"shapes[{s.id!r}].on"
            if "point" in s.on:
                other = by_id.get(s.on["point"])
                if other is None or other.kind != "point" or other is s:
                    what = "no shape" if other is None else ("this point itself" if other is s else f"a {other.kind}")
                    rd.fail(f"{w}.point", f"names {s.on['point']!r}, which is {what}", "name another point of `shapes`")
                continue
            target = by_id.get(s.on["shape"])
            if target is None or target.kind not in ("parallelepiped", "trapezium"):
                what = "no shape" if target is None else f"a {target.kind}"
                rd.fail(f"{w}.shape", f"names {s.on['shape']!r}, which is {what}",
                        "name a box (with its face) or a trapezium of `shapes`")
            if target.kind == "parallelepiped" and s.on.get("face") not in BOX_QUADS:
                rd.fail(f"{w}.face", f"is {short_repr(s.on.get('face'))}, not a face of box {target.id!r}",
                        f"use one of {', '.join(BOX_QUADS)} (k0: the face ab at the origin, k1 opposite, ...)")
            if target.kind == "trapezium" and "face" in s.on:
                rd.fail(f"{w}.face", f"is given for trapezium {target.id!r}, which has one plane",
                        'remove it: {"shape": ID} puts the point on the trapezium\'s plane')
        if s.kind == "point" and len(s.marks) == 1 and s.on is None and s.position is None and s.id not in in_planar:
            pid = next(iter(s.marks))
            rd.fail(f"shapes[{s.id!r}].marks", f"the point is marked in one photo only ({pid!r}), which gives a ray, "
                    "not a position", 'mark it in a second photo, or put it on a face ("on": {"shape": ID, "face": F}), '
                    "or give its known position")
        if s.kind == "face":
            for i, ref in enumerate(s.points):
                w = f"shapes[{s.id!r}].points[{i}]"
                corner = corner_reference(ref)
                target = by_id.get(corner[0]) if corner else by_id.get(ref)
                if corner and (target is None or target.kind != "parallelepiped"):
                    what = "no shape" if target is None else f"a {target.kind}"
                    rd.fail(w, f"names corner {corner[1]} of {corner[0]!r}, which is {what}",
                            'name a corner of a box of `shapes` ("house:011") or a point')
                if not corner and (target is None or target.kind != "point"):
                    what = "no shape" if target is None else f"a {target.kind}"
                    rd.fail(w, f"names {ref!r}, which is {what}",
                            'name a point of `shapes`, or a box corner as "box:ijk"')


def _read_mark_cov(rd: _Reader, where: str, item: dict, shape: Shape) -> None:
    """The optional per-mark covariances (px^2) of snapped marks, {photo: {label: [c_uu, c_uv, c_vv]}}, into
    the shape's extra fields (where the writer and core.solving.mark_weights find them)."""
    if MARK_COV_FIELD not in item:
        return
    where = f"{where}.{MARK_COV_FIELD}"
    value = rd.obj(where, item[MARK_COV_FIELD])
    out: dict[str, dict[str, list[float]]] = {}
    for pid, per_mark in value.items():
        w = f"{where}[{pid!r}]"
        if pid not in shape.marks:
            rd.fail(w, f"names photo {pid!r}, in which the shape has no marks", "remove this entry or mark the shape there")
        labels, _ = shape.marked_points(pid)
        out[pid] = {}
        for lab, c in rd.obj(w, per_mark).items():
            if lab not in labels:
                rd.fail(f"{w}.{lab}", "is not one of the shape's marks in that photo", f"use one of {' '.join(labels)}")
            ok = isinstance(c, list) and len(c) == 3 and all(
                isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in c)
            if not ok or not (c[0] > 0 and c[2] > 0 and c[0] * c[2] > c[1] * c[1]):
                rd.fail(f"{w}.{lab}", f"is {short_repr(c)}, not a covariance [c_uu, c_uv, c_vv]",
                        "give three numbers in px^2 with c_uu > 0, c_vv > 0 and c_uu c_vv > c_uv^2, or remove the entry")
            out[pid][lab] = [float(x) for x in c]
    shape.extra[MARK_COV_FIELD] = out


def _read_lines(rd, where, sid, item, photos) -> Lines:
    """A lines set: its direction (checked against the other shapes once all are read) and its lines."""
    ls = Lines(id=sid)
    direction = item.get("direction")
    if isinstance(direction, str):
        if direction not in LINE_AXES:
            rd.fail(f"{where}.direction", f"is {short_repr(direction)}",
                    'use "x", "y" or "z" (an axis of the world frame), {"shape": ID, "edge": E}, or null')
    elif isinstance(direction, dict):
        rd.unknown(f"{where}.direction", direction, {"shape", "edge"})
        rd.string(f"{where}.direction.shape", direction.get("shape"))
        rd.string(f"{where}.direction.edge", direction.get("edge"))
        direction = {"shape": direction["shape"], "edge": direction["edge"]}
    elif direction is not None:
        rd.fail(f"{where}.direction", f"expected a string, an object or null, got {json_kind(direction)}",
                'use "x", "y" or "z", {"shape": ID, "edge": E}, or null')
    ls.direction = direction
    ls.source = _read_line_source(rd, where, item)
    marks = _marks_by_photo(rd, where, item, photos)
    for pid, lines in marks.items():
        w = f"{where}.marks[{pid!r}]"
        if not isinstance(lines, list) or not lines:
            rd.fail(w, f"expected a list of lines, got {short_repr(lines)}", "give each line as a list of two or more points")
        arrs = []
        for i, line in enumerate(lines):
            # Lines and their points are named as the sidebar and the solver name them: "line 3", "point 3.2", from 1.
            wl = f"{w} line {i + 1}"
            if not isinstance(line, list) or len(line) < 2:
                rd.fail(wl, f"expected a line of two or more points [u, v], got {short_repr(line)}",
                        "mark both ends of the segment (and any points along it)")
            labels = [f"{i + 1}.{j + 1}" for j in range(len(line))]
            arr = np.array([rd.point(f"{w} point {lab}", p, photos[pid].size) for lab, p in zip(labels, line)])
            _check_separated(w, arr, labels, "points")
            arrs.append(arr)
        ls.marks[pid] = arrs
    _read_mark_cov(rd, where, item, ls)  # a snapped point's covariance, labelled "i.j" as its marked_points
    return ls


def _read_line_source(rd, where, item) -> str | None:
    """A lines set's `source` (who placed its lines): absent (by hand, as before the field) or one of LINE_SOURCES."""
    source = item.get("source")
    if source is not None and source not in LINE_SOURCES:
        rd.fail(f"{where}.source", f"is {short_repr(source)}",
                f"use {' or '.join(repr(s) for s in LINE_SOURCES)} (who placed the lines), or leave the field out")
    return source


def _check_line_directions(rd, shapes) -> None:
    """A direction {"shape", "edge"} must name another shape of the project, and an edge that shape has."""
    by_id = {s.id: s for s in shapes}
    for s in shapes:
        if s.kind != "lines" or not isinstance(s.direction, dict):
            continue
        w = f"shapes[{s.id!r}].direction"
        target = by_id.get(s.direction["shape"])
        if target is None or target.kind == "lines":
            what = "no shape" if target is None else "another lines set"
            rd.fail(f"{w}.shape", f"names {s.direction['shape']!r}, which is {what}",
                    "name a box or trapezium of `shapes`, or give the direction as \"x\", \"y\", \"z\" or null")
        edges = LINE_EDGES[target.kind]
        if s.direction["edge"] not in edges:
            rd.fail(f"{w}.edge", f"is {short_repr(s.direction['edge'])}, not an edge of {target.kind} {target.id!r}",
                    f"use one of {', '.join(edges)}")


def _read_trapezium(rd, where, sid, known, marks, photos) -> Trapezium:
    tz = Trapezium(id=sid)
    tz.known_extra = rd.unknown(f"{where}.known", known, {"r", "angle_deg", "t", "isosceles", "length"})
    tz.r = rd.number(f"{where}.known.r", known.get("r"), positive=True)
    tz.angle_deg = rd.number(f"{where}.known.angle_deg", known.get("angle_deg"))
    if tz.angle_deg is not None and not 0.0 < tz.angle_deg < 180.0:
        rd.fail(f"{where}.known.angle_deg", f"is {tz.angle_deg:g}", "an angle between the sides is between 0 and 180")
    tz.t = rd.number(f"{where}.known.t", known.get("t"), positive=True)
    iso = known.get("isosceles", False)
    if iso is None:
        iso = False
    if not isinstance(iso, bool):
        rd.fail(f"{where}.known.isosceles", f"is {short_repr(iso)}", "use true or false")
    tz.isosceles = iso
    tz.length = rd.number(f"{where}.known.length", known.get("length"), positive=True)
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
            rd.fail(w, f"expected 4 points X1, X2, X3, X4, got {short_repr(pts)}", "mark all four corners")
        arr = np.array([rd.point(f"{w} corner {lab}", p, photos[pid].size) for lab, p in zip(TRAPEZIUM_LABELS, pts)])
        _check_separated(w, arr, list(TRAPEZIUM_LABELS))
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
        tz.marks[pid] = labelled(TRAPEZIUM_LABELS, arr)
    return tz


def _read_edge_priors(rd, where, shape, known) -> None:
    """angles_deg, lengths, ratios of a box (or of a co-hemline pair, named alike)."""
    box = shape
    for key, names, positive in (
        ("angles_deg", BOX_ANGLES, True),
        ("lengths", BOX_LENGTHS, True),
        ("ratios", BOX_RATIOS, True),
    ):
        sub = known.get(key)
        sub = {} if sub is None else rd.obj(f"{where}.known.{key}", sub)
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
    ch.known_extra = rd.unknown(f"{where}.known", known, {"angles_deg", "lengths", "ratios", "r1", "r2"})
    _read_edge_priors(rd, where, ch, known)
    for name in ("r1", "r2"):
        setattr(ch, name, rd.number(f"{where}.known.{name}", known.get(name), positive=True))
        if getattr(ch, name) is None:
            rd.fail(
                f"{where}.known.{name}",
                f"is missing: the ratio |X{'34' if name == 'r1' else '56'}| / |X1X2| of the parallel sides is needed",
                "give it (1 for two faces of a box)",
            )
    labels = list(ch.labels())
    for pid, pts in marks.items():
        w = f"{where}.marks[{pid!r}]"
        if not isinstance(pts, list) or len(pts) != 6:
            rd.fail(w, f"expected 6 points X1 ... X6, got {short_repr(pts)}", "mark all six corners")
        arr = np.array([rd.point(f"{w} corner {lab}", p, photos[pid].size) for lab, p in zip(labels, pts)])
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
        ch.marks[pid] = labelled(labels, arr)
    return ch


def _read_box(rd, where, sid, known, marks, photos) -> Parallelepiped:
    box = Parallelepiped(id=sid)
    box.known_extra = rd.unknown(f"{where}.known", known, {"angles_deg", "lengths", "ratios"})
    _read_edge_priors(rd, where, box, known)
    for pid, pts in marks.items():
        w = f"{where}.marks[{pid!r}]"
        pts = rd.obj(w, pts)
        corners: dict[str, np.ndarray] = {}
        for lab, p in pts.items():
            if lab not in BOX_LABELS:
                rd.fail(f"{w}.{lab}", "is not a corner label", 'use "000" ... "111" (i, j, k of O + i a + j b + k c)')
            corners[lab] = rd.point(f"{w} corner {lab}", p, photos[pid].size)
        labels = [lab for lab in BOX_LABELS if lab in corners]
        full_face = any(all(lab in corners for lab in face) for face in BOX_FACES.values())
        if len(labels) < 6 and not full_face:
            rd.fail(
                w,
                f"{len(labels)} corner{'' if len(labels) == 1 else 's'} marked ({' '.join(labels) or 'none'})",
                "mark at least six corners covering two adjacent faces (e.g. 000 100 010 110 001 101), "
                "or the four corners of one face",
            )
        arr = np.array([corners[lab] for lab in labels])
        _check_separated(w, arr, labels)
        for face_name, face in BOX_FACES.items():
            present = [lab for lab in face if lab in corners]
            idx = [labels.index(lab) for lab in present]
            flat = [tri for tri in _triples(idx) if _triangle_height(arr, tri) < MIN_SEPARATION_PX]
            if flat and len(labels) < 6:
                names = " ".join(labels[i] for i in flat[0])
                raise DegenerateInputError(
                    f"{w}: face {face_name} is seen edge-on ({names} on one line) and it is all that is marked: "
                    "use a photo that shows the face at an angle, or mark two adjacent faces (six corners)",
                    field=w,
                )
            if flat:
                # Marks are data: with six corners or more the box's projective camera comes from all of them
                # (a DLT, which itself refuses corners that fix no camera), and the bundle weighs each mark by
                # what it says. A face seen at a grazing angle says little, but not nothing.
                names = " ".join(labels[i] for i in flat[0])
                rd.warnings.append(
                    f"{w}: face {face_name} is seen nearly edge-on ({names} within {MIN_SEPARATION_PX:g} px of "
                    "a line): its corners are used, but they say little about that face; a photo that shows it "
                    "at an angle would fix it better"
                )
            # A face seen at a grazing angle may look crossed by a pixel of noise: only an open face's order tells.
            elif len(present) == 4 and not _convex(np.array([corners[lab] for lab in face])):
                raise DegenerateInputError(
                    f"{w}: face {face_name} ({' '.join(face)} around it) crosses itself in the photo: two corner "
                    "labels are swapped; check which corner is which",
                    field=w,
                )
        box.marks[pid] = {lab: corners[lab] for lab in labels}  # in label order, like every kind's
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


def _check_separated(where: str, arr: np.ndarray, labels: list[str], what: str = "corners") -> None:
    for a in range(len(arr)):
        for b in range(a + 1, len(arr)):
            if np.hypot(*(arr[a] - arr[b])) < MIN_SEPARATION_PX:
                raise DegenerateInputError(
                    f"{where}: {what} {labels[a]} and {labels[b]} are at the same point: mark each "
                    f"{what[:-1]} where it is in the photo",
                    field=where,
                )


def _triangle_height(arr, tri) -> float:
    """The smallest height of the triangle of three marked points (pixels)."""
    p, q, s = (arr[i] for i in tri)
    d = [np.hypot(*(q - p)), np.hypot(*(s - q)), np.hypot(*(p - s))]
    area2 = abs((q[0] - p[0]) * (s[1] - p[1]) - (q[1] - p[1]) * (s[0] - p[0]))
    return area2 / max(d)


def _check_not_collinear(where, arr, names, tri, why=None, fix=None) -> None:
    if _triangle_height(arr, tri) < MIN_SEPARATION_PX:
        why = why or f"corners {' '.join(names)} lie on one line"
        fix = fix or "no three corners of a trapezium may be collinear: check the marks"
        raise DegenerateInputError(f"{where}: {why} ({' '.join(names)}): {fix}", field=where)
