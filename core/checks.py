"""Is the answer believable? Checks of a finished solve that turn a doubtful result into words.

A least-squares fit always returns numbers; these checks decide what to say
about them before a user sees them:

- `camera_plausibility`: a focal length, principal point, aspect or skew
  outside what real cameras have. Judged with the solution's own
  uncertainty: outside the plausible range by more than three standard
  deviations (or with no uncertainty at all) is a refusal, since no real
  camera fits; within reach of it is a warning, since the marks simply fix
  that value loosely (a telephoto photo leaves the principal point loose).
  A negative focal length is always a refusal.
- `fit_quality`: residuals far above the marking noise mean a misplaced or
  mislabelled mark, or priors that contradict the photos; the warning names
  the worst mark.

Both return plain strings; the solver decides which become warnings and
which a `NoSolutionError`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.stats

from . import mark_weights

#: Real lenses: a focal length between 0.05 and 50 image sizes (a fisheye to a long telephoto).
FOCAL_RANGE = (0.05, 50.0)
#: fv / fu of real sensors (anamorphic 2x at most; 0.2-5 leaves room).
ASPECT_RANGE = (0.2, 5.0)
#: The principal point of a real photo, in image widths (u0) and heights (v0): a crop moves it off centre,
#: but not by more than the photo's own size.
PRINCIPAL_POINT_RANGE = (-1.0, 2.0)
#: |skew| / fu above this is no camera made (film scanned at an angle is a few per cent).
SKEW_MAX = 0.5
#: A known skew above this fraction of the image size is almost certainly a mistake in the project.
SKEW_PRIOR_MAX = 0.05
#: Outside the plausible range by more than this many standard deviations is a refusal.
Z_REFUSE = 3.0
#: A fit is suspect when its residual noise estimate exceeds both of these (pixels; times the marking noise)
#: and the residuals are this improbable for the marking noise (chi-square tail probability).
SIGMA_WARN_PX, SIGMA_WARN_FACTOR, FIT_P_VALUE = 2.0, 2.5, 1e-3
#: One mark this far from its solved position is suspect (pixels, and units of the marking noise).
WORST_WARN_PX, WORST_WARN_SIGMAS = 10.0, 8.0


@dataclass
class Verdict:
    """What to tell the user about a solution: warnings to add, or the reason to refuse it."""

    warnings: list[str]
    refusal: str | None = None


def _outside(value: float, lo: float, hi: float) -> float:
    """How far `value` lies outside [lo, hi] (0 inside)."""
    return max(lo - value, value - hi, 0.0)


def prior_hints(body, size) -> list[str]:
    """The priors of a body that a user may have got wrong, worded for a message."""
    hints = []
    if body.skew not in (None, 0.0):
        hints.append(f"skew {body.skew:g} px (real cameras have 0)")
    if body.focal_px is not None:
        hints.append(f"focal_px {body.focal_px:g}")
    if body.aspect not in (None, 1.0):
        hints.append(f"aspect {body.aspect:g}")
    if isinstance(body.principal_point, tuple):
        u0, v0 = body.principal_point
        if _outside(u0, 0, size[0]) or _outside(v0, 0, size[1]):
            hints.append(f"principal_point [{u0:g}, {v0:g}] (outside the photo)")
    return hints


def _advice(body, size) -> str:
    hints = prior_hints(body, size)
    if hints:
        return "check the priors (" + ", ".join(hints) + ") and the marks"
    return "check the marks and their corner labels, or add priors (principal_point \"center\", aspect 1.0)"


def camera_plausibility(result, problem, name_of) -> Verdict:
    """Checks every solved camera body of `result` against what real cameras have.

    Args:
        result: a `Result` with K and (when computed) std per photo.
        problem: the `Problem` solved (bodies with their priors, photo sizes).
        name_of: body -> the name to print (e.g. "'cam'" or "of photo 'front'").
    """
    verdict = Verdict(warnings=[])
    seen = set()
    for photo in problem.photos:
        if photo.id not in result.photos or photo.camera in seen:
            continue
        seen.add(photo.camera)
        body = problem.project.camera(photo.camera)
        pr = result.photos[photo.id]
        K, std = pr.K, pr.std or {}
        w, h = photo.size
        S = float(max(w, h))
        who = f"camera {name_of(body)}"
        fu, fv, s, u0, v0 = K[0, 0], K[1, 1], K[0, 1], K[0, 2], K[1, 2]
        if not (fu > 0 and fv > 0):
            verdict.refusal = (
                f"{who}: no camera fits these marks: the best fit has a focal length of {min(fu, fv):.4g} px, "
                f"which mirrors the photo: {_advice(body, photo.size)}"
            )
            return verdict
        if body.skew is not None and abs(body.skew) > SKEW_PRIOR_MAX * S:
            verdict.warnings.append(
                f"{who}: the known skew {body.skew:g} px is far from what cameras have (0 for every digital "
                "camera; a few pixels for a print scanned at an angle): the other values bend to fit it; "
                "set skew to 0 unless you measured it"
            )
        lo, hi = FOCAL_RANGE[0] * S, FOCAL_RANGE[1] * S
        pp_fix = 'set principal_point to "center" (most photos are not cropped) for a firmer focal length'
        # (what, value, its std or None, plausible range, the value as shown, the fix when it is merely loose)
        checks = [
            ("the focal length", fu, std.get("fu"), lo, hi, f"fu = {fu:.4g} px ({fu / S:.3g} image sizes)",
             "give focal_px, or mark larger shapes or more photos"),
            ("the principal point's u0", u0, std.get("u0"), *(w * np.array(PRINCIPAL_POINT_RANGE)),
             f"u0 = {u0:.4g} px (the photo is {w} px wide)", pp_fix),
            ("the principal point's v0", v0, std.get("v0"), *(h * np.array(PRINCIPAL_POINT_RANGE)),
             f"v0 = {v0:.4g} px (the photo is {h} px high)", pp_fix),
        ]
        if body.aspect is None:
            checks.append(("the aspect fv/fu", fv / fu, None, *ASPECT_RANGE, f"fv/fu = {fv / fu:.3g}", None))
        skew_ratio = abs(s) / fu
        checks.append(("the skew", skew_ratio, None, 0.0, SKEW_MAX,
                       f"skew = {s:.4g} px ({skew_ratio:.2g} of the focal length)", None))
        for what, value, sd, a, b, shown, fix in checks:
            gap = _outside(value, a, b)
            if gap == 0.0:
                continue
            if sd is not None and math.isfinite(sd) and sd > 0 and gap <= Z_REFUSE * sd:
                verdict.warnings.append(
                    f"{who}: {what} is outside what real cameras have ({shown}), but within its uncertainty "
                    f"(± {sd:.3g}): these marks fix it loosely; {fix}"
                )
                continue
            verdict.refusal = (
                f"{who}: no camera fits these marks: the best fit has {shown}, which no real camera has: "
                f"{_advice(body, photo.size)}"
            )
            return verdict
    return verdict


def _marks(result, project=None):
    """(residual vector, photo, shape, what the mark is, whitened residual) of every mark of the result (lines'
    points too). The whitened residual is in units of a clicked mark (core.mark_weights), as the solver fitted
    it: the residual itself for a mark without a covariance, or when no project is given."""
    sigma0 = mark_weights.scale_px(project) if project is not None else 1.0

    def cov_of(sid, pid):
        if project is None:
            return {}
        try:
            return mark_weights.covariances(project.shape(sid), pid)
        except KeyError:
            return {}

    for sid, sr in result.shapes.items():
        for pid, res in sr.residuals_px.items():
            covs = cov_of(sid, pid)
            for lab, r in res.items():  # a point's one mark is the point itself
                r = np.asarray(r, float)
                what = "the mark" if sr.kind == "point" else f"corner {lab}"
                yield r, pid, sid, what, (mark_weights.whitened(sr.kind, covs[lab], r, sigma0) if lab in covs else r)
    for sid, lr in getattr(result, "lines", {}).items():
        for pid, res in lr.residuals_px.items():
            covs = cov_of(sid, pid)
            for lab, r in res.items():
                r = np.asarray(r, float)
                yield r, pid, sid, f"point {lab}", (mark_weights.whitened("lines", covs[lab], r, sigma0) if lab in covs else r)


def fit_quality(result, marking_sigma_px: float, project=None) -> list[str]:
    """Warnings when the residuals are far above the marking noise (`marking_sigma_px`, pixels).

    The residual noise estimate sigma^ = sqrt(RSS / dof) is compared with the marking noise twice: it must
    be well above it (a misplaced mark, not sloppy clicks), and RSS / sigma0^2 must be improbable for a
    chi-square with dof degrees of freedom (so a few dof of chance do not raise an alarm). With `project`,
    snapped marks are judged by their covariance (``mark_cov_px2``) as the solver weighed them: RSS and the
    worst mark are of the whitened residuals (core.mark_weights), the distance named is in pixels.
    """
    marks = list(_marks(result, project))
    if not marks or result.dof <= 0:
        return []  # an exact fit says nothing about the marks
    w2 = np.einsum("ij,ij->i", *(np.array([m[4] for m in marks], float),) * 2)  # each whitened residual squared
    rss = float(w2.sum())
    sigma_hat = math.sqrt(rss / result.dof)
    r, pid, sid, lab, w = marks[int(np.argmax(w2))]
    d = float(np.hypot(*r))
    snapped = not np.array_equal(w, r)
    where = f"{lab} of {sid!r} in photo {pid!r} is {d:.3g} px from where the solution puts it"
    if snapped:
        sigma0 = mark_weights.scale_px(project)  # a snapped mark's precision along its residual, px
        where += f" (snapped, known to {d / float(np.hypot(*w)) * sigma0:.2g} px)"
    improbable = scipy.stats.chi2.sf(rss / marking_sigma_px**2, result.dof) < FIT_P_VALUE
    if improbable and sigma_hat > max(SIGMA_WARN_PX, SIGMA_WARN_FACTOR * marking_sigma_px):
        return [
            f"the marks do not fit one consistent scene: they scatter by {sigma_hat:.3g} px against about "
            f"{marking_sigma_px:g} px for careful clicks; the worst, {where}: check that mark and its label, "
            "and any known lengths, ratios or angles"
        ]
    if float(np.hypot(*w)) > max(WORST_WARN_PX, WORST_WARN_SIGMAS * marking_sigma_px):
        return [f"one mark does not fit: {where}: check that mark and its label"]
    return []
