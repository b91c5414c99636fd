"""A movie clip of each photo solved with lens distortion, its tracking camera set to the solved lens.

Blender's camera cannot distort, but its motion tracker can: a user who
tracks (or undistorts in the compositor, Movie Distortion node) with the clip
``Trapeze Clip <id>`` (ID property ``trapeze_build`` = ``"clip:<id>"``) gets
the solved lens. Blender's "Polynomial" model is OpenCV's radial one on
normalised coordinates, the project's ``"radial"`` (k3 = 0). Blender's
tracking frame has its origin at the bottom-left corner, y up (the project's
pixels: top-left, v down), and the principal point is set normalised to the
frame ([-1, 1] across it), so a photo file of another size than the project's
still gets the right one.

Checked through Blender's own code (tests/blender/test_movie_clip_lens.py):
with this clip, the compositor's Movie Distortion node undistorts a photo as
``core.image.undistort_image`` does, and distorts the copy back, to 0.02 px on
average in Blender 4.2 to 5.3. From 4.5 on the node's output lands on the
render canvas shifted by a few whole pixels (5.3: by half a pixel or
none), depending on the lens: Blender's placement of the node's resized
canvas, not the lens. With non-square pixels only 4.2's compositor applies the pixel aspect
as the solve does; later ones normalise y by the focal length alone, which
no setting here can undo.
"""

from __future__ import annotations

import os

import bpy

PROP = "trapeze_build"  # the build's tag (scene_builder.PROP), which imports this module


def tracking_camera(K, size, k1: float, k2: float, clip_width: float) -> dict:
    """The tracking camera's settings for camera K (project pixels, photo `size` W x H) and lens k1, k2, on a
    clip `clip_width` pixels wide. Pixel aspect: the manual's "pixel width / height", fy / fx."""
    W, H = float(size[0]), float(size[1])
    fx, fy, u0, v0 = float(K[0][0]), float(K[1][1]), float(K[0][2]), float(K[1][2])
    return {
        "focal_length_pixels": fx * clip_width / W,
        "principal_point": (2.0 * u0 / W - 1.0, 1.0 - 2.0 * v0 / H),
        "pixel_aspect": fy / fx,
        "k1": float(k1),
        "k2": float(k2),
    }


#: The first Blender whose compositor (Movie Distortion node) reads a clip's pixel aspect otherwise than the solve
#: (tests/blender/test_movie_clip_lens.py, test_non_square_pixels_in_the_compositor).
COMPOSITOR_ASPECT_CHANGED = (4, 5, 0)


def compositor_caveat(pid: str, K) -> str | None:
    """A build warning for photo `pid` (camera K) when this Blender's compositor would undistort its clip otherwise
    than the solve: non-square pixels from 4.5 on. None where the clip and the solve agree."""
    if bpy.app.version < COMPOSITOR_ASPECT_CHANGED or abs(float(K[1][1]) / float(K[0][0]) - 1.0) < 1e-9:
        return None
    return (f"photo {pid!r}: its pixels are not square (fv/fu {float(K[1][1]) / float(K[0][0]):.4f}), which Blender "
            f"{bpy.app.version_string}'s Movie Distortion node reads otherwise than the solve: undistort with the "
            "build's undistorted copy (the camera background), not the compositor, or fix the aspect to 1")


def lens_clip(pid: str, photo, photo_result, sensor_width: float):
    """The clip ``Trapeze Clip <pid>`` of the photo's file (made, or updated in place) with the solved lens;
    None when the photo's file is missing (nothing to track)."""
    path = bpy.path.abspath(photo.filepath) if photo.filepath else ""
    if not os.path.isfile(path):
        return None
    tag = f"clip:{pid}"
    clip = next((c for c in bpy.data.movieclips if c.get(PROP) == tag), None)
    if clip is not None and bpy.path.abspath(clip.filepath) != path:
        bpy.data.movieclips.remove(clip)
        clip = None
    if clip is None:
        clip = bpy.data.movieclips.load(path)
        clip.name = f"Trapeze Clip {pid}"
        clip[PROP] = tag
    width = clip.size[0] if clip.size[0] > 0 else photo.size[0]
    d = photo_result.distortion
    cam = clip.tracking.camera
    cam.sensor_width = float(sensor_width)
    cam.units = "PIXELS"
    cam.distortion_model = "POLYNOMIAL"
    for name, value in tracking_camera(photo_result.K, tuple(photo.size), d.k1, d.k2, width).items():
        setattr(cam, name, value)
    cam.k3 = 0.0
    return clip


def remove_stale_clips(keep: set) -> None:
    """Remove the clips an earlier build made for photos no longer solved with distortion (and unused)."""
    for clip in list(bpy.data.movieclips):
        tag = clip.get(PROP)
        if isinstance(tag, str) and tag.startswith("clip:") and tag not in keep and clip.users == 0:
            bpy.data.movieclips.remove(clip)
