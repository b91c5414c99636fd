"""Marks weighted by their own covariance (a shape's ``mark_cov_px2``, written by snapping).

The choice (docs/project-format.md, ``mark_cov_px2``): a snapped mark's
covariance C (px^2) is relative to the project's a-priori marking noise
sigma0 (``marking_sigma_px``, 1 px when absent), with one common scale for
every mark. A clicked mark, with no covariance, has sigma0^2 I; a snapped
one C. Each residual r is whitened to ``W r`` with ``W = sigma0 L^-1``
(C = L L^T), so that it reads as "pixels of a clicked mark": a clicked
mark's residual is unchanged, a snapped mark known to 0.1 px at sigma0 = 1
counts ten times. The solver's marking noise sigma (pooled from the whitened
residuals with the prior, core.solving.solver.marking_sigma) is then the noise of a
clicked mark, and a snapped mark's noise is ``sigma / sigma0`` times its C:
when clicks scatter more than sigma0 says, every mark's std grows with them.

A point's (kind "point") mark, labelled "P", is whitened as a corner's
(core.solving.points: ``PointTerms.mark_W``, its rows and its own Jacobian columns).
A line's point has one residual, its distance across the line, so only its
covariance across counts: its weight is ``sigma0 / sqrt(n^T C n)`` along the
line's normal n.

A project without the field gives no weights at all (every function returns
None): its solve is what it always was, to the last bit.
"""

from __future__ import annotations

import numpy as np

from ..base.conventions import MARK_COV_FIELD
from ..model.project_model import DEFAULT_MARKING_SIGMA_PX


def scale_px(project) -> float:
    """sigma0: the a-priori marking noise of a clicked mark (px), the unit every covariance is whitened to."""
    prior = getattr(project, "marking_sigma_px", None)
    return DEFAULT_MARKING_SIGMA_PX if prior is None else float(prior)


def covariances(shape, photo_id: str) -> dict:
    """label -> 2 x 2 covariance (px^2) of the shape's snapped marks in one photo (empty when none)."""
    entries = shape.extra.get(MARK_COV_FIELD, {}).get(photo_id, {}) if shape.extra else {}
    return {lab: np.array([[c[0], c[1]], [c[1], c[2]]], float) for lab, c in entries.items()}


def whitener(cov: np.ndarray, sigma0: float) -> np.ndarray:
    """W = sigma0 L^-1 with cov = L L^T: ``W r`` has covariance sigma0^2 I when r has covariance cov."""
    return sigma0 * np.linalg.inv(np.linalg.cholesky(cov))


def corner_whiteners(shape, photo_id: str, labels, sigma0: float) -> np.ndarray | None:
    """(n, 2, 2) whitening matrices of a shape's marks in a photo (I for a mark without covariance), or None when
    none of them has one."""
    covs = covariances(shape, photo_id)
    if not any(lab in covs for lab in labels):
        return None
    W = np.tile(np.eye(2), (len(labels), 1, 1))
    for k, lab in enumerate(labels):
        if lab in covs:
            W[k] = whitener(covs[lab], sigma0)
    return W


def line_weight(cov: np.ndarray, normal, sigma0: float) -> float:
    """The weight of a line point's distance across the line (unit `normal`): sigma0 / its std across."""
    n = np.asarray(normal, float)
    return sigma0 / float(np.sqrt(n @ cov @ n))


def line_weights(shape, photo_id: str, labels, normals, sigma0: float) -> np.ndarray | None:
    """(n,) weights of a lines set's points in a photo (1 without covariance; `normals` (n, 2): each point's line's
    unit normal), or None when none of them has a covariance."""
    covs = covariances(shape, photo_id)
    if not any(lab in covs for lab in labels):
        return None
    return np.array([line_weight(covs[lab], n, sigma0) if lab in covs else 1.0 for lab, n in zip(labels, normals)])


def whitened(kind: str, cov: np.ndarray | None, residual, sigma0: float) -> np.ndarray:
    """One mark's residual (px, as results report it) in units of a clicked mark's: what the fit is judged by.

    `cov`: the mark's covariance (None: a clicked mark, unchanged). A line point's (`kind` "lines") residual
    lies along its line's normal, the direction its weight is taken along.
    """
    r = np.asarray(residual, float)
    if cov is None:
        return r
    if kind == "lines":
        d = float(np.hypot(*r))
        return r if d == 0.0 else r * line_weight(cov, r / d, sigma0)
    return whitener(cov, sigma0) @ r
