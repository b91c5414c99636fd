"""Maximum-likelihood refinement of everything, and the covariance at the solution.

Minimises the reprojection error of every mark over the intrinsics of each
camera body, the pose of each photo, and the pose and form of each shape
(`scipy.optimize.least_squares`). Priors are not penalties: a known value is
simply not a parameter (bodies: focal, aspect, skew, principal point; shapes:
see `shapes`). Each group's first shape is the world frame; the scales the
photos leave free are fixed by the placement's rigid clusters.

A body whose lens distortion is estimated (its prior ``distortion`` null)
has OpenCV's radial k1, k2 as two more parameters; a known distortion is
applied with its values, and a body without one is a pinhole camera. Marks
stay where the photo shows them: every camera point reaches pixels through
:meth:`Bundle.project_camera_points`, the one projection (pinhole, then the
body's distortion, then K), so every residual is in the distorted photo.

The Jacobian is analytic and sparse: a mark depends on its body (<= 7
parameters), its photo (6), its shape's pose (6) and its shape's form (<= 6),
so cost grows linearly with photos and marks. A photo's pose is its rotation
and its centre in the world, a shape's its rotation and origin. Small problems use a dense
Jacobian and MINPACK's Levenberg-Marquardt; large ones a sparse Jacobian
and a damped Gauss-Newton with sparse direct solves (`sparse_gauss_newton`).

Parameters are scaled so that all are of order one: intrinsics in units of
the image size ``max(W, H)``, rotations as rotation vectors relative to the
starting rotation (so they stay far from the pi singularity).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.optimize
import scipy.sparse
import scipy.sparse.linalg

from . import mark_weights
from ..camera.distortion import distort_jacobian
from ..base.geometry import left_jacobian, rotvec_to_matrix, skew
from ..model.project_model import POINT_LABEL, RadialDistortion
from .covariance import scaled
from .linear import enforce_priors
from .line_terms import LineTerms
from .points import PointTerms
from .poses import Placement
from .problem import Problem

DENSE_LIMIT = 400  # parameters; above this the Jacobian is sparse
#: With lines, each marked line's own parameter makes J^T J an arrow (a diagonal plus a few dense rows), where
#: the sparse path wins from a few dozen lines on (measured: 262 lines, 0.3 s dense against 30 ms sparse).
LINES_DENSE_LIMIT = 60


@dataclass
class BodyLayout:
    id: str
    size: tuple[int, int]
    S: float
    free: list[str]  # subset of f, fv, s, u0, v0, k1, k2
    K0: np.ndarray  # pixel K with priors enforced; fixed entries come from here
    aspect: float | None
    #: the lens distortion (k1, k2): its known values, or the start of free ones; None: a pinhole camera
    distortion0: tuple[float, float] | None = None


def _body_layout(body, size, K0, distortion0=None) -> BodyLayout:
    """`distortion0`: the start (k1, k2) of a distortion the body estimates (default none)."""
    free = []
    if body.focal_px is None:
        free.append("f")
    if body.aspect is None:
        free.append("fv")
    if body.skew is None:
        free.append("s")
    if body.principal_point is None:
        free += ["u0", "v0"]
    if body.distortion is None:
        free += ["k1", "k2"]
        k0 = tuple(float(v) for v in (distortion0 if distortion0 is not None else (0.0, 0.0)))
    elif isinstance(body.distortion, RadialDistortion):
        k0 = (float(body.distortion.k1), float(body.distortion.k2))
    else:
        k0 = None
    return BodyLayout(body.id, size, float(max(size)), free, enforce_priors(K0, body, size), body.aspect, k0)


@dataclass
class Layout:
    bodies: list[BodyLayout]
    photos: list[str]
    shapes: list[str]
    fixed_pose: set[str]  # shapes that are a group's frame
    photo_size: dict[str, int] = field(default_factory=dict)  # 6 (rotation, centre) or 3 (rotation: lines only)
    offsets: dict[tuple[str, str], int] = field(default_factory=dict)  # (block, id) -> first column
    n: int = 0


def _layout(problem: Problem, K: dict[str, np.ndarray], placement: Placement, distortion) -> tuple[Layout, list]:
    """The columns of the bundle's parameters (`Layout`), and the line observations it takes."""
    photos = [p for p in problem.photos if p.id in placement.R_photo]
    bodies = []
    for b in problem.bodies:
        ps = [p for p in photos if p.camera == b.id]
        if ps:
            bodies.append(_body_layout(b, ps[0].size, K[b.id], (distortion or {}).get(b.id)))
    shapes = [s.id for s in problem.shapes if s.id in placement.R_shape]
    fixed = {g.shapes[0].id for g in problem.groups if g.shapes}
    L = Layout(bodies=bodies, photos=[p.id for p in photos], shapes=shapes, fixed_pose=fixed)
    placed = set(L.photos)
    point_photos = {o.photo.id for o in problem.observations if o.photo.id in placed and o.shape.id in shapes}
    # Lines whose photo is placed and whose set has a direction (a set along an edge: of a shape solved here).
    line_observations = [
        o for o in problem.line_observations
        if o.photo.id in placed and o.shape.id in placement.line_directions
        and (not isinstance(o.shape.direction, dict) or o.shape.direction["shape"] in shapes)
    ]
    # A photo's block: its rotation, its centre when corners are marked in it (lines measure no position),
    # then one parameter per line marked in it (see `eliminable_blocks` for how the covariance uses them).
    L.photo_size = {pid: 6 if pid in point_photos else 3 for pid in L.photos}
    n = 0
    for b in bodies:
        L.offsets[("body", b.id)] = n
        n += len(b.free)
    for pid in L.photos:
        L.offsets[("photo", pid)] = n
        n += L.photo_size[pid]
        for o in line_observations:
            if o.photo.id == pid:
                L.offsets[("line", (pid, o.shape.id))] = n
                n += len(o.fits)
    for sid in shapes:
        if sid not in fixed:
            L.offsets[("pose", sid)] = n
            n += 6
        L.offsets[("form", sid)] = n
        n += len(placement.models[sid].free)
    for o in line_observations:
        if o.shape.direction is None and ("direction", o.shape.id) not in L.offsets:
            L.offsets[("direction", o.shape.id)] = n
            n += 2
    L.n = n
    return L, line_observations


@dataclass
class MarkRows:
    """One mark as the user placed it, and its rows of the residual vector (`Bundle.residuals`)."""

    kind: str  # "corner", "point" (a point's mark) or "line" (a lines set's line, all its points)
    shape: str
    photo: str
    label: str  # the corner's label, "P" for a point, the line's number from 1 (its points are "i.j")
    rows: np.ndarray


class Bundle:
    """The least-squares problem of one project (all groups at once)."""

    def __init__(self, problem: Problem, K: dict[str, np.ndarray], placement: Placement,
                 distortion: dict[str, tuple[float, float]] | None = None):
        """`distortion`: per body that estimates its lens distortion, the start (k1, k2) (default 0, 0)."""
        self.problem = problem
        self.placement = placement
        self.models = placement.models
        L, self.line_observations = _layout(problem, K, placement, distortion)
        bodies, shapes, fixed = L.bodies, L.shapes, L.fixed_pose
        self.layout = L
        self.body_index = {b.id: i for i, b in enumerate(bodies)}
        #: whether any body has a lens distortion (else every projection is a pinhole's, as before distortion)
        self.distorted = any(b.distortion0 is not None for b in bodies)
        self.photo_index = {pid: i for i, pid in enumerate(L.photos)}
        self.shape_index = {sid: i for i, sid in enumerate(shapes)}
        self.R0_photo = np.array([placement.R_photo[pid] for pid in L.photos]).reshape(-1, 3, 3)
        self.R0_shape = np.array([placement.R_shape[sid] for sid in shapes]).reshape(-1, 3, 3)
        self.movable_shapes = any(sid not in fixed for sid in shapes)
        # Shape points are concatenated; a mark refers to one of them.
        self.point_offset = {}
        k = 0
        for sid in shapes:
            self.point_offset[sid] = k
            k += len(self.models[sid].labels)
        self.n_points = k
        mb, mp, ms, mpt, uv, obs_slices = [], [], [], [], [], []
        row = 0
        self.observations = [
            o for o in problem.observations if o.photo.id in self.photo_index and o.shape.id in self.shape_index
        ]
        for o in self.observations:
            n_m = len(o.labels)
            mb += [self.body_index[o.photo.camera]] * n_m
            mp += [self.photo_index[o.photo.id]] * n_m
            ms += [self.shape_index[o.shape.id]] * n_m
            mpt += list(self.point_offset[o.shape.id] + o.point_index)
            uv.append(o.uv)
            obs_slices.append(slice(row, row + n_m))
            row += n_m
        # Points' marks follow the corners' (same projection, same rows per mark); their world positions come
        # from `PointTerms`, which adds its own columns after the bundle's.
        self.n_corner_marks = row
        self.points = PointTerms(self, problem, placement)
        mb += [self.body_index[problem.project.photo(pid).camera] for pid in self.points.mark_photo_id]
        mp += [self.photo_index[pid] for pid in self.points.mark_photo_id]
        uv.append(self.points.mark_uv)
        self.m_body, self.m_photo, self.m_shape = np.array(mb, int), np.array(mp, int), np.array(ms, int)
        self.m_point = np.array(mpt, int)
        self.uv = np.vstack(uv) if uv else np.zeros((0, 2))
        self.obs_slices = obs_slices
        self.lines = LineTerms(self, self.line_observations, placement.line_directions)
        self.m = 2 * len(self.uv) + self.lines.n_points
        self.W, self.line_w = _mark_whitening(problem, self.observations, self.points, self.line_observations)
        self.dense_limit = LINES_DENSE_LIMIT if self.lines.n_points else DENSE_LIMIT
        self._memo = None
        self._points = _LocalPoints(self)
        self._columns()

    def _whiten(self, corner: np.ndarray, line: np.ndarray | None = None):
        """Corner rows (nm, 2, ...) and line rows (np, ...; None: none given) of residuals or Jacobian columns,
        weighted."""
        if self.W is not None:
            corner = np.einsum("mij,mj...->mi...", self.W, corner)
        if self.line_w is not None and line is not None:
            line = line * self.line_w.reshape((-1,) + (1,) * (line.ndim - 1))
        return corner, line

    # ------------------------------------------------------------------ parameters
    def x0(self) -> np.ndarray:
        x = np.zeros(self.layout.n)
        for b in self.layout.bodies:
            o = self.layout.offsets[("body", b.id)]
            K = b.K0
            vals = {
                "f": K[0, 0] / b.S,
                "fv": K[1, 1] / b.S,
                "s": K[0, 1] / b.S,
                "u0": (K[0, 2] - b.size[0] / 2) / b.S,
                "v0": (K[1, 2] - b.size[1] / 2) / b.S,
                **(dict(zip(("k1", "k2"), b.distortion0)) if b.distortion0 is not None else {}),
            }
            x[o : o + len(b.free)] = [vals[k] for k in b.free]
        for pid in self.layout.photos:
            o = self.layout.offsets[("photo", pid)]
            if self.layout.photo_size[pid] == 6:
                x[o + 3 : o + 6] = -self.placement.R_photo[pid].T @ self.placement.t_photo[pid]
        for sid in self.layout.shapes:
            if sid not in self.layout.fixed_pose:
                o = self.layout.offsets[("pose", sid)]
                x[o + 3 : o + 6] = self.placement.o_shape[sid]
            o = self.layout.offsets[("form", sid)]
            x[o : o + len(self.models[sid].free)] = self.placement.x_shape[sid]
        self.points.fill_x0(x)
        return x

    def intrinsics(self, x) -> np.ndarray:
        """Per body (fu, fv, s, u0, v0) in pixels: nb x 5."""
        out = np.zeros((len(self.layout.bodies), 5))
        for i, b in enumerate(self.layout.bodies):
            o = self.layout.offsets[("body", b.id)]
            v = dict(zip(b.free, x[o : o + len(b.free)]))
            K = b.K0
            fu = b.S * v["f"] if "f" in v else K[0, 0]
            fv = b.S * v["fv"] if "fv" in v else b.aspect * fu
            s = b.S * v["s"] if "s" in v else K[0, 1]
            u0 = b.size[0] / 2 + b.S * v["u0"] if "u0" in v else K[0, 2]
            v0 = b.size[1] / 2 + b.S * v["v0"] if "v0" in v else K[1, 2]
            out[i] = fu, fv, s, u0, v0
        return out

    def distortion(self, x) -> np.ndarray:
        """Per body (k1, k2): nb x 2 (zeros for a pinhole camera)."""
        out = np.zeros((len(self.layout.bodies), 2))
        for i, b in enumerate(self.layout.bodies):
            if b.distortion0 is None:
                continue
            out[i] = b.distortion0
            o = self.layout.offsets[("body", b.id)]
            for j, name in enumerate(b.free):
                if name in ("k1", "k2"):
                    out[i, ("k1", "k2").index(name)] = x[o + j]
        return out

    def body_distortion(self, x, body_id) -> tuple[float, float] | None:
        """(k1, k2) of a body, or None for a pinhole camera."""
        i = self.body_index[body_id]
        return None if self.layout.bodies[i].distortion0 is None else tuple(float(v) for v in self.distortion(x)[i])

    def K(self, x, body_id) -> np.ndarray:
        fu, fv, s, u0, v0 = self.intrinsics(x)[self.body_index[body_id]]
        return np.array([[fu, s, u0], [0.0, fv, v0], [0.0, 0.0, 1.0]])

    def photo_poses(self, x):
        """Rotation vectors, camera_from_world rotations and camera centres (world)."""
        L = self.layout
        o = np.array([L.offsets[("photo", pid)] for pid in L.photos], int).reshape(-1, 1)
        rho = x[o + np.arange(3)]
        C = np.zeros_like(rho)  # a photo with lines only sits at the world origin (no position is measured)
        has = np.array([L.photo_size[pid] == 6 for pid in L.photos], bool)
        C[has] = x[o[has] + 3 + np.arange(3)]
        return rho, rotvec_to_matrix(rho) @ self.R0_photo, C

    def eliminable_blocks(self) -> list[np.ndarray]:
        """Column blocks no residual couples to each other (for the covariance's Schur complement).

        A photo's pose is one (photos share no rows); where lines are marked in the photo, its pose couples
        to each of their parameters, so the pose stays with the rest and each line's phi is a block alone.
        """
        L = self.layout
        lined = {o.photo.id for o in self.line_observations}
        blocks = [L.offsets[("photo", pid)] + np.arange(L.photo_size[pid]) for pid in L.photos if pid not in lined]
        return blocks + [np.array([c]) for c in self.lines.l_col]

    def photo_translations(self, x) -> np.ndarray:
        _, R, C = self.photo_poses(x)
        return -np.einsum("pij,pj->pi", R, C)

    def shape_poses(self, x):
        ns = len(self.layout.shapes)
        if not self.movable_shapes:  # every shape is a group's frame
            return np.zeros((ns, 3)), self.R0_shape, np.zeros((ns, 3))
        delta, o_s = np.zeros((ns, 3)), np.zeros((ns, 3))
        for i, sid in enumerate(self.layout.shapes):
            if sid not in self.layout.fixed_pose:
                o = self.layout.offsets[("pose", sid)]
                delta[i], o_s[i] = x[o : o + 3], x[o + 3 : o + 6]
        return delta, rotvec_to_matrix(delta) @ self.R0_shape, o_s

    def form(self, x, sid) -> np.ndarray:
        o = self.layout.offsets[("form", sid)]
        return x[o : o + len(self.models[sid].free)]

    def local_points(self, x) -> np.ndarray:  # every shape's points in its own frame, stacked (`point_offset`)
        return self._points.at(x) if self.layout.shapes else np.zeros((0, 3))

    @property
    def _memo(self):  # (x, `_forward_uncached` at x) for the last x, or None
        return self._forward_memo

    @_memo.setter
    def _memo(self, value) -> None:  # reset where what x does not show changed: the lines' memo goes with it
        self._forward_memo = value
        if value is None and getattr(self, "lines", None) is not None:
            self.lines.memo = None

    def forget(self, shape_id: str | None = None) -> None:
        """Drop what the last x computed (a prior moved: x does not show it); `shape_id`: the shape it moved."""
        self._memo = None
        if shape_id is not None:
            self._points.moved.add(shape_id)

    # ------------------------------------------------------------------ model
    def _forward(self, x):
        # least_squares asks for the residuals and the Jacobian at the same x.
        if self._memo is not None and np.array_equal(self._memo[0], x):
            return self._memo[1]
        out = self._forward_uncached(x)
        self._memo = (x.copy(), out)
        return out

    def _forward_uncached(self, x):
        intr = self.intrinsics(x)
        rho, Rp, Cp = self.photo_poses(x)
        delta, Rs, os_ = self.shape_poses(x)
        P = self.local_points(x)[self.m_point]
        q = np.einsum("mij,mj->mi", Rs[self.m_shape], P)  # shape-rotated local point
        Xw = q + os_[self.m_shape]
        if self.points.n_marks:
            Xw = np.vstack([Xw, self.points.mark_positions(x)])
        # x_cam = R (X - C): a photo turns about its own centre, so far from the
        # origin its rotation and position stay decoupled (with t they are not).
        xc = np.einsum("mij,mj->mi", Rp[self.m_photo], Xw - Cp[self.m_photo])
        return intr, rho, Rp, Cp, delta, Rs, P, q, Xw, xc

    def project_marks(self, x) -> np.ndarray:
        intr, *_, xc = self._forward(x)
        return self.project_camera_points(intr, self.distortion(x), xc, self.m_body)

    def project_camera_points(self, intr, dist, xc, body, jacobian: bool = False):
        """Pixels where the photo shows camera-frame points `xc` (n x 3) of bodies `body` (n indices):
        pinhole x = (X/Z, Y/Z), the body's radial distortion x_d = x (1 + k1 r^2 + k2 r^4), then K.

        `intr`: `intrinsics(x)`, `dist`: `distortion(x)`. With `jacobian`, also returns d uv / d xc
        (n x 2 x 3) and d uv / d (the body's free parameters, in its `free` order, padded to the widest
        body) (n x 2 x maxb): the one place a camera point becomes pixels, so every term shares it.
        """
        k = intr[body]
        z = xc[:, 2]
        a, b = xc[:, 0] / z, xc[:, 1] / z
        kd = dist[body]
        s2 = a * a + b * b
        factor = 1.0 + kd[:, 0] * s2 + kd[:, 1] * s2 * s2
        ad, bd = a * factor, b * factor
        uv = np.column_stack([k[:, 0] * ad + k[:, 2] * bd + k[:, 3], k[:, 1] * bd + k[:, 4]])
        if not jacobian:
            return uv
        n = len(xc)
        K2 = np.zeros((n, 2, 2))
        K2[:, 0, 0], K2[:, 0, 1], K2[:, 1, 1] = k[:, 0], k[:, 2], k[:, 1]
        # d uv / d xc = K2 (d x_d / d x) (d x / d xc)
        Jn = np.zeros((n, 2, 3))
        Jn[:, 0, 0] = Jn[:, 1, 1] = 1.0 / z
        Jn[:, 0, 2], Jn[:, 1, 2] = -a / z, -b / z
        ab = np.column_stack([a, b])
        Jpi = K2 @ distort_jacobian(ab, kd[:, 0], kd[:, 1]) @ Jn  # (each point's own k1, k2 broadcast)
        return uv, Jpi, _body_jacobian(self.layout.bodies, body, ad, bd, s2, ab, K2)

    def residuals(self, x) -> np.ndarray:
        """Corners: projected - marked (u, v per mark), then lines: signed distances (one per marked point)."""
        corner, line = self._whiten(self.project_marks(x) - self.uv, self.lines.residuals(x))
        return np.concatenate([corner.ravel(), line])

    def mark_rows(self) -> list[MarkRows]:
        """Every mark with its rows: a corner's or a point's two (u, v), a line's one a point (its distances)."""
        out = []
        for o, sl in zip(self.observations, self.obs_slices):
            out += [MarkRows("corner", o.shape.id, o.photo.id, lab, 2 * k + np.arange(2))
                    for k, lab in zip(range(sl.start, sl.stop), o.labels)]
        nc = self.n_corner_marks
        for k, (pid, i) in enumerate(zip(self.points.mark_photo_id, self.points.mark_point)):
            out.append(MarkRows("point", self.points.order[i].id, pid, POINT_LABEL, 2 * (nc + k) + np.arange(2)))
        row0 = 2 * len(self.uv)
        for o, sl in zip(self.lines.observations, self.lines.slices):
            order = np.argsort(o.line_of_point, kind="stable")  # each line's points, in the order marked
            ends = np.cumsum(np.bincount(o.line_of_point, minlength=len(o.fits)))[:-1]
            out += [MarkRows("line", o.shape.id, o.photo.id, str(i + 1), rows)
                    for i, rows in enumerate(np.split(row0 + sl.start + order, ends))]
        return out

    def unwhiten(self, rows: np.ndarray, values: np.ndarray) -> np.ndarray:
        """Whitened residual `values` of a mark's `rows` back in pixels (a snapped mark's weight undone)."""
        values = np.asarray(values, float)
        nc = 2 * len(self.uv)
        if rows[0] < nc:  # a corner's or a point's two rows
            return values if self.W is None else np.linalg.solve(self.W[rows[0] // 2], values)
        return values if self.line_w is None else values / self.line_w[rows - nc]

    def depths(self, x) -> np.ndarray:
        return self._forward(x)[-1][:, 2]

    def _columns(self):
        """Column indices of every block of the Jacobian, per mark."""
        L = self.layout
        nm = len(self.uv)
        maxb = max((len(b.free) for b in L.bodies), default=0)
        self.cb = -np.ones((nm, maxb), int)
        for i, b in enumerate(L.bodies):
            o = L.offsets[("body", b.id)]
            self.cb[self.m_body == i, : len(b.free)] = o + np.arange(len(b.free))
        self.cp = np.array([L.offsets[("photo", pid)] for pid in L.photos], int)[self.m_photo][:, None] + np.arange(6)
        self.cs = -np.ones((nm, 6), int)
        maxf = max((len(self.models[s].free) for s in L.shapes), default=0)
        self.cf = -np.ones((nm, max(maxf, 1)), int)
        for i, sid in enumerate(L.shapes):
            sel = np.flatnonzero(self.m_shape == i)  # corner marks only (points' marks follow them)
            if sid not in L.fixed_pose:
                self.cs[sel] = L.offsets[("pose", sid)] + np.arange(6)
            nf = len(self.models[sid].free)
            self.cf[sel, :nf] = L.offsets[("form", sid)] + np.arange(nf)

    def scale_column(self, x, sid: str) -> np.ndarray:
        """d residuals / d log(size) of shape `sid`, scaled about its origin with its pose kept (length m).

        Not a parameter when the size is held; the solver uses it to ask whether holding it is free.
        """
        intr, rho, Rp, Cp, delta, Rs, P, q, Xw, xc = self._forward(x)
        _, Jpi, _ = self.project_camera_points(intr, self.distortion(x), xc, self.m_body, jacobian=True)
        sel = np.flatnonzero(self.m_shape == self.shape_index[sid])
        col = np.zeros((len(self.uv), 2))
        d_cam = np.einsum("mij,mj->mi", Rp[self.m_photo[sel]], q[sel])  # d x_cam = R_photo R_shape P
        col[sel] = np.einsum("mij,mj->mi", Jpi[sel], d_cam)
        if self.points.n_marks:  # points on the shape's faces scale with it
            nc = self.n_corner_marks
            d_pts = np.einsum("mij,mj->mi", Rp[self.m_photo[nc:]], self.points.scale_derivative(x, self.shape_index[sid]))
            col[nc:] = np.einsum("mij,mj->mi", Jpi[nc:], d_pts)
        col, _ = self._whiten(col)
        return np.concatenate([col.ravel(), np.zeros(self.lines.n_points)])  # scaling turns no direction

    def jacobian_blocks(self, x):
        """(values, rows, cols) of the non-zero entries."""
        if not len(self.uv) and self.lines.n_points:  # lines alone (detected segments): no corner's or point's rows
            return _line_blocks(self, x)
        L = self.layout
        intr, rho, Rp, Cp, delta, Rs, P, q, Xw, xc = self._forward(x)
        nm = len(self.uv)
        _, Jpi, Jb = self.project_camera_points(intr, self.distortion(x), xc, self.m_body, jacobian=True)
        vals, cols = [], []
        # intrinsics (and the lens distortion)
        vals.append(Jb)
        cols.append(self.cb)
        # photo pose: d(R (X - C))/d rho = -[x_cam]x J_l(rho), d/dC = -R
        Jl_p = left_jacobian(rho)[self.m_photo]
        d_rho = -skew(xc) @ Jl_p
        JR = Jpi @ Rp[self.m_photo]
        vals.append(np.concatenate([Jpi @ d_rho, -JR], axis=2))
        cols.append(self.cp)
        # shape pose (corner marks; a point's rows are zero here and get theirs from `PointTerms`)
        nc = self.n_corner_marks
        if self.movable_shapes:
            Jl_s = left_jacobian(delta)[self.m_shape]
            d_delta = -skew(q) @ Jl_s
            vals.append(_pad_rows(np.concatenate([JR[:nc] @ d_delta, JR[:nc]], axis=2), nm))
            cols.append(self.cs)
        # shape form
        maxf = self.cf.shape[1]
        D = np.zeros((self.n_points, 3, maxf))
        for sid in L.shapes:
            nf = len(self.models[sid].free)
            if nf:
                o = self.point_offset[sid]
                Jm = self.models[sid].jacobian(self.form(x, sid))
                D[o : o + Jm.shape[0], :, :nf] = Jm
        JRs = JR[:nc] @ Rs[self.m_shape]
        vals.append(_pad_rows(JRs @ D[self.m_point], nm))
        cols.append(self.cf)
        V = np.concatenate(vals, axis=2)  # nm x 2 x ncols
        C = np.concatenate(cols, axis=1)  # nm x ncols
        if self.W is not None:  # a mark's two rows mix, over the same columns
            V, _ = self._whiten(V)
        rows = (2 * np.arange(nm))[:, None, None] + np.arange(2)[None, :, None]
        rows = np.broadcast_to(rows, V.shape)
        Cb = np.broadcast_to(C[:, None, :], V.shape)
        keep = Cb >= 0
        pv, pr, pc = self.points.jacobian_blocks(x, JR[nc:], 2 * nc)
        if not self.lines.n_points and not len(pv):
            return V[keep], rows[keep], Cb[keep]
        lv, lr, lc = _line_blocks(self, x)
        return (np.concatenate([V[keep], pv, lv]), np.concatenate([rows[keep], pr, lr]),
                np.concatenate([Cb[keep], pc, lc]))

    def jacobian(self, x, sparse: bool | None = None):
        v, r, c = self.jacobian_blocks(x)
        sparse = self.layout.n > self.dense_limit if sparse is None else sparse
        if sparse:
            return scipy.sparse.csr_matrix((v, (r, c)), shape=(self.m, self.layout.n))
        J = np.zeros((self.m, self.layout.n))
        np.add.at(J, (r, c), v)
        return J

    # ------------------------------------------------------------------ solving
    def solve(self, x0=None, max_nfev=None, tol=1e-10, max_iter=None):
        """Refine from x0; returns (x, info) with info nfev, status, message, cost. `max_nfev` bounds the residual
        evaluations of the dense solvers, `max_iter` the iterations of the sparse one (default: `max_nfev`, else
        100): with an analytic Jacobian an iteration costs the same whatever the number of parameters."""
        x0 = self.x0() if x0 is None else x0
        n = self.layout.n
        if n == 0:
            return x0, {"nfev": 0, "status": 1, "message": "nothing to refine", "cost": 0.5 * float(self.residuals(x0) @ self.residuals(x0))}
        if n > self.dense_limit:
            return sparse_gauss_newton(
                self.residuals, lambda x: self.jacobian(x, sparse=True), x0, max_iter=max_iter or max_nfev or 100,
                tol=tol)
        # MINPACK's Levenberg-Marquardt where there are at least as many residuals as unknowns, else a trust region
        dense = ({"method": "lm", "max_nfev": max_nfev or 100 * (n + 1)} if self.m >= n
                 else {"method": "trf", "tr_solver": "exact", "max_nfev": max_nfev or 200})
        res = scipy.optimize.least_squares(self.residuals, x0, jac=lambda x: self.jacobian(x, sparse=False),
                                           xtol=tol, ftol=tol, gtol=tol, x_scale="jac", **dense)
        return res.x, {"nfev": res.nfev, "status": res.status, "message": res.message, "cost": res.cost}



class _LocalPoints:
    """A bundle's shapes' local points, stacked, kept for the last x: the contradicted-prior test moves one prior at
    a time at one x, and only the shapes whose model it moved (`moved`, from `Bundle.forget`) are recomputed (100
    boxes' points were recomputed for each of their 300 angles)."""

    def __init__(self, bundle):
        self.bundle, self.x, self.P, self.moved = bundle, None, None, set()

    def at(self, x) -> np.ndarray:
        b = self.bundle
        if self.x is not None and np.array_equal(self.x, x):
            P = self.P
            if self.moved:
                P = P.copy()  # (a caller may hold the old array)
                for sid in self.moved:
                    Ps = b.models[sid].points(b.form(x, sid))
                    P[b.point_offset[sid] : b.point_offset[sid] + len(Ps)] = Ps
        else:
            P = np.vstack([b.models[sid].points(b.form(x, sid)) for sid in b.layout.shapes])
        self.moved.clear()
        self.x, self.P = np.array(x, copy=True), P
        return P


def _line_blocks(bundle, x):
    """(values, rows, cols) of a bundle's lines' Jacobian rows (after the corners' and points'), weighted."""
    row0 = 2 * len(bundle.uv)
    lv, lr, lc = bundle.lines.jacobian_blocks(x, row0)
    if bundle.line_w is not None:
        lv = lv * bundle.line_w[lr - row0]
    return lv, lr, lc


def _body_jacobian(bodies: list[BodyLayout], body, ad, bd, s2, ab, K2) -> np.ndarray:
    """d uv / d each body's free parameters (n x 2 x the widest body's count), for
    `Bundle.project_camera_points`: `ad`, `bd` the distorted normalised point, `s2` its undistorted r^2,
    `ab` the undistorted point, `K2` K's 2 x 2 part per point."""
    n = len(body)
    maxb = max((len(bl.free) for bl in bodies), default=0)
    Jb = np.zeros((n, 2, maxb))
    for i, bl in enumerate(bodies):
        sel = body == i
        if not sel.any():
            continue
        for j, name in enumerate(bl.free):
            if name == "f":
                Jb[sel, 0, j] = bl.S * ad[sel]
                if "fv" not in bl.free:
                    Jb[sel, 1, j] = bl.S * bl.aspect * bd[sel]
            elif name == "fv":
                Jb[sel, 1, j] = bl.S * bd[sel]
            elif name == "s":
                Jb[sel, 0, j] = bl.S * bd[sel]
            elif name == "u0":
                Jb[sel, 0, j] = bl.S
            elif name == "v0":
                Jb[sel, 1, j] = bl.S
            else:  # k1, k2: d x_d / d k = x r^2, x r^4, through K
                power = s2[sel] if name == "k1" else s2[sel] ** 2
                Jb[sel, :, j] = np.einsum("nij,nj->ni", K2[sel], ab[sel] * power[:, None])
    return Jb


def _mark_whitening(problem: Problem, observations, points: PointTerms, line_observations) -> tuple:
    """The marks' whitening (core.solving.mark_weights): ``W`` (nm, 2, 2) for the corners and ``line_w``
    (one a point) for the lines, each None when no mark has a covariance (then nothing is weighted).

    Every residual and Jacobian row goes through it, so the solve, its covariance and the marking noise
    estimate all see residuals in units of a clicked mark; results report residuals in pixels.
    """
    sigma0 = mark_weights.scale_px(problem.project)
    blocks = [mark_weights.corner_whiteners(o.shape, o.photo.id, o.labels, sigma0) for o in observations]
    # The points' marks follow the corners' rows, weighted the same way (`PointTerms.mark_W`, which also
    # whitens the points' own Jacobian columns).
    points_W = points.mark_W
    W = None
    if any(b is not None for b in blocks) or points_W is not None:
        W = np.concatenate([np.tile(np.eye(2), (len(o.labels), 1, 1)) if b is None else b
                            for o, b in zip(observations, blocks)]
                           + [np.tile(np.eye(2), (points.n_marks, 1, 1)) if points_W is None else points_W])
    # A line point's weight is across its marked line (the fit's normal: its model line's, to first order).
    line_blocks = [mark_weights.line_weights(o.shape, o.photo.id, o.labels,
                                             [o.fits[i].normal for i in o.line_of_point], sigma0)
                   for o in line_observations]
    line_w = None
    if any(b is not None for b in line_blocks):
        line_w = np.concatenate([np.ones(len(o.labels)) if b is None else b
                                 for o, b in zip(line_observations, line_blocks)])
    return W, line_w


def _pad_rows(a: np.ndarray, n: int) -> np.ndarray:
    """`a` with zero rows appended up to n rows (a block the points' marks do not touch)."""
    return a if len(a) == n else np.concatenate([a, np.zeros((n - len(a),) + a.shape[1:])])


def sparse_gauss_newton(fun, jac, x0, max_iter=100, tol=1e-10):
    """Damped Gauss-Newton on sparse normal equations, for large bundle problems.

    `least_squares` offers sparse Jacobians only with its iterative LSMR
    trust-region step, which on bundle problems converges slowly and short of
    the optimum (measured on a 50-photo, 25-box street: 300 evaluations in
    11 s, cost 108.08, where this reaches 107.65 in a few iterations). The
    normal matrix of a bundle adjustment is small and sparse, so each step
    here is a direct sparse LU solve of the Jacobi-scaled normal equations.

    The step is Gauss-Newton's, shortened by a backtracking line search; only
    when no length along it decreases the cost does a Levenberg-Marquardt
    damping take over for that step. A long chain of photos (a street) makes
    the problem ill-conditioned along a smooth bending of the whole chain,
    which Levenberg-Marquardt damps most: measured on 200 photos of 100 boxes,
    55 iterations with Nielsen's damping against 5 here.
    """
    x = np.array(x0, float)
    r = fun(x)
    cost = 0.5 * float(r @ r)
    nfev, status, message = 1, 0, "the maximum number of iterations was reached"
    lam = 0.0
    for _ in range(max_iter):
        J = jac(x)
        A = (J.T @ J).tocsc()
        g = J.T @ r
        D = A.diagonal().copy()
        D[D <= 0] = 1.0
        if np.max(np.abs(g) / np.sqrt(D)) <= tol * max(1.0, np.sqrt(2 * cost)):
            status, message = 1, "the gradient vanished"
            break
        d = np.sqrt(D)
        As = scaled(A, 1.0 / d)
        eye = scipy.sparse.identity(len(x), format="csc")
        accepted = False
        for _attempt in range(30):
            try:
                lu = scipy.sparse.linalg.splu((As + max(lam, 1e-12) * eye).tocsc(), permc_spec="COLAMD")
                step = -lu.solve(g / d) / d
            except RuntimeError:  # numerically singular: damp
                lam = max(10 * lam, 1e-6)
                continue
            alpha = 1.0
            for _halving in range(6 if lam == 0.0 else 1):
                r_new = fun(x + alpha * step)
                nfev += 1
                cost_new = 0.5 * float(r_new @ r_new)
                if cost_new < cost:
                    accepted = True
                    break
                alpha *= 0.5
            if accepted:
                break
            lam = max(10 * lam, 1e-6)  # no decrease along Gauss-Newton's step: damp
        if not accepted:
            status, message = 3, "no step decreases the cost"
            break
        step = alpha * step
        # hypot.reduce, not linalg.norm: a runaway step on absurd input (photos 2^31 px high) overflows a sum of
        # squares (NumPy 2's norm warns there), its length does not
        small_step = np.hypot.reduce(step) <= tol * (np.hypot.reduce(x) + tol)
        small_gain = cost - cost_new <= tol * cost
        x, r, cost = x + step, r_new, cost_new
        lam = 0.0 if lam <= 1e-6 else lam / 10.0
        if small_step or small_gain:
            status, message = 2, "the cost stopped decreasing"
            break
    return x, {"nfev": nfev, "status": status, "message": message, "cost": cost}
