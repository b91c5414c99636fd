"""Which result answers the scene (issue 22): Load Result of another project, and a result gone stale.

Load Result must take only a solve of the scene's own project: a result of
another project that shares a photo id, one whose shapes are marked
otherwise, one that places no photo, or one whose numbers Blender's single
precision cannot hold, is refused in one line naming what differs, and no
camera moves. And the stored result must be taken for stale, so that Build
solves again, after every change that makes it answer another project,
however it was made: a photo resized, a shape renamed, marks moved, added or
removed from a script (none of which but the first calls back).
"""

from __future__ import annotations

import copy
import json

import pytest

import scenes
from scenes import full_snapshot
from trapeze import core
from devkit import synthetic as syn


@pytest.fixture
def solved(bscene, tmp_path):
    """The box project imported and solved; returns (path, project, truth)."""
    path, project, truth = scenes.write_project(str(tmp_path), images=True)
    scenes.import_and_solve(bscene, path)
    return path, project, truth


def _write(tmp_path, name, doc):
    p = tmp_path / name
    p.write_text(json.dumps(doc), encoding="utf-8")
    return str(p)


def _other_project_result():
    """A solve of another project that shares the photo id 'land': a shed, seen from elsewhere."""
    sc = syn.Scene()
    K, size, priors, _ = scenes.PHOTOS["land"]
    sc.add_body("land-body", K, size, **priors)
    sc.add_photo("land", "land-body", *syn.look_at((3.0, -4.0, 2.0), (0.5, 0.5, 0.5)))
    sc.add_box("shed", (1.0, 1.0, 1.0), known={"angles_deg": {"ab": 90, "bc": 90, "ca": 90}, "lengths": {"a": 1.0}})
    project, _ = sc.project(noise_px=0.0)
    return core.result_to_dict(core.solve(project))


def _window_marked_in_land_only(project):
    """The scene's project solved with the window marked in 'land' only: its result measured other marks."""
    p = copy.deepcopy(project)
    window = p.shape("window")
    window.marks = {"land": window.marks["land"]}
    return core.result_to_dict(core.solve(p))


def test_load_result_refuses_a_result_of_another_project(solved, bscene, tmp_path):
    import bpy

    path, project, truth = solved
    own = core.result_to_dict(core.solve(project))
    no_photos = dict(copy.deepcopy(own), photos={})
    far = copy.deepcopy(own)
    far["photos"]["aniso"]["t"] = [1e300] * 3  # a double, but infinite in Blender's single precision
    far_corner = copy.deepcopy(own)
    far_corner["shapes"]["house"]["corners"]["111"] = [1e300, 0.0, 0.0]
    cases = {
        "another project": (_other_project_result(),
                            ["the result solved shape 'shed', which this scene does not have",
                             "import the project it was solved from"]),
        "other marks": (_window_marked_in_land_only(project),
                        ["shape 'window' in photo 'aniso': the result measured no marks, this scene marks X1 X2 X3 X4"]),
        "no photos": (no_photos, ["the result places no photo", "solve the project again"]),
        "t = 1e300": (far, ["photos['aniso'].t", "beyond Blender's single precision"]),
        "a corner at 1e300": (far_corner, ["shapes['house'].corners", "finite in Blender's single precision"]),
    }
    # move the cameras off the solve, so that a result applied even in part would show
    for ob in (p.object for p in bscene.trapeze.photos):
        ob.location.x += 0.25
    bpy.context.view_layer.update()
    before = full_snapshot(bscene)
    for name, (doc, words) in cases.items():
        with pytest.raises(RuntimeError) as err:
            bpy.ops.trapeze.load_result(filepath=_write(tmp_path, "other.result.json", doc))
        msg = str(err.value)
        assert msg.strip().count("\n") == 0 and "Traceback" not in msg, (name, msg)
        for w in words:
            assert w in msg, (name, w, msg)
        assert full_snapshot(bscene) == before, name
    # the scene's own result is taken, and is the scene's current one
    assert bpy.ops.trapeze.load_result(filepath=_write(tmp_path, "own.result.json", own)) == {"FINISHED"}
    report, solved_again = _build(bscene)
    assert not solved_again


def _build(scene):
    import sys

    return sys.modules["bl_ext.user_default.trapeze.operators.build"].build_from_scene(scene)


def _solved_marks(scene) -> dict:
    """{(shape, photo): labels} the stored result measured."""
    res = core.result_from_dict(json.loads(scene.trapeze.result))
    return {(sid, pid): sorted(r) for sid, s in res.shapes.items() for pid, r in s.residuals_px.items()}


def test_build_solves_again_after_any_change_a_script_makes(solved, bscene):
    """Each change, made from Python, makes Build solve again, and its result answers the changed scene."""
    import bpy

    tz = bscene.trapeze
    _build(bscene)
    assert _build(bscene)[1] is False  # nothing changed: the stored result is used

    def resize():
        tz.photos["port"].size = (768, 1025)

    def rename():
        tz.shapes["window"].name = "pane"

    def move():
        tz.shapes["house"].marks[0].co = (tz.shapes["house"].marks[0].co[0] + 0.5, tz.shapes["house"].marks[0].co[1])

    def remove():
        tz.shapes["house"].marks.remove(len(tz.shapes["house"].marks) - 1)

    def add():
        window = tz.shapes["pane"]
        for m in [m for m in window.marks if m.photo == "land"]:
            new = window.marks.add()
            new.photo, new.label, new.co = "port", m.label, (m.co[0] * 0.75, m.co[1] * 1.3)

    removed = tz.shapes["house"].marks[len(tz.shapes["house"].marks) - 1]
    removed = (removed.photo, removed.label)
    for change in (resize, rename, move, remove, add):
        if change is rename:  # the window is marked in every photo: mark it in 'port' anew after the rename
            for i in reversed([i for i, m in enumerate(tz.shapes["window"].marks) if m.photo == "port"]):
                tz.shapes["window"].marks.remove(i)
            _build(bscene)
        change()
        report, solved_again = _build(bscene)
        assert solved_again, change.__name__
        assert _build(bscene)[1] is False, change.__name__  # and then it is current again
        marks = _solved_marks(bscene)
        if change is rename:
            assert ("pane", "land") in marks and not any(sid == "window" for sid, _ in marks)
            assert "pane" in bpy.data.objects and "window" not in bpy.data.objects
        if change is remove:
            assert removed[1] not in marks[("house", removed[0])]
        if change is add:
            assert marks[("pane", "port")] == ["X1", "X2", "X3", "X4"]
    res = core.result_from_dict(json.loads(tz.result))
    assert res.photos["port"].K[1, 2] == pytest.approx(1025 / 2)  # the centred principal point of the new size


def test_sidebar_edits_and_script_edits_of_marks_and_sizes_mark_the_result_stale(solved, bscene):
    """The properties' callbacks show the sidebar's "changed since this solve" at once for what they can see
    (a photo's size, a mark's position, label or photo); a moved image is no change to the solve."""
    tz = bscene.trapeze
    mk = tz.shapes["house"].marks[0]
    scenes.assert_each_change_invalidates(tz, [
        (tz.photos["land"], "size", (1024, 770)),
        (mk, "co", (mk.co[0] + 1.0, mk.co[1])),
        (mk, "label", "111"),
        (mk, "photo", "port"),
    ])
    import bpy

    bpy.ops.wm.read_homefile(use_empty=True)
    scenes.import_and_solve(bpy.context.scene, solved[0])
    tz = bpy.context.scene.trapeze
    tz.photos["land"].image = "elsewhere/land.png"
    assert not tz.result_stale and _build(bpy.context.scene)[1] is False
