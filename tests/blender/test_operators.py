"""Operators through bpy.ops.trapeze.*: import, export, photos, bodies, shapes, bad input."""

from __future__ import annotations

import json
import os
import re
from types import SimpleNamespace

import pytest

import scenes
from panel_layout import PanelLayout
from trapeze import core


def snapshot(scene):
    """Everything the operators may change, as plain data (to check 'left as it was')."""
    import bpy

    tz = scene.trapeze
    return {
        "doc": json.dumps(scene_doc(scene), sort_keys=True) if len(tz.photos) else None,
        "objects": sorted(o.name for o in bpy.data.objects),
        "active": (tz.active_photo, tz.active_shape, tz.active_camera),
        "result": tz.result,
        "camera": scene.camera.name if scene.camera else None,
        "render": (scene.render.resolution_x, scene.render.resolution_y,
                   scene.render.pixel_aspect_x, scene.render.pixel_aspect_y),
        "units": (scene.unit_settings.system, scene.unit_settings.scale_length, scene.unit_settings.length_unit),
    }


def scene_doc(scene):
    import sys

    scene_io = sys.modules["bl_ext.user_default.trapeze.addon.scene_io"]
    return scene_io.project_dict_from_scene(scene)


def test_import_builds_cameras_and_data(bscene, tmp_path):
    import bpy

    path, project, _ = scenes.write_project(str(tmp_path), images=True)
    assert bpy.ops.trapeze.import_project(filepath=path) == {"FINISHED"}
    tz = bscene.trapeze
    assert [p.name for p in tz.photos] == ["land", "port", "aniso"]
    for p in tz.photos:
        ob = bpy.data.objects[p.name]
        assert p.object == ob and ob.type == "CAMERA" and ob.trapeze.photo_id == p.name
        bg = ob.data.background_images[0]
        assert bg.frame_method == "STRETCH" and bg.image is not None
        assert os.path.samefile(bpy.path.abspath(bg.image.filepath), tmp_path / "images" / f"{p.name}.png")
        assert tuple(p.size) == project.photo(p.name).size
    assert [s.name for s in tz.shapes] == ["house", "window"]
    assert tz.shapes["window"].preset == "RECTANGLE"
    # the active photo drives the scene camera and the render size
    assert bscene.camera.name == "land"
    assert (bscene.render.resolution_x, bscene.render.resolution_y) == (1024, 768)


def test_export_round_trip_is_lossless(bscene, tmp_path):
    import bpy

    path, _, _ = scenes.write_project(str(tmp_path), images=True)
    bpy.ops.trapeze.import_project(filepath=path)
    out = str(tmp_path / "again.json")
    assert bpy.ops.trapeze.export_project(filepath=out) == {"FINISHED"}
    want = core.project_to_dict(core.load_project(path))
    got = core.project_to_dict(core.load_project(out))
    assert got == want  # bit for bit: marks and priors are doubles again
    assert scenes.load_json(out)["shapes"][0]["marks"] == scenes.load_json(path)["shapes"][0]["marks"]


def test_export_keeps_unknown_fields_and_moves_image_paths(bscene, tmp_path):
    import bpy

    path, _, _ = scenes.write_project(str(tmp_path), images=True)
    doc = scenes.load_json(path)
    doc["note"] = {"by": "a newer Trapeze"}
    doc["photos"][0]["exif"] = {"iso": 100}
    doc["shapes"][0]["colour"] = "red"
    doc["shapes"][1]["known"]["future"] = 3
    with open(path, "w") as f:
        json.dump(doc, f)
    bpy.ops.trapeze.import_project(filepath=path)
    sub = tmp_path / "elsewhere"
    sub.mkdir()
    out = str(sub / "p.json")
    bpy.ops.trapeze.export_project(filepath=out)
    got = scenes.load_json(out)
    assert got["note"] == {"by": "a newer Trapeze"}
    assert got["photos"][0]["exif"] == {"iso": 100}
    assert got["shapes"][0]["colour"] == "red" and got["shapes"][1]["known"]["future"] == 3
    assert got["photos"][0]["image"] == "../images/land.png"
    assert os.path.isfile(sub / got["photos"][0]["image"])


def test_export_keeps_the_distortion_prior(bscene, tmp_path):
    import bpy

    path, _, _ = scenes.write_project(str(tmp_path), images=True)
    doc = scenes.load_json(path)
    assert len(doc["cameras"]) >= 2
    doc["cameras"][0]["distortion"] = None  # estimate it
    doc["cameras"][1]["distortion"] = {"model": "radial", "k1": -0.1, "k2": 0.01}  # known
    with open(path, "w") as f:
        json.dump(doc, f)
    bpy.ops.trapeze.import_project(filepath=path)
    out = str(tmp_path / "again.json")
    assert bpy.ops.trapeze.export_project(filepath=out) == {"FINISHED"}
    got = scenes.load_json(out)["cameras"]
    assert got[0]["distortion"] is None and got[1]["distortion"] == {"model": "radial", "k1": -0.1, "k2": 0.01}
    assert all("distortion" not in c for c in got[2:])  # absent stays absent


def test_missing_image_is_reported_not_fatal(bscene, tmp_path):
    import bpy

    path, _, _ = scenes.write_project(str(tmp_path), images=True)
    os.remove(tmp_path / "images" / "port.png")
    assert bpy.ops.trapeze.import_project(filepath=path) == {"FINISHED"}
    tz = bscene.trapeze
    assert len(tz.photos) == 3
    assert tz.photos["port"].object.data.background_images[0].image is None
    assert tz.photos["land"].object.data.background_images[0].image is not None


@pytest.mark.parametrize(
    "content, words",
    [
        (None, "no such file"),
        ("{not json", "not valid JSON"),
        ('{"format": "trapeze.project", "version": 1, "photos": []}', "photos"),
        ('{"format": "other"}', "format"),
    ],
)
def test_import_bad_file_reports_and_keeps_scene(bscene, tmp_path, content, words):
    import bpy

    good, _, _ = scenes.write_project(str(tmp_path), images=True)
    bpy.ops.trapeze.import_project(filepath=good)
    before = snapshot(bscene)
    bad = tmp_path / "bad.json"
    if content is not None:
        bad.write_text(content)
    with pytest.raises(RuntimeError, match=words):
        bpy.ops.trapeze.import_project(filepath=str(bad))
    assert snapshot(bscene) == before


def test_export_bad_paths(bscene, tmp_path):
    import bpy

    with pytest.raises(RuntimeError, match="no Trapeze photos"):
        bpy.ops.trapeze.export_project(filepath=str(tmp_path / "x.json"))
    path, _, _ = scenes.write_project(str(tmp_path), images=True)
    bpy.ops.trapeze.import_project(filepath=path)
    before = snapshot(bscene)
    with pytest.raises(RuntimeError, match="no such folder"):
        bpy.ops.trapeze.export_project(filepath=str(tmp_path / "nope" / "x.json"))
    assert snapshot(bscene) == before
    assert not (tmp_path / "nope").exists()


def _png(path, size):
    from PIL import Image

    Image.new("RGB", size, (10, 20, 30)).save(path)
    return str(path)


def test_add_activate_remove_photo(bscene, tmp_path):
    import bpy

    a = _png(tmp_path / "wide.png", (640, 480))
    b = _png(tmp_path / "tall.png", (300, 500))
    assert bpy.ops.trapeze.add_photo(filepath=a) == {"FINISHED"}
    assert bpy.ops.trapeze.add_photo(filepath=b) == {"FINISHED"}
    tz = bscene.trapeze
    assert [p.name for p in tz.photos] == ["wide", "tall"]
    assert bscene.camera.name == "tall"
    assert (bscene.render.resolution_x, bscene.render.resolution_y, bscene.render.resolution_percentage) == (300, 500, 100)
    ob = bpy.data.objects["wide"]
    assert ob.data.background_images[0].frame_method == "STRETCH"
    assert ob.data.background_images[0].image.size[:] == (640, 480)
    assert bpy.ops.trapeze.activate_photo(photo_id="wide") == {"FINISHED"}
    assert bscene.camera == ob and bscene.render.resolution_x == 640
    tz.active_photo = 1  # the sidebar list does this
    assert bscene.camera.name == "tall" and bscene.render.resolution_y == 500
    assert bpy.ops.trapeze.remove_photo(photo_id="wide") == {"FINISHED"}
    assert "wide" not in bpy.data.objects and [p.name for p in tz.photos] == ["tall"]


def test_add_photo_bad_input(bscene, tmp_path):
    import bpy

    before = snapshot(bscene)
    with pytest.raises(RuntimeError, match="no such image file"):
        bpy.ops.trapeze.add_photo(filepath=str(tmp_path / "missing.jpg"))
    junk = tmp_path / "junk.png"
    junk.write_bytes(b"not an image")
    with pytest.raises(RuntimeError, match="cannot read"):
        bpy.ops.trapeze.add_photo(filepath=str(junk))
    with pytest.raises(RuntimeError, match="no camera body"):
        bpy.ops.trapeze.add_photo(filepath=_png(tmp_path / "ok.png", (10, 10)), camera="nobody")
    assert snapshot(bscene)["objects"] == before["objects"]
    assert len(bscene.trapeze.photos) == 0


def test_bodies_and_shapes(bscene, tmp_path):
    import bpy

    bpy.ops.trapeze.add_photo(filepath=_png(tmp_path / "p.png", (64, 48)))
    tz = bscene.trapeze
    body = tz.photos["p"].camera
    assert tz.cameras[body].principal_point == "CENTER"
    with pytest.raises(RuntimeError, match="is used by photos p"):
        bpy.ops.trapeze.remove_camera(name=body)
    assert bpy.ops.trapeze.add_camera(name="zoom") == {"FINISHED"}
    assert bpy.ops.trapeze.remove_camera(name="zoom") == {"FINISHED"}
    with pytest.raises(RuntimeError, match="no camera body 'zoom'"):
        bpy.ops.trapeze.remove_camera(name="zoom")
    assert bpy.ops.trapeze.add_shape(kind="TRAPEZIUM", preset="SQUARE") == {"FINISHED"}
    s = tz.shapes[-1]
    assert (s.use_r, s.r, s.use_angle, s.angle_deg, s.use_t, s.t) == (True, 1.0, True, 90.0, True, 1.0)
    assert bpy.ops.trapeze.add_shape(kind="PARALLELEPIPED") == {"FINISHED"}
    assert tz.shapes[-1].use_angle_ab and tz.shapes[-1].use_angle_ca
    with pytest.raises(RuntimeError, match="no shape 'nope'"):
        bpy.ops.trapeze.remove_shape(name="nope")
    assert bpy.ops.trapeze.remove_shape(name=s.name) == {"FINISHED"}
    assert [x.name for x in tz.shapes] == ["box"]
    with pytest.raises(RuntimeError, match="no marks"):
        bpy.ops.trapeze.clear_marks(name="box", photo_id="p")


def test_poll_messages(bscene, tmp_path):
    """Each greyed-out operator says why (the first requirement it misses), and is enabled once it is met."""
    import bpy

    empty = {"solve": "Add a photo (or import a project) first", "build_scene": "Add a photo (or import a project) first",
             "export_project": "The scene has no Trapeze photos to export",
             "load_result": "Import the project first: the result is applied to its photos",
             "remove_photo": "There is no photo to remove", "remove_camera": "There is no camera body to remove",
             "remove_shape": "There is no shape to remove"}
    for name, message in empty.items():
        op = getattr(bpy.ops.trapeze, name)
        assert not op.poll(), name
        with pytest.raises(RuntimeError, match=re.escape(message)):
            op()
    bpy.ops.trapeze.add_photo(filepath=_png(tmp_path / "p.png", (64, 48)))
    with pytest.raises(RuntimeError, match="Mark a shape in a photo first"):
        bpy.ops.trapeze.solve()
    with pytest.raises(RuntimeError, match="Mark a shape and solve first"):
        bpy.ops.trapeze.build_scene()
    for name in ("export_project", "load_result", "remove_photo", "remove_camera"):
        assert getattr(bpy.ops.trapeze, name).poll(), name
    assert not bpy.ops.trapeze.remove_shape.poll()


def test_remove_camera_names_the_body_or_takes_the_active_one(bscene, tmp_path):
    """Remove Camera Body looks its body up as Remove Photo and Remove Shape do (by id, else the active one)."""
    import bpy

    bpy.ops.trapeze.add_photo(filepath=_png(tmp_path / "p.png", (64, 48)))
    tz = bscene.trapeze
    with pytest.raises(RuntimeError, match=r"no camera body 'nope' in this scene: use one of p"):
        bpy.ops.trapeze.remove_camera(name="nope")
    tz.active_camera = -1
    with pytest.raises(RuntimeError, match="no active camera body: add a camera body or pick one in the Trapeze sidebar"):
        bpy.ops.trapeze.remove_camera()
    assert bpy.ops.trapeze.add_camera(name="spare") == {"FINISHED"}
    assert tz.cameras[tz.active_camera].name == "spare"
    assert bpy.ops.trapeze.remove_camera() == {"FINISHED"}
    assert [c.name for c in tz.cameras] == ["p"]


def test_sidebar_lists_and_given_values_greyed_until_ticked(bscene, tmp_path, extmod):
    """The Photos, Camera Bodies and Shapes panels each draw their list; a body's focal, aspect and skew are
    editable only while their box is ticked; the preferences show every preference the add-on declares."""
    import bpy

    path, _, _ = scenes.write_project(str(tmp_path), images=True)
    assert bpy.ops.trapeze.import_project(filepath=path) == {"FINISHED"}
    panels, tz = extmod("addon.panels"), bscene.trapeze

    def shown(panel):
        layout = PanelLayout()
        panel.draw(SimpleNamespace(layout=layout), SimpleNamespace(scene=bscene))
        return layout

    assert shown(panels.TRAPEZE_PT_photos).lists == [("TRAPEZE_UL_photos", "photos", "active_photo")]
    assert shown(panels.TRAPEZE_PT_shapes).lists == [("TRAPEZE_UL_shapes", "shapes", "active_shape")]
    body = tz.cameras[tz.active_camera]
    for flags in ((True, False, True), (False, True, False)):
        body.focal_known, body.aspect_known, body.skew_known = flags
        layout = shown(panels.TRAPEZE_PT_cameras)
        assert layout.lists == [("TRAPEZE_UL_cameras", "cameras", "active_camera")]
        editable = dict(zip(layout.props, layout.editable))
        assert [editable[name] for name in ("focal_px", "aspect", "skew")] == list(flags)
        assert editable["focal_known"] and editable["principal_point"]
    prefs = extmod("addon.preferences")
    layout = PanelLayout()
    prefs.TRAPEZE_AP_preferences.draw(SimpleNamespace(layout=layout), None)
    assert layout.props == list(prefs.TRAPEZE_AP_preferences.__annotations__)


def test_undo_restores_import(bscene, ui, tmp_path):
    import bpy

    path, _, _ = scenes.write_project(str(tmp_path), images=True)
    with bpy.context.temp_override(**ui):
        bpy.ops.ed.undo_push(message="before")
        bpy.ops.trapeze.import_project(filepath=path)
        assert len(bpy.context.scene.trapeze.photos) == 3
        # Blender pushes the operator's own step when a user runs it; from a
        # script in background mode the step is pushed here instead.
        bpy.ops.ed.undo_push(message="import")
        bpy.ops.ed.undo()
        assert len(bpy.context.scene.trapeze.photos) == 0
        assert "land" not in bpy.data.objects
        bpy.ops.ed.redo()
        assert len(bpy.context.scene.trapeze.photos) == 3


def test_import_refuses_shapes_the_add_on_cannot_edit_and_keeps_scene(bscene, tmp_path):
    import bpy

    good, _, _ = scenes.write_project(str(tmp_path), images=True)
    bpy.ops.trapeze.import_project(filepath=good)
    before = snapshot(bscene)
    d = json.loads(open(good).read())
    pts = [[100.0, 100.0], [300.0, 110.0], [120.0, 300.0], [280.0, 320.0], [60.0, 60.0], [400.0, 70.0]]
    d["shapes"].append({"id": "pair", "kind": "cohemline", "known": {"r1": 1.0, "r2": 1.0}, "marks": {"land": pts}})
    bad = tmp_path / "cohemline.json"
    bad.write_text(json.dumps(d))
    with pytest.raises(RuntimeError, match=r"shapes\['pair'\]\.kind.*trapeze solve"):
        bpy.ops.trapeze.import_project(filepath=str(bad))
    assert snapshot(bscene) == before
