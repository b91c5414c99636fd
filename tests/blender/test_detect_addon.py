"""Detect Lines and Clear Detected in Blender (operators/detect.py, addon/detection.py).

The detector is stood in for by one that returns the lines sets of a synthetic camera (devkit.synthetic, no
noise), so that what the add-on makes of them is checked against the truth: the sets in the scene, the live
solve's camera, the modal run, Esc, undo, Clear Detected, and the refusals. One test runs the real
``core.detect_lines`` on a Cycles render of the repository (examples/synthetic), skipped while the core has
no detector.
"""

from __future__ import annotations

import dataclasses
import json
import os
import threading
import time
from types import SimpleNamespace

import numpy as np
import pytest

import scenes
from test_operators import snapshot
from trapeze import core
from devkit import synthetic as syn

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def lines_project(tmp_path, n_photos=1, seed=5):
    """A synthetic project of x, y, z lines in `n_photos` photos (images: plain PNGs), written without its lines:
    returns (path, the lines sets each photo's detector finds {photo: [set dict]}, truth)."""
    sc = syn.lines_scene(seed, {"x": 4, "y": 4, "z": 4}, n_photos=n_photos, priors={"principal_point": "center"})
    project, truth = sc.project(noise_px=0.0)
    doc = core.project_to_dict(project)
    found = {p.id: [] for p in project.photos}
    for s in doc["shapes"]:
        for pid, lines in s["marks"].items():
            found[pid].append({"id": f"detected_{pid}_{s['direction']}", "kind": "lines", "direction": s["direction"],
                               "source": "detected", "marks": {pid: lines}})
    project.shapes = []
    path, _, _ = scenes.write_project(str(tmp_path), scenes.AsScene(project), images=True)
    return path, found, truth


class StandIn:
    """core.detect_lines as the contract says, answering from `found`; records its calls. `block`: the call
    reports progress until told to stop (a large photo being searched)."""

    def __init__(self, ext_core, found, block=False, no_structure=()):
        self.core, self.found, self.block, self.no_structure = ext_core, found, block, set(no_structure)
        self.calls, self.lenses = [], []
        self.started = threading.Event()

    def error(self, name):
        return getattr(self.core, name, None) or type(name, (self.core.TrapezeError,), {})

    def __call__(self, image, photo_id, *, principal_point=None, focal_px=None, lens=None, progress=None):
        self.calls.append((photo_id, image.shape, image.dtype, principal_point, focal_px))
        self.lenses.append(lens)
        self.started.set()
        while self.block:
            if progress is not None and progress(0.5) is False:
                raise self.error("DetectionCancelled")("line detection cancelled")
            time.sleep(0.005)
        if progress is not None:
            progress(1.0)
        if photo_id in self.no_structure:
            raise self.error("NoStructure")(f"found no two vanishing directions in photo {photo_id!r}: mark lines by hand")
        sets = self.found[photo_id]
        n = sum(len(s["marks"][photo_id]) for s in sets)
        return SimpleNamespace(photo_id=photo_id, sets=json.loads(json.dumps(sets)), segments_found=n, inliers=n,
                               focal_px=1000.0, summary=lambda: f"photo {photo_id!r}: {n} segments")


@pytest.fixture
def stand_in(extmod, monkeypatch):
    def install(found, **kw):
        ext_core = extmod("core")
        fake = StandIn(ext_core, found, **kw)
        monkeypatch.setattr(ext_core, "detect_lines", fake, raising=False)
        return fake

    return install


def detected(scene):
    return {s.name: s for s in scene.trapeze.shapes if s.kind == "LINES" and s.line_source == "detected"}


def lines_of(s, pid):
    labels = {m.label: tuple(m.co) for m in s.marks if m.photo == pid}
    out = {}
    for lab, uv in labels.items():
        i, j = map(int, lab.split("."))
        out.setdefault(i, {})[j] = uv
    return [np.array([pts[j] for j in sorted(pts)]) for _i, pts in sorted(out.items())]


def assert_sets_are(scene, found):
    """The scene's detected sets are the detector's: names, directions, points (float32 storage)."""
    got = detected(scene)
    want = {st["id"]: st for sets in found.values() for st in sets}
    assert set(got) == set(want)
    for sid, st in want.items():
        s = got[sid]
        assert s.line_direction == st["direction"].upper()
        (pid, lines), = st["marks"].items()
        assert s.photos_marked() == [pid]
        for a, b in zip(lines_of(s, pid), lines, strict=True):
            assert np.allclose(a, b, atol=1e-3)


class WM:
    def __init__(self):
        self.handlers, self.timers, self.progress = [], [], []

    def modal_handler_add(self, op):
        self.handlers.append(op)
        return True

    def event_timer_add(self, step, window=None):
        self.timers.append(step)
        return step

    def event_timer_remove(self, timer):
        self.timers.remove(timer)

    def progress_begin(self, lo, hi):
        self.progress.append(("begin", lo, hi))

    def progress_update(self, value):
        self.progress.append(("update", value))

    def progress_end(self):
        self.progress.append(("end",))


class Modal:
    """TRAPEZE_OT_detect_lines' invoke/modal on a stand-in operator and window (background mode has no events)."""

    def __init__(self, extmod, scene, scope="ACTIVE"):
        from test_mark_tool import Area

        self.mod = extmod("operators.detect")
        self.reports = []
        self.op = SimpleNamespace(scope=scope, report=lambda kinds, msg: self.reports.append((kinds, msg)))
        self.ctx = SimpleNamespace(scene=scene, window_manager=WM(), window=None, area=Area())
        self.last = self.mod.TRAPEZE_OT_detect_lines.invoke(self.op, self.ctx, SimpleNamespace(type="NONE"))

    def send(self, kind):
        self.last = self.mod.TRAPEZE_OT_detect_lines.modal(self.op, self.ctx, SimpleNamespace(type=kind, value="PRESS"))
        return self.last

    def run_to_end(self, timeout=30.0):
        t0 = time.monotonic()
        while self.send("TIMER") == {"RUNNING_MODAL"}:
            assert time.monotonic() - t0 < timeout
            time.sleep(0.01)
        return self.last


# ----------------------------------------------------------------------------- detect adds sets


def test_detect_adds_the_sets_and_the_live_solve_finds_the_camera(bscene, extmod, stand_in, tmp_path):
    """The detector's sets become the scene's lines sets (detected, in the axis of their direction), with the
    photo's pixels and its body's priors passed; the live solve then gives the true camera."""
    import bpy

    path, found, truth = lines_project(tmp_path)
    scenes.import_project(path)
    tz = bscene.trapeze
    tz.live_solve = True
    fake = stand_in(found)
    assert bpy.ops.trapeze.detect_lines(scope="ACTIVE") == {"FINISHED"}
    (pid, shape, dtype, pp, f), = fake.calls
    w, h = tz.photos["p0"].size
    assert (pid, shape, dtype, pp, f) == ("p0", (h, w, 3), np.float32, None, None)  # principal point: the centre
    assert_sets_are(bscene, found)
    res = extmod("addon.result_io").stored_result(bscene)
    assert not tz.result_stale
    assert np.allclose(res.photos["p0"].K, truth.K["p0"], rtol=1e-6, atol=1e-4)


def test_detect_again_replaces_the_photos_detected_lines(bscene, extmod, stand_in, tmp_path):
    import bpy

    path, found, _ = lines_project(tmp_path)
    scenes.import_project(path)
    stand_in(found)
    assert bpy.ops.trapeze.detect_lines(scope="ACTIVE") == {"FINISHED"}
    assert bpy.ops.trapeze.detect_lines(scope="ACTIVE") == {"FINISHED"}
    assert_sets_are(bscene, found)  # the same names, no ".2" copies
    assert len(bscene.trapeze.shapes) == len(found["p0"])


def test_all_photos_skips_those_with_hand_lines_and_passes_known_priors(bscene, extmod, stand_in, tmp_path):
    import bpy

    path, found, _ = lines_project(tmp_path, n_photos=3)
    scenes.import_project(path)
    tz = bscene.trapeze
    body = tz.cameras[0]
    body.principal_point, body.principal_point_px = "KNOWN", (500.0, 380.0)
    body.focal_known, body.focal_px = True, 990.0
    hand = extmod("addon.scene_io").add_shape(tz, "LINES", "hand", direction="Y")
    extmod("addon.scene_io").add_line(hand, "p1", [(100.0, 100.0), (200.0, 150.0)])
    fake = stand_in(found)
    assert bpy.ops.trapeze.detect_lines(scope="ALL") == {"FINISHED"}
    assert [c[0] for c in fake.calls] == ["p0", "p2"]
    assert all(c[3] == (500.0, 380.0) and c[4] == 990.0 for c in fake.calls)
    assert_sets_are(bscene, {p: found[p] for p in ("p0", "p2")})
    assert tz.shapes["hand"].line_source == "" and len(tz.shapes["hand"].marks) == 2


@pytest.mark.parametrize("distortion, lens", [({"model": "radial", "k1": -0.21, "k2": 0.03}, {"k1": -0.21, "k2": 0.03}),
                                               ({"k1": -0.1}, {"k1": -0.1, "k2": 0.0}), (None, None)])
def test_a_bodys_known_lens_is_passed_to_the_detector(bscene, extmod, stand_in, tmp_path, distortion, lens):
    """A body whose distortion the file gives (the scene keeps it in the body's extra fields) is detected through
    it; an unknown (null) one is not (its photos' segments grouped as they are)."""
    import bpy

    path, found, _ = lines_project(tmp_path)
    doc = json.load(open(path))
    doc["cameras"][0]["distortion"] = distortion
    json.dump(doc, open(path, "w"))
    scenes.import_project(path)
    fake = stand_in(found)
    assert bpy.ops.trapeze.detect_lines(scope="ACTIVE") == {"FINISHED"}
    assert fake.lenses == [lens]


# ----------------------------------------------------------------------------- modal run, Esc, undo


def test_modal_run_shows_progress_and_adds_the_sets(bscene, extmod, stand_in, tmp_path):
    path, found, _ = lines_project(tmp_path, n_photos=2)
    scenes.import_project(path)
    stand_in(found)
    run = Modal(extmod, bscene, scope="ALL")
    assert run.last == {"RUNNING_MODAL"} and run.ctx.window_manager.handlers == [run.op]
    assert run.run_to_end() == {"FINISHED"}
    assert_sets_are(bscene, found)
    wm = run.ctx.window_manager
    assert wm.timers == [] and wm.progress[0] == ("begin", 0, 100) and wm.progress[-1] == ("end",)
    assert any("Detecting lines: photo" in (h or "") and "Esc cancels" in h for h in run.ctx.area.headers)
    assert run.ctx.area.headers[-1] is None
    assert ("INFO",) in {tuple(k) for k, _m in run.reports}


def test_esc_cancels_and_leaves_the_scene_as_it_was(bscene, extmod, stand_in, tmp_path):
    path, found, _ = lines_project(tmp_path)
    scenes.import_project(path)
    before = snapshot(bscene)
    fake = stand_in(found, block=True)
    run = Modal(extmod, bscene)
    run.send("TIMER")  # the worker starts on the first photo and keeps searching
    assert fake.started.wait(10)
    assert run.send("ESC") == {"CANCELLED"}
    assert snapshot(bscene) == before and detected(bscene) == {}
    assert run.ctx.window_manager.timers == [] and run.ctx.window_manager.progress[-1] == ("end",)
    assert not any(k == {"ERROR"} for k, _m in run.reports)


def test_detect_is_one_undo_step(bscene, extmod, stand_in, tmp_path, ui):
    import bpy

    path, found, _ = lines_project(tmp_path)
    scenes.import_project(path)
    stand_in(found)
    with bpy.context.temp_override(**ui):
        bpy.ops.ed.undo_push(message="before detect")
        before = snapshot(bpy.context.scene)
        assert bpy.ops.trapeze.detect_lines(scope="ACTIVE") == {"FINISHED"}
        bpy.ops.ed.undo_push(message="detect")  # what Blender pushes for the operator when a user runs it
        bpy.ops.ed.undo()
        assert snapshot(bpy.context.scene) == before and detected(bpy.context.scene) == {}
        bpy.ops.ed.redo()
        assert_sets_are(bpy.context.scene, found)


# ----------------------------------------------------------------------------- Clear Detected


def test_clear_detected_keeps_hand_lines_and_is_undone(bscene, extmod, stand_in, tmp_path, ui):
    import bpy

    path, found, _ = lines_project(tmp_path)
    scenes.import_project(path)
    tz = bscene.trapeze
    scene_io = extmod("addon.scene_io")
    hand = scene_io.add_shape(tz, "LINES", "hand", direction="X")
    scene_io.add_line(hand, "p0", [(100.0, 100.0), (300.0, 120.0)])
    stand_in(found)
    assert bpy.ops.trapeze.detect_lines(scope="ACTIVE") == {"FINISHED"}
    with bpy.context.temp_override(**ui):
        bpy.ops.ed.undo_push(message="detected")
        assert bpy.ops.trapeze.clear_detected() == {"FINISHED"}
        sc = bpy.context.scene
        assert detected(sc) == {} and [s.name for s in sc.trapeze.shapes] == ["hand"]
        assert {m.label: tuple(m.co) for m in sc.trapeze.shapes["hand"].marks} == {"1.1": (100.0, 100.0),
                                                                                  "1.2": (300.0, 120.0)}
        bpy.ops.ed.undo_push(message="cleared")
        bpy.ops.ed.undo()
        assert_sets_are(bpy.context.scene, found)
    assert bpy.ops.trapeze.clear_detected() == {"FINISHED"}
    assert not bpy.ops.trapeze.clear_detected.poll()  # nothing left to clear


# ----------------------------------------------------------------------------- refusals


def _refused(op_result, reports_text, words):
    assert op_result == {"CANCELLED"}
    assert any(w in reports_text for w in words), reports_text


def test_no_structure_is_one_line_and_changes_nothing(bscene, extmod, stand_in, tmp_path, capsys):
    path, found, _ = lines_project(tmp_path, n_photos=2)
    scenes.import_project(path)
    before = snapshot(bscene)
    stand_in(found, no_structure={"p0"})
    run = Modal(extmod, bscene, scope="ACTIVE")
    assert run.run_to_end() == {"CANCELLED"}
    assert run.reports == [({"ERROR"}, "found no two vanishing directions in photo 'p0': mark lines by hand")]
    assert snapshot(bscene) == before
    # all photos: the other photo's sets are added, the one without structure is a warning
    run = Modal(extmod, bscene, scope="ALL")
    assert run.run_to_end() == {"FINISHED"}
    assert ({"WARNING"}, "found no two vanishing directions in photo 'p0': mark lines by hand") in run.reports
    assert_sets_are(bscene, {"p1": found["p1"]})
    assert "Traceback" not in capsys.readouterr().err


def test_bad_images_are_refused_with_nothing_changed(bscene, extmod, stand_in, tmp_path):
    """A photo whose image file is gone, or whose image is not the photo's size: one ERROR line naming the photo
    and the fix, the detector never called, the scene as it was."""
    path, found, _ = lines_project(tmp_path, n_photos=2)
    scenes.import_project(path)
    tz = bscene.trapeze
    fake = stand_in(found)
    # p0: the image is gone (its camera shows none)
    tz.photos["p0"].object.data.background_images.clear()
    # p1: an image of another size
    from PIL import Image

    other = os.path.join(str(tmp_path), "other.png")
    Image.new("RGB", (64, 48), (10, 20, 30)).save(other)
    import bpy

    tz.photos["p1"].object.data.background_images[0].image = bpy.data.images.load(other)
    before = snapshot(bscene)
    for pid, words in (("p0", "has no image in its camera's background"), ("p1", "its image is 64 x 48 px")):
        tz.active_photo = list(tz.photos).index(tz.photos[pid])
        before = snapshot(bscene)
        run = Modal(extmod, bscene)
        assert run.run_to_end() == {"CANCELLED"}
        (kind, msg), = run.reports
        assert kind == {"ERROR"} and f"photo {pid!r}" in msg and words in msg and "\n" not in msg
        assert snapshot(bscene) == before
    assert fake.calls == []


def test_a_photo_too_small_for_the_real_detector_is_refused(bscene, extmod, tmp_path):
    """The real detector's own refusal (an image under 16 px a side) reaches the user as one line."""
    import bpy

    if not hasattr(extmod("core"), "detect_lines"):
        pytest.skip("core.detect_lines is not in this core yet (issue 24's D-core part)")
    path, _found, _ = lines_project(tmp_path)
    doc = json.load(open(path))
    doc["photos"][0]["size"] = [12, 9]
    json.dump(doc, open(path, "w"))
    from PIL import Image

    Image.new("RGB", (12, 9), (120, 130, 140)).save(os.path.join(str(tmp_path), "images", "p0.png"))
    scenes.import_project(path)
    before = snapshot(bscene)
    with pytest.raises(RuntimeError, match=r"^Error: photo 'p0': .*16 px[^\n]*$"):  # bpy.ops raises an ERROR report
        bpy.ops.trapeze.detect_lines(scope="ACTIVE")
    assert snapshot(bscene) == before


# ----------------------------------------------------------------------------- the file's `source`


def test_source_round_trips_through_the_scene(bscene, extmod, tmp_path):
    """A project file's detected set is a detected set in the scene, and is written back as such; a set without
    the field stays without it."""
    if "source" not in {f.name for f in dataclasses.fields(extmod("core.model.project_model").Lines)}:
        pytest.skip("core.Lines has no `source` yet (issue 24's D-core part)")
    path, found, _ = lines_project(tmp_path)
    doc = json.load(open(path))
    doc["shapes"] = [dict(found["p0"][0])] + [{k: v for k, v in st.items() if k != "source"} for st in found["p0"][1:]]
    json.dump(doc, open(path, "w"))
    scenes.import_project(path)
    tz = bscene.trapeze
    assert [s.line_source for s in tz.shapes] == ["detected", "", ""]
    scenes.assert_exports_the_same(path, tmp_path)


# ----------------------------------------------------------------------------- the real detector


def test_real_detector_on_a_render_gives_the_true_focal_length(bscene, extmod, tmp_path):
    """examples/synthetic's Cycles render 'front' (f 672 px, principal point known): Detect Lines on it alone,
    then Solve, gives the focal length within 0.5 % (issue 24: from detection alone on renders)."""
    import bpy

    if not hasattr(extmod("core"), "detect_lines"):
        pytest.skip("core.detect_lines is not in this core yet (issue 24's D-core part)")
    src = os.path.join(REPO, "examples", "synthetic")
    truth = json.load(open(os.path.join(src, "truth.json")))
    doc = json.load(open(os.path.join(src, "project.json")))
    doc["photos"] = [dict(p, image=os.path.join(src, p["image"])) for p in doc["photos"] if p["id"] == "front"]
    K = np.array(truth["photos"]["front"]["K"])
    doc["cameras"] = [dict(doc["cameras"][0], principal_point=[K[0, 2], K[1, 2]])]
    doc["shapes"] = []
    path = os.path.join(str(tmp_path), "front.json")
    json.dump(doc, open(path, "w"))
    scenes.import_project(path)
    assert bpy.ops.trapeze.detect_lines(scope="ACTIVE") == {"FINISHED"}
    assert len(detected(bscene)) >= 2
    assert bpy.ops.trapeze.solve() == {"FINISHED"}
    res = extmod("addon.result_io").stored_result(bscene)
    assert res.photos["front"].K[0, 0] == pytest.approx(K[0, 0], rel=0.005)
