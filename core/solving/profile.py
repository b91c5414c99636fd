"""The profile likelihood of a camera's focal length: an honest range where the linearisation is not.

The covariance ``sigma^2 (J^T J)^-1`` describes the fit near its minimum as a
quadratic. When the marks show little perspective (a shape a few pixels
across, a rectangle seen nearly head-on) the cost is far from quadratic in
the focal length: flat towards long lenses, steep towards short ones, and a
minimum at f = 110 px with a "standard deviation" of 14 px can sit 2 sigma
(in likelihood) from the true 1100 px.

The profile follows the cost with the focal length held at a value and
everything else refitted. The range where the cost rises by less than
``z^2 sigma^2`` is the likelihood-ratio interval at z sigma (Wilks), which
is what a user's "±" should mean. It costs a few small refits, so it is run
only where the linear standard deviation is a sizeable fraction of the focal
length.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
import scipy.optimize

from .bundle import sparse_gauss_newton

#: The interval is the likelihood-ratio interval at this many sigma (95 %).
Z = 2.0
#: Refits per side: steps doubling in log focal length from the first, halved where one overshoots.
MAX_REFITS = 16
#: A step whose cost rise exceeds OVERSHOOT^2 times the target is retried at half the length: the crossing
#: is interpolated from a rise of at most twice the target's root, and a refit thrown into another basin
#: (a far start) is caught.
OVERSHOOT = 2.0
#: The longest step (log focal length, a factor 1.65): a refit started further away wanders off (its
#: rotations and the lines' offsets are those of another focal length) and costs more than two short ones.
MAX_STEP = 0.5
#: Added to the refitted parameters for the optimiser (see `_refit_with_fixed`): none of them is then near 0.
SHIFT = 1.0
#: Refits that place a bracketed crossing (regula falsi in the root of the cost rise).
CROSSING_REFITS = 2
#: A refit's evaluations per free parameter before it counts as unconverged (the dense solver), and its iterations
#: (the sparse one, lines: a parameter a line): dense Levenberg-Marquardt on a York photo of 300 lines with one
#: mislabelled took 446 s for the profile's refits (each iteration a 400-column QR, up to 4000 evaluations).
REFIT_NFEV, REFIT_ITERATIONS = 10, 30
#: Problems larger than this (parameters) are not profiled (photos of large scenes fix f well).
MAX_PARAMETERS = 400


@dataclass
class FocalInterval:
    """The Z-sigma likelihood-ratio interval of a focal length, in pixels."""

    lo: float  # 0.0 when the marks give no lower bound within the search
    hi: float  # math.inf when they give no upper bound
    better_x: np.ndarray | None = None  # a parameter vector that fits better than the solution, if one was met


def _refit_with_fixed(bundle, x: np.ndarray, col: int, value: float) -> tuple[np.ndarray, float, bool]:
    """Everything but parameter `col` refitted with it held at `value`; (x, residual sum of squares, converged).

    A refit from a near start converges in a few dozen evaluations; one that has not after REFIT_NFEV per
    parameter is wandering from a start too far away, and is reported unconverged rather than run on.
    """
    free = np.ones(len(x), bool)
    free[col] = False
    full = x.copy()
    full[col] = value

    # The refit works on z + SHIFT: MINPACK (and trf) size the first trust region by |x0|, and the parameters
    # left when f is held are offsets from the start's rotations and lines, all 0 at a solution of lines
    # only: from 0 the first steps are ~1e-12, the cost barely falls, and the refit stops at once (ftol)
    # with its start's cost, far above the profile's.
    def expand(w):
        out = full.copy()
        out[free] = w - SHIFT
        return out

    def fun(w):
        return bundle.residuals(expand(w))

    if bundle.layout.n > bundle.dense_limit:  # the bundle's own sparse solver, as its refinement runs

        def sparse_jac(w):
            return bundle.jacobian(expand(w), sparse=True)[:, free]

        w, info = sparse_gauss_newton(fun, sparse_jac, x[free] + SHIFT, max_iter=REFIT_ITERATIONS)
        return expand(w), 2.0 * info["cost"], info["status"] in (1, 2)

    def jac(w):
        return bundle.jacobian(expand(w), sparse=False)[:, free]

    method = "lm" if bundle.m >= free.sum() else "trf"
    res = scipy.optimize.least_squares(fun, x[free] + SHIFT, jac=jac, method=method, x_scale="jac", xtol=1e-10,
                                       ftol=1e-10, gtol=1e-10, max_nfev=REFIT_NFEV * (int(free.sum()) + 1))
    r = res.fun
    return expand(res.x), float(r @ r), res.status > 0


def _crossing(bundle, col, S, f0, rss0, target, xs, u, d, u_far, d_far) -> float:
    """Where the cost rise crosses `target` between u (rise d < target, fit xs) and u_far (d_far >= target).

    The signed root of the rise is nearly linear in the parameter (Wilks), so the crossing is interpolated in
    it (regula falsi), each new point refitted from the nearest fit below the target: a refit that stopped
    in another local minimum (a rise too high, a bound too close) is replaced by one from a nearer start.
    """
    for _ in range(CROSSING_REFITS):
        a = (math.sqrt(target) - math.sqrt(d)) / (math.sqrt(d_far) - math.sqrt(d))
        u_mid = u + a * (u_far - u)
        try:
            with np.errstate(all="ignore"):
                x_mid, rss, _ = _refit_with_fixed(bundle, xs, col, f0 * math.exp(u_mid) / S)
        except (np.linalg.LinAlgError, ValueError):
            break
        d_mid = rss - rss0
        if not (np.all(bundle.depths(x_mid) > 0) and math.isfinite(d_mid)):
            break
        if d_mid < target:
            xs, u, d = x_mid, u_mid, max(d_mid, 0.0)
        else:
            u_far, d_far = u_mid, d_mid
    a = (math.sqrt(target) - math.sqrt(d)) / (math.sqrt(d_far) - math.sqrt(d))
    return u + a * (u_far - u)


def focal_interval(bundle, x: np.ndarray, body, sigma_px: float, f_std_px: float, f_range: tuple[float, float],
                   plausible: Callable[[np.ndarray], bool] | None = None) -> FocalInterval | None:
    """The Z-sigma profile interval of `body`'s focal length (pixels), or None when it cannot be computed.

    Args:
        bundle, x: the solved bundle and its solution.
        body: the body's layout (`bundle.layout.bodies[i]`), with "f" among its free parameters.
        sigma_px: the marking noise the covariance used.
        f_std_px: the linear standard deviation of the focal length, which sets the first step.
        f_range: (lowest, highest) focal length worth searching, in pixels (plausible lenses).
        plausible: whether the refitted parameters are a camera a photo can have (e.g. its principal point
            in the photo); the walk stops at the last plausible one. A free principal point runs off
            towards the affine limit (thousands of image sizes away at f = 50 image sizes) where a camera
            that no photo has fits nearly as well; such fits say nothing about the focal length.
    """
    if "f" not in body.free or bundle.layout.n > MAX_PARAMETERS or not sigma_px > 0:
        return None
    col = bundle.layout.offsets[("body", body.id)] + body.free.index("f")
    if not x[col] > 0:
        return None
    r0 = bundle.residuals(x)
    rss0 = float(r0 @ r0)
    f0 = x[col] * body.S
    target = Z**2 * sigma_px**2
    step0 = min(max(Z * f_std_px / f0, 0.01), MAX_STEP)  # in log focal length; the range cuts the walk short
    better = None
    bounds = []
    for direction in (-1.0, 1.0):
        edge = math.log((f_range[0] if direction < 0 else f_range[1]) / f0)
        xs, u, d, step = x, 0.0, 0.0, step0
        bound = 0.0 if direction < 0 else math.inf  # the range's end reached below the target: unbounded
        for _ in range(MAX_REFITS):
            if (edge - u) * direction <= 0:
                break
            u_new = u + direction * step
            if (u_new - edge) * direction > 0:
                u_new = edge
            try:
                with np.errstate(all="ignore"):
                    x_new, rss, converged = _refit_with_fixed(bundle, xs, col, f0 * math.exp(u_new) / body.S)
            except (np.linalg.LinAlgError, ValueError):
                break
            if not (np.all(bundle.depths(x_new) > 0) and math.isfinite(rss)):
                break
            if plausible is not None and not plausible(x_new):
                bound = f0 * math.exp(u)  # no plausible camera beyond the last fit below the target
                break
            d_new = rss - rss0
            if d_new < -1e-9 * max(rss0, 1e-300) and (better is None or rss < better[1]):
                better = (x_new.copy(), rss)
            # An unconverged refit's cost is an upper bound of the profile's: below the target it is as good
            # as a converged one (the flat side of a camera near the affine limit converges slowly).
            if (d_new > OVERSHOOT**2 * target or (d_new >= target and not converged)) and abs(u_new - u) > step0 / 64:
                # Too far past the crossing to place it, or a refit that jumped into another basin (the
                # rotations or the lines' offsets of a far start): a shorter step from the last good fit.
                step = abs(u_new - u) / 2
                continue
            if d_new >= target:
                bound = f0 * math.exp(_crossing(bundle, col, body.S, f0, rss0, target, xs, u, d, u_new, d_new))
                break
            xs, u, d, step = x_new, u_new, max(d_new, 0.0), min(2 * step, MAX_STEP)
        bounds.append(bound)
    return FocalInterval(lo=bounds[0], hi=bounds[1], better_x=None if better is None else better[0])
