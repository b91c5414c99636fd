"""Check a .blend written by a user-level command against the synthetic truth.

Run by ``batch.py`` in a fresh Blender process, on the file a previous
command saved (so each check is also a save-and-reopen check)::

    blender --background SOLVED.blend --python check_scene.py -- solved \\
        --truth truth.json --project project.json --export EXPORT.json
    blender --background BUILT.blend --python check_scene.py -- built \\
        --truth truth.json --project project.json

``solved``: the Trapeze data survived the save (photos, bodies, shapes, every
mark as the exact double of the project file), the stored result is fresh
and matches the truth (K, R, t per photo, every corner), and each photo
camera, through Blender's own ``world_to_camera_view`` (the render size and
pixel aspect of that photo), images the corners where it should. Then ``trapeze.export_project`` writes EXPORT.json, which
must equal the project file (marks and priors, image paths relative to it).

``built``: what ``trapeze.build_scene`` made (issue 4): a ``Trapeze``
collection with a camera per photo and a mesh per shape, the box meshes'
vertex ``i + 2j + 4k`` at the solved corner ``"ijk"`` and the trapezium
quad at X1, X2, X4, X3 (1e-4), outward normals, every face with a
material; the solution and the photo cameras as above.

With noise-free marks the solution must be the truth to 1e-6 and each
camera must image every true corner within 0.01 px of the truth; with noisy
marks (the shipped example's) the intrinsics must be within 3 of the
solver's standard deviations of the truth, rotations within 1 degree,
camera centres and corners within 3 %; either way every camera must image
the solved corners within 0.01 px of the solution's own K [R | t].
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


def corners_of(shape_result) -> dict:
    return {k: np.asarray(v, float) for k, v in shape_result.corners.items()}


def is_exact(result) -> bool:
    """Noise-free marks: the solve is the truth (up to rounding)."""
    return max(ph.rms_px for ph in result.photos.values()) < 1e-6


def check_cameras(result, truth, who):
    """Every photo camera, through Blender's own world_to_camera_view (the
    photo's render size and pixel aspect), images every solved corner where
    the solution's K [R | t] puts it; with noise-free marks also every true
    corner, hidden ones included, where the truth puts it."""
    scene = bpy.context.scene
    tz = scene.trapeze
    worst, worst_truth = {}, {}
    shapes = {sid: corners_of(sr) for sid, sr in result.shapes.items()}
    for i, p in enumerate(tz.photos):
        tz.active_photo = i  # scene camera, render size and pixel aspect follow the photo
        W, H = truth["photos"][p.name]["size"]
        check((scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage) == (W, H, 100),
              f"{who}: photo {p.name}: render size {scene.render.resolution_x}x{scene.render.resolution_y}"
              f" at {scene.render.resolution_percentage} %, expected {W}x{H}")
        check(scene.camera == p.object, f"{who}: activating {p.name} did not make its camera the scene camera")

        def blender_uv(X):
            c = world_to_camera_view(scene, p.object, Vector(X))
            return (c.x * W, (1.0 - c.y) * H)

        ph = result.photos[p.name]
        worst[p.name] = max(dist(blender_uv(X), ph.project(np.asarray([X]))[0])
                            for corners in shapes.values() for X in corners.values())
        if is_exact(result):
            worst_truth[p.name] = max(dist(blender_uv(X), ts["uv"][p.name][lab])
                                      for ts in truth["shapes"].values() for lab, X in ts["corners"].items())
    print(f"{who}: world_to_camera_view of the solved corners vs the solution's K[R|t] (px): "
          + ", ".join(f"{k} {v:.1e}" for k, v in worst.items()))
    check(max(worst.values()) < TOL_PX, f"{who}: a camera images a corner {max(worst.values()):.3g} px off")
    if worst_truth:
        print(f"{who}: world_to_camera_view of the true corners vs truth (px): "
              + ", ".join(f"{k} {v:.1e}" for k, v in worst_truth.items()))
        check(max(worst_truth.values()) < TOL_PX,
              f"{who}: a camera images a true corner {max(worst_truth.values()):.3g} px off")


def rotation_deg(Ra, Rb) -> float:
    c = (np.trace(np.asarray(Ra) @ np.asarray(Rb).T) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def stored_result():
    core = ext("core")
    tz = bpy.context.scene.trapeze
    check(tz.result, "no solve result stored in the scene")
    check(not tz.result_stale, "the stored result is marked stale")
    return core.result_from_dict(json.loads(tz.result))


def check_result(truth):
    """The stored solution against the truth: to 1e-6 with noise-free marks;
    with noisy marks, the intrinsics within 3 standard deviations (the
    solver's own), rotations within 1 degree, camera centres and corners
    within 3 % of the camera's distance."""
    result = stored_result()
    exact = is_exact(result)
    lines = [f"marks {'noise-free: exact comparison' if exact else 'noisy: within the uncertainty'}"]
    for pid, tp in truth["photos"].items():
        ph = result.photos.get(pid)
        check(ph is not None, f"photo {pid} was not solved")
        K, Kt = np.asarray(ph.K), np.asarray(tp["K"])
        C, Ct = -ph.R.T @ ph.t, -tp["R"].T @ tp["t"]
        eR, eC = rotation_deg(ph.R, tp["R"]), dist(C, Ct)
        scale = float(np.linalg.norm(tp["t"]))  # the camera's distance to the origin
        sd = {k: ph.std.get(k) for k in ("fu", "fv", "u0", "v0")}
        got = {"fu": K[0, 0], "fv": K[1, 1], "u0": K[0, 2], "v0": K[1, 2]}
        want = {"fu": Kt[0, 0], "fv": Kt[1, 1], "u0": Kt[0, 2], "v0": Kt[1, 2]}
        lines.append(f"{pid}: " + ", ".join(
            f"{k} {got[k]:.3f}" + (f" +- {sd[k]:.2f}" if sd[k] else "") + f" (truth {want[k]:g})" for k in got)
            + f"; rotation off {eR:.1e} deg, centre off {eC:.1e} m; rms {ph.rms_px:.2g} px")
        if exact:
            check(float(np.abs(K - Kt).max()) / Kt[0, 0] < TOL_REL and eR < TOL_REL and eC < TOL_REL,
                  f"photo {pid}: K, R, t differ from the truth (K {np.abs(K - Kt).max():.2g}, R {eR:.2g} deg, "
                  f"centre {eC:.2g})")
            continue
        for k in got:
            if sd[k]:  # solved (not a known prior): within 3 sigma
                check(abs(got[k] - want[k]) < 3 * sd[k], f"photo {pid}: {k} {got[k]:.2f} +- {sd[k]:.2f}, "
                                                         f"truth {want[k]:g}")
            else:
                check(abs(got[k] - want[k]) < 1e-6 * Kt[0, 0], f"photo {pid}: the prior {k} = {want[k]:g} "
                                                               f"was not kept: {got[k]}")
        check(eR < 1.0, f"photo {pid}: rotation {eR:.2f} deg off")
        check(eC < 0.03 * scale, f"photo {pid}: centre {eC:.3f} off at {scale:.2f}")
    worst = 0.0
    size = max(dist(a, b) for ts in truth["shapes"].values()
               for a in ts["corners"].values() for b in ts["corners"].values())
    for sid, ts in truth["shapes"].items():
        sr = result.shapes.get(sid)
        check(sr is not None, f"shape {sid} was not solved")
        corners = corners_of(sr)
        for lab, X in ts["corners"].items():
            worst = max(worst, dist(corners[lab], X))
    lines.append(f"corners vs truth: worst {worst:.1e} (largest shape {size:.2f})")
    print("solved vs truth:\n  " + "\n  ".join(lines))
    check(worst < (TOL_REL if exact else 0.03 * size), f"a solved corner is {worst:.3g} from the truth")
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
    result = check_result(truth)
    check_cameras(result, truth, "solved cameras")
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
    """The built scene: meshes at the solution's corners (1e-4, float32
    vertices), the solution against the truth (as for ``solved``), cameras
    reproducing the solution."""
    require_addon()
    truth = truth_file.load(args.truth)
    print(f"opened {bpy.data.filepath}")
    coll = bpy.data.collections.get("Trapeze")
    check(coll is not None, "no 'Trapeze' collection in the built scene")
    objects = {ob.name: ob for ob in coll.all_objects}
    print("built: " + ", ".join(f"{n} ({ob.type})" for n, ob in sorted(objects.items())))
    for pid in truth["photos"]:
        check(pid in objects and objects[pid].type == "CAMERA", f"no camera {pid!r} in the Trapeze collection")
    result = check_result(truth)
    worst = 0.0
    for sid, ts in truth["shapes"].items():
        ob = objects.get(sid)
        check(ob is not None and ob.type == "MESH", f"no mesh {sid!r} in the Trapeze collection")
        me = ob.data
        V = [ob.matrix_world @ v.co for v in me.vertices]
        solved = corners_of(result.shapes[sid])
        if ts["kind"] == "parallelepiped":
            check(len(V) == 8 and len(me.polygons) == 6, f"{sid}: {len(V)} vertices, {len(me.polygons)} faces")
            for lab, X in solved.items():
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
                worst = max(worst, dist(v, solved[lab]))
        check(all(len(me.materials) and me.materials[p.material_index] is not None for p in me.polygons),
              f"{sid}: a face has no material")
    print(f"built meshes vs the solution: worst vertex {worst:.1e}")
    check(worst < TOL_M, f"a built vertex is {worst:.3g} from the solved corner")
    check_cameras(result, truth, "built cameras")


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
