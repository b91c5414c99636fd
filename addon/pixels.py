"""A Blender image's pixels as a numpy array in the colours the photo shows, and an array back into an image.

Blender hands an image's pixels as it stores them: a byte image (an 8-bit
file) in its file's encoding, sRGB for a photo, with straight alpha; a float
image (a 16-bit PNG or TIFF, an EXR) in linear light with premultiplied
alpha. Written as they come into a byte image (a baked texture, an
undistorted copy), a 16-bit photo came out darker: linear values read as
sRGB (a mean of 0.49 against the 8-bit file's 0.70). So everything the
add-on computes from a photo's pixels (the bake, the undistorted copies,
the render check, snapping) takes them one way, :func:`image_pixels`:
sRGB-encoded with straight alpha, as an 8-bit photo's file holds them, and
every format of one picture gives the same texture. Colours beyond 0..1 (an
HDR EXR) are clipped; linear colour spaces other than Rec.709's primaries
are taken as Rec.709's.
"""

from __future__ import annotations

import numpy as np

from ..core.scene.atlas import srgb_from_linear


def image_pixels(img) -> np.ndarray:
    """The image as an (H, W, 4) float32 array, row 0 at the TOP (Blender stores rows bottom-up), its colours
    sRGB-encoded with straight alpha whatever Blender stores (see the module docstring)."""
    w, h = img.size
    c = int(img.channels)
    a = np.empty(w * h * c, np.float32)
    img.pixels.foreach_get(a)
    cs = img.colorspace_settings
    data = bool(getattr(cs, "is_data", False))  # Non-Color: numbers, not colours: left as they are
    return display_rgba(
        a.reshape(h, w, c)[::-1],
        linear=not data and (bool(img.is_float) or "linear" in cs.name.lower()),
        premultiplied=img.alpha_mode == "PREMUL" or (bool(img.is_float) and img.alpha_mode == "STRAIGHT"),
        alpha=img.alpha_mode not in ("NONE", "CHANNEL_PACKED"),
    )


def display_rgba(a: np.ndarray, *, linear: bool, premultiplied: bool, alpha: bool = True) -> np.ndarray:
    """Pixels (H, W, C: grey, grey + alpha, RGB or RGBA) as RGBA float32, sRGB-encoded, straight alpha.

    ``linear``: the colours are linear light (encoded here); ``premultiplied``:
    multiplied by their alpha (divided out here); ``alpha``: False when the
    fourth channel is not the colour's coverage (alpha ignored, or other data
    packed there), which then reads as opaque.
    """
    h, w, c = a.shape
    rgb = np.repeat(a[..., :1], 3, axis=2) if c <= 2 else a[..., :3]
    has_alpha = alpha and c in (2, 4)
    out = np.empty((h, w, 4), np.float32)
    out[..., 3] = a[..., c - 1] if has_alpha else 1.0
    out[..., :3] = rgb
    if has_alpha and premultiplied:
        cover = out[..., 3:4]
        np.divide(out[..., :3], cover, out=out[..., :3], where=cover > 0)
    if linear:
        out[..., :3] = srgb_from_linear(out[..., :3])
    return out


def set_image_pixels(img, array: np.ndarray) -> None:
    """Write an (H, W, 4) array (row 0 at the top) into an image of that size (a byte image takes the values as
    its sRGB encoding: :func:`image_pixels`' colours)."""
    a = np.ascontiguousarray(np.asarray(array, np.float32)[::-1]).ravel()
    img.pixels.foreach_set(a)
