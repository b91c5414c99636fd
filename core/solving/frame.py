"""The world frame of a lines-only group: origin and scale from a photo's ``frame`` (fSpy's origin and reference).

Lines fix a group's world axes (the Manhattan sets' directions) but neither
its origin nor its scale: the solver puts the origin at the first photo's
camera centre and has no scale. A photo's ``frame`` states both the way fSpy
users expect (fSpy's ``computeTranslationVector`` and
``referenceDistanceHandlesWorldPositions``):

- ``origin`` [u, v]: the world origin O lies on the photo's ray through it;
- without ``reference``: O is :data:`DEFAULT_FRAME_DEPTH` units in front of the
  camera (its depth, fSpy's DEFAULT_CAMERA_DISTANCE_SCALE);
- ``reference`` {axis, anchor, handles, distance}: the anchor's ray meets the
  plane through O perpendicular to the axis in a point A; each handle is the
  point of the axis line A + s e closest to the handle's ray (on it, for
  handles marked on the line's image, as fSpy's are); O's depth is the one
  that puts the two handles ``distance`` apart.

The change is a similarity X_new = scale (X_old - O_old) with the rotation
kept (the axes are already the group's): origin and scale are gauge freedoms
of a lines-only group, so no residual changes.

Uncertainty: a camera centre in the new frame depends on the frame photo's
K and pose, the centre's old value, and the frame's own marked points. Its
covariance is propagated to first order numerically (central differences of
:func:`new_centre`) from the bundle's covariance of those parameters plus the
marking noise on the frame's points (sigma per coordinate, independent of the
bundle's marks).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..base.errors import DegenerateInputError
from ..camera.camera import Camera
from ..model.project_model import Frame, FrameReference

#: Without a reference distance, the origin is this many units in front of the frame photo's camera
#: (its depth): fSpy's DEFAULT_CAMERA_DISTANCE_SCALE, so that an fSpy project keeps fSpy's camera position.
DEFAULT_FRAME_DEPTH = 10.0

AXES = {"x": np.array([1.0, 0, 0]), "y": np.array([0, 1.0, 0]), "z": np.array([0, 0, 1.0])}


@dataclass
class Similarity:
    """X_new = scale (X_old - origin), rotation unchanged."""

    scale: float
    origin: np.ndarray  # in the old frame

    def point(self, X: np.ndarray) -> np.ndarray:
        return self.scale * (np.asarray(X, float) - self.origin)

    def translation(self, R: np.ndarray, t: np.ndarray) -> np.ndarray:
        """A camera's t in the new frame (x_cam scales with the world: s x_cam = R X_new + s (R O + t))."""
        return self.scale * (R @ self.origin + t)


def _ray(K: np.ndarray, R: np.ndarray, uv) -> np.ndarray:
    """The world direction of a pixel's ray, scaled to unit depth."""
    return Camera(K, R).ray_directions(np.asarray(uv, float))


def similarity(frame: Frame, K: np.ndarray, R: np.ndarray, C: np.ndarray, where: str = "frame") -> Similarity:
    """The similarity that puts the world origin and scale where `frame` says (K, R, C: the frame photo's camera).

    Raises :class:`DegenerateInputError` naming the field when a ray misses what it must meet.
    """
    C = np.asarray(C, float)
    origin = C + _ray(K, R, frame.origin)  # at depth 1 in the old frame; the scale makes the depth right
    if frame.reference is None:
        return Similarity(scale=DEFAULT_FRAME_DEPTH, origin=origin)
    a, b = _handle_points(frame.reference, K, R, C, origin, where)
    d0 = float(np.linalg.norm(b - a))
    if d0 < 1e-12 * np.linalg.norm(origin - C):
        raise DegenerateInputError(
            f"{where}.reference.handles: both handles meet the axis at one point: place them at the two ends "
            "of the known distance, along the axis"
        )
    return Similarity(scale=frame.reference.distance / d0, origin=origin)


def _handle_points(ref: FrameReference, K, R, C, origin, where: str):
    e = AXES[ref.axis]
    ray_a = _ray(K, R, ref.anchor)
    denom = ray_a @ e
    if abs(denom) < 1e-9 * np.linalg.norm(ray_a):
        raise DegenerateInputError(
            f"{where}.reference.anchor: its ray runs parallel to the plane through the origin perpendicular to "
            f"{ref.axis}: move the anchor to a point of that plane seen at an angle"
        )
    mu = ((origin - C) @ e) / denom
    if mu <= 0:
        raise DegenerateInputError(
            f"{where}.reference.anchor: it meets the plane through the origin perpendicular to {ref.axis} behind "
            "the camera: move the anchor onto that plane (the ground for z) in front of the camera"
        )
    A = C + mu * ray_a
    points = []
    for i, h in enumerate(ref.handles):
        ray_h = _ray(K, R, h)
        # the closest points of the axis line A + s e and the ray C + n ray_h: least squares in (s, n)
        M = np.column_stack([e, -ray_h])
        if np.linalg.cond(M) > 1e12:
            raise DegenerateInputError(
                f"{where}.reference handle {i + 1}: its ray runs along the {ref.axis} axis: move the handle away "
                "from the axis's vanishing point"
            )
        s, _ = np.linalg.lstsq(M, C - A, rcond=None)[0]
        points.append(A + s * e)
    return points


def new_centre(frame: Frame, K, R, C_frame, C, where: str = "frame") -> np.ndarray:
    """A camera centre C (old frame) in the frame `frame` defines through the frame photo's camera (K, R, C_frame)."""
    return similarity(frame, K, R, C_frame, where).point(C)


def with_points(frame: Frame, points: np.ndarray) -> Frame:
    """`frame` with its marked points replaced (origin, then anchor and handles): for the propagation."""
    points = np.asarray(points, float).reshape(-1, 2)
    out = Frame(origin=points[0])
    if frame.reference is not None:
        r = frame.reference
        out.reference = FrameReference(axis=r.axis, anchor=points[1], handles=points[2:4], distance=r.distance)
    return out


def frame_points(frame: Frame) -> np.ndarray:
    """The frame's marked points, flattened: origin (and anchor, handle 1, handle 2)."""
    pts = [frame.origin]
    if frame.reference is not None:
        pts += [frame.reference.anchor, *frame.reference.handles]
    return np.concatenate([np.asarray(p, float) for p in pts])


def centre_covariance(frame: Frame, theta: np.ndarray, cov_theta: np.ndarray,
                      centre_of: Callable[[Frame, np.ndarray], np.ndarray], sigma_px: float) -> np.ndarray:
    """First-order covariance (3x3) of a new camera centre.

    `centre_of(frame, theta)` is the new centre as a function of the solved
    parameters theta (the bundle's, whose covariance is `cov_theta`, already
    in world units squared) and the frame's marked points; those carry
    `sigma_px` per coordinate, independently of theta (`propagate`).
    """
    return propagate(lambda th, q: centre_of(with_points(frame, q), th), theta, cov_theta, frame_points(frame),
                     sigma_px)


def propagate(f: Callable[[np.ndarray, np.ndarray], np.ndarray], theta: np.ndarray, cov_theta: np.ndarray,
              pixels: np.ndarray, sigma_px: float) -> np.ndarray:
    """First-order covariance of f(theta, pixels): theta with covariance `cov_theta`, the clicked pixels (flat)
    with `sigma_px` per coordinate, independent of theta. Central differences, steps relative to each value."""
    def jac(g, x0):
        cols = []
        for j in range(len(x0)):
            h = 1e-6 * max(1.0, abs(x0[j]))
            xp, xm = x0.copy(), x0.copy()
            xp[j] += h
            xm[j] -= h
            cols.append((g(xp) - g(xm)) / (2 * h))
        return np.column_stack(cols) if cols else np.zeros((len(g(x0)), 0))

    theta, pixels = np.asarray(theta, float), np.asarray(pixels, float)
    G = jac(lambda th: f(th, pixels), theta)
    Gm = jac(lambda q: f(theta, q), pixels)
    return G @ cov_theta @ G.T + sigma_px**2 * (Gm @ Gm.T)


def apply_frames(bundle, x: np.ndarray, result, cov=None) -> None:
    """Move every lines-only group with a framed photo to that frame, in `result` (after the bundle).

    `bundle`, `x`: the solved bundle (its K, poses and layout give the frame
    photo's camera as a function of the parameters); `cov`: its
    MarginalCovariance (None: no standard deviations). A group with a box or
    trapezium keeps the frame its first shape fixes, and a second framed photo
    in one group is ignored; both with a warning.
    """
    for g in bundle.problem.groups:
        framed = [p for p in g.photos if p.frame is not None and p.id in result.photos]
        if not framed:
            continue
        if g.shapes:
            result.warnings.append(
                f"photo {framed[0].id!r}: its frame is ignored: shape {g.shapes[0].id!r} fixes the world frame of "
                "its group (a frame is for photos with lines only): remove the frame or the shape"
            )
            continue
        for p in framed[1:]:
            result.warnings.append(
                f"photo {p.id!r}: its frame is ignored: photo {framed[0].id!r} already frames its group: "
                "keep one frame a group"
            )
        photo = framed[0]
        where = f"photos[{photo.id!r}].frame"
        i = bundle.layout.photos.index(photo.id)

        def camera(xv):
            _, R, C = bundle.photo_poses(xv)
            return bundle.K(xv, photo.camera), R[i], C[i]

        K, R, C = camera(x)
        sim = similarity(photo.frame, K, R, C, where)
        for q in g.photos:
            if q.id in result.photos:
                pr = result.photos[q.id]
                pr.t = sim.translation(pr.R, pr.t)
        if result.groups and g.index < len(result.groups):
            result.groups[g.index]["frame_photo"] = photo.id
        if cov is None or result.sigma_px is None:
            continue
        # The frame photo's centre follows its K, its rotation and the frame's clicks; the other photos of a
        # lines-only group have no measured position (they stay at the frame photo's centre, std unknown).
        L = bundle.layout
        body = next(b for b in L.bodies if b.id == photo.camera)
        ob, op = L.offsets[("body", body.id)], L.offsets[("photo", photo.id)]
        idx = np.concatenate([ob + np.arange(len(body.free)), op + np.arange(L.photo_size[photo.id])])

        def centre_of(fr, theta):
            xv = x.copy()
            xv[idx] = theta
            Kv, Rv, Cv = camera(xv)
            return new_centre(fr, Kv, Rv, Cv, Cv, where)

        sigma = result.sigma_px
        Sigma = centre_covariance(photo.frame, x[idx], sigma**2 * cov.joint_block(idx), centre_of, sigma)
        result.photos[photo.id].position_std = [float(np.sqrt(max(v, 0.0))) for v in np.diag(Sigma)]
