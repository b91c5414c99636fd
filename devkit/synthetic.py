"""Seeded synthetic scenes with known cameras and shapes.

Tests, benchmarks and the demo all build their ground truth here: a `Scene`
holds camera bodies (K), photos (poses) and shapes in a world frame of its
own; `Scene.project` marks the shapes in the photos (optionally with Gaussian
noise) and returns the Trapeze project together with the `Truth`, expressed
in the frames the file format prescribes (each group's first shape), so a
solver's result can be compared field by field.

Presets: `paper_simulation` (the paper's Fig. 3 setting), `box_scene`
(boxes standing on the ground, cameras around them), `house_scene` (a box
with a gable roof's ridge points, windows on a wall, a pole: points and faces).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from trapeze.core.base.conventions import BOX_LABELS
from trapeze.core.camera import Camera
from trapeze.core.solving.problem import group_structure
from trapeze.core.model.project_model import (POINT_LABEL, BOX_FACES, CameraBody, CoHemline, Face, Lines, Parallelepiped, Photo, Point,
                            Project, Trapezium)

_IJK = np.array([[int(c) for c in lab] for lab in BOX_LABELS], float)


def look_at(center, target, up=(0.0, 0.0, 1.0), roll_deg: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """camera_from_world (R, t) for a camera at `center` looking at `target` (OpenCV axes).

    `roll_deg` turns the camera about its optical axis. Held level (no roll),
    every horizontal vanishing line is horizontal in the image, a special
    position that makes some priors (zero skew with a box's right angles)
    carry no information; hand-held photos are never exactly level.
    """
    c, f = np.asarray(center, float), np.asarray(target, float) - np.asarray(center, float)
    f = f / np.linalg.norm(f)
    right = np.cross(f, up)
    right = right / np.linalg.norm(right)
    down = np.cross(f, right)
    R = np.vstack([right, down, f])
    if roll_deg:
        a = math.radians(roll_deg)
        R = np.array([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]]) @ R
    return R, -R @ c


def K_matrix(fu, fv=None, u0=0.0, v0=0.0, s=0.0) -> np.ndarray:
    fv = fu if fv is None else fv
    return np.array([[fu, s, u0], [0.0, fv, v0], [0.0, 0.0, 1.0]])


def box_edges(lengths, angles_deg) -> np.ndarray:
    """Edge vectors a, b, c (rows) in the box's own frame (the format's frame)."""
    La, Lb, Lc = lengths
    g, al, be = (math.radians(x) for x in angles_deg)  # ab, bc, ca
    cy = (math.cos(al) - math.cos(be) * math.cos(g)) / math.sin(g)
    cz = math.sqrt(1.0 - math.cos(be) ** 2 - cy**2)
    return np.array(
        [[La, 0.0, 0.0], [Lb * math.cos(g), Lb * math.sin(g), 0.0], [Lc * math.cos(be), Lc * cy, Lc * cz]]
    )


@dataclass
class SynBody:
    id: str
    K: np.ndarray
    size: tuple[int, int]
    priors: dict = field(default_factory=dict)  # CameraBody fields: skew, aspect, principal_point, focal_px
    implicit: bool = False
    #: the lens's true radial distortion (k1, k2): every mark is where it shows a point (None: a pinhole)
    lens: tuple[float, float] | None = None


@dataclass
class SynPhoto:
    id: str
    body: str
    R: np.ndarray
    t: np.ndarray


@dataclass
class SynShape:
    id: str
    kind: str
    points: np.ndarray  # corners in the scene's world (box: 8 x 3 in label order; trapezium: X1..X4)
    frame: tuple[np.ndarray, np.ndarray]  # (R, origin): shape frame -> world
    known: dict
    params: dict  # true lengths / angles / invariants
    corners: dict | None = None  # photo id -> which labels to mark (None: the visible ones)


@dataclass
class SynLines:
    id: str
    direction: object  # as the file gives it: "x" | "y" | "z" | {"shape", "edge"} | None
    d: np.ndarray  # the true unit direction in the scene's world
    segments: list  # (start, end) 3D points, end - start along +d
    photos: list | None = None  # the photos that mark it (None: every photo that sees a whole segment)


@dataclass
class SynPoint:
    id: str
    X: np.ndarray  # in the scene's world
    photos: list  # the photos that mark it
    known: bool = False  # its position is given (in the format's frame of its group)
    on: dict | None = None  # as the file gives it


@dataclass
class Truth:
    """Ground truth in the format's frames (see module docstring)."""

    K: dict[str, np.ndarray]  # photo id -> K
    R: dict[str, np.ndarray]
    t: dict[str, np.ndarray]
    corners: dict[str, np.ndarray]  # shape id -> corners (box: 8 x 3 label order)
    params: dict[str, dict]
    body_K: dict[str, np.ndarray]
    scale: dict[str, float]  # shape id -> factor from scene units to its group's units
    directions: dict[str, np.ndarray] = field(default_factory=dict)  # lines set id -> unit direction (group frame)
    points: dict[str, np.ndarray] = field(default_factory=dict)  # point id -> position (group frame)


class Scene:
    def __init__(self):
        self.bodies: list[SynBody] = []
        self.photos: list[SynPhoto] = []
        self.shapes: list[SynShape] = []
        self.line_sets: list[SynLines] = []
        self.points: list[SynPoint] = []
        self.faces: list[Face] = []

    # ----------------------------------------------------------------- building
    def add_body(self, id, K, size, implicit=False, lens=None, **priors) -> SynBody:
        """`lens`: the true radial (k1, k2) the marks go through (the prior `distortion` is among `priors`)."""
        b = SynBody(id=id, K=np.asarray(K, float), size=tuple(size), priors=priors, implicit=implicit,
                    lens=None if lens is None else tuple(map(float, lens)))
        self.bodies.append(b)
        return b

    def add_photo(self, id, body, R, t) -> SynPhoto:
        p = SynPhoto(id=id, body=body if isinstance(body, str) else body.id, R=np.asarray(R, float), t=np.asarray(t, float))
        self.photos.append(p)
        return p

    def add_box(self, id, lengths, angles_deg=(90, 90, 90), R=np.eye(3), origin=(0, 0, 0), known=None, corners=None):
        edges = box_edges(lengths, angles_deg)
        R = np.asarray(R, float)
        origin = np.asarray(origin, float)
        pts = origin + (_IJK @ edges) @ R.T
        if known is None:
            known = {"angles_deg": {"ab": angles_deg[0], "bc": angles_deg[1], "ca": angles_deg[2]}}
        params = {
            "lengths": dict(zip("abc", map(float, lengths))),
            "angles_deg": dict(zip(("ab", "bc", "ca"), map(float, angles_deg))),
        }
        s = SynShape(id, "parallelepiped", pts, (R, origin), known, params, corners)
        self.shapes.append(s)
        return s

    def add_cohemline(self, id, lengths, angles_deg=(90, 90, 90), r1=1.0, r2=1.0, R=np.eye(3), origin=(0, 0, 0), known=None):
        """Two trapezia sharing X1X2: edges a, b, c from X1 as a box's, X4 = X3 + r1 a, X6 = X5 + r2 a."""
        a, b, c = box_edges(lengths, angles_deg)
        R, origin = np.asarray(R, float), np.asarray(origin, float)
        local = np.array([0 * a, a, b, b + r1 * a, c, c + r2 * a])
        if known is None:
            known = {"r1": r1, "r2": r2, "angles_deg": {"ab": angles_deg[0], "bc": angles_deg[1], "ca": angles_deg[2]}}
        params = {
            "lengths": dict(zip("abc", map(float, lengths))),
            "angles_deg": dict(zip(("ab", "bc", "ca"), map(float, angles_deg))),
        }
        s = SynShape(id, "cohemline", origin + local @ R.T, (R, origin), known, params, None)
        self.shapes.append(s)
        return s

    def add_trapezium(self, id, origin, u, v, L, r, t, angle_deg, known=None, corners=None):
        """X1 = origin, X2 = X1 + L u, X3 = X1 + L t (cos u + sin v), X4 = X3 + r L u."""
        o, u, v = (np.asarray(x, float) for x in (origin, u, v))
        u = u / np.linalg.norm(u)
        v = v - (v @ u) * u
        v = v / np.linalg.norm(v)
        th = math.radians(angle_deg)
        X1, X2 = o, o + L * u
        X3 = o + L * t * (math.cos(th) * u + math.sin(th) * v)
        X4 = X3 + r * L * u
        if known is None:
            known = {"r": r}
        R = np.column_stack([u, np.cross(v, u), v])
        params = {"r": r, "t": t, "angle_deg": angle_deg, "length": L}
        s = SynShape(id, "trapezium", np.array([X1, X2, X3, X4]), (R, o), known, params, corners)
        self.shapes.append(s)
        return s

    def add_lines(self, id, direction, segments, photos=None) -> SynLines:
        """A lines set of 3D segments (start, end), all along one direction (end - start is +d)."""
        segs = [(np.asarray(a, float), np.asarray(b, float)) for a, b in segments]
        d = segs[0][1] - segs[0][0]
        ls = SynLines(id, direction, d / np.linalg.norm(d), segs, photos)
        self.line_sets.append(ls)
        return ls

    def add_point(self, id, X, photos, known=False, on=None) -> SynPoint:
        """A point at X marked in `photos`; `known`: its position is given; `on` as the file's field."""
        pt = SynPoint(id, np.asarray(X, float), list(photos), known, on)
        self.points.append(pt)
        return pt

    def add_face(self, id, points, planar=False) -> Face:
        face = Face(id=id, points=list(points), planar=planar)
        self.faces.append(face)
        return face

    def segment_seen(self, photo: SynPhoto, a, b, margin_px: float = 10.0, min_length_px: float = 40.0) -> bool:
        """Whether a whole segment is in front of the camera, inside the photo and long enough to mark."""
        P = np.array([a, b])
        if np.any((P @ photo.R.T + photo.t)[:, 2] <= 0.1):
            return False
        uv = self.pixels(photo, P)
        w, h = self.body(photo.body).size
        inside = uv.min() > margin_px and uv[:, 0].max() < w - margin_px and uv[:, 1].max() < h - margin_px
        return bool(inside and np.linalg.norm(uv[1] - uv[0]) >= min_length_px)

    def _line_marks(self, ls: SynLines, noise_px, rng) -> dict:
        """2 to 5 points along each segment a photo sees whole, from its start to its end (the sign rule)."""
        marks = {}
        for p in self.photos:
            if ls.photos is not None and p.id not in ls.photos:
                continue
            lines = []
            for a, b in ls.segments:
                if not self.segment_seen(p, a, b):
                    continue
                k = int(rng.integers(2, 6))
                s = np.clip(np.linspace(0.0, 1.0, k) + rng.uniform(-0.05, 0.05, k) * (np.arange(k) % (k - 1) != 0), 0, 1)
                uv = self.pixels(p, a + s[:, None] * (b - a))
                lines.append(uv + noise_px * rng.standard_normal(uv.shape))
            if lines:
                marks[p.id] = lines
        return marks

    # ----------------------------------------------------------------- viewing
    def body(self, id) -> SynBody:
        return next(b for b in self.bodies if b.id == id)

    def pixels(self, photo: SynPhoto, X: np.ndarray) -> np.ndarray:
        """Where the photo shows world points X: the pinhole projection, through the body's lens distortion."""
        body = self.body(photo.body)
        return Camera(body.K, photo.R, photo.t, *(body.lens or ())).project(X)

    def frames(self, photo: SynPhoto, points: np.ndarray, margin: float, shapes=None) -> bool:
        """Whether every point is in front of the camera and `margin` (a fraction of the width) inside the photo,
        and no box face that gets three or more marks is seen (nearly) edge-on."""
        w, h = self.body(photo.body).size
        x = points @ photo.R.T + photo.t
        if np.any(x[:, 2] <= 0.1):
            return False
        uv = self.pixels(photo, points)
        m = margin * w
        if not (uv.min() > m and uv[:, 0].max() < w - m and uv[:, 1].max() < h - m):
            return False
        shapes = self.shapes if shapes is None else shapes
        return all(self._faces_open(photo, s) for s in shapes if s.kind == "parallelepiped")

    def _faces_open(self, photo: SynPhoto, shape: SynShape, min_height_px: float = 6.0) -> bool:
        """Every face with three or more visible corners spans a triangle at least `min_height_px` high."""
        labels = set(self.visible_labels(photo, shape))
        uv = dict(zip(BOX_LABELS, self.pixels(photo, shape.points)))
        for face in BOX_FACES.values():
            present = [uv[lab] for lab in face if lab in labels]
            for i in range(len(present)):
                for j in range(i + 1, len(present)):
                    for k in range(j + 1, len(present)):
                        p, q, r = present[i], present[j], present[k]
                        area2 = abs((q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0]))
                        longest = max(np.linalg.norm(q - p), np.linalg.norm(r - q), np.linalg.norm(p - r))
                        if area2 / longest < min_height_px:
                            return False
        return True

    def visible_labels(self, photo: SynPhoto, shape: SynShape) -> list[str]:
        """Box corners on at least one face turned towards the camera."""
        C = -photo.R.T @ photo.t
        centre = shape.points.mean(axis=0)
        vis = set()
        pts = dict(zip(BOX_LABELS, shape.points))
        for face in BOX_FACES.values():
            P = np.array([pts[lab] for lab in face])
            n = np.cross(P[1] - P[0], P[3] - P[0])
            if n @ (P.mean(axis=0) - centre) < 0:
                n = -n
            if n @ (C - P.mean(axis=0)) > 0:
                vis.update(face)
        return [lab for lab in BOX_LABELS if lab in vis]

    def project(self, noise_px: float = 0.0, rng=None, visible_only=True, margin=1.0) -> tuple[Project, Truth]:
        rng = np.random.default_rng(rng)
        cams = [
            CameraBody(id=b.id, implicit=b.implicit, **{k: v for k, v in b.priors.items()}) for b in self.bodies
        ]
        photos = [Photo(id=p.id, size=self.body(p.body).size, camera=p.body) for p in self.photos]
        shapes = []
        for s in self.shapes:
            marks = {}
            for p in self.photos:
                if s.corners is not None and p.id not in s.corners:
                    continue
                x = p.R @ (s.points.mean(axis=0)) + p.t
                if x[2] <= 0:
                    continue
                if s.kind == "parallelepiped":
                    labels = (s.corners or {}).get(p.id) or (self.visible_labels(p, s) if visible_only else BOX_LABELS)
                    idx = [BOX_LABELS.index(lab) for lab in labels]
                else:
                    idx = list(range(len(s.points)))
                    labels = [f"X{i + 1}" for i in idx]
                uv = self.pixels(p, s.points[idx])
                uv = uv + noise_px * rng.standard_normal(uv.shape)
                w, h = self.body(p.body).size
                if np.any(uv < margin) or np.any(uv[:, 0] > w - margin) or np.any(uv[:, 1] > h - margin):
                    raise ValueError(f"synthetic scene: shape {s.id} leaves photo {p.id}; move the camera")
                marks[p.id] = {lab: uv[i] for i, lab in enumerate(labels)}
            if s.kind == "parallelepiped":
                k = s.known
                shape = Parallelepiped(
                    id=s.id,
                    angles_deg=dict(k.get("angles_deg", {})),
                    lengths=dict(k.get("lengths", {})),
                    ratios=dict(k.get("ratios", {})),
                    marks=marks,
                )
            elif s.kind == "cohemline":
                k = s.known
                shape = CoHemline(
                    id=s.id,
                    r1=k.get("r1"),
                    r2=k.get("r2"),
                    angles_deg=dict(k.get("angles_deg", {})),
                    lengths=dict(k.get("lengths", {})),
                    ratios=dict(k.get("ratios", {})),
                    marks=marks,
                )
            else:
                k = s.known
                shape = Trapezium(
                    id=s.id,
                    r=k.get("r"),
                    angle_deg=k.get("angle_deg"),
                    t=k.get("t"),
                    isosceles=bool(k.get("isosceles", False)),
                    length=k.get("length"),
                    marks=marks,
                )
            shapes.append(shape)
        for ls in self.line_sets:
            shapes.append(Lines(id=ls.id, direction=ls.direction, marks=self._line_marks(ls, noise_px, rng)))
        by_id = {p.id: p for p in self.photos}
        for sp in self.points:
            marks = {}
            for pid in sp.photos:
                uv = self.pixels(by_id[pid], sp.X[None])[0] + noise_px * rng.standard_normal(2)
                marks[pid] = {POINT_LABEL: uv}
            shapes.append(Point(id=sp.id, on=sp.on, marks=marks))
        shapes += [Face(id=f.id, points=list(f.points), planar=f.planar) for f in self.faces]
        project = Project(photos=photos, cameras=cams, shapes=shapes)
        truth = self._truth(project)
        for sp, shape in zip(self.points, [s for s in shapes if s.kind == "point"]):
            if sp.known:
                shape.position = truth.points[sp.id].copy()
        return project, truth

    def _truth(self, project: Project) -> Truth:
        """Cameras and corners in each group's frame (the format's rule)."""
        links = [(pid, s.id) for s in project.shapes if s.kind != "point" for pid in s.marks]
        groups = group_structure(project, links)[0]
        shape_by_id = {s.id: s for s in self.shapes}
        photo_by_id = {p.id: p for p in self.photos}
        truth = Truth(K={}, R={}, t={}, corners={}, params={}, body_K={b.id: b.K for b in self.bodies}, scale={})
        lines_by_id = {ls.id: ls for ls in self.line_sets}
        for g in groups:
            if not g.shapes:  # lines only: the axes are the sets' x, y, z, the origin the first photo's centre
                Rf, of, k = self._lines_frame([lines_by_id[s.id] for s in g.lines]), None, 1.0
                sp = photo_by_id[g.photos[0].id]
                of = -sp.R.T @ sp.t
                for p in g.photos:
                    sp = photo_by_id[p.id]
                    truth.K[p.id] = self.body(sp.body).K
                    truth.R[p.id] = sp.R @ Rf
                    truth.t[p.id] = sp.R @ of + sp.t
                for s in g.lines:
                    truth.directions[s.id] = Rf.T @ lines_by_id[s.id].d
                continue
            for s in g.lines:
                truth.directions[s.id] = first_frame_R(shape_by_id[g.shapes[0].id]).T @ lines_by_id[s.id].d
            first = shape_by_id[g.shapes[0].id]
            Rf, of = first.frame
            known_len = any(
                shape_by_id[s.id].known.get("length" if shape_by_id[s.id].kind == "trapezium" else "lengths")
                for s in g.shapes
            )
            if known_len:
                k = 1.0
            elif "lengths" in first.params:
                k = 1.0 / first.params["lengths"]["a"]
            else:
                k = 1.0 / first.params["length"]
            for p in g.photos:
                sp = photo_by_id[p.id]
                truth.K[p.id] = self.body(sp.body).K
                truth.R[p.id] = sp.R @ Rf
                truth.t[p.id] = k * (sp.R @ of + sp.t)
            photo_ids = {p.id for p in g.photos}
            for sp in self.points:
                if sp.photos and sp.photos[0] in photo_ids or not sp.photos and g.index == 0:
                    truth.points[sp.id] = k * (sp.X - of) @ Rf
            for s in g.shapes:
                ss = shape_by_id[s.id]
                truth.corners[s.id] = k * (ss.points - of) @ Rf
                truth.scale[s.id] = k
                prm = {key: (dict(val) if isinstance(val, dict) else val) for key, val in ss.params.items()}
                if "lengths" in prm:
                    prm["lengths"] = {n: k * v for n, v in prm["lengths"].items()}
                else:
                    prm["length"] = k * prm["length"]
                truth.params[s.id] = prm
        return truth

    @staticmethod
    def _lines_frame(sets: list[SynLines]) -> np.ndarray:
        """World axes (columns, scene frame) of a group of lines sets: x, y, z as marked, the third by the
        right-hand rule from the first two."""
        axes = {}
        for ls in sets:
            if isinstance(ls.direction, str):
                axes.setdefault(ls.direction, ls.d)
        names = [a for a in "xyz" if a in axes][:2]
        if len(names) < 2:  # the lines fix no frame (the solver refuses): the scene's own axes
            return np.eye(3)
        i, j = ("xyz".index(n) for n in names)
        cols = [None, None, None]
        cols[i], cols[j] = axes[names[0]], axes[names[1]]
        k = 3 - i - j
        cols[k] = np.cross(cols[(k + 1) % 3], cols[(k + 2) % 3])
        return np.column_stack(cols)


def first_frame_R(shape: SynShape) -> np.ndarray:
    return shape.frame[0]


# --------------------------------------------------------------------------- presets


def random_rotation(rng) -> np.ndarray:
    q = rng.standard_normal(4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def orbit_camera(rng, target, distance, azimuth_deg=None, elevation_deg=None, jitter=0.1):
    az = math.radians(rng.uniform(0, 360) if azimuth_deg is None else azimuth_deg)
    el = math.radians(rng.uniform(15, 40) if elevation_deg is None else elevation_deg)
    target = np.asarray(target, float)
    C = target + distance * np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    aim = target + jitter * distance * rng.uniform(-0.1, 0.1, 3)
    return look_at(C, aim, roll_deg=rng.uniform(-8.0, 8.0))


def box_scene(
    seed: int,
    n_photos: int = 1,
    n_boxes: int = 1,
    size=(1024, 768),
    K=None,
    priors=None,
    shared_body: bool = True,
    known=None,
    distance: float = 4.0,
    spread: float = 3.0,
) -> Scene:
    """Boxes standing on the ground (edge c up), cameras orbiting them.

    Each camera is placed so that every box is in the picture with a margin
    (retrying the random pose). Box `i` has random lengths 0.6-1.6 and a random
    heading; cuboids unless `known` says otherwise.
    """
    rng = np.random.default_rng(seed)
    w, h = size
    K = K_matrix(1.1 * max(w, h), u0=w / 2, v0=h / 2) if K is None else np.asarray(K, float)
    priors = {"principal_point": None} if priors is None else priors
    scene = Scene()
    if shared_body:
        scene.add_body("cam", K, size, **priors)
    centres = []
    for i in range(n_boxes):
        for _ in range(100):
            c = rng.uniform(-spread / 2, spread / 2, 2) if n_boxes > 1 else np.zeros(2)
            if all(np.linalg.norm(c - d) > 1.6 for d in centres):
                break
        centres.append(c)
        lengths = rng.uniform(0.6, 1.6, 3)
        yaw = rng.uniform(0, 2 * np.pi)
        R = np.array([[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1]])
        origin = np.array([c[0], c[1], 0.0]) - R @ np.array([lengths[0] / 2, lengths[1] / 2, 0])
        scene.add_box(f"box{i}", lengths, R=R, origin=origin, known=known)
    target = np.array([0.0, 0.0, 0.5])
    for j in range(n_photos):
        body = "cam" if shared_body else f"cam{j}"
        if not shared_body:
            scene.add_body(body, K, size, **priors)
        for _ in range(200):
            R, t = orbit_camera(rng, target, distance * (1 + 0.3 * max(0, n_boxes - 1) ** 0.5) * rng.uniform(0.9, 1.2))
            photo = SynPhoto(f"photo{j}", body, R, t)
            if scene.frames(photo, np.vstack([s.points for s in scene.shapes]), 0.04):
                break
        else:
            raise ValueError("box_scene: could not place a camera that sees every box; lower spread")
        scene.photos.append(photo)
    return scene


#: The house of `house_scene`: a 6 x 4 x 3 box (a along x, b along y, c up), ridge 1.5 above its top.
HOUSE_LENGTHS = (6.0, 4.0, 3.0)
HOUSE_RIDGE = ((0.0, 2.0, 4.5), (6.0, 2.0, 4.5))
#: Window corners on the wall y = 0 (face j0), in order round the window.
HOUSE_WINDOW = ((1.0, 0.0, 1.2), (2.2, 0.0, 1.2), (2.2, 0.0, 2.2), (1.0, 0.0, 2.2))
#: A pole standing on the ground (face k0's plane) in front of the house: its foot and top.
HOUSE_POLE = ((7.5, -2.0, 0.0), (7.5, -2.0, 4.0))


def house_scene(seed: int, size=(1024, 768), n_photos: int = 3, planar_roof: bool = True, gable: bool = False) -> Scene:
    """A house: a cuboid (known a = 6, right angles), a gable roof's two ridge points seen in every photo,
    four window corners on the front wall (on face j0) and a pole (foot on the ground, top above it along z)
    seen in the first photo only. Faces: the two roof slopes (the south one planar, when asked; both, meeting
    at the ridge, with `gable`), the two gables, the window. Cameras in front of the house, above it, within
    about 60 degrees of each other."""
    rng = np.random.default_rng(seed)
    w, h = size
    K = K_matrix(1.0 * max(w, h), u0=w / 2, v0=h / 2)
    scene = Scene()
    scene.add_body("cam", K, size, principal_point="center")
    known = {"angles_deg": {"ab": 90.0, "bc": 90.0, "ca": 90.0}, "lengths": {"a": HOUSE_LENGTHS[0]}}
    scene.add_box("house", HOUSE_LENGTHS, known=known)
    everything = np.vstack([scene.shapes[0].points, HOUSE_RIDGE, HOUSE_WINDOW, HOUSE_POLE])
    target = np.array([3.0, 1.0, 2.0])
    for j in range(n_photos):
        for _ in range(200):
            az = -90.0 + (j - (n_photos - 1) / 2) * 28.0 + rng.uniform(-6, 6)
            R, t = orbit_camera(rng, target, rng.uniform(14.0, 17.0), azimuth_deg=az, elevation_deg=rng.uniform(18, 32))
            photo = SynPhoto(f"photo{j}", "cam", R, t)
            if scene.frames(photo, everything, 0.04):
                break
        else:
            raise ValueError("house_scene: no camera sees the whole house")
        scene.photos.append(photo)
    every = [p.id for p in scene.photos]
    scene.add_point("ridge_w", HOUSE_RIDGE[0], every)
    scene.add_point("ridge_e", HOUSE_RIDGE[1], every)
    for i, X in enumerate(HOUSE_WINDOW):
        scene.add_point(f"window{i + 1}", X, every[:1], on={"shape": "house", "face": "j0"})
    scene.add_point("pole_foot", HOUSE_POLE[0], every[:1], on={"shape": "house", "face": "k0"})
    scene.add_point("pole_top", HOUSE_POLE[1], every[:1], on={"point": "pole_foot", "direction": "z"})
    scene.add_face("roof_s", ["house:001", "house:101", "ridge_e", "ridge_w"], planar=planar_roof)
    scene.add_face("roof_n", ["house:111", "house:011", "ridge_w", "ridge_e"], planar=gable)
    scene.add_face("gable_w", ["house:011", "house:001", "ridge_w"])
    scene.add_face("gable_e", ["house:101", "house:111", "ridge_e"])
    scene.add_face("window", [f"window{i + 1}" for i in range(4)])
    return scene


def paper_simulation(seed: int) -> Scene:
    """The paper's Fig. 3 setting.

    K = (1000, 1000, 0, 512, 384), 1024 x 768; a parallelepiped (cuboid), with
    two random right trapezia on each of two adjacent faces, about 100-150 px
    on the image; prior: zero skew only (aspect and principal point unknown).
    """
    rng = np.random.default_rng(seed)
    K = K_matrix(1000.0, 1000.0, 512.0, 384.0)
    for _ in range(1000):
        scene = Scene()
        scene.add_body("cam", K, (1024, 768), skew=0.0, aspect=None, principal_point=None)
        L = rng.uniform(1.5, 2.5, 3)
        yaw = rng.uniform(0, 2 * np.pi)
        Rb = np.array([[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1]])
        origin = -Rb @ (L / 2)
        ex, ey, ez = Rb[:, 0], Rb[:, 1], Rb[:, 2]
        faces = [(origin, ex, ez, L[0], L[2]), (origin, ey, ez, L[1], L[2])]  # two adjacent faces
        n = 0
        for fo, u, v, lu, lv in faces:
            for _k in range(2):
                # A random in-plane direction, or all trapezia of a face would
                # give the same right-angle equation.
                phi = rng.uniform(0, 2 * np.pi)
                uu, vv = math.cos(phi) * u + math.sin(phi) * v, -math.sin(phi) * u + math.cos(phi) * v
                Lx = rng.uniform(0.4, 0.55) * min(lu, lv)  # 100-150 px in the image, as in the paper
                r = rng.uniform(0.5, 1.5)
                height = rng.uniform(0.7, 1.0) * Lx
                centre = fo + rng.uniform(0.4, 0.6) * lu * u + rng.uniform(0.4, 0.6) * lv * v
                X1 = centre - 0.5 * Lx * uu - 0.5 * height * vv
                scene.add_trapezium(f"trap{n}", X1, uu, vv, Lx, r, height / Lx, 90.0, known={"r": r, "angle_deg": 90})
                n += 1
        d = rng.uniform(7, 9)
        R, t = orbit_camera(rng, np.zeros(3), d, azimuth_deg=math.degrees(yaw) + rng.uniform(-80, -10) + 225, elevation_deg=rng.uniform(10, 35), jitter=0.05)
        photo = SynPhoto("photo0", "cam", R, t)
        uv = np.vstack([scene.pixels(photo, s.points) for s in scene.shapes])
        x = np.vstack([s.points for s in scene.shapes]) @ R.T + t
        if np.all(x[:, 2] > 0) and uv[:, 0].min() > 20 and uv[:, 0].max() < 1004 and uv[:, 1].min() > 20 and uv[:, 1].max() < 748:
            sizes = [np.ptp(scene.pixels(photo, s.points), axis=0).max() for s in scene.shapes]
            if min(sizes) > 90:
                scene.photos.append(photo)
                return scene
    raise ValueError("paper_simulation: no valid view found")


def facade_scene(
    seed: int,
    n_photos: int = 1,
    shapes=(("rect", dict(r=1.0, t=0.7, angle_deg=90.0), {"r": 1.0, "angle_deg": 90}),),
    size=(1024, 768),
    K=None,
    priors=None,
    shared_body: bool = True,
    distance: float = 3.5,
    max_angle_deg: float = 55.0,
) -> Scene:
    """Planar shapes on a facade (the XZ plane, +Z up), cameras in front of it.

    `shapes` holds (id, dict(r, t, angle_deg), known) per trapezium; each is
    placed at a random spot of the facade with a random in-plane heading, side
    X1X2 about 1 unit long. Cameras look at the facade from angles up to
    `max_angle_deg` off its normal (a rectangle seen head-on says nothing about
    the focal length).
    """
    rng = np.random.default_rng(seed)
    w, h = size
    K = K_matrix(1.1 * max(w, h), u0=w / 2, v0=h / 2) if K is None else np.asarray(K, float)
    priors = {"principal_point": "center"} if priors is None else priors
    scene = Scene()
    if shared_body:
        scene.add_body("cam", K, size, **priors)
    n = len(shapes)
    for i, (sid, prm, known) in enumerate(shapes):
        phi = rng.uniform(-0.4, 0.4)
        u = np.array([math.cos(phi), 0.0, math.sin(phi)])
        v = np.array([-math.sin(phi), 0.0, math.cos(phi)])
        x0 = (i - (n - 1) / 2) * 1.5 + rng.uniform(-0.1, 0.1)
        origin = np.array([x0 - 0.5, 0.0, rng.uniform(-0.6, -0.2)])
        scene.add_trapezium(sid, origin, u, v, 1.0, prm["r"], prm["t"], prm["angle_deg"], known=known)
    target = np.array([0.0, 0.0, 0.0])
    for j in range(n_photos):
        body = "cam" if shared_body else f"cam{j}"
        if not shared_body:
            scene.add_body(body, K, size, **priors)
        for _ in range(500):
            off = math.radians(rng.uniform(20, max_angle_deg))
            az = rng.uniform(0, 2 * np.pi)
            d = distance * (1 + 0.25 * (n - 1)) * rng.uniform(0.9, 1.2)
            direction = np.array([math.sin(off) * math.cos(az), -math.cos(off), math.sin(off) * math.sin(az)])
            R, t = look_at(target + d * direction, target + rng.uniform(-0.1, 0.1, 3), roll_deg=rng.uniform(-8.0, 8.0))
            photo = SynPhoto(f"photo{j}", body, R, t)
            if scene.frames(photo, np.vstack([s.points for s in scene.shapes]), 0.04):
                scene.photos.append(photo)
                break
        else:
            raise ValueError("facade_scene: no camera sees every shape")
    return scene


def street_scene(seed: int, n_photos: int = 20, n_boxes: int = 10, size=(1024, 768), K=None, priors=None,
                 per_photo: int = 2) -> Scene:
    """Boxes in a row along +X, each photo seeing `per_photo` neighbouring boxes.

    Photo j looks at boxes k .. k + per_photo - 1 with k running along the
    street, so every box is seen in several photos and the whole scene is one
    group: the scaling test of the solver (hundreds of photos, one body).
    """
    rng = np.random.default_rng(seed)
    w, h = size
    K = K_matrix(1.0 * max(w, h), u0=w / 2, v0=h / 2) if K is None else np.asarray(K, float)
    priors = {"principal_point": "center"} if priors is None else priors
    scene = Scene()
    scene.add_body("cam", K, size, **priors)
    spacing = 2.5
    for i in range(n_boxes):
        lengths = rng.uniform(0.8, 1.4, 3)
        yaw = rng.uniform(-0.3, 0.3)
        R = np.array([[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1]])
        origin = np.array([i * spacing, 0.0, 0.0]) - R @ np.array([lengths[0] / 2, lengths[1] / 2, 0])
        scene.add_box(f"box{i}", lengths, R=R, origin=origin, corners={})
    per_photo = min(per_photo, n_boxes)
    for j in range(n_photos):
        k = int(round(j * (n_boxes - per_photo) / max(1, n_photos - 1)))
        seen = scene.shapes[k : k + per_photo]
        pts = np.vstack([s.points for s in seen])
        target = pts.mean(axis=0)
        for _ in range(500):
            az = math.radians(rng.uniform(-150, -30))
            el = math.radians(rng.uniform(15, 35))
            d = (2.2 + 1.6 * per_photo) * rng.uniform(0.95, 1.15)
            C = target + d * np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
            R, t = look_at(C, target, roll_deg=rng.uniform(-8.0, 8.0))
            photo = SynPhoto(f"photo{j}", "cam", R, t)
            if scene.frames(photo, pts, 0.03, shapes=seen):
                break
        else:
            raise ValueError("street_scene: could not frame the boxes")
        scene.photos.append(photo)
        for s in seen:
            s.corners[photo.id] = None
    return scene


def lines_scene(seed: int, counts: dict, n_photos: int = 1, K=None, size=(1024, 768), priors=None, box: bool = False,
                distance: float = 7.0) -> Scene:
    """Lines of the world axes (and of other directions) seen by photos of one body, optionally with a box.

    `counts` maps a set's direction to how many lines it has: "x", "y", "z", None (a random direction of its
    own; the set is named "free") or an edge name "a", "b", "c" of the box (which `box` adds, at the origin,
    axes along x, y, z, first in the file so it fixes the frame). Every photo sees every line whole.
    """
    rng = np.random.default_rng(seed)
    K = K_matrix(1000.0, u0=size[0] / 2, v0=size[1] / 2) if K is None else K
    sc = Scene()
    sc.add_body("cam", K, size, **(priors or {}))
    for j in range(n_photos):
        R, t = orbit_camera(rng, (0.0, 0.0, 0.3), distance, azimuth_deg=200.0 + 35.0 * j + rng.uniform(-10, 10))
        sc.add_photo(f"p{j}", "cam", R, t)
    if box:
        sc.add_box("box", (1.2, 0.9, 0.7), origin=(-0.6, -0.45, 0.0))
    free = rng.standard_normal(3)
    free /= np.linalg.norm(free)
    for key, n in counts.items():
        if key in ("x", "y", "z"):
            d, direction, sid = np.eye(3)["xyz".index(key)], key, f"lines_{key}"
        elif key is None:
            d, direction, sid = free, None, "free"
        else:
            d, direction, sid = np.eye(3)["abc".index(key)], {"shape": "box", "edge": key}, f"edge_{key}"
        segments = []
        for _ in range(max(500, 20 * n)):
            if len(segments) == n:
                break
            c = rng.uniform(-1.5, 1.5, 3) + np.array([0.0, 0.0, 0.5])
            L = rng.uniform(0.8, 1.6)
            a, b = c - 0.5 * L * d, c + 0.5 * L * d
            if all(sc.segment_seen(p, a, b) for p in sc.photos):
                segments.append((a, b))
        if len(segments) < n:
            raise ValueError(f"lines_scene: only {len(segments)} of {n} lines of {key!r} fit every photo")
        sc.add_lines(sid, direction, segments)
    return sc
