"""Independent calibration methods that the benchmarks compare Trapeze against.

Nothing here shares code with the solver: each baseline is a separate code
path, so that an error in one cannot hide the same error in the other.

* :func:`dlt_calibrate` -- the normalised direct linear transform (Hartley &
  Zisserman, *Multiple View Geometry*, 2nd ed., ch. 7) from known 3D points and
  their pixels, then K, R, t by RQ decomposition. The paper (Duan, Wu, Hu 2007,
  §3.1) compares against it, given the 3D coordinates of the 16 vertices.
* :func:`two_vp_calibrate` / :func:`two_vp_from_box` -- the closed form from two
  vanishing points of orthogonal directions with the principal point at the
  image centre, square pixels and zero skew: what fSpy computes.

Camera model (the project format's contract, docs/project-format.md)::

    x_cam = R @ X_world + t          # R, t: camera-from-world
    [u, v, 1] ~ K @ x_cam            # K = [[fu, s, u0], [0, fv, v0], [0, 0, 1]]

OpenCV camera axes (x right, y down, z forward); pixels with the origin at the
top-left corner of the image and the centre of the top-left pixel at
(0.5, 0.5), so the image centre of a W x H photo is (W / 2, H / 2).

numpy and scipy only; never bpy.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from trapeze.core import DegenerateInputError

__all__ = [
    "MAX_VP_DISTANCE",
    "box_vanishing_points",
    "dlt_calibrate",
    "two_vp_calibrate",
    "two_vp_from_box",
]

#: Relative size of the smallest principal axis of the (normalised) 3D points
#: below which they count as coplanar for the DLT.
COPLANAR_TOL = 1e-6

#: A vanishing point farther than this from the image centre, in units of half
#: the image's larger side, counts as "at infinity": its image lines are
#: parallel to within about 1e-7 rad (a face seen head-on).
MAX_VP_DISTANCE = 1e7


# --------------------------------------------------------------------------- helpers


def _similarity_normalisation(points: np.ndarray, target: float) -> np.ndarray:
    """The similarity T (homogeneous, (d+1)x(d+1)) that moves the centroid of
    `points` (N, d) to the origin and makes their mean distance from it `target`."""
    centroid = points.mean(axis=0)
    mean_dist = np.mean(np.linalg.norm(points - centroid, axis=1))
    scale = target / mean_dist
    d = points.shape[1]
    T = np.eye(d + 1)
    T[:d, :d] *= scale
    T[:d, d] = -scale * centroid
    return T


def _check_finite(name: str, a: np.ndarray) -> None:
    bad = np.flatnonzero(~np.isfinite(a).all(axis=1))
    if bad.size:
        raise DegenerateInputError(
            f"{name}[{bad[0]}] is not a finite point: give finite coordinates", field=f"{name}[{bad[0]}]"
        )


def _nearest_rotation(M: np.ndarray) -> np.ndarray:
    """The rotation closest to M in the Frobenius norm (polar decomposition)."""
    U, _, Vt = np.linalg.svd(M)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


# --------------------------------------------------------------------------- DLT


def dlt_calibrate(X_world, uv) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Camera from known 3D points and their pixels: normalised DLT, then RQ.

    Estimates the 3x4 projection matrix ``P ~ K [R | t]`` minimising the
    algebraic error after normalising both point sets with similarities
    (centroid to the origin, mean distance sqrt(3) in 3D and sqrt(2) in the
    image; Hartley & Zisserman alg. 7.1 without the final non-linear step),
    and splits it into intrinsics and pose by an RQ decomposition of
    ``P[:, :3]``. K is general (five parameters, skew included); nothing is
    assumed about the principal point or the aspect ratio.

    Args:
        X_world: (N, 3) world points, N >= 6, not all on one plane. Any units;
            t comes out in the same units.
        uv: (N, 2) their pixels in the project's convention (origin at the
            top-left corner of the image, centre of the top-left pixel at
            (0.5, 0.5)); K is returned in the same pixel coordinates.

    Returns:
        (K, R, t): K (3, 3) upper triangular with a positive diagonal and
        ``K[2, 2] == 1``; R (3, 3) camera-from-world rotation with
        ``det(R) == +1``; t (3,) camera-from-world translation, so that
        ``x_cam = R @ X + t`` and ``[u, v, 1] ~ K @ x_cam``. The sign of P is
        fixed by ``det(K) > 0``, which puts the points in front of the camera
        (positive depth) when they were in front of the real one.

    Raises:
        ValueError: the arrays do not have shapes (N, 3) and (N, 2).
        DegenerateInputError: fewer than six points, coordinates that are not
            finite, 3D points on one plane (or one line), or a configuration
            that leaves P undetermined.
    """
    X = np.asarray(X_world, dtype=float)
    x = np.asarray(uv, dtype=float)
    if X.ndim != 2 or X.shape[1] != 3:
        raise ValueError(f"X_world must have shape (N, 3), got {X.shape}")
    if x.ndim != 2 or x.shape[1] != 2:
        raise ValueError(f"uv must have shape (N, 2), got {x.shape}")
    if len(X) != len(x):
        raise ValueError(f"X_world has {len(X)} points but uv has {len(x)}")
    n = len(X)
    if n < 6:
        raise DegenerateInputError(
            f"the DLT needs at least 6 points with known 3D coordinates, got {n}: add more points"
        )
    _check_finite("X_world", X)
    _check_finite("uv", x)

    # Coplanar (or collinear, or coincident) 3D points leave P undetermined:
    # a plane's points fix only a homography.
    centred = X - X.mean(axis=0)
    sv = np.linalg.svd(centred, compute_uv=False)
    if sv[0] == 0.0 or sv[2] <= COPLANAR_TOL * sv[0]:
        raise DegenerateInputError(
            "the 3D points lie on one plane, which leaves the camera undetermined for the DLT: "
            "use points on at least two planes (e.g. two faces of a box)"
        )
    if np.max(np.linalg.norm(x - x.mean(axis=0), axis=1)) == 0.0:
        raise DegenerateInputError("all image points are at the same pixel: mark each point where it is")

    T3 = _similarity_normalisation(X, np.sqrt(3.0))
    T2 = _similarity_normalisation(x, np.sqrt(2.0))
    Xn = (T3 @ np.c_[X, np.ones(n)].T).T  # (N, 4)
    xn = (T2 @ np.c_[x, np.ones(n)].T).T  # (N, 3), last column 1

    # Two equations per point from x × (P X) = 0.
    A = np.zeros((2 * n, 12))
    A[0::2, 0:4] = Xn
    A[0::2, 8:12] = -xn[:, 0:1] * Xn
    A[1::2, 4:8] = Xn
    A[1::2, 8:12] = -xn[:, 1:2] * Xn
    _, s, Vt = np.linalg.svd(A)
    if s[-2] <= 1e-10 * s[0]:
        raise DegenerateInputError(
            "the points do not determine the camera (a critical configuration): use more points, "
            "spread over at least two planes"
        )
    Pn = Vt[-1].reshape(3, 4)
    P = np.linalg.solve(T2, Pn @ T3)

    M = P[:, :3]
    if np.linalg.det(M) < 0:
        P = -P
        M = P[:, :3]
    K, R = scipy.linalg.rq(M)
    signs = np.sign(np.diag(K))
    signs[signs == 0] = 1.0
    D = np.diag(signs)
    K = K @ D
    R = D @ R  # D @ D = I, so K @ R is unchanged
    t = np.linalg.solve(K, P[:, 3])
    K = K / K[2, 2]
    return K, R, t


# --------------------------------------------------------------------------- two vanishing points


def _as_vp(name: str, vp) -> np.ndarray:
    """A vanishing point as (2,) pixels, from (2,) pixels or (3,) homogeneous."""
    v = np.asarray(vp, dtype=float).reshape(-1)
    if v.shape not in ((2,), (3,)):
        raise ValueError(f"{name} must be (2,) pixels or (3,) homogeneous, got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise DegenerateInputError(
            f"{name} is at infinity: its image lines are parallel (the face is seen head-on), "
            "so it gives no focal length: use a photo that shows the face at an angle"
        )
    if v.shape == (3,):
        if np.all(v == 0.0):
            raise ValueError(f"{name} is the zero vector, not a point")
        if v[2] == 0.0:
            raise DegenerateInputError(
                f"{name} is at infinity: its image lines are parallel (the face is seen head-on), "
                "so it gives no focal length: use a photo that shows the face at an angle"
            )
        v = v[:2] / v[2]
    return v


def two_vp_calibrate(vp1, vp2, size) -> tuple[np.ndarray, np.ndarray]:
    """Focal length and rotation from the vanishing points of two orthogonal directions.

    The fSpy model: principal point at the image centre p = (W/2, H/2), square
    pixels, zero skew. Orthogonality of the directions K⁻¹ vp1 and K⁻¹ vp2
    gives ``f² = -(vp1 - p) · (vp2 - p)``.

    Args:
        vp1: vanishing point of the first direction (world +X): (2,) pixels,
            or (3,) homogeneous pixels.
        vp2: vanishing point of the second, orthogonal, direction (world +Y).
        size: (W, H), the image size in pixels.

    Returns:
        (K, R): K (3, 3) = [[f, 0, W/2], [0, f, H/2], [0, 0, 1]];
        R (3, 3) camera-from-world rotation whose columns are the world axes in
        camera coordinates: X towards vp1, Y towards vp2 (both pointing into
        the scene, z > 0, as the rays through the vanishing points do; flip a
        column pair to choose other signs), Z = X × Y.

    Raises:
        ValueError: malformed arguments.
        DegenerateInputError: a vanishing point at infinity (parallel image
            lines: a face seen head-on), or f² <= 0: the vanishing points lie
            on the same side of the principal point (or one is on it), so the
            two directions are not orthogonal for any focal length.
    """
    W, H = _size(size)
    v1 = _as_vp("vp1", vp1)
    v2 = _as_vp("vp2", vp2)
    p = np.array([W / 2.0, H / 2.0])
    half = max(W, H) / 2.0
    for name, v in (("vp1", v1), ("vp2", v2)):
        if np.hypot(*(v - p)) > MAX_VP_DISTANCE * half:
            raise DegenerateInputError(
                f"{name} is at infinity: its image lines are parallel (the face is seen head-on), "
                "so it gives no focal length: use a photo that shows the face at an angle"
            )
    f2 = -float(np.dot(v1 - p, v2 - p))
    if not f2 > 0.0:
        raise DegenerateInputError(
            "the two vanishing points lie on the same side of the image centre "
            f"(f² = {f2:.6g} px² <= 0), so their directions are not orthogonal for any focal length: "
            "check that the two edge directions are perpendicular and that the principal point "
            "is near the image centre"
        )
    f = np.sqrt(f2)
    K = np.array([[f, 0.0, p[0]], [0.0, f, p[1]], [0.0, 0.0, 1.0]])
    d1 = np.array([(v1[0] - p[0]) / f, (v1[1] - p[1]) / f, 1.0])
    d2 = np.array([(v2[0] - p[0]) / f, (v2[1] - p[1]) / f, 1.0])
    d1 /= np.linalg.norm(d1)
    d2 /= np.linalg.norm(d2)
    R = _nearest_rotation(np.column_stack([d1, d2, np.cross(d1, d2)]))
    return K, R


def _size(size) -> tuple[float, float]:
    s = np.asarray(size, dtype=float).reshape(-1)
    if s.shape != (2,) or not np.all(np.isfinite(s)) or np.any(s <= 0):
        raise ValueError(f"size must be (W, H) with positive entries, got {size!r}")
    return float(s[0]), float(s[1])


#: Box edges along a (labels differing in i) and along b (differing in j),
#: as (start, end) labels with the start at 0 in that index.
_EDGES = {
    "a": [(f"0{j}{k}", f"1{j}{k}") for j in (0, 1) for k in (0, 1)],
    "b": [(f"{i}0{k}", f"{i}1{k}") for i in (0, 1) for k in (0, 1)],
    "c": [(f"{i}{j}0", f"{i}{j}1") for i in (0, 1) for j in (0, 1)],
}


def _marks_array(marks) -> dict[str, np.ndarray]:
    out = {}
    for lab, p in dict(marks).items():
        q = np.asarray(p, dtype=float).reshape(-1)
        if q.shape != (2,):
            raise ValueError(f"mark {lab!r} must be (2,) pixels, got shape {q.shape}")
        if not np.all(np.isfinite(q)):
            raise DegenerateInputError(f"mark {lab!r} is not a finite point: mark it again", field=lab)
        out[str(lab)] = q
    return out


def _vp_homogeneous(direction: str, pts: dict[str, np.ndarray], centre, scale) -> np.ndarray:
    """Least-squares intersection of the marked edges along `direction`, as a unit
    homogeneous 3-vector in normalised coordinates ((uv - centre) / scale)."""
    lines = []
    for a, b in _EDGES[direction]:
        if a in pts and b in pts:
            pa = np.r_[(pts[a] - centre) / scale, 1.0]
            pb = np.r_[(pts[b] - centre) / scale, 1.0]
            line = np.cross(pa, pb)
            norm = np.hypot(line[0], line[1])  # = |pb - pa| in normalised units
            if norm <= 1e-12:
                raise DegenerateInputError(
                    f"corners {a} and {b} are at the same point: mark each corner where it is", field=a
                )
            lines.append(line / norm)
    if len(lines) < 2:
        raise DegenerateInputError(
            f"fewer than two edges along {direction} have both corners marked "
            f"(edges {', '.join(a + '-' + b for a, b in _EDGES[direction])}): mark at least two of them"
        )
    L = np.array(lines)
    _, s, Vt = np.linalg.svd(L)
    if s[1] <= 1e-12 * s[0]:
        raise DegenerateInputError(
            f"the marked edges along {direction} all lie on one image line: mark corners of another edge"
        )
    return Vt[-1]


def box_vanishing_points(marks, size) -> tuple[np.ndarray, np.ndarray]:
    """The vanishing points of a box's edges a and b, in homogeneous pixels.

    Each marked edge (both corners marked) gives an image line; the vanishing
    point is their least-squares intersection, computed in normalised image
    coordinates (centre at the origin, half the larger side = 1) as the
    right singular vector of the stacked unit-normal lines.

    Args:
        marks: corner label ("000" ... "111", X_ijk = O + i a + j b + k c) ->
            (2,) pixels.
        size: (W, H) image size in pixels.

    Returns:
        (vp_a, vp_b): (3,) homogeneous pixel coordinates, scaled so that the
        last entry is 1 when the point is finite (0 for a point at infinity).

    Raises:
        DegenerateInputError: fewer than two edges along a or b are marked,
            or two corners of an edge coincide.
    """
    W, H = _size(size)
    pts = _marks_array(marks)
    centre = np.array([W / 2.0, H / 2.0])
    scale = max(W, H) / 2.0
    out = []
    for direction in ("a", "b"):
        v = _vp_homogeneous(direction, pts, centre, scale)
        # back to pixels: uv = centre + scale * xy
        vp = np.array([scale * v[0] + centre[0] * v[2], scale * v[1] + centre[1] * v[2], v[2]])
        out.append(vp / vp[2] if vp[2] != 0.0 else vp / np.linalg.norm(vp[:2]))
    return out[0], out[1]


def _edge_sign(direction: str, d: np.ndarray, pts: dict[str, np.ndarray], K: np.ndarray) -> float:
    """+1 if the box's edge vectors along `direction` point along the camera
    direction d (3,), -1 if against it; 0 if no edge along it is marked.

    A point X + s d projects to m(s) = (p + s q) / (p_z + s q_z), p = K X,
    q = K d, and dm/ds ∝ q_xy - m q_z: the image of the edge start m0 moves
    along that vector when the 3D point moves along +d (for points in front of
    the camera). Summing the agreement over all marked edges is robust to noise.
    """
    q = K @ d
    total = 0.0
    for a, b in _EDGES[direction]:
        if a in pts and b in pts:
            m0, m1 = pts[a], pts[b]
            g = q[:2] - m0 * q[2]
            e = m1 - m0
            total += float(np.dot(e, g)) / (np.linalg.norm(e) * np.linalg.norm(g) + 1e-300)
    return float(np.sign(total))


def two_vp_from_box(marks, size) -> tuple[np.ndarray, np.ndarray]:
    """fSpy's calibration from a rectangular box's marked corners.

    The vanishing points of edges a and b (labels differing in i, and in j)
    come from :func:`box_vanishing_points`; K and the rotation from
    :func:`two_vp_calibrate` (principal point at the image centre, square
    pixels, zero skew, a ⊥ b assumed: a cuboid's edges).

    The world frame is the project's frame for a box: world +X along the
    box's edge a (from corner 000 to 100), the face ab in the XY plane, and
    Z = X × Y. The sign of Y is that of edge b, unless edges along c are
    marked and c lies on the -Z side of a × b (a left-handed labelling): then
    Y is -b, so that c is on the +Z side, as the contract says.

    Args:
        marks: corner label -> (2,) pixels; at least two edges along a and
            two along b must have both corners marked.
        size: (W, H) image size in pixels.

    Returns:
        (K, R): K (3, 3) with the principal point at (W/2, H/2); R (3, 3)
        camera-from-world rotation (columns: world axes in camera coordinates).

    Raises:
        DegenerateInputError: too few edges marked, a vanishing point at
            infinity (the box's a or b edges are parallel in the image: a face
            seen head-on), or vanishing points that are not orthogonal for any
            focal length.
    """
    W, H = _size(size)
    pts = _marks_array(marks)
    vp_a, vp_b = box_vanishing_points(pts, (W, H))
    for name, edge, vp in (("a", "i", vp_a), ("b", "j", vp_b)):
        if vp[2] == 0.0 or np.hypot(vp[0] - W / 2, vp[1] - H / 2) > MAX_VP_DISTANCE * max(W, H) / 2:
            raise DegenerateInputError(
                f"the box's edges along {name} (corners differing in {edge}) are parallel in the image, so "
                "their vanishing point is at infinity (a face is seen head-on): use a photo that shows "
                "the box at an angle"
            )
    K, R = two_vp_calibrate(vp_a[:2], vp_b[:2], (W, H))
    sa = _edge_sign("a", R[:, 0], pts, K) or 1.0
    sb = _edge_sign("b", R[:, 1], pts, K) or 1.0
    ra, rb = sa * R[:, 0], sb * R[:, 1]
    R = np.column_stack([ra, rb, np.cross(ra, rb)])
    if _edge_sign("c", R[:, 2], pts, K) < 0:
        R = R * np.array([1.0, -1.0, -1.0])
    return K, R
