"""Solve a project: linear start, maximum-likelihood refinement, uncertainty.

Stages (OpenCV-calib3d style): the paper's linear calibration of every body
(`linear`), poses and shapes from the marks (`poses`), a bundle adjustment
of everything (`bundle`), then the covariance at the solution for a standard
deviation of every intrinsic, length and angle. When the linear start is
unusable (omega not positive definite, too few linear equations, an
implausible camera) a sweep over the focal length with the principal point
at its prior or the centre finds a start for the bundle adjustment, which
finishes the job where a solution exists.

A project the marks do not determine raises `UnderdeterminedError` naming
the parameter that is free and the prior or marks that would fix it.
"""

from __future__ import annotations

import copy
import functools
import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse
import scipy.sparse.linalg

from . import checks, contradiction, frame, frame_points, profile
from .bundle import Bundle
from ..base.conventions import photo_of_implicit_body
from .covariance import MarginalCovariance, SingularNormalMatrix
from ..camera.distortion import check_distortion_covers, max_distorted_radius, pixels_to_normalised
from .distortion_start import (DISTORTION_ADVICE, check_distortion_measured, has_distortion, plumb_line_start,
                               rescale, undistorted_project)
from ..base.errors import DistortionRangeError, NoSolutionError, TrapezeError, UnderdeterminedError, carry_warnings
from ..base.geometry import matrix_to_rotvec, nearest_rotation, normalizer
from .linear import calibrate, enforce_priors, plausible, principal_point_px, shape_rows
from .lines import omega_rows, refusal_for_body
from .poses import place
from .robust import mode_for as robust_mode_for, solve_robust
from ..model.shapes import has_known_length
from .problem import Problem, build_problem
from ..model.project_model import DEFAULT_MARKING_SIGMA_PX, RadialDistortion
from ..model.result_model import PhotoResult, Result, ShapeResult


PRIOR_ADVICE = (
    "check the marks, or add priors that the camera or shapes satisfy (aspect 1.0, principal_point \"center\", "
    "known angles or ratios)"
)


@dataclass
class Solution:
    """Everything a solve produced, for callers that want more than the Result."""

    problem: Problem
    bundle: Bundle
    x: np.ndarray
    result: Result


def solve(project, *, refine: bool = True, uncertainty: bool = True, warm_start: Result | None = None,
          sigma_px: float | None = None, robust="auto") -> Result:
    """Cameras and shapes of a project. See the module docstring.

    Args:
        project: a validated `Project` (from `load_project` / `parse_project`).
        refine: run the bundle adjustment (False: the linear solution alone).
        uncertainty: compute standard deviations from the covariance.
        warm_start: a previous `Result` of the same project (e.g. while a mark
            is dragged): its cameras and shapes start the refinement.
        sigma_px: the marking noise (pixels, per coordinate) if known; by
            default it is estimated from the residuals pooled with the
            project's a-priori `marking_sigma_px` (see `marking_sigma`).
        robust: a `robust.Robust` (lines sets of its sources: outlying lines dropped, never refused), None
            (every mark as marked), or "auto": `Robust()` when a lines set's `source` is "detected".
    """
    mode = robust_mode_for(project, robust)
    if mode is not None:
        return solve_robust(project, mode, lambda trial: solve_full(
            trial, refine=refine, uncertainty=uncertainty, warm_start=warm_start, sigma_px=sigma_px,
            diagnose=False).result)
    return solve_full(project, refine=refine, uncertainty=uncertainty, warm_start=warm_start, sigma_px=sigma_px).result


def solve_full(project, *, refine=True, uncertainty=True, warm_start=None, sigma_px=None, diagnose=True) -> Solution:
    """`solve`, keeping the problem, bundle and parameters. `diagnose`: look for the line that spoils a refused
    lines solve by solving without each (False inside that search). A refusal carries the warnings gathered
    before it (``error.warnings``: the project's, the problem's, the placement's, the result's)."""
    progress = _Progress(list(project.warnings))
    with carry_warnings(lambda: progress.result.warnings if progress.result else progress.warnings):
        return _solve_full(project, progress, refine, uncertainty, warm_start, sigma_px, diagnose)


@dataclass
class _Progress:
    """What a solve has gathered so far, for its refusal to carry."""

    warnings: list[str]
    result: Result | None = None


def _solve_full(project, progress: _Progress, refine, uncertainty, warm_start, sigma_px, diagnose) -> Solution:
    problem = build_problem(project)
    if not problem.observations and not problem.line_observations:
        raise UnderdeterminedError(
            "nothing is marked: mark a box (six corners or more), a trapezium or lines in at least one photo"
        )
    warnings = progress.warnings = list(problem.warnings)
    method = "linear+bundle" if refine else "linear"
    check_distortion_measured(problem, _body_name)
    cal = calibrate(problem)
    K = dict(cal.K)
    # With lens distortion the linear start and the placement take undistorted marks (`distortion_start`).
    start_problem, distortion0 = problem, {}
    if any(has_distortion(b) for b in problem.bodies):
        start_problem, K, distortion0 = _distortion_start(problem, K)
    failed = [b for b in problem.bodies if b.id not in K]
    _refuse_lines_only(problem, failed, cal)
    no_camera = functools.partial(_no_camera, problem, cal, failed)
    if failed and warm_start is None:
        start = _sweep_start(problem, K, failed, cal, refine, no_camera)
        method = "sweep+bundle"
    if warm_start is not None:
        _warm_intrinsics(problem, warm_start, K, distortion0)
    if method == "sweep+bundle":
        placement, bundle, x = start  # already refined
        refined = True
    else:
        placement = place(start_problem, K)
        bundle = Bundle(problem, K, placement, distortion0)
        x = bundle.x0()
        refined = False
    warnings += placement.warnings
    for pid in placement.unplaced_photos:
        warnings.append(f"photo {pid!r} could not be placed: it was not solved")
    if warm_start is not None:
        x = _warm_x(bundle, x, warm_start)
    n, m = bundle.layout.n, bundle.m
    if refine and m < n:
        _raise_underdetermined(bundle, x, f"the marks give {m} coordinates for {n} unknowns")
    iterations = 0
    if refine:
        if not refined:
            x, iterations = _refine(bundle, x)
        freed = _free_held_sizes(bundle, x)
        if freed is not None:
            bundle, x = freed
            x, n_eval = _refine(bundle, x)
            iterations += n_eval
    outliers, contradicted, cov = None, [], None
    for attempt in range(2):
        result = progress.result = _summary(bundle, x, method, list(warnings), iterations, sigma_px)
        better = None
        if refine:
            try:
                J = _jacobian(bundle, x)
                cov = _covariance(bundle, J)
            except SingularNormalMatrix as e:
                _refuse_singular(bundle, x, e, result, problem, project, method, sigma_px, diagnose, no_camera)
            if uncertainty:
                _uncertainty(bundle, x, cov, result)
                better = _profile_focal(bundle, x, result)
                if better is None:
                    outliers = _outliers(bundle, x, J, cov, result)
                    contradicted = _contradicted_priors(bundle, x, J, cov, result)
        if better is None or attempt:
            break
        # The profile met a better fit than the refinement's minimum: refine from there and judge it anew.
        x, n_eval = _refine(bundle, better)
        iterations += n_eval
    # A lines-only group's origin and scale (a photo's frame): a similarity, after everything the residuals decide.
    frame.apply_frames(bundle, x, result, cov if refine and uncertainty else None)
    frame_points.place_framed_points(bundle, x, result, cov if refine and uncertainty else None)
    _check_distortions(problem, result)
    _judge(problem, result, outliers, contradicted)
    return Solution(problem=problem, bundle=bundle, x=x, result=result)


def _no_camera(problem: Problem, cal, failed, why: str, fix: str = PRIOR_ADVICE,
               error=UnderdeterminedError) -> TrapezeError:
    """The refusal for the first body the linear method left without a camera (`failed`), `why` no start
    stood in for it and `fix` what to do."""
    b = failed[0]
    hints = checks.prior_hints(b, next(p.size for p in problem.photos if p.camera == b.id))
    if hints:  # a prior no camera has is the likelier cause than a missing one
        fix = f"check the priors ({', '.join(hints)}); or {fix}"
    return error(f"camera {_body_name(b)}: {cal.failures[b.id]}, and {why}: {fix}")


def _sweep_start(problem: Problem, K: dict, failed, cal, refine: bool, no_camera):
    """(placement, bundle, x), refined, from the focal sweep for the bodies the linear method failed;
    refused where there is none."""
    if not refine:
        raise no_camera("the linear method has no other start", "solve with refinement (without --no-refine), or " + PRIOR_ADVICE)
    start = _fallback_start(problem, K, failed, cal.failures)
    if start == "minimal":
        b = failed[0]
        raise NoSolutionError(
            f"camera {_body_name(b)}: no camera fits these marks: they give as many coordinates as there are "
            f"unknowns, so only an exact fit would do, and none exists ({cal.failures[b.id]}): check the marks "
            "(a swapped corner label, a misplaced corner) and the priors; marking more corners, shapes or "
            "photos lets a best fit stand in for the exact one"
        )
    if start is None:
        raise no_camera("no camera puts every shape in front of the photos", "check the marks and their labels, and the priors", NoSolutionError)
    return start


def _warm_intrinsics(problem: Problem, warm_start: Result, K: dict, distortion0: dict) -> None:
    """Each body's K (and lens, where not given) from a previous result of the same project, in place."""
    for b in problem.bodies:
        ps = [p for p in problem.photos if p.camera == b.id and p.id in warm_start.photos]
        if ps:
            K[b.id] = enforce_priors(warm_start.photos[ps[0].id].K, b, ps[0].size)
            warm_k = warm_start.photos[ps[0].id].distortion
            if b.distortion is None and warm_k is not None:
                distortion0[b.id] = (warm_k.k1, warm_k.k2)


def _refuse_singular(bundle: Bundle, x: np.ndarray, e: SingularNormalMatrix, result: Result, problem: Problem,
                     project, method: str, sigma_px, diagnose: bool, no_camera) -> None:
    """Refuse a fit whose normal matrix is singular, naming the likeliest cause: a contradiction, an affine
    view, a misplaced line point, or the parameter the marks leave free."""
    misfit = checks.fit_quality(result, _marking_sigma(result), problem.project)
    if misfit:  # a fit torn apart by contradictory input degenerates: name the contradiction
        raise NoSolutionError(f"no consistent solution: {_prior_hint_text(problem)}{misfit[0]}") from None
    _refuse_if_affine(bundle, x)
    null = _null_space(bundle, x) if bundle.layout.n <= 3000 else e.null_vector[:, None]
    if method == "sweep+bundle":
        # The linear method had no solution and the best fit is degenerate:
        # the marks and priors admit no good camera.
        worst = _worst_line_point(result)
        if worst is not None and diagnose:
            worst = _suspect_line(project, sigma_px) or worst
        if worst is not None:  # with lines, a misplaced point is the likelier cause than a prior
            raise no_camera(
                "no real camera puts the lines' vanishing points where they meet (the best fit "
                "degenerates)", f"the worst, {worst}: check that line's points (one end off its edge "
                "moves a vanishing point), mark more lines, or add priors (principal_point \"center\", "
                "aspect 1.0)", NoSolutionError) from None
        _, subject, _ = _describe_param(bundle, _most_free(bundle, null))
        raise no_camera(f"the best fit leaves {subject} free") from None
    _raise_underdetermined(bundle, x, null=null)


#: The focal length is profiled when its linear std exceeds this fraction of it (below, the cost is
#: quadratic enough over +-2 std for the covariance to be the answer).
PROFILE_MIN_RELATIVE_STD = 0.03
#: The profile interval replaces the linear one when it is wider than this factor on either side.
PROFILE_WIDER = 1.5


def _profile_focal(bundle: Bundle, x: np.ndarray, result: Result):
    """Widen the focal length's std where the profile likelihood says the linear one is too narrow.

    Sets std fu (and fv, in proportion) so that f +- 2 std covers the 95 % profile interval, and warns with
    the interval.
    Returns a parameter vector that fits better than x if the profile met one (the refinement stopped in a
    local minimum), else None.
    """
    sigma = result.sigma_px  # the sigma the standard deviations use (see `marking_sigma`)
    for b in bundle.layout.bodies:
        pids = [pid for pid in result.photos if bundle.problem.project.photo(pid).camera == b.id]
        if "f" not in b.free or not pids:
            continue
        p0 = result.photos[pids[0]]
        f, s = p0.K[0, 0], (p0.std or {}).get("fu")
        if not s or s < PROFILE_MIN_RELATIVE_STD * f:
            continue
        S = b.S
        w, h = bundle.problem.project.photo(pids[0]).size
        pp_lo, pp_hi = checks.PRINCIPAL_POINT_RANGE

        def plausible(xv, body_id=b.id, w=w, h=h):
            K = bundle.K(xv, body_id)
            return pp_lo * w <= K[0, 2] <= pp_hi * w and pp_lo * h <= K[1, 2] <= pp_hi * h

        iv = profile.focal_interval(bundle, x, b, sigma, s, (checks.FOCAL_RANGE[0] * S, checks.FOCAL_RANGE[1] * S),
                                    plausible if {"u0", "v0"} & set(b.free) else None)
        if iv is None:
            continue
        if iv.better_x is not None:
            return iv.better_x
        if f > checks.FOCAL_RANGE[1] * S and math.isinf(iv.hi):
            # The cost falls all the way to the affine limit: the best fit is no lens, only a bound below is
            # measured. A long-lens number with a std of 1e10 px would be a warning; it is a refusal.
            body = bundle.problem.project.camera(b.id)
            above = f", only that it is above {iv.lo:.4g} px" if iv.lo > 0 else ""
            raise UnderdeterminedError(
                f"camera {_body_name(body)}: the focal length is not fixed by these marks: the best fit is a "
                f"camera infinitely far away ({f:.4g} px, {f / S:.3g} image sizes, and longer fits better still), "
                f"so they show no measurable perspective{above}: give focal_px, or mark larger shapes, more "
                "shapes or more photos"
            )
        reach = profile.Z * s
        if f - iv.lo <= PROFILE_WIDER * reach and iv.hi - f <= PROFILE_WIDER * reach:
            continue
        # f +- Z std covers the whole profile range, so "within 2 std" keeps its meaning for the user.
        hi = min(iv.hi, checks.FOCAL_RANGE[1] * S)
        wide = max(s, max(f - iv.lo, hi - f) / profile.Z)
        for pid in pids:
            std = result.photos[pid].std
            factor = wide / std["fu"]
            std["fu"] = wide
            if std.get("fv"):
                std["fv"] *= factor
        if iv.lo > 0 and math.isfinite(iv.hi):
            span = f"anything from {iv.lo:.4g} to {iv.hi:.4g} px"
        elif iv.lo > 0:
            span = f"anything above {iv.lo:.4g} px"
        elif math.isfinite(iv.hi):
            span = f"anything below {iv.hi:.4g} px"
        else:
            span = "the focal length of any real lens"
        body = bundle.problem.project.camera(b.id)
        result.warnings.append(
            f"camera {_body_name(body)}: the focal length is poorly determined: {f:.4g} px, but {span} fits the "
            f"marks about as well (95 %; the marks show little perspective), so its std is given as {wide:.3g} "
            "px: mark larger shapes, more shapes or more photos, or give focal_px"
        )
    return None


def _refuse_if_affine(bundle: Bundle, x: np.ndarray) -> None:
    """A degenerate best fit with a focal length beyond any lens is a camera at infinity: say that."""
    for b in bundle.layout.bodies:
        if "f" in b.free and bundle.K(x, b.id)[0, 0] > checks.FOCAL_RANGE[1] * b.S:
            body = bundle.problem.project.camera(b.id)
            raise UnderdeterminedError(
                f"camera {_body_name(body)}: the focal length is not fixed by these marks: they show no "
                "measurable perspective (they fit a camera infinitely far away about as well as any): give "
                "focal_px, or mark larger shapes, more shapes or more photos"
            )


def _distortion_start(problem: Problem, K: dict):
    """(the problem the linear start and the placement take, K, the distortion's start per body): the
    pinhole K, the plumb-line k1, k2 on it, then the marks undistorted and K calibrated again from them."""
    distortion = plumb_line_start(problem, K)
    project = undistorted_project(problem.project, K, distortion)
    if project is None:  # a mark beyond the start's fold: start from the distorted marks
        return problem, K, distortion
    undistorted = build_problem(project)
    K_new = dict(K)
    K_new.update(calibrate(undistorted).K)
    return undistorted, K_new, rescale(distortion, problem, K, K_new)


def _check_distortions(problem: Problem, result: Result) -> None:
    """Refuse a solved distortion that folds over among the marks (no lens does: the fit is wrong); warn
    where it folds inside the photo beyond them (the corners of the undistorted copy stay black there)."""
    for b in problem.bodies:
        for p in problem.photos:
            r = result.photos.get(p.id)
            if p.camera != b.id or r is None or r.distortion is None:
                continue
            k1, k2 = r.distortion.k1, r.distortion.k2
            marks = [uv for s in problem.project.shapes if p.id in s.marks for uv in [s.marked_points(p.id)[1]]]
            reach = max_distorted_radius(k1, k2)
            if marks and np.sqrt(np.sum(pixels_to_normalised(np.vstack(marks), r.K) ** 2, axis=1)).max() >= reach:
                raise DistortionRangeError(
                    f"camera {_body_name(b)}: the solved lens distortion k1={k1:.4g}, k2={k2:.4g} folds over "
                    f"among the marks of photo {p.id!r} (straight lines would bend back there): "
                    f"{DISTORTION_ADVICE}, or give the distortion as known")
            try:
                check_distortion_covers(r.K, p.size, k1, k2)
            except DistortionRangeError:
                result.warnings.append(
                    f"camera {_body_name(b)}: the solved lens distortion k1={k1:.4g}, k2={k2:.4g} folds over "
                    f"inside photo {p.id!r} beyond its marks, {reach:.3g} focal lengths from the principal point: "
                    f"its undistorted copy is black past there; {DISTORTION_ADVICE}")
                break


def _judge(problem: Problem, result: Result, outliers: str | None = None, contradicted=()) -> None:
    """Refuse a camera no real lens has; warn where the answer is doubtful (see `checks`). `outliers`: the warning
    naming marks that do not fit the others (`_outliers`); `contradicted`: the priors the marks contradict."""
    verdict = checks.camera_plausibility(result, problem, _body_name)
    if verdict.refusal:
        raise NoSolutionError(verdict.refusal)
    result.warnings += verdict.warnings
    # A misfit comes first: with a wrong mark or prior, every other doubt follows from it.
    result.warnings[:0] = checks.fit_quality(result, _marking_sigma(result), problem.project, outliers) + list(contradicted)


def _contradicted_priors(bundle: Bundle, x: np.ndarray, J, cov, result: Result) -> list[str]:
    """A warning for each camera prior the marks contradict (`contradiction.test_priors`)."""
    if result.dof <= 0 or not result.sigma_px:
        return []
    given = result.sigma_px if result.sigma_source == "given" else None

    def sigma_of(rss, dof):
        return marking_sigma(rss, dof, result.sigma_prior_px, given)[0]

    size = {p.camera: p.size for p in bundle.problem.photos}
    worst = None  # the prior the marks contradict most: freeing it may well explain the others
    for t in contradiction.test_priors(bundle, x, J, cov, sigma_of):
        if t.flagged and (worst is None or t.p < worst.p):
            worst = t
    return [] if worst is None else [contradiction.prior_words(worst, size.get(worst.owner.id), _body_name)]


def _outliers(bundle: Bundle, x: np.ndarray, J, cov: MarginalCovariance | None, result: Result) -> str | None:
    """The warning naming the marks whose residuals are far above the other marks' noise (`checks.mark_outliers`),
    each as the sidebar names it, or None."""
    if cov is None or result.dof <= 0:
        return None
    marks, tests = mark_tests(bundle, x, J, cov, result)
    named = sorted((tests[k] for k in np.flatnonzero(tests.flagged)), key=lambda t: t.p)
    for t in named:  # the miss in pixels: a snapped mark's whitened residual is in units of a clicked one
        t.miss = float(np.linalg.norm(bundle.unwhiten(marks[t.index].rows, t.deleted)))
    return checks.outlier_warning([(_mark_name(marks[t.index]), t) for t in named], len(tests))


def mark_tests(bundle: Bundle, x: np.ndarray, J, cov: MarginalCovariance | None, result: Result):
    """(every mark, the tests of those that can be tested against the others: `checks.mark_outliers`, indices into
    the marks); J and cov: the Jacobian at x and its covariance (None: computed here)."""
    J = _jacobian(bundle, x) if J is None else J
    cov = _covariance(bundle, J) if cov is None else cov
    marks = bundle.mark_rows()
    r = bundle.residuals(x)
    hats = cov.hat_blocks(J, [m.rows for m in marks])
    given = result.sigma_px if result.sigma_source == "given" else None
    return marks, checks.mark_outliers([r[m.rows] for m in marks], hats, float(r @ r), result.dof, given)


def _mark_name(mark) -> str:
    """A mark as the sidebar shows it: corner 010, a point's mark, line 3 (its points are 3.1, 3.2, ...)."""
    what = {"corner": f"corner {mark.label} of", "point": "the mark of", "line": f"line {mark.label} of"}[mark.kind]
    return f"{what} {mark.shape!r} in photo {mark.photo!r}"


def _prior_hint_text(problem: Problem) -> str:
    """"check the priors (...); " naming priors no camera has, or "" (they lead a refusal's advice)."""
    hints = []
    for b in problem.bodies:
        size = next(p.size for p in problem.photos if p.camera == b.id)
        hints += [f"camera {_body_name(b)}: {h}" for h in checks.prior_hints(b, size)]
    return f"check the priors ({'; '.join(hints)}); " if hints else ""


def _marking_sigma(result: Result) -> float:
    """The marking noise to judge the residuals by: the caller's when given, else the a-priori one (never the
    residuals' own estimate, which is what is being judged)."""
    return result.sigma_px if result.sigma_source == "given" else result.sigma_prior_px


def _worst_line_point(result: Result) -> str | None:
    """"point i.j of 'set' in photo 'p' is d px from its line" for the lines' point farthest from its line."""
    worst = None
    for sid, lr in result.lines.items():
        for pid, res in lr.residuals_px.items():
            for lab, r in res.items():
                d = float(np.hypot(*r))
                if worst is None or d > worst[0]:
                    worst = (d, f"point {lab} of {sid!r} in photo {pid!r} is {d:.3g} px from its line")
    return None if worst is None else worst[1]


#: At most this many lines are left out in turn to find the one that spoils a refused lines solve.
MAX_SUSPECTS = 40
#: A left-out line is named only when it misses the others' camera by more than this many marking sigmas.
SUSPECT_SIGMAS = 3.0


def _suspect_line(project, sigma_px) -> str | None:
    """The marked line whose points fit worst the camera the other lines give, worded, or None.

    A misplaced end point of a short line turns its set's vanishing point enough that no real camera fits
    the three directions; the degenerate best fit spreads that error over every line, so the residuals do
    not show it. Left out, the line's set keeps a vanishing point (sets of three lines or more), the others
    give the camera, and the left-out line's distance from that camera's vanishing point names it.
    """
    candidates = [(s, pid, k) for s in project.shapes if s.kind == "lines" for pid, lines in s.marks.items()
                  if len(lines) >= 3 for k in range(len(lines))][:MAX_SUSPECTS]
    noise = sigma_px or project.marking_sigma_px or DEFAULT_MARKING_SIGMA_PX
    best = None
    for s, pid, k in candidates:
        trial = copy.deepcopy(project)
        line = trial.shape(s.id).marks[pid].pop(k)
        try:
            r = solve_full(trial, uncertainty=False, sigma_px=sigma_px, diagnose=False).result
        except TrapezeError:
            continue
        lr = r.lines[s.id]
        v = lr.vanishing_points.get(pid)
        toward = (np.asarray(v, float) - line.mean(axis=0)) if v is not None else np.asarray(lr.image_directions[pid])
        n = np.array([-toward[1], toward[0]]) / np.linalg.norm(toward)  # across the line from v through the centroid
        d = float(np.sqrt(np.mean(((line - line.mean(axis=0)) @ n) ** 2)))
        rest = sum(float((np.concatenate(v) ** 2).sum()) for o in r.lines.values() for v in o.distances_px.values())
        rest += sum(float(np.sum(np.square(list(res.values())))) for sr in r.shapes.values()
                    for res in sr.residuals_px.values())
        if d <= SUSPECT_SIGMAS * noise or any("do not fit" in w or "does not fit" in w for w in r.warnings):
            continue  # the line fits as well as clicks do, or the rest does not fit either: not the culprit
        if best is None or rest < best[0]:  # the line whose leaving out lets the rest fit best
            best = (rest, d, s.id, pid, k, r.photos[pid].K[0, 0])
    if best is None:
        return None
    _, d, sid, pid, k, f = best
    return (f"line {k + 1} of {sid!r} in photo {pid!r}: without it the other lines fit a camera (f = {f:.4g} px) "
            f"whose vanishing point it misses by {d:.3g} px (RMS over its points)")


def _body_name(body) -> str:
    return f"of photo {photo_of_implicit_body(body.id)!r}" if body.implicit else repr(body.id)


# --------------------------------------------------------------------------- starts


def _refuse_lines_only(problem: Problem, failed, cal) -> None:
    """A body seen through lines only has no sweep to fall back on: name the lines or prior it lacks."""
    for b in failed:
        pids = {p.id for p in problem.photos if p.camera == b.id}
        if any(o.photo.id in pids for o in problem.observations) or b.id not in cal.too_few:
            continue  # corners too, or noise spoiled enough equations: the sweep may still find the camera
        obs = [o for o in problem.line_observations if o.photo.id in pids]
        raise UnderdeterminedError(
            f"camera {_body_name(b)}: {cal.failures[b.id]}: {refusal_for_body(b, obs, cal.failures[b.id])}")


#: The sweep's short refinement of every start: 10 evaluations a parameter (the dense solver), or SHORT_ITERATIONS
#: (the sparse one); the full one of the best three: 50 a parameter, or FULL_ITERATIONS. A line's own offset is not
#: counted as a parameter there: it is one near-linear unknown that converges with the rest, and budgets that grew
#: with the lines let every start creep along the degenerate valley of a mislabelled line for hundreds of
#: evaluations (measured 45 s on a York photo with one z line labelled y, P1020833; 12 s on P1020839).
SHORT_ITERATIONS, FULL_ITERATIONS = 15, 100


def _fallback_start(problem: Problem, K: dict, failed, failures: dict):
    """A refined solution for bodies the linear method could not calibrate.

    Sweeps a focal length (in image sizes) common to the failed bodies, with
    their principal point, aspect and skew at the priors (or centre, 1, 0),
    refines each start briefly and the three best to convergence (the cost can
    be flat in the focal length, so a short refinement alone may rank the
    basins wrongly), and keeps the plausible camera (focal length and
    principal point within reason, every shape in front) that fits best. The
    starts include the focal length the linear equations give once the other
    intrinsics are held at their priors (`reduced_focal`). Returns (placement, bundle, x)
    or None when no start gives a plausible camera.
    """
    reduced = reduced_focal(problem, failed)
    starts = ([reduced] if reduced else []) + list(np.geomspace(0.35, 40.0, 15))
    sizes = {p.camera: p.size for p in problem.photos}
    trials = []
    for k in starts:  # a short refinement of every start...
        trial = dict(K)
        for b in failed:
            size = sizes[b.id]
            f = b.focal_px if b.focal_px is not None else k * max(size)
            aspect = b.aspect if b.aspect is not None else 1.0
            pp = principal_point_px(b, np.eye(3)) if isinstance(b.principal_point, tuple) else None
            u0, v0 = pp if pp is not None else (size[0] / 2, size[1] / 2)
            trial[b.id] = np.array([[f, b.skew or 0.0, u0], [0, aspect * f, v0], [0, 0, 1.0]])
        try:
            placement = place(problem, trial)
            bundle = Bundle(problem, trial, placement)
            if bundle.m < bundle.layout.n:
                return placement, bundle, bundle.x0()  # under-determined: the rank analysis says so
            if bundle.m == bundle.layout.n and any("positive definite" in failures.get(b.id, "") for b in failed):
                # As many unknowns as coordinates: an exact fit would satisfy every
                # linear equation, so its omega would be the (indefinite) linear one;
                # none exists, and a minimum that fits inexactly has a singular
                # Jacobian (J^T r = 0 with J square). Every best fit is degenerate.
                return "minimal"
            x, info = bundle.solve(bundle.x0(), max_nfev=10 * (_sweep_parameters(bundle) + 1), max_iter=SHORT_ITERATIONS)
        except (np.linalg.LinAlgError, ValueError, FloatingPointError):
            continue
        trials.append((info["cost"], placement, bundle, x))
    best, best_cost = None, (True, np.inf)
    for _, placement, bundle, x in sorted(trials, key=lambda t: t[0])[:3]:  # ...then the best three in full
        x, info = bundle.solve(x, max_nfev=50 * (_sweep_parameters(bundle) + 1), max_iter=FULL_ITERATIONS)
        x = _turn_negative_focal(bundle, x)
        if not np.all(bundle.depths(x) > 0):
            continue
        # A plausible camera wins over a better fit that is not; an implausible best fit is still returned:
        # its uncertainty may reach plausible values (a telephoto photo leaves the principal point loose), and
        # `checks.camera_plausibility` then decides between a warning and a refusal.
        rank = (not all(plausible(bundle.K(x, b.id), sizes[b.id]) for b in failed), info["cost"])
        if rank < best_cost:
            best, best_cost = (placement, bundle, x), rank
    return best


def _sweep_parameters(bundle: Bundle) -> int:
    """The parameters the sweep's budgets count: all but the lines' offsets (see SHORT_ITERATIONS)."""
    return bundle.layout.n - len(bundle.lines.l_col)


def reduced_focal(problem: Problem, failed) -> float | None:
    """The focal length (in image sizes) the linear equations give with the other intrinsics at their priors.

    With the principal point p, the aspect tau and zero skew fixed (at the
    priors, or the centre and 1), omega = A / f^2 + e3 e3^T in normalised
    coordinates, linear in 1 / f^2: each linear equation r gives
    (r . A) / f^2 + r . e3e3 = 0, solved in least squares. None when the
    equations leave it free or ask for a negative 1 / f^2.
    """
    num = den = 0.0
    equations = [(o.photo, shape_rows(o)) for o in problem.observations]
    equations += [(p, omega_rows([o for o in problem.line_observations if o.photo.id == p.id])) for p in problem.photos]
    for photo, rows in equations:
        b = problem.body_of(photo)
        if b not in failed:
            continue
        N = normalizer(photo.size)
        pp = principal_point_px(b, N) or (photo.size[0] / 2, photo.size[1] / 2)
        p = N @ np.array([pp[0], pp[1], 1.0])
        tau = b.aspect or 1.0
        A = np.array([[1.0, 0, -p[0]], [0, 1 / tau**2, -p[1] / tau**2], [-p[0], -p[1] / tau**2, p[0] ** 2 + p[1] ** 2 / tau**2]])
        a_vec = A[np.triu_indices(3)]
        e_vec = np.array([0, 0, 0, 0, 0, 1.0])
        for r in rows:
            r = r / np.linalg.norm(r)
            num += (r @ a_vec) * (r @ e_vec)
            den += (r @ a_vec) ** 2
    if den <= 0:
        return None
    u = -num / den
    if u <= 0:
        return None
    return float(1.0 / np.sqrt(u))  # in units of the normaliser's scale, max(W, H)


def _warm_x(bundle: Bundle, x: np.ndarray, warm: Result) -> np.ndarray:
    """Start from a previous solution where it covers the same photos and shapes."""
    x = x.copy()
    L = bundle.layout
    for i, pid in enumerate(L.photos):
        if pid in warm.photos:
            o = L.offsets[("photo", pid)]
            R = warm.photos[pid].R
            x[o : o + 3] = matrix_to_rotvec(R @ bundle.R0_photo[i].T)
            if L.photo_size[pid] == 6:
                x[o + 3 : o + 6] = warm.photos[pid].position
    for i, sid in enumerate(L.shapes):
        if sid not in warm.shapes:
            continue
        model = bundle.models[sid]
        ws = warm.shapes[sid]
        P = np.array([ws.corners[lab] for lab in model.labels])
        if model.kind != "trapezium":
            i0, ia, ib, ic = model.edge_index
            o_s = P[i0]
            E = np.column_stack([P[ia] - P[i0], P[ib] - P[i0], P[ic] - P[i0]])  # a, b, c
            Q, U = np.linalg.qr(E)
            D = np.diag(np.sign(np.diag(U)) + (np.diag(U) == 0))
            Q, U = Q @ D, D @ U
            if np.linalg.det(Q) < 0:
                Q[:, 1] *= -1
                U[1, :] *= -1
            form = {"lengths": dict(ws.lengths), "angles": {k: math.radians(v) for k, v in ws.angles_deg.items()}}
            xf = model.set_values(form["lengths"], form["angles"], model.hand)
            Rs = Q
        else:
            o_s = P[0]
            ex = (P[1] - P[0]) / np.linalg.norm(P[1] - P[0])
            z = (P[2] - P[0]) - ((P[2] - P[0]) @ ex) * ex
            ez = z / np.linalg.norm(z)
            Rs = np.column_stack([ex, np.cross(ez, ex), ez])
            xf = model.set_values(np.linalg.norm(P[1] - P[0]), ws.t or 1.0, math.radians(ws.angle_deg or 90.0))
        if sid not in L.fixed_pose:
            o = L.offsets[("pose", sid)]
            x[o : o + 3] = matrix_to_rotvec(nearest_rotation(Rs) @ bundle.R0_shape[i].T)
            x[o + 3 : o + 6] = o_s
        o = L.offsets[("form", sid)]
        x[o : o + len(xf)] = xf
    bundle.points.warm(x, warm)
    return x


# --------------------------------------------------------------------------- checks


def _refine(bundle: Bundle, x: np.ndarray) -> tuple[np.ndarray, int]:
    """The refinement from x, the right way up and checked: (solution, function evaluations)."""
    x, info = bundle.solve(x)
    x = _turn_negative_focal(bundle, x)
    _check_solution(bundle, x)
    return x, int(info["nfev"])


#: Turning a camera half a turn about its optical axis: K F, F R, F t give the same image.
_HALF_TURN = np.diag([-1.0, -1.0, 1.0])


def _held_sizes_the_photos_fix(bundle: Bundle, x: np.ndarray) -> list[str]:
    """Shapes whose size the placement held to fix a free scale, but which the photos determine.

    Holding a size is harmless only when it is a gauge freedom: scaling that shape (with whatever the
    photos let move with it) changes no residual, i.e. d residuals / d log(size) lies in the span of the
    Jacobian's columns. Otherwise the held size over-constrains the fit and biases everything.
    """
    held = [sid for sid in bundle.placement.gauge_shapes if sid in bundle.shape_index]
    for g in bundle.problem.groups:
        mine = [s.id for s in g.shapes if s.id in held]
        if len(mine) == 1 and not any(has_known_length(s) for s in g.shapes):
            held.remove(mine[0])  # the group's one free scale: scaling its whole world is free by construction
    if not held or bundle.layout.n == 0:
        return []
    J = bundle.jacobian(x)
    norms = np.sqrt(np.asarray(J.multiply(J).sum(axis=0)).ravel()) if scipy.sparse.issparse(J) else np.linalg.norm(J, axis=0)
    norms[norms == 0] = 1.0
    Js = J @ scipy.sparse.diags(1.0 / norms) if scipy.sparse.issparse(J) else J / norms
    out = []
    # The group's own gauge is held first; test it last, against the sizes already found to be parameters
    # (with a wrongly held size beside it, the true gauge would look fixed too).
    for sid in reversed(held):
        g = bundle.scale_column(x, sid)
        gn = np.linalg.norm(g)
        if gn == 0:
            continue
        g = g / gn
        if scipy.sparse.issparse(Js):
            y = scipy.sparse.linalg.lsqr(Js, g, atol=1e-12, btol=1e-12, iter_lim=20 * Js.shape[1])[0]
        else:
            y = np.linalg.lstsq(Js, g, rcond=None)[0]
        if np.linalg.norm(g - Js @ y) > HELD_SIZE_TOLERANCE:
            out.append(sid)
            Js = scipy.sparse.hstack([Js, g[:, None]]).tocsr() if scipy.sparse.issparse(Js) else np.column_stack([Js, g])
    return out


#: Relative part of d residuals / d log(size) outside the Jacobian's span above which a held size is fixed
#: by the photos (a true gauge leaves round-off only).
HELD_SIZE_TOLERANCE = 1e-6


def _free_held_sizes(bundle: Bundle, x: np.ndarray):
    """A bundle (and start) with the sizes `_held_sizes_the_photos_fix` finds made parameters again, or None.

    The placement holds one size per cluster of shapes whose relative scale the photos leave free; if the
    clusters were in fact tied, that size over-constrains the fit. Rather than trust the clustering, each
    held size is tested at the solution, and any the photos determine is released and the fit redone.
    """
    over = _held_sizes_the_photos_fix(bundle, x)
    if not over:
        return None
    placement = bundle.placement
    L = bundle.layout
    _, Rp, _ = bundle.photo_poses(x)
    tp = bundle.photo_translations(x)
    for i, pid in enumerate(L.photos):
        placement.R_photo[pid], placement.t_photo[pid] = Rp[i], tp[i]
    _, Rs, os_ = bundle.shape_poses(x)
    for i, sid in enumerate(L.shapes):
        placement.R_shape[sid], placement.o_shape[sid] = Rs[i], os_[i]
        model = bundle.models[sid]
        values = dict(zip(model.free, bundle.form(x, sid)))
        if sid in over:
            name, value = model.release_scale()
            values[name] = value
            placement.gauge_shapes.remove(sid)
        placement.x_shape[sid] = np.array([values[name] for name in model.free], float)
    K = {b.id: bundle.K(x, b.id) for b in L.bodies}
    distortion = {b.id: bundle.body_distortion(x, b.id) for b in L.bodies if b.distortion0 is not None}
    new = Bundle(bundle.problem, K, placement, distortion)
    return new, new.x0()


def _turn_negative_focal(bundle: Bundle, x: np.ndarray) -> np.ndarray:
    """The same solution with positive focal lengths where a body ended with fu, fv both negative.

    K diag(-1, -1, 1) = [[-fu, -s, u0], [0, -fv, v0], [0, 0, 1]], and diag(-1, -1, 1) is a half turn
    about the optical axis: a camera with both focal lengths negative is the camera turned upside down,
    the same image, not a mirror. The refinement may end there from a start with the camera the wrong way
    up; turn it back (the body's f, fv, s change sign; each of its photos turns by the half turn, kept
    as rotation vector F rho about a start rotation F R0, so no rotation vector nears pi).
    """
    x = x.copy()
    L = bundle.layout
    for i, b in enumerate(L.bodies):
        fu, fv = bundle.intrinsics(x)[i, :2]
        if not (fu < 0 and fv < 0) or ("s" not in b.free and b.K0[0, 1] != 0.0):
            continue  # (a known non-zero skew would change sign: that camera is not the same one)
        o = L.offsets[("body", b.id)]
        for k, name in enumerate(b.free):
            if name in ("f", "fv", "s"):
                x[o + k] = -x[o + k]
        for j, pid in enumerate(L.photos):
            if bundle.problem.project.photo(pid).camera == b.id:
                op = L.offsets[("photo", pid)]
                x[op : op + 3] = _HALF_TURN @ x[op : op + 3]
                bundle.R0_photo[j] = _HALF_TURN @ bundle.R0_photo[j]
        bundle._memo = None
    return x


def _check_solution(bundle: Bundle, x: np.ndarray) -> None:
    z = bundle.depths(x)
    if np.any(z <= 0):
        i = int(np.argmin(z))
        if i >= bundle.n_corner_marks:
            k = i - bundle.n_corner_marks
            raise TrapezeError(
                f"no consistent solution: the best fit puts point {bundle.points.order[bundle.points.mark_point[k]].id!r} "
                f"behind photo {bundle.points.mark_photo_id[k]!r}: check its marks (the same point in every photo?)"
            )
        o = bundle.observations[np.searchsorted([s.stop for s in bundle.obs_slices], i, side="right")]
        raise TrapezeError(
            f"no consistent solution: the best fit puts shape {o.shape.id!r} behind photo {o.photo.id!r}: "
            "check its corner labels and order, and the priors"
        )


def _block_of(bundle: Bundle, col: int) -> tuple[str, str, int]:
    """(block kind, id, index within the block) of a parameter column."""
    start, (block, oid) = max((o, key) for key, o in bundle.layout.offsets.items() if o <= col)
    return block, oid, col - start


def _describe_param(bundle: Bundle, col: int) -> tuple[str, str, str]:
    """(who, what, how to fix it) for a parameter the marks leave free."""
    block, oid, k = _block_of(bundle, col)
    if block == "body":
        who = f"camera {_body_name(bundle.problem.project.camera(oid))}"
        name = next(b for b in bundle.layout.bodies if b.id == oid).free[k]
        pp = ("the principal point", 'set principal_point to "center" (or [u0, v0]), or mark more shapes or photos')
        return (who,) + {
            "f": ("the focal length", "give focal_px, or mark a box with right angles or the same shapes in another photo"),
            "fv": ("the aspect ratio fv/fu", "set aspect (1.0 for square pixels)"),
            "s": ("the skew", "set skew to 0"),
            "u0": pp,
            "v0": pp,
            "k1": ("the lens distortion", DISTORTION_ADVICE),
            "k2": ("the lens distortion", DISTORTION_ADVICE),
        }[name]
    if block == "photo":
        return f"photo {oid!r}", "its pose", "mark more corners of the shapes in it"
    if block == "line":
        return f"shapes[{oid[1]!r}].marks[{oid[0]!r}]", f"line {k + 1}", "mark it with two points apart"
    if block == "direction":
        return f"lines set {oid!r}", "its direction", "mark a second line of it, or give its direction"
    if block == "point":
        return f"point {oid!r}", "its position", "mark it in another photo, put it on a face (\"on\"), or give its position"
    if block == "pose":
        return f"shape {oid!r}", "its position", "mark it in another photo together with a shape already placed"
    name = bundle.models[oid].free[k]
    kind, _, key = name.partition(":")
    if bundle.models[oid].kind != "trapezium":
        what = f"the length of edge {key}" if kind == "len" else f"the angle {key}"
        return f"shape {oid!r}", what, "give it in known (angles_deg, lengths or ratios), or mark the shape in another photo"
    what = {"len:L": "the size", "p": "the shape", "q": "the shape", "t": "the ratio t", "theta": "the angle"}[name]
    return f"shape {oid!r}", f"{what} of the trapezium", "give known t or angle_deg, or mark it in another photo"


def _null_space(bundle: Bundle, x: np.ndarray) -> np.ndarray:
    """Orthonormal basis (n x k) of the directions the marks leave free."""
    J = bundle.jacobian(x, sparse=False)
    norms = np.linalg.norm(J, axis=0)
    norms[norms == 0] = 1.0
    Js = J / norms
    n = Js.shape[1]
    _, s, Vt = np.linalg.svd(np.vstack([Js, np.zeros((max(0, n - Js.shape[0]), n))]), full_matrices=True)
    s = np.concatenate([s, np.zeros(n - len(s))])
    free = s <= 1e-8 * s[0]
    return Vt[free].T if free.any() else Vt[-1:].T


def _most_free(bundle: Bundle, null: np.ndarray) -> int:
    """The parameter to name: the freest one, preferring what the user can fix with a prior."""
    score = np.linalg.norm(null, axis=1)
    order = np.argsort(-score)
    for col in order:
        if score[col] < 0.5 * score[order[0]]:
            break
        if _block_of(bundle, int(col))[0] in ("body", "form"):
            return int(col)
    return int(order[0])


def _raise_underdetermined(bundle: Bundle, x: np.ndarray, why: str | None = None, null=None) -> None:
    null = _null_space(bundle, x) if null is None else null
    who, what, fix = _describe_param(bundle, _most_free(bundle, null))
    msg = f"{who}: {what} is not fixed by these marks: {fix}"
    if why:
        msg = f"{msg} ({why})"
    raise UnderdeterminedError(msg)


def _covariance(bundle: Bundle, J) -> MarginalCovariance | None:
    """Factorise J^T J; a singular one means an unknown the marks leave free."""
    L = bundle.layout
    if L.n == 0:
        return None
    photo_blocks = bundle.eliminable_blocks()
    limit = None if not bundle.lines.n_points else bundle.dense_limit
    return MarginalCovariance(J.T @ J, photo_blocks, dense_limit=limit)


# --------------------------------------------------------------------------- results


#: Weight of the a-priori marking noise, in residual degrees of freedom: the
#: prior counts as much as one redundant coordinate. docs/benchmarks.md
#: (section 6) argues the value from the trials: enough to keep a 1-3 dof
#: estimate from collapsing towards 0, too little to move a well-determined one.
PRIOR_DOF = 1.0
#: Below this many residual degrees of freedom the residuals alone cannot
#: estimate sigma (its relative std 1 / sqrt(2 dof) is above 22 %): say so.
FEW_DOF = 10


def marking_sigma(rss: float, dof: int, prior_px: float, given_px: float | None = None) -> tuple[float, str]:
    """(sigma in px, its source) for the standard deviations.

    `given_px` (the caller knows the noise) wins: "given". Otherwise the
    residual sum of squares over `dof` degrees of freedom is pooled with the
    a-priori `prior_px` weighted as PRIOR_DOF degrees of freedom:
    sigma^2 = (PRIOR_DOF prior^2 + RSS) / (PRIOR_DOF + dof), the posterior
    scale of sigma^2 under a scaled inverse chi-square prior. It is the
    residual estimate RSS / dof when dof is large, the prior alone when there
    is no redundancy ("prior"), and never collapses to 0 when a few residuals
    happen to be tiny ("prior+residuals").
    """
    if given_px is not None:
        return float(given_px), "given"
    if dof <= 0:
        return float(prior_px), "prior"
    return float(math.sqrt((PRIOR_DOF * prior_px**2 + rss) / (PRIOR_DOF + dof))), "prior+residuals"


def _jacobian(bundle: Bundle, x: np.ndarray):
    """The residuals' Jacobian at x (None when nothing is free)."""
    return bundle.jacobian(x) if bundle.layout.n else None


def _result(bundle: Bundle, x: np.ndarray, method: str, warnings: list[str], iterations: int,
            sigma_px: float | None = None):
    """(:func:`_summary`, :func:`_jacobian`): the pair bench/speed.py times."""
    return _summary(bundle, x, method, warnings, iterations, sigma_px), _jacobian(bundle, x)


def _summary(bundle: Bundle, x: np.ndarray, method: str, warnings: list[str], iterations: int,
             sigma_px: float | None = None) -> Result:
    """The Result at x: cameras, shapes, residuals and the marking noise they imply."""
    L = bundle.layout
    uv = bundle.project_marks(x)
    res = uv - bundle.uv
    dist2 = (res**2).sum(axis=1)
    line_d = bundle.lines.residuals(x)  # lines: one signed distance a point
    line_photo = bundle.lines.l_photo[bundle.lines.owner]
    rho, Rp, _ = bundle.photo_poses(x)
    tp = bundle.photo_translations(x)
    delta, Rs, os_ = bundle.shape_poses(x)
    group_of_photo, group_of_shape = {}, {}
    groups = []
    for g in bundle.problem.groups:
        for p in g.photos:
            group_of_photo[p.id] = g.index
        for s in g.shapes + g.lines:
            group_of_shape[s.id] = g.index
        groups.append(
            {
                "photos": [p.id for p in g.photos if p.id in bundle.photo_index],
                "shapes": [s.id for s in g.shapes if s.id in bundle.shape_index],
                "frame": (g.shapes or g.lines)[0].id,
            }
        )
    photos = {}
    for i, pid in enumerate(L.photos):
        sel = bundle.m_photo == i
        photo = bundle.problem.project.photo(pid)
        errors2 = np.concatenate([dist2[sel], line_d[line_photo == i] ** 2])
        k = bundle.body_distortion(x, photo.camera)
        photos[pid] = PhotoResult(
            K=bundle.K(x, photo.camera),
            distortion=None if k is None else RadialDistortion(k1=k[0], k2=k[1]),
            R=Rp[i],
            t=tp[i],
            rms_px=float(np.sqrt(errors2.mean())) if len(errors2) else 0.0,
            group=group_of_photo[pid],
        )
    shapes = {}
    for i, sid in enumerate(L.shapes):
        model = bundle.models[sid]
        xf = bundle.form(x, sid)
        W = model.points(xf) @ Rs[i].T + os_[i]
        d = model.describe(xf)
        sr = ShapeResult(kind=model.kind, corners=dict(zip(model.labels, W)), group=group_of_shape[sid])
        if model.kind == "trapezium":
            inv = d["invariants"]
            sr.r, sr.t, sr.angle_deg = inv["r"], inv["t"], inv["angle_deg"]
        sr.lengths, sr.angles_deg = d["lengths"], d["angles_deg"]
        shapes[sid] = sr
    for o, sl in zip(bundle.observations, bundle.obs_slices):
        shapes[o.shape.id].residuals_px[o.photo.id] = dict(zip(o.labels, res[sl]))
    shapes.update(bundle.points.results(x, res[bundle.n_corner_marks:], ShapeResult))
    dof = bundle.m - L.n
    # The noise is estimated from the whitened residuals (core.solving.mark_weights: in units of a clicked mark's);
    # the residuals and RMS reported stay in pixels.
    whitened = bundle.residuals(x)
    rss = float(whitened @ whitened)
    all2 = np.concatenate([dist2, line_d**2])
    prior = bundle.problem.project.marking_sigma_px
    prior = DEFAULT_MARKING_SIGMA_PX if prior is None else prior
    sigma, source = marking_sigma(rss, dof, prior, sigma_px)
    result = Result(
        photos=photos,
        shapes=shapes,
        warnings=warnings,
        method=method,
        rms_px=float(np.sqrt(all2.mean())) if len(all2) else 0.0,
        sigma_px=sigma,
        sigma_source=source,
        sigma_residuals_px=float(np.sqrt(rss / dof)) if dof > 0 else None,
        sigma_prior_px=float(prior),
        dof=int(dof),
        iterations=iterations,
        groups=groups,
        lines=bundle.lines.results(x, group_of_shape),
    )
    return result


def _uncertainty(bundle: Bundle, x: np.ndarray, cov: MarginalCovariance | None, result: Result) -> None:
    """Standard deviations from sigma^2 (J^T J)^-1 for intrinsics, lengths, angles, positions.

    sigma is the result's `sigma_px` (see `marking_sigma`); with too few
    residual degrees of freedom to check it, a warning says what it rests on.
    """
    L = bundle.layout
    sigma = result.sigma_px
    warning = _sigma_warning(result)
    if warning:
        result.warnings.append(warning)
    if cov is None:  # nothing is unknown
        for p in result.photos.values():
            p.std = {k: 0.0 for k in ("fu", "fv", "u0", "v0", "s") + (("k1", "k2") if p.distortion else ())}
        return
    body_std: dict[str, dict[str, float]] = {}
    for b in L.bodies:
        o = L.offsets[("body", b.id)]
        C = cov.block(o + np.arange(len(b.free)))
        std = {}
        for q, name in (("fu", "f"), ("fv", "fv"), ("s", "s"), ("u0", "u0"), ("v0", "v0")):
            g = np.zeros(len(b.free))
            if name in b.free:
                g[b.free.index(name)] = b.S
            elif q == "fv" and "f" in b.free:
                g[b.free.index("f")] = b.S * b.aspect
            std[q] = float(sigma * np.sqrt(max(g @ C @ g, 0.0)))
        if b.distortion0 is not None:  # a known distortion: std 0, as for any known intrinsic
            for name in ("k1", "k2"):
                j = b.free.index(name) if name in b.free else None
                std[name] = 0.0 if j is None else float(sigma * np.sqrt(max(C[j, j], 0.0)))
        body_std[b.id] = std
    for sid in L.shapes:
        model = bundle.models[sid]
        o = L.offsets[("form", sid)]
        xf = bundle.form(x, sid)
        keys = _flat_keys(model.describe(xf))
        G = np.zeros((len(keys), len(xf)))
        for j in range(len(xf)):  # derivatives of the described lengths and angles
            h = 1e-6 * max(1.0, abs(xf[j]))
            xp, xm = xf.copy(), xf.copy()
            xp[j] += h
            xm[j] -= h
            G[:, j] = (_flatten(model.describe(xp)) - _flatten(model.describe(xm))) / (2 * h)
        C = cov.block(o + np.arange(len(xf))) if len(xf) else np.zeros((0, 0))
        var = np.einsum("ij,jk,ik->i", G, C, G) if len(xf) else np.zeros(len(keys))
        for (group, name), v in zip(keys, var):
            result.shapes[sid].std.setdefault(group, {})[name] = float(sigma * np.sqrt(max(v, 0.0)))
    for pid in L.photos:
        o = L.offsets[("photo", pid)]
        p = result.photos[pid]
        p.std = dict(body_std[bundle.problem.project.photo(pid).camera])
        if L.photo_size[pid] == 6:  # the camera centre is a parameter (not for a photo with lines only)
            C = cov.block(o + 3 + np.arange(3))
            p.position_std = [float(sigma * np.sqrt(max(c, 0.0))) for c in np.diag(C)]
    bundle.lines.direction_std(x, cov, sigma, result.lines)
    bundle.points.position_std(x, cov, sigma, result.shapes)


def _sigma_warning(result: Result) -> str | None:
    """What the standard deviations rest on, when the residuals cannot tell sigma (None when they can)."""
    if result.sigma_source == "given" or result.dof >= FEW_DOF:
        return None
    prior = f"the a-priori {result.sigma_prior_px:.3g} px"
    fix = ("mark more corners, shapes or photos, or set the project's marking_sigma_px to how precisely the marks "
           "were placed")
    if result.dof <= 0:
        return (f"the marks have no redundancy (as many coordinates as unknowns): the residuals cannot check the "
                f"marking noise, so the standard deviations assume {prior}: {fix}")
    plural = "s" * (result.dof != 1)
    return (f"only {result.dof} residual degree{plural} of freedom: too few to estimate the marking noise (the "
            f"residuals say {result.sigma_residuals_px:.2g} px), so the standard deviations use "
            f"{result.sigma_px:.2g} px, pooled with {prior}: {fix}")


def _flatten(d: dict) -> np.ndarray:
    return np.array([v for group in d.values() for v in group.values()], float)


def _flat_keys(d: dict) -> list[tuple[str, str]]:
    return [(g, k) for g, sub in d.items() for k in sub]
