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

import numpy as np
import scipy.optimize

#: The interval is the likelihood-ratio interval at this many sigma (95 %).
Z = 2.0
#: Outward steps per side, each doubling the distance in log focal length.
MAX_STEPS = 8
#: Problems larger than this (parameters) are not profiled (photos of large scenes fix f well).
MAX_PARAMETERS = 400


@dataclass
class FocalInterval:
    """The Z-sigma likelihood-ratio interval of a focal length, in pixels."""

    lo: float  # 0.0 when the marks give no lower bound within the search
    hi: float  # math.inf when they give no upper bound
    better_x: np.ndarray | None = None  # a parameter vector that fits better than the solution, if one was met


def _refit_with_fixed(bundle, x: np.ndarray, col: int, value: float) -> tuple[np.ndarray, float]:
    """Everything but parameter `col` refitted with it held at `value`; (x, residual sum of squares)."""
    free = np.ones(len(x), bool)
    free[col] = False
    full = x.copy()
    full[col] = value

    def expand(z):
        out = full.copy()
        out[free] = z
        return out

    def fun(z):
        return bundle.residuals(expand(z))

    def jac(z):
        return bundle.jacobian(expand(z), sparse=False)[:, free]

    method = "lm" if bundle.m >= free.sum() else "trf"
    res = scipy.optimize.least_squares(fun, x[free], jac=jac, method=method, x_scale="jac", xtol=1e-10,
                                       ftol=1e-10, gtol=1e-10, max_nfev=50 * (int(free.sum()) + 1))
    r = res.fun
    return expand(res.x), float(r @ r)


def focal_interval(bundle, x: np.ndarray, body, sigma_px: float, f_std_px: float, f_range: tuple[float, float]) -> FocalInterval | None:
    """The Z-sigma profile interval of `body`'s focal length (pixels), or None when it cannot be computed.

    Args:
        bundle, x: the solved bundle and its solution.
        body: the body's layout (`bundle.layout.bodies[i]`), with "f" among its free parameters.
        sigma_px: the marking noise the covariance used.
        f_std_px: the linear standard deviation of the focal length, which sets the first step.
        f_range: (lowest, highest) focal length worth searching, in pixels (plausible lenses).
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
    step0 = min(max(Z * f_std_px / f0, 0.01), 1.0)  # in log focal length; the range cuts the walk short
    better = None
    bounds = []
    for direction in (-1.0, 1.0):
        xs, prev_u, prev_d = x, 0.0, 0.0
        bound = 0.0 if direction < 0 else math.inf
        for k in range(MAX_STEPS):
            u = direction * step0 * 2.0**k
            if not math.log(f_range[0] / f0) <= u <= math.log(f_range[1] / f0):
                break
            f = f0 * math.exp(u)
            try:
                with np.errstate(all="ignore"):
                    xs, rss = _refit_with_fixed(bundle, xs, col, f / body.S)
            except (np.linalg.LinAlgError, ValueError):
                break
            if not (np.all(bundle.depths(xs) > 0) and math.isfinite(rss)):
                break
            d = rss - rss0
            if d < -1e-9 * max(rss0, 1e-300) and (better is None or rss < better[1]):
                better = (xs.copy(), rss)
            if d >= target:
                # Interpolate the crossing in log f between the last two steps.
                a = (target - prev_d) / (d - prev_d) if d > prev_d else 1.0
                bound = f0 * math.exp(prev_u + a * (u - prev_u))
                break
            prev_u, prev_d = u, max(d, 0.0)
        bounds.append(bound)
    return FocalInterval(lo=bounds[0], hi=bounds[1], better_x=None if better is None else better[0])
