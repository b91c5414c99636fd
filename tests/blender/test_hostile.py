"""Hostile and malformed input to the add-on: one refusal line, and the scene exactly as it was.

Each bad file is imported (or loaded as a result) over a scene that already
holds a project with marks and a solve (the exact answer, loaded from a
file); the refusal must name the problem, and everything the add-on keeps
(photos, bodies, shapes, marks, the result, the camera objects and their
lens, shift and pose, the render settings) must be unchanged. Also: a
deleted photo camera restored from the scene's own data, every prior marking
the solve out of date, the name-clash warning saying what clashes.
"""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest

import scenes
from trapeze import core
from trapeze.core.camera import camera_conversion as cc
from scenes import full_snapshot

EXT = "bl_ext.user_default.trapeze"


def _mod(name):
    return sys.modules[f"{EXT}.{name}"]


@pytest.fixture
def solved(bscene, tmp_path):
    """A scene with the box project imported and its exact result loaded; returns (path, project, truth)."""
    import bpy

    path, project, truth = scenes.write_project(str(tmp_path), images=True)
    assert bpy.ops.trapeze.import_project(filepath=path) == {"FINISHED"}
    res = str(tmp_path / "truth.result.json")
    scenes.write_result(res, scenes.truth_result(project, truth))
    assert bpy.ops.trapeze.load_result(filepath=res) == {"FINISHED"}
    assert bscene.trapeze.result and not bscene.trapeze.result_stale
    return path, project, truth


def _write(tmp_path, name, doc=None, text=None):
    p = tmp_path / name
    p.write_text(json.dumps(doc) if text is None else text, encoding="utf-8")
    return str(p)


# ----------------------------------------------------------------------------- import


def _bad_projects(doc):
    """(name, document or raw text, words the refusal must contain) for hostile project files."""
    import copy

    out = []

    def variant(name, words, edit):
        d = copy.deepcopy(doc)
        edit(d)
        out.append((name, d, words))

    def rename_photo(d, new):
        old = d["photos"][0]["id"]
        d["photos"][0]["id"] = new
        for s in d["shapes"]:
            if old in s["marks"]:
                s["marks"][new] = s["marks"].pop(old)

    variant("lone-surrogate-photo-id", ["lone surrogate", "photos[0].id", "retype it"], lambda d: rename_photo(d, "la\ud800nd"))
    variant("nul-photo-id", ["NUL", "photos[0].id", "remove it"], lambda d: rename_photo(d, "la\x00nd"))
    variant("nul-shape-id", ["NUL", "shapes[0].id", "remove it"], lambda d: d["shapes"][0].update(id="ho\x00use"))
    variant("nul-body-id", ["NUL", "cameras[0].id", "remove it"],
            lambda d: (d["cameras"][0].update(id="b\x00"), d["photos"][0].update(camera="b\x00")))
    variant("surrogate-image", ["image", "lone surrogate"], lambda d: d["photos"][1].update(image="images/\udc80.png"))
    variant("huge-size", ["size", "pixels on a side"], lambda d: d["photos"][2].update(size=[2**31, 768]))
    variant("size-beyond-blender", ["size", "65536"], lambda d: d["photos"][2].update(size=[70000, 768]))
    variant("tiny-size", ["size", "4 to 65536"], lambda d: (d["photos"].append({"id": "dot", "size": [3, 3]})))
    variant("long-path", ["image", "1023"], lambda d: d["photos"][0].update(image="x" * 1100 + ".png"))
    variant("tiny-length", ["lengths.a", "units"],
            lambda d: d["shapes"][0]["known"]["lengths"].update(a=1e-12))
    variant("huge-focal", ["focal_px", "give a value between"], lambda d: d["cameras"][0].update(focal_px=1e39))
    variant("huge-principal-point", ["cameras['land-body'].principal_point", "check the value"],
            lambda d: d["cameras"][0].update(principal_point=[1e39, 384.0]))
    variant("kind-object", ["bad.json"], lambda d: d["shapes"][0].update(kind={}))
    # raw texts: what json.dumps cannot write (the refusal's wording is the core's; the file is named either way)
    nested = "[" * 1000 + "]" * 1000
    raw = json.dumps(doc).replace('"units": "m"', f'"units": "m", "deep": {nested}', 1)
    out.append(("deeply-nested-extra", raw, ["bad.json"]))
    first = doc["shapes"][0]["marks"]["land"]["000"]
    big = json.dumps(doc).replace(json.dumps(first), "[" + "9" * 400 + ", 10.0]", 1)
    assert big != json.dumps(doc)
    out.append(("400-digit-mark", big, ["bad.json"]))
    return out


def _cases():
    project, _ = scenes.box_scene().project(noise_px=0.0)
    for p in project.photos:  # as scenes.write_project names them
        p.image = f"images/{p.id}.png"
    return _bad_projects(json.loads(json.dumps(core.project_to_dict(project))))


@pytest.mark.parametrize("name, content, words", _cases(), ids=lambda x: x if isinstance(x, str) and len(x) < 40 else "")
def test_a_bad_project_is_refused_and_the_scene_is_unchanged(solved, bscene, tmp_path, name, content, words):
    import bpy

    before = full_snapshot(bscene)
    bad = _write(tmp_path, "bad.json", text=content if isinstance(content, str) else json.dumps(content))
    with pytest.raises(RuntimeError) as err:
        bpy.ops.trapeze.import_project(filepath=bad)
    msg = str(err.value)
    assert "Traceback" not in msg and msg.strip().count("\n") == 0, msg
    for w in words:
        assert w in msg, (w, msg)
    assert full_snapshot(bscene) == before


def test_any_failure_of_the_reader_is_one_refusal_not_a_traceback(solved, bscene, tmp_path, monkeypatch):
    """Whatever the core raises while reading a file (here a stand-in for a bug it has not met yet)."""
    import bpy

    ext_core = sys.modules[f"{EXT}.core"]

    def broken(doc, **kw):
        raise ZeroDivisionError("float division by zero")

    monkeypatch.setattr(ext_core, "parse_project", broken)
    before = full_snapshot(bscene)
    with pytest.raises(RuntimeError, match=r"could not read .*p\.json: ZeroDivisionError: float division by zero"):
        bpy.ops.trapeze.import_project(filepath=_write(tmp_path, "p.json", {"format": "trapeze.project"}))
    monkeypatch.setattr(ext_core, "parse_project", lambda doc, **kw: (_ for _ in ()).throw(RecursionError("deep")))
    with pytest.raises(RuntimeError, match="nested too deeply"):
        bpy.ops.trapeze.import_project(filepath=_write(tmp_path, "p.json", {"format": "trapeze.project"}))
    assert full_snapshot(bscene) == before


def test_files_that_are_not_regular_files_are_refused_unread(solved, bscene, tmp_path):
    import os

    import bpy

    before = full_snapshot(bscene)
    fifo = str(tmp_path / "pipe.json")
    os.mkfifo(fifo)  # opening it would block Blender forever
    for op in (bpy.ops.trapeze.import_project, bpy.ops.trapeze.load_result):
        with pytest.raises(RuntimeError, match="not a regular file"):
            op(filepath=fifo)
        with pytest.raises(RuntimeError, match="not a regular file"):
            op(filepath=str(tmp_path))
    assert full_snapshot(bscene) == before


def test_priors_within_range_are_imported_exactly(bscene, tmp_path):
    """The range checks refuse only what Blender would clamp: a known principal point and tiny skew pass."""
    import bpy

    path, _, _ = scenes.write_project(str(tmp_path), images=True)
    doc = scenes.load_json(path)
    doc["cameras"][0].update(principal_point=[512.125, 383.0625], skew=1e-14, focal_px=1e14)
    p2 = _write(tmp_path, "ok.json", doc)
    assert bpy.ops.trapeze.import_project(filepath=p2) == {"FINISHED"}
    out = str(tmp_path / "again.json")
    assert bpy.ops.trapeze.export_project(filepath=out) == {"FINISHED"}
    assert scenes.load_json(out)["cameras"][0]["principal_point"] == [512.125, 383.0625]
    assert core.project_to_dict(core.load_project(out)) == core.project_to_dict(core.load_project(p2))


def test_an_id_longer_than_a_blender_name_is_kept_whole(bscene, tmp_path):
    import bpy

    path, _, _ = scenes.write_project(str(tmp_path), images=True)
    doc = scenes.load_json(path)
    long_id = "façade-" + "n" * 300  # over 255 bytes: longer than any Blender's object names
    doc["photos"][0]["id"] = long_id
    for s in doc["shapes"]:
        s["marks"][long_id] = s["marks"].pop("land")
    p2 = _write(tmp_path, "long.json", doc)
    assert bpy.ops.trapeze.import_project(filepath=p2) == {"FINISHED"}
    tz = bscene.trapeze
    p = tz.photos[long_id]
    assert p.object is not None and p.object.trapeze.photo_id == long_id
    assert len(p.object.name.encode()) < len(long_id.encode())
    out = str(tmp_path / "again.json")
    assert bpy.ops.trapeze.export_project(filepath=out) == {"FINISHED"}
    assert core.project_to_dict(core.load_project(out)) == core.project_to_dict(core.load_project(p2))


# ----------------------------------------------------------------------------- load result


def _bad_results(good: dict):
    import copy

    out = []

    def variant(name, words, edit):
        d = copy.deepcopy(good)
        edit(d["photos"])
        out.append((name, d, words))

    # the LAST photo is the bad one: a half-applied result would already have moved the others
    variant("nan-translation", ["photos['aniso'].t", "finite"], lambda ph: ph["aniso"]["t"].__setitem__(1, float("nan")))
    variant("scaled-R", ["photos['aniso'].R", "not a rotation"],
            lambda ph: ph["aniso"].update(R=(2 * np.array(ph["aniso"]["R"])).tolist()))
    variant("reflection-R", ["photos['aniso'].R", "reflection"],
            lambda ph: ph["aniso"].update(R=(np.diag([1, 1, -1]) @ np.array(ph["aniso"]["R"])).tolist()))
    variant("K-2x2", ["photos['aniso'].K", "3 x 3"], lambda ph: ph["aniso"].update(K=[[1000, 0], [0, 1000]]))
    variant("K-lower", ["photos['aniso'].K", "[0, 0, 1]"], lambda ph: ph["aniso"]["K"][2].__setitem__(0, 0.5))
    variant("K-negative-focal", ["photos['aniso'].K", "positive"], lambda ph: ph["aniso"]["K"][1].__setitem__(1, -950.0))
    variant("K-infinite", ["photos['aniso'].K", "not a finite number"], lambda ph: ph["aniso"]["K"][0].__setitem__(2, float("inf")))
    variant("nan-std", ["photos['aniso'].std.fu", "NaN"], lambda ph: ph["aniso"]["std"].update(fu=float("nan")))
    variant("stranger", ["stranger", "does not have"], lambda ph: ph.update(stranger=ph["aniso"]))
    return out


def test_a_bad_result_moves_no_camera(solved, bscene, tmp_path):
    import bpy

    path, project, truth = solved
    good = core.result_to_dict(scenes.truth_result(project, truth))
    assert list(good["photos"])[-1] == "aniso"
    # move the scene off the loaded result so that a half-applied bad result would show
    for ob in (bscene.trapeze.photos[k].object for k in ("land", "port", "aniso")):
        ob.location.x += 0.25
    bpy.context.view_layer.update()  # matrix_world follows the location only after an update
    before = full_snapshot(bscene)
    huge = json.dumps(good).replace('"rms_px": 0.0', '"rms_px": 1' + "0" * 400, 1)  # float() overflows
    assert huge != json.dumps(good)
    for name, text, words in [(n, json.dumps(d), w) for n, d, w in _bad_results(good)] + [
            ("huge-number", huge, ["bad.result.json"])]:
        bad = _write(tmp_path, "bad.result.json", text=text)
        with pytest.raises(RuntimeError) as err:
            bpy.ops.trapeze.load_result(filepath=bad)
        msg = str(err.value)
        assert msg.strip().count("\n") == 0 and "Traceback" not in msg, (name, msg)
        for w in words:
            assert w in msg, (name, w, msg)
        assert full_snapshot(bscene) == before, name


def test_load_result_is_undone_in_one_step(solved, bscene, ui, tmp_path):
    import bpy

    path, project, truth = solved
    moved = scenes.truth_result(project, truth)
    moved.photos["land"].t = moved.photos["land"].t + np.array([0.0, 0.0, 0.5])
    res = str(tmp_path / "moved.json")
    scenes.write_result(res, moved)
    with bpy.context.temp_override(**ui):
        before = full_snapshot(bpy.context.scene)
        bpy.ops.ed.undo_push(message="before")
        assert bpy.ops.trapeze.load_result(filepath=res) == {"FINISHED"}
        bpy.ops.ed.undo_push(message="load result")
        assert full_snapshot(bpy.context.scene) != before
        bpy.ops.ed.undo()
        assert full_snapshot(bpy.context.scene) == before


# ----------------------------------------------------------------------------- restore a photo camera


def _camera_of(scene, p):
    """K, R, t of the photo's Blender camera (through Blender's own view-plane rules)."""
    ob = p.object
    c = ob.data
    K = cc.intrinsics_from_blender(cc.BlenderCamera(
        lens=c.lens, sensor_width=c.sensor_width, sensor_height=c.sensor_height, sensor_fit=c.sensor_fit,
        shift_x=c.shift_x, shift_y=c.shift_y, pixel_aspect_x=p.pixel_aspect[0], pixel_aspect_y=p.pixel_aspect[1],
        resolution_x=int(p.size[0]), resolution_y=int(p.size[1]),
    ))
    R, t = cc.pose_from_matrix_world(np.array(ob.matrix_world))
    return K, R, t


@pytest.mark.parametrize("how", ["data.objects.remove", "object.delete"])
def test_a_deleted_photo_camera_is_restored_with_its_solve(solved, bscene, ui, tmp_path, how):
    import bpy

    path, project, truth = solved
    tz = bscene.trapeze
    marks = scenes.marks_of(_mod("addon.scene_io").project_dict_from_scene(bscene))
    result = tz.result
    ob = tz.photos["port"].object
    with bpy.context.temp_override(**ui):
        if how == "data.objects.remove":
            bpy.data.objects.remove(ob)
        else:
            for o in bpy.context.view_layer.objects:
                o.select_set(o == ob)
            bpy.context.view_layer.objects.active = ob
            assert bpy.ops.object.delete() == {"FINISHED"}
        p = tz.photos["port"]
        assert p.object is None or not p.object.users_scene
        bpy.ops.ed.undo_push(message="deleted")
        assert bpy.ops.trapeze.restore_photo_camera(photo_id="port") == {"FINISHED"}
        bpy.ops.ed.undo_push(message="restored")
        p = bpy.context.scene.trapeze.photos["port"]
        ob = p.object
        assert ob is not None and ob.users_scene and ob.type == "CAMERA" and ob.trapeze.photo_id == "port"
        assert ob.data.background_images[0].image is not None
        assert ob.data.background_images[0].frame_method == "STRETCH"
        K, R, t = _camera_of(bpy.context.scene, p)
        # float32 camera settings: K to 1e-3 px, the pose to 1e-6
        assert np.allclose(K, truth.K["port"], atol=1e-3)
        assert np.allclose(R, truth.R["port"], atol=1e-6) and np.allclose(t, truth.t["port"], atol=1e-5)
        assert scenes.marks_of(_mod("addon.scene_io").project_dict_from_scene(bpy.context.scene)) == marks
        assert bpy.context.scene.trapeze.result == result and not bpy.context.scene.trapeze.result_stale
        # activating it gives the render settings of the photo
        assert bpy.ops.trapeze.activate_photo(photo_id="port", view=False) == {"FINISHED"}
        sc = bpy.context.scene
        assert sc.camera == ob and (sc.render.resolution_x, sc.render.resolution_y) == (768, 1024)
        with pytest.raises(RuntimeError, match="nothing to restore"):
            bpy.ops.trapeze.restore_photo_camera(photo_id="port")
        bpy.ops.ed.undo()
        p = bpy.context.scene.trapeze.photos["port"]
        assert p.object is None or not p.object.users_scene
        bpy.ops.ed.redo()
        assert bpy.context.scene.trapeze.photos["port"].object.users_scene


def test_solve_and_build_remake_a_deleted_camera(solved, bscene, extmod):
    import bpy

    path, project, truth = solved
    tz = bscene.trapeze
    bpy.data.objects.remove(tz.photos["land"].object)
    report, _ = extmod("operators.build").build_from_scene(bscene, solve=True)
    assert any("photo 'land': its camera object was missing and was made again" in w for w in report.warnings)
    p = tz.photos["land"]
    assert p.object is not None and p.object.name in bpy.data.collections["Trapeze"].objects
    K, R, t = _camera_of(bscene, p)
    assert np.allclose(K, truth.K["land"], atol=1e-2)  # solved again from exact marks
    assert np.allclose(R, truth.R["land"], atol=1e-5)


# ----------------------------------------------------------------------------- priors mark the solve stale


def _prior_edits():
    """(group, property, new value) for every prior the sidebar shows."""
    box = [("house", "use_" + n, True) for n in ("length_b", "length_c", "ratio_b_a", "ratio_c_a", "ratio_c_b")]
    box += [("house", n, 1.25) for n in ("length_a", "length_b", "length_c", "ratio_b_a", "ratio_c_a", "ratio_c_b")]
    box += [("house", "angle_" + n, 85.0) for n in ("ab", "bc", "ca")]
    box += [("house", "use_angle_" + n, False) for n in ("ab", "bc", "ca")]
    box += [("house", "use_length_a", False), ("house", "kind", "TRAPEZIUM")]
    # a lines set's direction (every shape has the properties; only a lines set shows them)
    box += [("house", "line_direction", "FREE"), ("house", "line_edge_shape", "window"), ("house", "line_edge", "c")]
    # a point's constraint and known position, a face's corners (as above: only a point or a face shows them)
    box += [("house", "point_on", "AXIS"), ("house", "point_on_shape", "window"), ("house", "point_on_face", "k1"),
            ("house", "point_on_point", "window"), ("house", "point_on_direction", "x"), ("house", "use_position", True),
            ("house", "position", (1.0, 2.0, 3.0)), ("house", "face_points", '["a", "b", "c"]'),
            ("house", "face_planar", True)]
    trap = [("window", "use_r", False), ("window", "r", 1.5), ("window", "use_angle", False), ("window", "angle_deg", 80.0),
            ("window", "use_t", True), ("window", "t", 0.5), ("window", "isosceles", True),
            ("window", "use_length", True), ("window", "length", 0.7), ("window", "preset", "SQUARE")]
    body = [("land-body", "skew_known", False), ("land-body", "skew", 1.0), ("land-body", "aspect_known", False),
            ("land-body", "aspect", 1.1), ("land-body", "principal_point", "FREE"),
            ("land-body", "principal_point_px", (500.0, 380.0)), ("land-body", "focal_known", True),
            ("land-body", "focal_px", 1000.0)]
    return [("shapes", *e) for e in box + trap] + [("cameras", *e) for e in body] + [("photos", "land", "camera", "port-body")]


def test_every_prior_edit_marks_the_solve_stale(solved, bscene):
    tz = bscene.trapeze
    edits = _prior_edits()
    for coll, item, prop, value in edits:
        pg = getattr(tz, coll)[item]
        tz.result_stale = False
        setattr(pg, prop, value)
        assert tz.result_stale, (coll, item, prop)
    # every prior property of the groups is covered
    shape_props = {p for c, _i, p, _v in edits if c == "shapes"}
    body_props = {p for c, _i, p, _v in edits if c == "cameras"}
    ext_props = _mod("addon.properties")
    for cls, covered in ((ext_props.TRAPEZE_PG_shape, shape_props), (ext_props.TRAPEZE_PG_camera, body_props)):
        props = {p.identifier for p in cls.bl_rna.properties if not p.is_hidden and p.identifier not in
                 ("rna_type", "name", "marks", "implicit")}
        assert props <= covered, props - covered


def test_build_solves_again_after_a_prior_edit(solved, bscene, extmod):
    path, project, truth = solved
    tz = bscene.trapeze
    tz.shapes["house"].length_a = 3.0  # was 2: the whole scene scales by 1.5
    assert tz.result_stale
    report, solved_again = extmod("operators.build").build_from_scene(bscene)
    assert solved_again
    res = core.result_from_dict(json.loads(tz.result))
    assert res.shapes["house"].lengths["a"] == pytest.approx(3.0, rel=1e-6)
    C = -truth.R["land"].T @ truth.t["land"]
    assert np.allclose(res.photos["land"].position, 1.5 * C, atol=1e-4)


# ----------------------------------------------------------------------------- name clashes


def test_a_shape_named_like_a_photo_says_what_clashes(bscene, tmp_path, extmod):
    import bpy

    path, _, _ = scenes.write_project(str(tmp_path), images=True)
    doc = scenes.load_json(path)
    doc["shapes"][1]["id"] = "port"  # the window, named like the portrait photo
    assert bpy.ops.trapeze.import_project(filepath=_write(tmp_path, "clash.json", doc)) == {"FINISHED"}
    bpy.data.objects.new("house", None)  # and an object of the user's named like the box
    report, _ = extmod("operators.build").build_from_scene(bscene)
    clash = [w for w in report.warnings if w.startswith("shape 'port'")]
    assert clash == ["shape 'port': the camera of photo 'port', in the Trapeze collection, is already called 'port'; "
                     "the shape's mesh is called 'port.001'"]
    user = [w for w in report.warnings if w.startswith("shape 'house'")]
    assert user == ["shape 'house': an object of yours (empty), outside the Trapeze collection, is already called "
                    "'house'; the shape's mesh is called 'house.001'"]


def test_an_implausible_solution_moves_no_camera(solved, bscene, monkeypatch):
    """Solve and Build apply the solver's answer through the same checks as Load Result."""
    import bpy

    path, project, truth = solved
    bad = scenes.truth_result(project, truth)
    bad.photos["aniso"].K = bad.photos["aniso"].K @ np.diag([-1.0, 1.0, 1.0])  # f = -950: a solve gone wrong
    monkeypatch.setattr(sys.modules[f"{EXT}.core"], "solve", lambda *a, **k: bad)
    before = full_snapshot(bscene)
    for op in (bpy.ops.trapeze.solve, lambda: bpy.ops.trapeze.build_scene(solve=True)):
        with pytest.raises(RuntimeError, match=r"the solution: photos\['aniso'\]\.K: focal lengths .* must be "
                                               r"positive: check the priors \(focal, aspect, lens\) and the marks, "
                                               r"and solve again"):
            op()
        assert full_snapshot(bscene) == before
