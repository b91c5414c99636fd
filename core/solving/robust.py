"""The solver's robust mode for detected lines (`source: "detected"`): outlying lines dropped, never refused.

A photo's detected sets hold hundreds of lines, some of them clutter, curved edges or edges of another
direction. A hand mark that does not fit is a mistake to show; a detected line that does not fit is noise
to leave out. So, for the sets whose `source` is one of `Robust.sources` (hand marks never are):

1. The inlier test before the maximum-likelihood stage: every point of such a line is measured across the
   line from the line's centroid towards its set's vanishing point in that photo (the weighted
   intersection of the set's lines), over the point's own std across (from `mark_cov_px2`). The noise
   scale is robust over all of them (1.4826 x the median |z|: the inliers' noise, which clutter does not
   inflate); a line whose RMS exceeds `cut_sigmas` scales is left out (not down-weighted: a curved edge
   carries no information on the camera). A set left with fewer than two lines in a photo goes there,
   with a warning. The detector (`core.image.detection`) makes the same test against its grouping's camera
   and writes covariances already scaled, so the scale here is near 1 for its sets.
2. No refusal over them: the solve runs without the culprit search (one solve per line: unaffordable over
   hundreds); a refusal that names a robust-source line (a torn fit's worst point) or set (one whose lines
   fix no direction) drops it and the solve runs again, up to MAX_RETRIES times.
3. The honest focal std (`direction_noise`): the scene's own departure from orthogonal directions, which more
   lines do not average away, is added to the solver's std of fu and fv of each photo with detected axis sets.

The result's `robust` states the noise scale, the lines tested and the lines dropped.
"""

from __future__ import annotations

import copy
import re
from dataclasses import dataclass, field

import numpy as np

from ..base.conventions import MARK_COV_FIELD
from ..base.errors import NoSolutionError, UnderdeterminedError
from .direction_noise import combine_photos, focal_std

#: Refusals worked round by dropping what they name, at most this many times a solve.
MAX_RETRIES = 20
#: A set keeps at least this many lines in a photo (the format's least for a direction of its own).
MIN_SET_LINES = 2
#: A refusal naming a line's point: "point 12.2 of 'detected_02_z' in photo '02'".
_NAMED_POINT = re.compile(r"point (\d+)\.\d+ of '([^']+)' in photo '([^']+)'")


@dataclass(frozen=True)
class Robust:
    """How `core.solve` treats the lines sets whose `source` is in `sources` (see the module docstring)."""

    sources: frozenset = frozenset({"detected"})
    #: A line is an outlier when its RMS whitened distance exceeds this many noise scales (2 points a line:
    #: chi-square with 2 degrees of freedom, a true inlier fails with probability exp(-9) ~ 1e-4).
    cut_sigmas: float = 3.0


@dataclass
class RobustReport:
    """What the robust mode did: ``scale`` (the inliers' noise in units of the marks' own std), ``lines``
    (robust-source lines tested), ``dropped`` {set id: {photo: [line numbers from 1, as the file counts]}}."""

    scale: float = 1.0
    lines: int = 0
    dropped: dict = field(default_factory=dict)

    def count(self) -> int:
        return sum(len(v) for per in self.dropped.values() for v in per.values())

    def text(self) -> str:
        return (f"detected lines: {self.lines - self.count()} of {self.lines} kept, noise "
                f"{self.scale:.2f} x the detector's std")


def mode_for(project, robust):
    """The Robust to solve `project` with: `robust` itself, or for "auto" Robust() when a lines set is detected."""
    if robust == "auto":
        return Robust() if any(s.kind == "lines" and getattr(s, "source", None) == "detected" for s in project.shapes) else None
    return robust


def robust_scale(z) -> float:
    """1.4826 x the median absolute value: a normal sample's std, unmoved by a minority of outliers."""
    z = np.asarray(z, float)
    return max(1.4826 * float(np.median(np.abs(z))), 1e-3) if z.size else 1.0


def set_across_variances(lines, cov: dict, *, first: int = 1, absent: float = 1.0) -> list:
    """Each point's variance across its line (n^T C n, n the unit normal of the line's first-to-last chord)
    from a set's `mark_cov_px2` entries in one photo ({"i.j": [c_uu, c_uv, c_vv]}, lines numbered from
    `first`); `absent` px^2 for a point without one. A list of (k,) arrays, one a line."""
    if not len(lines):
        return []
    counts = [len(line) for line in lines]
    pts = np.concatenate([np.asarray(line, float).reshape(-1, 2) for line in lines])
    ends = np.cumsum(counts)
    chord = pts[ends - 1] - pts[ends - np.asarray(counts)]
    t = chord / np.maximum(np.hypot(*chord.T), 1e-12)[:, None]
    t = np.repeat(t, counts, axis=0)
    nan3 = (np.nan,) * 3
    c = np.array([cov.get(f"{li}.{j}", nan3) for li, k in enumerate(counts, start=first) for j in range(1, k + 1)], float)
    out = c[:, 0] * t[:, 1] ** 2 - 2 * c[:, 1] * t[:, 0] * t[:, 1] + c[:, 2] * t[:, 0] ** 2  # n = (-t_y, t_x)
    return np.split(np.where(np.isnan(out), absent, out), ends[:-1])


def _set_vanishing_point(lines, var) -> np.ndarray:
    """The homogeneous point nearest every line's chord, each chord weighted by its points' precision."""
    a = np.array([[*pts[0], 1.0] for pts in lines])
    b = np.array([[*pts[-1], 1.0] for pts in lines])
    ln = np.cross(a, b)
    ln /= np.maximum(np.hypot(ln[:, 0], ln[:, 1]), 1e-300)[:, None]
    rows = ln / np.sqrt([np.mean(v) for v in var])[:, None]
    return np.linalg.svd(rows)[2][-1]


def _whitened(lines, var, vp) -> list:
    """Per line: its points' distances across the line from their centroid towards `vp`, over their std."""
    m = np.array([pts.mean(axis=0) for pts in lines])
    w = vp[:2] - m * vp[2]
    w = w / np.maximum(np.hypot(w[:, 0], w[:, 1]), 1e-300)[:, None]
    across = np.column_stack([-w[:, 1], w[:, 0]])
    return [((pts - mk) @ ak) / np.sqrt(v) for pts, v, mk, ak in zip(lines, var, m, across)]


def _robust_sets(project, robust):
    return [s for s in project.shapes if s.kind == "lines" and getattr(s, "source", None) in robust.sources]


def inlier_test(project, robust: Robust):
    """(a copy of `project` without the robust-source lines that miss their set's vanishing point, the report,
    warnings). `project` itself is not changed."""
    trial = copy.deepcopy(project)
    report = RobustReport()
    tested, allz = [], []
    for s in _robust_sets(trial, robust):
        covs = s.extra.get(MARK_COV_FIELD, {})
        for pid, lines in s.marks.items():
            if len(lines) < 3:  # two lines meet wherever they point: their vanishing point tests nothing
                continue
            var = set_across_variances(lines, covs.get(pid, {}))
            z = _whitened(lines, var, _set_vanishing_point(lines, var))
            tested.append((s, pid, [float(np.sqrt(np.mean(a * a))) for a in z]))
            allz += [a for a in z if a.size >= 2]
    report.lines = sum(len(s.marks[pid]) for s in _robust_sets(trial, robust) for pid in s.marks)
    if allz:
        report.scale = robust_scale(np.concatenate(allz))
    cut = robust.cut_sigmas * report.scale
    for s, pid, rms in tested:
        drop = [k for k, r in enumerate(rms) if r > cut]
        if drop:
            drop_lines(s, pid, drop, report)
    return trial, report, _drop_thin_sets(trial, robust, report)


def drop_lines(shape, pid: str, indices, report: RobustReport) -> None:
    """Drop lines `indices` (from 0) of `shape` in photo `pid`, renumbering its `mark_cov_px2` entries."""
    old = shape.marks[pid]
    keep = [i for i in range(len(old)) if i not in set(indices)]
    shape.marks[pid] = [old[i] for i in keep]
    covs = shape.extra.get(MARK_COV_FIELD)
    if covs is not None and pid in covs:
        cov = covs[pid]
        covs[pid] = {f"{ni}.{pj + 1}": cov[f"{oi + 1}.{pj + 1}"] for ni, oi in enumerate(keep, start=1)
                     for pj in range(len(old[oi])) if f"{oi + 1}.{pj + 1}" in cov}
    original = _original_numbers(report, shape.id, pid, len(old))
    report.dropped.setdefault(shape.id, {}).setdefault(pid, []).extend(original[i] for i in indices)
    report.dropped[shape.id][pid].sort()


def _original_numbers(report: RobustReport, sid: str, pid: str, now: int) -> list[int]:
    """The file's line numbers (from 1) of the `now` lines left after what the report already dropped."""
    gone = set(report.dropped.get(sid, {}).get(pid, []))
    return [n for n in range(1, now + len(gone) + 1) if n not in gone]


def _drop_thin_sets(project, robust, report) -> list[str]:
    """Robust-source sets left with fewer than MIN_SET_LINES lines in a photo leave it (a warning each)."""
    warnings = []
    for s in _robust_sets(project, robust):
        for pid in [p for p, lines in s.marks.items() if len(lines) < MIN_SET_LINES]:
            drop_lines(s, pid, range(len(s.marks[pid])), report)
            del s.marks[pid]
            s.extra.get(MARK_COV_FIELD, {}).pop(pid, None)
            warnings.append(f"detected set {s.id!r} in photo {pid!r}: too few of its lines fit one direction; "
                            "it was left out")
    project.shapes = [s for s in project.shapes if s.kind != "lines" or s.marks]
    return warnings


def drop_named(project, error, robust: Robust, report: RobustReport) -> bool:
    """Drop the robust-source line or set that refusal `error` names; False when it names none (hand marks,
    priors: the refusal stands)."""
    text = str(error)
    if isinstance(error, NoSolutionError):
        m = _NAMED_POINT.search(text)
        if m is None:
            return False
        s = next((s for s in _robust_sets(project, robust) if s.id == m.group(2)), None)
        line, pid = int(m.group(1)) - 1, m.group(3)
        if s is None or pid not in s.marks or line >= len(s.marks[pid]):
            return False
        drop_lines(s, pid, [line], report)
        _drop_thin_sets(project, robust, report)
        return True
    if isinstance(error, UnderdeterminedError):
        named = [s for s in _robust_sets(project, robust) if f"'{s.id}'" in text]
        if not named:
            return False
        for pid in list(named[0].marks):
            drop_lines(named[0], pid, range(len(named[0].marks[pid])), report)
        project.shapes = [s for s in project.shapes if s is not named[0]]
        return True
    return False


def solve_robust(project, robust: Robust, solve_once):
    """`solve_once(project) -> Result` on `project`'s inliers, refusals over robust-source marks worked round;
    the result's `robust` is the report and its fu/fv std carry the scene's direction error."""
    trial, report, warnings = inlier_test(project, robust)
    for attempt in range(MAX_RETRIES + 1):
        try:
            result = solve_once(trial)
            break
        except (NoSolutionError, UnderdeterminedError) as e:
            if attempt == MAX_RETRIES or not drop_named(trial, e, robust, report):
                raise
    result.warnings[:0] = warnings
    result.robust = report
    add_direction_noise(trial, result, robust)
    return result


def axis_sets(project, pid, shapes=None, variance_scale: float = 1.0, absent: float = 1.0):
    """{axis: (lines, variances across px^2)} of the photo's lines sets along a world axis (of `shapes`, default
    every shape of `project`), each variance `set_across_variances`' (`absent` where a point has no covariance)
    times `variance_scale`. Sets of one axis (a hand-marked one beside a detected one) are one axis's lines: the
    scene's direction error is the axis's, shared by them all."""
    out = {}
    for s in project.shapes if shapes is None else shapes:
        if s.kind == "lines" and s.direction in ("x", "y", "z") and pid in s.marks and s.marks[pid]:
            lines = [np.asarray(line, float) for line in s.marks[pid]]
            var = set_across_variances(lines, s.extra.get(MARK_COV_FIELD, {}).get(pid, {}), absent=absent)
            have_lines, have_var = out.get(s.direction, ([], []))
            out[s.direction] = (have_lines + lines, have_var + [v * variance_scale for v in var])
    return {axis: sets for axis, sets in out.items() if len(sets[0]) >= 2}


def add_direction_noise(project, result, robust) -> None:
    """Add to each photo's std of fu (and fv) the focal variance the scene's direction error gives
    (`direction_noise.focal_std`); photos sharing a body average their independent scene errors."""
    bodies = {b.id: b for b in project.cameras}
    extra_by_body: dict = {}
    for p in project.photos:
        ph = result.photos.get(p.id)
        sets = axis_sets(project, p.id, _robust_sets(project, robust))
        if ph is None or len(sets) < 2:
            continue
        body = bodies.get(p.camera)
        pp_free = body is None or body.principal_point is None
        extra, _, _ = focal_std(sets, ph.K, ph.R, pp_free=pp_free)
        extra_by_body.setdefault(p.camera, []).append((p.id, extra))
    for items in extra_by_body.values():
        comb = combine_photos([e for _, e in items])
        for pid, _ in items:
            std = result.photos[pid].std
            for key in ("fu", "fv"):
                if std.get(key) is not None:
                    std[key] = float(np.hypot(std[key], np.sqrt(comb)))
