"""The render checks test_build_render.py and test_points_build.py share: a photo rendered from the OTHER
photos' textures compared with it where they see the surface unhidden, and the negative control's turned camera."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from devkit.oracles import ray_hits  # the dense check: every segment against every triangle


class LeftOut(NamedTuple):
    """Photo ``pid``'s render from a build it textures nothing of, over the meshes' area (``area``: the render's
    alpha eroded by 2 px at the silhouettes): ``unhidden`` the pixels textured from another photo that sees
    them, ``hidden`` those it sees only through another shape (left out of the comparison), ``mad`` the mean
    absolute difference with the photo over ``unhidden``, ``mesh`` the mesh index at each pixel."""

    area: np.ndarray
    unhidden: np.ndarray
    hidden: np.ndarray
    mad: float
    mesh: np.ndarray

    @property
    def fraction(self) -> float:
        """The part of the meshes' area compared (textured unhidden from other photos)."""
        return float(self.unhidden.sum() / self.area.sum())


def render_left_out(tx, rn, scene, pid: str, meshes, views: dict) -> LeftOut:
    """Render photo ``pid`` of ``scene``, built with ``pid`` skipped, and compare it with the photo.

    ``tx``, ``rn``: the extension's core.scene and addon.scene_render; ``meshes``, ``views`` (by photo
    id): the solve's, as core.scene makes them.
    """
    assignment = tx.assign_faces(meshes, [tx.View(v.id, v.K, v.R, v.t, v.size, v.group, v.id != pid)
                                          for v in views.values()])
    render = rn.render_photo(scene, pid)
    photo = rn.photo_pixels(scene.trapeze.photos[pid])
    area = tx.erode(render[..., 3] > 0.5, 2)
    texturing = tx.texturing_map(views[pid], meshes, assignment)
    mesh, _, X = tx.pixel_surface(views[pid], meshes)
    tris, owner = tx.mesh_triangles(meshes)
    unhidden = np.zeros(area.shape, bool)
    hidden = np.zeros(area.shape, bool)
    for q in set(assignment.used_photos()) - {pid}:
        sel = area & (texturing == q)
        for mi in np.unique(mesh[sel]):
            here = sel & (mesh == mi)
            blocked = ray_hits(views[q].center, X[here], tris[owner != mi])
            hidden[np.nonzero(here)] = blocked
            unhidden[np.nonzero(here)] = ~blocked
    mad = float(np.abs(render[..., :3] - photo[..., :3])[unhidden].mean())
    return LeftOut(area, unhidden, hidden, mad, mesh)


def turned_about_y(deg: float) -> np.ndarray:
    """The rotation by ``deg`` about a camera's own y axis: R' = T R, t' = T t turn it about its centre."""
    a = np.radians(deg)
    return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
