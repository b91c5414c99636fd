"""Which photo sees which face of which mesh, and which photo textures it (numpy only).

Which photo textures a face (:func:`assign_faces`)
--------------------------------------------------
Each face is sampled on an ``n x n`` grid. For each photo (camera centre C),
a sample counts as *seen* when the face is turned towards C, the sample is in
front of the camera and inside the image, and the segment from C to it
crosses no face of another shape of the same group (shapes of one group share
a frame; a photo never textures another group's shapes). Samples of a box face
that lie inside another box of the group, or touch it (within
``CONTACT_TOLERANCE`` of its shortest edge), are seen from nowhere and left
out altogether: a frieze whose box reaches into the wall it hangs on is judged
by its part outside the wall, not called hidden by the wall. From those samples:

- ``area_px``: the image area (pixels^2) the seen part covers, the sum over
  samples of ``w_s fu fv |n . (X_s - C)| / z_s^3`` (the projection's area
  element on the face's plane: closer and more frontal is larger);
- ``cos``: the cosine between the face normal and the direction to C at the
  face centre (frontal is 1, grazing 0);
- ``hidden``: the fraction of the face's in-frame area that another shape
  hides from C.

``score = area_px * cos * exp(-40 hidden)``; the face takes the usable photo
(one whose image could be loaded) of highest score among those that see at
least ``min_area_px`` of it, hide at most half of it and are not more than
about 87 degrees off its normal; none (the neutral material) when no photo
qualifies. The exponential makes a photo that sees a face partly through
another shape lose to one that sees it whole unless the first is far better
(1 % hidden costs a third of the score, 5 % six sevenths): a face textured
from a photo in which it is partly hidden shows the hiding shape painted on
it. Hidden slivers are found by the sampling (16 x 16 by default, so down
to about a 250th of a face). Parts of a face
outside the chosen photo's frame stay neutral (per pixel, in the material).

What it costs
-------------
Per photo, a few vector operations over every face of its group tell the
faces it cannot see (turned away, behind it, beyond a side of its frame) from
the few it may; only those are projected, and each of their samples is tested
only against the triangles whose image box holds its pixel and which reach
nearer than it (a triangle reaching behind the camera is boxed by its part in
front of it; the triangles of a face beyond the frame hide nothing in it), all
of one photo's (sample, triangle) pairs in one ray test. So the time grows
with what each photo shows, not with photos x faces x triangles (about
linearly in the photos of a street: docs/benchmarks.md). The culling is exact
geometry: tests/test_texturing.py keeps the every-face, every-triangle
algorithm it replaced and checks that the scores and the choices agree.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from ..base.conventions import PIXEL_CENTRE
from ..camera.camera import Camera
from .meshes import Mesh, polygon_normal


#: How hard a photo that sees a face partly through another shape is marked down:
#: its score is multiplied by ``exp(-HIDDEN_PENALTY * hidden)`` (1 % hidden: x 0.67,
#: 5 %: x 0.14, 10 %: x 0.02).
HIDDEN_PENALTY = 40.0

#: A box face's point closer to another box than this fraction of that box's shortest edge (or inside
#: it) is in contact with it: no photo can see it, so it is left out of the face's visible area and
#: of its hidden fraction (solved boxes that rest on each other touch only up to the solve's error).
CONTACT_TOLERANCE = 0.01


# --------------------------------------------------------------------------- views


@dataclass
class View:
    """A solved photo: intrinsics K, pose (R, t), image ``size = (W, H)``.

    ``usable`` is False for a photo whose image could not be loaded: it is
    still an occluder-free viewpoint, but it textures nothing.
    """

    id: str
    K: np.ndarray
    R: np.ndarray
    t: np.ndarray
    size: tuple[int, int]
    group: int = 0
    usable: bool = True

    @cached_property
    def camera(self) -> Camera:
        """The photo's camera as the scene sees it: a pinhole (a build textures from undistorted copies)."""
        return Camera(self.K, self.R, self.t, size=tuple(self.size))

    @property
    def center(self) -> np.ndarray:
        return self.camera.centre

    def project(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(pixels ... x 2, depth z ...) of world points ``X`` (... x 3)."""
        return self.camera.project_pinhole_with_depth(X)


def views_from_result(result, project, usable=None) -> list[View]:
    """A :class:`View` for every solved photo (``usable``: photo id -> bool, default all)."""
    out = []
    for p in project.photos:
        pr = result.photos.get(p.id)
        if pr is None:
            continue
        ok = True if usable is None else bool(usable.get(p.id, False))
        out.append(View(p.id, np.asarray(pr.K, float), np.asarray(pr.R, float), np.asarray(pr.t, float),
                        tuple(p.size), group=int(getattr(pr, "group", 0)), usable=ok))
    return out


# --------------------------------------------------------------------------- sampling and rays


def quad_samples(P: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Points (n*n x 3) at the cell centres of a bilinear n x n grid on quad P (4 x 3, cyclic),
    and the area each stands for (n*n,; they sum to the quad's area for a planar quad)."""
    X, w = _quads_samples(np.asarray(P, float)[None], n)
    return X[0], w[0]


def _quads_samples(P: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`quad_samples` of many quads P (Q x 4 x 3) at once: (Q x n*n x 3, Q x n*n)."""
    g = (np.arange(n) + 0.5) / n
    u, v = np.meshgrid(g, g, indexing="ij")
    u, v = u.ravel()[None, :, None], v.ravel()[None, :, None]
    P0, P1, P2, P3 = (P[:, None, k] for k in range(4))
    X = (1 - u) * (1 - v) * P0 + u * (1 - v) * P1 + u * v * P2 + (1 - u) * v * P3
    du = (1 - v) * (P1 - P0) + v * (P2 - P3)
    dv = (1 - u) * (P3 - P0) + u * (P2 - P1)
    w = np.linalg.norm(_cross(du, dv), axis=-1) / (n * n)
    return X, w


def mesh_triangles(meshes) -> tuple[np.ndarray, np.ndarray]:
    """All faces as triangles (T x 3 x 3, fan from the first vertex) and the mesh index of each."""
    tris, owner = [], []
    for m_i, m in enumerate(meshes):
        for f in m.faces:
            P = m.vertices[list(f)]
            for k in range(1, len(f) - 1):
                tris.append([P[0], P[k], P[k + 1]])
                owner.append(m_i)
    if not tris:
        return np.zeros((0, 3, 3)), np.zeros(0, int)
    return np.array(tris, float), np.array(owner, int)


def _cross(a, b):
    """``np.cross(a, b)`` over the last axis (length 3), broadcast: the same products and differences,
    without np.cross's axis bookkeeping, which costs more than the arithmetic on the small arrays here."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def _ray_triangle_chunks(origin, directions, tri):
    """Möller-Trumbore for rays ``origin + s d`` against triangles, in chunks of rays.

    Yields (first ray index, d, hit mask, s) per chunk; ``hit`` (p x T) says the
    ray crosses the triangle's interior, ``s`` (p x T) where along the ray.
    Chunks keep the p x T arrays small.
    """
    e1 = tri[:, 1] - tri[:, 0]  # T x 3
    e2 = tri[:, 2] - tri[:, 0]
    s0 = origin - tri[:, 0]  # T x 3
    q = _cross(s0, e1)  # T x 3 (independent of the ray)
    step = max(1, 200_000 // len(tri))
    for lo in range(0, len(directions), step):
        d = directions[lo:lo + step]  # p x 3
        pvec = _cross(d[:, None, :], e2[None, :, :])  # p x T x 3
        det = np.einsum("ptk,tk->pt", pvec, e1)
        ok = np.abs(det) > 1e-14
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = np.where(ok, 1.0 / det, 0.0)
            u = np.einsum("ptk,tk->pt", pvec, s0) * inv
            v = np.einsum("pk,tk->pt", d, q) * inv
            tt = np.einsum("tk,tk->t", e2, q)[None, :] * inv
        yield lo, d, ok & (u >= 0) & (v >= 0) & (u + v <= 1), tt


def _dot(a, b):
    """Row-wise dot products of two (N, 3) arrays."""
    return a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1] + a[:, 2] * b[:, 2]


#: A segment from a camera to a point meets a triangle at parameter s from 0 (the camera) to 1 (the
#: point) when ``RAY_T_MIN < s < RAY_T_MAX``: just under 1, so that a point is hidden neither by its own
#: face nor by a coplanar shape lying on it (a window on a wall).
RAY_T_MIN, RAY_T_MAX = 1e-6, 1.0 - 1e-4

#: (segment, triangle) pairs tested at once by :func:`segment_pair_hits` (bounds its temporary arrays)
PAIR_CHUNK = 200_000


def segment_pair_hits(origin, targets, triangles, pair_target, pair_tri, t_max=RAY_T_MAX,
                      t_min=RAY_T_MIN) -> np.ndarray:
    """For listed pairs (segment ``origin + s (targets[i] - origin)``, triangle ``triangles[j]``):
    does the triangle cross the segment at ``t_min < s < t_max``? (pairs,) bool. Möller-Trumbore
    on the pairs themselves, so a caller tests each target only against the triangles that may hide
    it (for :func:`face_views`, those whose image box meets the face's) with one call for many faces.
    """
    O = np.asarray(origin, float)
    Tp = np.asarray(targets, float).reshape(-1, 3)
    tri = np.asarray(triangles, float).reshape(-1, 3, 3)
    pair_target = np.asarray(pair_target, int)
    pair_tri = np.asarray(pair_tri, int)
    hit = np.zeros(len(pair_target), bool)
    if len(hit) == 0:
        return hit
    e1 = tri[:, 1] - tri[:, 0]  # T x 3
    e2 = tri[:, 2] - tri[:, 0]
    s0 = O - tri[:, 0]
    q = _cross(s0, e1)  # T x 3, independent of the segment
    e2q = _dot(e2, q)
    for lo in range(0, len(hit), PAIR_CHUNK):
        r, t = pair_target[lo:lo + PAIR_CHUNK], pair_tri[lo:lo + PAIR_CHUNK]
        d = Tp[r] - O
        pvec = _cross(d, e2[t])
        det = _dot(pvec, e1[t])
        ok = np.abs(det) > 1e-14
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = np.where(ok, 1.0 / det, 0.0)
            u = _dot(pvec, s0[t]) * inv
            v = _dot(d, q[t]) * inv
            tt = e2q[t] * inv
        hit[lo:lo + len(r)] = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (tt > t_min) & (tt < t_max)
    return hit


def first_hits(origin, directions, triangles, cull=None) -> tuple[np.ndarray, np.ndarray]:
    """Nearest triangle (index, or -1) and ray parameter along each ray ``origin + s d``.

    ``cull`` (T,) bool: triangles seen from behind (winding clockwise from the
    origin) are skipped where it is True - the faces of a closed mesh, so a
    ray through an edge lands on the face turned towards it.
    """
    O = np.asarray(origin, float)
    Dall = np.asarray(directions, float).reshape(-1, 3)
    tri = np.asarray(triangles, float).reshape(-1, 3, 3)
    best = np.full(len(Dall), -1, int)
    best_t = np.full(len(Dall), np.inf)
    if len(tri) == 0:
        return best, best_t
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    for lo, d, good, tt in _ray_triangle_chunks(O, Dall, tri):
        good = good & (tt > 1e-9)
        if cull is not None:
            # d . (e1 x e2) > 0 when the ray meets the triangle's back
            back = np.einsum("pk,tk->pt", d, normal) > 0
            good &= ~(back & np.asarray(cull, bool)[None, :])
        tt = np.where(good, tt, np.inf)
        k = np.argmin(tt, axis=1)
        kt = tt[np.arange(len(d)), k]
        best[lo:lo + len(d)] = np.where(np.isfinite(kt), k, -1)
        best_t[lo:lo + len(d)] = kt
    return best, best_t


# --------------------------------------------------------------------------- scoring


@dataclass
class FaceView:
    """How one photo sees one face (see the module docstring)."""

    area_px: float
    cos: float
    hidden: float
    in_frame: float  # fraction of the face's area inside the photo's frame, in front of the camera
    facing: bool

    @property
    def score(self) -> float:
        return self.area_px * max(self.cos, 0.0) * float(np.exp(-HIDDEN_PENALTY * self.hidden))


@dataclass
class Assignment:
    """Per mesh id: per face, the photo id that textures it (None: neutral)."""

    photos: dict[str, list[str | None]]
    scores: dict[str, list[Mapping[str, FaceView]]] = field(default_factory=dict)  # face_views' answer

    def used_photos(self) -> list[str]:
        seen: list[str] = []
        for faces in self.photos.values():
            for p in faces:
                if p is not None and p not in seen:
                    seen.append(p)
        return seen


class _GroupViews:
    """The views of one group as :func:`face_views` goes through them: their ids (in order, each once),
    and per view the cosine and facing of every face of the group, (F,) arrays."""

    def __init__(self):
        self.ids: list[str] = []
        self.index: dict[str, int] = {}
        self.cos: list[np.ndarray] = []
        self.facing: list[np.ndarray] = []

    def add(self, vid: str, cos: np.ndarray, facing: np.ndarray) -> None:
        self.index[vid] = len(self.ids)
        self.ids.append(vid)
        self.cos.append(cos)
        self.facing.append(facing)


class _FaceScores(Mapping):
    """One face's ``{view id: FaceView}``, read-only, in the views' order. Only the views that may see
    the face are stored (``stored``); the entry of any other view (nothing seen: its cosine, and
    whether the face is turned towards it) is made when asked for from the group's per-view arrays, so
    that a large scene does not make photos x faces objects that say nothing."""

    __slots__ = ("_views", "_face", "stored")

    def __init__(self, views: _GroupViews, face: int):
        self._views = views
        self._face = face
        self.stored: dict[str, FaceView] = {}

    def __getitem__(self, vid: str) -> FaceView:
        s = self.stored.get(vid)
        if s is not None:
            return s
        j = self._views.index[vid]
        return FaceView(0.0, float(self._views.cos[j][self._face]), 0.0, 0.0, bool(self._views.facing[j][self._face]))

    def __iter__(self):
        return iter(self._views.ids)

    def __len__(self) -> int:
        return len(self._views.ids)


@dataclass
class _GroupFaces:
    """The faces of one group's meshes, sampled once for every view. Per face (F): its mesh (index in
    the group), face index, sidedness, normal, centre, first corner and sample weight total; the samples
    of all faces stacked (``X``, ``w``; face f's are ``sample_start[f]:sample_start[f + 1]``) and their
    corners (``corners``, from ``corner_start[f]``) for the per-view culling."""

    mesh: np.ndarray  # (F,) index into the group's meshes
    face: np.ndarray  # (F,) face index within its mesh
    two_sided: np.ndarray  # (F,) bool
    normal: np.ndarray  # (F, 3)
    centre: np.ndarray  # (F, 3)
    first: np.ndarray  # (F, 3) the face's first corner (which side of the face a camera is on)
    total: list  # (F,) the face's summed sample weights (its area, less the buried part)
    corners: np.ndarray  # (sum of corner counts, 3)
    corner_start: np.ndarray  # (F,)
    X: np.ndarray  # (S, 3) samples
    w: np.ndarray  # (S,) the area each sample stands for (0: buried in another box)
    sample_start: np.ndarray  # (F + 1,)


def _group_faces(gm, samples: int) -> _GroupFaces:
    mesh, face, corners = [], [], []
    for mi, m in enumerate(gm):
        for fi in range(len(m.faces)):
            mesh.append(mi)
            face.append(fi)
            corners.append(m.face_points(fi))
    mesh, face = np.array(mesh, int), np.array(face, int)
    F = len(corners)
    normal = np.array([polygon_normal(P) for P in corners]).reshape(-1, 3)
    # samples: the quads (every face of a box or a trapezium) in batches, other polygons one by one
    X_all, w_all = [None] * F, [None] * F
    quads = [f for f in range(F) if len(corners[f]) == 4]
    for lo in range(0, len(quads), 32):  # batches small enough for the cache
        batch = quads[lo:lo + 32]
        Xq, wq = _quads_samples(np.array([corners[f] for f in batch]), samples)
        for j, f in enumerate(batch):
            X_all[f], w_all[f] = Xq[j], wq[j]
    for f in range(F):
        if X_all[f] is None:
            X_all[f], w_all[f] = _poly_samples(corners[f], samples)
    # Samples inside (or touching) another box of the group are seen from nowhere: they do not count
    # towards the face, so a cornice resting on a building is textured where it overhangs. (A flat
    # shape lying on a box's face, a window on a wall, is not buried: it is seen.) Only the boxes
    # whose bounding box meets the face's are tested.
    at = np.concatenate([[0], np.cumsum([len(m.faces) for m in gm])]).astype(int)
    solid = [mi for mi, m in enumerate(gm) if not m.two_sided]
    slabs = {mi: _solid_slabs(gm[mi], normal[at[mi]:at[mi + 1]]) for mi in solid}
    if solid:
        solid_boxes = np.array([slabs[mi][2] for mi in solid])  # B x 2 x 3
        at_s = np.concatenate([[0], np.cumsum([len(X) for X in X_all])[:-1]]).astype(int)
        lo = np.minimum.reduceat(np.concatenate(X_all), at_s, axis=0)
        hi = np.maximum.reduceat(np.concatenate(X_all), at_s, axis=0)
        meets = np.all(solid_boxes[None, :, 0] <= hi[:, None], axis=2) & np.all(solid_boxes[None, :, 1] >= lo[:, None], axis=2)
        meets &= np.array(solid)[None, :] != mesh[:, None]  # not its own box
        meets &= ~np.array([gm[mi].two_sided for mi in mesh])[:, None]
        for f in np.flatnonzero(meets.any(axis=1)):
            buried = _buried(X_all[f], [slabs[solid[b]] for b in np.flatnonzero(meets[f])])
            w_all[f] = np.where(buried, 0.0, w_all[f])

    def starts(arrays):
        return np.concatenate([[0], np.cumsum([len(a) for a in arrays])]).astype(int)

    def stack(arrays, shape):
        return np.concatenate(arrays) if arrays else np.zeros(shape)

    return _GroupFaces(mesh, face, np.array([gm[k].two_sided for k in mesh], bool), normal,
                       np.add.reduceat(stack(corners, (0, 3)), starts(corners)[:-1], axis=0)
                       / np.array([len(P) for P in corners], float)[:, None] if F else np.zeros((0, 3)),
                       np.array([P[0] for P in corners]).reshape(-1, 3), [float(w.sum()) for w in w_all],
                       stack(corners, (0, 3)), starts(corners)[:-1], stack(X_all, (0, 3)), stack(w_all, (0,)),
                       starts(X_all))


def _frame_candidates(v: View, faces: _GroupFaces):
    """How view ``v`` stands to every face at once: ``(facing, side, cos, outside)`` (F,) each.
    ``outside``: the face's corners (so all its samples, which are convex combinations of them, and
    its triangles) are all behind the camera or all beyond one side of the frame: the half-spaces
    ``u < 0``, ``u > W``, ``v < 0``, ``v > H`` in front of the camera are linear in camera coordinates
    (``u < 0`` is ``(K x)_0 < 0``), so the test holds for a face that reaches behind the camera too.
    Such a face is seen nowhere in the photo, and hides nothing there: the segment from the camera to
    a point in the frame stays inside the frame's pyramid. A face not turned away and not outside is
    a candidate: the few near the photo's field of view."""
    C = v.center
    K = np.asarray(v.K, float)
    W, H = v.size
    side = _dot(faces.normal, C - faces.first)
    facing = (side > 0) | (faces.two_sided & (side != 0))
    to_c = C - faces.centre
    dist = np.linalg.norm(to_c, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        cos = np.where(dist > 0, np.abs(_dot(faces.normal, to_c)) / dist, 0.0)
    h = v.camera.to_camera(faces.corners) @ K.T  # (u z, v z, z) per corner
    # a margin of a billionth of the corner's size keeps a corner exactly on a plane inside
    tol = 1e-9 * np.abs(h).max(axis=1)
    z, hu, hv = h[:, 2], h[:, 0], h[:, 1]
    outside = np.zeros(len(faces.mesh), bool)
    if len(z):
        for out_of in (z <= 0, hu < -tol, hu - W * z > tol, hv < -tol, hv - H * z > tol):
            outside |= np.logical_and.reduceat(out_of, faces.corner_start)
    return facing, side, cos, outside


def face_views(meshes, views, samples: int = 16) -> dict[str, list[Mapping[str, FaceView]]]:
    """``{mesh id: [ {view id: FaceView} per face ]}`` for the views of the mesh's group.

    Each face is sampled once. Per view, the faces it cannot see (turned away, behind the camera or
    beyond the frame) are told apart for all faces at once (:func:`_frame_candidates`), and the
    triangles of faces outside the frame are dropped as occluders; the samples of the rest are
    projected together, each is tested only against the triangles whose image box holds its pixel and
    which reach nearer than it, and all those (sample, triangle) pairs of the view go through one ray
    test (:func:`segment_pair_hits`). The work grows with what each photo shows, not with
    photos x faces x triangles (a few vector operations over all faces per photo remain).
    """
    out: dict[str, list[_FaceScores]] = {m.id: [] for m in meshes}
    for g in sorted({m.group for m in meshes}):
        gm = [m for m in meshes if m.group == g]
        tris, owner = mesh_triangles(gm)
        faces = _group_faces(gm, samples)
        # the face of each triangle (mesh_triangles fans every face, in order)
        tri_face = np.repeat(np.arange(len(faces.mesh)), [max(len(gm[mi].faces[fi]) - 2, 0)
                                                          for mi, fi in zip(faces.mesh, faces.face)])
        seen_by = _GroupViews()
        slots = [_FaceScores(seen_by, f) for f in range(len(faces.mesh))]
        first = 0
        for m in gm:  # the group's faces, mesh after mesh
            out[m.id] = slots[first:first + len(m.faces)]
            first += len(m.faces)
        # a view id given twice counts once, as its last view (the entries of the first are replaced)
        for v in {v.id: v for v in views if v.group == g}.values():
            _score_view(v, faces, slots, tris, owner, tri_face, seen_by)
    return out


def _score_view(v: View, faces: _GroupFaces, slots, tris, owner, tri_face, seen_by: _GroupViews) -> None:
    """How view ``v`` sees every face f of a group (see :func:`face_views`): its cosines and facings
    into ``seen_by``, the faces it may see into ``slots[f].stored``."""
    facing, side, cos, outside = _frame_candidates(v, faces)
    seen_by.add(v.id, cos, facing)
    cand = np.flatnonzero(facing & ~outside)
    if len(cand) == 0:
        return
    C = v.center
    K = np.asarray(v.K, float)
    W, H = v.size
    # the candidates' samples, stacked: face cand[i]'s are at bounds[i]:bounds[i + 1]
    lo_s, hi_s = faces.sample_start[cand], faces.sample_start[cand + 1]
    idx = np.concatenate([np.arange(a, b) for a, b in zip(lo_s.tolist(), hi_s.tolist())])
    bounds = np.concatenate([[0], np.cumsum(hi_s - lo_s)]).astype(int)
    X, w = faces.X[idx], faces.w[idx]
    uv, z = v.project(X)
    inside = (z > 1e-9) & np.all(np.isfinite(uv), axis=1) & (w > 0)
    inside &= (uv[:, 0] >= 0) & (uv[:, 0] <= W) & (uv[:, 1] >= 0) & (uv[:, 1] <= H)
    if not inside.any():
        for k, c in zip(cand.tolist(), cos[cand].tolist()):
            slots[k].stored[v.id] = FaceView(0.0, c, 0.0, 0.0, True)
        return
    # per candidate: the image box and farthest depth of its samples in the frame
    starts = bounds[:-1]
    has = np.logical_or.reduceat(inside, starts)
    u_lo = np.minimum.reduceat(np.where(inside, uv[:, 0], np.inf), starts)
    u_hi = np.maximum.reduceat(np.where(inside, uv[:, 0], -np.inf), starts)
    v_lo = np.minimum.reduceat(np.where(inside, uv[:, 1], np.inf), starts)
    v_hi = np.maximum.reduceat(np.where(inside, uv[:, 1], -np.inf), starts)
    z_hi = np.maximum.reduceat(np.where(inside, z, -np.inf), starts)
    # the occluders that may matter: triangles of faces not outside the frame, boxed in the image
    # (padded by a millionth of a pixel and a billionth of the depth, so that a sample a rounding
    # error off a box still goes to the ray test, which decides); the least depth at which a segment
    # to a sample can meet a triangle, halved for rounding, is where a triangle reaching behind the
    # camera is cut
    occ = np.flatnonzero(~outside[tri_face])
    z_near = 0.5 * RAY_T_MIN * float(z[inside].min())
    box = _image_boxes(v, tris[occ], z_near)
    pad = 1e-6 + 1e-9 * np.abs(np.where(np.isfinite(box), box, 0.0))
    box[:, :2] -= pad[:, :2]
    box[:, 2:4] += pad[:, 2:4]
    box[:, 4] -= pad[:, 4]
    # per candidate x occluder: another shape's, image boxes meeting, nearer than the face's farthest
    near = (owner[occ][None, :] != faces.mesh[cand][:, None]) & has[:, None]
    near &= (box[None, :, 0] <= u_hi[:, None]) & (box[None, :, 2] >= u_lo[:, None])
    near &= (box[None, :, 1] <= v_hi[:, None]) & (box[None, :, 3] >= v_lo[:, None])
    near &= box[None, :, 4] < z_hi[:, None]
    pair_target, pair_tri = [], []
    for i in np.flatnonzero(near.any(axis=1)).tolist():
        # a triangle in front of the camera can hide a sample only if its image box holds the
        # sample's pixel (the segment from the camera projects to that one pixel) and it reaches
        # nearer than the sample: only those pairs go to the ray test
        t = np.flatnonzero(near[i])
        r = bounds[i] + np.flatnonzero(inside[bounds[i]:bounds[i + 1]])
        ur, vr, zr, b = uv[r, 0][:, None], uv[r, 1][:, None], z[r][:, None], box[t][None]
        may = (ur >= b[..., 0]) & (ur <= b[..., 2]) & (vr >= b[..., 1]) & (vr <= b[..., 3]) & (zr > b[..., 4])
        pr, pt = np.nonzero(may)
        pair_target.append(r[pr])
        pair_tri.append(occ[t[pt]])
    blocked = np.zeros(len(X), bool)
    if pair_target:
        pt, ptri = np.concatenate(pair_target), np.concatenate(pair_tri)
        blocked[pt[segment_pair_hits(C, X, tris, pt, ptri)]] = True
    jac = abs(K[0, 0] * K[1, 1])
    depth3 = np.where(z > 1e-9, z, np.inf) ** 3
    d = X - C
    for i, k in enumerate(cand.tolist()):
        sl = slice(bounds[i], bounds[i + 1])
        ins, wf = inside[sl], w[sl]
        frame_w = float(wf[ins].sum())
        total = faces.total[k]
        in_frame = frame_w / total if total else 0.0
        if not has[i]:
            slots[k].stored[v.id] = FaceView(0.0, float(cos[k]), 0.0, in_frame, True)
            continue
        nn = faces.normal[k] if side[k] >= 0 else -faces.normal[k]
        blk = blocked[sl]
        seen = ins & ~blk
        J = jac * np.abs(d[sl] @ nn) / depth3[sl]
        area = float((wf * J)[seen].sum())
        hidden = float(wf[ins & blk].sum() / frame_w) if frame_w > 0 else 0.0
        slots[k].stored[v.id] = FaceView(area, float(cos[k]), hidden, in_frame, True)


def _solid_slabs(m: Mesh, normals=None):
    """A closed convex mesh (a box) as outward unit normals (F x 3; given, or computed), plane offsets
    (F,), its bounding box (2 x 3) and the contact tolerance: ``CONTACT_TOLERANCE`` of its shortest edge."""
    normals = np.array([m.normal(f) for f in range(len(m.faces))]) if normals is None else np.asarray(normals)
    counts = [len(f) for f in m.faces]
    centres = np.add.reduceat(m.vertices[np.concatenate(m.faces)], np.cumsum([0] + counts[:-1]), axis=0)
    offsets = _dot(normals, centres / np.array(counts, float)[:, None])
    head = [f[i] for f in m.faces for i in range(len(f))]
    tail = [f[i - 1] for f in m.faces for i in range(len(f))]
    eps = CONTACT_TOLERANCE * float(np.linalg.norm(m.vertices[head] - m.vertices[tail], axis=1).min())
    return normals, offsets, np.array([m.vertices.min(axis=0) - eps, m.vertices.max(axis=0) + eps]), eps


def _buried(X: np.ndarray, slabs) -> np.ndarray:
    """(N,) bool: the point is inside, or within the contact tolerance of, one of the solids."""
    out = np.zeros(len(X), bool)
    for normals, offsets, _box, eps in slabs:
        out |= np.all(X @ normals.T - offsets <= eps, axis=1)
    return out


def _image_boxes(view: View, tris: np.ndarray, z_near: float) -> np.ndarray:
    """Per triangle: the image bounding box (umin, vmin, umax, vmax) and nearest depth of its part at
    depth ``z_near`` or more (the triangle clipped by that plane: its corners there and the points
    where its edges cross it). A segment from the camera to a point X in front of it meets the triangle,
    if at all, at a point of depth above ``z_near`` (when ``z_near`` is below the segment's least
    parameter times X's depth), which projects to X's own pixel: only a triangle whose box holds that
    pixel can hide X. A triangle reaching behind the camera gets the box of its part in front (large
    but bounded: a wall beside the camera covers one side of the image); one wholly nearer than
    ``z_near`` an empty box (it hides nothing)."""
    box = np.empty((len(tris), 5))
    box[:, :2], box[:, 2:4], box[:, 4] = np.inf, -np.inf, np.inf  # empty
    if len(tris) == 0:
        return box
    x = view.camera.to_camera(tris.reshape(-1, 3)).reshape(-1, 3, 3)
    z = x[..., 2]
    front = np.all(z >= z_near, axis=1)  # most: the box of the three corners
    uv = view.camera.pinhole_pixels(x[front])
    box[front, :2], box[front, 2:4], box[front, 4] = uv.min(axis=1), uv.max(axis=1), z[front].min(axis=1)
    cut = ~front & np.any(z >= z_near, axis=1)  # across the plane: clipped
    if cut.any():
        A = x[cut]
        B = np.roll(A, -1, axis=1)  # the edges (0 1), (1 2), (2 0)
        zA, zB = A[..., 2], B[..., 2]
        crosses = (zA - z_near) * (zB - z_near) < 0
        with np.errstate(divide="ignore", invalid="ignore"):
            f = np.where(crosses, (z_near - zA) / (zB - zA), np.nan)
        pts = np.concatenate([np.where((zA >= z_near)[..., None], A, np.nan), A + f[..., None] * (B - A)], axis=1)
        pts[:, 3:, 2] = np.where(crosses, z_near, np.nan)  # on the plane exactly
        uv = view.camera.pinhole_pixels(pts)
        box[cut, :2], box[cut, 2:4], box[cut, 4] = np.nanmin(uv, axis=1), np.nanmax(uv, axis=1), z_near
    return box


def _poly_samples(P, n):
    """Samples of a planar polygon with other than 4 corners: fan triangles, each as a degenerate quad."""
    Xs, ws = [], []
    for k in range(1, len(P) - 1):
        X, w = quad_samples(np.array([P[0], P[k], P[k + 1], P[k + 1]]), n)
        Xs.append(X)
        ws.append(w)
    return np.vstack(Xs), np.concatenate(ws)


def assign_faces(meshes, views, samples: int = 16, min_area_px: float = 4.0, max_hidden: float = 0.5,
                 min_cos: float = 0.05) -> Assignment:
    """The photo that textures each face: the usable view of highest score (see module docstring)."""
    fv = face_views(meshes, views, samples=samples)
    usable = {v.id for v in views if v.usable}
    photos: dict[str, list[str | None]] = {}
    for m in meshes:
        chosen = []
        for per_view in fv[m.id]:
            best, best_score = None, 0.0
            for vid, s in per_view.stored.items():  # the others see none of the face: no score
                if vid not in usable or s.area_px < min_area_px or s.hidden > max_hidden or s.cos < min_cos:
                    continue
                if s.score > best_score:
                    best, best_score = vid, s.score
            chosen.append(best)
        photos[m.id] = chosen
    return Assignment(photos=photos, scores=fv)


# --------------------------------------------------------------------------- projection constants


def projection_constants(K, size) -> dict[str, float]:
    """Coefficients of the shader-side projection of a photo (Blender camera-local x, y, z).

    With ``xp = x / -z`` and ``yp = y / z`` (OpenCV's normalised coordinates:
    Blender's camera looks down -Z with +Y up), the photo's texture coordinate
    is ``U = xp * fu/W + yp * s/W + u0/W`` and ``V = yp * (-fv/H) + 1 - v0/H``
    (Blender images have V = 0 at the bottom; pixel centres at half-integers
    in both conventions, so no half-pixel term). Skew, which a Blender camera
    cannot show, is kept here: the texture is right even if the camera view
    is not.
    """
    K = np.asarray(K, float)
    W, H = float(size[0]), float(size[1])
    return {
        "u_x": K[0, 0] / W,
        "u_y": K[0, 1] / W,
        "u_c": K[0, 2] / W,
        "v_y": -K[1, 1] / H,
        "v_c": 1.0 - K[1, 2] / H,
    }


# --------------------------------------------------------------------------- render checks


def erode(mask: np.ndarray, px: int) -> np.ndarray:
    """Binary erosion by ``px`` pixels (3 x 3 square element, repeated); outside counts as False."""
    m = np.asarray(mask, bool).copy()
    for _ in range(int(px)):
        p = np.pad(m, 1, constant_values=False)
        out = p[1:-1, 1:-1].copy()
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                out &= p[1 + dy:p.shape[0] - 1 + dy, 1 + dx:p.shape[1] - 1 + dx]
        m = out
    return m


def masked_mean_abs_diff(a: np.ndarray, b: np.ndarray, mask: np.ndarray, erode_px: int = 2) -> tuple[float, int]:
    """Mean absolute difference of images ``a`` and ``b`` (H x W x C, same scale) over ``mask``
    eroded by ``erode_px`` pixels (silhouettes are anti-aliased in a photo); and the pixel count."""
    m = erode(mask, erode_px)
    n = int(m.sum())
    if n == 0:
        return float("nan"), 0
    d = np.abs(np.asarray(a, float) - np.asarray(b, float))[m]
    return float(d.mean()), n


def pixel_rays(view: View) -> np.ndarray:
    """World directions (H*W x 3, row-major from the top-left) through every pixel centre, each of unit
    depth (so ``center + s d`` is the point at depth s)."""
    W, H = view.size
    u, v = np.meshgrid(np.arange(W) + PIXEL_CENTRE, np.arange(H) + PIXEL_CENTRE)
    return view.camera.ray_directions(np.stack([u.ravel(), v.ravel()], axis=1))


def pixel_surface(view: View, meshes) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """What each pixel centre of ``view`` sees: mesh index and face index (-1: background) and the
    3D point (H x W each, and H x W x 3; NaN for background)."""
    tris, owner = mesh_triangles(meshes)
    face_of = []
    for m in meshes:
        for fi, f in enumerate(m.faces):
            face_of.extend([fi] * (len(f) - 2))
    face_of = np.array(face_of, int)
    cull = np.array([not meshes[k].two_sided for k in owner], bool)
    d = pixel_rays(view)
    hit, s = first_hits(view.center, d, tris, cull=cull)
    W, H = view.size
    ok = hit >= 0
    mesh_i = np.where(ok, owner[np.maximum(hit, 0)] if len(owner) else -1, -1)
    face_i = np.where(ok, face_of[np.maximum(hit, 0)] if len(face_of) else -1, -1)
    X = np.full((H * W, 3), np.nan)
    X[ok] = view.center + s[ok, None] * d[ok]
    return mesh_i.reshape(H, W), face_i.reshape(H, W), X.reshape(H, W, 3)


def texturing_map(view: View, meshes, assignment: Assignment) -> np.ndarray:
    """Per pixel of ``view`` (H x W): the photo that textures what the pixel sees ('' for
    background, None for a neutral face) - what a render from this view is made of."""
    mesh_i, face_i, _ = pixel_surface(view, meshes)
    out = np.empty(mesh_i.shape, object)
    out[:] = ""
    for mi, m in enumerate(meshes):
        for fi in range(len(m.faces)):
            out[(mesh_i == mi) & (face_i == fi)] = assignment.photos[m.id][fi]
    return out
