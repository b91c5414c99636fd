"""Meshes of the solved shapes, which photo textures each face, and texture baking. numpy only.

The add-on's scene builder (``addon/scene_builder.py``) turns a solve into
Blender objects; every decision with geometry in it is made here, so it is
tested without Blender.

Cameras and pixels follow :mod:`trapeze.core.base.conventions` (an image of W x H
pixels spans ``[0, W] x [0, H]``). Image arrays here are
``(H, W, channels)`` with row 0 at the TOP (Blender's ``Image.pixels`` runs
bottom-up: the add-on flips).

The work is in three modules, re-exported here under the names the add-on
and the tests use: :mod:`.meshes` (the shapes as meshes), :mod:`.visibility`
(views, rays, which photo textures each face, the render checks) and
:mod:`.atlas` (baking).
"""

from __future__ import annotations

from .atlas import NEUTRAL_RGBA, FaceCell, atlas_layout, bake_atlas, face_uvs, linear_from_srgb, sample_bilinear
from .atlas import premultiplied_rgba, srgb_from_linear
from .meshes import BOX_QUADS, Mesh, box_mesh, meshes_from_result, polygon_normal, trapezium_mesh, vertex_index
from .visibility import CONTACT_TOLERANCE, HIDDEN_PENALTY, Assignment, FaceView, View, assign_faces, erode
from .visibility import face_views, first_hits, masked_mean_abs_diff, mesh_triangles, pixel_rays, pixel_surface
from .visibility import projection_constants, quad_samples, texturing_map, views_from_result

__all__ = [
    "BOX_QUADS", "CONTACT_TOLERANCE", "HIDDEN_PENALTY", "NEUTRAL_RGBA", "Assignment", "FaceCell", "FaceView",
    "Mesh", "View", "assign_faces", "atlas_layout", "bake_atlas", "box_mesh", "erode", "face_uvs", "face_views",
    "first_hits", "linear_from_srgb", "masked_mean_abs_diff", "mesh_triangles", "meshes_from_result", "pixel_rays",
    "pixel_surface", "polygon_normal", "premultiplied_rgba", "projection_constants", "quad_samples",
    "sample_bilinear", "srgb_from_linear", "texturing_map", "trapezium_mesh", "vertex_index", "views_from_result",
]
