"""Honest focal std for detected lines: the scene's own departure from parallel and orthogonal directions.

The solver's std comes from the points' scatter about their lines. Hundreds of detected lines make it tiny,
but what limits a photo's focal length is how far the scene's "x", "y", "z" edges are from being exactly
parallel and orthogonal (a building that is not square, lines on a facade that is not quite plane, a lens's
residual bend, labelled York Urban's own vanishing directions are 86.7-89.9 degrees apart): an error shared
by every line of a set, which more lines do not average away.

Model: set s's true direction is its axis turned by a random small rotation of std `sigma_dir` (radians, in
the two directions across it). At the vanishing-point level (each axis set's vanishing point from its lines
alone, a point u_s on the unit sphere through the solved K), the camera (rotation, f, and the principal
point when free) is a generalised least-squares fit of the u_s with covariance
Sigma_s = Sigma_lines,s + sigma_dir^2 I (tangent plane). Its focal variance with sigma_dir, less that
without, is what the scene adds to the solver's own variance.

sigma_dir: the a-priori SIGMA_DIR_DEG pooled with the photo's own misfit of its vanishing points (2 n_sets
- unknowns degrees of freedom, none with two sets and the principal point known), weighted as PRIOR_DOF
degrees of freedom, as the solver pools the marking noise.

The same model gives the prior test (`contradiction`) the covariance the scene adds to a freed principal
point, aspect, skew or focal length (`scene_covariance`: any of them among the camera's unknowns).

The solver would do this itself with two parameters per axis set (its direction's turn off the axis) and a
prior residual (turn / sigma_dir) each: its covariance would then hold the term, and its estimate would
weigh each set by its direction's model error instead of by its count of lines.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

#: A-priori angle (degrees) of a scene's axis edges off exact parallel/orthogonal directions: calibrated on the
#: 54 York Urban training photos (RMS(focal error / std) 1.36, median |error / std| 0.75 against a normal's 0.67).
#: A photo's own vanishing points cannot show it: f absorbs most of a non-orthogonality.
SIGMA_DIR_DEG = 1.25
#: How many degrees of freedom the prior counts for when pooled with a photo's own misfit.
PRIOR_DOF = 3.0


def _tangent(u):
    """Two unit vectors across unit vector u."""
    a = np.array([1.0, 0, 0]) if abs(u[0]) < 0.9 else np.array([0, 1.0, 0])
    e1 = np.cross(u, a)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(u, e1)


def _angle(a, b):
    return np.arctan2(np.linalg.norm(np.cross(a, b, axis=-1), axis=-1), (a * b).sum(-1))


def _vp_sphere(lines_px, var_px, Kinv, iterations=2):
    """A set's vanishing direction from its lines alone (each (k, 2) points with their variance across),
    as a unit vector through Kinv and its 2x2 covariance in its tangent plane.

    A line's interpretation plane normal n = x_a x x_b (its first and last points on the sphere) misses the
    direction u by n.u; an end moved by delta px across changes it by about delta / f times the other end's
    angle to u over the line's own angle (the lever of a line pointing at u from afar)."""
    f = 1.0 / Kinv[0, 0]
    xa = np.array([[*pts[0], 1.0] for pts in lines_px]) @ Kinv.T
    xb = np.array([[*pts[-1], 1.0] for pts in lines_px]) @ Kinv.T
    xa /= np.linalg.norm(xa, axis=1, keepdims=True)
    xb /= np.linalg.norm(xb, axis=1, keepdims=True)
    va = np.array([v[0] for v in var_px])
    vb = np.array([v[-1] for v in var_px])
    n = np.cross(xa, xb)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    w = np.ones(len(n))
    for _ in range(iterations + 1):
        M = (n.T * w) @ n
        u = np.linalg.eigh(M)[1][:, 0]
        ab = np.maximum(_angle(xa, xb), 1e-9)
        var = (va * (_angle(xb, u[None]) / ab) ** 2 + vb * (_angle(xa, u[None]) / ab) ** 2) / f**2
        w = 1.0 / np.maximum(var, 1e-18)
    e1, e2 = _tangent(u)
    T = np.column_stack([e1, e2])
    return u, np.linalg.inv(T.T @ ((n.T * w) @ n) @ T)


#: The camera's unknowns at the vanishing-point level, and how many each takes: the focal length (log fu), the
#: aspect (log fv/fu), the skew (px) and the principal point (px); the rotation's three come first.
_INTRINSICS = {"f": 1, "aspect": 1, "skew": 1, "pp": 2}
#: The bundle layout's names of a body's free intrinsics, as the model's.
_LAYOUT_NAMES = {"f": "f", "fv": "aspect", "s": "skew", "u0": "pp", "v0": "pp"}


def model_unknowns(layout_free) -> tuple:
    """The model's free intrinsics (in its order) for a body's free parameters (the bundle layout's names)."""
    named = {_LAYOUT_NAMES[n] for n in layout_free if n in _LAYOUT_NAMES}
    return tuple(n for n in _INTRINSICS if n in named)


def _slices(free) -> dict:
    """{intrinsic: its slice of theta} (the rotation is theta[:3])."""
    out, o = {}, 3
    for n in free:
        out[n] = slice(o, o + _INTRINSICS[n])
        o += _INTRINSICS[n]
    return out


def _model(theta, K0, R0, free):
    """The world axes' directions (columns, unit) seen by the camera turned by theta[:3] off R0, its
    intrinsics moved off K0 by the rest of theta (`free`'s order)."""
    at = _slices(free)
    R = Rotation.from_rotvec(theta[:3]).as_matrix() @ R0
    K = K0.copy()
    scale = np.exp(theta[at["f"]][0]) if "f" in at else 1.0
    K[0, 0] *= scale
    K[1, 1] *= scale * (np.exp(theta[at["aspect"]][0]) if "aspect" in at else 1.0)
    if "skew" in at:
        K[0, 1] += theta[at["skew"]][0]
    if "pp" in at:
        K[:2, 2] += theta[at["pp"]]
    D = np.linalg.inv(K0) @ K @ R
    return D / np.linalg.norm(D, axis=0)


def set_covariances(sets, K):
    """{axis: 2x2 tangent covariance (rad^2) of its vanishing direction from its lines alone}."""
    Kinv = np.linalg.inv(K)
    return {a: _vp_sphere(*sets[a], Kinv)[1] for a in sets if len(sets[a][0]) >= 2}


def _fit(sets, K, R, free):
    """(residuals, Jacobian, the lines' tangent covariance of each axis set's vanishing direction): the camera
    (`free`) at (K, R) against the sets' own vanishing directions, two residuals a set across its direction."""
    Kinv = np.linalg.inv(K)
    axes = [a for a in ("x", "y", "z") if a in sets and len(sets[a][0]) >= 2]
    idx = {"x": 0, "y": 1, "z": 2}
    meas = {a: _vp_sphere(*sets[a], Kinv) for a in axes}
    npar = 3 + sum(_INTRINSICS[n] for n in free)
    theta0 = np.zeros(npar)
    D0 = _model(theta0, K, R, free)
    Dk = [_model(theta0 + 1e-6 * np.eye(npar)[k], K, R, free) for k in range(npar)]
    rows, J = [], []
    for a in axes:
        u, _ = meas[a]
        d = D0[:, idx[a]]
        d = d * np.sign(d @ u)
        e1, e2 = _tangent(u)
        rows.extend([e1 @ d, e2 @ d])
        jr = []
        for k in range(npar):
            dk = Dk[k][:, idx[a]]
            dk = dk * np.sign(dk @ u)
            jr.append([(e1 @ dk - e1 @ d) / 1e-6, (e2 @ dk - e2 @ d) / 1e-6])
        J.extend(np.array(jr).T.tolist())
    return np.array(rows), np.array(J), [meas[a][1] for a in axes]


def _pooled_sigma2(r, J, lines_cov, sigma_dir_deg, prior_dof):
    """(sigma_dir^2 in rad^2, dof): the a-priori angle pooled with the misfit of the vanishing directions beyond
    their lines' own noise (the residual's sum of squares about the fit, its lines part taken off)."""
    dof = len(r) - J.shape[1]
    s0 = np.radians(sigma_dir_deg)
    if dof <= 0:
        return s0**2, dof
    lines_var = np.concatenate([np.diag(c) for c in lines_cov])
    res = r - J @ (np.linalg.pinv(J) @ r)
    excess = max(float(res @ res) - float(lines_var.sum()) * dof / len(r), 0.0)
    return (prior_dof * s0**2 + excess) / (prior_dof + dof), dof


def _gls_covariance(J, lines_cov, sig2):
    """The camera's covariance (theta) from vanishing directions of covariance lines + sig2 I each."""
    Sigma = np.zeros((len(J), len(J)))
    for i, c in enumerate(lines_cov):
        Sigma[2 * i:2 * i + 2, 2 * i:2 * i + 2] = c + sig2 * np.eye(2)
    return np.linalg.pinv(J.T @ np.linalg.inv(Sigma) @ J)


def scene_covariance(sets, K, R, free, *, sigma_dir_deg: float = SIGMA_DIR_DEG, prior_dof: float = PRIOR_DOF):
    """(what the direction error adds to the covariance of the camera's intrinsics, {intrinsic: slice of it},
    sigma_dir used in degrees, dof) for one photo whose camera has `free` unknowns (`model_unknowns`).

    Units: "f" and "aspect" are logarithms (relative), "skew" and "pp" pixels. sets: {axis "x"|"y"|"z": (list of
    (k, 2) points arrays, list of (k,) variances across, px^2)}; K, R: the solve's."""
    r, J, lines_cov = _fit(sets, K, R, free)
    s2, dof = _pooled_sigma2(r, J, lines_cov, sigma_dir_deg, prior_dof)
    extra = _gls_covariance(J, lines_cov, s2)[3:, 3:] - _gls_covariance(J, lines_cov, 0.0)[3:, 3:]
    at = {n: slice(sl.start - 3, sl.stop - 3) for n, sl in _slices(free).items()}
    return extra, at, float(np.degrees(np.sqrt(s2))), dof


def focal_std(sets, K, R, *, pp_free: bool, sigma_dir_deg: float = SIGMA_DIR_DEG, prior_dof: float = PRIOR_DOF):
    """(extra focal variance px^2, sigma_dir used in degrees, dof) for one photo (`scene_covariance`)."""
    extra, at, sigma_deg, dof = scene_covariance(sets, K, R, ("f", "pp") if pp_free else ("f",),
                                                 sigma_dir_deg=sigma_dir_deg, prior_dof=prior_dof)
    return max(float(extra[at["f"], at["f"]][0, 0]) * K[0, 0] ** 2, 0.0), sigma_deg, dof


def combine_photos(extras):
    """The direction error's covariance of a body's intrinsic seen in several photos: their scenes' errors are
    independent, so the information adds (each a matrix, or a variance)."""
    info = sum(np.linalg.inv(np.atleast_2d(e) + 1e-12 * np.eye(np.atleast_2d(e).shape[0])) for e in extras)
    out = np.linalg.inv(info)
    return out if np.ndim(extras[0]) else float(out[0, 0])
