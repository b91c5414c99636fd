"""Vanishing directions of detected segments: up to three orthogonal ones, then further ones of their own.

Focal length unknown (or known), principal point from the camera's prior (known, the centre, or free: the
centre then stands in for it during the grouping only; the solve frees it).

1. Hypotheses (RANSAC over the minimal solver): four segments drawn with probability by length; the
   intersections of two pairs are two vanishing points v1, v2; with the principal point c and square
   pixels, orthogonality of K^-1 v1 and K^-1 v2 gives f^2 = -((v1 - c v1z) . (v2 - c v2z)) / (v1z v2z);
   the third direction is the cross product. (Focal known: one pair and one line.)
2. Score (MSAC, length-weighted): a segment supports a direction when the line from its midpoint to the
   direction's vanishing point passes within INLIER_PX of its ends and within INLIER_DEG of its angle;
   scored on the MAX_SCORED longest segments.
3. Consensus: the best hypothesis's inliers refine f and the rotation (scipy.optimize.least_squares on
   the end points' distances, soft-L1 loss), the segments are assigned again, twice.
4. Further directions (``direction: null``): single vanishing points, RANSAC over pairs of the segments
   no direction took, kept while at least MIN_EXTRA_LINES support one.

Which direction is z (up): the one nearest the photo's vertical (photos are mostly taken upright:
the camera's y axis); then x the one nearer the photo's horizontal; y the third. Change `name_axes` to
change the rule.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.optimize
from scipy.spatial.transform import Rotation

#: A segment supports a direction when the line from its midpoint to the vanishing point passes within
#: this of its end points (px) ...
INLIER_PX = 1.5
#: ... and its angle to that line is at most this (degrees): a short segment's ends fit many directions.
INLIER_DEG = 2.0
#: Hypotheses drawn, and the longest segments they are scored on.
HYPOTHESES = 1200
#: The best distinct hypotheses refined (a local optimum's score can lead the raw count).
STARTS = 2
MAX_SCORED = 250
#: Plausible focal lengths, in units of the image's longer side (a fisheye's 0.25 to a 400 mm lens's 10).
F_RANGE = (0.25, 10.0)
#: A direction counts when at least this many segments support it, together at least MIN_SUPPORT_PX long.
MIN_LINES = 4
MIN_SUPPORT_FRAC = 0.25  # of the image's longer side
#: The hypotheses' weak focal prior (`_focal_prior`): centre and log std (a factor 2.7 either way is 1 std).
FOCAL_PRIOR_CENTRE = 1.0
FOCAL_PRIOR_LOG_STD = 1.0
#: Two directions must each hold more segments than random orientations give by this many Poisson std.
CHANCE_SIGMAS = 4.0
#: Further directions (direction null): this many segments at least, up to MAX_EXTRA of them.
MIN_EXTRA_LINES = 6
MAX_EXTRA = 3
#: Two directions closer than this (degrees) are one.
MIN_SEPARATION_DEG = 5.0


class NoDirections(ValueError):
    """The photo has no two vanishing directions (a landscape, a blank wall, noise)."""


@dataclass(frozen=True)
class CameraPrior:
    """What is known of the camera: ``principal_point`` "center", (u0, v0) or None (free); ``focal_px`` or None."""

    size: tuple
    principal_point: object = "center"
    focal_px: float | None = None

    def centre(self) -> np.ndarray:
        if self.principal_point is None or isinstance(self.principal_point, str):
            return 0.5 * np.asarray(self.size, float)
        return np.asarray(self.principal_point, float)


@dataclass
class Direction:
    axis: str | None  # "x", "y", "z" or None (a direction of its own)
    members: np.ndarray  # indices into the segments
    vector: np.ndarray  # unit 3-vector in the camera frame (x right, y down, z forward)


@dataclass
class Directions:
    directions: list
    focal_px: float
    principal_point: np.ndarray
    rotation: np.ndarray  # camera <- world (columns: x, y, z axes in the camera frame), det +1
    unassigned: np.ndarray = field(default_factory=lambda: np.zeros(0, int))

    def axis(self, name):
        return next((d for d in self.directions if d.axis == name), None)


def _lines(p0, p1):
    """Homogeneous lines through the end points, unit normals: (N, 3)."""
    a = np.column_stack([p0, np.ones(len(p0))])
    b = np.column_stack([p1, np.ones(len(p1))])
    l = np.cross(a, b)
    return l / np.maximum(np.hypot(l[:, 0], l[:, 1]), 1e-300)[:, None]


def _errors(v, mid, half, t):
    """Distance (px) of a segment's ends from the line through its midpoint and vanishing point v, and the
    sine of the angle. v: (..., 3) homogeneous; mid, t: (N, 2); half: (N,). Broadcasts over v's leading axes."""
    # the direction from the midpoint towards v: v_xy - mid v_z (homogeneous, either sign)
    w = v[..., None, :2] - mid * v[..., None, 2:3]
    wn = np.hypot(w[..., 0], w[..., 1])
    sin = np.abs(w[..., 0] * t[:, 1] - w[..., 1] * t[:, 0]) / np.maximum(wn, 1e-300)
    return sin * half, sin


def _support(err, sin, length, inlier_px=None):
    inlier_px = INLIER_PX if inlier_px is None else inlier_px
    sin_max = np.sin(np.radians(INLIER_DEG))
    ok = (err <= inlier_px) & (sin <= sin_max)
    # MSAC: an inlier scores by how well it fits, weighted by its length
    return np.where(ok, length * (1.0 - (err / inlier_px) ** 2), 0.0), ok


def _K(f, c):
    return np.array([[f, 0, c[0]], [0, f, c[1]], [0, 0, 1.0]])


def _frames_from_pairs(v1, v2, c, S, focal):
    """Rotations (H, 3, 3), columns the directions, and focal lengths from two vanishing points each."""
    x1 = v1[:, :2] - c * v1[:, 2:3]
    x2 = v2[:, :2] - c * v2[:, 2:3]
    if focal is None:
        with np.errstate(divide="ignore", invalid="ignore"):
            f2 = -(x1 * x2).sum(1) / (v1[:, 2] * v2[:, 2])
        f = np.sqrt(np.where(f2 > 0, f2, np.nan))
    else:
        f = np.full(len(v1), float(focal))
    d1 = np.column_stack([x1, v1[:, 2:3] * f[:, None]])
    d2 = np.column_stack([x2, v2[:, 2:3] * f[:, None]])
    d1 /= np.linalg.norm(d1, axis=1, keepdims=True)
    d2 = d2 - (d2 * d1).sum(1, keepdims=True) * d1
    d2 /= np.linalg.norm(d2, axis=1, keepdims=True)
    d3 = np.cross(d1, d2)
    R = np.stack([d1, d2, d3], axis=2)
    good = np.isfinite(f) & (f >= F_RANGE[0] * S) & (f <= F_RANGE[1] * S) & np.all(np.isfinite(R), axis=(1, 2))
    return R, f, good


def _vps(R, f, c):
    """Vanishing points (..., 3 directions, 3) of the rotations' columns through K(f, c)."""
    d = np.swapaxes(R, -1, -2)  # (..., k, 3): direction k
    f = np.asarray(f)[..., None]
    return np.stack([f * d[..., 0] + c[0] * d[..., 2], f * d[..., 1] + c[1] * d[..., 2], d[..., 2]], axis=-1)


def _hypotheses(lines, length, c, S, focal, rng, n):
    p = length / length.sum()
    idx = rng.choice(len(lines), size=(n, 4), p=p)
    distinct = (idx[:, 0] != idx[:, 1]) & (idx[:, 2] != idx[:, 3]) & (idx[:, 0] != idx[:, 2])
    idx = idx[distinct]
    v1 = np.cross(lines[idx[:, 0]], lines[idx[:, 1]])
    if focal is None:
        v2 = np.cross(lines[idx[:, 2]], lines[idx[:, 3]])
    else:  # v2: on line idx2 and orthogonal to v1 through K: (K^-T K^-1 v1) x l
        K = _K(focal, c)
        Kinv = np.linalg.inv(K)
        w = (Kinv.T @ Kinv @ v1.T).T
        v2 = np.cross(w, lines[idx[:, 2]])
    return _frames_from_pairs(v1, v2, c, S, focal)


def _refine(R, f, c, mid, half, t, members, focal_known):
    """Least squares on the members' end-point distances: (R, f)."""
    rv0 = Rotation.from_matrix(R).as_rotvec()
    x0 = np.concatenate([rv0, [np.log(f)]]) if not focal_known else rv0

    groups = [(k, mid[m], half[m], t[m]) for k, m in enumerate(members) if len(m)]  # gathered once

    def resid(x):
        Rx = Rotation.from_rotvec(x[:3]).as_matrix()
        fx = np.exp(x[3]) if not focal_known else f
        v = _vps(Rx, fx, c)
        out = [_errors(v[k], mk, hk, tk)[0] for k, mk, hk, tk in groups]
        return np.concatenate(out) if out else np.zeros(1)

    sol = scipy.optimize.least_squares(resid, x0, loss="soft_l1", f_scale=INLIER_PX, max_nfev=50)
    Rn = Rotation.from_rotvec(sol.x[:3]).as_matrix()
    return Rn, (float(np.exp(sol.x[3])) if not focal_known else f)


def _assign(R, f, c, mid, half, t, length):
    """Each segment to the direction it supports best (-1: none)."""
    v = _vps(R, f, c)
    err, sin = _errors(v, mid, half, t)  # (3, N)
    score, ok = _support(err, sin, length)
    best = np.argmax(np.where(ok, -err, -np.inf), axis=0)
    return np.where(ok.any(0), best, -1)


def name_axes(vectors) -> list:
    """Axis names for up to three orthogonal camera-frame directions: z nearest the photo's vertical
    (the camera's y axis, photos being mostly upright), x nearest its horizontal among the rest, then y."""
    names = [None] * len(vectors)
    left = list(range(len(vectors)))
    for axis, cam in (("z", 1), ("x", 0), ("y", None)):
        if not left:
            break
        k = left[0] if cam is None else max(left, key=lambda i: abs(vectors[i][cam]))
        names[k] = axis
        left.remove(k)
    return names


def _extra(lines, mid, half, t, length, free, rng):
    """Further directions among the `free` segments: [(members, homogeneous vp)]."""
    out = []
    free = free.copy()
    for _ in range(MAX_EXTRA):
        idx = np.flatnonzero(free)
        if len(idx) < MIN_EXTRA_LINES:
            break
        p = length[idx] / length[idx].sum()
        pairs = rng.choice(idx, size=(400, 2), p=p)
        pairs = pairs[pairs[:, 0] != pairs[:, 1]]
        v = np.cross(lines[pairs[:, 0]], lines[pairs[:, 1]])
        err, sin = _errors(v, mid[idx], half[idx], t[idx])
        score, ok = _support(err, sin, length[idx])
        b = int(np.argmax(score.sum(1)))
        m = idx[ok[b]]
        if len(m) < MIN_EXTRA_LINES:
            break
        # refine the vanishing point: the members' lines' least-squares intersection
        vp = np.linalg.svd(lines[m] * length[m, None])[2][-1]
        e2, s2 = _errors(vp[None], mid[idx], half[idx], t[idx])
        _, ok2 = _support(e2[0], s2[0], length[idx])
        m = idx[ok2]
        if len(m) < MIN_EXTRA_LINES:
            break
        out.append((m, vp))
        free[m] = False
    return out


def _focal_prior(f_rel):
    """A weak preference for common focal lengths (log-normal about FOCAL_PRIOR_CENTRE image sides, std
    FOCAL_PRIOR_LOG_STD in log f): breaks ties between a perspective frame and a nearly frontal one whose
    far vanishing points also fit many lines (a facade seen square-on). Hypothesis choice only: the solve
    has no such prior."""
    return np.exp(-0.5 * (np.log(f_rel / FOCAL_PRIOR_CENTRE) / FOCAL_PRIOR_LOG_STD) ** 2)


def _chance_support(half):
    """How many segments a direction must hold to stand out from segments of random orientation: their
    expected count within the inlier test of any one vanishing point (each segment's chance: twice its
    tolerated angle over pi) plus CHANCE_SIGMAS Poisson std (the best of many hypotheses is a maximum)."""
    tol = np.minimum(np.radians(INLIER_DEG), np.arctan(INLIER_PX / np.maximum(half, 1e-9)))
    expected = float((2.0 * tol / np.pi).sum())
    return expected + CHANCE_SIGMAS * np.sqrt(expected) + MIN_LINES


def _distinct_best(total, R, f, k):
    """Indices of the k best-scoring hypotheses that differ (a direction 3 degrees apart or f 3 %)."""
    out = []
    for i in np.argsort(-total):
        if len(out) == k:
            break
        if all(abs(np.log(f[i] / f[j])) > 0.03 or
               np.min(np.abs(R[i].T @ R[j]).max(axis=0)) < np.cos(np.radians(3.0)) for j in out):
            out.append(int(i))
    return out


def find_directions(segments, prior: CameraPrior, *, seed: int = 0) -> Directions:
    """Group `segments` (detect.Segments or anything with p0, p1) into vanishing directions; NoDirections
    when fewer than two directions have enough support."""
    p0, p1 = np.asarray(segments.p0, float), np.asarray(segments.p1, float)
    W, H = prior.size
    S = float(max(W, H))
    c = prior.centre()
    if len(p0) < 2 * MIN_LINES:
        raise NoDirections(f"only {len(p0)} segments")
    length = np.hypot(*(p1 - p0).T)
    mid = 0.5 * (p0 + p1)
    half = 0.5 * length
    t = (p1 - p0) / np.maximum(length, 1e-12)[:, None]
    lines = _lines(p0, p1)
    rng = np.random.default_rng(seed)
    order = np.argsort(-length)[:MAX_SCORED]
    R, f, good = _hypotheses(lines[order], length[order], c, S, prior.focal_px, rng, HYPOTHESES)
    R, f = R[good], f[good]
    if len(f) == 0:
        raise NoDirections("no two segments' vanishing points fit a camera")
    v = _vps(R, f, c).astype(np.float32)  # (H, 3, 3); single precision: a score needs no more, and is 2x faster
    f32 = np.float32
    err, sin = _errors(v, mid[order].astype(f32), half[order].astype(f32), t[order].astype(f32))  # (H, 3, n)
    score, ok = _support(err, sin, length[order])
    # a segment counts once: for the direction it fits best
    total = np.where(ok, score, 0.0).max(axis=1).sum(1) * _focal_prior(f / S)
    best = None
    for b in _distinct_best(total, R, f, STARTS):
        Rb, fb = R[b], float(f[b])
        for _ in range(2):
            a = _assign(Rb, fb, c, mid, half, t, length)
            members = [np.flatnonzero(a == k) for k in range(3)]
            Rb, fb = _refine(Rb, fb, c, mid, half, t, members, prior.focal_px is not None)
        v = _vps(Rb, fb, c)
        e, sn = _errors(v, mid, half, t)
        sc = _support(e, sn, length)[0].max(axis=0).sum() * _focal_prior(fb / S)
        if best is None or sc > best[0]:
            best = (sc, Rb, fb)
    _, Rb, fb = best
    a = _assign(Rb, fb, c, mid, half, t, length)
    members = [np.flatnonzero(a == k) for k in range(3)]
    strong = [k for k in range(3) if len(members[k]) >= MIN_LINES and length[members[k]].sum() >= MIN_SUPPORT_FRAC * S]
    chance = _chance_support(half)
    significant = [k for k in strong if len(members[k]) >= chance]
    if len(significant) < 2 or not (F_RANGE[0] * S <= fb <= F_RANGE[1] * S):
        raise NoDirections(f"{len(significant)} direction(s) with more segments than chance gives ({chance:.0f})")
    names = name_axes([Rb[:, k] for k in strong])
    dirs = [Direction(axis=n, members=members[k], vector=Rb[:, k].copy()) for n, k in zip(names, strong)]
    free = np.ones(len(p0), bool)
    for d in dirs:
        free[d.members] = False
    Kinv = np.linalg.inv(_K(fb, c))
    for m, vp in _extra(lines, mid, half, t, length, free, rng):
        vec = Kinv @ vp
        vec /= np.linalg.norm(vec)
        if all(np.degrees(np.arccos(min(abs(vec @ d.vector), 1.0))) >= MIN_SEPARATION_DEG for d in dirs):
            dirs.append(Direction(axis=None, members=m, vector=vec))
            free[m] = False
    # the world frame's axes as the camera sees them, right-handed
    Rw = np.column_stack([Rb[:, k] for k in range(3)])
    return Directions(dirs, fb, c, Rw, np.flatnonzero(free))
