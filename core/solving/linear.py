"""The paper's linear calibration: every prior as a linear equation in omega.

Paper §2.1-§2.2.1, generalised to any mix of photos, bodies, boxes and
trapezia. The unknowns are one 6-vector w_b per camera body: the image of
the absolute conic normalised to unit determinant, ``omega^ = omega /
det(omega)^(1/3)``, which every photo of the body shares exactly.

- Two photos that see one box with >= 6 corners are tied by the infinite
  homography ``H = M~_ka M~_kb^-1`` (eq. 36, ``M~ = M / det(M)^(1/3)``):
  ``omega^_b = H^T omega^_a H`` (eq. 37). The determinant normalisation makes
  the scale exact, so across bodies this is a linear equation between w_a and
  w_b, and within one body it is the paper's ``H^T w H = w`` (five equations
  that a body shared by two photos adds). Each photo is tied to the box's
  first photo directly, never through a chain of photos.

Equations: Table 1 priors of boxes (right angles, known ratios, angle with
ratio), eqs. (20)-(23) for trapezia (right angle, known t, angle with t,
isosceles), Table 2 priors of bodies (zero skew, known aspect, known
principal point — written as ``omega p = lambda e3``, valid in any
coordinates — and a known focal length when the principal point is known),
and ``v_i^T omega v_j = 0`` for the vanishing points of two world axes that
lines sets show in one photo (`lines.omega_rows`).
The null vector of each component's stacked, row-normalised system is w.

Work is in each photo's normalised coordinates (``geometry.normalizer``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .checks import ASPECT_RANGE, FOCAL_RANGE, PRINCIPAL_POINT_RANGE
from ..base.geometry import K_from_omega, normalizer, omega_from_vec, sym_row
from .problem import Observation, Problem
from .lines import omega_rows
from ..model.shapes import KnownLengths
from ..base.unionfind import UnionFind

E1, E2, E3 = np.eye(3)


@dataclass
class LinearCalibration:
    """Per body a pixel K (priors enforced) or the reason it could not be found."""

    K: dict[str, np.ndarray] = field(default_factory=dict)
    failures: dict[str, str] = field(default_factory=dict)
    #: bodies whose marks and priors give too few independent conditions (rather than conditions no camera meets)
    too_few: set = field(default_factory=set)
    omega: dict[str, np.ndarray] = field(default_factory=dict)  # photo id -> normalised omega^
    components: list[list[str]] = field(default_factory=list)  # photo ids per calibration component


def _det_normalised(M: np.ndarray) -> np.ndarray | None:
    d = np.linalg.det(M)
    if not np.isfinite(d) or abs(d) < 1e-300:
        return None
    return M / np.cbrt(d)


def _known_ratio(lengths: KnownLengths, x: str, y: str) -> float | None:
    """|y| / |x| when the priors fix it."""
    if lengths.cls[x] == lengths.cls[y]:
        return lengths.coef[y] / lengths.coef[x]
    if lengths.is_fixed(x) and lengths.is_fixed(y):
        lx = lengths.coef[x] * lengths.fixed[lengths.cls[x]]
        ly = lengths.coef[y] * lengths.fixed[lengths.cls[y]]
        return ly / lx
    return None


_BOX_PAIRS = (("ab", "a", "b"), ("bc", "b", "c"), ("ca", "c", "a"))


def _angle_rows(x, y, angle_deg, ratio):
    """Rows for a known angle between image vectors x, y (|y| = ratio |x| if known)."""
    if angle_deg is None:
        return []
    if abs(angle_deg - 90.0) < 1e-9:
        return [sym_row(x, y)]
    if ratio is not None:
        return [sym_row(x, y) - ratio * np.cos(np.radians(angle_deg)) * sym_row(x, x)]
    return []  # quadratic in omega: left to the bundle adjustment


def shape_rows(obs: Observation) -> list[np.ndarray]:
    """Linear equations on the omega of the observation's photo that its shape's priors give."""
    shape = obs.shape
    rows: list[np.ndarray] = []
    if shape.kind == "trapezium":
        v = obs.planar
        v12, v13, v24 = v.v12, v.v13, v.v24
        rows += _angle_rows(v12, v13, shape.angle_deg, shape.t)
        if shape.t is not None:
            rows.append(sym_row(v13, v13) - shape.t**2 * sym_row(v12, v12))  # eq. (4) with t known
        if shape.isosceles and abs(shape.r - 1.0) > 1e-12:
            rows.append(sym_row(v13, v13) - sym_row(v24, v24))  # eq. (21)
        return rows
    lengths = KnownLengths("abc", shape.lengths, shape.ratios, f"shapes[{shape.id!r}].known")
    if obs.box is not None:
        cols = {"a": obs.box.M[:, 0], "b": obs.box.M[:, 1], "c": obs.box.M[:, 2]}
        pairs = _BOX_PAIRS
    else:
        e1, e2 = obs.planar_edges
        cols = {e1: obs.planar.v12, e2: obs.planar.v13}
        pairs = [p for p in _BOX_PAIRS if p[1] in cols and p[2] in cols]
    for name, x, y in pairs:
        ratio = _known_ratio(lengths, x, y)
        rows += _angle_rows(cols[x], cols[y], shape.angles_deg.get(name), ratio)
    names = [n for n in "abc" if n in cols]
    for i, x in enumerate(names):
        for y in names[i + 1 :]:
            ratio = _known_ratio(lengths, x, y)
            if ratio is not None:
                rows.append(sym_row(cols[y], cols[y]) - ratio**2 * sym_row(cols[x], cols[x]))
    return rows


def body_rows(body, N: np.ndarray) -> list[np.ndarray]:
    """Table 2: the camera priors as linear equations on omega (normalised coordinates N)."""
    h1, h2 = E1, E2
    rows = []
    zero_skew = body.skew is not None and abs(body.skew) < 1e-12
    if zero_skew:
        rows.append(sym_row(h1, h2))
        if body.aspect is not None:
            rows.append(sym_row(h1, h1) - body.aspect**2 * sym_row(h2, h2))
    pp = principal_point_px(body, N)
    if pp is not None:
        hp = N @ np.array([pp[0], pp[1], 1.0])
        rows += [sym_row(h1, hp), sym_row(h2, hp)]
        if body.focal_px is not None:
            f = body.focal_px * N[0, 0]
            rows.append(f * f * sym_row(h1, h1) - sym_row(hp, hp))
    return rows


def principal_point_px(body, N: np.ndarray) -> tuple[float, float] | None:
    """The body's known principal point in pixels, or None when it is unknown."""
    if body.principal_point is None:
        return None
    if body.principal_point == "center":
        Ni = np.linalg.inv(N)
        c = Ni @ np.array([0.0, 0.0, 1.0])
        return float(c[0]), float(c[1])
    return body.principal_point


def enforce_priors(K: np.ndarray, body, size) -> np.ndarray:
    """K with the body's known values put in (the bundle keeps them fixed)."""
    fu, s, u0, fv, v0 = K[0, 0], K[0, 1], K[0, 2], K[1, 1], K[1, 2]
    if body.focal_px is not None:
        fu = body.focal_px
    if body.aspect is not None:
        fv = body.aspect * fu
    if body.skew is not None:
        s = body.skew
    if body.principal_point == "center":
        u0, v0 = size[0] / 2.0, size[1] / 2.0
    elif body.principal_point is not None:
        u0, v0 = body.principal_point
    return np.array([[fu, s, u0], [0.0, fv, v0], [0.0, 0.0, 1.0]])


def plausible(K: np.ndarray, size) -> bool:
    """A camera a real lens could be: the ranges of `checks` (focal length, aspect, principal point)."""
    w, h = size
    S = max(w, h)
    fu, fv = K[0, 0], K[1, 1]
    lo, hi = FOCAL_RANGE[0] * S, FOCAL_RANGE[1] * S
    if not (lo < fu < hi and lo < fv < hi):
        return False
    if not ASPECT_RANGE[0] < fv / fu < ASPECT_RANGE[1]:
        return False
    a, b = PRINCIPAL_POINT_RANGE
    return a * w < K[0, 2] < b * w and a * h < K[1, 2] < b * h


def box_links(problem: Problem) -> list[tuple[str, str, np.ndarray]]:
    """Pairs of photos seeing one box (>= 6 corners), with H mapping photo b's vectors into photo a's.

    ``omega^_b = H^T omega^_a H`` with ``H = M~_ka M~_kb^-1`` (eqs. 36-37).
    Each photo is paired with the box's first photo only: no chains, so no
    error accumulates along a street of photos.
    """
    first: dict[str, tuple[str, np.ndarray]] = {}
    links = []
    for obs in problem.observations:
        if obs.box is None:
            continue
        Mt = _det_normalised(obs.box.M)
        if Mt is None:
            continue
        if obs.shape.id not in first:
            first[obs.shape.id] = (obs.photo.id, Mt)
            continue
        pa, Ma = first[obs.shape.id]
        H = Ma @ np.linalg.inv(Mt)
        links.append((pa, obs.photo.id, H / np.cbrt(np.linalg.det(H))))
    return links


def _transfer_rows(Ha: np.ndarray, Hb: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """Rows of Ha^T w_a Ha - Hb^T w_b Hb = 0 (six entries), as (coeffs on w_a, coeffs on w_b)."""
    return [
        (sym_row(Ha[:, i], Ha[:, j]), -sym_row(Hb[:, i], Hb[:, j]))
        for i, j in ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))
    ]


def calibrate(problem: Problem) -> LinearCalibration:
    """One unknown omega^ (det-normalised, in normalised coordinates) per camera body."""
    photos = problem.photos
    body_of = {p.id: problem.body_of(p) for p in photos}
    N = {p.id: normalizer(p.size) for p in photos}
    bodies = [b.id for b in problem.bodies]
    index = {b: i for i, b in enumerate(bodies)}
    I3 = np.eye(3)
    # rows as (list of (body index, 6 coefficients))
    rows: list[list[tuple[int, np.ndarray]]] = []
    for o in problem.observations:
        bi = index[body_of[o.photo.id].id]
        rows += [[(bi, r)] for r in shape_rows(o)]
    for p in photos:  # lines: orthogonal world axes with vanishing points in one photo
        mine = [o for o in problem.line_observations if o.photo.id == p.id]
        rows += [[(index[body_of[p.id].id], r)] for r in omega_rows(mine)]
    for b in problem.bodies:
        pid = next(p.id for p in photos if p.camera == b.id)
        rows += [[(index[b.id], r)] for r in body_rows(b, N[pid])]
    for pa, pb, H in box_links(problem):
        ba, bb = index[body_of[pa].id], index[body_of[pb].id]
        # omega^_pb = H^T omega^_pa H: rows in w_bb minus transferred w_ba.
        for ra, rb in _transfer_rows(I3, H):
            # ra acts on omega^_pb (= w_bb), rb on omega^_pa (= w_ba) through H
            if ba == bb:
                rows.append([(bb, ra + rb)])
            else:
                rows.append([(bb, ra), (ba, rb)])
    # Independent systems: bodies connected by transfer rows.
    uf = UnionFind(range(len(bodies)))
    for row in rows:
        for (i, _), (j, _) in zip(row, row[1:]):
            uf.union(j, i)
    out = LinearCalibration()
    for members in uf.groups().values():
        local = {b: k for k, b in enumerate(members)}
        A = []
        for row in rows:
            if uf.find(row[0][0]) != uf.find(members[0]):
                continue
            a = np.zeros(6 * len(members))
            for bi, coeff in row:
                a[6 * local[bi] : 6 * local[bi] + 6] += coeff
            A.append(a)
        out.components.append([p.id for p in photos if index[body_of[p.id].id] in local])
        w, reason = _null_vector(A, 6 * len(members))
        for bi in members:
            b_id = bodies[bi]
            if w is None:
                out.failures[b_id] = reason
                out.too_few.add(b_id)
                continue
            om = omega_from_vec(w[6 * local[bi] : 6 * local[bi] + 6])
            om = om if np.trace(om) > 0 else -om
            pid = next(p.id for p in photos if p.camera == b_id)
            photo = next(p for p in photos if p.id == pid)
            out.omega[b_id] = om
            Kn = K_from_omega(om)
            if Kn is None:
                out.failures[b_id] = "the linear estimate of omega is not positive definite"
                continue
            K = enforce_priors(np.linalg.inv(N[pid]) @ Kn, body_of[pid], photo.size)
            if not plausible(K, photo.size):
                out.failures[b_id] = "the linear estimate gives an implausible camera"
                continue
            out.K[b_id] = K
    return out


def _null_vector(rows: list[np.ndarray], n: int) -> tuple[np.ndarray | None, str]:
    """The null vector of the stacked rows, or why there is no unique one, in the user's terms: each row is one
    condition on the camera (a right angle between two marked directions, a box, a prior), and a camera has five
    intrinsics to fix (focal length, aspect, skew, the principal point's two coordinates)."""
    cameras = ("the camera needs for its focal length, aspect, skew and principal point" if n == 6 else
               f"the {n // 6} cameras tied by these marks need for their focal lengths, aspects, skews and principal "
               "points")
    if len(rows) < n - 1:
        return None, f"these marks and priors give {len(rows)} of the {n - 1} conditions {cameras}"
    A = np.array(rows)
    A = A / np.linalg.norm(A, axis=1, keepdims=True).clip(1e-300)
    _, s, Vt = np.linalg.svd(A, full_matrices=True)
    if len(s) < n - 1 or s[n - 2] < 1e-8 * s[0]:
        return None, (f"these marks and priors repeat one another: they give fewer than the {n - 1} independent "
                      f"conditions {cameras}")
    return Vt[-1], ""
