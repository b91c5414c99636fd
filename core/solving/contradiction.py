"""Priors the marks contradict: each fixable prior freed one Gauss-Newton step from the solution.

A prior (``principal_point``, ``aspect``, ``skew``, ``focal_px``, a box's
known angle or length ratio) is not a residual: it removes parameters, so a
wrong one shows only as a fit worse for every mark (a principal point put at
the centre 3.5 std from where the marks put it moves the focal length 5
std). To test one, its value becomes a parameter theta at the solution: the
residuals' derivative there, ``j`` (finite differences of the bundle with the
prior moved), beside the bundle's own Jacobian J. At the constrained optimum
``J^T r = 0``, so one Gauss-Newton step of the freed fit moves theta by
``delta = -M^-1 j^T r`` with ``M = j^T (I - H) j`` (H the hat matrix, through
the covariance the solve already factorised: `MarginalCovariance.solve`), and
takes ``j^T r M^-1 r^T j`` off the sum of squares: over sigma^2 that is the
score (and Wald) statistic, a chi-square of as many degrees of freedom as the
prior fixes when the prior is true. A prior is named where its tail
probability is below ``ALPHA / n``, n the priors tested, so that a project
whose priors all hold is told otherwise with a chance of ALPHA at most
(measured on clean trials: tests/test_outliers.py).

Lines sets: what limits a principal point or a focal length from lines is less the points' scatter than the
scene's own departure from parallel and orthogonal directions, an error each set shares, which more lines do
not average away (York Urban's true principal point was named on 25 of 54 photos without it). So for a camera
prior the freed estimate's covariance is ``sigma^2 M^-1`` plus what that error adds to it
(`direction_noise.scene_covariance`, the model the detected focal std takes, with the fit's unknowns those of
the prior freed; photos of the body combined), and ``d^2 = delta^T C^-1 delta``. Boxes and trapezia, whose edges
are one rigid shape's, keep ``sigma^2 M^-1`` alone.

A prior the marks do not measure (a principal point from one rectangle:
``M`` = 0) is not tested: the marks cannot contradict what they do not see.
Square pixels and no skew are what every digital camera has: marks that
disagree with them are wrong marks (the outlier and misfit checks' business),
so only other values of those two are tested.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import math

import numpy as np
import scipy.stats

from ..model.shapes import BoxModel
from . import mark_weights
from .direction_noise import combine_photos, model_unknowns, scene_covariance
from .robust import axis_sets

#: The chance that a project whose every prior holds gets one named as contradicted (over all priors tested).
ALPHA = 0.01
#: The camera priors tested: the body's field, and the value that is not tested (what every digital camera has).
CAMERA_PRIORS = (("principal_point", None), ("aspect", 1.0), ("skew", 0.0), ("focal_px", None))
#: Each camera prior's unknowns at the vanishing-point level (`direction_noise.model_unknowns`'s names).
VP_UNKNOWNS = {"principal_point": "pp", "aspect": "aspect", "skew": "skew", "focal_px": "f"}
#: The finite-difference step of each kind of prior (pixels; fv / fu; degrees; a ratio, relative to its value).
STEPS = {"pixels": 1e-3, "aspect": 1e-6, "angle": 1e-5, "ratio": 1e-6}


@dataclasses.dataclass
class PriorTest:
    """One prior tested against the marks."""

    owner: object  # the CameraBody, or the shape (a box)
    prior: str  # the body's field ("principal_point", "aspect", "skew", "focal_px"), or a box's angle or ratio
    d: float  # the freed estimate's distance from the prior, in its own std (Mahalanobis)
    p: float  # the chance of a distance this large when the prior is true
    freed: np.ndarray  # the freed estimate of the prior's values (pixels, a ratio, degrees)
    std: np.ndarray  # and its std
    cov: np.ndarray | None = None  # its covariance (the marks' noise, and the scene's directions for lines sets)
    focal: float | None = None  # the focal length the step gives with the prior freed (camera priors), px
    flagged: bool = False


def test_priors(bundle, x: np.ndarray, J, cov, sigma_of, alpha: float = ALPHA) -> list[PriorTest]:
    """Every fixable prior of `bundle` (solved at x, Jacobian J, its covariance `cov`) tested; `sigma_of(rss, dof)`:
    the marking noise the standard deviations of a fit with that sum of squares and residual degrees of freedom
    use (the solver's pooled estimate), taken for the fit with the prior freed."""
    r = bundle.residuals(x)
    tests = []
    for owner, prior, values, move in _candidates(bundle):
        camera = hasattr(owner, "skew")
        scene = functools.partial(_scene_covariance, bundle, x, owner, prior) if camera else None
        t = _test(bundle, x, J, cov, r, values, move, sigma_of, owner.id if camera else None, scene)
        if t is not None:
            tests.append(PriorTest(owner=owner, prior=prior, **t))
    for t in tests:
        t.flagged = t.p < alpha / len(tests)
    return tests


def _candidates(bundle):
    """(owner, prior, its values, a context manager moving them by a vector) for every prior to test."""
    for body in bundle.problem.bodies:
        layout = next((b for b in bundle.layout.bodies if b.id == body.id), None)
        if layout is None:
            continue
        for prior, physical in CAMERA_PRIORS:
            if getattr(body, prior) in (None, physical):
                continue
            entries = {"principal_point": [(0, 2), (1, 2)], "skew": [(0, 1)], "focal_px": [(0, 0)]}.get(prior)
            if entries is None:  # aspect: fv = aspect * fu
                yield body, prior, np.array([layout.aspect]), _moving_attribute(bundle, layout, "aspect")
            else:
                yield body, prior, np.array([layout.K0[e] for e in entries]), _moving_entries(bundle, layout.K0, entries)
    for sid in bundle.layout.shapes:
        model = bundle.models[sid]
        if not isinstance(model, BoxModel):
            continue
        for key, value in model.known_angles.items():
            yield model.shape, key, np.array([math.degrees(value)]), _moving_angle(bundle, model, key)
        for key in model.shape.ratios:
            num, den = key.split("/")
            members = [n for n in "abc" if model.len.cls[n] == model.len.cls[num]]
            if len(members) == 2:  # one ratio ties the two: moving one coefficient moves that ratio alone
                yield (model.shape, key, np.array([model.len.coef[num] / model.len.coef[den]]),
                       _moving_ratio(bundle, model, num, den))


def _moving(bundle, get, put, shape_id=None):
    """A context manager moving a prior by a step and back; `shape_id`: the shape whose model the prior is."""
    @contextlib.contextmanager
    def move(step):
        old = get()
        put(old + step)
        bundle.forget(shape_id)
        try:
            yield
        finally:
            put(old)
            bundle.forget(shape_id)

    return move


def _moving_entries(bundle, K0, entries):
    def put(v):
        for e, value in zip(entries, v):
            K0[e] = value

    return _moving(bundle, lambda: np.array([K0[e] for e in entries]), put), "pixels"


def _moving_attribute(bundle, layout, name):
    return _moving(bundle, lambda: np.array([getattr(layout, name)]), lambda v: setattr(layout, name, float(v[0]))), \
        "aspect"


def _moving_angle(bundle, model, key):
    def put(v):
        model.known_angles[key] = math.radians(float(v[0]))

    return _moving(bundle, lambda: np.array([math.degrees(model.known_angles[key])]), put, model.shape.id), "angle"


def _moving_ratio(bundle, model, num, den):
    def put(v):
        model.len.coef[num] = float(v[0]) * model.len.coef[den]

    return (_moving(bundle, lambda: np.array([model.len.coef[num] / model.len.coef[den]]), put, model.shape.id),
            "ratio")


def _test(bundle, x, J, cov, r, values, move, sigma_of, body_id, scene=None) -> dict | None:
    """The freed estimate of a prior one Gauss-Newton step from the solution, its distance from the prior and that
    distance's chance (module docstring), or None when the marks do not measure it. `scene(sigma)`: the covariance
    the scene's direction error adds to the freed estimate (None: none)."""
    mover, kind = move
    h = STEPS[kind] * (float(values[0]) if kind == "ratio" else 1.0)
    cols = []
    for k in range(len(values)):  # forward differences: a test statistic needs no more than a few digits
        e = np.zeros(len(values))
        e[k] = h
        with mover(e):
            cols.append((bundle.residuals(x) - r) / h)
    j = np.column_stack(cols)
    U = np.asarray(J.T @ j)
    CU = cov.solve(U) if cov is not None else np.zeros_like(U)
    M = j.T @ j - U.T @ CU
    scale = float(np.trace(j.T @ j))
    if scale <= 0 or np.linalg.eigvalsh(M).min() <= 1e-9 * scale:
        return None  # the marks do not measure it (or it is already a parameter's direction)
    g = j.T @ r
    delta = -np.linalg.solve(M, g)
    if kind in ("angle", "ratio") and not 0 < float(values[0] + delta[0]) < (180.0 if kind == "angle" else math.inf):
        return None  # a step to no shape at all: the fit is too far from linear there to say anything
    drop = float(-g @ delta)
    sigma = sigma_of(max(float(r @ r) - drop, 0.0), bundle.m - bundle.layout.n - len(values))
    C = sigma**2 * np.linalg.inv(M)  # the freed estimate's covariance from the marks' noise...
    extra = scene(sigma) if scene is not None else None
    d2 = drop / sigma**2
    if extra is not None:  # ... and from the scene's own directions, which more lines do not average away
        C = C + extra
        d2 = float(delta @ np.linalg.solve(C, delta))
    std = np.sqrt(np.clip(np.diag(C), 0.0, None))
    step = -CU @ delta  # every parameter's move with it (the camera's focal length among them)
    return {"d": math.sqrt(max(d2, 0.0)), "p": float(scipy.stats.chi2.sf(d2, len(values))), "freed": values + delta,
            "std": std, "cov": C, "focal": _focal_after(bundle, x, step, body_id)}


def _scene_covariance(bundle, x, body, prior, sigma) -> np.ndarray | None:
    """The covariance the scene's departure from parallel and orthogonal directions adds to the freed estimate of
    a camera prior (its own units: px, or fv / fu), from every photo of the body with two axis lines sets or more
    (`direction_noise.scene_covariance`, the camera's unknowns those of the fit with the prior freed), each
    point's variance across its line the marking noise `sigma`'s; None without such photos."""
    layout = next(b for b in bundle.layout.bodies if b.id == body.id)
    free = model_unknowns(layout.free + [{"pp": "u0", "aspect": "fv", "skew": "s", "f": "f"}[VP_UNKNOWNS[prior]]])
    project = bundle.problem.project
    sigma0 = mark_weights.scale_px(project)
    K = bundle.K(x, body.id)
    _, Rp, _ = bundle.photo_poses(x)
    unit = {"f": K[0, 0], "aspect": layout.aspect or 1.0}.get(VP_UNKNOWNS[prior], 1.0)  # log f, log aspect
    extras = []
    for pid, i in bundle.photo_index.items():
        if project.photo(pid).camera != body.id:
            continue
        sets = axis_sets(project, pid, variance_scale=(sigma / sigma0) ** 2, absent=sigma0**2)
        if len(sets) >= 2:
            E, at, _, _ = scene_covariance(sets, K, Rp[i], free)
            extras.append(E[at[VP_UNKNOWNS[prior]], at[VP_UNKNOWNS[prior]]] * unit**2)
    return combine_photos(extras) if extras else None


def _focal_after(bundle, x, step, body_id) -> float | None:
    """The body's focal length after the freed step, when it is a parameter (px); None for a shape's prior."""
    b = next((b for b in bundle.layout.bodies if b.id == body_id), None)
    if b is None or "f" not in b.free:
        return None
    o = bundle.layout.offsets[("body", b.id)] + b.free.index("f")
    return float(b.S * (x[o] + step[o]))


def prior_words(t: PriorTest, size, name_of) -> str:
    """The warning for a contradicted prior, naming it as the project file does, with what the marks say."""
    v, s = t.freed, t.std
    if not hasattr(t.owner, "skew"):  # a box's known angle or ratio
        known = t.owner.ratios[t.prior] if "/" in t.prior else t.owner.angles_deg[t.prior]
        unit = "" if "/" in t.prior else " deg"
        return (f"shape {t.owner.id!r}: the marks contradict its known {'ratio' if '/' in t.prior else 'angle'} "
                f"{t.prior} {known:g}{unit}: freed, they put it at {v[0]:.4g} ± {s[0]:.2g}{unit}, {t.d:.2g} std from "
                "it: a real shape need not be what its priors say (a building's corner is rarely exactly square): "
                "leave it unknown if in doubt, or check the marks")
    b = t.owner
    if t.prior == "principal_point":
        what = (f"principal_point \"center\" ({size[0] / 2:g}, {size[1] / 2:g})" if b.principal_point == "center"
                else f"principal_point [{b.principal_point[0]:g}, {b.principal_point[1]:g}]")
        said = f"the principal point at ({v[0]:.4g}, {v[1]:.4g}) ± ({s[0]:.2g}, {s[1]:.2g}) px"
    elif t.prior == "aspect":
        what, said = f"aspect {b.aspect:g}", f"fv/fu at {v[0]:.4g} ± {s[0]:.2g}"
    elif t.prior == "skew":
        what, said = f"skew {b.skew:g}", f"the skew at {v[0]:.3g} ± {s[0]:.2g} px"
    else:
        what, said = f"focal_px {b.focal_px:g}", f"the focal length at {v[0]:.5g} ± {s[0]:.3g} px"
    focal = f", and the focal length at {t.focal:.5g} px" if t.focal is not None and t.prior != "focal_px" else ""
    return (f"camera {name_of(b)}: the marks contradict {what}: freed, they put {said}, {t.d:.2g} std from it{focal}: "
            f"drop the prior ({t.prior}: null) if it is not known, or check the marks")
