"""An undistorted copy of a photo: the image an ideal pinhole camera with the same K and size would take.

Blender's camera cannot distort, so a scene built from a solve with lens
distortion shows undistorted copies of its photos. For each output pixel
centre (the project's convention, :mod:`trapeze.core.base.conventions`: centre of
the top-left pixel at (0.5, 0.5)), its normalised coordinates are distorted
(:func:`trapeze.core.camera.distortion.distort`, no iteration needed: that is the
cheap direction) and the photo is sampled there.

Sampling is scipy.ndimage's spline interpolation, cubic by default: after the
B-spline prefilter the cubic spline interpolates the pixels, and its error
on smooth content is O(h^4 f'''') against O(h^2 f'') for bilinear sampling,
so fine texture keeps its sharpness instead of being blurred by up to half a
pixel; ``order=1`` (bilinear, what cv2.undistort does) is there for speed.
The photo is extended by reflection about its border (``mode="reflect"``,
symmetric about the image's edge at 0 and W), which the spline prefilter
handles exactly, so pixels within half a pixel of the border are sampled
without a seam.

Output pixels whose source lies outside the photo ([0, W] x [0, H]) or beyond
the distortion's fold (where two output pixels would show one photo pixel)
are zero in every channel: black for grey and RGB images, transparent black
for images with alpha (grey+alpha, RGBA).
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from ..base.conventions import PIXEL_CENTRE
from ..camera.distortion import distort, fold_radius, normalised_to_pixels, pixels_to_normalised
from ..base.errors import TrapezeError


def source_coordinates(K: np.ndarray, size: tuple[int, int], k1: float, k2: float) -> tuple[np.ndarray, np.ndarray]:
    """Where each pixel centre of the undistorted W x H image lies in the photo.

    Returns ``(uv_d, valid)``: ``uv_d`` (H, W, 2) photo pixels (u, v) in the
    project's convention, ``valid`` (H, W) True where that point is inside the
    photo and before the distortion's fold.
    """
    w, h = int(size[0]), int(size[1])
    u, v = np.meshgrid(np.arange(w) + PIXEL_CENTRE, np.arange(h) + PIXEL_CENTRE)
    xy = pixels_to_normalised(np.stack([u, v], axis=-1), K)
    uv_d = normalised_to_pixels(distort(xy, k1, k2), K)
    before_fold = np.sum(xy * xy, axis=-1) < fold_radius(k1, k2) ** 2
    inside = (uv_d[..., 0] >= 0) & (uv_d[..., 0] <= w) & (uv_d[..., 1] >= 0) & (uv_d[..., 1] <= h)
    return uv_d, before_fold & inside


def undistort_image(image: np.ndarray, K: np.ndarray, k1: float, k2: float, *, order: int = 3) -> np.ndarray:
    """The photo `image` (H x W, or H x W x C with C = 1..4) as a pinhole camera with the same K would see it.

    `K` is the camera matrix in the project's pixel convention, for this
    image's size; k1, k2 the radial distortion (:mod:`trapeze.core.camera.distortion`).
    The result has the same shape and dtype. Integer images are rounded and
    clipped to their type's range (the cubic spline overshoots a little at
    sharp edges); float images keep the spline's values.
    """
    image = np.asarray(image)
    if image.ndim not in (2, 3) or (image.ndim == 3 and not 1 <= image.shape[2] <= 4) or min(image.shape[:2]) < 1:
        raise TrapezeError(f"an image to undistort must be H x W or H x W x 1..4 pixels, not {image.shape}")
    if not (np.issubdtype(image.dtype, np.unsignedinteger) or np.issubdtype(image.dtype, np.floating)):
        raise TrapezeError(f"an image to undistort must hold unsigned integers or floats, not {image.dtype}")
    if order not in (1, 3):
        raise ValueError(f"order must be 1 (bilinear) or 3 (cubic spline), not {order!r}")
    h, w = image.shape[:2]
    uv_d, valid = source_coordinates(K, (w, h), k1, k2)
    # Array indices count pixel centres from 0: index = pixel coordinate - PIXEL_CENTRE.
    rows_cols = np.stack([uv_d[..., 1] - PIXEL_CENTRE, uv_d[..., 0] - PIXEL_CENTRE])
    channels = image.reshape(h, w, -1)
    out = np.empty(channels.shape, np.float64)
    for c in range(channels.shape[2]):
        out[..., c] = ndimage.map_coordinates(
            channels[..., c].astype(np.float64), rows_cols, order=order, mode="reflect", prefilter=True
        )
    out[~valid] = 0.0
    if np.issubdtype(image.dtype, np.unsignedinteger):
        out = np.clip(np.rint(out), 0, np.iinfo(image.dtype).max)
    return out.astype(image.dtype).reshape(image.shape)
