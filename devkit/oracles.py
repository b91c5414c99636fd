"""Test oracles: second routes to what the product computes one way, for the tests to compare against.

Each was in a product module with no product caller (issue 23): Blender's projection through the view plane
(``project_blender``, beside K), the image of the absolute conic from K (``omega_from_K``, inverse of
``geometry.K_from_omega``), Blender's camera zoom from its factor (``zoom_from_fac``, inverse of
``marking.zoom_to_fac``) and every segment against every triangle (``ray_hits``, the dense form of
``visibility.segment_pair_hits``).
"""

from __future__ import annotations

import math

import numpy as np

from trapeze.core.camera.camera_conversion import BlenderCamera
from trapeze.core.scene.visibility import RAY_T_MAX, RAY_T_MIN, segment_pair_hits


def project_blender(cam: BlenderCamera, X) -> np.ndarray:
    """Pixels (N x 2, project convention) of world points through a Blender camera.

    Independent of K: it goes through the view plane, as Blender's
    ``world_to_camera_view`` does, so tests can compare the two routes.
    """
    X = np.atleast_2d(np.asarray(X, dtype=float))
    M = np.asarray(cam.matrix_world, dtype=float)
    Minv = np.linalg.inv(M)
    local = (Minv[:3, :3] @ X.T).T + Minv[:3, 3]
    xmin, xmax, ymin, ymax = cam.viewplane()
    depth = -local[:, 2]
    px, py = local[:, 0] / depth, local[:, 1] / depth
    u = (px - xmin) / (xmax - xmin) * cam.resolution_x
    v = (ymax - py) / (ymax - ymin) * cam.resolution_y
    return np.stack([u, v], axis=1)


def omega_from_K(K: np.ndarray) -> np.ndarray:
    Ki = np.linalg.inv(K)
    return Ki.T @ Ki


def zoom_from_fac(fac: float) -> float:
    """``BKE_screen_view3d_zoom_from_fac``."""
    return (math.sqrt(4.0 * fac) - math.sqrt(2.0)) * 50.0


def ray_hits(origin, targets, triangles, t_max=RAY_T_MAX, t_min=RAY_T_MIN) -> np.ndarray:
    """For segments ``origin + s (target - origin)``: does any triangle cross them at
    ``t_min < s < t_max``? (P,) bool. Möller-Trumbore, every segment against every triangle.

    ``t_max`` just under 1 lets a point on a face not be hidden by the face
    itself or by a coplanar shape lying on it (a window on a wall).
    """
    Tp = np.asarray(targets, float).reshape(-1, 3)
    tri = np.asarray(triangles, float).reshape(-1, 3, 3)
    pair_target = np.repeat(np.arange(len(Tp)), len(tri))
    pair_tri = np.tile(np.arange(len(tri)), len(Tp))
    hit = np.zeros(len(Tp), bool)
    hit[pair_target[segment_pair_hits(origin, Tp, tri, pair_target, pair_tri, t_max, t_min)]] = True
    return hit
