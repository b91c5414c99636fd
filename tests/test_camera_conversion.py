"""OpenCV K, R, t <-> Blender camera settings (core/camera/camera_conversion.py), no Blender needed.

Ground truth: a camera (K, R, t) projects known world points; the Blender
settings must project them to the same pixels through Blender's own view-plane
rules, and converting back must give K, R, t again.
"""

import numpy as np
import pytest

from trapeze.core.camera import camera_conversion as cc
from devkit.oracles import project_blender


def rot(rx, ry, rz):
    cx, sx, cy, sy, cz, sz = np.cos(rx), np.sin(rx), np.cos(ry), np.sin(ry), np.cos(rz), np.sin(rz)
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def project_K(K, R, t, X):
    x = (R @ X.T).T + t
    uvw = (K @ x.T).T
    return uvw[:, :2] / uvw[:, 2:3]


CASES = {
    # name: (fu, fv, u0, v0, W, H)
    "landscape": (1480.0, 1480.0, 530.0, 370.0, 1024, 768),
    "portrait": (1200.0, 1200.0, 300.0, 520.0, 600, 1000),
    "fv>fu": (1000.0, 1250.0, 512.0, 384.0, 1024, 768),
    "fv<fu": (1100.0, 880.0, 400.0, 300.0, 800, 600),
    "portrait fv<fu": (900.0, 700.0, 380.0, 610.0, 720, 1280),
    "far shift": (800.0, 800.0, 100.0, 700.0, 640, 480),
}


@pytest.fixture(params=sorted(CASES))
def camera(request):
    fu, fv, u0, v0, W, H = CASES[request.param]
    K = np.array([[fu, 0, u0], [0, fv, v0], [0, 0, 1.0]])
    R = rot(0.3, -0.5, 0.2)
    t = np.array([0.4, -0.2, 8.0])
    return K, R, t, (W, H)


def test_round_trip_exact(camera):
    K, R, t, size = camera
    bc = cc.blender_camera_from_opencv(K, R, t, size)
    assert bc.sensor_fit == "HORIZONTAL"
    assert min(bc.pixel_aspect_x, bc.pixel_aspect_y) == 1.0
    assert bc.pixel_aspect_x / bc.pixel_aspect_y == pytest.approx(K[1, 1] / K[0, 0], rel=1e-12)
    K2, R2, t2 = cc.opencv_from_blender_camera(bc)
    np.testing.assert_allclose(K2, K, atol=1e-9)
    np.testing.assert_allclose(R2, R, atol=1e-12)
    np.testing.assert_allclose(t2, t, atol=1e-12)


def test_blender_projection_matches_K(camera):
    """Blender's view-plane route lands on the same pixels as K [R | t]."""
    K, R, t, size = camera
    rng = np.random.default_rng(1)
    X = rng.uniform(-2, 2, size=(50, 3))
    bc = cc.blender_camera_from_opencv(K, R, t, size)
    np.testing.assert_allclose(project_blender(bc, X), project_K(K, R, t, X), atol=1e-9)


def test_notes_formulas_literally():
    """The formulas of blender-notes.md, written out once, for one non-square portrait camera."""
    fu, fv, u0, v0, W, H = 900.0, 700.0, 380.0, 610.0, 720, 1280
    K = np.array([[fu, 0, u0], [0, fv, v0], [0, 0, 1.0]])
    bc = cc.blender_camera_from_opencv(K, np.eye(3), np.zeros(3), (W, H), sensor_width=36.0)
    assert bc.lens == pytest.approx(fu * 36.0 / W)
    assert bc.shift_x == pytest.approx((W / 2 - u0) / W)
    assert bc.shift_y == pytest.approx((v0 - H / 2) * (fu / fv) / W)
    assert (bc.pixel_aspect_x, bc.pixel_aspect_y) == (pytest.approx(1.0), pytest.approx(fu / fv))
    # Identity pose: the camera sits at the origin looking down world +Z (OpenCV forward).
    np.testing.assert_allclose(bc.matrix_world[:3, :3] @ [0, 0, -1], [0, 0, 1], atol=1e-15)


@pytest.mark.parametrize("fit", ["AUTO", "VERTICAL", "HORIZONTAL"])
@pytest.mark.parametrize("res", [(1000, 600), (600, 1000)])
def test_reads_hand_made_cameras(fit, res):
    """A camera set up by hand with any fit: K from the inverse matches the view-plane projection."""
    bc = cc.BlenderCamera(
        lens=35.0,
        sensor_width=36.0,
        sensor_height=24.0,
        sensor_fit=fit,
        shift_x=0.05,
        shift_y=-0.1,
        pixel_aspect_x=1.0,
        pixel_aspect_y=1.3,
        resolution_x=res[0],
        resolution_y=res[1],
        matrix_world=cc.matrix_world_from_pose(rot(0.1, 0.2, 0.3), np.array([0.0, 0.0, 5.0])),
    )
    K, R, t = cc.opencv_from_blender_camera(bc)
    X = np.random.default_rng(2).uniform(-1, 1, size=(20, 3))
    np.testing.assert_allclose(project_K(K, R, t, X), project_blender(bc, X), atol=1e-9)


def test_scaled_camera_object_keeps_pose():
    R, t = rot(0.5, 0.1, -0.4), np.array([1.0, 2.0, 3.0])
    M = cc.matrix_world_from_pose(R, t)
    M[:3, :3] *= 2.5
    R2, t2 = cc.pose_from_matrix_world(M)
    np.testing.assert_allclose(R2, R, atol=1e-12)
    np.testing.assert_allclose(t2, t, atol=1e-12)


def test_skew_is_reported_not_silently_kept():
    K = np.array([[1000.0, 2.0, 512], [0, 1000, 384], [0, 0, 1]])
    bc = cc.blender_camera_from_opencv(K, np.eye(3), np.zeros(3), (1024, 768))
    assert bc.skew_dropped_px == pytest.approx(2.0 * 384 / 1000)


def test_bad_input_raises():
    with pytest.raises(ValueError):
        cc.blender_camera_from_opencv(np.diag([0.0, 1.0, 1.0]), np.eye(3), np.zeros(3), (10, 10))
    with pytest.raises(ValueError):
        cc.blender_camera_from_opencv(np.eye(3), np.eye(3), np.zeros(3), (0, 10))


def test_imports_no_blender():
    import subprocess
    import sys

    code = "import sys, trapeze.core.camera.camera_conversion, trapeze.core.tool.marking; " "assert 'bpy' not in sys.modules and 'mathutils' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)


def test_one_camera_dataclass_for_the_conversion_and_the_marking_view():
    """The marking tool's camera view reads the same dataclass the conversion writes."""
    from trapeze.core.tool import marking

    assert marking.CameraSettings is cc.BlenderCamera
    K = np.array([[1100.0, 0.0, 530.0], [0.0, 1177.0, 371.0], [0.0, 0.0, 1.0]])
    bc = cc.blender_camera_from_opencv(K, np.eye(3), np.zeros(3), (1024, 768))
    # fv / fu = 1.07 makes the pixels 1.07 times wider than tall: the frame is 768 / (1024 * 1.07) high per width
    assert marking.render_aspect(bc) == pytest.approx(768 / (1024 * 1177.0 / 1100.0), rel=1e-12)
    view_only = cc.BlenderCamera(lens=35.0, sensor_width=36.0, sensor_fit="HORIZONTAL", shift_x=0.0, shift_y=0.0,
                                 resolution_x=1024, resolution_y=768)
    assert view_only.matrix_world is None and view_only.pixel_aspect_x == view_only.pixel_aspect_y == 1.0
    with pytest.raises(ValueError, match="matrix_world"):
        cc.opencv_from_blender_camera(view_only)
