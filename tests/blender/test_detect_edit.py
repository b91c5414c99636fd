"""Editing detected lines with the Lines tool (stand-in events, as test_mark_tool.py drives it): a click drops a
detected segment, Shift+click moves it round the directions, a hand segment drawn on one keeps it (drawn with
another axis's Lines tool: moves it to that axis; Alt: the hand segment replaces it), a detected point drags;
undo puts each back.

The detected sets are known ones (a synthetic camera's x, y, z lines, no noise, with covariances), put in the
scene by ``addon.detection.add_detected`` as Detect Lines puts the detector's: so every answer is checked
against the truth, and the solve of exact lines gives the true camera. Their photo is a plain image (no edge
for the image snap to find).
"""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest

import scenes
from test_detect_addon import lines_project
from test_lines_addon import draw_segment, line_marks
from test_mark_tool import Tool, make_context, undo_log  # noqa: F401  (the fixture records the tool's undo steps)

SETS = ("detected_p0_x", "detected_p0_y", "detected_p0_z")


def _with_covariances(found):
    """The detector's sets, each line three points (its ends and its middle, on it: the image of a straight line
    is straight), given a distinct covariance for every point (as the detector writes them). Three points a line
    whatever the synthetic scene drew, so that where the tests press is never a point's grab radius."""
    k = 0
    for sets in found.values():
        for st in sets:
            (pid, lines), = st["marks"].items()
            lines[:] = [[line[0], list((np.add(line[0], line[-1]) / 2)), line[-1]] for line in lines]
            lines[1] = lines[1][::-1]  # a detector's lines run either way: the second against the first
            covs = {}
            for i, line in enumerate(lines, start=1):
                for j in range(1, len(line) + 1):
                    k += 1
                    covs[f"{i}.{j}"] = [1.0, 0.001 * k, 0.02 + 0.001 * k]
            st["mark_cov_px2"] = {pid: covs}
    return found


@pytest.fixture
def detected_scene(bscene, extmod, tmp_path):
    """Photo p0 (1024 x 768, principal point at the centre) with detected sets x, y, z of 4 lines each: returns
    (the sets as detected {name: set dict}, truth)."""
    path, found, truth = lines_project(tmp_path)
    scenes.import_project(path)
    found = _with_covariances(found)
    names = extmod("addon.detection").add_detected(bscene, {pid: SimpleNamespace(sets=sets) for pid, sets in found.items()})
    assert sorted(names) == list(SETS)
    tz = bscene.trapeze
    tz.live_solve = True
    tz.snap_marks = True
    return {st["id"]: st for st in found["p0"]}, truth


def _doc(scene, extmod):
    return json.dumps(extmod("addon.scene_io").project_dict_from_scene(scene)["shapes"], sort_keys=True)


def _covs(scene, name):
    raw = scene.trapeze.shapes[name].extra
    return json.loads(raw)["mark_cov_px2"]["p0"] if raw else {}


def _lines(scene, name):
    """{line number: n x 2 points} of a set in p0, the exact doubles (as the file has them)."""
    import sys

    scene_io = next(m for k, m in sys.modules.items() if k.endswith("trapeze.addon.scene_io"))
    doc = scene_io.project_dict_from_scene(scene)
    lines = next(s for s in doc["shapes"] if s["id"] == name)["marks"].get("p0", [])
    return {i: np.array(p) for i, p in enumerate(lines, start=1)}


def _on_line_clear(tool, points):
    """Region point on a line (points in image pixels, in order) as far as can be from every mark of the photo
    (out of their grab radius: a press there is on the line, not on a point)."""
    m = tool.map()
    marks = m.image_to_region([tuple(mk.co) for s in tool.ctx.scene.trapeze.shapes for mk in s.marks])
    a, b = np.asarray(points[0], float), np.asarray(points[-1], float)
    spots = m.image_to_region([a + t * (b - a) for t in np.linspace(0.05, 0.95, 91)])
    clear = [np.hypot(*(marks - xy).T).min() for xy in spots]
    assert max(clear) > 14.0  # the grab radius is 12 px
    return tuple(spots[int(np.argmax(clear))])


def _click(tool, xy, shift=False):
    tool.send("MOUSEMOVE", "NOTHING", xy, shift=shift)
    tool.send("LEFTMOUSE", "PRESS", xy, shift=shift)
    return tool.send("LEFTMOUSE", "RELEASE", (xy[0] + 1.5, xy[1] + 1.5), shift=shift)  # a hand's click: 2 px


def _solved(scene, extmod):
    return extmod("addon.result_io").stored_result(scene).photos["p0"]


def test_a_click_drops_that_detected_segment_the_solve_still_finds_the_camera_and_undo_restores_it(
        bscene, extmod, detected_scene, ui):
    """Dropping line 1 of the y set (the one that gives the set its sign): the later lines number down with
    their covariances, the next line runs the way the first did, and the live solve gives the true camera
    (rotation too: the set's sign flipped would turn it); Ctrl+Z gives back the marks and covariances exactly."""
    import bpy

    sets, truth = detected_scene
    want = sets["detected_p0_y"]["marks"]["p0"]
    covs0 = _covs(bscene, "detected_p0_y")
    with bpy.context.temp_override(**ui):
        bpy.ops.ed.undo_push(message="before the tool")
        before = _doc(bscene, extmod)
        tool = Tool(extmod, make_context(bscene), "LINES", line_direction="X")
        assert "click a detected segment to drop it" in tool.ctx.area.headers[-1]
        xy = _on_line_clear(tool, want[0])
        tool.send("MOUSEMOVE", "NOTHING", xy)
        assert tool.session.hover_segment == ("detected_p0_y", 1)  # the overlay shows what a click drops
        items = extmod("addon.overlay").overlay_items(bscene, tool.session.region, tool.ctx.space_data.region_3d,
                                                      tool.session)
        hover = extmod("addon.overlay").COL_HOVER
        assert sum(col == hover for _p, _q, col, _w in items["lines"]) == len(want[0]) - 1  # its pieces
        # a detected line's two ends drawn (small: a photo has hundreds), not the samples between, no label
        n_lines = sum(len(sets[n]["marks"]["p0"]) for n in sets if n.startswith("detected_p0"))
        small = extmod("addon.overlay").DETECTED_END_PX
        assert sum(size == small for _p, _c, size in items["points"]) == 2 * n_lines
        assert not items["labels"]
        _click(tool, xy)
        assert tool.undo_steps == ["Drop detected segment"]
        assert "dropped segment 1 of 'detected_p0_y'" in tool.ctx.area.headers[-1]
        got = _lines(bscene, "detected_p0_y")
        assert sorted(got) == [1, 2, 3]
        assert np.array_equal(got[1], np.array(want[1])[::-1])  # turned to run as the dropped first line did
        for i, line in enumerate(want[2:], start=2):
            assert np.array_equal(got[i], line)
        # the covariances went with their points (line 2 is line 1 now, line 3 line 2...)
        covs = _covs(bscene, "detected_p0_y")
        assert [covs[f"1.{j}"] for j in (1, 2, 3)] == [covs0[f"2.{j}"] for j in (3, 2, 1)]
        assert covs["2.1"] == covs0["3.1"] and not any(lab.startswith("4.") for lab in covs)
        # the live solve: the true camera from the lines left
        tz = bscene.trapeze
        assert tool.session.live_error == "" and not tz.result_stale
        ph = _solved(bscene, extmod)
        assert ph.K[0, 0] == pytest.approx(truth.K["p0"][0, 0], rel=1e-6)
        assert np.allclose(ph.R, truth.R["p0"], atol=1e-6)
        assert tool.send("RET") == {"FINISHED"}
        bpy.ops.ed.undo()
        assert _doc(bpy.context.scene, extmod) == before


def test_a_click_on_a_hand_segment_changes_nothing_and_a_drag_over_a_detected_one_draws(
        bscene, extmod, detected_scene):
    sets, _ = detected_scene
    tool = Tool(extmod, make_context(bscene), "LINES", line_direction="Y")
    z = sets["detected_p0_z"]["marks"]["p0"][3]  # a near-vertical line
    start = np.array(_on_line_clear(tool, z))
    # press on the detected segment, drag 80 px away from it: a hand segment, the detected one stays
    tool.send("MOUSEMOVE", "NOTHING", tuple(start))
    tool.send("LEFTMOUSE", "PRESS", tuple(start))
    assert tool.session.state == "SEGMENT"
    end = tuple(start + (80.0, 0.0))
    tool.send("MOUSEMOVE", "NOTHING", end)
    tool.send("LEFTMOUSE", "RELEASE", end)
    hand = tool.session.lines_set
    s = bscene.trapeze.shapes[hand]
    assert s.line_source != "detected" and s.line_direction == "Y"
    assert sorted(line_marks(bscene, hand)) == ["1.1", "1.2"]
    assert len(_lines(bscene, "detected_p0_z")) == 4
    # a click on that hand segment: nothing changes, the header says how to edit it
    doc = _doc(bscene, extmod)
    n = len(tool.undo_steps)
    _click(tool, tuple(start + (40.0, 0.0)))
    assert _doc(bscene, extmod) == doc and len(tool.undo_steps) == n
    assert "Ctrl+click adds a point; drag a point to move it" in tool.ctx.area.headers[-1]
    # a click on nothing: nothing either
    _click(tool, (5.0, 5.0))
    assert _doc(bscene, extmod) == doc


def test_shift_click_cycles_a_detected_segment_x_y_z_free_x_and_undo_restores(bscene, extmod, detected_scene, ui):
    """Line 2 of the y set, Shift+clicked four times: to z (the z set's line 5), to free (a new detected set of its
    own), to x (line 5), to y (line 4: the last), its points and covariances with it each time."""
    import bpy

    sets, truth = detected_scene
    line = np.array(sets["detected_p0_y"]["marks"]["p0"][1])
    cov = [_covs(bscene, "detected_p0_y")[f"2.{j}"] for j in range(1, len(line) + 1)]
    with bpy.context.temp_override(**ui):
        bpy.ops.ed.undo_push(message="before the tool")
        before = _doc(bscene, extmod)
        tool = Tool(extmod, make_context(bscene), "LINES", line_direction="X")
        xy = _on_line_clear(tool, line)
        steps = [("detected_p0_z", "z", 5), ("detected_p0_free", "free", 1), ("detected_p0_x", "x", 5),
                 ("detected_p0_y", "y", 4)]
        for k, (to, d, number) in enumerate(steps, start=1):
            _click(tool, xy, shift=True)
            assert tool.undo_steps[-1] == f"Move detected segment to {d}" and len(tool.undo_steps) == k
            assert f"to {d}: line {number} of '{to}'" in tool.ctx.area.headers[-1]
            s = bpy.context.scene.trapeze.shapes[to]
            assert s.line_source == "detected" and s.line_direction == d.upper()
            got = _lines(bscene, to)
            assert sorted(got) == list(range(1, number + 1))  # dense numbering
            assert np.array_equal(got[number], line)
            assert [_covs(bscene, to)[f"{number}.{j}"] for j in range(1, len(line) + 1)] == cov
        # the free set went when its only line left; the y set has its four lines (the moved one last)
        names = {s.name for s in bscene.trapeze.shapes}
        assert "detected_p0_free" not in names and len(_lines(bscene, "detected_p0_y")) == 4
        assert len(_lines(bscene, "detected_p0_x")) == 4 and len(_lines(bscene, "detected_p0_z")) == 4
        # the same lines in each direction as detected: the true camera
        assert _solved(bscene, extmod).K[0, 0] == pytest.approx(truth.K["p0"][0, 0], rel=1e-6)
        assert tool.send("RET") == {"FINISHED"}
        for _ in steps:
            bpy.ops.ed.undo()
        assert _doc(bpy.context.scene, extmod) == before


def _off_line(points, offsets, frac=(0.15, 0.85), turn_deg=0.0):
    """Two points at fractions along a detected line, moved across it by `offsets` px (then turned by
    `turn_deg` about their middle); and the line's fit (centre, direction, normal)."""
    pts = np.asarray(points, float)
    c = pts.mean(axis=0)
    d = np.linalg.svd(pts - c)[2][0]
    n = np.array([-d[1], d[0]])
    a, b = pts[0], pts[-1]
    ends = [a + f * (b - a) + o * n for f, o in zip(frac, offsets)]
    if turn_deg:
        mid = (ends[0] + ends[1]) / 2
        r = np.radians(turn_deg)
        rot = np.array([[np.cos(r), -np.sin(r)], [np.sin(r), np.cos(r)]])
        ends = [mid + rot @ (e - mid) for e in ends]
    return ends, (c, d, n)


@pytest.mark.parametrize("direction", ["Z", "FREE"])
def test_a_hand_segment_drawn_over_a_detected_one_in_its_direction_keeps_it_and_changes_nothing(
        bscene, extmod, detected_scene, direction):
    """Lines z (the detected set's direction) or Lines free over a detected z line: the edge is already measured,
    nothing is made (no hand set, no line, no undo step), the document exactly as it was."""
    sets, _ = detected_scene
    z = sets["detected_p0_z"]["marks"]["p0"][3]
    (p, q), _ = _off_line(z, (1.0, 1.0))
    before = _doc(bscene, extmod)
    tool = Tool(extmod, make_context(bscene), "LINES", line_direction=direction)
    draw_segment(tool, p, q)
    assert "matches detected segment 4 of 'detected_p0_z': kept (the edge is already measured)" in \
        tool.ctx.area.headers[-1]
    assert tool.undo_steps == [] and tool.session.edits == 0
    assert _doc(bscene, extmod) == before


def test_a_hand_segment_drawn_over_a_detected_one_with_another_axis_moves_it_there_and_undo_puts_it_back(
        bscene, extmod, detected_scene, ui):
    """Lines y over detected z line 4: that line, its exact points and covariances, becomes the y set's line 5 (one
    undo step); no hand segment is made; Ctrl+Z gives back the document exactly."""
    import bpy

    sets, _ = detected_scene
    z = np.asarray(sets["detected_p0_z"]["marks"]["p0"][3], float)
    cov = [_covs(bscene, "detected_p0_z")[f"4.{j}"] for j in range(1, len(z) + 1)]
    (p, q), _ = _off_line(z, (1.0, 1.0))
    with bpy.context.temp_override(**ui):
        bpy.ops.ed.undo_push(message="before the tool")
        before = _doc(bscene, extmod)
        tool = Tool(extmod, make_context(bscene), "LINES", line_direction="Y")
        draw_segment(tool, p, q)
        assert tool.undo_steps == ["Move detected segment to y"]
        assert "moved detected segment 4 of 'detected_p0_z' to y (drawn over it with Lines y)" in \
            tool.ctx.area.headers[-1]
        assert tool.session.lines_set == "" and all(s.line_source == "detected" for s in bscene.trapeze.shapes)
        got = _lines(bscene, "detected_p0_y")
        assert sorted(got) == [1, 2, 3, 4, 5] and np.array_equal(got[5], z)
        assert [_covs(bscene, "detected_p0_y")[f"5.{j}"] for j in range(1, len(z) + 1)] == cov
        assert len(_lines(bscene, "detected_p0_z")) == 3
        assert tool.send("RET") == {"FINISHED"}
        bpy.ops.ed.undo()
        assert _doc(bpy.context.scene, extmod) == before


def test_with_alt_a_hand_segment_on_a_detected_one_stays_as_drawn_and_still_replaces_it(
        bscene, extmod, detected_scene):
    """Alt: no snap of any kind, the segment where the mouse drew it; the detected line goes all the same (the user
    redrew that edge: it is counted once, as the hand line)."""
    sets, _ = detected_scene
    z = sets["detected_p0_z"]["marks"]["p0"][3]
    (p, q), _ = _off_line(z, (1.0, -1.0))
    tool = Tool(extmod, make_context(bscene), "LINES", line_direction="Z")
    m = tool.map()
    xa, xb = tuple(m.image_to_region(p)), tuple(m.image_to_region(q))
    tool.send("MOUSEMOVE", "NOTHING", xa)
    tool.send("LEFTMOUSE", "PRESS", xa, alt=True)
    tool.send("MOUSEMOVE", "NOTHING", xb, alt=True)
    tool.send("LEFTMOUSE", "RELEASE", xb, alt=True)
    hand = tool.session.lines_set
    assert tool.undo_steps[-1] == f"Trapeze: line 1 of {hand} replaces detected segment"
    got = line_marks(bscene, hand)
    assert np.allclose(got["1.1"], p, atol=1e-3) and np.allclose(got["1.2"], q, atol=1e-3)
    assert _covs(bscene, hand) == {}  # placed by hand: no snap's covariance
    assert len(_lines(bscene, "detected_p0_z")) == 3


@pytest.mark.parametrize("offsets, turn", [((5.0, 5.0), 0.0), ((0.0, 0.0), 5.0)])
def test_a_hand_segment_five_pixels_or_five_degrees_off_does_not_snap(bscene, extmod, detected_scene, offsets, turn):
    """5 px off; or turned 5 degrees about the line with both ends still within 2 px of it (a 40 px segment)."""
    sets, _ = detected_scene
    z = sets["detected_p0_z"]["marks"]["p0"][3]
    frac = (0.15, 0.85) if not turn else (0.3, 0.5)
    (p, q), (c, d, n) = _off_line(z, offsets, frac, turn)
    if turn:
        assert max(abs((p - c) @ n), abs((q - c) @ n)) < 2.0 and np.hypot(*(q - p)) > 20.0
    tool = Tool(extmod, make_context(bscene), "LINES", line_direction="Z")
    draw_segment(tool, p, q)
    hand = tool.session.lines_set
    assert len(tool.undo_steps) == 1 and "replaces" not in tool.ctx.area.headers[-1]
    got = line_marks(bscene, hand)
    assert np.allclose(got["1.1"], p, atol=1e-3) and np.allclose(got["1.2"], q, atol=1e-3)
    assert len(_lines(bscene, "detected_p0_z")) == 4


def test_a_detected_point_drags_as_a_hand_one_in_one_undo_step(bscene, extmod, detected_scene):
    """A detected line's ends drag; its points between them (the detector's, every few pixels along long edges)
    are not grabbed: a click on one is a click on the segment."""
    sets, _ = detected_scene
    x = sets["detected_p0_x"]["marks"]["p0"][1]
    tool = Tool(extmod, make_context(bscene), "LINES", line_direction="X")
    xy = tool.map().image_to_region(x[0])
    tool.send("MOUSEMOVE", "NOTHING", tuple(xy))
    tool.send("LEFTMOUSE", "PRESS", tuple(xy))
    assert tool.session.state == "DRAG" and tool.session.drag["shape"] == "detected_p0_x"
    tool.send("MOUSEMOVE", "NOTHING", tuple(xy + (10.0, 0.0)))
    tool.send("LEFTMOUSE", "RELEASE", tuple(xy + (10.0, 0.0)))
    moved = line_marks(bscene, "detected_p0_x")["2.1"]
    assert np.allclose(moved, np.add(x[0], (10.0 / tool.map().scale[0], 0.0)), atol=1e-3)
    assert tool.undo_steps == ["Trapeze: move 2.1 of detected_p0_x"]
    assert "2.1" not in _covs(bscene, "detected_p0_x")  # placed by hand now: its detected covariance goes
    assert len(_lines(bscene, "detected_p0_x")) == 4  # nothing dropped
    # a press on line 3's middle point: not a drag; a click there drops the line
    mid = tool.map().image_to_region(_lines(bscene, "detected_p0_x")[3][1])
    assert extmod("addon.mark_edits").hit(tool.ctx, tool.session, tuple(mid)) is None
    _click(tool, tuple(mid))
    assert tool.undo_steps[-1] == "Drop detected segment" and len(_lines(bscene, "detected_p0_x")) == 3


# ----------------------------------------------------------------------------- the real detector


def test_on_the_real_detectors_lines_a_hand_segment_over_one_keeps_it_and_a_click_drops(bscene, extmod, tmp_path):
    """examples/synthetic's Cycles render 'front' (f 672 px, principal point known), detected for real: a Lines x
    segment drawn 1 px off the longest detected x line keeps that line (nothing made, the focal length exactly as
    before: the edge counted once, as detected); a click mid-line then drops the next longest."""
    import bpy

    from test_detect_addon import REPO

    ext_core = extmod("core")
    if not hasattr(ext_core, "detect_lines"):
        pytest.skip("core.detect_lines is not in this core")
    src = f"{REPO}/examples/synthetic"
    truth = json.load(open(f"{src}/truth.json"))
    doc = json.load(open(f"{src}/project.json"))
    doc["photos"] = [dict(p, image=f"{src}/{p['image']}") for p in doc["photos"] if p["id"] == "front"]
    K = np.array(truth["photos"]["front"]["K"])
    doc["cameras"] = [dict(doc["cameras"][0], principal_point=[K[0, 2], K[1, 2]])]
    doc["shapes"] = []
    path = tmp_path / "front.json"
    path.write_text(json.dumps(doc))
    scenes.import_project(str(path))
    assert bpy.ops.trapeze.detect_lines(scope="ACTIVE") == {"FINISHED"}
    ds = extmod("addon.detected_sets")
    tz = bscene.trapeze
    n_lines = len(ds.detected_lines(tz, "front"))
    lines = sorted((t for t in ds.detected_lines(tz, "front") if tz.shapes[t[0]].line_direction == "X"),
                   key=lambda t: -np.hypot(*(t[2][-1] - t[2][0])))
    name, number, pts = lines[0]
    result, _ = extmod("addon.result_io").solve_scene(bscene)
    f0 = result.photos["front"].K[0, 0]
    assert f0 == pytest.approx(K[0, 0], rel=0.005)
    before = _doc(bscene, extmod)
    tool = Tool(extmod, make_context(bscene, zoom=20.0), "LINES", line_direction="X")
    (p, q), _ = _off_line(pts, (1.0, 1.0), frac=(0.2, 0.8))
    draw_segment(tool, p, q)
    assert f"matches detected segment {number} of '{name}': kept" in tool.ctx.area.headers[-1]
    assert tool.undo_steps == [] and _doc(bscene, extmod) == before
    result, _ = extmod("addon.result_io").solve_scene(bscene)
    assert result.photos["front"].K[0, 0] == f0
    # a click in the middle of the next longest line (points all along it): that line is dropped
    name2, number2, pts2 = lines[1]
    xy = _on_line_clear_of_ends(tool, pts2)
    tool.send("MOUSEMOVE", "NOTHING", xy)
    assert tool.session.hover is None and tool.session.hover_segment == (name2, number2)
    _click(tool, xy)
    assert tool.undo_steps[-1] == "Drop detected segment"
    assert len(ds.detected_lines(tz, "front")) == n_lines - 1
    assert tool.session.live_error == ""


def _on_line_clear_of_ends(tool, points):
    """The region point in the middle of a line (its points are not grabbed there, only its ends are)."""
    m = tool.map()
    xy = m.image_to_region((np.asarray(points[0]) + np.asarray(points[-1])) / 2)
    assert min(np.hypot(*(m.image_to_region(points[k]) - xy)) for k in (0, -1)) > 14.0
    return tuple(xy)


def test_a_hand_segment_from_the_border_over_a_detected_line_keeps_it(bscene, extmod, detected_scene):
    """The user draws a whole edge up to the photo's top border over a detected z line that stops short of it: the
    hand segment lies on the detected line (1 px off, its direction), so the edge is kept once. (Its ends moved onto
    the line fall a fraction of a pixel above the photo: that used to refuse the match, and the hand line was added
    beside the detected one, the edge counted twice.)"""
    sets, _ = detected_scene
    line = np.asarray(sets["detected_p0_z"]["marks"]["p0"][0], float)
    a, b = (line[0], line[-1]) if line[0][1] < line[-1][1] else (line[-1], line[0])  # a: the upper end
    d = (b - a) / np.hypot(*(b - a))
    top = a - (a[1] / d[1]) * d  # where the line, carried on, meets v = 0
    assert 0 < top[0] < 1024 and abs(d[0]) > 0.01 and a[1] > 50  # inside the photo's width, slanted, short of it
    n = np.array([-d[1], d[0]]) * np.sign(d[0])  # the normal with n[1] > 0
    p = top - 0.5 * n[1] / d[1] * d + n  # 1 px across the line, inside the photo; moved onto it, above v = 0
    q = a + 0.85 * (b - a) + n
    assert p[1] > 0 and (p - ((p - top) @ n) * n)[1] < 0
    before = _doc(bscene, extmod)
    tool = Tool(extmod, make_context(bscene), "LINES", line_direction="Z")
    draw_segment(tool, p, q)
    assert "matches detected segment 1 of 'detected_p0_z': kept" in tool.ctx.area.headers[-1]
    assert tool.undo_steps == [] and _doc(bscene, extmod) == before
