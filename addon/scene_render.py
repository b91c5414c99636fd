"""Render the built scene from a photo's camera and put the render beside the photo.

Used by ``trapeze build --render DIR`` (:mod:`.batch`) and by the render
tests. A check render is Cycles on the CPU with the settings under which an
emission-only scene renders its textures' pixels unchanged: Standard view
transform, no look, no dither, no denoising, and a 0.01 px pixel filter with
one sample, so that each pixel is shaded once at its centre - where the
photo's own pixel centres are, so a face textured from this very photo gives
back the photo's pixels exactly. The film is transparent: the render's alpha
is the area the meshes cover.
"""

from __future__ import annotations

import os
import sys
import tempfile

import bpy
import numpy as np

from . import camera_view
from .scene_builder import PROP, image_pixels, photo_image, set_image_pixels

#: Settings a check render changes (restored afterwards): (owner path, attribute).
_SETTINGS = [
    ("render", "engine"), ("render", "resolution_x"), ("render", "resolution_y"),
    ("render", "resolution_percentage"), ("render", "pixel_aspect_x"), ("render", "pixel_aspect_y"),
    ("render", "dither_intensity"), ("render", "film_transparent"), ("render", "filepath"),
    ("render", "use_compositing"), ("render", "use_sequencer"),
    ("render.image_settings", "file_format"), ("render.image_settings", "color_mode"),
    ("render.image_settings", "color_depth"), ("render.image_settings", "compression"),
    ("display_settings", "display_device"),
    ("view_settings", "view_transform"), ("view_settings", "look"), ("view_settings", "exposure"),
    ("view_settings", "gamma"),
    ("cycles", "device"), ("cycles", "samples"), ("cycles", "use_denoising"), ("cycles", "use_adaptive_sampling"),
    ("cycles", "filter_width"), ("cycles", "max_bounces"), ("cycles", "seed"),
]


def _owner(scene, path):
    ob = scene
    for part in path.split("."):
        ob = getattr(ob, part)
    return ob


class quiet_stdout:
    """Send the C-level stdout (Cycles' and the file writer's lines) to /dev/null for a while."""

    def __enter__(self):
        try:
            sys.stdout.flush()
            self.fd = os.dup(1)
            null = os.open(os.devnull, os.O_WRONLY)
            os.dup2(null, 1)
            os.close(null)
        except (OSError, ValueError):
            self.fd = None
        return self

    def __exit__(self, *exc):
        if self.fd is not None:
            try:
                sys.stdout.flush()
            except ValueError:
                pass
            os.dup2(self.fd, 1)
            os.close(self.fd)
        return False


def set_exact_render(scene, samples: int, filter_width: float | None = None, transparent: bool = False) -> None:
    """Cycles on the CPU, no denoising, Standard view transform, no dither: pixels as shaded."""
    r = scene.render
    r.engine = "CYCLES"
    cy = scene.cycles
    cy.device = "CPU"
    cy.samples = int(samples)
    cy.use_denoising = False
    cy.use_adaptive_sampling = False
    cy.seed = 0
    if filter_width is not None:
        cy.filter_width = float(filter_width)
    cy.max_bounces = 0
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"
    scene.view_settings.exposure = 0.0
    scene.view_settings.gamma = 1.0
    scene.display_settings.display_device = "sRGB"
    r.dither_intensity = 0.0
    r.film_transparent = transparent
    r.resolution_percentage = 100
    r.use_compositing = False
    r.use_sequencer = False
    r.image_settings.file_format = "PNG"
    r.image_settings.color_mode = "RGBA" if transparent else "RGB"
    r.image_settings.color_depth = "8"
    r.image_settings.compression = 90


def render_photo(scene, photo_id: str, samples: int = 1, filter_width: float = 0.01) -> np.ndarray:
    """Render the scene from photo ``photo_id``'s camera: an (H, W, 4) float array, row 0 at the top.

    The scene camera and render settings are put back afterwards.
    """
    tz = scene.trapeze
    p = tz.photos.get(photo_id)
    if p is None or p.object is None:
        raise KeyError(photo_id)
    saved = [(path, attr, getattr(_owner(scene, path), attr)) for path, attr in _SETTINGS]
    camera = scene.camera
    fd, path = tempfile.mkstemp(suffix=".png", prefix="trapeze-render-")
    os.close(fd)
    try:
        set_exact_render(scene, samples, filter_width=filter_width, transparent=True)
        r = scene.render
        scene.camera = p.object
        camera_view.set_render_for_photo(scene, p)
        r.filepath = path
        with quiet_stdout():
            bpy.ops.render.render(write_still=True, scene=scene.name)
        img = bpy.data.images.load(path, check_existing=False)
        try:
            return image_pixels(img).copy()
        finally:
            bpy.data.images.remove(img)
    finally:
        for owner_path, attr, value in saved:
            try:
                setattr(_owner(scene, owner_path), attr, value)
            except (AttributeError, TypeError):
                pass
        scene.camera = camera
        try:
            os.remove(path)
        except OSError:
            pass


def photo_pixels(p, size=None) -> np.ndarray | None:
    """The photo's pixels (H, W, 4), row 0 at the top, or None when its image is missing: as the solved
    pinhole camera sees it, i.e. the build's undistorted copy for a photo solved with lens distortion (what
    a render from that camera must match), else the photo itself."""
    img = None
    ob = p.object
    if ob is not None and ob.type == "CAMERA" and len(ob.data.background_images):
        img = ob.data.background_images[0].image
        if img is not None and not str(img.get(PROP, "")).startswith("undistorted:"):
            img = None
    img = img or photo_image(p)
    if img is None:
        return None
    a = image_pixels(img)
    if a.shape[2] == 4:
        a = a.copy()
        a[..., 3] = 1.0
    return a


def side_by_side(left: np.ndarray | None, right: np.ndarray, gap: int = 4) -> np.ndarray:
    """The photo (or a grey placeholder) and the render on a white strip, as one (H, 2W+gap, 4) array.

    The render's transparent background (no mesh there) shows the photo dimmed,
    so the fit of the meshes' outlines can be seen too.
    """
    H, W = right.shape[:2]
    if left is None or left.shape[:2] != (H, W):
        left = np.full((H, W, 4), 0.5, np.float32)
        left[..., 3] = 1.0
    a = right[..., 3:4]
    shown = right[..., :3] * a + 0.35 * left[..., :3] * (1 - a)
    out = np.ones((H, 2 * W + gap, 4), np.float32)
    out[:, :W, :3] = left[..., :3]
    out[:, W + gap:, :3] = shown
    return out


def save_png(array: np.ndarray, path: str) -> None:
    """Write an (H, W, 4) array (row 0 at the top, sRGB-encoded values in 0..1) as an 8-bit PNG."""
    H, W = array.shape[:2]
    img = bpy.data.images.new("trapeze-side-by-side", W, H, alpha=True)
    try:
        set_image_pixels(img, np.clip(array, 0.0, 1.0))
        img.filepath_raw = path
        img.file_format = "PNG"
        with quiet_stdout():
            img.save()
    finally:
        bpy.data.images.remove(img)
