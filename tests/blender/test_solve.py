"""Solve and results in bpy: each photo camera must image the solved corners onto the marks.

Ground truth: a synthetic project (devkit.synthetic) with a landscape photo, a
portrait photo and one with fv != fu (aspect 1.2). Check: for every photo,
activate it (render size and pixel aspect follow), then
``bpy_extras.object_utils.world_to_camera_view`` of each solved corner, in
project pixels, is within 0.01 px of the mark. Noise-free marks and float32
camera settings leave errors of about 1e-4 px.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

import scenes
from panel_layout import PanelLayout
from trapeze import core

TOL_PX = 0.01


def projection_errors(scene, photo_ids=None):
    """{photo: max |world_to_camera_view(corner) - mark|} using the scene's stored result."""
    import bpy
    from bpy_extras.object_utils import world_to_camera_view
    from mathutils import Vector

    tz = scene.trapeze
    result = json.loads(tz.result)
    errors = {}
    for i, p in enumerate(tz.photos):
        if photo_ids and p.name not in photo_ids:
            continue
        tz.active_photo = i  # scene camera, render size, pixel aspect follow the photo
        W, H = p.size
        worst = 0.0
        n = 0
        for s in tz.shapes:
            corners = result["shapes"][s.name]["corners"]
            for m in s.marks:
                if m.photo != p.name:
                    continue
                X = corners[m.label] if isinstance(corners, dict) else corners[("X1", "X2", "X3", "X4").index(m.label)]
                c = world_to_camera_view(scene, p.object, Vector(X))
                uv = np.array([c.x * W, (1.0 - c.y) * H])
                worst = max(worst, float(np.hypot(*(uv - np.array(m.co)))))
                n += 1
        assert n >= 6
        errors[p.name] = worst
    return errors


def test_truth_result_lines_cameras_up(bscene, tmp_path):
    """The camera conversion alone: a perfect result, loaded from a file, puts every corner on its mark."""
    import bpy

    path, project, truth = scenes.write_project(str(tmp_path), images=True)
    bpy.ops.trapeze.import_project(filepath=path)
    res = str(tmp_path / "truth.result.json")
    scenes.write_result(res, scenes.truth_result(project, truth))
    assert bpy.ops.trapeze.load_result(filepath=res) == {"FINISHED"}
    errors = projection_errors(bscene)
    print("world_to_camera_view vs marks (px):", {k: f"{v:.2e}" for k, v in errors.items()})
    assert max(errors.values()) < TOL_PX
    cams = {p.name: p.object.data for p in bscene.trapeze.photos}
    assert all(c.sensor_fit == "HORIZONTAL" for c in cams.values())
    assert bscene.trapeze.photos["aniso"].pixel_aspect[:] == pytest.approx((1.2, 1.0))
    bscene.trapeze.active_photo = 2
    assert (bscene.render.pixel_aspect_x, bscene.render.pixel_aspect_y) == pytest.approx((1.2, 1.0))


def test_solve_lines_cameras_up(bscene, tmp_path):
    import bpy

    path, project, truth = scenes.write_project(str(tmp_path), images=True)
    bpy.ops.trapeze.import_project(filepath=path)
    units = (bscene.unit_settings.system, bscene.unit_settings.scale_length, bscene.unit_settings.length_unit)
    bpy.ops.object.select_all(action="DESELECT") if bpy.ops.object.select_all.poll() else None
    assert bpy.ops.trapeze.solve() == {"FINISHED"}
    errors = projection_errors(bscene)
    print("after solve, world_to_camera_view vs marks (px):", {k: f"{v:.2e}" for k, v in errors.items()})
    assert max(errors.values()) < TOL_PX
    assert (bscene.unit_settings.system, bscene.unit_settings.scale_length, bscene.unit_settings.length_unit) == units
    # the cameras are where the truth has them (the world frame is the box's: 000 at the origin, a along +X)
    for p in bscene.trapeze.photos:
        C = -truth.R[p.name].T @ truth.t[p.name]
        assert np.allclose(np.array(p.object.matrix_world.translation), C, atol=1e-4)
    result = core.result_from_dict(json.loads(bscene.trapeze.result))
    assert result.shapes["house"].lengths["a"] == pytest.approx(2.0, rel=1e-6)


def test_solve_error_reports_and_keeps_scene(bscene, tmp_path):
    import bpy

    sc = scenes.box_scene(photos=("land",), window=False)
    sc.shapes[0].known = {}  # no right angles, no lengths: one photo cannot be solved
    path, _, _ = scenes.write_project(str(tmp_path), sc, images=True)
    bpy.ops.trapeze.import_project(filepath=path)
    cam = bscene.trapeze.photos["land"].object
    before = (tuple(map(tuple, cam.matrix_world)), cam.data.lens, cam.data.shift_x, bscene.trapeze.result)
    with pytest.raises(RuntimeError) as info:
        bpy.ops.trapeze.solve()
    msg = str(info.value)
    assert "Traceback" not in msg and msg.count("\n") <= 1
    assert (tuple(map(tuple, cam.matrix_world)), cam.data.lens, cam.data.shift_x, bscene.trapeze.result) == before


def test_solve_in_edit_mode(bscene, tmp_path, ui):
    """Works whatever mode the user is in."""
    import bpy

    path, _, _ = scenes.write_project(str(tmp_path), images=True)
    bpy.ops.trapeze.import_project(filepath=path)
    mesh = bpy.data.meshes.new("m")
    ob = bpy.data.objects.new("m", mesh)
    bscene.collection.objects.link(ob)
    bpy.context.view_layer.objects.active = ob
    with bpy.context.temp_override(**ui):
        bpy.ops.object.mode_set(mode="EDIT")
        assert bpy.ops.trapeze.solve() == {"FINISHED"}
        assert ob.mode == "EDIT"
        bpy.ops.object.mode_set(mode="OBJECT")
    assert max(projection_errors(bscene).values()) < TOL_PX


def test_load_result_bad_input(bscene, tmp_path):
    import bpy

    path, project, truth = scenes.write_project(str(tmp_path), images=True)
    bpy.ops.trapeze.import_project(filepath=path)
    before = bscene.trapeze.result
    with pytest.raises(RuntimeError, match="no such file"):
        bpy.ops.trapeze.load_result(filepath=str(tmp_path / "none.json"))
    other = scenes.truth_result(project, truth)
    other.photos["stranger"] = other.photos.pop("land")
    res = str(tmp_path / "r.json")
    scenes.write_result(res, other)
    with pytest.raises(RuntimeError, match="stranger"):
        bpy.ops.trapeze.load_result(filepath=res)
    assert bscene.trapeze.result == before


REOPEN = r"""
import json, sys
sys.path.insert(0, {here!r})
import blender_env
blender_env.prepare()
import bpy
blender_env.enable()
bpy.ops.wm.open_mainfile(filepath={blend!r})
sc = bpy.context.scene
tz = sc.trapeze
bpy.ops.trapeze.export_project(filepath={out!r})
cams = {{p.name: [p.object.name, p.object.data.lens, p.object.data.shift_x, p.object.data.shift_y,
                  list(p.pixel_aspect), [list(r) for r in p.object.matrix_world]] for p in tz.photos}}
print("JSON" + json.dumps({{"cams": cams, "result": tz.result, "active": tz.active_photo}}))
"""


def test_save_reopen_in_fresh_process(bscene, tmp_path):
    import bpy

    path, project, truth = scenes.write_project(str(tmp_path), images=True)
    bpy.ops.trapeze.import_project(filepath=path)
    scenes.write_result(str(tmp_path / "r.json"), scenes.truth_result(project, truth))
    bpy.ops.trapeze.load_result(filepath=str(tmp_path / "r.json"))
    blend = str(tmp_path / "scene.blend")
    bpy.ops.wm.save_as_mainfile(filepath=blend)
    cams = {p.name: [p.object.name, p.object.data.lens, p.object.data.shift_x, p.object.data.shift_y,
                     list(p.pixel_aspect), [list(r) for r in p.object.matrix_world]] for p in bscene.trapeze.photos}
    out = str(tmp_path / "reexported.json")
    code = REOPEN.format(here=os.path.dirname(__file__), blend=blend, out=out)
    env = dict(os.environ)
    env.pop("BLENDER_USER_RESOURCES", None)  # the child makes its own
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    line = next(x for x in proc.stdout.splitlines() if x.startswith("JSON"))
    child = json.loads(line[4:])
    assert child["cams"] == cams
    assert child["result"] == bscene.trapeze.result
    assert scenes.marks_of(scenes.load_json(out)) == scenes.marks_of(scenes.load_json(path))
    assert core.project_to_dict(core.load_project(out)) == core.project_to_dict(core.load_project(path))


def test_stored_result_is_one_cached_typed_reader(bscene, tmp_path, extmod):
    """The panel and the overlay read ``result_io.stored_result``: parsed once per stored text, re-read
    when the text changes (a solve, undo, a reloaded file), None for none or one it cannot read."""
    import bpy

    result_io, overlay = extmod("addon.result_io"), extmod("addon.overlay")
    path, project, truth = scenes.write_project(str(tmp_path), images=True)
    bpy.ops.trapeze.import_project(filepath=path)
    truth_res = scenes.truth_result(project, truth)
    res = str(tmp_path / "truth.result.json")
    scenes.write_result(res, truth_res)
    assert bpy.ops.trapeze.load_result(filepath=res) == {"FINISHED"}
    first = result_io.stored_result(bscene)
    assert isinstance(first, extmod("core").Result) and result_io.stored_result(bscene) is first
    assert first.rms_px == pytest.approx(truth_res.rms_px)
    # a changed text is a new parse, with the new numbers
    doc = json.loads(bscene.trapeze.result)
    doc["rms_px"] = 7.5
    sid = next(s for s, d in doc["shapes"].items() if d["kind"] == "parallelepiped")
    pid, label = bscene.trapeze.photos[0].name, "000"
    doc["shapes"][sid]["residuals_px"] = {pid: {label: [3.0, 4.0]}}
    bscene.trapeze.result = json.dumps(doc)
    second = result_io.stored_result(bscene)
    assert second is not first and second.rms_px == 7.5
    # the overlay's residuals come from the same typed result: |(3, 4)| = 5 px
    assert overlay._residuals(bscene)[(sid, pid, label)] == pytest.approx(5.0)
    bscene.trapeze.result = "{not json"
    assert result_io.stored_result(bscene) is None and overlay._residuals(bscene) == {}
    bscene.trapeze.result = ""
    assert result_io.stored_result(bscene) is None


def test_solve_panel_reads_the_typed_result(bscene, tmp_path, extmod):
    """The Solve panel's numbers are the stored result's (a truth result loaded from a file)."""
    import bpy
    from types import SimpleNamespace

    panels = extmod("addon.panels")
    path, project, truth = scenes.write_project(str(tmp_path), images=True)
    bpy.ops.trapeze.import_project(filepath=path)
    res = str(tmp_path / "truth.result.json")
    truth_res = scenes.truth_result(project, truth)
    box = next(s for s in truth_res.shapes.values() if s.kind == "parallelepiped")
    box.lengths["a"] = float(np.linalg.norm(np.subtract(box.corners["100"], box.corners["000"])))
    scenes.write_result(res, truth_res)
    assert bpy.ops.trapeze.load_result(filepath=res) == {"FINISHED"}
    layout = PanelLayout()
    panels.TRAPEZE_PT_solve.draw(SimpleNamespace(layout=layout), SimpleNamespace(scene=bscene))
    labels = layout.labels
    assert f"RMS {truth_res.rms_px:.3f} px" in labels
    for pid, pr in truth_res.photos.items():
        assert f"{pid}: RMS {pr.rms_px:.3f} px" in labels
        assert f"  focal {pr.K[0][0]:.1f} px" in labels
    assert f"  a = {box.lengths['a']:.4g} {bscene.trapeze.units}" in labels
    bscene.trapeze.result = ""
    layout = PanelLayout()
    panels.TRAPEZE_PT_solve.draw(SimpleNamespace(layout=layout), SimpleNamespace(scene=bscene))
    assert layout.labels[-1] == "Not solved yet"
