"""The project file: photos, camera bodies and marked shapes (format version 1).

`load_project` / `parse_project` read and validate a project, `project_to_dict`
/ `save_project` write it back. The contract is
``shared/design/project-format.md``; this module is its only reader, so every
message about a malformed file comes from here and names the offending field.

Conventions (from the contract): image pixels, origin at the top-left corner
of the image, u right, v down, the centre of the top-left pixel at (0.5, 0.5).
"""

from __future__ import annotations

import errno
import json
import math
import os
import re
import stat
import tempfile
from dataclasses import dataclass, field
from typing import Any, Union

import numpy as np

from .errors import DegenerateInputError, ProjectFormatError, printable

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
    text = read_text_file(path, "project")
    return parse_project_text(text, source=path, base_dir=os.path.dirname(os.path.abspath(path)))


#: The largest file read as a project or result. A project of a hundred photos
#: with a thousand marks each is a few MiB; the cap only stops a device or a
#: runaway file from filling the memory.
MAX_FILE_BYTES = 64 * 1024 * 1024
#: JSON nested deeper than this is refused before it is decoded. A project is
#: at most six levels deep (shapes, a shape, marks, a photo's marks, a corner,
#: its coordinates); the limit leaves room for nested unknown fields while
#: staying far from Python's recursion limit, which the decoder (and every
#: walk over the tree) would otherwise hit with a RecursionError.
MAX_JSON_DEPTH = 64


def read_text_file(path: str, what: str = "project") -> str:
    """The UTF-8 text of a regular file of at most :data:`MAX_FILE_BYTES`.

    Opened without blocking (a FIFO would otherwise wait forever for a
    writer) and checked to be a regular file before anything is read, so a
    device such as /dev/zero cannot fill the memory.
    """
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_BINARY", 0)
    try:
        fd = os.open(path, flags)
    except FileNotFoundError:
        raise ProjectFormatError(f"{path}: no such file: check the path") from None
    except IsADirectoryError:
        raise ProjectFormatError(f"{path}: is a folder, not a {what} file: give the .json file in it") from None
    except (OSError, ValueError) as e:  # ValueError: a NUL in the path
        raise ProjectFormatError(f"{path}: cannot be opened ({_os_reason(e)}): check the path") from None
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise ProjectFormatError(f"{path}: is a folder, not a {what} file: give the .json file in it")
        if not stat.S_ISREG(st.st_mode):
            raise ProjectFormatError(
                f"{path}: is not a regular file ({_file_type(st.st_mode)}): save the {what} to a file and give its path"
            )
        if st.st_size > MAX_FILE_BYTES:
            raise ProjectFormatError(
                f"{path}: is {st.st_size:,} bytes, more than the {MAX_FILE_BYTES // 2**20} MiB "
                f"({MAX_FILE_BYTES:,} bytes) a {what} file may have: check that this is the right file"
            )
        chunks, n = [], 0
        while n <= MAX_FILE_BYTES:  # the file may grow while it is read
            try:
                chunk = os.read(fd, min(1 << 20, MAX_FILE_BYTES + 1 - n))
            except OSError as e:
                raise ProjectFormatError(f"{path}: cannot be read ({_os_reason(e)}): check the file") from None
            if not chunk:
                break
            chunks.append(chunk)
            n += len(chunk)
        if n > MAX_FILE_BYTES:
            raise ProjectFormatError(
                f"{path}: is more than the {MAX_FILE_BYTES // 2**20} MiB a {what} file may have: "
                "check that this is the right file"
            )
    finally:
        os.close(fd)
    data = b"".join(chunks)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ProjectFormatError(
            f"{path}: is not UTF-8 text (byte {e.start}): save the {what} as UTF-8 or re-export it"
        ) from None


def _os_reason(e: Exception) -> str:
    return getattr(e, "strerror", None) or str(e)


def _file_type(mode: int) -> str:
    for test, name in ((stat.S_ISFIFO, "a pipe"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return "not a plain file"


class BadNumber:
    """A JSON number that no double holds (NaN, Infinity, 1e999, a 400-digit
    integer), kept in the decoded tree so the reader can name its field."""

    __slots__ = ("text",)

    def __init__(self, text: str):
        self.text = text

    def describe(self) -> str:
        t = self.text.lstrip("+-")
        if t in ("NaN", "Infinity"):
            return f"{self.text}, not a finite number"
        digits = sum(c.isdigit() for c in t)
        shown = self.text if len(self.text) <= 24 else f"a number of {digits} digits"
        return f"{shown}, too large for a floating-point number"

    def __repr__(self) -> str:
        return self.text if len(self.text) <= 24 else f"<{len(self.text)}-character number>"


def _parse_int(s: str):
    # Python refuses to convert integers of more than 4300 digits (a guard
    # against slow conversions), and floats end near 1.8e308: anything past
    # 309 digits cannot be a coordinate, size or prior.
    if len(s.lstrip("-")) > 309:
        return BadNumber(s)
    i = int(s)
    try:
        float(i)
    except OverflowError:
        return BadNumber(s)
    return i


def _parse_float(s: str):
    f = float(s)
    return f if math.isfinite(f) else BadNumber(s)


def json_depth(text: str) -> int:
    """How deeply arrays and objects nest in JSON text (brackets in strings not counted)."""
    stripped = _JSON_STRING.sub("", text)
    brackets = stripped.encode("utf-8", "surrogatepass").translate(None, _NOT_BRACKETS)
    if not brackets:
        return 0
    steps = np.frombuffer(brackets, dtype=np.uint8)
    opens = (steps == ord("[")) | (steps == ord("{"))
    return int(np.cumsum(np.where(opens, 1, -1), dtype=np.int64).max())


# A JSON string: the "unrolled loop" form, one step per run of plain characters.
_JSON_STRING = re.compile(r'"[^"\\]*(?:\\.[^"\\]*)*"', re.DOTALL)
_NOT_BRACKETS = bytes(b for b in range(256) if b not in b"[]{}")


def decode_json(text: str, source: str):
    """JSON text as Python values, refusing what would crash or hang later.

    Raises :class:`ProjectFormatError` for invalid JSON, a key given twice in
    one object and nesting deeper than :data:`MAX_JSON_DEPTH`. Numbers no
    double holds become :class:`BadNumber` so the reader names their field.
    """
    if not isinstance(text, str):
        raise ProjectFormatError(f"{source}: expected JSON text, got {type(text).__name__}: give the file's text")
    depth = json_depth(text)
    if depth > MAX_JSON_DEPTH:
        raise ProjectFormatError(
            f"{source}: arrays and objects are nested {depth} levels deep, more than the {MAX_JSON_DEPTH} "
            "this format allows: remove the deeply nested field"
        )
    try:
        return json.loads(
            text,
            object_pairs_hook=_no_duplicate_keys,
            parse_int=_parse_int,
            parse_float=_parse_float,
            parse_constant=BadNumber,
        )
    except _DuplicateKey as e:
        raise ProjectFormatError(
            f"{source}: the key {_short(e.args[0])} appears twice in one object: keep only one of them"
        ) from None
    except json.JSONDecodeError as e:
        raise ProjectFormatError(
            f"{source}: not valid JSON (line {e.lineno}, column {e.colno}: {e.msg}): "
            "fix the syntax or re-export the project"
        ) from None
    except RecursionError:  # the depth check above should make this unreachable
        raise ProjectFormatError(
            f"{source}: nested too deeply to read: remove the deeply nested field"
        ) from None


def parse_project_text(text: str, source: str = "project", base_dir: str | None = None) -> Project:
    return parse_project(decode_json(text, source), source=source, base_dir=base_dir)


class _DuplicateKey(ValueError):
    pass


def _no_duplicate_keys(pairs):
    out = {}
    for k, v in pairs:
        if k in out:
            raise _DuplicateKey(k)
        out[k] = v
    return out


def check_json_tree(data: Any, source: str, root: str = "project", *, numbers: bool = True) -> None:
    """Refuse a decoded tree that is nested too deeply, holds something JSON
    cannot (a non-string key, a set...) or, with `numbers`, a number that is
    not finite.

    Iterative, so a tree built in Python (the add-on's) that is nested
    thousands deep is refused rather than overflowing the stack. The reader
    checks the numbers of the fields it knows itself (to name them the way
    the format does); unknown fields are checked here, since they are
    written back as they came.
    """
    stack = [(data, root, 0)]
    while stack:
        value, where, depth = stack.pop()
        if isinstance(value, (dict, list, tuple)):
            if depth >= MAX_JSON_DEPTH:
                raise ProjectFormatError(
                    f"{source}: {where}: nested more than {MAX_JSON_DEPTH} levels deep: remove the deeply nested field",
                    field=where,
                )
            if isinstance(value, dict):
                for k, v in value.items():
                    if not isinstance(k, str):
                        raise ProjectFormatError(
                            f"{source}: {where}: has the key {k!r}, which is not a string: use string keys", field=where
                        )
                    stack.append((v, f"{where}.{k}", depth + 1))
            else:
                stack.extend((v, f"{where}[{n}]", depth + 1) for n, v in enumerate(value))
        elif not (value is None or isinstance(value, (str, int, float, BadNumber))):  # bool is an int
            raise ProjectFormatError(
                f"{source}: {where}: holds a {type(value).__name__}, which a JSON file cannot: "
                "give a string, number, true/false, null, list or object",
                field=where,
            )
        elif numbers and isinstance(value, BadNumber):
            raise ProjectFormatError(f"{source}: {where}: is {value.describe()}: give a finite number", field=where)
        elif numbers and isinstance(value, float) and not math.isfinite(value):
            raise ProjectFormatError(f"{source}: {where}: is {value}: give a finite number", field=where)


class _Reader:
    """Walks the JSON tree, naming each field by its path for messages."""

    def __init__(self, source: str):
        self.source = source
        self.warnings: list[str] = []

    def fail(self, where: str, what: str, fix: str) -> None:
        raise ProjectFormatError(f"{self.source}: {where}: {what}: {fix}", field=where)

    def unknown(self, where: str, obj: dict, known: set[str]) -> dict:
        extra = {k: v for k, v in obj.items() if k not in known}
        for k, v in extra.items():
            # Kept and written back as they came, so they must be valid JSON.
            check_json_tree(v, self.source, f"{where}.{k}")
            self.warnings.append(printable(f"{where}.{k}: unknown field ignored"))
        return extra

    def obj(self, where: str, value: Any) -> dict:
        if not isinstance(value, dict):
            self.fail(where, f"expected an object, got {_kind(value)}", "see the project format")
        return value

    def string(self, where: str, value: Any) -> str:
        if not isinstance(value, str) or not value:
            self.fail(where, f"expected a non-empty string, got {_kind(value)}", "give it a name")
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
            self.fail(where, f"expected a number, got {_kind(value)}", "give a number or null")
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

    def point(self, where: str, value: Any, size: tuple[int, int]) -> np.ndarray:
        if not isinstance(value, (list, tuple)) or len(value) != 2 or any(isinstance(x, bool) for x in value):
            self.fail(where, f"expected a point [u, v], got {_short(value)}", "give two numbers in pixels")
        bad = [x for x in value if isinstance(x, BadNumber) or (isinstance(x, float) and not math.isfinite(x))]
        if bad:
            why = bad[0].describe() if isinstance(bad[0], BadNumber) else f"{bad[0]}, not a finite number"
            self.fail(where, f"is {_short(value)} ({why})", "mark the point again: its coordinates are not numbers")
        if not all(isinstance(x, (int, float)) for x in value):
            self.fail(where, f"expected a point [u, v], got {_short(value)}", "give two numbers in pixels")
        u, v = float(value[0]), float(value[1])
        w, h = size
        if not (0.0 <= u <= w and 0.0 <= v <= h):
            self.fail(
                where,
                f"[{u:g}, {v:g}] is outside the {w}x{h} image",
                "mark it inside the photo (pixels from the top-left corner) or check the photo's size",
            )
        return np.array([u, v])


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
        rd.fail(where, f"{_short(value)} contains a NUL character", "remove it: names and paths cannot hold one")
    try:
        value.encode("utf-8")
    except UnicodeEncodeError:
        rd.fail(
            where,
            f"{_short(value)} contains a lone surrogate (half of a UTF-16 pair), which is not text",
            "retype it or re-export the project",
        )


def _kind(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, BadNumber):
        return value.describe()
    return {dict: "an object", list: "a list", str: "a string", bool: "a boolean"}.get(
        type(value), f"{type(value).__name__} {_short(value)}"
    )


def _short(value: Any, depth: int = 0) -> str:
    """A value as it reads in the file, cut to 40 characters (only its first
    levels are looked at: a large tree is not rendered to be cut)."""
    small = depth < 2 and isinstance(value, (list, tuple, dict)) and len(value) <= 8
    if isinstance(value, dict):
        s = "{" + ", ".join(f"{_short(k, 2)}: {_short(v, depth + 1)}" for k, v in value.items()) + "}" if small else "{...}"
    elif isinstance(value, (list, tuple)):
        s = "[" + ", ".join(_short(x, depth + 1) for x in value) + "]" if small else "[...]"
    elif isinstance(value, (float, BadNumber)):
        s = repr(value)
    elif isinstance(value, (str, int, type(None))):  # bool is an int
        s = json.dumps(value[:41] if isinstance(value, str) else value)
    else:
        s = type(value).__name__
    return s if len(s) <= 40 else s[:37] + "..."


def parse_project(data: Any, source: str = "project", base_dir: str | None = None) -> Project:
    """Validate a decoded project (a dict) and build a :class:`Project`."""
    rd = _Reader(source)
    top = rd.obj("project", data)
    check_json_tree(top, source, numbers=False)  # the reader below recurses, and names bad numbers itself
    if "format" not in top:
        rd.fail("format", "is missing", f'add "format": "{FORMAT}" (is this a Trapeze project file?)')
    fmt = top.get("format")
    if fmt != FORMAT:
        rd.fail("format", f"is {_short(fmt)}, expected {FORMAT!r}", "is this a Trapeze project file?")
    if "version" not in top:
        rd.fail("version", "is missing", f'add "version": {VERSION}')
    version = top.get("version")
    if isinstance(version, bool) or not isinstance(version, int):
        rd.fail("version", f"expected an integer, got {_kind(version)}", f"set it to {VERSION}")
    if version > VERSION:
        rd.fail("version", f"is {_short(version)}, newer than this Trapeze reads ({VERSION})", "update Trapeze")
    if version < 1:
        rd.fail("version", f"is {_short(version)}", f"set it to {VERSION}")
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
        if max(size) > MAX_IMAGE_PX:
            rd.fail(
                f"{where}.size",
                f"is {_short(size)}, more than {MAX_IMAGE_PX} pixels on a side",
                "give the photo's real [width, height] in pixels",
            )
        image = item.get("image")
        if image is not None and not isinstance(image, str):
            rd.fail(f"{where}.image", f"expected a path, got {_kind(image)}", "give the image path or leave it out")
        if image is not None:
            _check_text(rd, f"{where}.image", image)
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
        if not isinstance(kind, str) or kind not in SHAPE_KINDS:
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
    """Write JSON next to `path` and move it into place: never a half-written file.

    A symbolic link is written through: its target gets the new content and
    the link stays (what ``>`` in a shell does). Only a regular file (or a
    new name) is replaced; anything else raises OSError. The temporary file
    is removed on any exception, KeyboardInterrupt included; the command
    line turns SIGTERM into an exception too, so that it is removed then.
    """
    target = os.path.realpath(path)
    if os.path.exists(target) and not os.path.isfile(target):
        raise OSError(errno.EEXIST, "not a regular file", path)
    text = json.dumps(data, indent=1, allow_nan=False) + "\n"  # before any file exists
    folder = os.path.dirname(target)
    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(prefix=".trapeze-", suffix=".json.tmp", dir=folder)
        # mkstemp makes the file private (0600); give it the mode of the file
        # it replaces, or the mode a plain open would.
        try:
            mode = stat.S_IMODE(os.stat(target).st_mode)
        except OSError:
            umask = os.umask(0)
            os.umask(umask)
            mode = 0o666 & ~umask
        os.chmod(tmp, mode)
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.replace(tmp, target)
        tmp = None
    finally:
        if tmp is not None:
            try:
                os.unlink(tmp)
            except OSError:
                pass


def save_project(project: Project, path: str) -> None:
    write_json_atomic(path, project_to_dict(project))
