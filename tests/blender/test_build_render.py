"""The built scene, rendered from each solved camera, reproduces the photo.

Photos: ``examples/synthetic_render.py`` renders two textured boxes (smooth
3D colour noise, features ~15 px) on a checkered ground from three known
cameras (480 x 360, Cycles, 16 samples, 1.5 px filter: anti-aliased like a
photo). Marks: the exact projections of the corners. Then, in the add-on:
import, Build Scene (it solves first), and for each photo a check render
(``addon/scene_render.render_photo``: Cycles CPU, emission shading, Standard
view transform, dither 0, one sample at each pixel centre, transparent film)
compared with the photo over the meshes' area (the render's alpha, eroded by
2 px at the silhouettes): mean absolute difference under 3/255.

What the comparison can see. A face textured from the photo being rendered
gives back that photo's pixels whatever the camera (the projection comes
from the same camera object, so every pixel maps to itself): that part is
exact by construction, and the render tests geometry and cameras only
through (a) the faces textured from OTHER photos and (b) the silhouettes.
So the test also requires that part of each render (at least 10 %) be faces
textured from other photos and that those pixels alone meet the threshold,
and a leave-one-out build (the rendered photo textures nothing, so every
face it sees that another photo sees comes from that other photo: most of
the render) must meet it too. The negative control perturbs one solved
camera by 0.5 degrees (about 4 px) and must fail the threshold. A last
scene has a photo with non-square pixels (fv = 1.2 fu) and an off-centre
principal point and a portrait photo, each rendered from the other's
texture.
"""

from __future__ import annotations

import importlib
import os
import sys

import numpy as np
import pytest

from leave_one_out import render_left_out, turned_about_y

THRESHOLD = 3.0 / 255
PERTURB_DEG = 0.5  # the negative control's camera error: about 4.4 px at f = 504 px
EXAMPLES = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))), "examples")
SIZE = (480, 360)
DETAIL = 0.75  # texture features in pixels as in the 640 x 480 example


@pytest.fixture(scope="module")
def rendered_project(ext, tmp_path_factory):
    """(project path, truth): the example's two boxes and three cameras, rendered at 480 x 360."""
    if EXAMPLES not in sys.path:
        sys.path.insert(0, EXAMPLES)
    import synthetic_render as sr

    folder = str(tmp_path_factory.mktemp("synthetic"))
    path, project, truth = sr.write_synthetic_project(sr.example_scene(SIZE), folder, samples=16, detail=DETAIL)
    return path, project, truth


@pytest.fixture
def mods(ext):
    base = "bl_ext.user_default.trapeze"
    return {name: importlib.import_module(f"{base}.{name}") for name in
            ("addon.scene_builder", "addon.scene_render", "core.scene", "addon.scene_io", "addon.result_io")}


def _compare(mods, scene, pid, meshes=None, assignment=None, view=None):
    """(MAD over the eroded mesh area, MAD over the pixels textured from other photos, their fraction)."""
    rn, tx = mods["addon.scene_render"], mods["core.scene"]
    p = scene.trapeze.photos[pid]
    render = rn.render_photo(scene, pid)
    photo = rn.photo_pixels(p)
    cover = render[..., 3] > 0.5
    mad, n = tx.masked_mean_abs_diff(render[..., :3], photo[..., :3], cover, erode_px=2)
    assert n > 0.1 * cover.size / 2  # the boxes fill a fair part of the picture
    if meshes is None:
        return mad, None, None
    m = tx.erode(cover, 2)
    other = m & ~np.isin(tx.texturing_map(view, meshes, assignment), [pid, ""])
    mad_other = float(np.abs(render[..., :3] - photo[..., :3])[other].mean()) if other.any() else float("nan")
    return mad, mad_other, float(other.sum() / m.sum())


def _plan(mods, scene):
    tx, scene_io, result_io = mods["core.scene"], mods["addon.scene_io"], mods["addon.result_io"]
    result = result_io.stored_result(scene)
    project = scene_io.project_from_scene(scene)
    meshes = tx.meshes_from_result(result)
    views = {v.id: v for v in tx.views_from_result(result, project)}
    return result, meshes, views, tx.assign_faces(meshes, list(views.values()))


def test_renders_from_the_solved_cameras_match_the_photos(bscene, rendered_project, mods):
    import bpy

    path, project, truth = rendered_project
    assert bpy.ops.trapeze.import_project(filepath=path) == {"FINISHED"}
    assert bpy.ops.trapeze.build_scene() == {"FINISHED"}
    result, meshes, views, assignment = _plan(mods, bscene)
    for pid in truth.K:  # the solve recovered the cameras the photos were rendered with
        assert np.allclose(result.photos[pid].K, truth.K[pid], rtol=1e-6)
    lines = []
    for pid in truth.K:
        mad, mad_other, frac = _compare(mods, bscene, pid, meshes, assignment, views[pid])
        lines.append(f"{pid}: MAD {mad * 255:.2f}/255; from other photos {100 * frac:.0f} % of it, MAD {mad_other * 255:.2f}/255")
        assert mad < THRESHOLD, lines[-1]
        assert frac > 0.1, lines[-1]
        assert mad_other < THRESHOLD, lines[-1]
    print("render vs photo:", "; ".join(lines))


def test_leave_one_out_renders_match_the_photos(bscene, rendered_project, mods):
    """Each photo rendered from textures of the OTHER photos only.

    Faces only the rendered photo sees are left out, and so are the points
    the texturing photo itself sees through another shape (a face is
    textured from one photo, and where a box hides part of it in that photo
    the box is painted on it: the per-face choice keeps that small, it cannot
    make it vanish). Everything else must match.
    """
    import bpy

    sb, rn, tx = mods["addon.scene_builder"], mods["addon.scene_render"], mods["core.scene"]
    path, project, truth = rendered_project
    assert bpy.ops.trapeze.import_project(filepath=path) == {"FINISHED"}
    assert bpy.ops.trapeze.solve() == {"FINISHED"}
    lines = []
    for pid in truth.K:
        report = sb.build_scene(bscene, options=sb.BuildOptions(skip_photos=(pid,)))
        assert report.photo_faces.get(pid, 0) == 0
        result, meshes, views, _ = _plan(mods, bscene)
        out = render_left_out(tx, rn, bscene, pid, meshes, views)
        lines.append(f"{pid}: {100 * out.fraction:.0f} % of the meshes' area from other photos, MAD {out.mad * 255:.2f}/255 "
                     f"({100 * out.hidden.sum() / out.area.sum():.1f} % left out: hidden in the texturing photo)")
        assert out.fraction > 0.4, lines[-1]
        assert out.mad < THRESHOLD, lines[-1]
    print("leave one out:", "; ".join(lines))


def test_a_perturbed_camera_fails(bscene, rendered_project, mods):
    """Negative control: the same build from a result with one camera turned by PERTURB_DEG."""
    import bpy

    sb = mods["addon.scene_builder"]
    path, project, truth = rendered_project
    assert bpy.ops.trapeze.import_project(filepath=path) == {"FINISHED"}
    assert bpy.ops.trapeze.solve() == {"FINISHED"}
    good = mods["addon.result_io"].stored_result(bscene)
    lines = []
    for pid in truth.K:
        result = mods["addon.result_io"].stored_result(bscene)
        tilt = turned_about_y(PERTURB_DEG)
        result.photos[pid].R = tilt @ good.photos[pid].R
        result.photos[pid].t = tilt @ good.photos[pid].t  # turned about its own centre
        sb.build_scene(bscene, result)
        mad, _, _ = _compare(mods, bscene, pid)
        lines.append(f"{pid}: MAD {mad * 255:.2f}/255")
        assert mad > THRESHOLD, lines[-1]
    print("perturbed cameras, render vs photo:", "; ".join(lines))


def test_baked_textures_render_like_the_photos(bscene, rendered_project, mods):
    """The baked images (UVs) render close to the photos too: one more resampling, so a looser bound."""
    import bpy

    path, project, truth = rendered_project
    assert bpy.ops.trapeze.import_project(filepath=path) == {"FINISHED"}
    assert bpy.ops.trapeze.build_scene(bake=True, bake_size=1024) == {"FINISHED"}
    lines = []
    for pid in truth.K:
        mad, _, _ = _compare(mods, bscene, pid)
        lines.append(f"{pid}: MAD {mad * 255:.2f}/255")
        assert mad < 2 * THRESHOLD, lines[-1]
    print("baked, render vs photo:", "; ".join(lines))


def _odd_cameras_scene():
    """One box, a photo with non-square pixels (fv = 1.2 fu) and an off-centre principal point, and a portrait one."""
    import math

    from devkit import synthetic as syn

    sc = syn.Scene()
    sc.add_body("aniso", syn.K_matrix(400.0, fv=480.0, u0=172.0, v0=113.0), (320, 240), aspect=1.2, principal_point=None)
    sc.add_body("port", syn.K_matrix(330.0, u0=120.0, v0=160.0), (240, 320), principal_point="center")
    sc.add_box("box", (1.2, 0.9, 0.8), known={"angles_deg": {"ab": 90, "bc": 90, "ca": 90}, "lengths": {"a": 1.2}})
    target = (0.6, 0.45, 0.4)
    for pid, body, az, el, d in (("a", "aniso", -125, 28, 4.2), ("p", "port", -50, 33, 4.4)):
        a, e = math.radians(az), math.radians(el)
        C = np.array(target) + d * np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])
        sc.add_photo(pid, body, *syn.look_at(C, target))
    return sc


def test_non_square_pixels_shifted_principal_point_and_portrait(bscene, ext, mods, tmp_path):
    """Pixel aspect and shift on both sides: each photo rendered with the other's texture only.

    Photo ``a`` has fv = 1.2 fu and its principal point off the centre, ``p``
    is portrait: the view through ``a`` of ``p``'s projected texture (and the
    other way round) must match the photo where both see the box.
    """
    import bpy

    if EXAMPLES not in sys.path:
        sys.path.insert(0, EXAMPLES)
    import synthetic_render as sr

    sb, rn, tx = mods["addon.scene_builder"], mods["addon.scene_render"], mods["core.scene"]
    path, project, truth = sr.write_synthetic_project(_odd_cameras_scene(), str(tmp_path), samples=16, detail=0.5)
    assert bpy.ops.trapeze.import_project(filepath=path) == {"FINISHED"}
    assert bpy.ops.trapeze.solve() == {"FINISHED"}
    assert tuple(bscene.trapeze.photos["a"].pixel_aspect) == pytest.approx((1.2, 1.0))
    lines = []
    for pid, other in (("a", "p"), ("p", "a")):
        sb.build_scene(bscene, options=sb.BuildOptions(skip_photos=(pid,)))
        result, meshes, views, _ = _plan(mods, bscene)
        assert np.allclose(result.photos[pid].K, truth.K[pid], rtol=1e-6)
        assignment = tx.assign_faces(meshes, [tx.View(v.id, v.K, v.R, v.t, v.size, v.group, v.id != pid)
                                              for v in views.values()])
        render = rn.render_photo(bscene, pid)
        photo = rn.photo_pixels(bscene.trapeze.photos[pid])
        assert render.shape[:2] == photo.shape[:2] == tuple(reversed(views[pid].size))
        m = tx.erode(render[..., 3] > 0.5, 2)
        sel = m & (tx.texturing_map(views[pid], meshes, assignment) == other)
        frac = sel.sum() / m.sum()
        mad = float(np.abs(render[..., :3] - photo[..., :3])[sel].mean())
        lines.append(f"{pid} from {other}: {100 * frac:.0f} % of the box, MAD {mad * 255:.2f}/255")
        assert frac > 0.3 and mad < THRESHOLD, lines[-1]
    print("fv != fu and portrait:", "; ".join(lines))
