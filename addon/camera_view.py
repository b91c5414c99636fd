"""The active photo in Blender: its camera object, the render settings that follow it, the camera view.

Used by the properties (choosing the active photo activates it), the scene
translation, the overlay and the marking tool; it imports no other add-on
module except compat, so every one of them can import it.
"""

from __future__ import annotations

import numpy as np

from ..core.tool import marking
from . import compat

#: ID property of a build's undistorted copy of a photo: the lens removed from it, ``{"K": 9 floats (row-major,
#: project pixels), "k1", "k2"}``, so the camera view maps marks through the lens of the image it shows
#: (the copy's, even after a later solve changed the result).
LENS_PROP = "trapeze_lens"


def camera_missing(p) -> bool:
    """Whether photo ``p`` has lost its camera object (deleted, or unlinked from every scene)."""
    ob = p.object
    return ob is None or ob.type != "CAMERA" or not ob.users_scene


def set_render_for_photo(scene, p) -> None:
    r = scene.render
    r.resolution_x, r.resolution_y = int(p.size[0]), int(p.size[1])
    r.resolution_percentage = 100
    r.pixel_aspect_x, r.pixel_aspect_y = float(p.pixel_aspect[0]), float(p.pixel_aspect[1])


def activate_photo(scene, index: int) -> None:
    """Make photo ``index`` current: scene camera, render resolution and pixel aspect follow it."""
    tz = scene.trapeze
    if not 0 <= index < len(tz.photos):
        return
    p = tz.photos[index]
    if not camera_missing(p):  # a deleted camera is not made the scene's (Restore Photo Camera brings it back)
        scene.camera = p.object
    set_render_for_photo(scene, p)


def camera_settings(scene, ob) -> marking.CameraSettings:
    cam = ob.data
    r = scene.render
    return marking.CameraSettings(
        lens=cam.lens,
        sensor_width=cam.sensor_width,
        sensor_height=cam.sensor_height,
        sensor_fit=cam.sensor_fit,
        shift_x=cam.shift_x,
        shift_y=cam.shift_y,
        resolution_x=r.resolution_x,
        resolution_y=r.resolution_y,
        pixel_aspect_x=r.pixel_aspect_x,
        pixel_aspect_y=r.pixel_aspect_y,
    )


def record_shown_lens(image, K, k1: float, k2: float) -> None:
    """Mark ``image`` as a copy of a photo with lens distortion k1, k2 (camera K) removed."""
    image[LENS_PROP] = {"K": [float(x) for x in np.asarray(K, float).ravel()], "k1": float(k1), "k2": float(k2)}


def shown_lens(photo) -> marking.ShownLens | None:
    """The lens between ``photo``'s marks and its camera's background (a build's undistorted copy), or None
    when the background is the photo itself (or none)."""
    ob = photo.object
    if ob is None or ob.type != "CAMERA" or not len(ob.data.background_images):
        return None
    image = ob.data.background_images[0].image
    lens = image.get(LENS_PROP) if image is not None else None
    if lens is None:
        return None
    return marking.ShownLens(K=np.array(lens["K"], float).reshape(3, 3), k1=float(lens["k1"]), k2=float(lens["k2"]))


def image_region_map(scene, region, rv3d, photo) -> marking.ImageRegionMap:
    """Photo pixels <-> region pixels of ``photo`` in a camera view (the view's real zoom and offset), through
    the lens where the camera shows an undistorted copy of the photo."""
    border = marking.camera_border(
        camera_settings(scene, photo.object),
        (region.width, region.height),
        rv3d.view_camera_zoom,
        tuple(rv3d.view_camera_offset),
        fit_render_aspect=compat.camera_view_fits_render_aspect(),
    )
    return marking.ImageRegionMap(border=border, image_size=(int(photo.size[0]), int(photo.size[1])),
                                  lens=shown_lens(photo))
