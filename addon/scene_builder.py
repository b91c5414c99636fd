"""Build the solved scene: the ``Trapeze`` collection of photo cameras, shape meshes and projected textures.

The operator ``trapeze.build_scene`` and the batch command ``trapeze build``
(:mod:`.batch`) both call :func:`plan_build` then :func:`apply_build`. The
plan does everything that can fail (reading the result, the images, the
geometry and which photo textures each face: ``core.scene``) without
touching the scene; applying it only writes Blender data. So a refused build
leaves the scene as it was.

What the collection holds (found again by the ID property ``trapeze_build``
on everything the builder made, so a second build updates in place and never
duplicates; whatever else is in the collection or the file is left alone):

- each photo's camera object (the one the solve sets), linked into the
  collection (and out of the scene's top collection, where import put it),
  with its photo as background: all a lines-only project (an imported fSpy
  file, whose lines measure no shape) builds;
- ``<shape id>``: a mesh object per solved shape (``"shape:<id>"``), in world
  units of the solution; boxes have 8 vertices (``i + 2j + 4k`` at corner
  ``"ijk"``) and 6 outward quads, trapezia one quad X1, X2, X4, X3;
- materials ``Trapeze Photo <id>`` (``"photo:<id>"``): emission of the photo,
  projected in the shader from the photo's camera object (Texture Coordinate
  node, ``object`` = the camera; ``core.scene.projection_constants``),
  transparent outside the photo's frame and behind the camera, where the
  neutral colour shows; ``Trapeze Neutral`` (``"neutral"``) for faces no photo
  sees. Each face's material is the photo ``core.scene.assign_faces``
  picks for it;
- for a photo solved with lens distortion (``result.photos[id].distortion``):
  an image ``Trapeze Undistorted <id>`` (``"undistorted:<id>"``), the photo
  as the solved pinhole camera sees it (same size and K,
  ``core.image.undistort_image``; black and transparent past the photo's edge),
  packed into the .blend (it is derived: a saved .blend carries it, and
  nothing is written beside the photos). It is the photo camera's background
  and what that photo's projected material (or the bake) samples, so the
  pinhole cameras and textures line up with it; the original stays the
  photo's file, which marks refer to and the next build reads again;
  and a movie clip ``Trapeze Clip <id>`` (``"clip:<id>"``) of the photo's
  file whose tracking camera has the solved focal length, principal point
  and k1, k2 (``addon.movie_clips``), for a user who tracks with the lens;
- with ``bake``: an image ``Trapeze Baked <id>`` per object (packed into the
  .blend) with a ``UVMap`` and a material ``Trapeze Baked <id>`` made the way
  the glTF exporter reads an unlit material (and a Principled BSDF on a
  second, inactive output for FBX/OBJ exporters), instead of the projections.

Scene units are never changed.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field

import bpy
import numpy as np
from mathutils import Matrix

from .. import core
from ..core import scene as tx
from ..core.image.undistort_image import undistort_image
from . import camera_view, movie_clips, result_io, scene_io
from .pixels import image_pixels, set_image_pixels  # the photos' pixels in one encoding (sRGB), whatever their format

COLLECTION = "Trapeze"
PROP = "trapeze_build"
UV_NAME = "UVMap"
NEUTRAL_NAME = "Trapeze Neutral"
#: The side of a baked image, in pixels (at the largest, an object's atlas is 16384^2 x 4 floats while it bakes).
MIN_BAKE_SIZE, MAX_BAKE_SIZE = 16, 16384


@dataclass
class BuildOptions:
    bake: bool = False
    bake_size: int = 1024
    samples: int = 16  # per face side, for the visibility scoring
    skip_photos: tuple = ()  # photos that texture nothing (their cameras are still built)


@dataclass
class BuildPlan:
    project: core.Project
    result: core.Result
    meshes: list
    views: dict
    assignment: tx.Assignment
    images: dict  # photo id -> bpy Image (loaded) for usable photos
    options: BuildOptions
    warnings: list = field(default_factory=list)
    baked: dict = field(default_factory=dict)  # shape id -> (cells, atlas array)
    timings: dict = field(default_factory=dict)
    undistorted: dict = field(default_factory=dict)  # photo id -> (H, W, 4) pixels, photos with lens distortion


@dataclass
class BuildReport:
    warnings: list
    objects: list  # shape object names
    cameras: list
    neutral_faces: dict  # shape id -> face names left neutral
    photo_faces: dict  # photo id -> number of faces it textures
    timings: dict


def no_progress(*_args, **_kw):
    """The progress callback of a build nobody watches (the operators pass theirs)."""


# ----------------------------------------------------------------------------- images


def photo_image(p, load: bool = True):
    """The photo's image datablock with pixels, or None (missing/unreadable file)."""
    ob = p.object
    img = None
    if ob is not None and ob.type == "CAMERA" and len(ob.data.background_images):
        img = ob.data.background_images[0].image
        if img is not None and str(img.get(PROP, "")).startswith("undistorted:"):
            img = None  # a build's undistorted copy shows there: the photo is its file
    if img is None and load and p.filepath:
        path = bpy.path.abspath(p.filepath)
        if os.path.isfile(path):
            try:
                img = bpy.data.images.load(path, check_existing=True)
            except RuntimeError:
                img = None
    if img is None:
        return None
    try:
        w, h = img.size
    except (ReferenceError, AttributeError):
        return None
    if w <= 0 or h <= 0:
        return None
    return img


def undistorted_pixels(img, photo_result, size) -> np.ndarray:
    """The photo's pixels (H, W, 4, row 0 at the top) as its solved pinhole camera sees them: the lens
    distortion removed, same size and K (K scaled to the image where its size is not the project's)."""
    array = image_pixels(img)
    h, w = array.shape[:2]
    K = np.diag([w / size[0], h / size[1], 1.0]) @ photo_result.K
    d = photo_result.distortion
    return undistort_image(array, K, d.k1, d.k2)


def _undistorted_image(pid: str, array: np.ndarray, photo_result):
    """The packed image ``Trapeze Undistorted <pid>`` holding `array` (made, or updated in place), with the
    lens it removed recorded on it (the camera view draws and clicks marks through it)."""
    img = _packed_image(f"undistorted:{pid}", f"Trapeze Undistorted {pid}", array, alpha=True)
    d = photo_result.distortion
    camera_view.record_shown_lens(img, photo_result.K, d.k1, d.k2)
    return img


# ----------------------------------------------------------------------------- plan


def plan_build(scene, result=None, options: BuildOptions | None = None, progress=no_progress, project=None) -> BuildPlan:
    """Everything the build needs, computed without changing the scene; raises core.TrapezeError.

    ``result``: a core.Result (default: the scene's stored one); ``project``: the scene's (when at hand).
    """
    options = options or BuildOptions()
    t0 = time.perf_counter()
    tz = scene.trapeze
    project = project or scene_io.project_from_scene(scene)
    if result is None:
        result = result_io.stored_result(scene)
        if result is None:
            raise core.TrapezeError("the scene is not solved yet: press Solve (or build with solve=True) first")
    result_io.check_result_fits(scene, result)
    if not result.photos:
        raise core.TrapezeError("the solution places no photo, so there is nothing to build: mark a box, a trapezium "
                                "or lines in a photo and solve again")
    # A lines-only project (an imported fSpy file) places no shape: its build is the cameras with their photos.
    if not MIN_BAKE_SIZE <= int(options.bake_size) <= MAX_BAKE_SIZE:
        raise core.TrapezeError(f"bake size {options.bake_size}: use {MIN_BAKE_SIZE} to {MAX_BAKE_SIZE} pixels")
    for sid, s in result.shapes.items():
        if not np.all(np.isfinite(s.points())):
            raise core.TrapezeError(f"shape {sid!r}: the solution has non-finite corners: solve again")
    warnings = []
    images = {}
    meshes = tx.meshes_from_result(result)
    # A lines-only project (an fSpy import, detected lines) builds no face: a missing image costs its camera's picture.
    lost = ("the faces only it sees stay neutral" if any(len(m.faces) for m in meshes)
            else "its camera shows no picture")
    n = len(tz.photos)
    for i, p in enumerate(tz.photos):
        progress("checking images", i + 1, n, p.name)
        if p.name not in result.photos:
            continue
        img = photo_image(p)
        if img is None:
            where = bpy.path.abspath(p.filepath) if p.filepath else "(no image file given)"
            warnings.append(
                f"photo {p.name!r}: image {where} is missing or unreadable: {lost}; fix the path and "
                "build again"
            )
            continue
        if tuple(img.size) != tuple(p.size):
            warnings.append(
                f"photo {p.name!r}: the image is {img.size[0]}x{img.size[1]} but the project says "
                f"{p.size[0]}x{p.size[1]}: it is stretched to the project's size"
            )
        images[p.name] = img
    undistorted = {}
    lensed = [pid for pid in images if result.photos[pid].distortion is not None]
    for i, pid in enumerate(lensed):
        progress("undistorting photos", i + 1, len(lensed), pid)
        undistorted[pid] = undistorted_pixels(images[pid], result.photos[pid], tuple(tz.photos[pid].size))
    t1 = time.perf_counter()
    skip = set(options.skip_photos)
    views = tx.views_from_result(result, project, usable={pid: pid not in skip for pid in images})
    progress("choosing the photo for each face", 1, 1, "")
    assignment = tx.assign_faces(meshes, views, samples=int(options.samples))
    t2 = time.perf_counter()
    plan = BuildPlan(project, result, meshes, {v.id: v for v in views}, assignment, images, options, warnings,
                     undistorted=undistorted)
    if options.bake:
        pixels = {}
        order = [p.name for p in tz.photos]
        used = sorted(assignment.used_photos(), key=order.index)
        for i, pid in enumerate(used):
            progress("reading photos", i + 1, len(used), pid)
            pixels[pid] = undistorted[pid] if pid in undistorted else image_pixels(images[pid])
        for i, m in enumerate(meshes):
            progress("baking", i + 1, len(meshes), m.id)
            cells = tx.atlas_layout(m, int(options.bake_size))  # a TrapezeError where the bake is too small
            atlas = tx.bake_atlas(m, cells, int(options.bake_size), assignment.photos[m.id], plan.views, pixels)
            plan.baked[m.id] = (cells, atlas)
    plan.timings = {"images": t1 - t0, "visibility": t2 - t1, "bake": time.perf_counter() - t2}
    return plan


# ----------------------------------------------------------------------------- apply


def _find(collection, tag: str):
    for idb in collection:
        if idb.get(PROP) == tag:
            return idb
    return None


def ensure_collection(scene):
    coll = None
    for c in bpy.data.collections:
        if c.get(PROP) == "collection" and c.name == COLLECTION:
            coll = c
            break
    if coll is None:
        coll = next((c for c in bpy.data.collections if c.get(PROP) == "collection"), None)
    if coll is None:
        coll = bpy.data.collections.new(COLLECTION)
        coll[PROP] = "collection"
    if coll.name not in scene.collection.children:
        scene.collection.children.link(coll)
    return coll


def _new_material(name: str, tag: str):
    mat = _find(bpy.data.materials, tag)
    if mat is None:
        mat = bpy.data.materials.new(name)
        mat[PROP] = tag
    if bpy.app.version < (5, 0, 0):
        mat.use_nodes = True
    mat.node_tree.nodes.clear()
    return mat


def _neutral_rgb():
    # the neutral colour is sRGB-encoded (like the photos' pixels); shader colours are linear
    return tuple(float(c) for c in tx.linear_from_srgb(tx.NEUTRAL_RGBA[:3])) + (1.0,)


def neutral_material():
    mat = _new_material(NEUTRAL_NAME, "neutral")
    nt = mat.node_tree
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    out.location = (400, 0)
    em = nt.nodes.new("ShaderNodeEmission")
    em.location = (0, 0)
    em.inputs["Color"].default_value = _neutral_rgb()
    _unlit_output(nt, em, out)
    mat.diffuse_color = _neutral_rgb()
    return mat


def _unlit_output(nt, emission, out):
    """Emission seen by camera rays only (the glTF exporter's unlit pattern)."""
    lp = nt.nodes.new("ShaderNodeLightPath")
    lp.location = (emission.location[0], emission.location[1] + 300)
    tr = nt.nodes.new("ShaderNodeBsdfTransparent")
    tr.location = (emission.location[0], emission.location[1] + 120)
    mix = nt.nodes.new("ShaderNodeMixShader")
    mix.location = (emission.location[0] + 200, emission.location[1] + 50)
    nt.links.new(lp.outputs["Is Camera Ray"], mix.inputs[0])
    nt.links.new(tr.outputs[0], mix.inputs[1])
    nt.links.new(emission.outputs[0], mix.inputs[2])
    nt.links.new(mix.outputs[0], out.inputs["Surface"])


def _socket(sockets, name: str, kind: str):
    """The Mix node's sockets share names across its modes: pick by name and type."""
    return next(s for s in sockets if s.name == name and s.type == kind)


def _math(nt, op, a, b, c=None, loc=(0, 0)):
    n = nt.nodes.new("ShaderNodeMath")
    n.operation = op
    n.location = loc
    for i, v in enumerate((a, b, c)):
        if v is None:
            continue
        if isinstance(v, (int, float)):
            n.inputs[i].default_value = float(v)
        else:
            nt.links.new(v, n.inputs[i])
    return n.outputs[0]


def photo_material(pid: str, camera_ob, image, K, size):
    """Emission of the photo, projected per pixel from ``camera_ob`` (see core.scene.projection_constants)."""
    mat = _new_material(f"Trapeze Photo {pid}", f"photo:{pid}")
    nt = mat.node_tree
    c = tx.projection_constants(K, size)
    tc = nt.nodes.new("ShaderNodeTexCoord")
    tc.object = camera_ob
    tc.location = (-1200, 0)
    sep = nt.nodes.new("ShaderNodeSeparateXYZ")
    sep.location = (-1000, 0)
    nt.links.new(tc.outputs["Object"], sep.inputs[0])
    x, y, z = sep.outputs[0], sep.outputs[1], sep.outputs[2]
    negz = _math(nt, "MULTIPLY", z, -1.0, loc=(-800, -200))
    xp = _math(nt, "DIVIDE", x, negz, loc=(-600, 100))  # x / -z
    yp = _math(nt, "DIVIDE", y, z, loc=(-600, -100))  # (-y) / (-z)
    u1 = _math(nt, "MULTIPLY_ADD", yp, c["u_y"], c["u_c"], loc=(-400, 150))
    u = _math(nt, "MULTIPLY_ADD", xp, c["u_x"], u1, loc=(-200, 150))
    v = _math(nt, "MULTIPLY_ADD", yp, c["v_y"], c["v_c"], loc=(-200, -50))
    front = _math(nt, "GREATER_THAN", negz, 0.0, loc=(-200, -250))
    comb = nt.nodes.new("ShaderNodeCombineXYZ")
    comb.location = (0, 50)
    nt.links.new(u, comb.inputs[0])
    nt.links.new(v, comb.inputs[1])
    tex = nt.nodes.new("ShaderNodeTexImage")
    tex.location = (200, 100)
    tex.image = image
    tex.extension = "CLIP"
    tex.interpolation = "Linear"
    nt.links.new(comb.outputs[0], tex.inputs["Vector"])
    alpha = _math(nt, "MULTIPLY", tex.outputs["Alpha"], front, loc=(450, -150))
    mix = nt.nodes.new("ShaderNodeMix")
    mix.data_type = "RGBA"
    mix.location = (650, 50)
    nt.links.new(alpha, mix.inputs["Factor"])
    _socket(mix.inputs, "A", "RGBA").default_value = _neutral_rgb()
    nt.links.new(tex.outputs["Color"], _socket(mix.inputs, "B", "RGBA"))
    em = nt.nodes.new("ShaderNodeEmission")
    em.location = (850, 50)
    nt.links.new(_socket(mix.outputs, "Result", "RGBA"), em.inputs["Color"])
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    out.location = (1300, 50)
    _unlit_output(nt, em, out)
    mat.diffuse_color = _neutral_rgb()
    return mat


def baked_material(sid: str, image):
    """The baked image through UVs: unlit for glTF, plus a Principled BSDF on an inactive output."""
    mat = _new_material(f"Trapeze Baked {sid}", f"baked:{sid}")
    nt = mat.node_tree
    uvn = nt.nodes.new("ShaderNodeUVMap")
    uvn.uv_map = UV_NAME
    uvn.location = (-500, 0)
    tex = nt.nodes.new("ShaderNodeTexImage")
    tex.image = image
    tex.interpolation = "Linear"
    tex.extension = "EXTEND"
    tex.location = (-300, 0)
    nt.links.new(uvn.outputs["UV"], tex.inputs["Vector"])
    em = nt.nodes.new("ShaderNodeEmission")
    em.location = (0, 0)
    nt.links.new(tex.outputs["Color"], em.inputs["Color"])
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    out.location = (400, 0)
    _unlit_output(nt, em, out)
    bsdf = nt.nodes.new("ShaderNodeBsdfPrincipled")
    bsdf.location = (0, -400)
    nt.links.new(tex.outputs["Color"], bsdf.inputs["Base Color"])
    out2 = nt.nodes.new("ShaderNodeOutputMaterial")
    out2.location = (400, -400)
    out2.label = "For exporters that read a Principled BSDF (FBX, OBJ)"
    nt.links.new(bsdf.outputs[0], out2.inputs["Surface"])
    out.is_active_output = True
    nt.nodes.active = tex
    return mat


def _baked_image(sid: str, atlas: np.ndarray):
    return _packed_image(f"baked:{sid}", f"Trapeze Baked {sid}", atlas, alpha=False)


def _packed_image(tag: str, name: str, array: np.ndarray, alpha: bool):
    """The packed image tagged `tag` holding `array` (H, W, 4): updated in place, or made anew (`name`)
    where there is none of that size, so a rebuild reuses what the last build made."""
    h, w = array.shape[:2]
    img = _find(bpy.data.images, tag)
    if img is not None and tuple(img.size) != (w, h):
        bpy.data.images.remove(img)
        img = None
    if img is None:
        img = bpy.data.images.new(name, w, h, alpha=alpha)
        img[PROP] = tag
    set_image_pixels(img, array)
    img.pack()
    return img


def _shape_object(coll, sid: str, warnings: list):
    tag = f"shape:{sid}"
    # the builder's own object; a copy the user made of it (Shift+D copies the tag) comes second
    mine = sorted((o for o in coll.objects if o.get(PROP) == tag and o.type == "MESH"), key=lambda o: o.name != sid)
    ob = mine[0] if mine else None
    if ob is None:
        me = bpy.data.meshes.new(sid)
        me[PROP] = tag
        ob = bpy.data.objects.new(sid, me)
        ob[PROP] = tag
        coll.objects.link(ob)
        if ob.name != sid:
            warnings.append(_name_clash(coll, sid, ob.name))
    return ob


def _name_clash(coll, sid: str, got: str) -> str:
    """Why the shape's new object is not called ``sid``: say what really holds the name."""
    other = bpy.data.objects.get(sid)
    if other is None:  # no object has the name: Blender cut it (63 bytes before 5.0, 255 since)
        return f"shape {sid!r}: the id is longer than a Blender name; its mesh is called {got!r}"
    where = "in the Trapeze collection" if other.name in coll.objects else "outside the Trapeze collection"
    tag = other.get(PROP)
    if other.type == "CAMERA" and getattr(other, "trapeze", None) is not None and other.trapeze.photo_id:
        what = f"the camera of photo {other.trapeze.photo_id!r}"
    elif isinstance(tag, str) and tag.startswith("shape:"):
        what = f"the mesh of shape {tag[len('shape:'):]!r}"
    else:
        what = f"an object of yours ({other.type.lower()})"
    return f"shape {sid!r}: {what}, {where}, is already called {sid!r}; the shape's mesh is called {got!r}"


def _set_mesh(ob, m: tx.Mesh, materials: list, face_slots: list, uvs=None) -> None:
    me = ob.data
    me.clear_geometry()
    me.from_pydata([tuple(map(float, v)) for v in m.vertices], [], [tuple(f) for f in m.faces])
    me.materials.clear()
    for mat in materials:
        me.materials.append(mat)
    me.polygons.foreach_set("material_index", [int(s) for s in face_slots])
    while len(me.uv_layers):
        me.uv_layers.remove(me.uv_layers[0])
    if uvs is not None:
        layer = me.uv_layers.new(name=UV_NAME)
        flat = np.concatenate([np.asarray(uv, float) for uv in uvs]).ravel()
        layer.data.foreach_set("uv", flat.astype(np.float32))
    me.update()
    ob.matrix_world = Matrix.Identity(4)


def _move_camera_into(coll, scene, ob) -> None:
    if ob.name not in coll.objects:
        coll.objects.link(ob)
    if ob.name in scene.collection.objects:
        scene.collection.objects.unlink(ob)


def apply_build(scene, plan: BuildPlan, progress=no_progress, apply_result: bool = True) -> BuildReport:
    """Write the planned build into the scene (see the module docstring)."""
    t0 = time.perf_counter()
    tz = scene.trapeze
    warnings = list(plan.warnings)
    if apply_result:
        restored = result_io.apply_result(scene, plan.result)  # remakes deleted photo cameras too
    else:
        restored = []
        for p in tz.photos:
            if p.name in plan.result.photos and camera_view.camera_missing(p):
                result_io.restore_photo_camera(scene, p)
                restored.append(p.name)
    warnings += [result_io.restored_warning(pid) for pid in restored]
    coll = ensure_collection(scene)
    copies = {pid: _undistorted_image(pid, a, plan.result.photos[pid]) for pid, a in plan.undistorted.items()}
    clips = {pid: movie_clips.lens_clip(pid, tz.photos[pid], plan.result.photos[pid],
                                        tz.photos[pid].object.data.sensor_width) for pid in copies}
    warnings += [w for pid, clip in clips.items() if clip is not None
                 for w in [movie_clips.compositor_caveat(pid, plan.result.photos[pid].K)] if w]
    cameras = []
    photos = [p for p in tz.photos if p.name in plan.result.photos]
    for i, p in enumerate(photos):
        progress("cameras", i + 1, len(photos), p.name)
        ob = p.object
        img = plan.images.get(p.name)
        cam = ob.data
        if p.name in copies and len(cam.background_images):
            cam.background_images[0].image = copies[p.name]  # the pinhole camera's view of the photo
        elif img is not None and len(cam.background_images) and (
                cam.background_images[0].image is None
                or str(cam.background_images[0].image.get(PROP, "")).startswith("undistorted:")):
            cam.background_images[0].image = img
        _move_camera_into(coll, scene, ob)
        cameras.append(ob.name)
    t1 = time.perf_counter()
    neutral = None if plan.options.bake else neutral_material()
    order = [p.name for p in tz.photos]
    used = sorted(plan.assignment.used_photos(), key=order.index)
    photo_mats = {}
    if not plan.options.bake:
        for i, pid in enumerate(used):
            progress("materials", i + 1, len(used), pid)
            pr = plan.result.photos[pid]
            image = copies.get(pid, plan.images[pid])
            photo_mats[pid] = photo_material(pid, tz.photos[pid].object, image, pr.K, tuple(tz.photos[pid].size))
    t2 = time.perf_counter()
    objects = []
    neutral_faces = {}
    photo_faces = {pid: 0 for pid in used}
    keep = set()
    for i, m in enumerate(plan.meshes):
        progress("shapes", i + 1, len(plan.meshes), m.id)
        ob = _shape_object(coll, m.id, warnings)
        chosen = plan.assignment.photos[m.id]
        neutral_faces[m.id] = [m.face_names[f] for f, pid in enumerate(chosen) if pid is None]
        for pid in chosen:
            if pid is not None:
                photo_faces[pid] += 1
        if plan.options.bake:
            cells, atlas = plan.baked[m.id]
            img = _baked_image(m.id, atlas)
            mat = baked_material(m.id, img)
            keep.add(f"baked:{m.id}")
            _set_mesh(ob, m, [mat], [0] * len(m.faces), uvs=tx.face_uvs(m, cells, atlas.shape[0]))
        else:
            keep.add("neutral")
            mats = [neutral]
            slot = {}
            for pid in chosen:
                if pid is not None and pid not in slot:
                    slot[pid] = len(mats)
                    mats.append(photo_mats[pid])
            _set_mesh(ob, m, mats, [0 if pid is None else slot[pid] for pid in chosen])
        objects.append(ob.name)
        keep.add(f"shape:{m.id}")
    t3 = time.perf_counter()
    keep.update(f"undistorted:{pid}" for pid in copies)
    _remove_stale(coll, keep, set(used) if not plan.options.bake else set())
    movie_clips.remove_stale_clips({f"clip:{pid}" for pid, clip in clips.items() if clip is not None})
    timings = dict(plan.timings)
    timings.update({"cameras": t1 - t0, "materials": t2 - t1, "meshes": t3 - t2, "cleanup": time.perf_counter() - t3})
    return BuildReport(warnings, objects, cameras, neutral_faces, photo_faces, timings)


def _remove_stale(coll, keep: set, photos_used: set) -> None:
    """Remove what an earlier build made and this one does not use (only ours)."""
    for ob in list(coll.objects):
        tag = ob.get(PROP)
        if isinstance(tag, str) and tag.startswith("shape:") and tag not in keep:
            data = ob.data
            bpy.data.objects.remove(ob)
            if data is not None and data.users == 0:
                bpy.data.meshes.remove(data)
    for mat in list(bpy.data.materials):
        tag = mat.get(PROP)
        if not isinstance(tag, str):
            continue
        stale = (
            (tag.startswith("photo:") and tag[len("photo:"):] not in photos_used)
            or (tag.startswith("baked:") and tag not in keep)
            or (tag == "neutral" and "neutral" not in keep)
        )
        if stale and mat.users == 0:
            bpy.data.materials.remove(mat)
    for img in list(bpy.data.images):
        tag = img.get(PROP)
        if isinstance(tag, str) and tag.startswith(("baked:", "undistorted:")) and tag not in keep and img.users == 0:
            bpy.data.images.remove(img)


def build_scene(scene, result=None, options: BuildOptions | None = None, progress=no_progress) -> BuildReport:
    """Plan and apply in one call (the result is applied to the cameras first)."""
    plan = plan_build(scene, result, options, progress)
    return apply_build(scene, plan, progress)
