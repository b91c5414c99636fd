"""Writes .fspy files from KNOWN cameras, for the importer's tests and the fSpy parity benchmark.

Each file's control points are projections of known 3D segments of the world
axes through a known camera (OpenCV K, R, t in Trapeze's pixels), put into
fSpy's relative coordinates; its stored solution (``cameraParameters``) is
the known camera in fSpy's image plane and OpenGL camera axes, so "fSpy's
answer" is the truth and a parity test compares Trapeze with it directly.
The layout and field names follow fSpy's src/gui (io/project-file.ts,
types/*, solver/solver.ts).
"""

from __future__ import annotations

import json
import math
import struct
import zlib
from dataclasses import dataclass, field

import numpy as np

from trapeze.core.base.conventions import CV_TO_BLENDER
from trapeze.core.base.geometry import rotvec_to_matrix

AXIS_NAME = {("x", 1): "xPositive", ("x", -1): "xNegative", ("y", 1): "yPositive", ("y", -1): "yNegative",
             ("z", 1): "zPositive", ("z", -1): "zNegative"}
UNIT = {"x": np.array([1.0, 0, 0]), "y": np.array([0, 1.0, 0]), "z": np.array([0, 0, 1.0])}


def png_bytes(width: int, height: int) -> bytes:
    """A valid grey PNG of the given size (what fSpy embeds; the importer reads its size from the header)."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    raw = b"".join(b"\x00" + b"\x80" * width for _ in range(height))
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(raw, 9)) + chunk(b"IEND", b"")


def pack(state: dict, image: bytes | None, version: int = 1) -> bytes:
    """An .fspy file: 'fspy', uint32 version, uint32 lengths of the state and the image, then both."""
    text = json.dumps(state).encode("utf-8")
    image = image or b""
    return b"fspy" + struct.pack("<III", version, len(text), len(image)) + text + image


@dataclass
class Scene:
    """A known camera and what fSpy would hold for it."""

    K: np.ndarray
    R: np.ndarray
    t: np.ndarray
    size: tuple[int, int]
    axes: tuple[tuple[str, int], tuple[str, int]] = (("x", 1), ("y", 1))
    segments: dict = field(default_factory=dict)  # vp index -> list of (X_start, X_end) world points, +axis order

    def project(self, X) -> np.ndarray:
        x = self.K @ (self.R @ np.asarray(X, float) + self.t)
        return x[:2] / x[2]

    def relative(self, X) -> dict:
        u, v = self.project(X)
        return {"x": float(u / self.size[0]), "y": float(v / self.size[1])}

    def vanishing_point(self, direction) -> np.ndarray:
        x = self.K @ self.R @ np.asarray(direction, float)
        return x[:2] / x[2]

    def image_plane(self, uv) -> dict:
        W, H = self.size
        half = max(W, H) / 2
        return {"x": float((uv[0] - W / 2) / half), "y": float(-(uv[1] - H / 2) / half)}

    def rel_of_px(self, uv) -> dict:
        return {"x": float(uv[0] / self.size[0]), "y": float(uv[1] / self.size[1])}


def camera(f=900.0, pp=(512.0, 384.0), size=(1024, 768), axes=(("x", 1), ("y", 1)), roll=0.15, distance=10.0,
           origin_px=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """K, R, t of a camera that sees fSpy's two axes recede (in front of it, as fSpy's solver assumes), the third
    axis recede too (three finite vanishing points), and the world origin at `origin_px`, `distance` in front
    (its depth)."""
    (d1, s1), (d2, s2) = axes
    w1, w2 = s1 * UNIT[d1], s2 * UNIT[d2]
    w3 = np.cross(w1, w2)
    forward = w1 + 0.8 * w2 - 0.7 * w3
    forward /= np.linalg.norm(forward)
    down = -w3 - (-w3 @ forward) * forward
    down /= np.linalg.norm(down)
    R = np.array([np.cross(down, forward), down, forward])  # rows: the camera's x, y, z axes in the world
    R = rotvec_to_matrix(np.array([0.0, 0.0, roll])) @ R
    K = np.array([[f, 0, pp[0]], [0, f, pp[1]], [0, 0, 1.0]])
    if origin_px is None:
        origin_px = (size[0] * 0.45, size[1] * 0.6)
    ray = np.linalg.solve(K, [origin_px[0], origin_px[1], 1.0])
    t = distance * ray  # the world origin, in camera coordinates, at depth `distance`
    return K, R, t


def _segment_state(scene: Scene, pairs, rng) -> dict:
    """fSpy's lineSegments of a vanishing point, each segment's two points in a random order (rng None: as given)."""
    out = []
    for A, B in pairs:
        pts = [scene.relative(A), scene.relative(B)]
        if rng is not None and rng.random() < 0.5:
            pts.reverse()
        out.append(pts)
    return {"lineSegments": out}


def make_state(scene: Scene, *, mode="2vp", pp_mode="Default", quad=False, reference=None, seed=0,
               sensor=(36.0, 24.0), stored=True, camera_data=None) -> dict:
    """fSpy's saved state for `scene` (see the module docstring).

    mode "2vp" or "1vp"; pp_mode "Default", "Manual", "FromThirdVanishingPoint";
    reference None or (axis letter, handle offsets along the axis in world units, anchor (u, v) in the
    reference plane): the 3D handles are anchor + h * axis;
    sensor: the sensor (mm) fSpy's 1-VP solve used, which gives the absolute focal length;
    camera_data: the state's cameraData as written (default: no preset, the custom sensor `sensor`), e.g. a
    preset's id alone, as fSpy writes a file whose preset fSpy looks up in its list.
    """
    rng = np.random.default_rng(seed)
    (d1, s1), (d2, s2) = scene.axes
    w1, w2 = s1 * UNIT[d1], s2 * UNIT[d2]
    w3 = np.cross(w1, w2)
    W, H = scene.size
    # Segments on the visible side of the origin: a box of the three axes' directions.
    corners = [np.array(c, float) for c in ((0, 0, 0), (0.0, 2.0, 0.5), (1.5, 0.0, 1.0), (0.8, 1.2, 0.0))]
    def along(w, base, length=1.6):
        return [(b, b + length * w) for b in base]
    if quad:
        A = np.array([0.2, 0.1, 0.0])
        pairs1 = [(A, A + 1.5 * w1), (A + 1.2 * w2, A + 1.2 * w2 + 1.5 * w1)]
    else:
        pairs1 = along(w1, [corners[0], corners[1]])
    pairs2 = along(w2, [corners[0], corners[2]])
    pairs3 = along(w3, [corners[1], corners[3]])
    scene.segments = {1: pairs1, 2: pairs2, 3: pairs3}
    f = scene.K[0, 0]
    half = max(W, H) / 2
    pp = scene.K[:2, 2]
    base = {
        "principalPoint": scene.rel_of_px(pp) if pp_mode != "Default" else {"x": 0.5, "y": 0.5},
        "origin": scene.relative(np.zeros(3)),
        "referenceDistanceAnchor": {"x": 0.5, "y": 0.6},
        # a quad's corners keep their order: fSpy joins them into the second vanishing point's segments
        "firstVanishingPoint": _segment_state(scene, pairs1, None if quad else rng),
        "referenceDistanceHandleOffsets": [0.1, 0.05],
    }
    settings = {
        "referenceDistanceAxis": None,
        "referenceDistance": 4,
        "referenceDistanceUnit": "Meters",
        "cameraData": camera_data if camera_data is not None else {
            "presetId": None, "presetData": None, "customSensorWidth": sensor[0], "customSensorHeight": sensor[1]},
        "firstVanishingPointAxis": AXIS_NAME[(d1, s1)],
        "secondVanishingPointAxis": AXIS_NAME[(d2, s2)],
    }
    v = {1: scene.vanishing_point(w1), 2: scene.vanishing_point(w2), 3: scene.vanishing_point(w3)}
    if reference is not None:
        axis, (h0, h1), anchor3d = reference
        e = UNIT[axis]
        A = np.asarray(anchor3d, float)
        assert abs(A @ e) < 1e-12, "the anchor lies in the plane through the origin perpendicular to the axis"
        a_rel = scene.relative(A)
        vp = scene.vanishing_point(e)
        a = np.array([a_rel["x"], a_rel["y"]])
        toward = np.array([vp[0] / W, vp[1] / H]) - a
        toward /= np.linalg.norm(toward)
        offsets = []
        for h in (h0, h1):
            r = scene.relative(A + h * e)
            offsets.append(float(np.dot(np.array([r["x"], r["y"]]) - a, toward)))
        base["referenceDistanceAnchor"] = a_rel
        base["referenceDistanceHandleOffsets"] = offsets
        settings["referenceDistanceAxis"] = AXIS_NAME[(axis, 1)]
        settings["referenceDistance"] = abs(h1 - h0)
    state = {
        "globalSettings": {"calibrationMode": "TwoVanishingPoints" if mode == "2vp" else "OneVanishingPoint",
                           "overlay3DGuide": "Box", "imageOpacity": 1},
        "calibrationSettingsBase": settings,
        "calibrationSettings1VP": {"principalPointMode": "Default" if pp_mode == "Default" else "Manual",
                                   "absoluteFocalLength": f / half * max(sensor) / 2},
        "calibrationSettings2VP": {"principalPointMode": pp_mode, "quadModeEnabled": quad},
        "controlPointsStateBase": base,
        "controlPointsState1VP": {"horizon": _horizon(scene, v[1], v[2])},
        "controlPointsState2VP": {
            "secondVanishingPoint": _segment_state(scene, pairs2, rng),
            "thirdVanishingPoint": _segment_state(scene, pairs3, rng),
        },
        "cameraParameters": stored_parameters(scene, v) if stored else None,
        "resultDisplaySettings": {},
    }
    return state


def _horizon(scene: Scene, v1, v2) -> list:
    """Two horizon control points (relative) whose direction is the true horizon's (v1 -> v2)."""
    W, H = scene.size
    c = np.array([W / 2, H / 2])
    d = (v2 - v1) / np.linalg.norm(v2 - v1)
    return [scene.rel_of_px(c - 0.2 * H * d), scene.rel_of_px(c + 0.2 * H * d)]


def stored_parameters(scene: Scene, v) -> dict:
    """fSpy's cameraParameters for the known camera."""
    W, H = scene.size
    half = max(W, H) / 2
    f = scene.K[0, 0]
    view = np.eye(4)
    view[:3, :3] = CV_TO_BLENDER @ scene.R
    view[:3, 3] = CV_TO_BLENDER @ scene.t
    (d1, s1), (d2, s2) = scene.axes
    w3 = np.cross(s1 * UNIT[d1], s2 * UNIT[d2])
    d3 = "xyz"[int(np.argmax(np.abs(w3)))]
    f_rel = f / half
    return {
        "principalPoint": scene.image_plane(scene.K[:2, 2]),
        "viewTransform": {"rows": view.tolist()},
        "cameraTransform": {"rows": np.linalg.inv(view).tolist()},
        "horizontalFieldOfView": 2 * math.atan(1 / f_rel),
        "verticalFieldOfView": 2 * math.atan((H / W) / f_rel),
        "vanishingPoints": [scene.image_plane(v[1]), scene.image_plane(v[2]), scene.image_plane(v[3])],
        "vanishingPointAxes": [AXIS_NAME[(d1, s1)], AXIS_NAME[(d2, s2)], AXIS_NAME[(d3, int(w3.sum()))]],
        "relativeFocalLength": f_rel,
        "imageWidth": W,
        "imageHeight": H,
    }


def fspy_file(scene: Scene, *, image=True, version=1, **kw) -> bytes:
    return pack(make_state(scene, **kw), png_bytes(*scene.size) if image else None, version=version)
