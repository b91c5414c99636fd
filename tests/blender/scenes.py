"""Synthetic projects with ground truth for the Blender tests (built on devkit.synthetic).

The venv's ``trapeze.core`` builds inputs and ground truth only; the scene is
then driven through ``bpy.ops.trapeze.*`` (the extension has its own copy of
the core, loaded as ``bl_ext.user_default.trapeze.core``).
"""

from __future__ import annotations

import json
import os

import numpy as np

from trapeze import core
from devkit import synthetic as syn

TARGET = (1.0, 0.75, 0.5)

#: photo id -> (K, size, priors, camera centre): landscape, portrait, fv != fu.
PHOTOS = {
    "land": (syn.K_matrix(1100.0, u0=512.0, v0=384.0), (1024, 768), {"principal_point": "center"}, (-2.5, -5.5, 3.0)),
    "port": (syn.K_matrix(1000.0, u0=384.0, v0=512.0), (768, 1024), {"principal_point": "center"}, (1.2, -6.5, 2.6)),
    "aniso": (
        syn.K_matrix(950.0, fv=1140.0, u0=512.0, v0=384.0),
        (1024, 768),
        {"principal_point": "center", "aspect": 1.2},
        (4.5, -5.0, 3.5),
    ),
}


def box_scene(photos=("land", "port", "aniso"), window=True) -> syn.Scene:
    sc = syn.Scene()
    for pid in photos:
        K, size, priors, centre = PHOTOS[pid]
        sc.add_body(f"{pid}-body", K, size, **priors)
        R, t = syn.look_at(centre, TARGET)
        sc.add_photo(pid, f"{pid}-body", R, t)
    sc.add_box("house", (2.0, 1.5, 1.0), known={"angles_deg": {"ab": 90, "bc": 90, "ca": 90}, "lengths": {"a": 2.0}})
    if window:
        sc.add_trapezium("window", (0.5, 0.0, 0.3), (1, 0, 0), (0, 0, 1), 0.6, 1.0, 0.8, 90.0,
                         known={"r": 1.0, "angle_deg": 90.0})
    return sc


def write_project(folder: str, sc: syn.Scene | None = None, images: bool = False, name: str = "project.json"):
    """Write the scene's project (marks exact, no noise); returns (path, project, truth)."""
    sc = sc or box_scene()
    project, truth = sc.project(noise_px=0.0)
    for p in project.photos:
        p.image = f"images/{p.id}.png"
    path = os.path.join(folder, name)
    core.save_project(project, path)
    if images:
        os.makedirs(os.path.join(folder, "images"), exist_ok=True)
        from PIL import Image

        for p in project.photos:
            Image.new("RGB", p.size, (120, 130, 140)).save(os.path.join(folder, "images", f"{p.id}.png"))
    return path, core.load_project(path), truth


class AsScene:
    """A project already made, in the place of the synthetic scene :func:`write_project` takes."""

    def __init__(self, project):
        self._project = project

    def project(self, noise_px=0.0):
        return self._project, None


def import_project(path) -> None:
    """File > Import > Trapeze Project of ``path`` into the current scene; it must succeed."""
    import bpy

    assert bpy.ops.trapeze.import_project(filepath=str(path)) == {"FINISHED"}


def import_and_solve(scene, path):
    """Import ``path`` into ``scene`` and solve it (both must succeed, the result fresh); the scene's Trapeze state."""
    import bpy

    import_project(path)
    tz = scene.trapeze
    assert bpy.ops.trapeze.solve() == {"FINISHED"} and not tz.result_stale
    return tz


def assert_exports_the_same(path, folder) -> None:
    """File > Export > Trapeze Project of the current scene (into ``folder``) writes the document at ``path``."""
    import bpy

    out = os.path.join(str(folder), "again.json")
    assert bpy.ops.trapeze.export_project(filepath=out) == {"FINISHED"}
    assert load_json(out) == load_json(path)


def assert_each_change_invalidates(tz, changes) -> None:
    """Each ``(owner, property, value)`` set, one at a time, marks the scene's result as stale."""
    for owner, prop, value in changes:
        tz.result_stale = False
        setattr(owner, prop, value)
        assert tz.result_stale, prop


def truth_result(project, truth) -> core.Result:
    """The exact answer as a core Result (what a perfect solver returns)."""
    photos = {
        pid: core.PhotoResult(K=truth.K[pid], R=truth.R[pid], t=truth.t[pid], rms_px=0.0, std={})
        for pid in truth.K
    }
    shapes = {}
    for s in project.shapes:
        shapes[s.id] = core.ShapeResult(kind=s.kind, corners=dict(zip(s.labels(), truth.corners[s.id])))
    return core.Result(photos=photos, shapes=shapes)


def write_result(path: str, result: core.Result) -> None:
    core.write_json_atomic(path, core.result_to_dict(result))


def marks_of(doc: dict) -> dict:
    """{(shape, photo, label): (u, v)} of a project document."""
    out = {}
    for s in doc["shapes"]:
        for pid, m in s["marks"].items():
            items = m.items() if isinstance(m, dict) else zip(("X1", "X2", "X3", "X4"), m)
            for lab, uv in items:
                out[(s["id"], pid, lab)] = tuple(uv)
    return out


def load_json(path):
    with open(path, encoding="utf-8") as f:
        return json.load(f)


def rna_dump(pg):
    """Every property of a Blender property group (and of the groups in it) as plain data: what a refused
    operator must leave as it was, readable however broken a script left the data."""
    import bpy

    out = {}
    for prop in pg.bl_rna.properties:
        k = prop.identifier
        if k == "rna_type":
            continue
        v = getattr(pg, k)
        if prop.type == "COLLECTION":
            out[k] = [rna_dump(x) for x in v]
        elif prop.type == "POINTER":
            out[k] = rna_dump(v) if isinstance(v, bpy.types.PropertyGroup) else getattr(v, "name", None)
        elif hasattr(v, "__len__") and not isinstance(v, str):
            out[k] = list(v)
        else:
            out[k] = v
    return out


def full_snapshot(scene):
    """Everything an operator could change, as plain data: the Trapeze data whole, every object (camera
    lens, shift, pose, background image), the render settings, the counts of Blender's datablocks."""
    import bpy

    tz = scene.trapeze
    cams = {}
    for ob in bpy.data.objects:
        d = [ob.name, [list(r) for r in ob.matrix_world], [c.name for c in ob.users_collection]]
        if ob.type == "CAMERA":
            c = ob.data
            d += [c.lens, c.sensor_width, c.shift_x, c.shift_y, c.sensor_fit,
                  [bg.image.name if bg.image else None for bg in c.background_images]]
        cams[ob.name] = d
    return {
        "trapeze": rna_dump(tz),
        "objects": cams,
        "camera": scene.camera.name if scene.camera else None,
        "render": (scene.render.resolution_x, scene.render.resolution_y,
                   scene.render.pixel_aspect_x, scene.render.pixel_aspect_y),
        "counts": {k: len(getattr(bpy.data, k)) for k in ("objects", "cameras", "images", "meshes", "materials",
                                                          "collections")},
    }
