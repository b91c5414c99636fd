"""The built house, its roof faces included, rendered from each solved camera, reproduces its photos.

The photos are the shipped ``examples/house`` (``examples/synthetic_render.py house``: a cuboid and its gable
roof's four faces and a window face, smooth 3D colour noise, Cycles, 640 x 480), the marks the exact
projections plus 0.3 px of noise. The scene gets the photos and the box by the one loading path
(``scene_io.load_project_into_scene``) and the build takes the points and faces from a solve of the whole
project: a stored result the scene's photos and box fit (``check_result_fits``), the path of a result file
loaded into a scene. (Points and faces kept in the scene itself are tests/blender/test_points_addon.py's.)

Each photo is rendered from a build that leaves it out (it textures nothing), so the render is the other
photos' pixels through the solved geometry and cameras: the check of ``test_build_render.py``'s leave-one-out
test, under 3/255 over what the other photos see unhidden, which here includes the roof. The negative
control turns the rendered photo's camera by 0.5 degrees (about 5 px) and must fail it.
"""

from __future__ import annotations

import copy
import importlib
import os

import numpy as np
import pytest

from leave_one_out import render_left_out, turned_about_y

THRESHOLD = 3.0 / 255
PERTURB_DEG = 0.5
HOUSE = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))), "examples",
                     "house", "project.json")


def _ext(name):
    return importlib.import_module(f"bl_ext.user_default.trapeze.{name}")


@pytest.fixture
def house(bscene):
    """(project, result): the scene holds the house's photos and box; the result has its points and faces too."""
    core = _ext("core")
    project = core.load_project(HOUSE)
    shapes_only = copy.deepcopy(project)
    shapes_only.shapes = [s for s in project.shapes if s.kind not in ("point", "face")]
    _ext("addon.scene_io").load_project_into_scene(bscene, shapes_only)
    return project, core.solve(project)


def _leave_one_out(scene, project, result, pid):
    """(fraction of the meshes' area textured unhidden from other photos, its MAD, of it the faces' pixels)."""
    sb, rn, tx = (_ext(n) for n in ("addon.scene_builder", "addon.scene_render", "core.scene"))
    meshes = tx.meshes_from_result(result)
    views = {v.id: v for v in tx.views_from_result(result, project)}
    sb.build_scene(scene, result, options=sb.BuildOptions(skip_photos=(pid,)))
    out = render_left_out(tx, rn, scene, pid, meshes, views)
    faces = [i for i, mesh in enumerate(meshes) if mesh.kind == "face"]
    return out.fraction, out.mad, int((out.unhidden & np.isin(out.mesh, faces)).sum())


def test_the_built_house_with_its_roof_renders_like_its_photos(bscene, house):
    project, result = house
    assert {m.id for m in _ext("core.scene").meshes_from_result(result)} == {
        "house", "roof_s", "roof_n", "gable_w", "gable_e", "window"}
    lines, face_px = [], 0
    for pid in result.photos:
        frac, mad, px = _leave_one_out(bscene, project, result, pid)
        face_px += px
        lines.append(f"{pid}: {100 * frac:.0f} % of the meshes' area from other photos, MAD {mad * 255:.2f}/255")
        assert frac > 0.3, lines[-1]
        assert mad < THRESHOLD, lines[-1]
    assert face_px > 1000  # the faces (roof, gables, window) are part of what was compared
    print("house, leave one out:", "; ".join(lines), f"({face_px} px of faces)")


def test_a_perturbed_camera_fails_the_house(bscene, house):
    project, result = house
    tilt = turned_about_y(PERTURB_DEG)
    lines = []
    for pid in result.photos:
        bad = copy.deepcopy(result)
        bad.photos[pid].R, bad.photos[pid].t = tilt @ result.photos[pid].R, tilt @ result.photos[pid].t
        _, mad, _ = _leave_one_out(bscene, project, bad, pid)
        lines.append(f"{pid}: MAD {mad * 255:.2f}/255")
        assert mad > THRESHOLD, lines[-1]
    print("house, perturbed cameras:", "; ".join(lines))
