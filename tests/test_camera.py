"""The camera object (core/camera/camera.py) against ground truth: known K, R, t, lens and world points.

Exact without noise: projecting and back-projecting at the true depth gives the points back to rounding
(1e-9 of the scene's size; with a lens, the undistortion's Newton iteration stops at 4 ulps of the radius),
the centre is the point the camera maps to its own origin, and the view plane is Blender's (its rules in
:mod:`trapeze.core.camera.camera_conversion`, which tests/blender/test_camera_view_frame.py checks against
Blender itself).
"""

import numpy as np
import pytest

from trapeze.core.camera import Camera, camera_conversion as cc
from devkit.synthetic import random_rotation

RNG = np.random.default_rng(23)
K = np.array([[1180.0, 1.5, 650.0], [0.0, 1210.0, 470.0], [0.0, 0.0, 1.0]])
SIZE = (1280, 960)
LENSES = {"pinhole": (0.0, 0.0), "barrel": (-0.18, 0.03), "pincushion": (0.12, 0.0)}


def scene(seed=0):
    rng = np.random.default_rng(seed)
    R = random_rotation(rng)
    C = rng.uniform(-3, 3, 3)
    # points in front of the camera, inside a cone of about 25 degrees around its axis
    depth = rng.uniform(4.0, 30.0, 200)
    xy = rng.uniform(-0.45, 0.45, (200, 2))
    X = C + (np.column_stack([xy, np.ones(200)]) * depth[:, None]) @ R
    return R, -R @ C, C, X, depth


def test_centre_is_minus_R_transpose_t_and_maps_to_the_camera_origin():
    R, t, C, _, _ = scene(1)
    cam = Camera(K, R, t)
    np.testing.assert_allclose(cam.centre, -R.T @ t, rtol=0, atol=1e-13)
    np.testing.assert_allclose(cam.centre, C, rtol=0, atol=1e-12)
    np.testing.assert_allclose(cam.to_camera(cam.centre), 0.0, atol=1e-12)


def test_pinhole_projection_is_K_R_t():
    R, t, _, X, depth = scene(2)
    cam = Camera(K, R, t)
    x = (K @ (R @ X.T + t[:, None])).T
    np.testing.assert_allclose(cam.project(X), x[:, :2] / x[:, 2:], rtol=0, atol=1e-9)
    uv, z = cam.project_pinhole_with_depth(X)
    np.testing.assert_allclose(z, depth, rtol=1e-12)
    np.testing.assert_array_equal(uv, cam.project_pinhole(X))


@pytest.mark.parametrize("lens", sorted(LENSES))
def test_back_project_inverts_project(lens):
    R, t, _, X, depth = scene(3)
    cam = Camera(K, R, t, *LENSES[lens], size=SIZE)
    uv = cam.project(X)
    np.testing.assert_allclose(cam.back_project(uv, depth), X, rtol=0, atol=1e-9 * np.abs(X).max())
    d = cam.ray_directions(uv)
    np.testing.assert_allclose((d @ R.T)[:, 2], 1.0, rtol=1e-12)  # unit depth in the camera frame
    np.testing.assert_allclose(cam.project(cam.centre + 7.0 * d), uv, rtol=0, atol=1e-8)


@pytest.mark.parametrize("lens", ["barrel", "pincushion"])
def test_the_lens_moves_pixels_radially_and_only_off_the_principal_point(lens):
    R, t, _, X, _ = scene(4)
    cam, pinhole = Camera(K, R, t, *LENSES[lens]), Camera(K, R, t)
    assert cam.has_lens and not pinhole.has_lens
    np.testing.assert_allclose(cam.project_pinhole(X), pinhole.project(X), rtol=0, atol=0)
    # the principal point's ray is the optical axis, which no radial lens moves
    axis = cam.centre + 5.0 * R[2]
    np.testing.assert_allclose(cam.project(axis), K[:2, 2], rtol=0, atol=1e-9)
    moved = np.linalg.norm(cam.project(X) - pinhole.project(X), axis=1)
    assert moved.max() > 1.0  # pixels, so the test can tell the lens from the pinhole


def test_vectorised_over_any_leading_shape():
    R, t, _, X, depth = scene(5)
    cam = Camera(K, R, t, *LENSES["barrel"])
    grid = X[:120].reshape(4, 5, 6, 3)
    uv = cam.project(grid)
    assert uv.shape == (4, 5, 6, 2)
    np.testing.assert_array_equal(uv.reshape(-1, 2), cam.project(X[:120]))
    np.testing.assert_array_equal(cam.project(X[0]), cam.project(X[:1])[0])
    np.testing.assert_allclose(cam.back_project(uv, depth[:120].reshape(4, 5, 6)), grid, atol=1e-9 * np.abs(X).max())


def test_a_camera_is_a_value():
    R, t, _, _, _ = scene(6)
    K_mine = K.copy()
    cam = Camera(K_mine, R, t)
    with pytest.raises(ValueError):
        cam.K[0, 0] = 1.0
    with pytest.raises(AttributeError):
        cam.k1 = 0.1
    K_mine[0, 0] = 2.0  # the caller's array stays its own and writable
    assert K_mine[0, 0] == 2.0


def test_viewplane_is_the_blender_cameras_and_images_as_K():
    """The view plane at depth 1 maps pixel u = 0 .. W to xmin .. xmax and v = 0 .. H to ymax .. ymin, so
    a point at camera-frame (x, y, z) (OpenCV axes) lands where K puts it: Blender's view of the camera
    reproduces the pinhole camera exactly (skew aside: K here has none)."""
    R, t, _, X, _ = scene(7)
    K0 = K.copy()
    K0[0, 1] = 0.0
    cam = Camera(K0, R, t, size=SIZE)
    xmin, xmax, ymin, ymax = cam.viewplane()
    assert (xmin, xmax, ymin, ymax) == cam.blender().viewplane()
    x = cam.to_camera(X)
    u = (x[:, 0] / x[:, 2] - xmin) / (xmax - xmin) * SIZE[0]
    v = (ymax - (-x[:, 1] / x[:, 2])) / (ymax - ymin) * SIZE[1]
    np.testing.assert_allclose(np.column_stack([u, v]), cam.project(X), rtol=0, atol=1e-9)
    K2, R2, t2 = cc.opencv_from_blender_camera(cam.blender())
    np.testing.assert_allclose(K2, K0, atol=1e-9)
    np.testing.assert_allclose(R2, R, atol=1e-12)
    np.testing.assert_allclose(t2, t, atol=1e-12)
    with pytest.raises(ValueError, match="image size"):
        Camera(K0, R, t).viewplane()


def test_the_camera_views_window_at_zoom_1_without_offset_is_the_render():
    bc = Camera(np.array([[1000.0, 0, 600], [0, 1100.0, 500], [0, 0, 1]]), size=(1200, 900)).blender()
    assert bc.viewplane(bc.render_window) == bc.viewplane()
    zoomed = bc.viewplane(cc.ViewWindow(1200.0, 900.0, bc.pixel_aspect_x, bc.pixel_aspect_y, zoom_fac=2.0))
    # zooming by 2 about the frame's centre halves the visible plane around the shifted centre
    render = bc.viewplane()
    np.testing.assert_allclose(np.diff(zoomed)[[0, 2]], np.diff(render)[[0, 2]] / 2.0, rtol=1e-12)
