"""Poses and shapes from the marks once K is known: the paper's §2.2.2, generalised.

Given each body's K, every observation of a box (six corners or more) or a
trapezium gives that shape in the camera's frame up to one scale
(``[a b c] = mu K^-1 M``; ``X_j = c K^-1 scaled_j``, eq. 47): a rotation
camera_from_shape and the shape's origin for a unit reference length (box
edge a, trapezium side X1X2). The placement then grows each group from its
first shape, which fixes the world frame:

- a photo seeing a placed shape gets its pose from that observation (eq. 42),
  or, for a box seen by one face only, from the known corners (a PnP);
- a shape seen by two placed photos gets its origin and size by triangulating
  (the translations and depths of eq. 46);
- a shape seen from one place only has no size the photos can tell: it
  starts a *rigid cluster* of its own, whose scale is fixed by a known length
  if one is in it, and otherwise by placing it at the distance of the shapes
  already seen in that photo, with a warning.

Everything here is a starting point for the bundle adjustment, which also
uses the clusters to fix the scales the photos leave free.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse
import scipy.sparse.linalg

from ..base.geometry import camera_centre, nearest_rotation, pose_from_points
from .lines import place_lines
from .problem import Group, Observation, Problem
from ..model.shapes import BoxModel, has_known_length, make_model, reference_length


@dataclass
class RelativePose:
    """camera_from_shape for a unit reference length."""

    R: np.ndarray
    origin: np.ndarray  # the shape's origin in camera coordinates


@dataclass
class Cluster:
    index: int
    shapes: list[str] = field(default_factory=list)
    parent: int | None = None
    pivot: str | None = None  # the photo that links it to its parent
    scale_known: bool = False
    merged: bool = False  # merged into another cluster once their relative scale was found


@dataclass
class Placement:
    R_photo: dict[str, np.ndarray] = field(default_factory=dict)  # camera_from_world
    t_photo: dict[str, np.ndarray] = field(default_factory=dict)
    R_shape: dict[str, np.ndarray] = field(default_factory=dict)  # world_from_shape
    o_shape: dict[str, np.ndarray] = field(default_factory=dict)
    models: dict[str, object] = field(default_factory=dict)  # shape id -> ShapeModel (scale gauge set)
    x_shape: dict[str, np.ndarray] = field(default_factory=dict)  # free parameters of each model
    clusters: list[Cluster] = field(default_factory=list)
    cluster_of: dict[str, int] = field(default_factory=dict)  # shape id -> cluster
    warnings: list[str] = field(default_factory=list)
    unplaced_photos: list[str] = field(default_factory=list)
    gauge_shapes: list[str] = field(default_factory=list)  # shapes whose size was held to fix a free scale
    line_directions: dict[str, np.ndarray] = field(default_factory=dict)  # lines set id -> world direction (unit)


def relative_pose(obs: Observation, K: np.ndarray) -> tuple[RelativePose, dict] | None:
    """The shape in the camera's frame (unit reference length) and its estimated form."""
    Kn_inv = np.linalg.inv(obs.N @ K)
    if obs.box is not None:
        A = Kn_inv @ obs.box.M
        Q, U = np.linalg.qr(A)
        D = np.diag([np.sign(U[0, 0]) or 1.0, 1.0, np.sign(U[2, 2]) or 1.0])
        Q, U = Q @ D, D @ U
        if np.linalg.det(Q) < 0:  # a left-handed labelling: b on the -Y side
            Q[:, 1] *= -1
            U[1, :] *= -1
        scale = U[0, 0]
        if scale <= 0:
            return None
        origin = Kn_inv @ obs.box.origin / scale
        a, b, c = (U[:, i] / scale for i in range(3))
        form = {
            "lengths": {"a": 1.0, "b": float(np.linalg.norm(b)), "c": float(np.linalg.norm(c))},
            "angles": {"ab": _angle(a, b), "bc": _angle(b, c), "ca": _angle(c, a)},
            "hand": float(np.sign(U[1, 1]) or 1.0),
        }
        return RelativePose(R=Q, origin=origin), form
    if obs.shape.kind == "trapezium":
        Y = obs.planar.scaled @ Kn_inv.T  # X_j up to one positive factor
        x12, x13 = Y[1] - Y[0], Y[2] - Y[0]
        L = np.linalg.norm(x12)
        ex = x12 / L
        z = x13 - (x13 @ ex) * ex
        if np.linalg.norm(z) < 1e-12 * L:
            return None
        ez = z / np.linalg.norm(z)
        ey = np.cross(ez, ex)
        form = {"t": float(np.linalg.norm(x13) / L), "theta": _angle(x12, x13)}
        return RelativePose(R=np.column_stack([ex, ey, ez]), origin=Y[0] / L), form
    return None  # a box seen by one face: placed by its corners once its form is known


def _angle(u, v) -> float:
    return float(math.acos(np.clip(u @ v / (np.linalg.norm(u) * np.linalg.norm(v)), -1.0, 1.0)))


def shape_models(problem: Problem, forms: dict[str, list[dict]]) -> tuple[dict, dict]:
    """A model per shape and its free parameters from the observed forms (unit reference length)."""
    models, xs = {}, {}
    for shape in problem.shapes:
        model = make_model(shape)
        fs = forms.get(shape.id, [])
        if isinstance(model, BoxModel):
            if fs:
                lengths = {n: float(np.median([f["lengths"][n] for f in fs])) for n in "abc"}
                angles = {k: float(np.median([f["angles"][k] for f in fs])) for k in ("ab", "bc", "ca")}
                hand = float(np.sign(sum(f["hand"] for f in fs)) or 1.0)
            else:
                lengths, angles, hand = {"a": 1.0, "b": 1.0, "c": 1.0}, {k: math.pi / 2 for k in ("ab", "bc", "ca")}, 1.0
            # The form is for a = 1; where a prior fixes a length, scale the form to it.
            fixed = [n for n in "abc" if model.len.is_fixed(n)]
            if fixed:
                k = float(np.mean([model.len.coef[n] * model.len.fixed[model.len.cls[n]] / lengths[n] for n in fixed]))
                lengths = {n: k * v for n, v in lengths.items()}
            xs[shape.id] = model.set_values(lengths, angles, hand)
        else:
            t = float(np.median([f["t"] for f in fs])) if fs else 1.0
            th = float(np.median([f["theta"] for f in fs])) if fs else math.pi / 2
            xs[shape.id] = model.set_values(1.0, t, th)
        models[shape.id] = model
    return models, xs


def place(problem: Problem, K: dict[str, np.ndarray]) -> Placement:
    """Place every photo and shape of every group (see the module docstring)."""
    placer = _Placer(problem, K)
    for group in problem.groups:
        if group.shapes:  # a group of lines sets only is placed by its lines
            placer.place_group(group)
    out = placer.out
    out.models, out.x_shape = placer.models, placer.xs
    place_lines(problem, K, out)  # may place photos the shapes could not
    out.unplaced_photos = [pid for pid in out.unplaced_photos if pid not in out.R_photo]
    return out


class _Placer:
    """The placement's state in one object: what it reads (the observations'
    relative poses, the shapes' unit forms) and what it grows (the poses, sizes
    and clusters in ``out``), group after group."""

    def __init__(self, problem: Problem, K: dict[str, np.ndarray]):
        self.problem, self.K = problem, K
        self.out = Placement()
        self.rel: dict[tuple[str, str], RelativePose] = {}  # (photo, shape) -> camera_from_shape, unit size
        forms: dict[str, list[dict]] = {}
        for obs in problem.observations:
            r = relative_pose(obs, K[obs.photo.camera])
            if r is not None:
                self.rel[(obs.photo.id, obs.shape.id)] = r[0]
                forms.setdefault(obs.shape.id, []).append(r[1])
        self.models, self.xs = shape_models(problem, forms)
        # Corners for a unit reference length, whatever the priors fix.
        self.unit_points = {
            sid: m.points(self.xs[sid]) / reference_length(m, self.xs[sid]) for sid, m in self.models.items()
        }
        self.size: dict[str, float] = {}  # provisional reference length of each placed shape
        # the group being placed
        self.group: Group | None = None
        self.photo_cluster: dict[str, int] = {}  # placed photo -> the cluster it was placed from
        self.obs_of_photo: dict[str, list[Observation]] = {}
        self.obs_of_shape: dict[str, list[Observation]] = {}

    def place_group(self, group: Group) -> None:
        self.group, self.photo_cluster, self.obs_of_photo, self.obs_of_shape = group, {}, {}, {}
        for o in group.observations:
            self.obs_of_photo.setdefault(o.photo.id, []).append(o)
            self.obs_of_shape.setdefault(o.shape.id, []).append(o)
        out, size = self.out, self.size
        s0 = self.group.shapes[0].id
        out.R_shape[s0], out.o_shape[s0], size[s0] = np.eye(3), np.zeros(3), 1.0
        self.new_cluster(s0)
        pending_photos = [p.id for p in self.group.photos]
        pending_shapes = [s.id for s in self.group.shapes if s.id != s0]
        while True:
            progress = True
            while progress:
                progress = False
                for pid in list(pending_photos):
                    if self.place_photo(pid):
                        pending_photos.remove(pid)
                        progress = True
                for sid in list(pending_shapes):
                    if self.place_shape(sid):
                        pending_shapes.remove(sid)
                        progress = True
            # No more progress by triangulation: start a cluster with the first shape seen from one place.
            started = next((sid for sid in pending_shapes if self.start_cluster(sid)), None)
            if started is None:
                break
            pending_shapes.remove(started)
        out.unplaced_photos += pending_photos
        for sid in pending_shapes:  # seen only by photos that could not be placed
            out.warnings.append(f"shape {sid!r} could not be placed: mark it in a photo that also shows a placed shape")
        self.resolve_scales()

    def new_cluster(self, sid, parent=None, pivot=None) -> int:
        out = self.out
        c = Cluster(index=len(out.clusters), shapes=[sid], parent=parent, pivot=pivot)
        c.scale_known = has_known_length(self.problem.project.shape(sid))
        out.clusters.append(c)
        out.cluster_of[sid] = c.index
        return c.index

    def world_points(self, sid) -> np.ndarray:
        out = self.out
        return out.o_shape[sid] + self.size[sid] * self.unit_points[sid] @ out.R_shape[sid].T

    def place_photo(self, pid) -> bool:
        """Pose a photo from a placed shape it sees (its relative pose, else a PnP of the corners)."""
        out, rel = self.out, self.rel
        placed = [o for o in self.obs_of_photo.get(pid, ()) if o.shape.id in out.R_shape]  # none: lines only
        selfcal = [o for o in placed if (pid, o.shape.id) in rel]
        if selfcal:
            o = selfcal[0]
            r, sid = rel[(pid, o.shape.id)], o.shape.id
            R = r.R @ out.R_shape[sid].T
            out.R_photo[pid] = R
            out.t_photo[pid] = self.size[sid] * r.origin - R @ out.o_shape[sid]
        elif placed:
            X = np.vstack([self.world_points(o.shape.id)[o.point_index] for o in placed])
            uv = np.vstack([o.uv for o in placed])
            out.R_photo[pid], out.t_photo[pid] = pose_from_points(self.K[placed[0].photo.camera], X, uv)
            o = placed[0]
        else:
            return False
        self.photo_cluster[pid] = out.cluster_of[o.shape.id]
        return True

    def place_shape(self, sid) -> bool:
        """Place a shape by triangulation from the placed photos that see it."""
        out, rel = self.out, self.rel
        seen = [o.photo.id for o in self.obs_of_shape[sid] if o.photo.id in out.R_photo and (o.photo.id, sid) in rel]
        # A cluster's pivot photo is a fixed point of its free scale, so it counts as one of its photos.
        by_cluster: dict[int, list[str]] = {}
        for pid in seen:
            by_cluster.setdefault(self.photo_cluster[pid], []).append(pid)
            for c in out.clusters:
                if c.pivot == pid and not c.merged:
                    by_cluster.setdefault(c.index, []).append(pid)
        placed_here = False
        for c, pids in by_cluster.items():
            tri = _triangulate(sid, pids, rel, out)
            if tri is not None:
                out.R_shape[sid], out.o_shape[sid], self.size[sid] = tri
                placed_here = True
                break
        if not placed_here and len(by_cluster) >= 2:
            # Seen from two clusters with no photo in common: the shape fixes their
            # relative scale. Triangulate with that scale as an unknown, then merge.
            c = _merge_by_triangulation(sid, by_cluster, rel, self.size, self.photo_cluster, out)
            placed_here = c is not None
        if placed_here:
            out.cluster_of[sid] = c
            out.clusters[c].shapes.append(sid)
            out.clusters[c].scale_known |= has_known_length(self.problem.project.shape(sid))
        return placed_here

    def start_cluster(self, sid) -> bool:
        """Place a shape seen from one place only, at a provisional size 1, as a new cluster."""
        out = self.out
        seen = [o for o in self.obs_of_shape[sid] if o.photo.id in out.R_photo and (o.photo.id, sid) in self.rel]
        if not seen:
            return False
        pid = seen[0].photo.id
        r = self.rel[(pid, sid)]
        R = out.R_photo[pid]
        out.R_shape[sid] = R.T @ r.R
        out.o_shape[sid] = R.T @ (r.origin - out.t_photo[pid])  # provisional size 1
        self.size[sid] = 1.0
        self.new_cluster(sid, parent=self.photo_cluster[pid], pivot=pid)
        return True


    def resolve_scales(self) -> None:
        """Give each rigid cluster its scale, then fix the gauge of the models."""
        group_ids = {s.id for s in self.group.shapes}
        clusters = [c for c in self.out.clusters if not c.merged and c.shapes[0] in group_ids]
        known_anywhere = any(has_known_length(s) for s in self.group.shapes)
        # Every scale is judged on the provisional placement before any is applied.
        factor = {c.index: self._cluster_scale(c, known_anywhere) for c in clusters}
        self._apply_scales(clusters, factor)
        self.refine_globally()
        self._set_model_sizes(clusters)

    def _cluster_scale(self, c: Cluster, known_anywhere: bool) -> float:
        """The factor a cluster's provisional size takes: from its known lengths, 1 for the group's
        frame, else the distance of what its pivot photo already sees (with a warning)."""
        problem, out, size = self.problem, self.out, self.size
        if c.scale_known:
            ratios = []
            for sid in c.shapes:
                shape = problem.project.shape(sid)
                if has_known_length(shape):
                    lengths = self.models[sid].describe(self.xs[sid])["lengths"]
                    ref = reference_length(self.models[sid], self.xs[sid])
                    if shape.kind != "trapezium":
                        ratios += [v / (size[sid] * lengths[n] / ref) for n, v in shape.lengths.items()]
                    else:
                        ratios.append(shape.length / size[sid])
            return float(np.exp(np.mean(np.log(ratios))))
        if c.parent is None:
            if known_anywhere:
                out.warnings.append(
                    f"shape {c.shapes[0]!r} (the frame of group {self.group.index + 1}) is not tied to the known "
                    "lengths: its size is arbitrary. Mark it in a second photo together with a shape of known size"
                )
            return 1.0
        # Floating: put it at the distance of what its pivot photo already sees.
        pid = c.pivot
        R, t = out.R_photo[pid], out.t_photo[pid]
        mine = [sid for sid in c.shapes if (pid, sid) in self.rel]
        others = [o.shape.id for o in problem.observations if o.photo.id == pid and o.shape.id not in c.shapes
                  and o.shape.id in out.R_shape and out.cluster_of[o.shape.id] != c.index]
        d_mine = np.median([(R @ out.o_shape[s] + t)[2] for s in mine]) if mine else 1.0
        d_other = np.median([(R @ out.o_shape[s] + t)[2] for s in others]) if others else d_mine
        names = ", ".join(repr(s) for s in c.shapes)
        out.warnings.append(
            f"shape {names}: its size is not fixed by the photos (seen from one place only); it was placed "
            f"at the distance of the other shapes in photo {pid!r}. Give it a known length or mark it in a "
            "second photo"
        )
        return float(d_other / d_mine) if d_mine > 0 else 1.0

    def _apply_scales(self, clusters: list[Cluster], factor: dict[int, float]) -> None:
        """Scale the clusters from the root down: each about its pivot photo's centre."""
        out, size = self.out, self.size
        prov_pivot = {pid: camera_centre(out.R_photo[pid], out.t_photo[pid]) for pid in out.R_photo if pid in self.photo_cluster}
        final_pivot: dict[str, np.ndarray] = {}
        for c in clusters:
            lam = factor[c.index]
            if c.parent is None:
                centre_prov, centre_final = np.zeros(3), np.zeros(3)
            else:
                centre_prov = prov_pivot[c.pivot]
                centre_final = final_pivot.get(c.pivot, centre_prov)
            for sid in c.shapes:
                out.o_shape[sid] = centre_final + lam * (out.o_shape[sid] - centre_prov)
                size[sid] *= lam
            for pid, cl in self.photo_cluster.items():
                if cl == c.index:
                    Cf = centre_final + lam * (prov_pivot[pid] - centre_prov)
                    final_pivot[pid] = Cf
                    out.t_photo[pid] = -out.R_photo[pid] @ Cf

    def _set_model_sizes(self, clusters: list[Cluster]) -> None:
        """Models: absolute sizes, and a fixed reference length for clusters the photos leave free."""
        models, xs, size, out = self.models, self.xs, self.size, self.out
        for c in clusters:
            for n, sid in enumerate(c.shapes):
                model = models[sid]
                x_unit = xs[sid]
                if isinstance(model, BoxModel):
                    form = model.describe(x_unit)
                    lengths = {k: v * size[sid] / form["lengths"]["a"] for k, v in form["lengths"].items()}
                    for name in "abc":
                        if model.len.is_fixed(name):
                            lengths[name] = model.len.coef[name] * model.len.fixed[model.len.cls[name]]
                    angles = {k: math.radians(v) for k, v in form["angles_deg"].items()}
                    if n == 0 and not c.scale_known and model.scale_is_free():
                        model.fix_scale(lengths["a"])
                        out.gauge_shapes.append(sid)
                    xs[sid] = model.set_values(lengths, angles, model.hand)
                else:
                    inv = model.describe(x_unit)["invariants"]
                    L = size[sid] if model.scale_is_free() else model.scale_fixed
                    if n == 0 and not c.scale_known and model.scale_is_free():
                        model.fix_scale(L)
                        out.gauge_shapes.append(sid)
                    xs[sid] = model.set_values(L, inv["t"], math.radians(inv["angle_deg"]))

    def refine_globally(self) -> None:
        """All rotations, then all translations and sizes, from every observation at once.

        The incremental placement chains photo to shape to photo, so its errors
        accumulate along a street of photos. Here (paper eqs. 42 and 46,
        generalised) every observation counts equally:

        - rotations: ``R_photo = R_rel R_shape^T`` is linear in R_photo and
          R_shape^T; the least-squares solution (the first shape's rotation held)
          projected onto rotations is the linear chordal average;
        - translations: ``R_photo o_shape + t_photo = L_shape origin_rel`` is linear
          in t and o once rotations and sizes are known; the gauge holds the first
          shape's origin.
        """
        group, photo_cluster, out = self.group, self.photo_cluster, self.out
        s0 = group.shapes[0].id
        pairs = [(pid, sid) for (pid, sid) in self.rel if pid in photo_cluster and sid in out.R_shape
                 and out.cluster_of.get(sid) is not None and sid in {s.id for s in group.shapes}]
        photos = sorted({p for p, _ in pairs}, key=[p.id for p in group.photos].index)
        shapes = [s.id for s in group.shapes if s.id != s0 and any(s.id == q for _, q in pairs)]
        if not pairs or len(pairs) <= len(photos):
            return  # a tree: nothing to average
        if self._average_rotations(pairs, photos, shapes, s0):
            self._solve_translations(pairs, photos, shapes, s0)

    def _average_rotations(self, pairs, photos, shapes, s0) -> bool:
        """Every photo's and shape's rotation from all relative rotations at once; False if singular."""
        rel, out = self.rel, self.out
        ip = {p: i for i, p in enumerate(photos)}
        is_ = {s: len(photos) + i for i, s in enumerate(shapes)}
        nu = len(photos) + len(shapes)
        # --- rotations: unknown 3x3 blocks X_j (photos) and Y_s = R_s^T (shapes), column by column
        rows, cols, vals, rhs = [], [], [], []
        r = 0
        for pid, sid in pairs:
            Rr = rel[(pid, sid)].R
            for a in range(3):  # X_j[:, c] - Rr Y_s[:, c] = 0  (rows a of the 3-vector equation)
                rows.append(r)
                cols.append(ip[pid] * 3 + a)
                vals.append(1.0)
                if sid == s0:
                    rhs.append(Rr[a])  # Y_s0 = I: move Rr I to the right side
                else:
                    for b in range(3):
                        rows.append(r)
                        cols.append(is_[sid] * 3 + b)
                        vals.append(-Rr[a, b])
                    rhs.append(np.zeros(3))
                r += 1
        A = scipy.sparse.csr_matrix((vals, (rows, cols)), shape=(r, 3 * nu))
        B = np.array(rhs)  # r x 3: one right-hand side per column of the unknown matrices
        N = (A.T @ A).tocsc()
        try:
            sol = scipy.sparse.linalg.splu(N).solve(np.asarray(A.T @ B))
        except RuntimeError:
            return False
        for pid in photos:
            out.R_photo[pid] = nearest_rotation(sol[3 * ip[pid] : 3 * ip[pid] + 3])
        for sid in shapes:
            out.R_shape[sid] = nearest_rotation(sol[3 * is_[sid] : 3 * is_[sid] + 3].T)
        return True

    def _solve_translations(self, pairs, photos, shapes, s0) -> None:
        """Every translation and shape origin at once, rotations and sizes held."""
        rel, size, out = self.rel, self.size, self.out
        # --- translations, sizes held. With sizes free, this homogeneous least
        # squares shrinks every size down a chain of photos (errors in variables;
        # measured: to 1 % of the truth 90 boxes down a street); the sizes from
        # the triangulation are unbiased.
        col_t = {p: 3 * i for i, p in enumerate(photos)}
        col_o = {s: 3 * len(photos) + 3 * i for i, s in enumerate(shapes)}
        n = 3 * (len(photos) + len(shapes))
        rows, cols, vals, rhs = [], [], [], []
        r = 0
        for pid, sid in pairs:
            R = out.R_photo[pid]
            d = rel[(pid, sid)].origin
            w = 1.0 / size[sid]  # errors relative to the shape's size
            for a in range(3):
                rows.append(r)
                cols.append(col_t[pid] + a)
                vals.append(w)
                if sid != s0:
                    for b in range(3):
                        rows.append(r)
                        cols.append(col_o[sid] + b)
                        vals.append(w * R[a, b])
                rhs.append(d[a])  # w * size * d
                r += 1
        A = scipy.sparse.csr_matrix((vals, (rows, cols)), shape=(r, n))
        N = (A.T @ A).tocsc()
        try:
            sol = scipy.sparse.linalg.splu(N).solve(np.asarray(A.T @ np.array(rhs)))
        except RuntimeError:
            return
        for pid in photos:
            out.t_photo[pid] = sol[col_t[pid] : col_t[pid] + 3]
        for sid in shapes:
            out.o_shape[sid] = sol[col_o[sid] : col_o[sid] + 3]


def _subtree(out: Placement, root: int) -> list[int]:
    found, todo = [], [root]
    while todo:
        c = todo.pop()
        found.append(c)
        todo += [d.index for d in out.clusters if d.parent == c and not d.merged]
    return found


def _merge_by_triangulation(sid, by_cluster, rel, size, photo_cluster, out: Placement) -> int | None:
    """Place a shape seen from two clusters, finding cluster b's scale mu about its pivot; merge b into a.

    Unknowns: the shape's origin o, its size L and mu, with photo k of b at
    P_b + mu (C_k - P_b): ``o - L d_j = C_j`` for photos of a, and
    ``o - L d_k - mu (C_k - P_b) = P_b`` for photos of b (linear).
    """
    (a, pa), (b, pb) = sorted(by_cluster.items())[:2]
    if b in _ancestors(out, a):
        (a, pa), (b, pb) = (b, pb), (a, pa)
    if out.clusters[b].pivot is None:
        return None
    P_b = camera_centre(out.R_photo[out.clusters[b].pivot], out.t_photo[out.clusters[b].pivot])
    rows, rhs = [], []
    for pid, in_b in [(p, False) for p in pa] + [(p, True) for p in pb]:
        R, t = out.R_photo[pid], out.t_photo[pid]
        C = camera_centre(R, t)
        d = R.T @ rel[(pid, sid)].origin
        block = np.zeros((3, 5))
        block[:, :3] = np.eye(3)
        block[:, 3] = -d
        if in_b:
            block[:, 4] = -(C - P_b)
            rhs.append(P_b)
        else:
            rhs.append(C)
        rows.append(block)
    A, y = np.vstack(rows), np.concatenate(rhs)
    sv = np.linalg.svd(A, compute_uv=False)
    if sv[-1] < 1e-4 * sv[0]:
        return None
    o, L, mu = np.split(np.linalg.lstsq(A, y, rcond=None)[0], [3, 4])
    L, mu = float(L[0]), float(mu[0])
    if L <= 0 or mu <= 0:
        return None
    moved = _subtree(out, b)
    for c in moved:
        for s in out.clusters[c].shapes:
            out.o_shape[s] = P_b + mu * (out.o_shape[s] - P_b)
            size[s] *= mu
    for pid, c in photo_cluster.items():
        if c in moved and pid != out.clusters[b].pivot:
            C = camera_centre(out.R_photo[pid], out.t_photo[pid])
            out.t_photo[pid] = -out.R_photo[pid] @ (P_b + mu * (C - P_b))
    for pid, c in list(photo_cluster.items()):
        if c == b:
            photo_cluster[pid] = a
    cb = out.clusters[b]
    for s in cb.shapes:
        out.cluster_of[s] = a
    out.clusters[a].shapes += cb.shapes
    out.clusters[a].scale_known |= cb.scale_known
    for d in out.clusters:
        if d.parent == b:
            d.parent = a
    cb.shapes, cb.merged = [], True
    Rs = [out.R_photo[p].T @ rel[(p, sid)].R for p in pa + pb]
    out.R_shape[sid], out.o_shape[sid], size[sid] = nearest_rotation(sum(Rs)), o, L
    return a


def _ancestors(out: Placement, c: int) -> set[int]:
    found = set()
    while out.clusters[c].parent is not None:
        c = out.clusters[c].parent
        found.add(c)
    return found


def _triangulate(sid, pids, rel, out: Placement):
    """Origin, rotation and reference length of a shape seen by >= 2 placed photos.

    The origin is triangulated from the directions of the rays to it (accurate
    to about a pixel's angle), never from the depths one photo suggests (a few
    per cent off); the size is then the geometric mean over the photos of the
    distance along each ray over the depth the photo sees for a unit size.
    Sizes passed from box to box down a street of photos so stay unbiased
    (a least-squares fit of ``o - L d = C`` shrinks them at every step).
    """
    if len(pids) < 2:
        return None
    P_sum, b = np.zeros((3, 3)), np.zeros(3)
    rays, Rs = [], []
    for pid in pids:
        R, t = out.R_photo[pid], out.t_photo[pid]
        r = rel[(pid, sid)]
        C = camera_centre(R, t)
        d = R.T @ r.origin  # world direction to the origin, length = depth at unit size
        u = d / np.linalg.norm(d)
        P = np.eye(3) - np.outer(u, u)
        P_sum += P
        b += P @ C
        rays.append((C, u, np.linalg.norm(d)))
        Rs.append(R.T @ r.R)
    w = np.linalg.eigvalsh(P_sum)
    if w[0] < 1e-4 * w[-1]:  # the photos see it from (almost) one place: no parallax
        return None
    o = np.linalg.solve(P_sum, b)
    depths = [(u @ (o - C)) / n for C, u, n in rays]
    if min(depths) <= 0:
        return None
    L = float(np.exp(np.mean(np.log(depths))))
    return nearest_rotation(sum(Rs)), o, L
