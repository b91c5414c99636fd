"""fSpy project files (``.fspy``) as Trapeze projects, and fSpy's stored camera in Trapeze's conventions.

The file (fSpy's ``src/gui/io/project-file.ts``): the four bytes ``fspy``, a
little-endian uint32 version (1), the uint32 byte lengths of a JSON state and
of an image, then the JSON and the image bytes. The state holds fSpy's
settings, its control points and its last solution (``cameraParameters``).

fSpy's coordinate frames (``coordinates-util.ts``):

- *relative*: the control points, x in [0, 1] left to right, y in [0, 1]
  top to bottom. Trapeze's pixels span [0, W] x [0, H] with the same origin
  (the centre of the top-left pixel at (0.5, 0.5), :mod:`.conventions`), so
  ``u = x W``, ``v = y H``;
- *image plane*: the stored results, centred, y up, the long side spanning
  [-1, 1]; ``relativeFocalLength`` = f / (half the long side).

What an fSpy project becomes (:func:`import_fspy`):

- each vanishing point's two control segments -> a ``lines`` set whose
  direction is the vanishing point's axis ("x", "y", "z"). A line has no
  orientation, so the set's positive direction comes from the order of its
  points (the format's sign rule: from the first line's first point towards
  its last point); the importer orders every segment so that the world axis
  fSpy assigned (+X, -Y, ...) comes out with fSpy's sign, and Trapeze's
  rotation is then fSpy's;
- principal point Default -> "center", Manual -> the point,
  FromThirdVanishingPoint -> a third set and the principal point free;
- quad mode: the second vanishing point's segments join the first's end points;
- 1 vanishing point: the focal length from fSpy's absolute focal length and
  sensor (a camera preset's, looked up by its id in :data:`CAMERA_PRESETS` as
  fSpy does) is a prior, and the horizon becomes one line of the second axis
  through the second vanishing point fSpy derives from it
  (``computeSecondVanishingPoint``): with the focal length, principal point
  and first vanishing point known, that one line fixes the second vanishing
  point where fSpy puts it;
- the origin and the reference distance -> the photo's ``frame``
  (:mod:`.frame`); the reference handles are points of the axis's line
  through the anchor and may lie off the photo, as in fSpy.

Control points that become marks (the segments' ends, the origin, the
anchor) follow the format's border rule (:mod:`.image_border`): one that no
photo of the image's size could hold is refused here, naming fSpy's field;
the project reader warns of those a pixel or more outside.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from ..base.conventions import CV_TO_BLENDER
from ..base.errors import ProjectFormatError, carry_warnings
from ..camera.camera import Camera
from .image_border import border_verdict
from .jsonio import BadNumber, decode_json
from .project_reader import MAX_IMAGE_PX

MAGIC = b"fspy"
VERSION = 1
HEADER_BYTES = 16
#: fSpy's Solver.DEFAULT_CAMERA_DISTANCE_SCALE: without a reference distance the
#: origin is this many units in front of the camera (its depth).
DEFAULT_CAMERA_DISTANCE = 10.0

#: The largest magnitude of any number read from the state (see _State.number).
MAX_NUMBER = 1e9

#: fSpy's Axis enum -> (Trapeze direction, sign).
AXES = {
    "xPositive": ("x", 1), "xNegative": ("x", -1),
    "yPositive": ("y", 1), "yNegative": ("y", -1),
    "zPositive": ("z", 1), "zNegative": ("z", -1),
}
_UNIT_VECTORS = {"x": np.array([1.0, 0, 0]), "y": np.array([0, 1.0, 0]), "z": np.array([0, 0, 1.0])}
#: fSpy's reference distance units -> the project's `units`.
UNITS = {
    "No unit": "m", "Millimeters": "mm", "Centimeters": "cm", "Meters": "m", "Kilometers": "km",
    "Inches": "in", "Feet": "ft", "Miles": "mi",
}

class CameraPreset(NamedTuple):
    """One of fSpy's built-in cameras: its sensor (mm) and, for a fixed lens, its focal length (mm)."""

    name: str
    sensor_width: float
    sensor_height: float
    focal_length: float | None = None


#: fSpy's built-in camera presets by id, as fSpy's src/gui/solver/camera-presets.ts (stuffmatic/fSpy, commit
#: 2a4707a86a34d9503f41b14876711ec6cf5a2161) lists them. fSpy's 1-VP solver (solver.ts, solve1VP) takes a
#: preset's sensor from this list by ``cameraData.presetId`` (``presetData`` is a copy fSpy writes for importers
#: and never reads: reducers/calibration-settings-base.ts) and the focal length from ``absoluteFocalLength``,
#: never from a preset's own (the fixed lens of a phone).
CAMERA_PRESETS = {
    "aps-c": CameraPreset("APS-C DSLR", 22.3, 14.9),
    "canon_1d": CameraPreset("Canon 1D", 27.9, 18.6),
    "canon_1ds": CameraPreset("Canon 1DS", 36, 24),
    "canon_5d": CameraPreset("Canon 5D", 36, 24),
    "canon_7d": CameraPreset("Canon 7D", 22.3, 14.9),
    "canon_60d": CameraPreset("Canon 60D", 22.3, 14.9),
    "canon_500d": CameraPreset("Canon 500D", 22.3, 14.9),
    "canon_550d": CameraPreset("Canon 550D", 22.3, 14.9),
    "canon_600d": CameraPreset("Canon 600D", 22.3, 14.9),
    "canon_1100d": CameraPreset("Canon 1100D", 22.2, 14.7),
    "canon_g7x_mk2": CameraPreset("Canon G7X Mark II", 13.2, 8.8),
    "35_mm_film": CameraPreset("35 mm film", 36, 24),
    "micro_4_3rds": CameraPreset("Micro four thirds", 17.3, 14),
    "nikon_d3s": CameraPreset("Nikon D3S", 36, 23.9),
    "nikon_d90": CameraPreset("Nikon D90", 23.6, 15.8),
    "nikon_d300s": CameraPreset("Nikon D300S", 23.6, 15.8),
    "nikon_d3100": CameraPreset("Nikon D3100", 23.1, 15.4),
    "nikon_d5000": CameraPreset("Nikon D5000", 23.6, 15.8),
    "nikon_d5100": CameraPreset("Nikon D5100", 23.6, 15.6),
    "nikon_d7000": CameraPreset("Nikon D7000", 23.6, 15.6),
    "red_epic": CameraPreset("Red Epic", 30, 15),
    "red_epic_2k": CameraPreset("Red Epic 2k", 11.1, 6.24),
    "red_epic_3k": CameraPreset("Red Epic 3k", 16.65, 9.36),
    "red_epic_4k": CameraPreset("Red Epic 4k", 22.2, 12.6),
    "sony_a55": CameraPreset("Sony A55", 23.4, 15.6),
    "iphone_6s": CameraPreset("iPhone 6S", 4.8, 3.6, 4.15),
}

#: fSpy embeds the photo, so a project file is as large as its photo; this only stops a device or a runaway file.
MAX_FSPY_BYTES = 1 << 30
PHOTO_ID = "photo"
CAMERA_ID = "fspy camera"


@dataclass
class FspyFile:
    """The two parts of an .fspy file."""

    state: dict
    image: bytes | None  # None: the project holds no image
    image_ext: str | None  # "png", "jpg", ... (from the bytes), None without an image
    image_size: tuple[int, int] | None  # (width, height) read from the image header, when it has one


@dataclass
class Imported:
    """A Trapeze project document made from an .fspy file, and what to say about it."""

    document: dict  # what core.parse_project takes
    image: bytes | None
    image_ext: str | None
    stored: Camera | None  # fSpy's own solution, when the file has one
    description: list[str] = field(default_factory=list)  # one line each: mode, segments, priors, frame
    warnings: list[str] = field(default_factory=list)  # what the import had to assume, or a doubtful frame


# --------------------------------------------------------------------------- the file


def read_fspy(data: bytes, source: str = "fspy") -> FspyFile:
    """The state and image of an .fspy file's bytes; raises :class:`ProjectFormatError` (one line)."""
    if len(data) < HEADER_BYTES:
        if not MAGIC.startswith(data[:4]):
            raise ProjectFormatError(f"{source}: not an fSpy project (it does not start with 'fspy'): give an .fspy file")
        raise ProjectFormatError(
            f"{source}: truncated: {len(data)} bytes, shorter than the {HEADER_BYTES}-byte fSpy header: "
            "save the project again in fSpy"
        )
    if data[:4] != MAGIC:
        raise ProjectFormatError(f"{source}: not an fSpy project (it does not start with 'fspy'): give an .fspy file")
    version, n_state, n_image = struct.unpack_from("<III", data, 4)
    if version != VERSION:
        raise ProjectFormatError(
            f"{source}: fSpy project file version {version}: only version {VERSION} is read: "
            "open and save it in an fSpy that writes version 1"
        )
    need = HEADER_BYTES + n_state + n_image
    if len(data) < need:
        raise ProjectFormatError(
            f"{source}: truncated: the header announces {n_state} bytes of state and {n_image} of image "
            f"({need} in all), the file has {len(data)}: copy the file again or save it again in fSpy"
        )
    try:
        text = data[HEADER_BYTES:HEADER_BYTES + n_state].decode("utf-8")
    except UnicodeDecodeError as e:
        raise ProjectFormatError(
            f"{source}: the fSpy state is not UTF-8 text (byte {e.start}): the file is damaged; save it again in fSpy"
        ) from None
    state = decode_json(text, f"{source}: fSpy state")
    if not isinstance(state, dict):
        raise ProjectFormatError(f"{source}: the fSpy state is not a JSON object: the file is damaged; save it again in fSpy")
    image = data[HEADER_BYTES + n_state:need] if n_image else None
    ext, size = image_info(image) if image else (None, None)
    if image and ext is None:
        raise ProjectFormatError(
            f"{source}: the embedded image is none of PNG, JPEG, GIF, BMP, WebP: the file is damaged; "
            "save it again in fSpy"
        )
    return FspyFile(state=state, image=image, image_ext=ext, image_size=size)


def image_info(data: bytes) -> tuple[str | None, tuple[int, int] | None]:
    """(extension, (width, height)) of an image from its first bytes; (None, None) for an unknown type.

    The size is None when the header does not hold it where expected (a
    damaged file): the stored solution's image size is used then.
    """
    if data.startswith(b"\x89PNG\r\n\x1a\n"):
        return "png", struct.unpack(">II", data[16:24]) if len(data) >= 24 else None
    if data.startswith(b"\xff\xd8"):
        return "jpg", _jpeg_size(data)
    if data[:6] in (b"GIF87a", b"GIF89a"):
        return "gif", struct.unpack("<HH", data[6:10]) if len(data) >= 10 else None
    if data.startswith(b"BM"):
        if len(data) >= 26:
            w, h = struct.unpack("<ii", data[18:26])
            return "bmp", (abs(w), abs(h))
        return "bmp", None
    if data[:4] == b"RIFF" and data[8:12] == b"WEBP":
        return "webp", _webp_size(data)
    return None, None


def _jpeg_size(data: bytes) -> tuple[int, int] | None:
    """Width and height from a JPEG's first start-of-frame marker."""
    i = 2
    while i + 9 <= len(data):
        if data[i] != 0xFF:
            return None
        marker = data[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:  # markers without a length
            i += 2
            continue
        (length,) = struct.unpack(">H", data[i + 2:i + 4])
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
            h, w = struct.unpack(">HH", data[i + 5:i + 9])
            return (w, h)
        i += 2 + length
    return None


def _webp_size(data: bytes) -> tuple[int, int] | None:
    chunk = data[12:16]
    if chunk == b"VP8X" and len(data) >= 30:
        w = int.from_bytes(data[24:27], "little") + 1
        h = int.from_bytes(data[27:30], "little") + 1
        return (w, h)
    if chunk == b"VP8 " and len(data) >= 30:
        w, h = struct.unpack("<HH", data[26:30])
        return (w & 0x3FFF, h & 0x3FFF)
    if chunk == b"VP8L" and len(data) >= 25:
        b = int.from_bytes(data[21:25], "little")
        return ((b & 0x3FFF) + 1, ((b >> 14) & 0x3FFF) + 1)
    return None


# --------------------------------------------------------------------------- reading the state


class _State:
    """Typed access to the fSpy state, each refusal naming the fSpy field."""

    def __init__(self, state: dict, source: str):
        self.state = state
        self.source = source
        self.warnings: list[str] = []

    def fail(self, path: str, what: str) -> None:
        raise ProjectFormatError(
            f"{self.source}: fSpy field {path} {what}: the file is not one fSpy wrote; save it again in fSpy"
        )

    def get(self, path: str, optional: bool = False) -> Any:
        node: Any = self.state
        for key in path.split("."):
            if isinstance(node, list) and key.isdigit() and int(key) < len(node):
                node = node[int(key)]
            elif isinstance(node, dict) and key in node:
                node = node[key]
            elif optional:
                return None
            else:
                self.fail(path, "is missing")
        return node

    def number(self, path: str, positive: bool = False) -> float:
        value = self.get(path)
        if isinstance(value, (bool, BadNumber)) or not isinstance(value, (int, float)) or not math.isfinite(value):
            self.fail(path, f"is {value!r}, not a finite number")
        if positive and value <= 0:
            self.fail(path, f"is {value!r}, not a positive number")
        # fSpy's numbers are relative coordinates, pixels, millimetres and distances: none comes near this,
        # and keeping below it keeps every product of them finite.
        if abs(value) > MAX_NUMBER:
            self.fail(path, f"is {value!r}, beyond any photo's numbers")
        return float(value)

    def size(self, path: str) -> float:
        value = self.number(path, positive=True)
        if value != int(value) or value > MAX_IMAGE_PX:
            self.fail(path, f"is {value!r}, not a photo's size in whole pixels")
        return value

    def choice(self, path: str, allowed) -> str:
        value = self.get(path)
        if value not in allowed:
            self.fail(path, f"is {value!r}, none of {', '.join(map(repr, allowed))}")
        return value

    def point(self, path: str, size: tuple[int, int], mark: bool = True) -> np.ndarray:
        """A control point (relative coordinates) in pixels; one that becomes a `mark` follows the border rule
        (the project reader warns of it; refused here when no photo of the size could hold it)."""
        x, y = self.number(f"{path}.x"), self.number(f"{path}.y")
        uv = np.array([x * size[0], y * size[1]])
        refusal = border_verdict(uv, size).refusal if mark else None
        if refusal:
            raise ProjectFormatError(
                f"{self.source}: fSpy control point {path} ({x:g}, {y:g} of the image) {refusal}: "
                "the file is damaged or was made for another photo; move the point onto the photo in fSpy and save again"
            )
        return uv

    def segments(self, path: str, size) -> list[np.ndarray]:
        return [np.array([self.point(f"{path}.lineSegments.{i}.{j}", size) for j in (0, 1)]) for i in (0, 1)]


# --------------------------------------------------------------------------- the stored camera


def stored_camera(state: dict, source: str = "fspy") -> Camera | None:
    """fSpy's stored solution (``cameraParameters``) as OpenCV K, R, t in Trapeze's pixels; None when absent.

    fSpy's image plane is centred, y up, with the long side L spanning
    [-1, 1], so f = relativeFocalLength L / 2 and the principal point (x, y)
    is the pixel (W / 2 + x L / 2, H / 2 - y L / 2). Its ``viewTransform`` is
    world -> camera with OpenGL's camera axes (y up, looking down -z);
    Trapeze's (OpenCV's) camera frame is that turned by
    :data:`~.conventions.CV_TO_BLENDER`.
    """
    if state.get("cameraParameters") is None:
        return None
    st = _State(state, source)
    W = st.size("cameraParameters.imageWidth")
    H = st.size("cameraParameters.imageHeight")
    half_long = max(W, H) / 2
    f = st.number("cameraParameters.relativeFocalLength", positive=True) * half_long
    px = st.number("cameraParameters.principalPoint.x")
    py = st.number("cameraParameters.principalPoint.y")
    V = np.array([[st.number(f"cameraParameters.viewTransform.rows.{i}.{j}") for j in range(4)] for i in range(4)])
    K = np.array([[f, 0.0, W / 2 + px * half_long], [0.0, f, H / 2 - py * half_long], [0.0, 0.0, 1.0]])
    R = CV_TO_BLENDER @ V[:3, :3]
    t = CV_TO_BLENDER @ V[:3, 3]
    return Camera(K, R, t, size=(int(round(W)), int(round(H))))


# --------------------------------------------------------------------------- geometry in pixels


def _line(p, q) -> np.ndarray:
    return np.cross([p[0], p[1], 1.0], [q[0], q[1], 1.0])


def _vanishing_point(segments, scale: float) -> np.ndarray | None:
    """The intersection of two segments (pixels); None when they are parallel in the image (at infinity)."""
    x = np.cross(_line(*segments[0]), _line(*segments[1]))
    # Relative to the image size, so that "parallel" does not depend on the pixel count.
    if abs(x[2]) * scale < 1e-9 * np.linalg.norm(x[:2]):
        return None
    return x[:2] / x[2]


def _third_vertex(v1, v2, p) -> np.ndarray:
    """The third vanishing point of an orthogonal triple: the triangle's third vertex given its orthocentre p."""
    # v3 is on the altitude through p perpendicular to v1v2, and (v3 - v1) is perpendicular to (v2 - p).
    a = v2 - v1
    n = np.array([-a[1], a[0]])
    # v3 = p + s n with (p + s n - v1) . (v2 - p) = 0
    s = -np.dot(p - v1, v2 - p) / np.dot(n, v2 - p)
    return p + s * n


def _orthocentre(v1, v2, v3) -> np.ndarray:
    A = np.array([v2 - v3, v1 - v3])
    b = np.array([np.dot(v2 - v3, v1), np.dot(v1 - v3, v2)])
    return np.linalg.solve(A, b)


def _ordered(segment: np.ndarray, vp: np.ndarray, towards: bool) -> np.ndarray:
    """The segment's two points ordered so that the first -> last runs towards `vp` (or away from it)."""
    near_last = np.linalg.norm(segment[1] - vp) < np.linalg.norm(segment[0] - vp)
    return segment if near_last == towards else segment[::-1]


# --------------------------------------------------------------------------- the import


def import_fspy(fspy: FspyFile, source: str = "fspy", image_name: str | None = None) -> Imported:
    """The Trapeze project document of an fSpy project (see the module docstring).

    `image_name` is the photo's ``image`` path to write in the project (the
    caller writes the image there); None leaves the photo without one.
    Raises :class:`ProjectFormatError` with one line naming the fSpy field (carrying the import's warnings).
    """
    st = _State(fspy.state, source)
    with carry_warnings(st.warnings):
        return _import(st, fspy, image_name)


def _import(st: _State, fspy: FspyFile, image_name: str | None) -> Imported:
    stored = stored_camera(fspy.state, st.source)
    size = _image_size(st.source, fspy, stored)
    W, H = size
    mode = st.choice("globalSettings.calibrationMode", ("OneVanishingPoint", "TwoVanishingPoints"))
    names = tuple(AXES)
    a1 = st.choice("calibrationSettingsBase.firstVanishingPointAxis", names)
    a2 = st.choice("calibrationSettingsBase.secondVanishingPointAxis", names)
    (d1, s1), (d2, s2), (d3, s3) = _world_axes(st.source, a1, a2)
    scale = 1.0 / max(W, H)
    description = []

    seg1 = st.segments("controlPointsStateBase.firstVanishingPoint", size)
    v1 = _require_vp(st, seg1, scale, "the first vanishing point's")
    camera: dict[str, Any] = {"id": CAMERA_ID, "skew": 0.0, "aspect": 1.0}
    if mode == "TwoVanishingPoints":
        seg2, v2, p, third, text = _two_vanishing_points(st, size, seg1, v1, camera)
        description.append(f"fSpy mode: 2 vanishing points ({a1}, {a2}), {text}")
    else:
        seg2, v2, p, text = _one_vanishing_point(st, size, v1, camera)
        third = None
        description.append(f"fSpy mode: 1 vanishing point ({a1}), {text}; "
                            f"the horizon as one {d2} line through fSpy's second vanishing point")

    # Signs: the world axis fSpy assigns a vanishing point runs towards it (in front of the camera), so a
    # segment's points run towards the vanishing point when that axis is positive. K^-1 [v, 1] has a positive
    # depth for a finite v; the third axis a1 x a2 maps to the cross product of the first two directions, whose
    # depth has the sign of det[p, v1, v2] (K upper triangular, positive focal length).
    sets = [("vanishing point 1", d1, [_ordered(s, v1, s1 > 0) for s in seg1]),
            ("vanishing point 2", d2, [_ordered(s, v2, s2 > 0) for s in seg2])]
    if third is not None:
        v3, seg3 = third
        forward = np.linalg.det(np.array([[*p, 1.0], [*v1, 1.0], [*v2, 1.0]])) > 0
        sets.append(("vanishing point 3", d3, [_ordered(s, v3, forward == (s3 > 0)) for s in seg3]))
    else:
        v3 = _third_vertex(v1, v2, p)  # where fSpy draws the third vanishing point
    vps = {d1: v1, d2: v2, d3: v3}

    shapes = [
        {"id": sid, "kind": "lines", "direction": d,
         "marks": {PHOTO_ID: [[[float(u), float(v)] for u, v in seg] for seg in segs]}}
        for sid, d, segs in sets
    ]
    description.append(
        "lines: " + ", ".join(f"{sid} ({d}): {len(segs)} segment{'s' * (len(segs) != 1)}" for sid, d, segs in sets)
    )
    pp = camera["principal_point"]
    pp_text = "free" if pp is None else ("the image centre" if pp == "center" else f"({pp[0]:.6g}, {pp[1]:.6g}) px")
    focal_text = "free" if camera["focal_px"] is None else f"{camera['focal_px']:.6g} px (known)"
    description.append(f"priors: focal length {focal_text}, principal point {pp_text}, square pixels, no skew")

    frame, units, frame_text = _frame(st, size, vps)
    description.append(frame_text)
    photo: dict[str, Any] = {"id": PHOTO_ID, "size": [int(W), int(H)], "camera": CAMERA_ID, "frame": frame}
    if image_name is not None and fspy.image is not None:
        photo["image"] = image_name
    document = {
        "format": "trapeze.project",
        "version": 1,
        "units": units,
        "photos": [photo],
        "cameras": [camera],
        "shapes": shapes,
    }
    return Imported(document=document, image=fspy.image, image_ext=fspy.image_ext, stored=stored,
                    description=description, warnings=st.warnings)


def _image_size(source: str, fspy: FspyFile, stored) -> tuple[int, int]:
    """The photo's (W, H): its header's, else the stored solution's; refused where neither is usable."""
    if fspy.image_size is not None and min(fspy.image_size) <= 0:
        # a header of 0 x 0 is a damaged photo, not a missing one: the stored solution cannot stand in for it
        raise ProjectFormatError(
            f"{source}: the embedded photo is damaged (its header says {fspy.image_size[0]}x{fspy.image_size[1]} "
            "pixels): load the photo into the project in fSpy again and save"
        )
    size = fspy.image_size or (stored.size if stored else None)
    if size is None or min(size) <= 0 or max(size) > MAX_IMAGE_PX:
        raise ProjectFormatError(
            f"{source}: the image size is unknown (no readable image and no stored fSpy solution): "
            "load the photo into the project in fSpy and save again"
        )
    return size


def _world_axes(source: str, a1: str, a2: str) -> tuple:
    """((d1, s1), (d2, s2), (d3, s3)): the world axis and sign of fSpy's axes `a1`, `a2` and of a1 x a2."""
    (d1, s1), (d2, s2) = AXES[a1], AXES[a2]
    if d1 == d2:
        raise ProjectFormatError(
            f"{source}: fSpy's two vanishing points both have the {d1} axis ({a1}, {a2}): "
            "give them two different axes in fSpy and save again"
        )
    axis3 = np.cross(s1 * _UNIT_VECTORS[d1], s2 * _UNIT_VECTORS[d2])
    d3 = "xyz"[int(np.argmax(np.abs(axis3)))]
    s3 = int(round(axis3.max() + axis3.min()))  # the one non-zero entry, +1 or -1
    return (d1, s1), (d2, s2), (d3, s3)


def _two_vanishing_points(st: _State, size, seg1, v1: np.ndarray, camera: dict) -> tuple:
    """fSpy's 2-VP mode: (seg2, v2, principal point, (v3, seg3) or None, description); sets `camera`'s priors."""
    W, H = size
    scale = 1.0 / max(W, H)
    pp_mode = st.choice("calibrationSettings2VP.principalPointMode", ("Default", "Manual", "FromThirdVanishingPoint"))
    quad = st.get("calibrationSettings2VP.quadModeEnabled") is True
    if quad:
        seg2 = [np.array([seg1[0][0], seg1[1][0]]), np.array([seg1[0][1], seg1[1][1]])]
    else:
        seg2 = st.segments("controlPointsState2VP.secondVanishingPoint", size)
    v2 = _require_vp(st, seg2, scale, "the second vanishing point's")
    third = None
    if pp_mode == "Default":
        p, camera["principal_point"] = np.array([W / 2, H / 2]), "center"
    elif pp_mode == "Manual":
        p = st.point("controlPointsStateBase.principalPoint", size, mark=False)  # a prior, not a mark
        camera["principal_point"] = [float(p[0]), float(p[1])]
    else:
        seg3 = st.segments("controlPointsState2VP.thirdVanishingPoint", size)
        v3 = _require_vp(st, seg3, scale, "the third vanishing point's")
        try:
            p = _orthocentre(v1, v2, v3)
        except np.linalg.LinAlgError:
            raise ProjectFormatError(
                f"{st.source}: fSpy's three vanishing points are collinear: move the third vanishing point's "
                "segments in fSpy and save again"
            ) from None
        camera["principal_point"] = None
        third = (v3, seg3)
    camera["focal_px"] = None
    return seg2, v2, p, third, f"principal point {pp_mode}" + (", quad mode" if quad else "")


def _one_vanishing_point(st: _State, size, v1: np.ndarray, camera: dict) -> tuple:
    """fSpy's 1-VP mode: (seg2, v2, principal point, description), the horizon as the one second-axis line;
    sets `camera`'s priors (its focal length known)."""
    W, H = size
    centre = np.array([W / 2, H / 2])
    pp_mode = st.choice("calibrationSettings1VP.principalPointMode", ("Default", "Manual"))
    if pp_mode == "Default":
        p, camera["principal_point"] = centre, "center"
    else:
        p = st.point("controlPointsStateBase.principalPoint", size, mark=False)  # a prior, not a mark
        camera["principal_point"] = [float(p[0]), float(p[1])]
    f, focal_source = _focal_1vp(st, W, H)
    camera["focal_px"] = f
    # only the horizon's direction is used: its points are no marks
    horizon = np.array([st.point(f"controlPointsState1VP.horizon.{j}", size, mark=False) for j in (0, 1)])
    direction = horizon[1] - horizon[0]
    if np.linalg.norm(direction) < 1e-9 * max(W, H):
        raise ProjectFormatError(
            f"{st.source}: fSpy's horizon control points coincide, so the horizon has no direction: "
            "move them apart in fSpy and save again"
        )
    v2 = _second_vanishing_point(v1, f, p, direction / np.linalg.norm(direction))
    if v2 is None:
        raise ProjectFormatError(
            f"{st.source}: the first vanishing point is at the principal point or the horizon runs through it "
            "at right angles, so fSpy's second vanishing point is undefined: move the segments or the horizon in fSpy"
        )
    seg2 = [_horizon_line(v2, centre, direction, min(W, H))]
    return seg2, v2, p, f"principal point {pp_mode}, focal length {f:.6g} px ({focal_source})"


def _require_vp(st: _State, segments, scale: float, which: str) -> np.ndarray:
    v = _vanishing_point(segments, scale)
    if v is None:
        raise ProjectFormatError(
            f"{st.source}: {which} two segments are parallel in the image, so they meet at no vanishing point "
            "(fSpy cannot solve it either): tilt one of them in fSpy and save again"
        )
    return v


def _focal_1vp(st: _State, W: float, H: float) -> tuple[float, str]:
    """The 1-VP mode's known focal length in pixels (fSpy's absolute focal length over its sensor's long side),
    and the words that say where it came from.

    The sensor is fSpy's: a preset's from fSpy's list by its id (as fSpy's solve1VP does), else the custom one.
    An id fSpy's list lacks (a newer fSpy's, or none) takes the sensor fSpy copied into ``presetData`` when it
    holds one, else the custom sensor, with a warning.
    """
    absolute = st.number("calibrationSettings1VP.absoluteFocalLength", positive=True)
    camera = "calibrationSettingsBase.cameraData"
    preset_id = st.get(f"{camera}.presetId", optional=True)
    if preset_id is not None and not isinstance(preset_id, str):
        st.fail(f"{camera}.presetId", f"is {preset_id!r}, not a camera preset's id")
    preset = CAMERA_PRESETS.get(preset_id) if preset_id else None
    if preset is not None:
        sw, sh = preset.sensor_width, preset.sensor_height
        whose = f"fSpy's {preset.name} preset"
    elif preset_id and isinstance(st.get(f"{camera}.presetData", optional=True), dict):
        sw = st.number(f"{camera}.presetData.sensorWidth", positive=True)
        sh = st.number(f"{camera}.presetData.sensorHeight", positive=True)
        whose = f"preset {preset_id!r}, as the file's presetData gives it"
        st.warnings.append(f"fSpy camera preset {preset_id!r} is not one this Trapeze knows: its sensor is taken from "
                           f"the file's presetData ({sw:g} x {sh:g} mm)")
    else:
        sw = st.number(f"{camera}.customSensorWidth", positive=True)
        sh = st.number(f"{camera}.customSensorHeight", positive=True)
        whose = "the custom sensor"
        if preset_id:
            st.warnings.append(
                f"fSpy camera preset {preset_id!r} is not one this Trapeze knows, and the file does not say its "
                f"sensor: the custom sensor size ({sw:g} x {sh:g} mm) is used, so the focal length is only as right "
                "as that size: check it, or choose the preset again in fSpy and save")
    # fSpy: relativeFocalLength = 2 f / (the sensor's long side), and f_px = relative * (the image's long side) / 2.
    sensor_long = sw if sw / sh > 1 else sh
    return absolute / sensor_long * max(W, H), f"{absolute:g} mm on a {sw:g} x {sh:g} mm sensor: {whose}"


def _second_vanishing_point(v1, f, p, direction) -> np.ndarray | None:
    """fSpy's computeSecondVanishingPoint in pixels: the point v2 = v1 + k direction with (v1 - p).(v2 - p) = -f^2.

    (Similarities, such as pixels -> fSpy's image plane, keep this form.)
    """
    a = v1 - p
    if np.linalg.norm(a) < 1e-7 * f:
        return None
    denom = np.dot(a, direction)
    if abs(denom) < 1e-12 * np.linalg.norm(a):
        return None
    k = -(np.dot(a, a) + f * f) / denom
    return v1 + k * direction


def _horizon_line(v2, centre, direction, short_side) -> np.ndarray:
    """Two points (pixels, inside the image) of one line through v2: on the way from the image centre to v2.

    Any line through v2 would do; through the centre it crosses the image. When v2 is (nearly) the centre, the
    horizon's own direction through v2 is used. Both points lie on the same side of v2, as the image of a 3D line
    in front of the camera does.
    """
    towards = v2 - centre
    dist = np.linalg.norm(towards)
    if dist < 0.02 * short_side:
        u = direction / np.linalg.norm(direction)
        return np.array([v2 - 0.2 * short_side * u, v2 - 0.1 * short_side * u])
    u = towards / dist
    reach = min(0.5 * dist, 0.4 * short_side)
    return np.array([centre - reach * u, centre + reach * u])


def _frame(st: _State, size, vps: dict) -> tuple[dict, str, str]:
    """The photo's frame entry (origin and reference distance), the units, and a line describing them."""
    W, H = size
    origin = st.point("controlPointsStateBase.origin", size)
    frame: dict[str, Any] = {"origin": [float(origin[0]), float(origin[1])]}
    ref_axis = st.get("calibrationSettingsBase.referenceDistanceAxis", optional=True)
    if ref_axis is None:
        return frame, "m", (
            f"frame: origin at ({origin[0]:.6g}, {origin[1]:.6g}) px, {DEFAULT_CAMERA_DISTANCE:g} units in front of "
            "the camera (fSpy's default; no reference distance)"
        )
    ref_axis = st.choice("calibrationSettingsBase.referenceDistanceAxis", ("xPositive", "yPositive", "zPositive"))
    axis = AXES[ref_axis][0]
    distance = st.number("calibrationSettingsBase.referenceDistance", positive=True)
    unit_name = st.choice("calibrationSettingsBase.referenceDistanceUnit", tuple(UNITS))
    anchor = st.point("controlPointsStateBase.referenceDistanceAnchor", size)
    offsets = [st.number(f"controlPointsStateBase.referenceDistanceHandleOffsets.{i}") for i in (0, 1)]
    # fSpy puts the handles on the image line from the anchor to the axis's vanishing point, at the offsets
    # measured in relative coordinates (referenceDistanceHandlesRelativePositions).
    rel = np.array([W, H], float)
    a_rel, vp_rel = anchor / rel, vps[axis] / rel
    gap = np.linalg.norm(vp_rel - a_rel)
    if not np.isfinite(gap) or gap < 1e-9:
        raise ProjectFormatError(
            f"{st.source}: fSpy's reference distance anchor lies on the {axis} axis's vanishing point (or that point "
            "is undefined), so the handles have no direction: move the anchor in fSpy and save again"
        )
    toward = (vp_rel - a_rel) / gap
    # The handles may lie off the photo, as fSpy lets them: they are points of the axis's line, used where they are.
    handles = [(a_rel + o * toward) * rel for o in offsets]
    for i, o in enumerate(offsets):
        if o >= gap:  # the image of the axis's points in front of the camera ends at the vanishing point
            st.warnings.append(
                f"fSpy's reference distance handle {i + 1} lies {'on' if o == gap else 'beyond'} the {axis} axis's "
                "vanishing point, where the axis has no point in front of the camera: the scale it gives (fSpy's "
                "too) means nothing; drag the handle back towards the anchor in fSpy")
    frame["reference"] = {
        "axis": axis,
        "anchor": [float(anchor[0]), float(anchor[1])],
        "handles": [[float(h[0]), float(h[1])] for h in handles],
        "distance": distance,
    }
    units = UNITS[unit_name]
    return frame, units, (
        f"frame: origin at ({origin[0]:.6g}, {origin[1]:.6g}) px, reference distance {distance:g} {units} along {axis}"
    )
