"""Texture baking into one atlas image per object (numpy only).

Baking (:func:`atlas_layout`, :func:`bake_atlas`)
-------------------------------------------------
For export, each object gets one square image and ordinary UVs: every face
is laid flat (its own plane, true proportions, one scale for the whole
object) in a cell of a shelf-packed atlas. The UVs are an affine image of the
planar face, so however a renderer splits a quad into triangles the texture
lands where the projection put it. :func:`bake_atlas` fills each texel with
the chosen photo's colour at the texel's 3D point (bilinear, the photo's
pixel centres at half-integers, as Blender's Linear interpolation samples),
the neutral colour where the face has no photo or the point is outside it,
and the photo's colour over the neutral one by its alpha where it has one
(as the projected material mixes them: an undistorted copy's transparent
border bakes neutral, not black).

Colours (:func:`srgb_from_linear`, :func:`linear_from_srgb`)
-------------------------------------------------------------
The bake's images hold sRGB-encoded values, as photos' 8-bit files do and
the neutral colour is given. A float image (16-bit PNG, EXR) comes from
Blender in linear light: the add-on encodes it with :func:`srgb_from_linear`
before it is baked, so every format of one picture bakes the same texture.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..base.conventions import PIXEL_CENTRE
from ..base.errors import DegenerateInputError
from .meshes import Mesh, polygon_normal


#: Neutral colour (sRGB-encoded, RGBA) of faces no photo sees.
NEUTRAL_RGBA = (0.5, 0.5, 0.5, 1.0)


def srgb_from_linear(c):
    """Linear light (0..1, clipped there) to the sRGB encoding (IEC 61966-2-1's piecewise curve)."""
    c = np.clip(np.asarray(c, np.float32), 0.0, 1.0)
    return np.where(c <= 0.0031308, c * 12.92, 1.055 * np.power(c, 1 / 2.4) - 0.055).astype(np.float32)


def linear_from_srgb(c):
    """The sRGB encoding (0..1) to linear light: :func:`srgb_from_linear`'s inverse."""
    c = np.asarray(c, np.float64)
    return np.where(c <= 0.04045, c / 12.92, np.power((np.maximum(c, 0.0) + 0.055) / 1.055, 2.4))


# --------------------------------------------------------------------------- baking


@dataclass
class FaceCell:
    """Where one face lies in an object's atlas.

    A face point ``P0 + q[0] e1 + q[1] e2`` (q in the face's plane, units) is at
    atlas pixel ``origin_px + (q - q_min) * scale`` (x right, y UP, as UVs).
    """

    P0: np.ndarray
    e1: np.ndarray
    e2: np.ndarray
    q_min: np.ndarray
    q_size: np.ndarray
    origin_px: np.ndarray
    scale: float  # atlas pixels per world unit

    def uv(self, X: np.ndarray, size: int) -> np.ndarray:
        q = np.stack([(X - self.P0) @ self.e1, (X - self.P0) @ self.e2], axis=-1)
        return (self.origin_px + (q - self.q_min) * self.scale) / size

    def world(self, px: np.ndarray) -> np.ndarray:
        """3D points of atlas pixel positions (... x 2, y up)."""
        q = (np.asarray(px, float) - self.origin_px) / self.scale + self.q_min
        return self.P0 + q[..., :1] * self.e1 + q[..., 1:2] * self.e2


def _face_frame(P: np.ndarray):
    n = polygon_normal(P)
    e1 = P[1] - P[0]
    e1 = e1 - (e1 @ n) * n
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    q = np.stack([(P - P[0]) @ e1, (P - P[0]) @ e2], axis=1)
    return P[0].copy(), e1, e2, q.min(axis=0), q.max(axis=0) - q.min(axis=0)


def _shelf_pack(sizes_px: np.ndarray, size: int, margin: int):
    """Lower-left corners (px, y up) of rectangles packed in shelves, or None if they do not fit."""
    order = np.argsort(-sizes_px[:, 1], kind="stable")
    pos = np.zeros_like(sizes_px)
    x = y = float(margin)
    shelf_h = 0.0
    for i in order:
        w, h = sizes_px[i]
        if x + w + margin > size:
            x, y = float(margin), y + shelf_h + margin
            shelf_h = 0.0
        if x + w + margin > size or y + h + margin > size:
            return None
        pos[i] = (x, y)
        x += w + margin
        shelf_h = max(shelf_h, h)
    return pos


def atlas_layout(mesh: Mesh, size: int, margin_px: int = 4) -> list[FaceCell]:
    """One cell per face of ``mesh`` in a ``size`` x ``size`` atlas: true proportions, one scale
    (the largest that fits), ``margin_px`` between cells and round the edge."""
    frames = [_face_frame(mesh.face_points(f)) for f in range(len(mesh.faces))]
    dims = np.array([fr[4] for fr in frames], float)
    dims = np.maximum(dims, 1e-12)
    lo, hi = 0.0, size / max(dims.max(), 1e-12)
    best = None
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        pos = _shelf_pack(dims * mid, size, margin_px)
        if pos is None:
            hi = mid
        else:
            lo, best = mid, pos
    if best is None:  # more faces than pixels
        raise DegenerateInputError(f"{mesh.id}: its faces do not fit a {size}x{size} texture: use a larger bake size")
    return [FaceCell(P0, e1, e2, qmin, qsize, best[i], lo) for i, (P0, e1, e2, qmin, qsize) in enumerate(frames)]


def face_uvs(mesh: Mesh, cells: list[FaceCell], size: int) -> list[np.ndarray]:
    """Per face, the UV (k x 2) of each of its corners, in face order."""
    return [cells[f].uv(mesh.face_points(f), size) for f in range(len(mesh.faces))]


def sample_bilinear(image: np.ndarray, uv_px: np.ndarray, fill) -> np.ndarray:
    """Colours of ``image`` (H x W x C, row 0 at the top) at pixel positions ``uv_px`` (N x 2,
    project convention), bilinear between pixel centres, clamped at the edge inside the
    image; ``fill`` outside ``[0, W] x [0, H]`` or at non-finite positions."""
    img = np.asarray(image)
    H, W = img.shape[:2]
    uv = np.asarray(uv_px, float).reshape(-1, 2)
    out = np.empty((len(uv), img.shape[2]), float)
    out[:] = np.asarray(fill, float)[: img.shape[2]]
    ok = np.all(np.isfinite(uv), axis=1) & (uv[:, 0] >= 0) & (uv[:, 0] <= W) & (uv[:, 1] >= 0) & (uv[:, 1] <= H)
    if not ok.any():
        return out
    x = np.clip(uv[ok, 0] - PIXEL_CENTRE, 0, W - 1)  # in pixel indices: pixel i's centre is at i + 1/2
    y = np.clip(uv[ok, 1] - PIXEL_CENTRE, 0, H - 1)
    x0 = np.minimum(np.floor(x).astype(int), W - 2) if W > 1 else np.zeros(len(x), int)
    y0 = np.minimum(np.floor(y).astype(int), H - 2) if H > 1 else np.zeros(len(y), int)
    fx = (x - x0)[:, None] if W > 1 else np.zeros((len(x), 1))
    fy = (y - y0)[:, None] if H > 1 else np.zeros((len(y), 1))
    x1 = np.minimum(x0 + 1, W - 1)
    y1 = np.minimum(y0 + 1, H - 1)
    c = (img[y0, x0] * (1 - fx) * (1 - fy) + img[y0, x1] * fx * (1 - fy)
         + img[y1, x0] * (1 - fx) * fy + img[y1, x1] * fx * fy)
    out[ok] = c
    return out


def premultiplied_rgba(image) -> np.ndarray:
    """A grey, grey + alpha, RGB or RGBA image (H x W x C, straight alpha) as RGBA float32 with its colour
    multiplied by its alpha (opaque where it has none): what bilinear sampling must blend, or a transparent
    pixel's colour (black past an undistorted copy's edge) would darken its neighbours' edge."""
    img = np.asarray(image, np.float32)
    c = img.shape[2]
    rgb = np.repeat(img[..., :1], 3, axis=2) if c <= 2 else img[..., :3]
    if c not in (2, 4):
        return np.concatenate([rgb, np.ones(img.shape[:2] + (1,), np.float32)], axis=2)
    alpha = img[..., c - 1:c]
    return np.concatenate([rgb * alpha, alpha], axis=2)


def bake_atlas(mesh: Mesh, cells: list[FaceCell], size: int, face_photos, views, images,
               neutral=NEUTRAL_RGBA, margin_px: int = 4) -> np.ndarray:
    """The object's atlas (size x size x 4 float32, row 0 at the TOP, values as the photos' pixels; opaque).

    ``face_photos``: per face, the photo id or None; ``views``: {id: View};
    ``images``: {id: H x W x C array, row 0 at the top: grey, grey and alpha,
    RGB or RGBA with straight (not premultiplied) alpha}. Each face fills its
    cell grown by half the margin (texture filtering near a seam reads the
    face's own colours); a photo's alpha mixes its colour with the neutral one.
    """
    atlas = np.empty((size, size, 4), np.float32)  # float32: a 16384^2 atlas is 4 GiB so, 8 in doubles
    fill = np.asarray(neutral, float)
    atlas[:] = fill
    grow = margin_px / 2.0
    premultiplied = {}  # photo id -> its pixels as bilinear sampling blends them, made once
    for f, cell in enumerate(cells):
        pid = face_photos[f]
        x0 = int(np.floor(cell.origin_px[0] - grow))
        y0 = int(np.floor(cell.origin_px[1] - grow))
        x1 = int(np.ceil(cell.origin_px[0] + cell.q_size[0] * cell.scale + grow))
        y1 = int(np.ceil(cell.origin_px[1] + cell.q_size[1] * cell.scale + grow))
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, size), min(y1, size)
        if x1 <= x0 or y1 <= y0 or pid is None or pid not in images:
            continue
        xs, ys = np.meshgrid(np.arange(x0, x1) + PIXEL_CENTRE, np.arange(y0, y1) + PIXEL_CENTRE)  # atlas pixel centres
        X = cell.world(np.stack([xs, ys], axis=-1).reshape(-1, 2))
        uv, z = views[pid].project(X)
        uv = np.where((z > 1e-9)[:, None], uv, np.nan)
        if pid not in premultiplied:
            premultiplied[pid] = premultiplied_rgba(images[pid])
        col = sample_bilinear(premultiplied[pid], uv, (0.0, 0.0, 0.0, 0.0))  # outside the photo: transparent
        col[:, :3] += fill[:3] * (1.0 - col[:, 3:4])  # over the neutral colour, as the projected material mixes
        col[:, 3] = 1.0
        block = col.reshape(y1 - y0, x1 - x0, 4)
        # atlas rows: y up -> row index size - 1 - y
        atlas[size - y1:size - y0, x0:x1] = block[::-1]
    return atlas
