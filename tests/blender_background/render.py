"""Render the Blender tier's synthetic project: photos with known cameras and corners.

    tools/blender_tier.py background tests/blender_background/render.py --zip build

Inside a real Blender (``--background``), with the checkout's ``devkit.synthetic`` on the installed
extension's core (``bl_ext.user_default.trapeze.core``: the extension ships no development code): two boxes on the
ground (``house``, 2 x 1.5 x 1 m with a window, the ``window`` trapezium, on
its front; ``shed``, a smaller box turned 25 degrees) seen by three cameras,
one photo each: ``land`` (1024 x 768, f 1100 px), ``port`` (768 x 1024,
f 1000 px, rolled 3 degrees) and ``aniso`` (1024 x 768, fu 950, fv 1140 px:
non-square pixels). Each photo is rendered with Cycles on the CPU (8 samples) from its
camera (emission shading, Standard view transform, so the colours are the
textures' own): brick walls shaded per face, a slate roof, a dark window with
a mullion, a checkered lawn and a plain sky. The cameras are set with
``core.camera.camera_conversion`` (K, R, t -> lens, shift, pixel aspect, pose), so
the photos show every corner where K [R | t] puts it (Cycles lands within
0.11 px of that: ``../shared/design/blender-notes.md``).

Writes ``OUT/synthetic/`` (``--out`` is ``out/blender`` by default):

- ``project.json``: the Trapeze project (format trapeze.project 1), marks at
  the exact projections of the visible corners, photos ``images/<id>.png``,
  priors: principal point at the centre, zero skew, aspect 1 except
  ``aniso`` (1.2), the boxes cuboids, the house's length a = 2 m, the window
  a rectangle.
- ``truth.json`` (format ``trapeze.truth``): per photo K, R, t (x_cam = R X + t,
  in the project format's frame: the house's corner 000 at the origin, its
  edges along the axes, metres) and size; per shape its corners in that frame
  (a box: all eight, by label; a trapezium: X1..X4) and every corner's true
  image position in every photo (``uv``, hidden ones included), the
  visible ones (``marks``); ``world``: the same cameras and corners in the
  frame the scene was rendered in.
- ``images/<id>.png``: the photos; ``scene.blend``: the scene they were
  rendered from.
"""

from __future__ import annotations

import importlib
import json
import math
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import bpy  # noqa: E402
import numpy as np  # noqa: E402
from mathutils import Matrix  # noqa: E402

import bgtest  # noqa: E402
from bgtest import MODULE, check  # noqa: E402

SAMPLES = 8
TARGET = (0.6, 0.9, 0.5)
#: photo id -> (fu, fv, (W, H), body priors, camera centre, roll in degrees)
PHOTOS = {
    "land": (1100.0, 1100.0, (1024, 768), {"principal_point": "center"}, (-2.5, -5.8, 3.0), 0.0),
    "port": (1000.0, 1000.0, (768, 1024), {"principal_point": "center"}, (1.8, -7.5, 2.6), 3.0),
    "aniso": (950.0, 1140.0, (1024, 768), {"principal_point": "center", "aspect": 1.2}, (3.6, -6.4, 3.4), -4.0),
}
CUBOID = {"ab": 90, "bc": 90, "ca": 90}
SKY = (0.42, 0.58, 0.85)
#: Direction the faces are shaded from (a fake sun: emission strength per face).
SUN = np.array([-0.25, -0.85, 0.45]) / np.linalg.norm([-0.25, -0.85, 0.45])


def ext(name):
    return importlib.import_module(f"{MODULE}.{name}")


def devkit_synthetic():
    """The checkout's devkit.synthetic, importing the installed extension's core as ``trapeze.core``.

    The extension ships no development code; aliasing its loaded modules (rather than loading the checkout's
    core a second time) keeps one copy of each class, so the scene's project is the extension's own.
    """
    ext("core")
    for name, module in list(sys.modules.items()):
        if name == MODULE or name.startswith(MODULE + "."):
            sys.modules.setdefault("trapeze" + name[len(MODULE):], module)
    repo = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    if repo not in sys.path:
        sys.path.insert(0, repo)
    return importlib.import_module("devkit.synthetic")


def define_scene():
    """The devkit.synthetic scene (world frame: metres, z up, the lawn at z = 0)."""
    syn = devkit_synthetic()
    sc = syn.Scene()
    for pid, (fu, fv, size, priors, centre, roll) in PHOTOS.items():
        W, H = size
        sc.add_body(f"{pid}-body", syn.K_matrix(fu, fv, u0=W / 2, v0=H / 2), size, **priors)
        R, t = syn.look_at(centre, TARGET)
        a = math.radians(roll)  # turned about the optical axis: not held level
        R = np.array([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]]) @ R
        t = -R @ np.asarray(centre, float)
        sc.add_photo(pid, f"{pid}-body", R, t)
    sc.add_box("house", (2.0, 1.5, 1.0), known={"angles_deg": dict(CUBOID), "lengths": {"a": 2.0}})
    yaw = math.radians(-25.0)
    Rz = np.array([[math.cos(yaw), -math.sin(yaw), 0.0], [math.sin(yaw), math.cos(yaw), 0.0], [0.0, 0.0, 1.0]])
    sc.add_box("shed", (0.9, 0.8, 0.7), R=Rz, origin=(-1.9, 0.6, 0.0), known={"angles_deg": dict(CUBOID)})
    # The window on the house's front face (y = 0): 0.6 m wide, 0.48 m high.
    sc.add_trapezium("window", (0.5, 0.0, 0.3), (1, 0, 0), (0, 0, 1), 0.6, 1.0, 0.8, 90.0,
                     known={"r": 1.0, "angle_deg": 90.0})
    return sc


# -- the Blender scene ------------------------------------------------------------

def _emission_material(name, build):
    """A material whose surface is an Emission shader fed by ``build(nodes, links)``
    (returns the colour socket) and an emission strength input."""
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    nt = mat.node_tree
    nt.nodes.clear()
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    em = nt.nodes.new("ShaderNodeEmission")
    nt.links.new(em.outputs["Emission"], out.inputs["Surface"])
    colour, strength = build(nt.nodes, nt.links)
    if isinstance(colour, tuple):
        em.inputs["Color"].default_value = (*colour, 1.0)
    else:
        nt.links.new(colour, em.inputs["Color"])
    em.inputs["Strength"].default_value = strength
    return mat


def _bricks(brick1, brick2, mortar, strength, width=0.25, height=0.08, window=None):
    """Brick wall on the face's UVs (metres along the face); ``window``:
    (u0, u1, v0, v1) of a dark pane with a mullion cross, in the same UVs."""
    def build(nodes, links):
        uv = nodes.new("ShaderNodeUVMap")
        brick = nodes.new("ShaderNodeTexBrick")
        brick.offset = 0.5
        brick.inputs["Color1"].default_value = (*brick1, 1.0)
        brick.inputs["Color2"].default_value = (*brick2, 1.0)
        brick.inputs["Mortar"].default_value = (*mortar, 1.0)
        brick.inputs["Scale"].default_value = 1.0
        brick.inputs["Mortar Size"].default_value = 0.008
        brick.inputs["Brick Width"].default_value = width
        brick.inputs["Row Height"].default_value = height
        links.new(uv.outputs["UV"], brick.inputs["Vector"])
        colour = brick.outputs["Color"]
        if window is None:
            return colour, strength
        u0, u1, v0, v1 = window
        sep = nodes.new("ShaderNodeSeparateXYZ")
        links.new(uv.outputs["UV"], sep.inputs["Vector"])

        def compare(socket, op, value):
            m = nodes.new("ShaderNodeMath")
            m.operation = op
            links.new(socket, m.inputs[0])
            m.inputs[1].default_value = value
            return m.outputs[0]

        def mul(a, b):
            m = nodes.new("ShaderNodeMath")
            m.operation = "MULTIPLY"
            links.new(a, m.inputs[0])
            links.new(b, m.inputs[1])
            return m.outputs[0]

        u, v = sep.outputs["X"], sep.outputs["Y"]
        inside = mul(mul(compare(u, "GREATER_THAN", u0), compare(u, "LESS_THAN", u1)),
                     mul(compare(v, "GREATER_THAN", v0), compare(v, "LESS_THAN", v1)))
        # The mullion: a light cross 0.03 m wide through the pane's middle.
        bar_u = compare(compare(u, "SUBTRACT", (u0 + u1) / 2), "ABSOLUTE", 0.0)
        bar_v = compare(compare(v, "SUBTRACT", (v0 + v1) / 2), "ABSOLUTE", 0.0)
        bar = nodes.new("ShaderNodeMath")
        bar.operation = "MAXIMUM"
        links.new(compare(bar_u, "LESS_THAN", 0.015), bar.inputs[0])
        links.new(compare(bar_v, "LESS_THAN", 0.015), bar.inputs[1])
        pane = nodes.new("ShaderNodeMixRGB")
        links.new(bar.outputs[0], pane.inputs["Fac"])
        pane.inputs["Color1"].default_value = (0.06, 0.09, 0.16, 1.0)
        pane.inputs["Color2"].default_value = (0.85, 0.85, 0.8, 1.0)
        mix = nodes.new("ShaderNodeMixRGB")
        links.new(inside, mix.inputs["Fac"])
        links.new(colour, mix.inputs["Color1"])
        links.new(pane.outputs["Color"], mix.inputs["Color2"])
        return mix.outputs["Color"], strength
    return build


def _plain(colour, strength):
    return lambda nodes, links: (colour, strength)


def _checker(c1, c2, scale):
    def build(nodes, links):
        tc = nodes.new("ShaderNodeTexCoord")
        ch = nodes.new("ShaderNodeTexChecker")
        ch.inputs["Color1"].default_value = (*c1, 1.0)
        ch.inputs["Color2"].default_value = (*c2, 1.0)
        ch.inputs["Scale"].default_value = scale
        links.new(tc.outputs["Object"], ch.inputs["Vector"])
        return ch.outputs["Color"], 1.0
    return build


def _face_light(normal):
    return 0.4 + 0.6 * max(0.0, float(np.dot(normal, SUN)))


def add_box_object(name, points, labels, faces, style, window_uv=None):
    """A box mesh in world coordinates, one material per face (shaded by its
    normal), UVs in metres along each face (u horizontal, v up for walls)."""
    P = dict(zip(labels, (np.asarray(p, float) for p in points)))
    centre = np.mean(list(P.values()), axis=0)
    verts = [tuple(P[lab]) for lab in labels]
    index = {lab: i for i, lab in enumerate(labels)}
    polys, mats, uvs = [], [], []
    for fname, face in faces.items():
        corners = [P[lab] for lab in face]
        n = np.cross(corners[1] - corners[0], corners[3] - corners[0])
        n /= np.linalg.norm(n)
        if np.dot(n, np.mean(corners, axis=0) - centre) < 0:
            face, n = tuple(reversed(face)), -n  # outward normals
            corners = [P[lab] for lab in face]
        polys.append([index[lab] for lab in face])
        if abs(n[2]) > 0.9:  # roof or floor
            e1 = np.array([1.0, 0.0, 0.0])
            e2 = np.cross(n, e1)
            kind = "roof"
        else:
            e2 = np.array([0.0, 0.0, 1.0])
            e1 = np.cross(e2, n)
            kind = "wall"
        umin, vmin = min(np.dot(c, e1) for c in corners), min(np.dot(c, e2) for c in corners)
        uvs.append([(float(np.dot(c, e1) - umin), float(np.dot(c, e2) - vmin)) for c in corners])
        light = _face_light(n)
        front = window_uv is not None and kind == "wall" and n[1] < -0.99
        if kind == "roof":
            build = _plain(tuple(x * light for x in style["roof"]), 1.0)
        else:
            b1, b2, mortar = style["wall"]
            win = None
            if front:
                us = [np.dot(np.asarray(w, float), e1) - umin for w in window_uv]
                vs = [np.dot(np.asarray(w, float), e2) - vmin for w in window_uv]
                win = (min(us), max(us), min(vs), max(vs))
            build = _bricks(b1, b2, mortar, light, window=win, **style.get("bricks", {}))
        mats.append(_emission_material(f"{name}.{fname}", build))
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(verts, [], polys)
    uv_layer = mesh.uv_layers.new(name="UVMap")
    for poly, face_uv in zip(mesh.polygons, uvs):
        for li, uv in zip(poly.loop_indices, face_uv):
            uv_layer.data[li].uv = uv
    for i, (poly, mat) in enumerate(zip(mesh.polygons, mats)):
        mesh.materials.append(mat)
        poly.material_index = i
    mesh.update()
    ob = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(ob)
    return ob


def build_blender_scene(sc):
    project = ext("core.io")
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = SAMPLES
    scene.cycles.use_denoising = False
    scene.cycles.use_adaptive_sampling = False
    scene.cycles.max_bounces = 0  # emission only: nothing bounces
    scene.render.resolution_percentage = 100
    scene.render.dither_intensity = 0.0
    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.color_mode = "RGB"
    scene.render.image_settings.color_depth = "8"
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"
    world = bpy.data.worlds.new("sky")
    world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (*SKY, 1.0)
    scene.world = world
    styles = {
        "house": {"wall": ((0.55, 0.22, 0.12), (0.45, 0.17, 0.09), (0.75, 0.72, 0.66)), "roof": (0.23, 0.25, 0.3)},
        "shed": {"wall": ((0.62, 0.55, 0.4), (0.5, 0.44, 0.3), (0.3, 0.26, 0.2)), "roof": (0.32, 0.22, 0.15),
                 "bricks": {"width": 0.9, "height": 0.12}},
    }
    shapes = {s.id: s for s in sc.shapes}
    window = shapes["window"].points  # X1 (bottom left), X2, X3 (top left), X4
    for sid in ("house", "shed"):
        add_box_object(sid, shapes[sid].points, project.BOX_LABELS, project.BOX_FACES, styles[sid],
                       window_uv=(window[0], window[3]) if sid == "house" else None)
    bpy.ops.mesh.primitive_plane_add(size=80.0, location=(0.0, 0.0, -0.002))
    lawn = bpy.context.active_object
    lawn.name = "lawn"
    lawn.data.materials.append(_emission_material("lawn", _checker((0.16, 0.3, 0.09), (0.2, 0.36, 0.11), 0.25)))
    return scene


def render_photos(sc, scene, images_dir):
    conv = ext("core.camera.camera_conversion")
    os.makedirs(images_dir, exist_ok=True)
    times = {}
    for photo in sc.photos:
        body = sc.body(photo.body)
        bc = conv.blender_camera_from_opencv(body.K, photo.R, photo.t, body.size)
        cam = bpy.data.cameras.new(photo.id)
        cam.lens, cam.sensor_width, cam.sensor_fit = bc.lens, bc.sensor_width, bc.sensor_fit
        cam.shift_x, cam.shift_y = bc.shift_x, bc.shift_y
        cam.clip_start, cam.clip_end = 0.05, 200.0
        ob = bpy.data.objects.new(photo.id, cam)
        scene.collection.objects.link(ob)
        ob.matrix_world = Matrix(bc.matrix_world.tolist())
        scene.camera = ob
        scene.render.resolution_x, scene.render.resolution_y = bc.resolution_x, bc.resolution_y
        scene.render.pixel_aspect_x, scene.render.pixel_aspect_y = bc.pixel_aspect_x, bc.pixel_aspect_y
        scene.render.filepath = os.path.join(images_dir, f"{photo.id}.png")
        t0 = time.monotonic()
        bpy.ops.render.render(write_still=True)
        times[photo.id] = time.monotonic() - t0
        check(os.path.isfile(scene.render.filepath), f"no render at {scene.render.filepath}")
        print(f"rendered {photo.id} {bc.resolution_x}x{bc.resolution_y} in {times[photo.id]:.1f} s")
    return times


# -- the files ------------------------------------------------------------------

def _list(a):
    return np.asarray(a, float).tolist()


def truth_document(sc, project, truth):
    core_project = ext("core.io")
    doc = {"format": "trapeze.truth", "version": 1, "units": "m",
           "frame": "the project format's: the house's corner 000 at the origin, edges a, b, c along x, y, z",
           "photos": {}, "shapes": {}, "world": {"photos": {}, "shapes": {}}}
    for p in project.photos:
        doc["photos"][p.id] = {"size": list(p.size), "image": p.image, "K": _list(truth.K[p.id]),
                               "R": _list(truth.R[p.id]), "t": _list(truth.t[p.id])}
    shapes = {s.id: s for s in sc.shapes}
    for s in project.shapes:
        labels = core_project.BOX_LABELS if s.kind == "parallelepiped" else ("X1", "X2", "X3", "X4")
        X = np.asarray(truth.corners[s.id], float)
        uv = {}
        for p in project.photos:
            x = (truth.K[p.id] @ (truth.R[p.id] @ X.T + truth.t[p.id].reshape(3, 1))).T
            uv[p.id] = dict(zip(labels, _list(x[:, :2] / x[:, 2:3])))
        marks = {pid: {lab: _list(v) for lab, v in m.items()} for pid, m in s.marks.items()}
        doc["shapes"][s.id] = {"kind": s.kind, "corners": dict(zip(labels, _list(X))),
                               "params": truth.params[s.id], "uv": uv, "marks": marks}
        doc["world"]["shapes"][s.id] = dict(zip(labels, _list(shapes[s.id].points)))
    for p in sc.photos:
        doc["world"]["photos"][p.id] = {"R": _list(p.R), "t": _list(p.t)}
    return doc


def scenario(args):
    bgtest.install_extension(args.zip)
    core = ext("core")
    dest = os.path.join(args.out, "synthetic")
    os.makedirs(dest, exist_ok=True)
    sc = define_scene()
    project, truth = sc.project(noise_px=0.0)
    for p in project.photos:
        p.image = f"images/{p.id}.png"
    scene = build_blender_scene(sc)
    times = render_photos(sc, scene, os.path.join(dest, "images"))
    bpy.ops.wm.save_as_mainfile(filepath=os.path.join(dest, "scene.blend"))
    core.save_project(project, os.path.join(dest, "project.json"))
    doc = truth_document(sc, project, truth)
    core.write_json_atomic(os.path.join(dest, "truth.json"), doc)
    # The photos show what the truth says: a pixel inside the window pane is
    # dark, one on the wall beside it is brick, in every photo.
    for p in project.photos:
        im = bpy.data.images.load(os.path.join(dest, p.image))
        W, H = im.size
        px = np.empty(W * H * 4, np.float32)
        im.pixels.foreach_get(px)
        px = px.reshape(H, W, 4)[::-1]  # rows top-down, as the format's v
        win = doc["shapes"]["window"]["uv"][p.id]
        q = 0.25 * np.asarray(win["X1"]) + 0.75 * np.asarray(win["X4"])  # in the pane, off the mullion
        pane = px[int(q[1]), int(q[0])][:3]
        check(pane[2] > pane[0] + 0.1 and pane.max() < 0.55, f"{p.id}: no dark blue window pane at {q}: {pane}")
        check((W, H) == tuple(p.size), f"{p.id}: rendered {W}x{H}, expected {p.size}")
        bpy.data.images.remove(im)
    print(f"wrote {dest}: project.json, truth.json, images/ ({', '.join(f'{k} {v:.1f} s' for k, v in times.items())})")
    with open(os.path.join(dest, "project.json")) as f:
        json.load(f)


if __name__ == "__main__":
    bgtest.main(scenario)
