"""The camera model, stated once in code: :class:`Camera` (K, R, t and the lens) projects world points to
pixels, back-projects pixels to rays and points, knows its centre and, with its image size, Blender's
view plane.

The model is :mod:`trapeze.core.base.conventions`'s: ``x_cam = R @ X + t`` (OpenCV axes: x right, y
down, z forward), the ideal pixel ``[u, v, 1] ~ K @ x_cam``, and the lens (OpenCV's radial k1, k2,
:mod:`.distortion`) moving that pixel to where the photo shows it. Every method is vectorised over
points: ``X`` is ``... x 3``, pixels ``... x 2``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..base.geometry import camera_centre
from . import camera_conversion
from .distortion import distort_pixels, undistort_pixels


def _frozen(a, shape) -> np.ndarray:
    """A read-only float view of `a` (the caller's array stays writable: the view is what is frozen)."""
    view = np.asarray(a, dtype=float).reshape(shape).view()
    view.flags.writeable = False
    return view


@dataclass(frozen=True, eq=False)
class Camera:
    """A photo's camera: intrinsics K (3x3, any skew), pose (R, t) with ``x_cam = R @ X + t``, the lens's
    radial distortion k1, k2 (0, 0: a pinhole) and, where known, the image size ``(W, H)`` in pixels.

    Frozen, its arrays read-only: a camera is a value; make a new one for a new pose.
    """

    K: np.ndarray
    R: np.ndarray = field(default_factory=lambda: np.eye(3))
    t: np.ndarray = field(default_factory=lambda: np.zeros(3))
    k1: float = 0.0
    k2: float = 0.0
    size: tuple[int, int] | None = None

    def __post_init__(self):
        object.__setattr__(self, "K", _frozen(self.K, (3, 3)))
        object.__setattr__(self, "R", _frozen(self.R, (3, 3)))
        object.__setattr__(self, "t", _frozen(self.t, (3,)))
        object.__setattr__(self, "k1", float(self.k1))
        object.__setattr__(self, "k2", float(self.k2))

    @property
    def has_lens(self) -> bool:
        """Whether the lens moves pixels (k1 or k2 non-zero); otherwise it is the ideal pinhole."""
        return self.k1 != 0.0 or self.k2 != 0.0

    @property
    def centre(self) -> np.ndarray:
        """The camera centre in world coordinates, ``-R^T t``."""
        return camera_centre(self.R, self.t)

    # ----------------------------------------------------------------------- world -> pixels

    def to_camera(self, X) -> np.ndarray:
        """World points (... x 3) in the camera's frame, ``R X + t`` (... x 3; z is the depth)."""
        return np.asarray(X, float) @ self.R.T + self.t

    def project_pinhole_with_depth(self, X) -> tuple[np.ndarray, np.ndarray]:
        """(ideal pinhole pixels ... x 2, depth z ...) of world points X (... x 3); a point at depth 0
        has no pixel (inf or NaN, without a warning: the callers test z)."""
        x = self.to_camera(X)
        return self.pinhole_pixels(x), x[..., 2]

    def pinhole_pixels(self, x) -> np.ndarray:
        """Ideal pinhole pixels (... x 2) of points x (... x 3) in the camera's frame: ``K x`` divided by
        its last coordinate (inf or NaN at depth 0, without a warning)."""
        with np.errstate(divide="ignore", invalid="ignore"):
            uvw = np.asarray(x, float) @ self.K.T
            return uvw[..., :2] / uvw[..., 2:3]

    def project_pinhole(self, X) -> np.ndarray:
        """Pixels (... x 2) of world points X (... x 3) in the ideal pinhole camera K (the lens left out:
        the pixels of a photo's undistorted copy)."""
        return self.project_pinhole_with_depth(X)[0]

    def project(self, X) -> np.ndarray:
        """Pixels (... x 2) where the photo shows world points X (... x 3): through the lens, if any."""
        uv = self.project_pinhole(X)
        return distort_pixels(uv, self.K, self.k1, self.k2) if self.has_lens else uv

    # ----------------------------------------------------------------------- pixels -> world

    def ray_directions(self, uv, *, beyond_fold: str = "raise") -> np.ndarray:
        """World directions (... x 3) of the rays through photo pixels uv (... x 2), each scaled to unit
        depth (its z in the camera frame is 1), so ``centre + z d`` is the point at depth z. The lens
        is undone first (`beyond_fold` as :func:`.distortion.undistort`'s, for pixels the lens cannot
        reach)."""
        uv = np.asarray(uv, float)
        if self.has_lens:
            uv = undistort_pixels(uv, self.K, self.k1, self.k2, beyond_fold=beyond_fold)
        m = np.concatenate([uv, np.ones(uv.shape[:-1] + (1,))], axis=-1)
        return m @ np.linalg.inv(self.K).T @ self.R  # rows R^T K^-1 m

    def back_project(self, uv, depth) -> np.ndarray:
        """World points (... x 3) at camera depth `depth` (...) on the rays through pixels uv (... x 2):
        the inverse of :meth:`project` for points in front of the camera."""
        return self.centre + np.asarray(depth, float)[..., None] * self.ray_directions(uv)

    # ----------------------------------------------------------------------- Blender

    def blender(self, sensor_width: float = camera_conversion.DEFAULT_SENSOR_WIDTH) -> camera_conversion.BlenderCamera:
        """The Blender camera (lens, shift, pixel aspect, pose; render resolution = `size`) that images as
        this one does without its lens (Blender's camera is a pinhole; the lens goes to a movie clip)."""
        if self.size is None:
            raise ValueError("the camera has no image size: give size=(W, H) for Blender's camera")
        return camera_conversion.blender_camera_from_opencv(self.K, self.R, self.t, self.size, sensor_width)

    def viewplane(self) -> tuple[float, float, float, float]:
        """Blender's view plane ``(xmin, xmax, ymin, ymax)`` at depth 1 of :meth:`blender`'s camera
        rendering `size`: pixel u runs from xmin (u = 0) to xmax (u = W), v from ymax down to ymin."""
        return self.blender().viewplane()
