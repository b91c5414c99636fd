"""The view plane Trapeze computes (core/camera: ``blender_viewplane``, ``Camera.viewplane``) against
Blender's own: ``Camera.view_frame`` of the bpy wheel, the frame Blender draws and renders through.

Blender stores the camera's and the render's settings in single precision, so the two agree to float32
rounding: a few parts in 10^7 of the frame's extent (1e-6 is the bound used).
"""

import numpy as np
import pytest

from trapeze.core.camera import Camera, camera_conversion as cc

REL = 1e-6

HAND_MADE = [
    # (sensor_fit, resolution, pixel aspect (x, y), shift (x, y))
    ("HORIZONTAL", (1920, 1080), (1.0, 1.0), (0.0, 0.0)),
    ("HORIZONTAL", (1080, 1920), (1.0, 1.3), (0.07, -0.12)),
    ("VERTICAL", (1600, 1000), (1.0, 1.0), (-0.2, 0.05)),
    ("VERTICAL", (900, 1400), (1.25, 1.0), (0.1, 0.1)),
    ("AUTO", (1000, 600), (1.0, 1.0), (0.05, -0.1)),
    ("AUTO", (600, 1000), (1.0, 1.3), (0.05, -0.1)),
    ("AUTO", (1000, 990), (1.2, 1.0), (0.0, 0.2)),
]


def blenders_frame(scene, bc: cc.BlenderCamera):
    """(xmin, xmax, ymin, ymax) of Blender's view frame at depth 1 for the settings of `bc`, and the
    settings as Blender holds them (single precision)."""
    import bpy

    r = scene.render
    r.resolution_x, r.resolution_y, r.resolution_percentage = bc.resolution_x, bc.resolution_y, 100
    r.pixel_aspect_x, r.pixel_aspect_y = bc.pixel_aspect_x, bc.pixel_aspect_y
    cam = bpy.data.cameras.new("view frame")
    cam.lens, cam.sensor_width, cam.sensor_height = bc.lens, bc.sensor_width, bc.sensor_height
    cam.sensor_fit, cam.shift_x, cam.shift_y = bc.sensor_fit, bc.shift_x, bc.shift_y
    corners = np.array([tuple(v) for v in cam.view_frame(scene=scene)])
    x, y = corners[:, 0] / -corners[:, 2], corners[:, 1] / -corners[:, 2]
    held = cc.BlenderCamera(
        lens=cam.lens, sensor_width=cam.sensor_width, sensor_height=cam.sensor_height, sensor_fit=cam.sensor_fit,
        shift_x=cam.shift_x, shift_y=cam.shift_y, resolution_x=r.resolution_x, resolution_y=r.resolution_y,
        pixel_aspect_x=r.pixel_aspect_x, pixel_aspect_y=r.pixel_aspect_y,
    )
    bpy.data.cameras.remove(cam)
    return np.array([x.min(), x.max(), y.min(), y.max()]), held


def assert_same_plane(ours, blenders):
    extent = max(blenders[1] - blenders[0], blenders[3] - blenders[2])
    np.testing.assert_allclose(ours, blenders, rtol=0, atol=REL * extent)


@pytest.mark.parametrize("fit, res, aspect, shift", HAND_MADE)
def test_hand_made_cameras_view_plane_is_blenders(bscene, fit, res, aspect, shift):
    bc = cc.BlenderCamera(lens=35.0, sensor_width=36.0, sensor_height=24.0, sensor_fit=fit, shift_x=shift[0],
                          shift_y=shift[1], resolution_x=res[0], resolution_y=res[1],
                          pixel_aspect_x=aspect[0], pixel_aspect_y=aspect[1])
    frame, held = blenders_frame(bscene, bc)
    assert_same_plane(held.viewplane(), frame)


@pytest.mark.parametrize("fu, fv, u0, v0, W, H", [
    (1480.0, 1480.0, 530.0, 370.0, 1024, 768),
    (900.0, 700.0, 380.0, 610.0, 720, 1280),
    (1000.0, 1250.0, 100.0, 700.0, 1024, 768),
])
def test_a_photo_cameras_view_plane_is_blenders(bscene, fu, fv, u0, v0, W, H):
    """A solved camera's Blender settings (Camera.blender) frame in Blender what Camera.viewplane says,
    and that frame images as K does."""
    cam = Camera(np.array([[fu, 0.0, u0], [0.0, fv, v0], [0.0, 0.0, 1.0]]), size=(W, H))
    frame, held = blenders_frame(bscene, cam.blender())
    assert_same_plane(cam.viewplane(), frame)
    xmin, xmax, ymin, ymax = frame  # pixel u = 0..W spans xmin..xmax, v = 0..H spans ymax..ymin
    K_blender = [W / (xmax - xmin), H / (ymax - ymin), -xmin * W / (xmax - xmin), ymax * H / (ymax - ymin)]
    np.testing.assert_allclose(K_blender, [fu, fv, u0, v0], rtol=1e-5)
