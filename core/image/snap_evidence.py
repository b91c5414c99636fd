"""How far a photo's snapped lines can be trusted, from the project's own evidence (``trapeze snap``).

A line's snap (core.image.snap.snap_line_points) says how sharply the photo places
its edge: often to a tenth of a pixel. In the solve its points count for more
than that: how well the line agrees with the camera model (a lens's bend, a
wall not quite straight) and with the other marks, which may have been on
their edges already. Two things in a project show it.

How far the snap moved the marks: the clicks' own error (:func:`click_scale`).
A snapped point is weighed against a click as their errors compare, the
click's being its move plus the error every line of a real photo has about
the camera model (core.image.snap.LINE_MODEL_SIGMA_PX); marks that were on their
edges already are not outweighed by their snaps.

The vanishing points (:func:`line_evidence`): the lines of one set in one
photo are images of parallel lines, so they meet in one point (possibly at
infinity), and how far their points lie from the best such pencil of lines
is the lines' own scatter in the solve's terms. For each photo whose camera
has no lens distortion (a lens bends the lines and they meet nowhere), over
the lines of every set that snapped whole, the scatter before and after the
snap are compared:

- unless the snap at least divides the scatter's variance by
  EVIDENCE_MIN_GAIN with confidence EVIDENCE_LEVEL (an F-test), the lines
  stay as marked, with a note: the marks were on their edges already, or the
  lines' scatter is the scene's, not the marks', and the snap would change the
  answer by about as much as it improves it;
- else the snapped points' variances across are at least what the scatter
  supports: the scatter after the snap (their claims scaled up to it) and
  sigma0^2 times the ratio of the scatters (the solver weighs a click by
  sigma0), each at its bound of confidence EVIDENCE_LEVEL (a ratio from a few
  lines says little, and weighs little).

With too few lines for the vanishing points (fewer than EVIDENCE_MIN_DOF
residual degrees of freedom: two or three lines a set), the moves alone weigh
the snaps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.optimize
import scipy.stats

from .snap import LINE_MODEL_SIGMA_PX

#: The fewest residual degrees of freedom (points less one a line, less two a vanishing point) of a photo's
#: snapped lines that the comparison of their scatters needs.
EVIDENCE_MIN_DOF = 5
#: The confidence of every bound the evidence gives (one-sided).
EVIDENCE_LEVEL = 0.99
#: A snap is applied only when it divides the lines' scatter (variance) by at least this, with that confidence.
EVIDENCE_MIN_GAIN = 2.0


@dataclass(frozen=True)
class LineEvidence:
    """The scatter (px^2 a residual degree of freedom) of a photo's snapped lines about their vanishing points,
    before and after the snap, and its degrees of freedom."""

    before: float
    after: float
    dof: int

    @property
    def ratio_bound(self) -> float:
        """The upper bound (at EVIDENCE_LEVEL) of the ratio of the scatters' variances, after over before."""
        return self.after / max(self.before, 1e-300) * scipy.stats.f.ppf(EVIDENCE_LEVEL, self.dof, self.dof)

    @property
    def improved(self) -> bool:
        """Whether the snap clearly lowers the scatter (see the module)."""
        return self.ratio_bound * EVIDENCE_MIN_GAIN < 1.0

    def variance_across(self, claimed: float, mean_claimed: float, sigma0: float) -> float:
        """A snapped point's variance across its edge (px^2) given what the image claimed for it (`claimed`; the
        mean over the lines: `mean_claimed`): never below what the scatter supports (see the module)."""
        after = self.after * self.dof / scipy.stats.chi2.ppf(1.0 - EVIDENCE_LEVEL, self.dof)
        return max(claimed * max(1.0, after / max(mean_claimed, 1e-300)), sigma0 * sigma0 * self.ratio_bound)


def click_scale(moves_sq, sigma0: float) -> float:
    """The factor on a photo's snapped line points' claimed variances that weighs them against its clicks no more
    than the evidence supports (see the module): sigma0^2 over the clicks' error, from the squared moves across
    `moves_sq` (its lower bound at EVIDENCE_LEVEL) and LINE_MODEL_SIGMA_PX, when that is smaller. York Urban's
    labelled segments (0.3 px from their edges on average) are thus not outweighed by their snaps; clicks a
    pixel or more off are, by as much as the snaps' own claims say (factor 1)."""
    n = len(moves_sq)
    clicks = float(np.sum(moves_sq)) / scipy.stats.chi2.ppf(EVIDENCE_LEVEL, n)
    return max(1.0, sigma0 * sigma0 / (clicks + LINE_MODEL_SIGMA_PX**2))


def line_evidence(sets_before: list[list[np.ndarray]], sets_after: list[list[np.ndarray]]) -> LineEvidence | None:
    """The scatter of the lines of each set (a list of (n, 2) point arrays per set, the same lines before and after
    the snap) about the set's vanishing point, pooled over the sets; None with too few degrees of freedom."""
    rss_before = rss_after = 0.0
    dof = 0
    for before, after in zip(sets_before, sets_after):
        if len(before) < 3:  # two lines always meet: no scatter to see
            continue
        dof += sum(len(p) for p in before) - len(before) - 2
        rss_before += concurrency_rss(before)
        rss_after += concurrency_rss(after)
    if dof < EVIDENCE_MIN_DOF:
        return None
    return LineEvidence(before=rss_before / dof, after=rss_after / dof, dof=dof)


def concurrency_rss(lines: list[np.ndarray]) -> float:
    """The least sum of squared distances (px^2) of the lines' points from a pencil of lines through one point.

    The point v (homogeneous, so at infinity too) is the least-squares common point of the lines (core.solving.lines's
    algebraic start), refined over the sphere of directions; for a given v each line's best line through it is
    the smaller generalized eigenvalue of its points' scatter (closed form, :func:`_rss_through`).
    """
    pts = np.vstack(lines)
    centre = pts.mean(0)
    scale = float(np.ptp(pts, axis=0).max()) or 1.0
    counts = np.array([len(p) for p in lines])
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    homogeneous = np.column_stack([(pts - centre) / scale, np.ones(len(pts))])
    own = np.array([np.linalg.svd(homogeneous[a:a + c])[2][-1] for a, c in zip(starts, counts)])
    own /= np.hypot(own[:, 0], own[:, 1])[:, None]
    v0 = np.linalg.svd(own)[2][-1]
    e1, e2 = _perpendicular_basis(v0)
    best = scipy.optimize.minimize(lambda x: _rss_through(v0 + x[0] * e1 + x[1] * e2, homogeneous, starts),
                                   np.zeros(2), method="Nelder-Mead",
                                   options={"xatol": 1e-10, "fatol": 1e-16, "maxiter": 2000})
    return float(best.fun) * scale * scale


def _perpendicular_basis(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors orthogonal to v and to each other."""
    v = v / np.linalg.norm(v)
    a = np.array([1.0, 0.0, 0.0]) if abs(v[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(v, a)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(v, e1)


def _rss_through(v: np.ndarray, homogeneous: np.ndarray, starts: np.ndarray) -> float:
    """Sum over the lines (their points' rows of `homogeneous` from each of `starts`) of the least sum of squared
    distances of their points from a line through v.

    The lines through v are l = U (cos a, sin a), U a basis of v's orthogonal complement, and a point's distance
    is (l . p) / |l_xy|: each line's least is the smaller root of det(A - x B) = 0, A its points' scatter in that
    basis, B that of |l_xy|^2 (singular when v is at infinity: the line at infinity is no line of the photo), in
    the form 2 det A / (q + sqrt(q^2 - 4 det A det B)) that holds for both."""
    U = np.column_stack(_perpendicular_basis(v))
    Q = homogeneous @ U
    A = np.add.reduceat(Q[:, :, None] * Q[:, None, :], starts, axis=0)
    B = U[:2].T @ U[:2]
    det_a = A[:, 0, 0] * A[:, 1, 1] - A[:, 0, 1] ** 2
    det_b = B[0, 0] * B[1, 1] - B[0, 1] ** 2
    q = A[:, 0, 0] * B[1, 1] + A[:, 1, 1] * B[0, 0] - 2.0 * A[:, 0, 1] * B[0, 1]
    root = np.sqrt(np.maximum(q * q - 4.0 * det_a * det_b, 0.0))
    return float((2.0 * np.maximum(det_a, 0.0) / np.maximum(q + root, 1e-300)).sum())
