"""Small geometric building blocks shared by the linear method and the bundle.

Conventions: :mod:`trapeze.core.base.conventions`; image points are
homogeneous column vectors ``m = [u, v, 1]``. The image of the absolute conic
is ``omega = K^-T K^-1``, stored as the 6-vector
``(w11, w12, w13, w22, w23, w33)`` when it is an unknown of a linear system.
"""

from __future__ import annotations

import math

import numpy as np

# --------------------------------------------------------------------------- images


def normalizer(size: tuple[float, float]) -> np.ndarray:
    """Similarity taking pixels to coordinates centred on the image, half-size ~0.5.

    The entries of omega in raw pixels differ by about f^2; in these
    coordinates they are all of order one (math notes, "Conditioning"). The
    scale is isotropic, so zero skew and a known aspect ratio stay linear
    constraints on omega.
    """
    w, h = float(size[0]), float(size[1])
    s = max(w, h)
    return np.array([[1.0 / s, 0.0, -0.5 * w / s], [0.0, 1.0 / s, -0.5 * h / s], [0.0, 0.0, 1.0]])


def homogeneous(uv: np.ndarray) -> np.ndarray:
    uv = np.asarray(uv, float)
    return np.concatenate([uv, np.ones(uv.shape[:-1] + (1,))], axis=-1)


def apply_h(H: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Apply a 3x3 homography to N x 2 points."""
    x = homogeneous(uv) @ H.T
    return x[..., :2] / x[..., 2:3]


# --------------------------------------------------------------------------- omega


def sym_row(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Coefficients of ``a^T omega b`` on the 6-vector of omega (a, b: ... x 3)."""
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    return np.stack(
        [
            a[..., 0] * b[..., 0],
            a[..., 0] * b[..., 1] + a[..., 1] * b[..., 0],
            a[..., 0] * b[..., 2] + a[..., 2] * b[..., 0],
            a[..., 1] * b[..., 1],
            a[..., 1] * b[..., 2] + a[..., 2] * b[..., 1],
            a[..., 2] * b[..., 2],
        ],
        axis=-1,
    )


def omega_from_vec(w: np.ndarray) -> np.ndarray:
    return np.array([[w[0], w[1], w[2]], [w[1], w[3], w[4]], [w[2], w[4], w[5]]])


def K_from_omega(omega: np.ndarray) -> np.ndarray | None:
    """K (upper triangular, K[2,2] = 1) with ``omega ~ K^-T K^-1``, or None.

    None when omega is not definite: with noise the linear estimate need not
    be, which is a property of the data the caller must handle (math notes).
    """
    omega = 0.5 * (omega + omega.T)
    if np.trace(omega) < 0:
        omega = -omega
    try:
        L = np.linalg.cholesky(omega)  # omega = L L^T, so K^-T = L
    except np.linalg.LinAlgError:
        return None
    K = np.linalg.inv(L.T)
    K = K / K[2, 2]
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        return None
    return K


# --------------------------------------------------------------------------- rotations


def skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrices of ... x 3 vectors (... x 3 x 3)."""
    v = np.asarray(v, float)
    S = np.zeros(v.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2] = -v[..., 2], v[..., 1]
    S[..., 1, 0], S[..., 1, 2] = v[..., 2], -v[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -v[..., 1], v[..., 0]
    return S


def _rot_coeffs(theta: np.ndarray):
    """sin(t)/t, (1-cos t)/t^2, (t-sin t)/t^3, with their series near zero."""
    theta = np.asarray(theta, float)
    if theta.size <= 4:  # a few rotations: scalar maths beats numpy's per-call cost
        out = np.empty((3,) + theta.shape)
        for i, t in np.ndenumerate(theta):
            t = float(t)
            if t < 1e-4:
                t2 = t * t
                out[(slice(None),) + i] = (1.0 - t2 / 6.0, 0.5 - t2 / 24.0, 1.0 / 6.0 - t2 / 120.0)
            else:
                sn, cs = math.sin(t), math.cos(t)
                out[(slice(None),) + i] = (sn / t, (1.0 - cs) / (t * t), (t - sn) / (t * t * t))
        return out[0], out[1], out[2]
    t2 = theta * theta
    small = theta < 1e-4
    ts = np.where(small, 1.0, theta)
    sn, cs = np.sin(ts), np.cos(ts)
    a = np.where(small, 1.0 - t2 / 6.0, sn / ts)
    b = np.where(small, 0.5 - t2 / 24.0, (1.0 - cs) / (ts * ts))
    c = np.where(small, 1.0 / 6.0 - t2 / 120.0, (ts - sn) / (ts * ts * ts))
    return a, b, c


def rotvec_to_matrix(r: np.ndarray) -> np.ndarray:
    """Rodrigues' formula for ... x 3 rotation vectors: I + a [r]x + b [r]x^2."""
    r = np.asarray(r, float)
    a, b, _ = _rot_coeffs(np.sqrt((r * r).sum(axis=-1)))
    S = skew(r)
    # [r]x^2 = r r^T - |r|^2 I
    S2 = r[..., :, None] * r[..., None, :]
    n2 = (r * r).sum(axis=-1)
    R = a[..., None, None] * S + b[..., None, None] * S2
    diag = 1.0 - b * n2
    R[..., 0, 0] += diag
    R[..., 1, 1] += diag
    R[..., 2, 2] += diag
    return R


def left_jacobian(r: np.ndarray) -> np.ndarray:
    """J_l(r) with exp(r + dr) ~ exp(J_l(r) dr) exp(r); d(exp(r) q)/dr = -[exp(r) q]x J_l(r)."""
    r = np.asarray(r, float)
    _, b, c = _rot_coeffs(np.sqrt((r * r).sum(axis=-1)))
    S = skew(r)
    S2 = r[..., :, None] * r[..., None, :]
    n2 = (r * r).sum(axis=-1)
    J = b[..., None, None] * S + c[..., None, None] * S2
    diag = 1.0 - c * n2
    J[..., 0, 0] += diag
    J[..., 1, 1] += diag
    J[..., 2, 2] += diag
    return J


def matrix_to_rotvec(R: np.ndarray) -> np.ndarray:
    """Inverse of Rodrigues for one rotation matrix (robust near 0 and pi)."""
    R = np.asarray(R, float)
    cos = np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)
    theta = np.arccos(cos)
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if theta < 1e-6:
        return 0.5 * w
    if np.pi - theta < 1e-4:
        # Near pi the antisymmetric part vanishes: take the axis from R + I.
        B = (R + np.eye(3)) / 2.0
        axis = B[np.argmax(np.diag(B))]
        axis = axis / np.linalg.norm(axis)
        if w @ axis < 0:
            axis = -axis
        return theta * axis
    return theta / (2.0 * np.sin(theta)) * w


def nearest_rotation(M: np.ndarray) -> np.ndarray:
    """The rotation closest to M in the Frobenius norm."""
    U, _, Vt = np.linalg.svd(M)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


# --------------------------------------------------------------------------- cameras


def camera_centre(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The centre, in world coordinates, of a camera posed ``x_cam = R @ X + t``: ``-R^T t``. (Projection,
    back-projection and the rest of the camera model: :class:`trapeze.core.camera.Camera`.)"""
    return -np.asarray(R, float).T @ np.asarray(t, float)


def dlt_homography(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Normalised DLT homography from N >= 4 point pairs (N x 2 each)."""
    Ts, Td = _similarity_normalizer(src), _similarity_normalizer(dst)
    s, d = apply_h(Ts, src), apply_h(Td, dst)
    n = len(s)
    A = np.zeros((2 * n, 9))
    A[0::2, 0:2] = s
    A[0::2, 2] = 1
    A[0::2, 6:8] = -d[:, :1] * s
    A[0::2, 8] = -d[:, 0]
    A[1::2, 3:5] = s
    A[1::2, 5] = 1
    A[1::2, 6:8] = -d[:, 1:2] * s
    A[1::2, 8] = -d[:, 1]
    H = np.linalg.svd(A)[2][-1].reshape(3, 3)
    return np.linalg.inv(Td) @ H @ Ts


def dlt(X: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The 3x4 projection P with ``x ~ P [X; 1]`` by the direct linear transform.

    Args:
        X: N x 3 points (condition them, e.g. centre them, before the call).
        x: N x 2 image points, or N x 3 homogeneous ones.

    Returns:
        P (unit Frobenius norm, sign arbitrary: the caller knows which side is
        in front) and the singular values of the 2N x 12 system, largest
        first, so the caller can refuse a degenerate configuration (with N >= 6
        points not on one plane, ``s[-2]`` is well away from zero).
    """
    Xh = homogeneous(X)
    x = np.asarray(x, float)
    w = x[:, 2:3] if x.shape[1] == 3 else np.ones((len(x), 1))
    A = np.zeros((2 * len(Xh), 12))
    A[0::2, 0:4] = Xh * w
    A[0::2, 8:12] = -Xh * x[:, 0:1]
    A[1::2, 4:8] = Xh * w
    A[1::2, 8:12] = -Xh * x[:, 1:2]
    _, s, Vt = np.linalg.svd(A)
    return Vt[-1].reshape(3, 4), s


def _similarity_normalizer(p: np.ndarray) -> np.ndarray:
    c = p.mean(axis=0)
    d = np.sqrt(((p - c) ** 2).sum(axis=1)).mean()
    s = np.sqrt(2.0) / max(d, 1e-12)
    return np.array([[s, 0, -s * c[0]], [0, s, -s * c[1]], [0, 0, 1.0]])


def pose_from_points(K: np.ndarray, X: np.ndarray, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Camera pose (R, t) from N known 3D points and their pixels, given K.

    Coplanar points (N >= 4) go through the plane's homography, others
    (N >= 6) through a DLT of [R | t]; either is only a starting point for
    the bundle adjustment.
    """
    X = np.asarray(X, float)
    xn = apply_h(np.linalg.inv(K), uv)  # normalised camera coordinates
    c = X.mean(axis=0)
    U, S, Vt = np.linalg.svd(X - c)
    if len(X) < 6 or S[2] < 1e-6 * S[0]:
        # Plane frame: origin c, axes Vt[0], Vt[1].
        P2 = (X - c) @ Vt[:2].T
        H = dlt_homography(P2, xn)
        h1, h2, h3 = H[:, 0], H[:, 1], H[:, 2]
        lam = 2.0 / (np.linalg.norm(h1) + np.linalg.norm(h2))
        if lam * h3[2] < 0:  # the plane's origin must be in front of the camera
            lam = -lam
        r1, r2 = lam * h1, lam * h2
        Rp = nearest_rotation(np.column_stack([r1, r2, np.cross(r1, r2)]))
        tp = lam * h3
        # Rp maps plane-frame (e1, e2, n) to camera; world plane frame is Vt.
        R = Rp @ Vt
        t = tp - R @ c
        return R, t
    P, _ = dlt(X - c, xn)
    # P ~ lambda [R | t]; the real cube root of det carries lambda's sign.
    P = P / np.cbrt(np.linalg.det(P[:, :3]))
    R = nearest_rotation(P[:, :3])
    t0 = P[:, 3]
    return R, t0 - R @ c
