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
- `mark_outliers`: each mark against the others' noise (its normalised
  residual), so that one mark far off among many good ones is named even
  when the fit as a whole looks fine.

Both return plain strings; the solver decides which become warnings and
which a `NoSolutionError`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.special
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
#: The chance that a project whose marks are all good gets one named as not fitting the others, over all its
#: marks: each mark is tested at this level divided by the number of marks tested (Bonferroni), so the chance
#: of any false alarm in the project is at most this (measured on clean trials: tests/test_outliers.py).
OUTLIER_FALSE_ALARM = 0.01
#: A mark is named only when it misses where the other marks put it by this much at least (pixels of a clicked
#: mark): marks that fit to round-off (exact synthetic ones) make any difference significant, not meaningful.
OUTLIER_MIN_PX = 0.5
#: ... and by this many times the others' noise at least. Gaussian noise alone would put the bar at the level
#: above (about 4 sigma for tens of marks), but real marks have heavier tails: over York Urban's 54 labelled
#: photos, the largest normalised residual of each photo's clean segments has a median of 3.8 and reaches 8.0
#: (bench/doubt.py), where a line end moved 15 px scores 13 to 41. At 10, no clean York photo is named.
OUTLIER_MIN_SIGMAS = 10.0
#: At most this many marks are named as outliers, and only while they are at most this share of the marks
#: tested; beyond, the marks disagree as a whole (a wrong prior, a wrong known length): `fit_quality` says so.
OUTLIERS_NAMED, OUTLIERS_SHARE = 3, 0.1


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
        warned = len(verdict.warnings)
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
        loose = _loose_principal_point(body, photo.size, u0, v0, std)
        if loose and not any("principal point" in w for w in verdict.warnings[warned:]):
            verdict.warnings.append(f"{who}: {loose}; {pp_fix}")
    return verdict


#: A free principal point whose std exceeds this share of the photo's width (u0) or height (v0) is barely fixed.
PRINCIPAL_POINT_LOOSE = 0.25


def _loose_principal_point(body, size, u0, v0, std) -> str | None:
    """Why a free principal point is doubtful, in words: outside the photo (a crop moves it, but rarely out of the
    photo), or so loosely fixed that its std is a quarter of the photo; None when neither (or when it is a prior)."""
    if body.principal_point is not None:
        return None
    w, h = size
    su, sv = std.get("u0"), std.get("v0")
    shown = f"({u0:.4g}, {v0:.4g})" + (f" ± ({su:.3g}, {sv:.3g})" if su is not None and sv is not None else "") + " px"
    if _outside(u0, 0.0, w) or _outside(v0, 0.0, h):
        return f"the principal point {shown} is outside the photo ({w} x {h} px)"
    if (su or 0.0) > PRINCIPAL_POINT_LOOSE * w or (sv or 0.0) > PRINCIPAL_POINT_LOOSE * h:
        return f"the principal point {shown} is barely fixed by these marks (its std is a quarter of the photo or more)"
    return None


@dataclass
class MarkTest:
    """One mark tested against the others (`mark_outliers`)."""

    index: int  # into the marks tested
    miss: float  # how far it is from where the other marks put it (its deletion residual's length, whitened)
    sigmas: float  # its normalised residual: sqrt(q) over the others' noise (q: see `mark_outliers`)
    others_px: float  # the others' noise estimate (px of a clicked mark), or the given noise
    p: float  # the chance of a normalised residual this large for a good mark
    flagged: bool = False
    deleted: np.ndarray | None = None  # the deletion residual itself (whitened, the mark's rows)


@dataclass
class MarkTests:
    """The marks tested against the others, one entry of each array a mark (`mark_outliers`)."""

    index: np.ndarray  # into the marks given
    miss: np.ndarray
    sigmas: np.ndarray
    others_px: np.ndarray
    p: np.ndarray
    flagged: np.ndarray  # bool
    deleted: list  # per mark, its deletion residual (whitened)

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, k: int) -> MarkTest:
        return MarkTest(int(self.index[k]), float(self.miss[k]), float(self.sigmas[k]), float(self.others_px[k]),
                        float(self.p[k]), bool(self.flagged[k]), self.deleted[k])


def mark_outliers(residuals: list[np.ndarray], hats: list[np.ndarray], rss: float, dof: int,
                  sigma_given: float | None = None, alpha: float = OUTLIER_FALSE_ALARM) -> MarkTests:
    """Each mark's residual against the noise of the other marks; the tests, flagged where a good mark would be
    that far off with a chance below alpha over all the marks.

    Args:
        residuals: per mark, its whitened residual rows r (k of them: a corner's u, v; a line's points).
        hats: per mark, its k x k block H of the hat matrix J (J^T J)^-1 J^T (its leverage).
        rss, dof: the whitened residuals' sum of squares and residual degrees of freedom of the fit.
        sigma_given: the marking noise when the caller knows it (px); else it is estimated from the others.

    Left out of the fit, the mark would miss by ``e = (I - H)^-1 r``, and the others' residual sum of squares
    would be ``RSS - q`` with ``q = r^T (I - H)^-1 r`` over ``dof - k'`` degrees of freedom (k' the rank of
    I - H: the coordinates of the mark the others predict). For good marks with Gaussian noise (to first
    order) ``(q / k') / ((RSS - q) / (dof - k'))`` follows Fisher's F(k', dof - k') (with a given noise,
    ``q / sigma^2`` a chi-square of k'), so a mark is flagged where that tail probability is below
    ``alpha / n``, n the marks tested: the chance that any good mark of the project is flagged is at most
    alpha; and, for the heavier tails of real marks, where its normalised residual ``sqrt(q)`` in the others'
    sigmas is OUTLIER_MIN_SIGMAS at least (for a mark moved by e, q is about ``e^T (I - H) e``: a mark the others
    pin down little, of high leverage, shows less of its move). A mark whose rows the others do not predict at
    all (a point marked once on a face: I - H = 0) cannot be tested, nor any where no other degree of freedom is
    left to estimate the noise.
    """
    sizes = np.array([len(r) for r in residuals], int)
    index, rows, deleted = [], [], []
    for k_rows in np.unique(sizes):  # the marks of one size at once (a corner's two rows, a line's points)
        which = np.flatnonzero(sizes == k_rows)
        r = np.array([residuals[i] for i in which], float).reshape(len(which), k_rows)
        lam, V = np.linalg.eigh(np.eye(k_rows)[None] - np.array([hats[i] for i in which]).reshape(-1, k_rows, k_rows))
        keep = lam > 1e-8
        z = np.einsum("mji,mj->mi", V, r)  # r in the eigenvectors of I - H
        inv = np.where(keep, 1.0 / np.where(keep, lam, 1.0), 0.0)
        q = np.sum(z**2 * inv, axis=1)
        e = np.einsum("mij,mj->mi", V, z * inv)  # the deletion residual, (I - H)^+ r
        k = keep.sum(axis=1)
        if sigma_given is not None:
            s2 = np.full(len(which), float(sigma_given) ** 2)
            p = scipy.special.chdtrc(np.maximum(k, 1), q / s2)
            testable = k > 0
        else:
            # Where the first-order deletion takes off more than the whole sum (a gross outlier pulling a fit far
            # off), the others' residuals as they stand bound their noise from above.
            rest = np.where(rss - q > 0, rss - q, rss - np.sum(r**2, axis=1))
            s2 = np.maximum(rest, 0.0) / np.maximum(dof - k, 1)
            safe = np.where(s2 > 0, s2, 1.0)
            p = np.where(s2 > 0, scipy.special.fdtrc(np.maximum(k, 1), np.maximum(dof - k, 1),
                                                     q / np.maximum(k, 1) / safe), 0.0)
            testable = (k > 0) & (dof - k >= 1)
        sigmas = np.where(s2 > 0, np.sqrt(q / np.where(s2 > 0, s2, 1.0)), np.inf)  # leverage-corrected, in sigmas
        index.append(which[testable])
        rows.append(np.column_stack([np.linalg.norm(e, axis=1), sigmas, np.sqrt(s2), p])[testable])
        deleted += list(e[testable])
    index = np.concatenate(index) if index else np.zeros(0, int)
    table = np.vstack(rows) if rows else np.zeros((0, 4))
    order = np.argsort(index, kind="stable")
    index, table, deleted = index[order], table[order], [deleted[i] for i in order]
    flagged = (table[:, 3] < alpha / max(len(index), 1)) & (table[:, 0] >= OUTLIER_MIN_PX) & (table[:, 1] >= OUTLIER_MIN_SIGMAS)
    return MarkTests(index=index.astype(int), miss=table[:, 0], sigmas=table[:, 1], others_px=table[:, 2], p=table[:, 3],
                     flagged=flagged, deleted=deleted)


def _marks(result, project=None):
    """(residual vector, photo, shape, what the mark is, whitened residual) of every mark of the result (lines'
    points too). What the mark is: (its kind, its label or None), words only for the one a warning names
    (`_mark_words`: a photo of detected lines has thousands of points). The whitened residual is in units of a
    clicked mark (core.solving.mark_weights), as the solver fitted it: the residual itself for a mark without a
    covariance, or when no project is given."""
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
                what = ("the mark", None) if sr.kind == "point" else ("corner", lab)
                yield r, pid, sid, what, (mark_weights.whitened(sr.kind, covs[lab], r, sigma0) if lab in covs else r)
    for sid, lr in getattr(result, "lines", {}).items():
        for pid, res in lr.residuals_px.items():
            covs = cov_of(sid, pid)
            for lab, r in res.items():
                r = np.asarray(r, float)
                yield r, pid, sid, ("point", lab), (mark_weights.whitened("lines", covs[lab], r, sigma0) if lab in covs else r)


def _mark_words(what: tuple) -> str:
    """"corner 010", "point 3.1", "the mark": what a mark is (`_marks`), as a warning names it."""
    kind, label = what
    return kind if label is None else f"{kind} {label}"


def outlier_warning(named: list[tuple[str, MarkTest]], n_tested: int) -> str | None:
    """The warning naming the marks `mark_outliers` flagged ((what the mark is, its test), worst first), or None
    when there are none, or too many to be single wrong marks (then the marks disagree as a whole)."""
    if not named or len(named) > max(OUTLIERS_NAMED, OUTLIERS_SHARE * n_tested):
        return None
    words = [f"{what} is {t.miss:.3g} px from where the other marks put it, {t.sigmas:.3g} times their noise "
             f"({t.others_px:.2g} px)" for what, t in named]
    if len(named) == 1:
        return (f"one mark does not fit the others: {words[0]}: check it, or drop it (a good mark is that far off "
                f"by chance once in {_odds(named[0][1].p * n_tested)} projects of {n_tested} marks)")
    return (f"{len(named)} marks do not fit the others: {'; '.join(words)}: check them, or drop them (each that far "
            "off by chance less than once in a hundred projects)")


def _odds(p: float) -> str:
    return "more than a billion" if p < 1e-9 else f"{1 / max(p, 1e-300):.2g}"


def fit_quality(result, marking_sigma_px: float, project=None, outliers: str | None = None) -> list[str]:
    """Warnings when the residuals are far above the marking noise (`marking_sigma_px`, pixels).

    The residual noise estimate sigma^ = sqrt(RSS / dof) is compared with the marking noise twice: it must
    be well above it (a misplaced mark, not sloppy clicks), and RSS / sigma0^2 must be improbable for a
    chi-square with dof degrees of freedom (so a few dof of chance do not raise an alarm). With `project`,
    snapped marks are judged by their covariance (``mark_cov_px2``) as the solver weighed them: RSS and the
    worst mark are of the whitened residuals (core.solving.mark_weights), the distance named is in pixels. `outliers`:
    the warning of `outlier_warning`, when some marks do not fit the others: it comes first, and stands for
    the one-mark check.
    """
    marks = list(_marks(result, project))
    if not marks or result.dof <= 0:
        return []  # an exact fit says nothing about the marks
    found = [outliers] if outliers else []
    w2 = np.einsum("ij,ij->i", *(np.array([m[4] for m in marks], float),) * 2)  # each whitened residual squared
    rss = float(w2.sum())
    sigma_hat = math.sqrt(rss / result.dof)
    r, pid, sid, what, w = marks[int(np.argmax(w2))]
    lab = _mark_words(what)
    d = float(np.hypot(*r))
    snapped = not np.array_equal(w, r)
    where = f"{lab} of {sid!r} in photo {pid!r} is {d:.3g} px from where the solution puts it"
    if snapped:
        sigma0 = mark_weights.scale_px(project)  # a snapped mark's precision along its residual, px
        where += f" (snapped, known to {d / float(np.hypot(*w)) * sigma0:.2g} px)"
    improbable = scipy.stats.chi2.sf(rss / marking_sigma_px**2, result.dof) < FIT_P_VALUE
    if improbable and sigma_hat > max(SIGMA_WARN_PX, SIGMA_WARN_FACTOR * marking_sigma_px):
        return found + [
            f"the marks do not fit one consistent scene: they scatter by {sigma_hat:.3g} px against about "
            f"{marking_sigma_px:g} px for careful clicks; the worst, {where}: check that mark and its label, "
            "and any known lengths, ratios or angles"
        ]
    if not found and float(np.hypot(*w)) > max(WORST_WARN_PX, WORST_WARN_SIGMAS * marking_sigma_px):
        return [f"one mark does not fit: {where}: check that mark and its label"]
    return found
