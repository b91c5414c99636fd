"""The paper's linear calibration: every prior as a linear equation in omega.

Paper §2.1-§2.2.1, generalised to any mix of photos, bodies, boxes and
trapezia. Per photo i the image of the absolute conic is written through a
transfer H_i as ``omega_i = H_i^T w H_i`` where w is one unknown 6-vector per
*calibration component*:

- Photos that share a box with >= 6 corners are tied by the infinite
  homography ``H = M~_k1 M~_kj^-1`` (eq. 36, ``M~ = M / det(M)^(1/3)``); the
  determinant normalisation makes ``omega^ = omega / det(omega)^(1/3)``
  transfer exactly, whatever the bodies (eq. 37).
- Photos of one camera body have the same omega^; a body seen in two such
  box-linked components merges them into one unknown (substitution), and a
  body seen twice within one component adds ``H_i^T w H_i = H_j^T w H_j``.

Equations: Table 1 priors of boxes (right angles, known ratios, angle with
ratio), eqs. (20)-(23) for trapezia (right angle, known t, angle with t,
isosceles), Table 2 priors of bodies (zero skew, known aspect, known
principal point — written as ``omega p = lambda e3``, valid in any
coordinates — and a known focal length when the principal point is known).
The null vector of each component's stacked, row-normalised system is w.

Work is in each photo's normalised coordinates (``geometry.normalizer``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .geometry import K_from_omega, normalizer, omega_from_vec, sym_row
from .problem import Observation, Problem
from .shapes import _Lengths

E1, E2, E3 = np.eye(3)


@dataclass
class LinearCalibration:
    """Per body a pixel K (priors enforced) or the reason it could not be found."""

    K: dict[str, np.ndarray] = field(default_factory=dict)
    failures: dict[str, str] = field(default_factory=dict)
    omega: dict[str, np.ndarray] = field(default_factory=dict)  # photo id -> normalised omega^
    components: list[list[str]] = field(default_factory=list)  # photo ids per calibration component


def _det_normalised(M: np.ndarray) -> np.ndarray | None:
    d = np.linalg.det(M)
    if not np.isfinite(d) or abs(d) < 1e-300:
        return None
    return M / np.cbrt(d)


def _fit_transfer(pairs: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """H minimising sum ||H B - A||^2 over pairs (A, B), then det(H) = 1."""
    S_ab = sum(A @ B.T for A, B in pairs)
    S_bb = sum(B @ B.T for _, B in pairs)
    H = S_ab @ np.linalg.inv(S_bb)
    return H / np.cbrt(np.linalg.det(H))


def transfers(problem: Problem) -> tuple[dict[str, np.ndarray], dict[str, int]]:
    """Infinite homographies H_i (photo i -> its component's reference) and component ids."""
    Mt: dict[str, dict[str, np.ndarray]] = {}  # shape -> photo -> M~
    for obs in problem.observations:
        if obs.box is not None:
            m = _det_normalised(obs.box.M)
            if m is not None:
                Mt.setdefault(obs.shape.id, {})[obs.photo.id] = m
    links: dict[str, dict[str, list[str]]] = {}
    for sid, per_photo in Mt.items():
        pids = list(per_photo)
        for a in pids:
            for b in pids:
                if a != b:
                    links.setdefault(a, {}).setdefault(b, []).append(sid)
    H: dict[str, np.ndarray] = {}
    comp: dict[str, int] = {}
    n = 0
    for photo in problem.photos:
        if photo.id in H:
            continue
        H[photo.id] = np.eye(3)
        comp[photo.id] = n
        queue = [photo.id]
        while queue:
            p = queue.pop(0)
            for j, sids in links.get(p, {}).items():
                if j in H:
                    continue
                # M~_kp = G M~_kj with G: photo j -> photo p
                G = _fit_transfer([(Mt[s][p], Mt[s][j]) for s in sids])
                H[j] = H[p] @ G
                comp[j] = n
                queue.append(j)
        n += 1
    return H, comp


def _known_ratio(lengths: _Lengths, x: str, y: str) -> float | None:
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


def shape_rows(obs: Observation, H: np.ndarray) -> list[np.ndarray]:
    """Linear equations on w that one observation's priors give."""
    shape = obs.shape
    rows: list[np.ndarray] = []
    if shape.kind == "trapezium":
        v = obs.planar
        v12, v13, v24 = H @ v.v12, H @ v.v13, H @ v.v24
        rows += _angle_rows(v12, v13, shape.angle_deg, shape.t)
        if shape.t is not None:
            rows.append(sym_row(v13, v13) - shape.t**2 * sym_row(v12, v12))  # eq. (4) with t known
        if shape.isosceles and abs(shape.r - 1.0) > 1e-12:
            rows.append(sym_row(v13, v13) - sym_row(v24, v24))  # eq. (21)
        return rows
    lengths = _Lengths("abc", shape.lengths, shape.ratios, f"shapes[{shape.id!r}].known")
    if obs.box is not None:
        cols = {"a": H @ obs.box.M[:, 0], "b": H @ obs.box.M[:, 1], "c": H @ obs.box.M[:, 2]}
        pairs = _BOX_PAIRS
    else:
        e1, e2 = obs.planar_edges
        cols = {e1: H @ obs.planar.v12, e2: H @ obs.planar.v13}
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


def body_rows(body, N: np.ndarray, H: np.ndarray) -> list[np.ndarray]:
    """Table 2: the camera priors as linear equations on w (through transfer H)."""
    h1, h2, h3 = H[:, 0], H[:, 1], H[:, 2]
    rows = []
    zero_skew = body.skew is not None and abs(body.skew) < 1e-12
    if zero_skew:
        rows.append(sym_row(h1, h2))
        if body.aspect is not None:
            rows.append(sym_row(h1, h1) - body.aspect**2 * sym_row(h2, h2))
    pp = principal_point_px(body, N)
    if pp is not None:
        p = N @ np.array([pp[0], pp[1], 1.0])
        hp = H @ p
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
    """A focal length between 0.05 and 50 image sizes, the principal point near the image."""
    w, h = size
    S = max(w, h)
    fu, fv = K[0, 0], K[1, 1]
    if not (0.05 * S < fu < 50 * S and 0.05 * S < fv < 50 * S):
        return False
    if not 0.2 < fv / fu < 5:
        return False
    return -w < K[0, 2] < 2 * w and -h < K[1, 2] < 2 * h


def calibrate(problem: Problem) -> LinearCalibration:
    H, comp = transfers(problem)
    photos = problem.photos
    body_of = {p.id: problem.body_of(p) for p in photos}
    N = {p.id: normalizer(p.size) for p in photos}

    # Merge box-linked components that share a body: substitute w_c' in terms of w_c.
    first_of_body: dict[tuple[int, str], str] = {}
    for p in photos:
        first_of_body.setdefault((comp[p.id], body_of[p.id].id), p.id)
    parent = list(range(max(comp.values(), default=-1) + 1))
    members: dict[int, list[str]] = {}
    for p in photos:
        members.setdefault(comp[p.id], []).append(p.id)
    body_home: dict[str, str] = {}  # body -> a photo already in a merged component
    for p in photos:
        b = body_of[p.id].id
        c = comp[p.id]
        if b not in body_home:
            body_home[b] = p.id
            continue
        home = body_home[b]
        ch = _root(parent, comp[home])
        cp = _root(parent, c)
        if ch == cp:
            continue
        # omega^_p = omega^_home: re-base every photo of component cp onto ch.
        G = H[home] @ np.linalg.inv(H[p.id])
        for q in photos:
            if _root(parent, comp[q.id]) == cp:
                H[q.id] = G @ H[q.id]
        parent[cp] = ch
    groups: dict[int, list[str]] = {}
    for p in photos:
        groups.setdefault(_root(parent, comp[p.id]), []).append(p.id)

    out = LinearCalibration()
    photo_by_id = {p.id: p for p in photos}
    obs_by_photo: dict[str, list[Observation]] = {}
    for o in problem.observations:
        obs_by_photo.setdefault(o.photo.id, []).append(o)
    for pids in groups.values():
        out.components.append(pids)
        rows: list[np.ndarray] = []
        for pid in pids:
            for o in obs_by_photo.get(pid, []):
                rows += shape_rows(o, H[pid])
        seen_body: dict[str, str] = {}
        for pid in pids:
            b = body_of[pid]
            if b.id not in seen_body:
                seen_body[b.id] = pid
                rows += body_rows(b, N[pid], H[pid])
            else:
                Ha, Hb = H[seen_body[b.id]], H[pid]
                if np.abs(Ha - Hb).max() > 1e-9 * np.abs(Ha).max():
                    for i, j in ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)):
                        rows.append(sym_row(Ha[:, i], Ha[:, j]) - sym_row(Hb[:, i], Hb[:, j]))
        bodies = list(seen_body)
        w, reason = _null_vector(rows)
        if w is None:
            for b in bodies:
                out.failures[b] = reason
            continue
        omega_sum: dict[str, np.ndarray] = {}
        for pid in pids:
            om = H[pid].T @ omega_from_vec(w) @ H[pid]
            om = om if np.trace(om) > 0 else -om
            out.omega[pid] = om
            omega_sum[body_of[pid].id] = omega_sum.get(body_of[pid].id, 0) + om
        for b_id in bodies:
            pid = seen_body[b_id]
            photo = photo_by_id[pid]
            Kn = K_from_omega(omega_sum[b_id])
            if Kn is None:
                out.failures[b_id] = "the linear estimate of omega is not positive definite"
                continue
            K = enforce_priors(np.linalg.inv(N[pid]) @ Kn, body_of[pid], photo.size)
            if not plausible(K, photo.size):
                out.failures[b_id] = "the linear estimate gives an implausible camera"
                continue
            out.K[b_id] = K
    return out


def _root(parent, c):
    while parent[c] != c:
        c = parent[c]
    return c


def _null_vector(rows: list[np.ndarray]) -> tuple[np.ndarray | None, str]:
    if len(rows) < 5:
        return None, f"only {len(rows)} linear equations for the 5 unknowns of omega"
    A = np.array(rows)
    A = A / np.linalg.norm(A, axis=1, keepdims=True).clip(1e-300)
    _, s, Vt = np.linalg.svd(A, full_matrices=True)
    if len(s) < 5 or s[4] < 1e-8 * s[0]:
        return None, "the linear equations leave omega under-determined"
    return Vt[-1], ""
