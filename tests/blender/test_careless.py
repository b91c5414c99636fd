"""What a careless user or a script does to the scene, and what every operator then says (issue 22).

A solved scene is broken the way a script breaks it (a box's kind switched
to Lines, a mark relabelled, a JSON field set to JSON of the wrong type, a
face's corners set to a number); then every operator that reads the project
(Solve, Build Scene, Export, Load Result) must refuse in one line naming the
field and the fix, with CANCELLED and the scene exactly as it was: twice in
a row, and again after undo and redo. The sidebar and the overlay draw every
broken state without raising. Each case was a traceback or a silently wrong
answer before.
"""

from __future__ import annotations

import json
import struct
from types import SimpleNamespace

import numpy as np
import pytest

import scenes
from conftest import view3d_override
from panel_layout import PanelLayout
from scenes import full_snapshot
from trapeze import core


@pytest.fixture
def solved(bscene, tmp_path):
    """The box project imported and solved, its result written to a file too; returns that file's path."""
    import bpy

    path, project, truth = scenes.write_project(str(tmp_path), images=True)
    scenes.import_and_solve(bscene, path)
    res = str(tmp_path / "own.result.json")
    scenes.write_result(res, scenes.truth_result(project, truth))
    return res


def _add_face(tz, points: str):
    import bpy

    assert bpy.ops.trapeze.add_shape(kind="FACE") == {"FINISHED"}
    tz.shapes["face"].face_points = points


def _relabel(shape, index, label):
    shape.marks[index].label = label


#: name -> (how a script breaks the scene, the words the refusal must hold)
BROKEN = {
    "box-switched-to-lines": (lambda tz: setattr(tz.shapes["house"], "kind", "LINES"),
                              ["shapes['house'].marks[", "labelled '000'", "'line.point'", "set the kind back"]),
    "trapezium-switched-to-lines": (lambda tz: setattr(tz.shapes["window"], "kind", "LINES"),
                                    ["shapes['window']", "labelled 'X1'", "'line.point'"]),
    "box-switched-to-face": (lambda tz: setattr(tz.shapes["house"], "kind", "FACE"),
                             ["shapes['house']", "a face has no marks of its own", "set its kind back"]),
    "empty-label": (lambda tz: _relabel(tz.shapes["house"], 0, ""),
                    ["shapes['house'].marks[", "labelled ''", "000 to 111"]),
    "zzz-label": (lambda tz: _relabel(tz.shapes["window"], 2, "zzz"),
                  ["shapes['window'].marks[", "labelled 'zzz'", "X1 to X4"]),
    "corner-marked-twice": (lambda tz: _relabel(tz.shapes["house"], 1, tz.shapes["house"].marks[0].label),
                            ["shapes['house'].marks[", "marked twice", "remove one"]),
    "frame-a-list": (lambda tz: setattr(tz.photos["land"], "frame", "[1, 2]"),
                     ["photos['land'].frame", "'[1, 2]' is not a JSON object", "set it to ''"]),
    "frame-without-points": (lambda tz: setattr(tz.photos["land"], "frame", '{"origin": 1}'),
                             ["photos['land'].frame", "is not a frame", "\"origin\": [u, v]"]),
    "frame-not-json": (lambda tz: setattr(tz.photos["port"], "frame", "origin 1 2"),
                       ["photos['port'].frame", "is not JSON"]),
    "scene-extra-a-list": (lambda tz: setattr(tz, "extra", "[1]"),
                           ["scene.trapeze.extra", "'[1]' is not a JSON object", "set it to a JSON object"]),
    "photo-extra-a-number": (lambda tz: setattr(tz.photos["port"], "extra", "3"),
                             ["photos['port'].extra", "'3' is not a JSON object"]),
    "body-extra-a-string": (lambda tz: setattr(tz.cameras["land-body"], "extra", '"x"'),
                            ["cameras['land-body'].extra", "is not a JSON object"]),
    "shape-extra-null": (lambda tz: setattr(tz.shapes["window"], "extra", "null"),
                         ["shapes['window'].extra", "'null' is not a JSON object"]),
    "known-extra-a-list": (lambda tz: setattr(tz.shapes["house"], "known_extra", "[]"),
                           ["shapes['house'].known_extra", "is not a JSON object"]),
    "face-points-a-number": (lambda tz: _add_face(tz, "5"),
                             ["shapes['face'].face_points", "'5' is not a JSON list", "house:011"]),
    "face-points-not-strings": (lambda tz: _add_face(tz, '["house:000", 1, "house:010"]'),
                                ["shapes['face'].face_points", "not a string"]),
}


def _operators(result_file):
    import bpy

    return {
        "solve": lambda: bpy.ops.trapeze.solve(),
        "build": lambda: bpy.ops.trapeze.build_scene(solve=True),
        "build-stored": lambda: bpy.ops.trapeze.build_scene(),
        "export": lambda: bpy.ops.trapeze.export_project(filepath=result_file.replace(".result.json", ".out.json")),
        "load-result": lambda: bpy.ops.trapeze.load_result(filepath=result_file),
    }


def _refused(op, words, what):
    with pytest.raises(RuntimeError) as err:
        op()
    msg = str(err.value)
    assert "Traceback" not in msg and msg.strip().count("\n") == 0, (what, msg)
    for w in words:
        assert w in msg, (what, w, msg)
    return msg


def _draws(scene, extmod):
    """The sidebar's panels and the camera view's overlay draw the scene without raising."""
    panels, overlay = extmod("addon.panels"), extmod("addon.overlay")
    for panel in (panels.TRAPEZE_PT_photos, panels.TRAPEZE_PT_cameras, panels.TRAPEZE_PT_shapes,
                  panels.TRAPEZE_PT_solve, panels.TRAPEZE_PT_file):
        for i in range(len(scene.trapeze.shapes)):  # every shape's own part of the Shapes panel
            scene.trapeze.active_shape = i
            panel.draw(SimpleNamespace(layout=PanelLayout()), SimpleNamespace(scene=scene))
    rv3d = SimpleNamespace(view_perspective="CAMERA", view_camera_zoom=0.0, view_camera_offset=(0.0, 0.0))
    items = overlay.overlay_items(scene, SimpleNamespace(width=1200, height=900), rv3d)
    assert items["photo"] == scene.trapeze.active().name


@pytest.mark.parametrize("case", list(BROKEN))
def test_a_broken_scene_is_refused_in_one_line_and_left_as_it_was(solved, bscene, extmod, case):
    import bpy

    breaks, words = BROKEN[case]
    ui = view3d_override()
    with bpy.context.temp_override(**ui):
        bpy.ops.ed.undo_push(message="solved")
        breaks(bpy.context.scene.trapeze)
        bpy.ops.ed.undo_push(message="broken")
        scene = bpy.context.scene
        active = scene.trapeze.active_shape
        _draws(scene, extmod)
        scene.trapeze.active_shape = active
        before = full_snapshot(scene)
        ops = _operators(solved)
        for name, op in ops.items():
            first = _refused(op, words, name)
            assert _refused(op, words, name) == first  # twice in a row: the same line
            assert full_snapshot(bpy.context.scene) == before, name
        bpy.ops.ed.undo()
        assert bpy.ops.trapeze.export_project(filepath=solved.replace(".result.json", ".ok.json")) == {"FINISHED"}
        bpy.ops.ed.redo()
        assert full_snapshot(bpy.context.scene) == before
        for name, op in ops.items():
            _refused(op, words, f"{name} after undo and redo")
        assert full_snapshot(bpy.context.scene) == before
        # the operators that edit the scene without reading the project work on it (or refuse in one line)
        for edit in (lambda: bpy.ops.trapeze.activate_photo(photo_id="port", view=False),
                     lambda: bpy.ops.trapeze.restore_photo_camera(photo_id="port"),
                     lambda: bpy.ops.trapeze.add_camera(name="spare"),
                     lambda: bpy.ops.trapeze.add_shape(kind="POINT"),
                     lambda: bpy.ops.trapeze.clear_marks(name="window", photo_id="aniso"),
                     lambda: bpy.ops.trapeze.remove_shape(name="window"),
                     lambda: bpy.ops.trapeze.remove_photo(photo_id="land")):
            try:
                assert edit() == {"FINISHED"}
            except RuntimeError as err:
                assert "Traceback" not in str(err) and str(err).strip().count("\n") == 0, str(err)
            _draws(bpy.context.scene, extmod)


# ----------------------------------------------------------------------------- values that must round-trip


def test_priors_at_the_sidebar_s_limits_export_and_import_again(bscene, tmp_path):
    """179.999 and 0.001 degrees are the sidebar's own limits: what it lets a user type, export writes and import
    takes back (before, the float32 limit read as 179.99899 refused the file's 179.999)."""
    import bpy

    path, _, _ = scenes.write_project(str(tmp_path), images=True)
    scenes.import_project(path)
    tz = bscene.trapeze
    window, house = tz.shapes["window"], tz.shapes["house"]
    window.use_angle, window.angle_deg = True, 179.999
    house.angle_ab, house.use_angle_bc, house.use_angle_ca = 0.001, False, False
    out = str(tmp_path / "limits.json")
    assert bpy.ops.trapeze.export_project(filepath=out) == {"FINISHED"}
    doc = scenes.load_json(out)
    known = {s["id"]: s["known"] for s in doc["shapes"]}
    assert known["window"]["angle_deg"] == 179.999
    assert known["house"]["angles_deg"] == {"ab": 0.001}
    assert bpy.ops.trapeze.import_project(filepath=out) == {"FINISHED"}
    scenes.assert_exports_the_same(out, tmp_path)


def _png(path, size):
    from PIL import Image

    Image.new("RGB", size, (90, 100, 110)).save(path)
    return str(path)


def test_add_photo_and_add_camera_refuse_what_the_add_on_could_not_export(bscene, tmp_path):
    """A photo Blender cannot render at its size (1 x 1: clamped to 4 x 4), and ids starting with '@' (reserved:
    a photo's own camera body is "@photo:<id>"), are refused in one line, leaving no image behind."""
    import bpy

    path, _, _ = scenes.write_project(str(tmp_path), images=True)
    scenes.import_project(path)
    before = full_snapshot(bscene)
    cases = [
        (dict(filepath=_png(tmp_path / "dot.png", (1, 1))), ["dot.png", "1x1 is outside what Blender renders",
                                                              "4 to 65536"]),
        (dict(filepath=_png(tmp_path / "sliver.png", (3, 500))), ["3x500"]),
        (dict(filepath=_png(tmp_path / "ok.png", (64, 48)), photo_id="@photo:x"), ["'@photo:x'", "reserved"]),
        (dict(filepath=_png(tmp_path / "@cam.png", (64, 48))), ["'@cam'", "reserved", "another id"]),
    ]
    for kw, words in cases:
        msg = _refused(lambda: bpy.ops.trapeze.add_photo(**kw), words, kw)
        assert full_snapshot(bscene) == before, msg
    _refused(lambda: bpy.ops.trapeze.add_camera(name="@x"), ["'@x'", "reserved"], "add_camera")
    assert full_snapshot(bscene) == before
    # the same photo at a size Blender renders is added, and the scene still exports and imports
    assert bpy.ops.trapeze.add_photo(filepath=_png(tmp_path / "small.png", (4, 4))) == {"FINISHED"}
    out = str(tmp_path / "again.json")
    assert bpy.ops.trapeze.export_project(filepath=out) == {"FINISHED"}
    assert bpy.ops.trapeze.import_project(filepath=out) == {"FINISHED"}


# ----------------------------------------------------------------------------- shapes added and not yet marked


def test_new_points_and_faces_are_named_so_and_an_unmarked_face_changes_nothing(bscene, tmp_path, capfd):
    import bpy

    path, project, truth = scenes.write_project(str(tmp_path), images=True)
    tz = scenes.import_and_solve(bscene, path)
    rms = core.result_from_dict(json.loads(tz.result)).rms_px
    for kind, names in (("POINT", ["point", "point.2"]), ("FACE", ["face", "face.2"])):
        for name in names:
            assert bpy.ops.trapeze.add_shape(kind=kind) == {"FINISHED"}
            assert tz.shapes[tz.active_shape].name == name and tz.shapes[tz.active_shape].kind == kind
    # two faces without corners and two points without marks: Solve and Build as before
    assert bpy.ops.trapeze.solve() == {"FINISHED"}
    res = core.result_from_dict(json.loads(tz.result))
    assert set(res.shapes) == {"house", "window"} and res.rms_px == pytest.approx(rms, abs=1e-9)
    assert bpy.ops.trapeze.build_scene() == {"FINISHED"}
    # export leaves the faces out (a file's face has three corners or more), saying so; the points are written
    capfd.readouterr()
    out = str(tmp_path / "again.json")
    assert bpy.ops.trapeze.export_project(filepath=out) == {"FINISHED"}
    said = capfd.readouterr().out
    assert "face 'face' has no corners yet: not written" in said and "(and 1 more like it: 'face.2')" in said
    ids = [s["id"] for s in scenes.load_json(out)["shapes"]]
    assert ids == ["house", "window", "point", "point.2"]
    # a face with corners is written, named as its own (no 'trapezium.2' in the messages)
    tz.shapes["face"].face_points = '["house:000", "house:100", "house:110"]'
    assert bpy.ops.trapeze.export_project(filepath=out) == {"FINISHED"}
    assert [s["id"] for s in scenes.load_json(out)["shapes"]][-1] == "face"


def test_solve_says_when_it_made_a_deleted_photo_camera_again(bscene, tmp_path, capfd):
    import bpy

    path, _, _ = scenes.write_project(str(tmp_path), images=True)
    tz = scenes.import_and_solve(bscene, path)
    bpy.data.objects.remove(tz.photos["port"].object)
    capfd.readouterr()
    assert bpy.ops.trapeze.solve() == {"FINISHED"}
    assert "Warning: photo 'port': its camera object was missing and was made again" in capfd.readouterr().out
    assert tz.photos["port"].object is not None and tz.photos["port"].object.users_scene


# ----------------------------------------------------------------------------- paths, files and what is said of them


@pytest.mark.filterwarnings("ignore:.*does not support blend relative")  # Blender's own, as "//" is set
def test_paths_are_taken_as_the_user_means_them_and_failures_name_the_file_chosen(bscene, tmp_path, monkeypatch):
    """"//name" in an unsaved .blend (it would land in Blender's working folder), an empty path, an export
    whose write fails (named by the target, not by the hidden temporary file beside it)."""
    import os

    import bpy

    path, _, _ = scenes.write_project(str(tmp_path), images=True)
    scenes.import_project(path)
    before = full_snapshot(bscene)
    monkeypatch.chdir(tmp_path)
    assert not bpy.data.filepath
    for op in (bpy.ops.trapeze.export_project, bpy.ops.trapeze.import_project, bpy.ops.trapeze.load_result,
               bpy.ops.trapeze.import_fspy):
        _refused(lambda: op(filepath="//relative.json"),
                 ["//relative.json", "relative to the .blend file, which is not saved yet", "save the .blend first"], op)
    assert not os.path.exists(tmp_path / "relative.json")
    _refused(lambda: bpy.ops.trapeze.import_fspy(filepath=""), ["no file given: pick an fSpy project (.fspy)"], "fspy")
    _refused(lambda: bpy.ops.trapeze.export_project(filepath=""), ["no file given"], "export")

    def denied(src, dst):
        raise PermissionError(1, "Operation not permitted", src)

    monkeypatch.setattr(os, "replace", denied)
    target = str(tmp_path / "out" / "project.json")
    os.makedirs(os.path.dirname(target))
    msg = _refused(lambda: bpy.ops.trapeze.export_project(filepath=target),
                   [target + ": cannot be written (Operation not permitted)", "pick a folder you can write to"], "write")
    assert ".tmp" not in msg and os.listdir(os.path.dirname(target)) == []
    monkeypatch.undo()
    assert full_snapshot(bscene) == before


def test_an_fspy_photo_blender_cannot_show_is_named_so(bscene, tmp_path):
    """A 1 x 1 photo in an .fspy was blamed on "points 1.1 and 1.2", which the user never made; a photo whose
    header says 0 x 0 is a damaged file, not a missing solution."""
    import bpy

    from bench import fspy_files as ff
    from trapeze.core.io import fspy

    K, R, t = ff.camera(f=900.0, pp=(512.0, 384.0), size=(1024, 768))
    state = fspy.read_fspy(ff.fspy_file(ff.Scene(K, R, t, (1024, 768)))).state
    zero = ff.png_bytes(1, 1).replace(struct.pack(">II", 1, 1), struct.pack(">II", 0, 0), 1)
    before = full_snapshot(bscene)
    for name, image, words in (("dot", ff.png_bytes(1, 1), ["the embedded photo: 1x1 is outside what Blender renders"]),
                               ("damaged", zero, ["the embedded photo is damaged", "0x0", "in fSpy again"])):
        p = tmp_path / f"{name}.fspy"
        p.write_bytes(ff.pack(state, image))
        msg = _refused(lambda: bpy.ops.trapeze.import_fspy(filepath=str(p)), words, name)
        assert "1.1" not in msg and "stored fSpy solution" not in msg
    assert full_snapshot(bscene) == before


# ----------------------------------------------------------------------------- large projects and many warnings


def _big_project(tmp_path, photos=0, boxes=0, lines=0):
    path, _, _ = scenes.write_project(str(tmp_path), images=True)
    doc = scenes.load_json(path)
    doc["photos"] += [{"id": f"p{i}", "size": [640, 480]} for i in range(photos)]
    doc["shapes"] += [dict(doc["shapes"][0], id=f"b{i}") for i in range(boxes)]
    if lines:
        doc["shapes"].append({"id": "many", "kind": "lines", "direction": "x",
                              "marks": {"land": [[[10.0 + i % 900, 10.0], [10.0 + i % 900, 700.0]]
                                                 for i in range(lines)]}})
    out = tmp_path / "big.json"
    out.write_text(json.dumps(doc), encoding="utf-8")
    return str(out)


def test_a_project_beyond_the_add_on_s_limits_is_refused_before_it_is_read_further(bscene, tmp_path, extmod):
    import bpy

    scene_io = extmod("addon.scene_io")
    assert (scene_io.MAX_PHOTOS, scene_io.MAX_SHAPES, scene_io.MAX_MARKS) == (1000, 1000, 50_000)  # as documented
    before = full_snapshot(bscene)
    cases = [
        (dict(photos=998), ["1,001 photos, more than the 1,000 the Blender add-on holds", "`trapeze solve`"]),
        (dict(boxes=999), ["1,001 shapes, more than the 1,000"]),
        (dict(lines=24_990), ["50,0", "marked points, more than the 50,000"]),
    ]
    for kw, words in cases:
        _refused(lambda: bpy.ops.trapeze.import_project(filepath=_big_project(tmp_path, **kw)), words, kw)
        assert full_snapshot(bscene) == before
    # at the limit: taken
    assert bpy.ops.trapeze.import_project(filepath=_big_project(tmp_path, photos=997)) == {"FINISHED"}
    assert len(bscene.trapeze.photos) == 1000
    with pytest.raises(RuntimeError, match="1,001 photos"):
        bpy.ops.trapeze.add_photo(filepath=_png(tmp_path / "one.png", (64, 48)))


def test_repeated_warnings_are_said_once_with_a_count(bscene, tmp_path, capfd, extmod):
    """300 photos without marks: one line for them all, in the report and in the sidebar."""
    import bpy

    assert bpy.ops.trapeze.import_project(filepath=_big_project(tmp_path, photos=300)) == {"FINISHED"}
    capfd.readouterr()
    assert bpy.ops.trapeze.solve() == {"FINISHED"}
    said = [ln for ln in capfd.readouterr().out.splitlines() if "has no marks" in ln]
    assert said == ["Warning: photo 'p0' has no marks: it was not solved (and 299 more like it: 'p1', 'p2', 'p3', "
                    "'p4', 'p5' and 294 others)"]
    layout = PanelLayout()
    extmod("addon.panels").TRAPEZE_PT_solve.draw(SimpleNamespace(layout=layout), SimpleNamespace(scene=bscene))
    assert sum("has no marks" in t for t in layout.labels) == 1


@pytest.mark.nobpy
def test_collapse_repeats_keeps_one_of_each_kind_in_order():
    from trapeze.core.base.repeats import collapse_repeats

    msgs = ["photo 'a' has no marks", "shape 'x' is not marked", "photo 'b' has no marks", "photos[3].k: unknown",
            "photos[4].k: unknown", "same", "same", "photo 'c' has no marks"]
    assert collapse_repeats(msgs, names_shown=1) == [
        "photo 'a' has no marks (and 2 more like it: 'b' and 1 other)", "shape 'x' is not marked",
        "photos[3].k: unknown (and 1 more like it: [4])", "same (and 1 more like it)"]
    assert collapse_repeats([]) == [] and collapse_repeats(["one 'x'"]) == ["one 'x'"]


def test_a_bake_size_from_a_script_is_refused_not_clamped(solved, bscene):
    """bake_size = 10**9 from Python became 16384 (a 104 s bake) in silence."""
    import bpy

    before = full_snapshot(bscene)
    for size in (10**9, 8, 0, -5):
        _refused(lambda: bpy.ops.trapeze.build_scene(bake=True, bake_size=size),
                 [f"bake size {size}: use 16 to 16384 pixels"], size)
        assert full_snapshot(bscene) == before


@pytest.mark.nobpy
def test_an_impossible_focal_length_is_named_in_the_refusal():
    """"the best fit has 684.1 px (...), which no real camera has": the value is named (fu = ...)."""
    from trapeze.core.solving import checks

    body = core.CameraBody(id="cam", principal_point="center", aspect=1.0, skew=0.0)
    photo = SimpleNamespace(id="p", camera="cam", size=(1000, 800))
    problem = SimpleNamespace(photos=[photo], project=SimpleNamespace(camera=lambda _id: body))
    K = np.array([[10.0, 0.0, 500.0], [0.0, 10.0, 400.0], [0.0, 0.0, 1.0]])
    result = SimpleNamespace(photos={"p": SimpleNamespace(K=K, std={"fu": 0.1})})
    verdict = checks.camera_plausibility(result, problem, lambda b: repr(b.id))
    assert "the best fit has fu = 10 px (0.01 image sizes), which no real camera has" in verdict.refusal


def test_a_solution_beyond_blender_s_camera_names_no_prior_the_scene_lacks(solved, bscene, extmod, monkeypatch):
    """A focal length too short for a Blender camera (k1 = 1e9 got there) said "check the focal prior" of a
    body that has none: the message now names what to check without inventing a prior."""
    import bpy

    path = solved
    res = core.result_from_dict(scenes.load_json(path))
    res.photos["land"].K = np.diag([2.0, 2.0, 1.0]) @ np.eye(3) + np.array([[0, 0, 512.0], [0, 0, 384.0], [0, 0, 0]])
    monkeypatch.setattr(extmod("core"), "solve", lambda *a, **k: res)
    assert not bscene.trapeze.cameras["land-body"].focal_known
    msg = _refused(lambda: bpy.ops.trapeze.solve(), ["wider than a Blender camera shows",
                                                     "check the priors (focal, aspect, lens) and the marks"], "solve")
    assert "focal prior" not in msg


# ----------------------------------------------------------------------------- warnings said before a refusal


def test_a_refusal_is_preceded_by_the_warnings_gathered_before_it(bscene, tmp_path, capfd):
    """An unknown field is often the refusal's real cause: the add-on says it before the refusal, as the
    command line does (the reader carries it on the error)."""
    import bpy

    path, _, _ = scenes.write_project(str(tmp_path), images=True)
    doc = scenes.load_json(path)
    doc["cameras"][0]["x_tool_note"] = "kept"
    corner = next(iter(doc["shapes"][0]["marks"].values()))
    corner[next(iter(corner))] = [5000.0, 10.0]  # farther out than the photo is wide: refused
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc), encoding="utf-8")
    before = full_snapshot(bscene)
    capfd.readouterr()
    msg = _refused(lambda: bpy.ops.trapeze.import_project(filepath=str(bad)), ["5000"], "far mark")
    said = capfd.readouterr().out
    assert "x_tool_note: unknown field ignored" in said, said
    assert said.index("x_tool_note") < said.index(msg.splitlines()[0].split(": ", 1)[-1][:40])
    assert full_snapshot(bscene) == before


def test_an_fspy_import_says_what_it_had_to_assume(bscene, tmp_path, capfd):
    """A camera preset this Trapeze does not know: the custom sensor is used, and the import says so."""
    import bpy

    from bench import fspy_files as ff

    K, R, t = ff.camera(f=900.0, pp=(512.0, 384.0), size=(1024, 768))
    p = tmp_path / "preset.fspy"
    p.write_bytes(ff.fspy_file(ff.Scene(K, R, t, (1024, 768)), mode="1vp", sensor=(6.17, 4.55),
                               camera_data={"presetId": "phone_2031", "customSensorWidth": 6.17,
                                            "customSensorHeight": 4.55}))
    capfd.readouterr()
    assert bpy.ops.trapeze.import_fspy(filepath=str(p)) == {"FINISHED"}
    assert "Warning: fSpy camera preset 'phone_2031' is not one this Trapeze knows" in capfd.readouterr().out
