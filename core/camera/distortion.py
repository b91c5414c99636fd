"""OpenCV's radial lens distortion on normalised image coordinates.

The model (the project format's ``"radial"``, OpenCV's k1, k2 with the
tangential terms and k3 zero, Blender's tracking "Polynomial" model)::

    x_d = x (1 + k1 r^2 + k2 r^4),   r^2 = x^2 + y^2,

where ``x = (x, y)`` is a point in normalised coordinates (``K^-1 [u, v, 1]``
of an ideal pinhole camera) and ``x_d`` the same point as the lens shows it.
Distortion only rescales the radius: ``r_d = g(r) = r + k1 r^3 + k2 r^5``.

The model folds over where ``g'(r) = 1 + 3 k1 r^2 + 5 k2 r^4`` reaches zero
(:func:`fold_radius`): beyond that radius straight lines bend back and two
undistorted points land on one distorted pixel. ``k1 = -0.3`` folds at
``r = 1.054`` (a distorted radius of 0.703), inside a photo whose corners
are farther than 0.70 focal lengths from the principal point (any lens wider
than about 70 degrees on the diagonal). A distortion is only usable on the
photo's distorted radii below :func:`max_distorted_radius`; beyond it
:func:`undistort` refuses (or flags, on request).

Pixel helpers go through K (any skew), so they work in whichever pixel
convention K is in (:mod:`trapeze.core.base.conventions`: the project's, centre of
the top-left pixel at (0.5, 0.5)).
"""

from __future__ import annotations

import numpy as np

from ..base.errors import DistortionRangeError
from ..base.geometry import apply_h

#: Newton's iteration on the radius stops when a step is below this many
#: units of the radius's last place (relative precision ~1e-15).
_STEP_ULPS = 4.0
_MAX_ITERATIONS = 100


def distort(xy: np.ndarray, k1: float, k2: float) -> np.ndarray:
    """Normalised points (..., 2) as the lens shows them (..., 2)."""
    xy = np.asarray(xy, float)
    s = np.sum(xy * xy, axis=-1, keepdims=True)
    return xy * (1.0 + k1 * s + k2 * s * s)


def fold_radius(k1: float, k2: float) -> float:
    """The smallest undistorted radius r > 0 where d r_d / d r = 0 (``inf`` if the model never folds)."""
    # g'(r) = 1 + 3 k1 s + 5 k2 s^2 with s = r^2: its smallest positive root in s.
    roots = np.roots([5.0 * k2, 3.0 * k1, 1.0]) if (k1 or k2) else np.array([])
    real = roots[np.abs(roots.imag) <= 1e-12 * np.abs(roots)].real
    positive = real[real > 0]
    return float(np.sqrt(positive.min())) if positive.size else float("inf")


def max_distorted_radius(k1: float, k2: float) -> float:
    """The largest distorted radius the model reaches before it folds (``inf`` if it never folds)."""
    r = fold_radius(k1, k2)
    return r * (1.0 + k1 * r * r + k2 * r**4) if np.isfinite(r) else float("inf")


def undistort(xy_d: np.ndarray, k1: float, k2: float, *, beyond_fold: str = "raise") -> np.ndarray:
    """The normalised points (..., 2) whose distortion is `xy_d` (..., 2): the inverse of :func:`distort`.

    Newton's method on the radius, r_d = g(r), vectorised over the points and
    safeguarded by a bracket [lo, hi] around the root (a step leaving it is
    replaced by bisection), so it converges for every point the model can
    reach; it stops when every step is below 4 ulps of its radius, so
    ``distort(undistort(p)) == p`` to about 1e-15 relative.

    A distorted radius at or beyond :func:`max_distorted_radius` has no
    preimage before the fold: ``beyond_fold="raise"`` refuses with a
    :class:`DistortionRangeError`, ``"nan"`` returns NaN for those points.
    """
    if beyond_fold not in ("raise", "nan"):
        raise ValueError(f"beyond_fold must be 'raise' or 'nan', not {beyond_fold!r}")
    xy_d = np.asarray(xy_d, float)
    r_d = np.sqrt(np.sum(xy_d * xy_d, axis=-1))
    r_fold = fold_radius(k1, k2)
    reachable = r_d < max_distorted_radius(k1, k2)
    if beyond_fold == "raise" and not reachable.all():
        raise DistortionRangeError(
            f"lens distortion k1={k1:g}, k2={k2:g} folds over at a distorted radius of "
            f"{max_distorted_radius(k1, k2):.4g} focal lengths, and a point lies at {r_d[~reachable].max():.4g}: "
            "no undistorted position exists there; check k1 and k2 (a strong barrel distortion needs k2 > 0 "
            "to reach the photo's corners)"
        )
    target = np.where(reachable, r_d, 0.0)
    lo = np.zeros_like(target)
    if np.isfinite(r_fold):
        hi = np.full_like(target, r_fold)
    else:
        # No fold: k2 >= 0 and the factor 1 + k1 s + k2 s^2 has a positive minimum f_min, so r <= r_d / f_min.
        f_min = 1.0 if k1 >= 0 else 1.0 - k1 * k1 / (4.0 * k2)
        hi = target / f_min
    r = np.clip(target, lo, hi)
    for _ in range(_MAX_ITERATIONS):
        s = r * r
        value = r * (1.0 + k1 * s + k2 * s * s) - target
        slope = 1.0 + 3.0 * k1 * s + 5.0 * k2 * s * s
        lo = np.where(value < 0, r, lo)
        hi = np.where(value > 0, r, hi)
        with np.errstate(divide="ignore", invalid="ignore"):
            newton = r - value / slope
        inside = (newton > lo) & (newton < hi) & np.isfinite(newton)
        r_new = np.where(inside, newton, 0.5 * (lo + hi))
        r_new = np.where(value == 0, r, r_new)
        step = np.abs(r_new - r)
        r = r_new
        if np.all(step <= _STEP_ULPS * np.spacing(np.maximum(r, np.finfo(float).tiny))):
            break
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(target > 0, r / np.where(target > 0, target, 1.0), 1.0)
    xy = xy_d * scale[..., None]
    return np.where(reachable[..., None], xy, np.nan)


def distort_jacobian(xy: np.ndarray, k1: float, k2: float) -> np.ndarray:
    """d x_d / d x at normalised points (N, 2): (N, 2, 2), row = component of x_d, column = of x.

    x_d = f(s) x with s = r^2, f = 1 + k1 s + k2 s^2, so
    d x_d / d x = f I + 2 f'(s) x x^T, f'(s) = k1 + 2 k2 s (symmetric).
    """
    xy = np.asarray(xy, float)
    s = np.sum(xy * xy, axis=-1)
    f = 1.0 + k1 * s + k2 * s * s
    df = k1 + 2.0 * k2 * s
    return f[:, None, None] * np.eye(2) + 2.0 * df[:, None, None] * xy[:, :, None] * xy[:, None, :]


def distort_coefficient_jacobian(xy: np.ndarray) -> np.ndarray:
    """d x_d / d (k1, k2) at normalised points (N, 2): (N, 2, 2), columns k1, k2 (x r^2, x r^4)."""
    xy = np.asarray(xy, float)
    s = np.sum(xy * xy, axis=-1)
    return np.stack([xy * s[:, None], xy * (s * s)[:, None]], axis=-1)


def undistort_jacobians(xy: np.ndarray, k1: float, k2: float) -> tuple[np.ndarray, np.ndarray]:
    """Derivatives of :func:`undistort` at the undistorted points `xy` (N, 2) (its result, so no second
    Newton iteration): d x / d x_d (N, 2, 2) and d x / d (k1, k2) (N, 2, 2).

    By the implicit function theorem on x_d = distort(x, k): d x / d x_d = (d x_d / d x)^-1 and
    d x / d k = -(d x_d / d x)^-1 d x_d / d k; for a mark measured in the photo (a point on a line)
    whose residual lives in undistorted coordinates.
    """
    jacobian = distort_jacobian(xy, k1, k2)
    inverse = np.linalg.inv(jacobian)
    return inverse, -inverse @ distort_coefficient_jacobian(xy)


def pixels_to_normalised(uv: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Pixels (..., 2) to normalised coordinates, K^-1 [u, v, 1] (K in the same pixel convention)."""
    return apply_h(np.linalg.inv(K), uv)


def normalised_to_pixels(xy: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Normalised coordinates (..., 2) to pixels, K [x, y, 1]."""
    return apply_h(K, xy)


def distort_pixels(uv: np.ndarray, K: np.ndarray, k1: float, k2: float) -> np.ndarray:
    """Ideal pinhole pixels (..., 2) of camera K to where the lens shows them."""
    return normalised_to_pixels(distort(pixels_to_normalised(uv, K), k1, k2), K)


def undistort_pixels(uv_d: np.ndarray, K: np.ndarray, k1: float, k2: float, *, beyond_fold: str = "raise") -> np.ndarray:
    """Photo pixels (..., 2) to the ideal pinhole pixels of camera K (inverse of :func:`distort_pixels`)."""
    return normalised_to_pixels(undistort(pixels_to_normalised(uv_d, K), k1, k2, beyond_fold=beyond_fold), K)


def image_radius(K: np.ndarray, size: tuple[float, float]) -> float:
    """The largest normalised radius of the photo's corners (W x H pixels, K in the project's convention)."""
    w, h = float(size[0]), float(size[1])
    corners = pixels_to_normalised(np.array([[0.0, 0.0], [w, 0.0], [0.0, h], [w, h]]), K)
    return float(np.sqrt(np.sum(corners * corners, axis=-1)).max())


def check_distortion_covers(K: np.ndarray, size: tuple[float, float], k1: float, k2: float) -> None:
    """Refuse a distortion that folds over inside the photo (its corners beyond :func:`max_distorted_radius`)."""
    reach = max_distorted_radius(k1, k2)
    radius = image_radius(K, size)
    if radius >= reach:
        raise DistortionRangeError(
            f"lens distortion k1={k1:g}, k2={k2:g} folds over at {reach:.4g} focal lengths from the principal "
            f"point, inside the photo (its corners are at {radius:.4g}): straight lines would bend back near the "
            "corners; check k1 and k2, or mark points nearer the corners so that k2 can be estimated"
        )
