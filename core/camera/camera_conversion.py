"""OpenCV-style camera (K, R, t, image W x H) <-> Blender camera settings. numpy only.

This is the one place where Trapeze's camera model meets Blender's; the
add-on's operators call it and never redo the maths.

Trapeze's camera model and axes are :mod:`trapeze.core.base.conventions`'s
(``x_cam = R @ X_world + t``, ``[u, v, 1] ~ K @ x_cam``, OpenCV axes, the
image spanning [0, W] x [0, H]).

Blender's camera looks down its local -Z with +Y up. Its image plane is the
"view plane" of ``BKE_camera_params_compute_viewplane`` (Blender's
``camera.cc``), reproduced in :func:`blender_viewplane`. With the render
resolution W x H at 100 %, ``sensor_fit = 'HORIZONTAL'`` (always: Trapeze never
lets Blender choose the fit from the aspect, so portrait and landscape are
handled alike):

- ``lens = fu * sensor_width / W``
- ``pixel_aspect_x / pixel_aspect_y = fv / fu`` with the smaller set to 1
  (Blender requires both >= 1)
- ``shift_x = (W / 2 - u0) / W``, ``shift_y = (v0 - H / 2) * (fu / fv) / W``
- rotation of ``matrix_world`` = ``R.T @ diag(1, -1, -1)``, translation
  ``-R.T @ t``
- skew has no Blender equivalent (dropped; :func:`blender_camera_from_opencv`
  reports how far it moves the image).

The inverse, :func:`opencv_from_blender_camera`, follows Blender's general
rules (any sensor fit, any pixel aspect), so it also reads cameras a user set
up by hand.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..base.conventions import CV_TO_BLENDER
from ..base.geometry import camera_centre

#: Sensor width Trapeze gives new cameras (mm); only ``lens / sensor_width``
#: matters for the image, so any value is right.
DEFAULT_SENSOR_WIDTH = 36.0



@dataclass(kw_only=True)
class BlenderCamera:
    """One Blender camera with the render settings it is seen through: the
    settings that reproduce a photo's camera (:func:`blender_camera_from_opencv`),
    or those the marking tool's camera view depends on (read from the scene).

    ``matrix_world`` is a 4x4 numpy array (assign it with
    ``mathutils.Matrix(m.tolist())``); lengths in the world's units. It is
    None where only the view matters (the camera view's frame does not depend
    on where the camera stands).
    """

    lens: float  # mm
    sensor_width: float  # mm
    sensor_fit: str  # always "HORIZONTAL" when made by blender_camera_from_opencv
    shift_x: float
    shift_y: float
    resolution_x: int  # scene.render.resolution_x (the percentage does not matter)
    resolution_y: int
    pixel_aspect_x: float = 1.0
    pixel_aspect_y: float = 1.0
    sensor_height: float = 24.0  # unused with HORIZONTAL fit, kept for round trips
    matrix_world: np.ndarray | None = None  # 4x4
    skew_dropped_px: float = 0.0  # largest image shift caused by ignoring K's skew

    @property
    def render_window(self) -> "ViewWindow":
        """The window a render is: the resolution with its pixel aspect, at zoom 1, no offset."""
        return ViewWindow(float(self.resolution_x), float(self.resolution_y), self.pixel_aspect_x, self.pixel_aspect_y)

    def viewplane(self, window: "ViewWindow | None" = None) -> tuple[float, float, float, float]:
        """:func:`blender_viewplane` of this camera in `window` (default: rendering its resolution)."""
        return blender_viewplane(self, window)


@dataclass(frozen=True)
class ViewWindow:
    """What Blender shows a camera in: a window of ``width`` x ``height`` pixels (pixel aspect
    ``aspect_x`` : ``aspect_y``), seen at clip distance ``clip_start``. A render is the resolution at
    ``zoom_fac`` 1 with no offset (:attr:`BlenderCamera.render_window`); the 3D view's camera view is
    the region (square pixels) at the zoom factor of ``rv3d.view_camera_zoom``
    (``BKE_screen_view3d_zoom_to_fac``) and the offset ``rv3d.view_camera_offset``.

    ``frame_aspect`` is Blender 5.3's ``aspect_override`` (height / width of the frame that the sensor
    maps to, fitted inside the window by ``BKE_camera_frame_size``); Blender 5.3 sets it, to the render
    aspect, only for the 3D view's camera view. ``None`` is the window's own aspect, which is every older
    release's rule and 5.3's rule everywhere else.
    """

    width: float
    height: float
    aspect_x: float = 1.0
    aspect_y: float = 1.0
    zoom_fac: float = 1.0
    offset: tuple[float, float] = (0.0, 0.0)
    frame_aspect: float | None = None
    clip_start: float = 1.0


def pixel_aspect_from_ratio(fv_over_fu: float) -> tuple[float, float]:
    """Blender's (pixel_aspect_x, pixel_aspect_y) for ``fv / fu``: both >= 1."""
    ratio = float(fv_over_fu)
    if not np.isfinite(ratio) or ratio <= 0:
        raise ValueError(f"fv / fu must be positive, got {ratio}")
    if ratio >= 1.0:
        return ratio, 1.0
    return 1.0, 1.0 / ratio


def matrix_world_from_pose(R, t) -> np.ndarray:
    """Blender camera ``matrix_world`` (4x4) for ``x_cam = R @ X + t``."""
    R = np.asarray(R, dtype=float).reshape(3, 3)
    t = np.asarray(t, dtype=float).reshape(3)
    M = np.eye(4)
    M[:3, :3] = R.T @ CV_TO_BLENDER
    M[:3, 3] = camera_centre(R, t)
    return M


def pose_from_matrix_world(matrix_world) -> tuple[np.ndarray, np.ndarray]:
    """``(R, t)`` with ``x_cam = R @ X + t`` from a camera's ``matrix_world``.

    Scale in the matrix is removed (a scaled camera object still images the
    same rays); the rotation is re-orthonormalised.
    """
    M = np.asarray(matrix_world, dtype=float).reshape(4, 4)
    A = M[:3, :3]
    U, _, Vt = np.linalg.svd(A)
    rot = U @ Vt
    if np.linalg.det(rot) < 0:  # a mirrored camera object: keep a proper rotation
        U[:, -1] *= -1
        rot = U @ Vt
    R = (rot @ CV_TO_BLENDER).T
    C = M[:3, 3]
    return R, -R @ C  # t from the centre C = -R^T t


def blender_camera_from_opencv(K, R, t, size, sensor_width: float = DEFAULT_SENSOR_WIDTH) -> BlenderCamera:
    """Blender camera settings for intrinsics K, pose (R, t) and image ``size = (W, H)``."""
    K = np.asarray(K, dtype=float).reshape(3, 3)
    W, H = int(size[0]), int(size[1])
    if W <= 0 or H <= 0:
        raise ValueError(f"image size must be positive, got {W}x{H}")
    fu, s, u0 = K[0]
    fv, v0 = K[1, 1], K[1, 2]
    if not (fu > 0 and fv > 0):
        raise ValueError(f"focal lengths must be positive, got fu={fu}, fv={fv}")
    pax, pay = pixel_aspect_from_ratio(fv / fu)
    # Ignoring skew moves a point at image height v by s * (v - v0) / fv pixels.
    skew_px = abs(s) * max(v0, H - v0) / fv
    return BlenderCamera(
        lens=fu * sensor_width / W,
        sensor_width=float(sensor_width),
        sensor_fit="HORIZONTAL",
        shift_x=(W / 2.0 - u0) / W,
        shift_y=(v0 - H / 2.0) * (fu / fv) / W,
        pixel_aspect_x=pax,
        pixel_aspect_y=pay,
        resolution_x=W,
        resolution_y=H,
        matrix_world=matrix_world_from_pose(R, t),
        skew_dropped_px=float(skew_px),
    )


def _sensor_fit(fit: str, x: float, y: float) -> str:
    """``BKE_camera_sensor_fit``: AUTO becomes HORIZONTAL when x >= y."""
    if fit == "AUTO":
        return "HORIZONTAL" if x >= y else "VERTICAL"
    return fit


def _sensor_size(fit: str, sensor_x: float, sensor_y: float) -> float:
    """``BKE_camera_sensor_size``: the height only for a VERTICAL fit."""
    return sensor_y if fit == "VERTICAL" else sensor_x


def blender_viewplane(cam: BlenderCamera, window: ViewWindow | None = None) -> tuple[float, float, float, float]:
    """Blender's view plane ``(xmin, xmax, ymin, ymax)`` of camera `cam` shown in `window` (default: its
    render), at depth ``window.clip_start``.

    A transcription of ``BKE_camera_params_compute_viewplane``, with the camera view's zoom and offset as
    ``BKE_camera_params_from_view3d`` sets them (``RV3D_CAMOB``: the shift scaled by the zoom factor, the
    offset twice the view offset times it): the rectangle, in camera coordinates on the plane
    ``z = -clip_start``, that the window shows.
    """
    w = cam.render_window if window is None else window
    winx, winy, fac = w.width, w.height, w.zoom_fac
    ycor = w.aspect_y / w.aspect_x
    size = _sensor_size(cam.sensor_fit, cam.sensor_width, cam.sensor_height)
    pixsize = size * w.clip_start / cam.lens
    if w.frame_aspect is None:
        fit = _sensor_fit(cam.sensor_fit, w.aspect_x * winx, w.aspect_y * winy)
        viewfac = winx if fit == "HORIZONTAL" else ycor * winy
    else:
        frame_x = min(winx, ycor * winy / w.frame_aspect)
        fit = _sensor_fit(cam.sensor_fit, 1.0, w.frame_aspect)
        viewfac = frame_x if fit == "HORIZONTAL" else frame_x * w.frame_aspect
    pixsize = pixsize / viewfac * (1.0 / fac)
    dx = cam.shift_x * fac * viewfac + winx * (2.0 * w.offset[0] * fac)
    dy = cam.shift_y * fac * viewfac + winy * (2.0 * w.offset[1] * fac)
    xmin, xmax = -0.5 * winx + dx, 0.5 * winx + dx
    ymin, ymax = -0.5 * ycor * winy + dy, 0.5 * ycor * winy + dy
    return xmin * pixsize, xmax * pixsize, ymin * pixsize, ymax * pixsize


def intrinsics_from_blender(cam: BlenderCamera) -> np.ndarray:
    """K (3x3, zero skew) of a Blender camera rendering ``resolution_x`` x ``resolution_y``."""
    W, H = float(cam.resolution_x), float(cam.resolution_y)
    xmin, xmax, ymin, ymax = cam.viewplane()
    # Pixel u runs from xmin (u = 0) to xmax (u = W) on the plane z = -1;
    # v runs downwards from ymax (v = 0) to ymin (v = H). In OpenCV axes
    # x/z = X/1 and y/z = -Y/1 with (X, Y) on that plane.
    fu = W / (xmax - xmin)
    u0 = -xmin * fu
    fv = H / (ymax - ymin)
    v0 = ymax * fv
    return np.array([[fu, 0.0, u0], [0.0, fv, v0], [0.0, 0.0, 1.0]])


def opencv_from_blender_camera(cam: BlenderCamera) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(K, R, t)`` of a :class:`BlenderCamera` (the inverse of :func:`blender_camera_from_opencv`)."""
    K = intrinsics_from_blender(cam)
    if cam.matrix_world is None:
        raise ValueError("the camera has no matrix_world: give its pose to get (K, R, t)")
    R, t = pose_from_matrix_world(cam.matrix_world)
    return K, R, t


def focal_mm(fu: float, width_px: int, sensor_width: float = DEFAULT_SENSOR_WIDTH) -> float:
    """Focal length in mm on a sensor ``sensor_width`` mm wide (Blender's ``lens``)."""
    return float(fu) * sensor_width / float(width_px)
