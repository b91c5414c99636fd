"""Check a .blend written by a user-level command against the synthetic truth.

Run by ``batch.py`` in a fresh Blender process, on the file a previous
command saved (so each check is also a save-and-reopen check)::

    blender --background SOLVED.blend --python check_scene.py -- solved \\
        --truth truth.json --project project.json --export EXPORT.json
    blender --background BUILT.blend --python check_scene.py -- built \\
        --truth truth.json --project project.json

``solved``: the Trapeze data survived the save (photos, bodies, shapes, every
mark as the exact double of the project file), the stored result is fresh
and matches the truth (K, R, t per photo, every corner; noise-free marks, so
to 1e-6), and each photo camera, through Blender's own
``world_to_camera_view`` (the render size and pixel aspect of that photo),
images every true corner, hidden ones included, within 0.01 px of where the
truth puts it. Then ``trapeze.export_project`` writes EXPORT.json, which
must equal the project file (marks and priors, image paths relative to it).

``built``: what ``trapeze.build_scene`` made (issue 4): a ``Trapeze``
collection with a camera per photo and a mesh per shape, the box meshes'
vertex ``i + 2j + 4k`` at the true corner ``"ijk"`` and the trapezium quad
at X1, X2, X4, X3 (1e-4 m), every face with a material, and the photo
cameras as above.
"""

from __future__ import annotations

import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import bpy  # noqa: E402
import numpy as np  # noqa: E402
from bpy_extras.object_utils import world_to_camera_view  # noqa: E402
from mathutils import Vector  # noqa: E402

import bgtest  # noqa: E402
import truth as truth_file  # noqa: E402
from bgtest import MODULE, check  # noqa: E402

TOL_PX = 0.01  # camera projection vs truth (float32 camera settings: about 1e-4)
TOL_REL = 1e-6  # solved numbers vs truth (exact marks)
TOL_M = 1e-4  # mesh vertices vs truth (float32 coordinates)
TRAPEZIUM = ("X1", "X2", "X3", "X4")


def ext(name):
    import importlib

    return importlib.import_module(f"{MODULE}.{name}")


def load(path):
    with open(path, encoding="utf-8") as f:
        return json.load(f)


def dist(a, b):
    return float(np.linalg.norm(np.asarray(a, float) - np.asarray(b, float)))


def require_addon():
    check(MODULE in bpy.context.preferences.addons,
          f"{MODULE} is not enabled: `blender --command extension install-file -r user_default -e ZIP` "
          "should have enabled it for every later Blender")


def check_cameras(truth, who):
    """Every photo camera images every true corner where the truth puts it
    (Blender's own world_to_camera_view, the photo's render size and aspect)."""
    scene = bpy.context.scene
    tz = scene.trapeze
    worst = {}
    for i, p in enumerate(tz.photos):
        tz.active_photo = i  # scene camera, render size and pixel aspect follow the photo
        tp = truth["photos"][p.name]
        W, H = tp["size"]
        check((scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage) == (W, H, 100),
              f"{who}: photo {p.name}: render size {scene.render.resolution_x}x{scene.render.resolution_y}"
              f" at {scene.render.resolution_percentage} %, expected {W}x{H}")
        check(scene.camera == p.object, f"{who}: activating {p.name} did not make its camera the scene camera")
        err = 0.0
        for sid, ts in truth["shapes"].items():
            for lab, X in ts["corners"].items():
                c = world_to_camera_view(scene, p.object, Vector(X))
                uv = (c.x * W, (1.0 - c.y) * H)
                err = max(err, dist(uv, ts["uv"][p.name][lab]))
        worst[p.name] = err
    print(f"{who}: world_to_camera_view of the true corners vs truth (px): "
          + ", ".join(f"{k} {v:.1e}" for k, v in worst.items()))
    check(max(worst.values()) < TOL_PX, f"{who}: a camera images a corner {max(worst.values()):.3g} px off")
    return worst


def check_result(truth):
    core = ext("core")
    tz = bpy.context.scene.trapeze
    check(tz.result, "no solve result stored in the scene")
    check(not tz.result_stale, "the stored result is marked stale")
    result = core.result_from_dict(json.loads(tz.result))
    lines = []
    for pid, tp in truth["photos"].items():
        ph = result.photos.get(pid)
        check(ph is not None, f"photo {pid} was not solved")
        K, Kt = np.asarray(ph.K), np.asarray(tp["K"])
        eK = float(np.abs(K - Kt).max() / Kt[0, 0])
        eR = float(np.abs(np.asarray(ph.R) - np.asarray(tp["R"])).max())
        et = dist(ph.t, tp["t"])
        lines.append(f"{pid}: fu {K[0, 0]:.6f} fv {K[1, 1]:.6f} (truth {Kt[0, 0]:g}, {Kt[1, 1]:g}), "
                     f"|dR| {eR:.1e}, |dt| {et:.1e} m, rms {ph.rms_px:.1e} px")
        check(eK < TOL_REL and eR < TOL_REL and et < TOL_REL,
              f"photo {pid}: K, R, t differ from the truth (K {eK:.2g}, R {eR:.2g}, t {et:.2g})")
    worst = 0.0
    for sid, ts in truth["shapes"].items():
        sr = result.shapes.get(sid)
        check(sr is not None, f"shape {sid} was not solved")
        corners = sr.corners if isinstance(sr.corners, dict) else dict(zip(TRAPEZIUM, np.asarray(sr.corners)))
        for lab, X in ts["corners"].items():
            worst = max(worst, dist(corners[lab], X))
    lines.append(f"corners vs truth: worst {worst:.1e} m")
    print("solved vs truth:\n  " + "\n  ".join(lines))
    check(worst < TOL_REL, f"a solved corner is {worst:.3g} m from the truth")
    return result


def marks_of_project(doc):
    out = {}
    for s in doc["shapes"]:
        for pid, m in s["marks"].items():
            items = m.items() if isinstance(m, dict) else zip(TRAPEZIUM, m)
            for lab, uv in items:
                out[(s["id"], pid, lab)] = tuple(uv)
    return out


def check_data(project_doc):
    """The scene holds the project: photos, bodies, shapes, marks as exact doubles."""
    get_exact = ext("addon.properties").get_exact
    tz = bpy.context.scene.trapeze
    check([p.name for p in tz.photos] == [p["id"] for p in project_doc["photos"]],
          f"photos {[p.name for p in tz.photos]} after reopening")
    for p in project_doc["photos"]:
        pg = tz.photos[p["id"]]
        check(tuple(pg.size) == tuple(p["size"]), f"photo {p['id']}: size {tuple(pg.size)}")
        check(pg.object is not None and pg.object.name == p["id"] and pg.object.type == "CAMERA",
              f"photo {p['id']}: no camera object named after it")
        bg = pg.object.data.background_images
        check(len(bg) and bg[0].image is not None and bg[0].frame_method == "STRETCH",
              f"photo {p['id']}: its camera has no STRETCH background image")
        check(os.path.isfile(bpy.path.abspath(bg[0].image.filepath)),
              f"photo {p['id']}: background image {bg[0].image.filepath} is not a file")
    check(sorted(s.name for s in tz.shapes) == sorted(s["id"] for s in project_doc["shapes"]), "shapes differ")
    want = marks_of_project(project_doc)
    got = {(s.name, m.photo, m.label): tuple(get_exact(m, "co")) for s in tz.shapes for m in s.marks}
    check(set(got) == set(want), f"marks differ: {sorted(set(got) ^ set(want))[:5]}")
    bad = [k for k in want if got[k] != want[k]]
    check(not bad, f"{len(bad)} mark(s) are not the project's exact doubles, e.g. {bad[:1]}")
    print(f"scene data: {len(tz.photos)} photos, {len(tz.cameras)} bodies, {len(tz.shapes)} shapes, "
          f"{len(got)} marks, all exact")


def canonical(doc):
    """A project document without what the format leaves free (key order, image path spelling)."""
    d = json.loads(json.dumps(doc, sort_keys=True))
    for p in d.get("photos", []):
        if "image" in p:
            p["image"] = os.path.normpath(p["image"])
    d["photos"].sort(key=lambda p: p["id"])
    d["shapes"].sort(key=lambda s: s["id"])
    d.get("cameras", []).sort(key=lambda c: c["id"])
    return d


def solved(args):
    require_addon()
    truth, project_doc = truth_file.load(args.truth), load(args.project)
    print(f"opened {bpy.data.filepath}")
    check_data(project_doc)
    check_result(truth)
    check_cameras(truth, "solved cameras")
    if args.export:
        result = bpy.ops.trapeze.export_project(filepath=args.export)
        check(result == {"FINISHED"}, f"export_project returned {result}")
        a, b = canonical(load(args.export)), canonical(project_doc)
        if a != b:
            diff = [k for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]
            raise bgtest.Failure(f"the exported project differs from the imported one in {diff}:\n"
                                 f"{json.dumps(a, indent=1)[:3000]}")
        check(marks_of_project(load(args.export)) == marks_of_project(project_doc), "exported marks differ")
        print(f"exported {args.export}: equal to the imported project (marks as exact doubles)")


def built(args):
    require_addon()
    truth = truth_file.load(args.truth)
    print(f"opened {bpy.data.filepath}")
    coll = bpy.data.collections.get("Trapeze")
    check(coll is not None, "no 'Trapeze' collection in the built scene")
    objects = {ob.name: ob for ob in coll.all_objects}
    print("built: " + ", ".join(f"{n} ({ob.type})" for n, ob in sorted(objects.items())))
    for pid in truth["photos"]:
        check(pid in objects and objects[pid].type == "CAMERA", f"no camera {pid!r} in the Trapeze collection")
    worst = 0.0
    for sid, ts in truth["shapes"].items():
        ob = objects.get(sid)
        check(ob is not None and ob.type == "MESH", f"no mesh {sid!r} in the Trapeze collection")
        me = ob.data
        V = [ob.matrix_world @ v.co for v in me.vertices]
        if ts["kind"] == "parallelepiped":
            check(len(V) == 8 and len(me.polygons) == 6, f"{sid}: {len(V)} vertices, {len(me.polygons)} faces")
            for lab, X in ts["corners"].items():
                i, j, k = (int(c) for c in lab)
                worst = max(worst, dist(V[i + 2 * j + 4 * k], X))
            # Outward normals: each face's normal points away from the box's centre.
            centre = sum(V, Vector()) / 8
            for poly in me.polygons:
                n = ob.matrix_world.to_3x3() @ poly.normal
                c = ob.matrix_world @ poly.center
                check(n.dot(c - centre) > 0, f"{sid}: face {poly.index} faces inwards")
        else:
            check(len(V) == 4 and len(me.polygons) == 1, f"{sid}: {len(V)} vertices, {len(me.polygons)} faces")
            for v, lab in zip(V, ("X1", "X2", "X4", "X3")):
                worst = max(worst, dist(v, ts["corners"][lab]))
        check(all(len(me.materials) and me.materials[p.material_index] is not None for p in me.polygons),
              f"{sid}: a face has no material")
    print(f"built meshes vs truth: worst vertex {worst:.1e} m")
    check(worst < TOL_M, f"a built vertex is {worst:.3g} m from the truth")
    if bpy.context.scene.trapeze.photos:
        check_cameras(truth, "built cameras")


def scenario(args):
    {"solved": solved, "built": built}[args.what](args)


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(prog="blender --background FILE.blend --python check_scene.py --")
    ap.add_argument("what", choices=["solved", "built"])
    ap.add_argument("--truth", required=True)
    ap.add_argument("--project", required=True)
    ap.add_argument("--export", default=None)
    bgtest.main(scenario, ap.parse_args(bgtest.script_args()))
