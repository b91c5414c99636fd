"""Lens distortion from straightness alone (the plumb-line method), as a start for the bundle.

Points marked along lines that are straight in 3D lie on curves in a photo;
the distortion that straightens them is measured by nothing else (no 3D
model, no pose), which is what makes it a good linear start.

The fit works in the photo's normalised coordinates ``x_d = K^-1 [u, v, 1]``
with a model of the *inverse* of the lens, polynomial in the distorted
radius, ``x = x_d (1 + a1 r_d^2 + a2 r_d^4)``: the points are distorted, so
this is linear in (a1, a2) where OpenCV's forward model would need an
iteration per point. Every line's undistorted points must lie on one
straight line ``n . x = c``; the residuals ``n . x - c`` are bilinear in the
unknowns, and Gauss-Newton from a = 0 (no distortion) solves them, each step
one linear least-squares problem in (a1, a2) after each line's own two
parameters (direction and offset) are projected out. The converged inverse
is then turned into OpenCV's forward k1, k2 by a linear least-squares fit of
``r_d / r - 1 = k1 r^2 + k2 r^4`` over the radii the points span: the
linear start, within a few percent of the truth (two terms of the inverse
series miss most near a strong barrel's fold: 7 % at k1 = -0.3 with points
out to 0.64 focal lengths). From there the same Gauss-Newton on OpenCV's
model itself (the points undistorted by Newton's method, their derivatives by
the implicit function theorem from :mod:`trapeze.core.camera.distortion`'s
Jacobians) makes exact lines give the exact k1, k2.

Straightness fixes the distortion in pixels, ``k1 / f^2`` and ``k2 / f^4``,
not in normalised coordinates: k1 from a focal length off by p percent is
off by about 2p percent, so pass the best K there is (the linear start's).
The principal point is taken as the centre of distortion; a guess a few
percent of the image off moves k1 little (the bundle refines both).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..camera.distortion import pixels_to_normalised, undistort, undistort_jacobians
from ..base.errors import UnderdeterminedError
from .lines import line_fits

#: Gauss-Newton stops when a step changes (a1, a2) by less than this.
_STEP_TOLERANCE = 1e-13
_MAX_ITERATIONS = 50
#: Below this smallest singular value of the reduced system (its columns in
#: units of each coefficient's whole effect on the points), the lines do not
#: measure the coefficients (e.g. lines through the centre, or two points each).
_RANK_TOLERANCE = 1e-6


@dataclass(frozen=True)
class PlumbLineFit:
    """OpenCV's radial k1, k2 for the K given, and how straight the lines come out."""

    k1: float
    k2: float
    #: standard deviations of k1, k2 from the lines' scatter about straightness (NaN without redundancy,
    #: or when stage 2 did not run)
    std: tuple[float, float]
    #: RMS distance of the undistorted points from their lines, in pixels (focal lengths x fu).
    rms_px: float
    #: the inverse model's coefficients, x = x_d (1 + a1 r_d^2 + a2 r_d^4) (stage 1)
    inverse: tuple[float, float]
    #: OpenCV's k1, k2 closest to that inverse: the start of stage 2
    linear: tuple[float, float]
    #: Gauss-Newton steps of stage 2 (0: it did not run, k1, k2 are stage 1's)
    iterations: int


class _Lines:
    """Every line's points stacked into one array, so that one numpy call evaluates a model on all of them (a
    photo's detected edges are hundreds of lines: a call a line made the fit minutes long)."""

    def __init__(self, curves):
        self.points = np.concatenate(curves)
        self.count = np.array([len(c) for c in curves])
        self.line = np.repeat(np.arange(len(curves)), self.count)

    def mean(self, values: np.ndarray) -> np.ndarray:
        """Each line's mean of ``values`` (one a point), one row a line."""
        sums = np.stack([np.bincount(self.line, weights=v, minlength=len(self.count)) for v in values.T], axis=1)
        return sums / self.count[:, None]

    def reduced_rows(self, x: np.ndarray, dx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For the undistorted points x (N, 2) and their derivatives dx (N, 2, m) by the m distortion
        coefficients: the residuals from each line's best straight line and their derivatives, with each line's
        own two parameters (offset, direction) projected out."""
        centroid, normal = line_fits(x, self.count)  # each line's total-least-squares fit
        centred, normal = x - centroid[self.line], normal[self.line]
        along = normal[:, 0] * centred[:, 1] - normal[:, 1] * centred[:, 0]  # along the line's direction
        residual = np.sum(centred * normal, axis=1)
        jacobian = np.einsum("ni,nim->nm", normal, dx)
        # The line's offset and rotation about its centroid move the residuals by 1 and by `along` (orthogonal:
        # `along` sums to zero over a line), so projecting them out is two per-line regressions.
        along = along - self.mean(along[:, None])[self.line, 0]
        spread = self.mean(along[:, None] ** 2)[self.line, 0]
        spread = np.where(spread > 0, spread, np.inf)  # a line of coincident points: no rotation to take out

        def project_out(values):
            values = values.reshape(len(x), -1)
            offset = self.mean(values)[self.line]
            turn = self.mean(values * along[:, None])[self.line] / spread[:, None]
            return values - offset - turn * along[:, None]

        return project_out(residual)[:, 0], project_out(jacobian)


def _inverse_model(x_d: np.ndarray, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """x = x_d (1 + a1 s + a2 s^2), s = r_d^2, and dx / da (x is linear in a)."""
    s = np.sum(x_d * x_d, axis=1)
    powers = np.stack([s ** (j + 1) for j in range(len(a))], axis=1)
    return x_d * (1.0 + powers @ a)[:, None], x_d[:, :, None] * powers[:, None, :]


def _forward_model(x_d: np.ndarray, k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """x = undistort(x_d; k1, k2) and dx / dk (by the implicit function theorem). NaN where x_d lies
    beyond k's fold."""
    k1, k2 = float(k[0]), (float(k[1]) if len(k) == 2 else 0.0)
    x = undistort(x_d, k1, k2, beyond_fold="nan")
    if not np.isfinite(x).all():
        return x, np.full(x.shape + (len(k),), np.nan)
    return x, undistort_jacobians(x, k1, k2)[1][:, :, : len(k)]


def _gauss_newton(curves: _Lines, model, start: np.ndarray, advice: str):
    """Minimise the lines' straightness residuals over the coefficients of `model` from `start`:
    (coefficients, final residuals, final (scaled Jacobian, column scales), iterations). Each step is one linear least-squares problem; a
    step that takes points beyond the model's fold (NaN), or leaves them less straight, is halved."""

    def rows(theta):
        x, dx = model(curves.points, theta)
        if not (np.isfinite(x).all() and np.isfinite(dx).all()):  # beyond the fold: the caller halves the step
            return np.full(len(x), np.nan), (np.full((len(x), len(theta)), np.nan), np.ones(len(theta)))
        residual, jacobian = curves.reduced_rows(x, dx)
        # How far the coefficients move the points at all: the scale the curvature they measure is judged by.
        scale = np.sqrt(np.sum(dx * dx, axis=(0, 1)))
        scale = np.where(scale > 0, scale, np.inf)  # points all at the centre: nothing measured (a zero column)
        return residual, (jacobian / scale, scale)

    theta = start
    residual, jacobian = rows(theta)
    iterations = 0
    for iterations in range(1, _MAX_ITERATIONS + 1):
        # Columns in units of the coefficients' whole effect: tiny singular values mean the lines' curvature
        # does not tell (a combination of) them apart from a shift or turn of the lines.
        scaled, scale = jacobian
        singular = np.linalg.svd(scaled, compute_uv=False)
        if not singular[-1] > _RANK_TOLERANCE:
            raise UnderdeterminedError(advice)
        step = np.linalg.lstsq(scaled, -residual, rcond=None)[0] / scale
        cost = residual @ residual
        for _ in range(30):
            new_residual, new_jacobian = rows(theta + step)
            # A step is taken when the model stays unfolded over the points and the lines come out straighter:
            # Gauss-Newton's full step can overshoot far from the optimum (biased short lines took k1 to 1e29).
            if (np.isfinite(new_residual).all() and np.isfinite(new_jacobian[0]).all()
                    and new_residual @ new_residual <= cost * (1.0 + 1e-12)):
                break
            step = step / 2
        else:
            break  # no step towards the optimum improves on the last good one, or every one folds the model
        theta = theta + step
        residual, jacobian = new_residual, new_jacobian
        if np.abs(step).max() < _STEP_TOLERANCE:
            break
    return theta, residual, jacobian, iterations


def _standard_deviations(residual: np.ndarray, jacobian, dof: int) -> np.ndarray:
    """sigma^2 (J^T J)^-1's diagonal square roots, sigma^2 estimated from the residuals (NaN without redundancy)."""
    scaled, scale = jacobian
    if dof <= 0:
        return np.full(scaled.shape[1], np.nan)
    covariance = np.linalg.inv(scaled.T @ scaled) * (residual @ residual / dof) / np.outer(scale, scale)
    return np.sqrt(np.diag(covariance))


def plumb_line(lines: Sequence[np.ndarray], K: np.ndarray, *, estimate_k2: bool = True) -> PlumbLineFit:
    """Radial distortion (k1, and k2 unless `estimate_k2` is False) that makes `lines` straight.

    `lines`: for each 3D straight line, its marked points (N, 2) in photo
    pixels (distorted, as marked), in K's pixel convention; lines of fewer
    than three points say nothing about curvature and are left out. `K`: the
    camera's best guess (its principal point is the centre of distortion, its
    focal length sets the scale of k1, k2). Refuses with an
    :class:`UnderdeterminedError` when the lines do not measure the distortion.
    """
    n_coefficients = 2 if estimate_k2 else 1
    curves = [pixels_to_normalised(np.asarray(p, float), K) for p in lines if len(p) >= 3]
    advice = (
        "the lines do not measure the lens distortion: mark three or more points along each of several "
        "straight lines, away from the photo's centre and reaching towards its edges"
        + (", or estimate k1 alone" if estimate_k2 else "")
    )
    if not curves:
        raise UnderdeterminedError(advice)
    curves = _Lines(curves)
    # 1. The inverse model, linear in its coefficients: Gauss-Newton from no distortion.
    a, residual, jacobian, _ = _gauss_newton(curves, _inverse_model, np.zeros(n_coefficients), advice)
    r_d_max = float(np.sqrt(np.sum(curves.points**2, axis=1)).max())
    k = linear = _forward_from_inverse(a, r_d_max, n_coefficients)
    # 2. OpenCV's forward model itself from there (two terms of the inverse approximate the inverse of a
    #    strong k1 to a few percent only), unless that start already folds inside the points.
    iterations = 0
    if np.isfinite(_forward_model(np.array([[r_d_max, 0.0]]), k)[0]).all():
        k, residual, jacobian, iterations = _gauss_newton(curves, _forward_model, k, advice)
    # Each line's offset and direction are fitted too: two degrees of freedom a line.
    dof = len(residual) - 2 * len(curves.count) - n_coefficients
    std = _standard_deviations(residual, jacobian, dof) if iterations else np.full(n_coefficients, np.nan)
    return PlumbLineFit(
        k1=float(k[0]),
        k2=float(k[1]) if estimate_k2 else 0.0,
        std=(float(std[0]), float(std[1]) if estimate_k2 else 0.0),
        rms_px=float(np.sqrt(np.mean(residual**2)) * K[0, 0]),
        inverse=(float(a[0]), float(a[1]) if estimate_k2 else 0.0),
        linear=(float(linear[0]), float(linear[1]) if estimate_k2 else 0.0),
        iterations=iterations,
    )


def _forward_from_inverse(a: np.ndarray, r_d_max: float, n_coefficients: int) -> np.ndarray:
    """OpenCV's forward k's closest to the inverse model x = x_d (1 + a1 r_d^2 + a2 r_d^4) on [0, r_d_max]."""
    r_d = np.linspace(0.0, r_d_max, 201)[1:]
    s_d = r_d * r_d
    r = r_d * (1.0 + a[0] * s_d + (a[1] * s_d * s_d if n_coefficients == 2 else 0.0))
    s = r * r
    design = np.stack([s ** (j + 1) for j in range(n_coefficients)], axis=1)
    return np.linalg.lstsq(design, r_d / r - 1.0, rcond=None)[0]
