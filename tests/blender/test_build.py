"""Build Scene in bpy: the Trapeze collection, idempotent rebuilds, undo, a missing photo, bad input, baking.

The project is ``scenes.box_scene``: a 2 x 1.5 x 1 box (``house``) with a
rectangular ``window`` on its front, seen by a landscape, a portrait and a
non-square-pixel photo (grey images: what is tested here is the scene's
structure; ``test_build_render.py`` checks the textures by rendering).
"""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

import scenes
from trapeze import core
from devkit import synthetic as syn
from trapeze.core.image.undistort_image import undistort_image

PROP = "trapeze_build"


def _import(tmp_path, sc=None, images=True):
    import bpy

    path, project, truth = scenes.write_project(str(tmp_path), sc, images=images)
    assert bpy.ops.trapeze.import_project(filepath=path) == {"FINISHED"}
    return path, project, truth


def _counts():
    import bpy

    return {k: len(getattr(bpy.data, k)) for k in ("objects", "meshes", "materials", "images", "collections", "cameras")}


def _face_photo(ob, f):
    """The photo id a face's material projects ('' for the neutral material)."""
    tag = ob.data.materials[ob.data.polygons[f].material_index][PROP]
    return tag[len("photo:"):] if tag.startswith("photo:") else ("" if tag == "neutral" else tag)


def test_build_makes_the_collection(bscene, tmp_path):
    import bpy

    _, project, truth = _import(tmp_path)
    units = (bscene.unit_settings.system, bscene.unit_settings.scale_length, bscene.unit_settings.length_unit)
    assert bpy.ops.trapeze.build_scene() == {"FINISHED"}  # no result yet: it solves first
    tz = bscene.trapeze
    result = core.result_from_dict(json.loads(tz.result))
    coll = bpy.data.collections["Trapeze"]
    assert coll.name in bscene.collection.children
    names = sorted(o.name for o in coll.objects)
    assert names == sorted(["land", "port", "aniso", "house", "window"])
    for p in tz.photos:  # the photo cameras moved into the collection, as the solve set them
        assert p.object.name in coll.objects and p.object.name not in bscene.collection.objects
        C = -truth.R[p.name].T @ truth.t[p.name]
        assert np.allclose(np.array(p.object.matrix_world.translation), C, atol=1e-4)
        assert p.object.data.background_images[0].image is not None
    # the box: vertex i + 2j + 4k at corner "ijk", six outward quads
    house = coll.objects["house"]
    me = house.data
    assert (len(me.vertices), len(me.polygons)) == (8, 6)
    assert all(len(poly.vertices) == 4 for poly in me.polygons)
    for lab in core.BOX_LABELS:
        i, j, k = map(int, lab)
        assert np.allclose(np.array(me.vertices[i + 2 * j + 4 * k].co), truth.corners["house"][core.BOX_LABELS.index(lab)], atol=1e-5)
    centre = np.mean([np.array(v.co) for v in me.vertices], axis=0)
    for poly in me.polygons:
        assert np.array(poly.normal) @ (np.array(poly.center) - centre) > 0
    assert house.matrix_world == house.matrix_world.Identity(4)
    # the window: X1, X2, X4, X3
    win = np.array([np.array(v.co) for v in coll.objects["window"].data.vertices])
    assert np.allclose(win, result.shapes["window"].points()[[0, 1, 3, 2]], atol=1e-5)
    # materials: each face's photo is one that sees it; the projection is from that photo's camera
    for ob in (house, coll.objects["window"]):
        for f, poly in enumerate(ob.data.polygons):
            mat = ob.data.materials[poly.material_index]
            pid = _face_photo(ob, f)
            if pid:
                tc = next(n for n in mat.node_tree.nodes if n.type == "TEX_COORD")
                assert tc.object == tz.photos[pid].object
                img = next(n for n in mat.node_tree.nodes if n.type == "TEX_IMAGE").image
                assert img == tz.photos[pid].object.data.background_images[0].image
    assert _face_photo(house, 0) == ""  # k0, the bottom: no photo sees it
    assert {_face_photo(house, f) for f in range(6)} - {""}  # the others come from photos
    assert (bscene.unit_settings.system, bscene.unit_settings.scale_length, bscene.unit_settings.length_unit) == units


def test_second_build_updates_in_place(bscene, tmp_path):
    import bpy

    _import(tmp_path)
    assert bpy.ops.trapeze.build_scene() == {"FINISHED"}
    before = _counts()
    ids = {o.name: o.as_pointer() for o in bpy.data.collections["Trapeze"].objects}
    mats = sorted(m.name for m in bpy.data.materials)
    assert bpy.ops.trapeze.build_scene() == {"FINISHED"}
    assert bpy.ops.trapeze.build_scene(solve=True) == {"FINISHED"}
    assert _counts() == before
    assert {o.name: o.as_pointer() for o in bpy.data.collections["Trapeze"].objects} == ids
    assert sorted(m.name for m in bpy.data.materials) == mats
    # baking and back: the baked materials and images go away again
    assert bpy.ops.trapeze.build_scene(bake=True, bake_size=64) == {"FINISHED"}
    assert bpy.ops.trapeze.build_scene() == {"FINISHED"}
    assert _counts() == before


def test_build_leaves_everything_else_alone(bscene, tmp_path):
    import bpy

    _import(tmp_path)
    mine = bpy.data.meshes.new("mine")
    mine.from_pydata([(0, 0, 0), (1, 0, 0), (0, 1, 0)], [], [(0, 1, 2)])
    mat = bpy.data.materials.new("My material")
    mine.materials.append(mat)
    cube = bpy.data.objects.new("house", mine)  # takes the name the box would have
    bscene.collection.objects.link(cube)
    cube.location = (5, 6, 7)
    assert bpy.ops.trapeze.build_scene() == {"FINISHED"}
    guest = bpy.data.objects.new("guest", None)  # the user's own object in our collection
    bpy.data.collections["Trapeze"].objects.link(guest)
    assert bpy.ops.trapeze.build_scene() == {"FINISHED"}
    assert cube.name == "house" and tuple(cube.location) == (5, 6, 7) and cube.data == mine
    assert len(mine.vertices) == 3 and list(mine.materials) == [mat]
    assert cube.name in bscene.collection.objects and cube.name not in bpy.data.collections["Trapeze"].objects
    assert guest.name in bpy.data.collections["Trapeze"].objects
    box = next(o for o in bpy.data.collections["Trapeze"].objects if o.get(PROP) == "shape:house")
    assert box.name != "house" and len(box.data.vertices) == 8


def test_undo_restores_the_scene(bscene, ui, tmp_path):
    import bpy

    _import(tmp_path)
    assert bpy.ops.trapeze.solve() == {"FINISHED"}
    with bpy.context.temp_override(**ui):
        bpy.ops.ed.undo_push(message="before build")
        before = _counts()
        cams = {p.name: tuple(map(tuple, p.object.matrix_world)) for p in bpy.context.scene.trapeze.photos}
        assert bpy.ops.trapeze.build_scene() == {"FINISHED"}
        assert "Trapeze" in bpy.data.collections and "house" in bpy.data.objects
        # Blender pushes the operator's own step when a user runs it; from a script in
        # background mode the step is pushed here instead (as in test_operators).
        bpy.ops.ed.undo_push(message="build")
        bpy.ops.ed.undo()
        sc = bpy.context.scene
        assert "Trapeze" not in bpy.data.collections and "house" not in bpy.data.objects
        assert _counts() == before
        assert all(p.object.name in sc.collection.objects for p in sc.trapeze.photos)
        assert {p.name: tuple(map(tuple, p.object.matrix_world)) for p in sc.trapeze.photos} == cams
        bpy.ops.ed.redo()
        assert "house" in bpy.data.objects and len(bpy.data.objects["house"].data.vertices) == 8


def _front_back_scene():
    """One box seen from two opposite sides: each photo sees faces the other does not."""
    sc = syn.Scene()
    K = syn.K_matrix(900.0, u0=400.0, v0=300.0)
    sc.add_body("cam", K, (800, 600), principal_point="center")
    sc.add_box("box", (1.6, 1.2, 1.0), known={"angles_deg": {"ab": 90, "bc": 90, "ca": 90}})
    target = (0.8, 0.6, 0.5)
    for pid, centre in {"front": (-2.6, -3.4, 2.6), "back": (4.2, 4.6, 2.8)}.items():
        R, t = syn.look_at(centre, target)
        sc.add_photo(pid, "cam", R, t)
    return sc


def test_missing_photo_leaves_its_faces_neutral(bscene, tmp_path, capfd):
    import bpy

    _import(tmp_path, _front_back_scene())
    assert bpy.ops.trapeze.build_scene() == {"FINISHED"}
    box = bpy.data.objects["box"]
    full = {box.data.polygons[f].index: _face_photo(box, f) for f in range(6)}
    names = ("k0", "k1", "j0", "j1", "i0", "i1")
    seen_by = {n: full[i] for i, n in enumerate(names)}
    assert seen_by["j0"] == seen_by["i0"] == "front" and seen_by["j1"] == seen_by["i1"] == "back"
    capfd.readouterr()
    # the back photo's file disappears
    os.remove(tmp_path / "images" / "back.png")
    back_img = bscene.trapeze.photos["back"].object.data.background_images[0].image
    back_img.reload()
    assert bpy.ops.trapeze.build_scene() == {"FINISHED"}
    out = capfd.readouterr()
    text = out.out + out.err
    assert "photo 'back'" in text and "missing or unreadable" in text and "back.png" in text
    assert "the faces only it sees stay neutral" in text
    now = {n: _face_photo(box, i) for i, n in enumerate(names)}
    assert now["j1"] == now["i1"] == ""  # only the missing photo saw them: neutral
    assert now["j0"] == now["i0"] == "front" and now["k1"] == "front"  # the top falls back to the other photo
    assert "Trapeze Photo back" not in bpy.data.materials or bpy.data.materials["Trapeze Photo back"].users == 0
    # the camera of the missing photo is still there, solved
    assert bscene.trapeze.photos["back"].object.name in bpy.data.collections["Trapeze"].objects


def _snapshot():
    import bpy

    return (
        sorted(o.name for o in bpy.data.objects),
        sorted(c.name for c in bpy.data.collections),
        sorted(m.name for m in bpy.data.materials),
        {o.name: tuple(map(tuple, o.matrix_world)) for o in bpy.data.objects},
        bpy.context.scene.trapeze.result,
    )


def test_bad_input_reports_one_line_and_changes_nothing(bscene, tmp_path):
    import bpy

    assert not bpy.ops.trapeze.build_scene.poll()  # no photos
    sc = scenes.box_scene(photos=("land",), window=False)
    sc.shapes[0].known = {}  # no priors: one photo of a box cannot be solved
    _import(tmp_path, sc)
    before = _snapshot()
    with pytest.raises(RuntimeError) as info:
        bpy.ops.trapeze.build_scene()
    msg = str(info.value)
    assert "Traceback" not in msg and msg.count("\n") <= 1 and "Error" in msg
    assert _snapshot() == before


def test_a_stale_result_is_solved_again(bscene, tmp_path):
    import bpy

    _import(tmp_path)
    assert bpy.ops.trapeze.solve() == {"FINISHED"}
    tz = bscene.trapeze
    m = next(m for m in tz.shapes["house"].marks if m.photo == "land" and m.label == "111")
    m.co = (m.co[0] + 3.0, m.co[1])  # a user drags a mark: the result is stale
    tz.result_stale = True
    old = tz.result
    assert bpy.ops.trapeze.build_scene() == {"FINISHED"}
    assert tz.result != old and not tz.result_stale


def test_bake_gives_uvs_one_image_per_object_and_exports(bscene, tmp_path):
    import bpy

    _import(tmp_path)
    assert bpy.ops.trapeze.build_scene(bake=True, bake_size=128) == {"FINISHED"}
    shapes = [o for o in bpy.data.collections["Trapeze"].objects if o.type == "MESH"]
    assert sorted(o.name for o in shapes) == ["house", "window"]
    for ob in shapes:
        me = ob.data
        assert len(me.materials) == 1 and me.materials[0][PROP] == f"baked:{ob.name}"
        assert [uv.name for uv in me.uv_layers] == ["UVMap"]
        uv = np.array([d.uv[:] for d in me.uv_layers[0].data])
        assert np.all((uv >= 0) & (uv <= 1))
        img = next(n for n in me.materials[0].node_tree.nodes if n.type == "TEX_IMAGE").image
        assert tuple(img.size) == (128, 128) and img.packed_file is not None
    gltf = str(tmp_path / "scene.gltf")
    bpy.ops.export_scene.gltf(filepath=gltf, export_format="GLTF_SEPARATE")
    doc = json.load(open(gltf, encoding="utf-8"))
    mats = {m["name"]: m for m in doc["materials"]}
    for name in ("Trapeze Baked house", "Trapeze Baked window"):
        assert "baseColorTexture" in mats[name]["pbrMetallicRoughness"]
        assert "KHR_materials_unlit" in mats[name].get("extensions", {})
    assert len(doc["images"]) == 2
    assert all("TEXCOORD_0" in p["attributes"] for m in doc["meshes"] for p in m["primitives"])
    fbx = str(tmp_path / "scene.fbx")
    bpy.ops.export_scene.fbx(filepath=fbx, path_mode="COPY", embed_textures=True)
    data = open(fbx, "rb").read()
    for name in (b"Trapeze Baked house", b"Trapeze Baked window"):  # the exporter found each image (Principled BSDF)
        assert name + b"\x00\x01Material" in data and name + b"\x00\x01Video" in data


def test_a_photo_solved_with_lens_distortion_is_built_from_its_undistorted_copy(bscene, tmp_path):
    """The photos go through a barrel lens the solve estimates: each camera's background and its projected
    material are a packed undistorted copy (core.image.undistort_image of the photo, same size and K); the photo's
    file stays the original, and a second build undistorts the original again, not the copy."""
    import bpy

    sc = scenes.box_scene(photos=("land", "port"))
    for b in sc.bodies:
        b.priors["distortion"] = None
        b.lens = (-0.15, 0.02)
    path, project, _ = scenes.write_project(str(tmp_path), sc, images=True)
    from PIL import Image

    for p in project.photos:  # a pattern, so that undistorting moves pixels visibly
        u, v = np.meshgrid(np.arange(p.size[0]), np.arange(p.size[1]))
        rgb = np.stack([(u * 7) % 256, (v * 5) % 256, ((u + v) * 3) % 256], axis=-1).astype(np.uint8)
        Image.fromarray(rgb).save(os.path.join(str(tmp_path), "images", f"{p.id}.png"))
    assert bpy.ops.trapeze.import_project(filepath=path) == {"FINISHED"}
    tz = bscene.trapeze
    assert bpy.ops.trapeze.build_scene() == {"FINISHED"}
    result = core.result_from_dict(json.loads(tz.result))
    for p in tz.photos:
        d = result.photos[p.name].distortion
        assert abs(d.k1 + 0.15) < 1e-5 and abs(d.k2 - 0.02) < 1e-4, d
        copy = p.object.data.background_images[0].image
        assert copy[PROP] == f"undistorted:{p.name}" and copy.packed_file is not None
        assert tuple(copy.size) == tuple(p.size) and p.filepath.endswith(f"{p.name}.png")
        w, h = copy.size
        pixels = np.empty(w * h * 4, np.float32)
        copy.pixels.foreach_get(pixels)
        pixels = pixels.reshape(h, w, 4)[::-1]
        original = bpy.data.images.load(bpy.path.abspath(p.filepath), check_existing=True)
        o = np.empty(w * h * 4, np.float32)
        original.pixels.foreach_get(o)
        expected = undistort_image(o.reshape(h, w, 4)[::-1], result.photos[p.name].K, d.k1, d.k2)
        np.testing.assert_allclose(pixels, np.clip(expected, 0, 1), atol=1 / 255)  # (stored in 8 bits)
        assert np.abs(pixels - o.reshape(h, w, 4)[::-1]).max() > 0.5  # and it is not the photo
        assert pixels[..., 3].min() > 0.99  # a barrel lens: every undistorted pixel comes from inside the photo
    coll = bpy.data.collections["Trapeze"]
    for ob in (coll.objects["house"], coll.objects["window"]):
        for f in range(len(ob.data.polygons)):
            pid = _face_photo(ob, f)
            if pid:
                mat = ob.data.materials[ob.data.polygons[f].material_index]
                img = next(n for n in mat.node_tree.nodes if n.type == "TEX_IMAGE").image
                assert img[PROP] == f"undistorted:{pid}"
    before = {p.name: p.object.data.background_images[0].image.name for p in tz.photos}
    assert bpy.ops.trapeze.build_scene() == {"FINISHED"}
    assert {p.name: p.object.data.background_images[0].image.name for p in tz.photos} == before
    assert sum(1 for img in bpy.data.images if str(img.get(PROP, "")).startswith("undistorted:")) == 2
