"""A photo's pixels as one grey float32 image, and a reduced copy to search on.

Colour becomes luma (Rec. 601 weights, channel by channel so that a 24 MP photo never
has a float64 copy of all its channels); any dtype in, values scaled to 0..255 so that
the detector's thresholds mean the same for 8-bit, 16-bit and float photos.
"""

from __future__ import annotations

import numpy as np

from ...base.errors import ImageRejected

LUMA = (0.299, 0.587, 0.114)
#: The smallest side the detector takes (px): below it no edge is long enough to be a line.
MIN_SIDE = 16
#: The most pixels the detector takes (100 MP): beyond, its full-resolution copy alone passes 400 MB.
MAX_PIXELS = 100_000_000


def as_grey(image) -> np.ndarray:
    """(H, W) float32 in 0..255 from an (H, W), (H, W, 1), (H, W, 3) or (H, W, 4) array of any real dtype."""
    a = np.asarray(image)
    if not (a.ndim == 2 or (a.ndim == 3 and a.shape[2] in (1, 3, 4))):
        raise ImageRejected(f"an image must be H x W or H x W x 3 (or 4) pixels, got shape {a.shape}")
    if a.shape[0] < MIN_SIDE or a.shape[1] < MIN_SIDE:
        raise ImageRejected(f"the image is {a.shape[1]} x {a.shape[0]} px: too small to hold lines "
                            f"({MIN_SIDE} px a side at least)")
    if a.shape[0] * a.shape[1] > MAX_PIXELS:
        raise ImageRejected(f"the image is {a.shape[1]} x {a.shape[0]} px ({a.shape[0] * a.shape[1] / 1e6:.0f} MP): "
                            f"over the detector's {MAX_PIXELS // 1_000_000} MP; detect on a reduced copy")
    if np.issubdtype(a.dtype, np.integer):
        scale = 255.0 / float(np.iinfo(a.dtype).max)
    elif np.issubdtype(a.dtype, np.floating):
        scale = 255.0 if float(np.nanmax(a)) <= 1.0 + 1e-6 else 1.0  # floats in 0..1 (Blender's) or 0..255
    else:
        raise ImageRejected(f"an image must hold real numbers, got {a.dtype}")
    if a.ndim == 2:
        grey = a.astype(np.float32) * np.float32(scale)
    elif a.shape[2] == 1:
        grey = a[:, :, 0].astype(np.float32) * np.float32(scale)
    else:
        grey = np.zeros(a.shape[:2], np.float32)
        for c, w in enumerate(LUMA):
            grey += a[:, :, c].astype(np.float32) * np.float32(w * scale)
    if not np.all(np.isfinite(grey)):
        raise ImageRejected("the image holds NaN or infinite values: pass finite pixel values")
    return grey


def reduce(grey: np.ndarray, max_side: int) -> tuple[np.ndarray, int]:
    """Block means of `factor` x `factor` pixels (the smallest whole factor that brings the longer side to
    `max_side` or below) and that factor. A block mean is a box filter's anti-aliasing: enough for a search
    whose edges are refined at full resolution afterwards."""
    H, W = grey.shape
    factor = max(1, int(np.ceil(max(H, W) / float(max_side))))
    if factor == 1:
        return grey, 1
    h, w = H // factor, W // factor
    small = np.zeros((h, w), np.float32)
    for i in range(factor):  # row by row of the block: never a full-size temporary
        rows = grey[i: h * factor: factor, : w * factor]
        small += rows.reshape(h, w, factor).sum(axis=2, dtype=np.float32)
    small /= np.float32(factor * factor)
    return small, factor
