"""Photos of a ``devkit.synthetic.Scene`` rendered with Cycles, for tests and the shipped example.

Needs bpy (the Blender-as-a-module wheel, or Blender itself); it is not part of
the extension. Each shape is a mesh (``core.scene.box_mesh`` /
``trapezium_mesh``) under an emission material whose colour is a procedural
texture of the 3D position: random-coloured Voronoi cells (about 0.2 units
across) times a fine checker (about 0.05 units) - sharp edges a few pixels
apart, so a misplaced camera or texture shows. An optional checkered ground
plane at z = 0 and a flat sky stand around the shapes. The cameras are the
scene's known K, R, t through ``core.camera.camera_conversion`` (lens, shift, pixel
aspect, pose), rendered at 16 samples with Cycles' default 1.5 px filter, so
edges are anti-aliased like a photo's.

    python examples/synthetic_render.py          # regenerate examples/synthetic/
    python examples/synthetic_render.py house    # regenerate examples/house/ (points and faces)

writes ``examples/synthetic/``: ``project.json`` (marks = the exact
projections of the corners plus 0.3 px of seeded noise, like careful
clicks), ``images/*.png`` and ``truth.json`` (K, R, t per photo and the
corners, in the project format's frame).
"""

from __future__ import annotations

import json
import math
import os
import sys
import tempfile

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))

try:
    from trapeze import core
except ImportError:  # run from a checkout without `pip install -e .`
    sys.path.insert(0, os.path.dirname(os.path.dirname(HERE)))
    from trapeze import core  # noqa: E402
# devkit (the synthetic scenes: development code, not shipped) sits at the checkout's root
sys.path.insert(0, os.path.dirname(HERE))
from trapeze.core.camera import camera_conversion as cc  # noqa: E402
from trapeze.core.base.conventions import TRAPEZIUM_LABELS  # noqa: E402
from devkit import synthetic as syn  # noqa: E402
from trapeze.core import scene as tx  # noqa: E402
from trapeze.core.scene.meshes import face_mesh  # noqa: E402
from trapeze.addon.scene_render import quiet_stdout, set_exact_render  # noqa: E402

SKY = (0.55, 0.62, 0.70)
#: The shipped example's marks: the true corners plus this much noise (pixels), like careful clicks.
EXAMPLE_NOISE_PX = 0.3
#: The seed of the shipped house example's cameras (devkit.synthetic.house_scene).
HOUSE_SEED = 2


# --------------------------------------------------------------------------- the example scene


def example_scene(size=(640, 480)) -> syn.Scene:
    """Two cuboids on the ground, three photos from one camera body (principal point free).

    The tall box stands in front of the long one in photos ``front`` and
    ``right``, so part of the long box is hidden there: the texture of that
    part must come from another photo.
    """
    w, h = size
    sc = syn.Scene()
    K = syn.K_matrix(1.05 * w, u0=0.5 * w + 0.02 * w, v0=0.5 * h - 0.015 * h)
    sc.add_body("camera", K, size, principal_point=None)
    sc.add_box("long", (1.6, 0.9, 0.8), known={"angles_deg": {"ab": 90, "bc": 90, "ca": 90}, "lengths": {"a": 1.6}})
    yaw = math.radians(25)
    Rz = np.array([[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1]])
    sc.add_box("tall", (0.6, 0.6, 1.3), R=Rz, origin=(1.9, -1.1, 0.0),
               known={"angles_deg": {"ab": 90, "bc": 90, "ca": 90}})
    target = np.array([1.2, -0.2, 0.5])
    for pid, (az, el, dist) in {"left": (-115, 24, 4.6), "front": (-60, 32, 4.4), "right": (-15, 27, 4.8)}.items():
        a, e = math.radians(az), math.radians(el)
        C = target + dist * np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])
        R, t = syn.look_at(C, target)
        sc.add_photo(pid, "camera", R, t)
    return sc


# --------------------------------------------------------------------------- bpy


def _nodes_material(bpy, name, hue_seed: int, detail: float = 1.0):
    """Emission of a smooth, saturated 3D noise colour (features about 0.15 units / ``detail``).

    Smooth rather than sharp-edged on purpose: every photo pixel is a filtered
    average, and a face textured from another photo is that photo's pixels
    resampled, which blurs sharp edges differently in each view; with
    features ten or more pixels wide the resampling changes little, while a
    camera off by a pixel changes a lot (error ~ gradient x shift).
    """
    mat = bpy.data.materials.new(name)
    if bpy.app.version < (5, 0, 0):
        mat.use_nodes = True
    nt = mat.node_tree
    nt.nodes.clear()
    tc = nt.nodes.new("ShaderNodeTexCoord")
    off = nt.nodes.new("ShaderNodeVectorMath")  # a different colour field per shape
    off.operation = "ADD"
    off.inputs[1].default_value = (13.7 * hue_seed, 5.1 * hue_seed, 2.3 * hue_seed)
    nt.links.new(tc.outputs["Object"], off.inputs[0])
    noise = nt.nodes.new("ShaderNodeTexNoise")
    noise.inputs["Scale"].default_value = 6.0 * detail
    noise.inputs["Detail"].default_value = 1.0
    noise.inputs["Roughness"].default_value = 0.5
    if "Distortion" in noise.inputs:
        noise.inputs["Distortion"].default_value = 0.0
    nt.links.new(off.outputs[0], noise.inputs["Vector"])
    # stretch the noise's colours (they cluster round 0.5) to nearly the full range
    mr = nt.nodes.new("ShaderNodeMapRange")
    mr.data_type = "FLOAT_VECTOR"
    mr.clamp = True
    vec = [s for s in mr.inputs if s.type == "VECTOR"]
    names = ["Vector", "From Min", "From Max", "To Min", "To Max"]
    socks = {n: next(s for s in vec if s.name.startswith(n)) for n in names}
    socks["From Min"].default_value = (0.3, 0.3, 0.3)
    socks["From Max"].default_value = (0.7, 0.7, 0.7)
    socks["To Min"].default_value = (0.03, 0.03, 0.03)
    socks["To Max"].default_value = (0.97, 0.97, 0.97)
    nt.links.new(noise.outputs["Color"], socks["Vector"])
    em = nt.nodes.new("ShaderNodeEmission")
    nt.links.new(next(s for s in mr.outputs if s.type == "VECTOR"), em.inputs["Color"])
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    nt.links.new(em.outputs[0], out.inputs["Surface"])
    return mat


def _ground_material(bpy):
    mat = bpy.data.materials.new("synthetic ground")
    if bpy.app.version < (5, 0, 0):
        mat.use_nodes = True
    nt = mat.node_tree
    nt.nodes.clear()
    tc = nt.nodes.new("ShaderNodeTexCoord")
    chk = nt.nodes.new("ShaderNodeTexChecker")
    chk.inputs["Scale"].default_value = 1.0
    chk.inputs["Color1"].default_value = (0.30, 0.28, 0.25, 1.0)
    chk.inputs["Color2"].default_value = (0.18, 0.17, 0.15, 1.0)
    nt.links.new(tc.outputs["Object"], chk.inputs["Vector"])
    em = nt.nodes.new("ShaderNodeEmission")
    nt.links.new(chk.outputs["Color"], em.inputs["Color"])
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    nt.links.new(em.outputs[0], out.inputs["Surface"])
    return mat


def render_photos(scene_def: syn.Scene, out_dir: str, *, samples: int = 16, ground: bool = True,
                  names: dict | None = None, detail: float = 1.0) -> dict:
    """Render every photo of ``scene_def`` to ``out_dir/<photo id>.png``; returns {photo id: path}.

    Works in a scene of its own, removed afterwards with everything it made,
    so the caller's file is left as it was.
    """
    import bpy

    os.makedirs(out_dir, exist_ok=True)
    sc = bpy.data.scenes.new("trapeze-synthetic")
    made = {"objects": [], "meshes": [], "materials": [], "cameras": [], "worlds": []}
    try:
        set_exact_render(sc, samples)
        world = bpy.data.worlds.new("trapeze-synthetic sky")
        made["worlds"].append(world)
        world.color = SKY
        if bpy.app.version < (5, 0, 0):
            world.use_nodes = True
        if world.node_tree is not None:
            bg = next((n for n in world.node_tree.nodes if n.type == "BACKGROUND"), None)
            if bg is None:
                bg = world.node_tree.nodes.new("ShaderNodeBackground")
                out = next((n for n in world.node_tree.nodes if n.type == "OUTPUT_WORLD"), None)
                out = out or world.node_tree.nodes.new("ShaderNodeOutputWorld")
                world.node_tree.links.new(bg.outputs[0], out.inputs["Surface"])
            bg.inputs["Color"].default_value = SKY + (1.0,)
            bg.inputs["Strength"].default_value = 1.0
        sc.world = world
        meshes = []
        for s in scene_def.shapes:
            if s.kind == "parallelepiped":
                meshes.append(tx.box_mesh(s.id, dict(zip(core.BOX_LABELS, s.points))))
            else:
                meshes.append(tx.trapezium_mesh(s.id, dict(zip(TRAPEZIUM_LABELS, s.points))))
        meshes += [face_mesh(f.id, [_scene_position(scene_def, ref) for ref in f.points]) for f in scene_def.faces]
        for i, m in enumerate(meshes):
            me = bpy.data.meshes.new(f"synthetic {m.id}")
            me.from_pydata([tuple(map(float, v)) for v in m.vertices], [], [tuple(f) for f in m.faces])
            me.update()
            mat = _nodes_material(bpy, f"synthetic {m.id}", i + 1, detail)
            me.materials.append(mat)
            ob = bpy.data.objects.new(f"synthetic {m.id}", me)
            sc.collection.objects.link(ob)
            made["objects"].append(ob)
            made["meshes"].append(me)
            made["materials"].append(mat)
        if ground:
            g = 40.0
            me = bpy.data.meshes.new("synthetic ground")
            me.from_pydata([(-g, -g, 0), (g, -g, 0), (g, g, 0), (-g, g, 0)], [], [(0, 1, 2, 3)])
            mat = _ground_material(bpy)
            me.materials.append(mat)
            ob = bpy.data.objects.new("synthetic ground", me)
            sc.collection.objects.link(ob)
            made["objects"].append(ob)
            made["meshes"].append(me)
            made["materials"].append(mat)
        paths = {}
        for p in scene_def.photos:
            body = scene_def.body(p.body)
            W, H = body.size
            bc = cc.blender_camera_from_opencv(body.K, p.R, p.t, (W, H))
            cam = bpy.data.cameras.new(f"synthetic {p.id}")
            cam.sensor_fit = bc.sensor_fit
            cam.sensor_width = bc.sensor_width
            cam.lens = bc.lens
            cam.shift_x, cam.shift_y = bc.shift_x, bc.shift_y
            cam.clip_start, cam.clip_end = 0.01, 1000.0
            ob = bpy.data.objects.new(f"synthetic {p.id}", cam)
            from mathutils import Matrix

            ob.matrix_world = Matrix(bc.matrix_world.tolist())
            sc.collection.objects.link(ob)
            made["objects"].append(ob)
            made["cameras"].append(cam)
            sc.camera = ob
            sc.render.resolution_x, sc.render.resolution_y = W, H
            sc.render.pixel_aspect_x, sc.render.pixel_aspect_y = bc.pixel_aspect_x, bc.pixel_aspect_y
            name = (names or {}).get(p.id, f"{p.id}.png")
            path = os.path.join(out_dir, name)
            sc.render.filepath = path
            with quiet_stdout():
                bpy.ops.render.render(write_still=True, scene=sc.name)
            paths[p.id] = path
        return paths
    finally:
        for ob in made["objects"]:
            bpy.data.objects.remove(ob)
        for me in made["meshes"]:
            bpy.data.meshes.remove(me)
        for cam in made["cameras"]:
            bpy.data.cameras.remove(cam)
        for mat in made["materials"]:
            bpy.data.materials.remove(mat)
        for w in made["worlds"]:
            bpy.data.worlds.remove(w)
        bpy.data.scenes.remove(sc)


def _scene_position(scene_def: syn.Scene, ref: str) -> np.ndarray:
    """A face member's position in the scene: a point's, or a box corner's ("house:011")."""
    sid, sep, label = ref.rpartition(":")
    if sep and label in core.BOX_LABELS:
        box = next(s for s in scene_def.shapes if s.id == sid)
        return box.points[core.BOX_LABELS.index(label)]
    return next(p for p in scene_def.points if p.id == ref).X


def truth_to_dict(project: core.Project, truth: syn.Truth, scene_def: syn.Scene) -> dict:
    """The ground truth in the format's frame, as JSON."""
    body_of = {p.id: p.camera for p in project.photos}
    return {
        "format": "trapeze.truth",
        "note": "exact cameras and shapes the photos were rendered from, in the project format's world frame",
        "cameras": {b.id: {"K": b.K.tolist(), "size": list(b.size)} for b in scene_def.bodies},
        "photos": {
            pid: {"camera": body_of[pid], "K": truth.K[pid].tolist(), "R": truth.R[pid].tolist(),
                  "t": truth.t[pid].tolist()}
            for pid in truth.K
        },
        "shapes": {
            sid: {"corners": (dict(zip(core.BOX_LABELS, X.tolist())) if X.shape[0] == 8 else X.tolist()),
                  "params": truth.params[sid]}
            for sid, X in truth.corners.items()
        },
        **({"points": {pid: X.tolist() for pid, X in truth.points.items()}} if truth.points else {}),
    }


def write_synthetic_project(scene_def: syn.Scene, folder: str, *, samples: int = 16, ground: bool = True,
                            image_dir: str = "images", detail: float = 1.0, noise_px: float = 0.0,
                            seed: int = 0) -> tuple[str, core.Project, syn.Truth]:
    """Render the photos and write ``project.json`` and ``truth.json`` into ``folder``.

    The marks are the corners' exact projections, plus Gaussian noise of
    ``noise_px`` pixels per coordinate (seeded) when asked: a user's clicks.
    """
    project, truth = scene_def.project(noise_px=noise_px, rng=seed)
    render_photos(scene_def, os.path.join(folder, image_dir), samples=samples, ground=ground, detail=detail)
    for p in project.photos:
        p.image = f"{image_dir}/{p.id}.png"
    path = os.path.join(folder, "project.json")
    core.save_project(project, path)
    with open(os.path.join(folder, "truth.json"), "w", encoding="utf-8") as f:
        json.dump(truth_to_dict(project, truth, scene_def), f, indent=1)
        f.write("\n")
    return path, core.load_project(path), truth


def _main() -> int:
    if "bpy" not in sys.modules:
        os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="trapeze-blender-"))
    import bpy  # noqa: F401

    if sys.argv[1:] == ["house"]:  # a house with a gable roof: points and faces (issue 15)
        folder = os.path.join(HERE, "house")
        scene = syn.house_scene(HOUSE_SEED, size=(640, 480))
        # colour features about 0.5 units across: some 20 px at the house's distance, like the boxes' example
        path, project, _ = write_synthetic_project(scene, folder, noise_px=EXAMPLE_NOISE_PX, seed=4, detail=0.3)
        print(f"wrote {path} and {len(project.photos)} photos in {os.path.join(folder, 'images')}")
        return 0
    folder = os.path.join(HERE, "synthetic")
    path, project, _ = write_synthetic_project(example_scene(), folder, noise_px=EXAMPLE_NOISE_PX, seed=4)
    print(f"wrote {path} and {len(project.photos)} photos in {os.path.join(folder, 'images')}")
    return 0


if __name__ == "__main__":
    sys.exit(_main())
