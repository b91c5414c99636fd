"""Priors the marks contradict: each fixable camera prior freed, the marks' own estimate compared with it.

A prior (``principal_point``, ``aspect``, ``skew``, ``focal_px``) is not a
residual: it removes parameters, so a wrong one shows only as a camera that
fits the marks worse, spread over every mark (a principal point put at the
centre 3.5 std from where the marks put it moves the focal length 5 std). To
test one, the same solution is taken into a bundle with that prior freed (its
parameters at the prior's values, every other parameter as solved: the
residuals are the same), and one Gauss-Newton step from there gives the freed
estimate ``theta = prior + delta`` with its covariance ``sigma^2 C``: at the
constrained optimum the gradient is ``(g_theta, 0)``, so ``delta = -C g_theta``
and ``d^2 = delta^T C^-1 delta / sigma^2`` (the Wald statistic, equal there
to the score test's drop of the sum of squares) follows a chi-square of as
many degrees of freedom as the prior fixes when the prior is true. A prior is
named where that tail probability is below ``ALPHA / n``, n the priors
tested, so that a project whose priors all hold is told otherwise with a
chance of ALPHA at most (measured on clean trials: tests/test_outliers.py).

A prior the marks cannot measure at all (a principal point from one
rectangle) makes the freed normal matrix singular: it is not tested, as the
marks cannot contradict what they do not see.
"""

from __future__ import annotations

import copy
import dataclasses
import math

import numpy as np
import scipy.stats

from .bundle import Bundle
from .covariance import MarginalCovariance, SingularNormalMatrix
from .shapes import BoxModel, _Lengths

#: The chance that a project whose every prior holds gets one named as contradicted (over all priors tested).
ALPHA = 0.01
#: The camera priors tested: the body's field, the bundle's parameters it fixes, and the value that is not tested:
#: square pixels and no skew are what every digital camera has, so marks that disagree with them are wrong marks
#: (the outlier and misfit checks' business), not a wrong prior; a principal point or a focal length is a guess
#: (the centre of a photo that was cropped, a focal length from the wrong lens) that may be wrong.
FIXABLE = (("principal_point", ("u0", "v0"), None), ("aspect", ("fv",), 1.0), ("skew", ("s",), 0.0),
           ("focal_px", ("f",), None))


@dataclasses.dataclass
class PriorTest:
    """One prior of one camera body, tested against the marks."""

    owner: object  # the CameraBody, or the shape (a box)
    prior: str  # the body's field ("principal_point", "aspect", "skew", "focal_px"), or a box's angle or ratio
    d: float  # the freed estimate's distance from the prior, in its own std (Mahalanobis)
    p: float  # the chance of a distance this large when the prior is true
    freed: dict  # what the freed camera would be: fu, fv, s, u0, v0 (px) and their std
    flagged: bool = False


def test_priors(bundle: Bundle, x: np.ndarray, sigma_of, alpha: float = ALPHA) -> list[PriorTest]:
    """Every fixable prior of every body of `bundle` (solved at x), and the known angles and length ratios of up to
    MAX_SHAPE_PRIORS of its boxes' priors, tested; `sigma_of(rss, dof)`: the marking noise the standard deviations
    of a fit with that sum of squares and residual degrees of freedom use (the solver's pooled estimate), taken
    for the fit with the prior freed."""
    tests = []
    for b in bundle.problem.bodies:
        for name, params, physical in FIXABLE:
            if getattr(b, name) in (None, physical):
                continue
            problem = dataclasses.replace(bundle.problem, bodies=[dataclasses.replace(c, **{name: None}) if c is b else c
                                                                  for c in bundle.problem.bodies])
            freed = _freed_bundle(bundle, x, problem, bundle.placement)
            t = _test(bundle, x, freed, ("body", b.id), params, sigma_of)
            if t is not None:
                tests.append(PriorTest(owner=b, prior=name, **t))
    for sid, name, model in _shape_priors(bundle)[:MAX_SHAPE_PRIORS]:
        placement = dataclasses.replace(bundle.placement, models=dict(bundle.placement.models),
                                        x_shape=dict(bundle.placement.x_shape))
        old = bundle.models[sid]
        values = old.describe(bundle.form(x, sid))
        placement.models[sid] = model
        placement.x_shape[sid] = model.set_values(values["lengths"],
                                                  {k: math.radians(v) for k, v in values["angles_deg"].items()},
                                                  old.hand)
        freed = _freed_bundle(bundle, x, bundle.problem, placement)
        param = f"ang:{name}" if name in ("ab", "bc", "ca") else f"len:{model.len.cls[name.split('/')[0]]}"
        t = _test(bundle, x, freed, ("form", sid), (param,), sigma_of)
        if t is not None:
            t["freed"]["value"] = freed.models[sid].describe(t.pop("form"))
            tests.append(PriorTest(owner=bundle.problem.project.shape(sid), prior=name, **t))
    for t in tests:
        t.flagged = t.p < alpha / len(tests)
    return tests


#: At most this many priors of shapes are tested (three a box of right angles): each costs a factorisation.
MAX_SHAPE_PRIORS = 6


def _shape_priors(bundle: Bundle) -> list[tuple[str, str, object]]:
    """(shape id, prior, its model with that prior freed) for each known angle and length ratio of the boxes."""
    out = []
    for sid in bundle.layout.shapes:
        model = bundle.models[sid]
        if not isinstance(model, BoxModel):
            continue
        for key in model.known_angles:
            freed = copy.deepcopy(model)
            del freed.known_angles[key]
            freed._layout()
            out.append((sid, key, freed))
        for key in model.shape.ratios:
            freed = copy.deepcopy(model)
            ratios = {k: v for k, v in model.shape.ratios.items() if k != key}
            known = dict(model.shape.lengths)
            root = model.len.cls["a"]
            if root in model.len.fixed and not any(model.len.cls[n] == root for n in known):
                known["a"] = model.len.coef["a"] * model.len.fixed[root]  # the size held for the scale stays held
            freed.len = _Lengths("abc", known, ratios, model.where)
            freed._layout()
            if f"len:{freed.len.cls[key.split('/')[0]]}" in freed.free:
                out.append((sid, key, freed))
    return out


def _freed_bundle(bundle: Bundle, x: np.ndarray, problem, placement) -> Bundle:
    K = {b.id: bundle.K(x, b.id) for b in bundle.layout.bodies}
    distortion = {b.id: bundle.body_distortion(x, b.id) for b in bundle.layout.bodies if b.distortion0 is not None}
    return Bundle(problem, K, placement, distortion)


def _test(bundle: Bundle, x: np.ndarray, freed: Bundle, block: tuple, params, sigma_of) -> dict | None:
    """The freed estimate of `params` (names in `block` of the freed bundle) one Gauss-Newton step from the
    solution, its distance from the prior and that distance's chance (module docstring), or None when the marks
    do not measure them."""
    y = same_solution(bundle, x, freed)
    J = freed.jacobian(y)
    r = freed.residuals(y)
    try:
        cov = MarginalCovariance(J.T @ J, freed.eliminable_blocks(),
                                 dense_limit=None if not freed.lines.n_points else freed.dense_limit)
    except SingularNormalMatrix:
        return None  # the marks do not measure what the prior fixes: nothing to contradict
    if block[0] == "body":
        names = next(bl for bl in freed.layout.bodies if bl.id == block[1]).free
    else:
        names = freed.models[block[1]].free
    cols = freed.layout.offsets[block] + np.arange(len(names))
    theta = np.array([names.index(p) for p in params])
    g = np.asarray(J.T @ r).ravel()[cols]
    C = cov.block(cols)
    step = -C[:, theta] @ g[theta]  # the block's move: at the solution the gradient is the freed parameters' only
    C_tt = C[np.ix_(theta, theta)]
    drop = float(step[theta] @ np.linalg.solve(C_tt, step[theta]))  # the sum of squares the step takes off
    sigma_px = sigma_of(max(float(r @ r) - drop, 0.0), freed.m - freed.layout.n)
    d2 = drop / sigma_px**2
    out = {"d": math.sqrt(max(d2, 0.0)), "p": float(scipy.stats.chi2.sf(d2, len(params)))}
    moved = y.copy()
    moved[cols] += step
    if block[0] == "form":
        # the freed value's std: of the model's described lengths and angles, to first order
        out["form"] = moved[cols]
        out["freed"] = {"std": sigma_px * np.sqrt(max(C_tt[0, 0], 0.0))}
        return out
    layout = next(bl for bl in freed.layout.bodies if bl.id == block[1])
    Kf = freed.K(moved, block[1])
    std = dict(zip(names, layout.S * sigma_px * np.sqrt(np.clip(np.diag(C), 0.0, None))))
    out["freed"] = {"fu": Kf[0, 0], "fv": Kf[1, 1], "s": Kf[0, 1], "u0": Kf[0, 2], "v0": Kf[1, 2],
                    **{f"std_{k}": std.get(n) for k, n in (("fu", "f"), ("fv", "fv"), ("s", "s"), ("u0", "u0"),
                                                          ("v0", "v0"))}}
    return out


def same_solution(old: Bundle, x: np.ndarray, new: Bundle) -> np.ndarray:
    """x in the parameters of `new`, a bundle of the same placement with one body or one shape freer: every block
    of the same size copied by its key, the others (the freed one's) from `new.x0()`, which starts from the solved
    K and the freed shape's solved form."""
    y = new.x0()
    old_size, new_size = _block_sizes(old.layout), _block_sizes(new.layout)
    for key, o in new.layout.offsets.items():
        if key in old.layout.offsets and key[0] != "body" and old_size[key] == new_size[key]:
            a = old.layout.offsets[key]
            y[o : o + new_size[key]] = x[a : a + new_size[key]]
    return y


def _block_sizes(layout) -> dict:
    starts = sorted((o, key) for key, o in layout.offsets.items())
    return {key: (starts[i + 1][0] if i + 1 < len(starts) else layout.n) - o for i, (o, key) in enumerate(starts)}


def prior_words(t: PriorTest, size, name_of) -> str:
    """The warning for a contradicted prior, naming it as the project file does, with what the marks say."""
    f = t.freed
    if not hasattr(t.owner, "skew"):  # a box's known angle or ratio
        who, what = f"shape {t.owner.id!r}", f"its known {'angle' if '/' not in t.prior else 'ratio'} {t.prior}"
        if "/" in t.prior:
            num, den = t.prior.split("/")
            L = f["value"]["lengths"]
            known = t.owner.ratios[t.prior]
            said = f"{t.prior} at {L[num] / L[den]:.4g} (known {known:g})"
        else:
            said = f"{t.prior} at {f['value']['angles_deg'][t.prior]:.4g} deg (known {t.owner.angles_deg[t.prior]:g})"
        return (f"{who}: the marks contradict {what}: freed, they put {said}, {t.d:.2g} std from it: a real shape "
                "need not be what its priors say (a building's corner is rarely exactly square): leave it unknown if "
                "in doubt, or check the marks")
    b = t.owner
    who = f"camera {name_of(b)}"
    fix = f"drop the prior ({t.prior}: null) if it is not known, or check the marks"
    if t.prior == "principal_point":
        given = (f"\"center\" ({size[0] / 2:g}, {size[1] / 2:g})" if b.principal_point == "center"
                 else f"[{b.principal_point[0]:g}, {b.principal_point[1]:g}]")
        said = f"the principal point at ({f['u0']:.4g}, {f['v0']:.4g}) ± ({f['std_u0']:.2g}, {f['std_v0']:.2g}) px"
        what = f"principal_point {given}"
    elif t.prior == "aspect":
        said, what = f"fv/fu at {f['fv'] / f['fu']:.4g} ± {f['std_fv'] / f['fu']:.2g}", f"aspect {b.aspect:g}"
    elif t.prior == "skew":
        said, what = f"the skew at {f['s']:.3g} ± {f['std_s']:.2g} px", f"skew {b.skew:g}"
    else:
        said, what = f"the focal length at {f['fu']:.5g} ± {f['std_fu']:.3g} px", f"focal_px {b.focal_px:g}"
    focal = "" if t.prior == "focal_px" else f", and the focal length at {f['fu']:.5g} px"
    return f"{who}: the marks contradict {what}: freed, they put {said}, {t.d:.2g} std from it{focal}: {fix}"
