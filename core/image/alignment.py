"""How far, in pixels, a render's texture sits from the photo it should reproduce: blind to exposure.

A mean absolute difference between a render and its photo mixes two things:
geometry (a texture drawn in the wrong place) and photometry (the texture
comes from another photo, taken with another exposure, under light that falls
differently on the scene). Only the first says whether a build lines up. This
module measures it alone: the image is cut into square tiles, and in every
tile with texture in two directions (a corner, not a bare edge: an edge only
fixes the shift across it) the photo's shift against the render is estimated
together with a gain and an offset of that tile's brightness, so a texture
that is darker, brighter or lower in contrast than the photo is still located.

Method, per tile (all tiles at once, vectorised):

1. Integer shift: the peak of the zero-mean normalised cross-correlation
   (ZNCC) of the render's tile with the photo over a search window of
   ``+-search_px``. ZNCC is invariant to a gain and an offset by construction,
   and an exhaustive search cannot converge to a wrong local minimum, which a
   gradient method started at zero does once the shift exceeds the texture's
   scale (the chessboard's squares).
2. Sub-pixel shift: Gauss-Newton (Lucas-Kanade) on ``photo(x + d) = g render(x) + o``
   for the shift d, gain g and offset o of the tile, the photo sampled by cubic
   splines. Fitting a parabola to the ZNCC peak instead would be simpler but is
   biased towards whole pixels (by up to about 0.1 px for sharp texture);
   Lucas-Kanade's fixed point is the least-squares shift, unbiased up to the
   interpolation, and its precision is the Cramér-Rao bound of the tile
   ``noise / sqrt(smallest eigenvalue of the structure tensor)``.

A tile is kept when its structure tensor's smaller eigenvalue reaches
``min_gradient**2`` per pixel and ``min_isotropy`` times the larger one
(texture in both directions, not an edge over faint shading), its integer peak is
not on the search window's border (the true peak may lie beyond it) and the
final correlation reaches ``min_correlation`` (the tile shows the same thing
in both images, not an occluder or a different face).

Shifts are ``d = (du, dv)`` in pixels, the photo's content relative to the
render's: ``photo(u + du, v + dv) ~ render(u, v)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

#: Tile side in pixels: large enough to hold a corner of a typical texture, small enough that a smoothly
#: varying misalignment (a lens residual) is about constant over it.
TILE_PX = 24
SEARCH_PX = 4
#: Smallest gradient (in image units per pixel, images in 0..1) the weaker direction of a tile must have.
MIN_GRADIENT = 0.006
#: Smallest ratio of the structure tensor's eigenvalues: below it the tile is an edge with a little noise or
#: shading across it, and the shift along the edge follows the shading rather than the texture.
MIN_ISOTROPY = 0.1
MIN_CORRELATION = 0.6
ITERATIONS = 12


@dataclass
class Alignment:
    """Per-tile shifts and their summary; ``tiles == 0`` when no tile had texture enough (then NaNs)."""

    centres: np.ndarray  # (N, 2) tile centres (u, v) in pixels, pixel centres at +0.5
    shifts: np.ndarray  # (N, 2) (du, dv) in pixels, photo relative to render
    correlation: np.ndarray  # (N,) ZNCC after alignment
    median_px: float  # median |shift|
    p95_px: float  # 95th percentile of |shift|
    tiles: int


def _grey(a: np.ndarray) -> np.ndarray:
    a = np.asarray(a, float)
    return a.mean(axis=2) if a.ndim == 3 else a


def _zncc(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """ZNCC of stacks of tiles (N, T, T) -> (N,); 0 where either tile is flat."""
    x = x - x.mean(axis=(1, 2), keepdims=True)
    y = y - y.mean(axis=(1, 2), keepdims=True)
    den = np.sqrt((x * x).sum(axis=(1, 2)) * (y * y).sum(axis=(1, 2)))
    num = (x * y).sum(axis=(1, 2))
    return np.divide(num, den, out=np.zeros_like(num), where=den > 0)


def measure_alignment(render: np.ndarray, photo: np.ndarray, mask: np.ndarray, *, tile_px: int = TILE_PX,
                      search_px: int = SEARCH_PX, min_gradient: float = MIN_GRADIENT,
                      min_isotropy: float = MIN_ISOTROPY, min_correlation: float = MIN_CORRELATION) -> Alignment:
    """The photo's shift against the render in each textured tile that lies wholly inside ``mask``.

    ``render`` and ``photo``: (H, W) or (H, W, C) images of one scale (colour is averaged to grey);
    ``mask``: (H, W) bool, where the render shows something to compare (erode it at silhouettes first).
    """
    R, P = _grey(render), _grey(photo)
    if R.shape != P.shape or R.shape != np.shape(mask):
        raise ValueError(f"render {R.shape}, photo {P.shape} and mask {np.shape(mask)} must be the same size")
    H, W = R.shape
    T, S = int(tile_px), int(search_px)
    mask = np.asarray(mask, bool)
    # Tile origins on a grid; a tile needs its whole area in the mask, and its search window inside the image.
    ys, xs = np.meshgrid(np.arange(S, H - T - S + 1, T), np.arange(S, W - T - S + 1, T), indexing="ij")
    ys, xs = ys.ravel(), xs.ravel()
    integral = np.pad(mask.astype(np.int64).cumsum(0).cumsum(1), ((1, 0), (1, 0)))
    count = integral[ys + T, xs + T] - integral[ys, xs + T] - integral[ys + T, xs] + integral[ys, xs]
    keep = count == T * T
    ys, xs = ys[keep], xs[keep]
    dy, dx = np.mgrid[0:T, 0:T]
    rows, cols = ys[:, None, None] + dy, xs[:, None, None] + dx  # (N, T, T) pixel indices of each tile
    r_tiles = R[rows, cols]
    # Texture in two directions: the smaller eigenvalue of the mean structure tensor.
    gy, gx = np.gradient(R)
    jxx, jyy, jxy = ((g[rows, cols]).mean(axis=(1, 2)) for g in (gx * gx, gy * gy, gx * gy))
    half_gap = np.sqrt(0.25 * (jxx - jyy) ** 2 + jxy**2)
    lam_min, lam_max = 0.5 * (jxx + jyy) - half_gap, 0.5 * (jxx + jyy) + half_gap
    keep = (lam_min >= min_gradient**2) & (lam_min >= min_isotropy * lam_max)
    ys, xs, rows, cols, r_tiles = ys[keep], xs[keep], rows[keep], cols[keep], r_tiles[keep]
    empty = Alignment(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), float("nan"), float("nan"), 0)
    if len(ys) == 0:
        return empty
    # 1. integer shift: exhaustive ZNCC over the window
    best = np.full(len(ys), -np.inf)
    shift = np.zeros((len(ys), 2), int)  # (du, dv)
    for sv in range(-S, S + 1):
        for su in range(-S, S + 1):
            c = _zncc(r_tiles, P[rows + sv, cols + su])
            better = c > best
            best[better] = c[better]
            shift[better] = (su, sv)
    interior = np.all(np.abs(shift) < S, axis=1)
    # 2. sub-pixel: Gauss-Newton on photo(x + d) = g render(x) + o, the photo by cubic splines
    coeffs = ndimage.spline_filter(P, order=3)
    grad_v, grad_u = np.gradient(P)
    cu_grad, cv_grad = ndimage.spline_filter(grad_u, order=3), ndimage.spline_filter(grad_v, order=3)
    d = shift.astype(float)
    u0, v0 = cols.astype(float), rows.astype(float)
    ones = np.ones_like(r_tiles)

    def sample(c, du, dv):
        coords = np.stack([v0 + dv[:, None, None], u0 + du[:, None, None]])
        return ndimage.map_coordinates(c, coords.reshape(2, -1), order=3, prefilter=False, mode="nearest").reshape(
            r_tiles.shape)

    for _ in range(ITERATIONS):
        p = sample(coeffs, d[:, 0], d[:, 1])
        pu, pv = sample(cu_grad, d[:, 0], d[:, 1]), sample(cv_grad, d[:, 0], d[:, 1])
        J = np.stack([pu, pv, -r_tiles, -ones], axis=-1).reshape(len(ys), -1, 4)
        # residual at the best gain and offset for this shift (solved jointly below)
        A = np.stack([r_tiles, ones], axis=-1).reshape(len(ys), -1, 2)
        # Stacked right-hand sides as (n, m, 1): NumPy 2 reads an (n, m) b as a stack of matrices, not vectors.
        go = np.linalg.solve(np.einsum("nki,nkj->nij", A, A) + 1e-12 * np.eye(2),
                             np.einsum("nki,nk->ni", A, p.reshape(len(ys), -1))[..., None])[..., 0]
        e = p.reshape(len(ys), -1) - np.einsum("nki,ni->nk", A, go)
        JtJ = np.einsum("nki,nkj->nij", J, J) + 1e-12 * np.eye(4)
        step = np.linalg.solve(JtJ, -np.einsum("nki,nk->ni", J, e)[..., None])[..., 0]
        # a step of more than a pixel means the linearisation has left its range: clip it
        d += np.clip(step[:, :2], -1.0, 1.0)
        if np.abs(step[:, :2]).max() < 1e-4:
            break
    corr = _zncc(r_tiles, sample(coeffs, d[:, 0], d[:, 1]))
    keep = interior & (corr >= min_correlation) & np.all(np.abs(d - shift) <= 1.0, axis=1)
    if not keep.any():
        return empty
    d, corr = d[keep], corr[keep]
    centres = np.stack([xs[keep] + 0.5 * T, ys[keep] + 0.5 * T], axis=1).astype(float)
    mag = np.hypot(d[:, 0], d[:, 1])
    return Alignment(centres, d, corr, float(np.median(mag)), float(np.percentile(mag, 95)), int(keep.sum()))
