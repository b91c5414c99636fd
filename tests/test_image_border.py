"""The border rule for marks (core.io.image_border): one rule for every kind of mark, and York Urban's labelled
segments, whose ends lie on the border and a fraction of a pixel past it, solved as they are.

The rule: within 1 px outside the image, used silently; further out, used with a warning naming the mark;
farther out than the image is wide or high, refused (no photo of that size holds it), naming the mark.
"""

from __future__ import annotations

import copy
import json
import os

import numpy as np
import pytest

from bench import datasets as ds
from test_real_data import _need
from trapeze import core
from devkit import synthetic as syn
from trapeze.core.io.image_border import SILENT_PX, border_verdict

W, H = 640, 480


@pytest.mark.parametrize("uv, verdict", [
    ((0.0, 0.0), None), ((640.0, 480.0), None), ((320.0, 240.0), None),
    ((-SILENT_PX, 240.0), None), ((640.999, 10.0), None), ((-0.7, -0.7), None),  # 0.99 px from the corner
    ((-0.8, -0.8), "warning"),  # 1.13 px from the corner: the distance to the image, not per axis
    ((-1.01, 240.0), "warning"), ((-640.0, 240.0), "warning"), ((1280.0, 479.0), "warning"),
    ((320.0, -480.0), "warning"), ((320.0, 960.0), "warning"),
    ((-640.01, 240.0), "refusal"), ((1280.01, 10.0), "refusal"), ((320.0, -480.01), "refusal"), ((10.0, 960.5), "refusal"),
])
def test_the_rule_silent_within_a_pixel_warned_beyond_refused_past_the_images_own_size(uv, verdict):
    got = border_verdict(uv, (W, H))
    assert (got.warning is not None, got.refusal is not None) == (verdict == "warning", verdict == "refusal")
    if verdict == "refusal":
        assert "farther out than it is" in got.refusal and "640x480 image" in got.refusal


# --------------------------------------------------------------------------- every kind of mark


def _pairs(node):
    """Every [u, v] list in a tree of marks (a box's dict, a trapezium's list, lines' nested lists, a frame)."""
    if isinstance(node, list) and len(node) == 2 and all(isinstance(x, float) for x in node):
        yield node
    elif isinstance(node, (list, dict)):
        for child in (node.values() if isinstance(node, dict) else node):
            yield from _pairs(child)


def _photo_points(doc, pid):
    shapes = [s["marks"][pid] for s in doc["shapes"] if pid in s.get("marks", {})]
    frame = next(p for p in doc["photos"] if p["id"] == pid).get("frame")
    return list(_pairs(shapes + ([frame] if frame else [])))


def _put_outside(doc, pid, mark, by):
    """Move every mark of photo `pid` together (no shape changes) so that `mark` lies `by` px outside the image,
    past the border on the side where it is the outermost mark."""
    w, h = next(p for p in doc["photos"] if p["id"] == pid)["size"]
    points = _photo_points(doc, pid)
    others = np.array([p for p in points if p is not mark], float)
    u, v = mark
    sides = {(0, -1): u - others[:, 0].min(), (0, 1): others[:, 0].max() - u,
             (1, -1): v - others[:, 1].min(), (1, 1): others[:, 1].max() - v}
    axis, sign = min(sides, key=sides.get)  # the side where the mark leads the others by most
    target = -by if sign < 0 else (w, h)[axis] + by
    shift = target - mark[axis]
    for p in points:
        p[axis] += shift


def _box_doc():
    """A box and a trapezium in one photo, and a co-hemline on the box's two faces (X1..X6 = 000 100 010 110 001 101)."""
    box = {"000": [412.3, 530.1], "100": [702.8, 545.0], "010": [301.2, 498.7], "001": [410.9, 210.4],
           "101": [705.1, 230.2], "011": [298.8, 188.0], "110": [590.0, 515.2]}
    return {
        "format": "trapeze.project", "version": 1,
        "photos": [{"id": "front", "size": [1024, 768]}],
        "shapes": [
            {"id": "house", "kind": "parallelepiped", "known": {"angles_deg": {"ab": 90, "bc": 90, "ca": 90}},
             "marks": {"front": box}},
            {"id": "window", "kind": "trapezium", "known": {"r": 1.0},
             "marks": {"front": [[450.0, 300.0], [520.0, 302.0], [451.0, 380.0], [519.0, 381.0]]}},
            {"id": "corner", "kind": "cohemline", "known": {"r1": 1.0, "r2": 1.0},
             "marks": {"front": [list(box[k]) for k in ("000", "100", "010", "110", "001", "101")]}},
        ],
    }


def _lines_doc():
    """A lines-only photo with a frame (origin, anchor and handles)."""
    sc = syn.lines_scene(3, counts={"x": 3, "y": 2, "z": 2}, priors={"principal_point": "center"})
    doc = json.loads(json.dumps(core.project_to_dict(sc.project()[0])))
    doc["photos"][0]["frame"] = {"origin": [500.5, 400.5], "reference": {
        "axis": "z", "anchor": [520.5, 450.5], "handles": [[520.5, 430.5], [521.5, 300.5]], "distance": 2.0}}
    return doc


def _points_doc():
    return json.loads(json.dumps(core.project_to_dict(syn.house_scene(0).project()[0])))


def _shape(doc, sid):
    return next(s for s in doc["shapes"] if s["id"] == sid)


KINDS = {  # doc, photo, the mark, the name every message gives it
    "box corner": (_box_doc, "front", lambda d: _shape(d, "house")["marks"]["front"]["011"],
                   "shapes['house'].marks['front'] corner 011"),
    "trapezium corner": (_box_doc, "front", lambda d: _shape(d, "window")["marks"]["front"][3],
                         "shapes['window'].marks['front'] corner X4"),
    "co-hemline corner": (_box_doc, "front", lambda d: _shape(d, "corner")["marks"]["front"][1],
                          "shapes['corner'].marks['front'] corner X2"),
    "line point": (_lines_doc, "p0", lambda d: _shape(d, "lines_y")["marks"]["p0"][1][0],
                   "shapes['lines_y'].marks['p0'] point 2.1"),
    "frame origin": (_lines_doc, "p0", lambda d: d["photos"][0]["frame"]["origin"], "photos['p0'].frame.origin"),
    "frame anchor": (_lines_doc, "p0", lambda d: d["photos"][0]["frame"]["reference"]["anchor"],
                     "photos['p0'].frame.reference.anchor"),
}


def _point_kind(doc_of=_points_doc):
    doc = doc_of()
    sid = next(s["id"] for s in doc["shapes"] if s["kind"] == "point")
    pid = next(iter(_shape(doc, sid)["marks"]))
    return doc_of, pid, lambda d: _shape(d, sid)["marks"][pid], f"shapes[{sid!r}].marks[{pid!r}]"


KINDS["point"] = _point_kind()


@pytest.mark.parametrize("kind", list(KINDS))
def test_every_kind_of_mark_three_pixels_out_is_used_with_a_warning_naming_it(kind):
    doc_of, pid, mark_of, name = KINDS[kind]
    doc = doc_of()
    core.parse_project(copy.deepcopy(doc))  # valid as it is
    mark = mark_of(doc)
    _put_outside(doc, pid, mark, 3.0)
    project = core.parse_project(copy.deepcopy(doc))
    mine = [w for w in project.warnings if w.startswith(name + ":")]
    assert len(mine) == 1 and "lies 3 px outside the" in mine[0], project.warnings
    w, h = project.photo(pid).size
    assert f"{w}x{h} image" in mine[0]


@pytest.mark.parametrize("kind", list(KINDS))
def test_every_kind_of_mark_farther_out_than_the_image_is_wide_is_refused_naming_it(kind):
    doc_of, pid, mark_of, name = KINDS[kind]
    doc = doc_of()
    w, h = next(p for p in doc["photos"] if p["id"] == pid)["size"]
    mark_of(doc)[0] = 2.0 * w + 5.0
    with pytest.raises(core.ProjectFormatError) as e:
        core.parse_project(doc, source="p.json")
    message = str(e.value)
    assert message.startswith(f"p.json: {name}: [{2 * w + 5}, ") and e.value.field == name
    assert f"lies {w + 5} px right of the {w}x{h} image, farther out than it is wide" in message
    assert "check the photo's size" in message and "\n" not in message


def test_a_frames_handles_are_points_of_a_line_and_may_lie_off_the_photo_silently():
    doc = _lines_doc()
    ref = doc["photos"][0]["frame"]["reference"]
    ref["handles"][1] = [521.5, -900.5]  # up the z axis's line, past the photo's top by more than its height
    project = core.parse_project(copy.deepcopy(doc))
    assert not project.warnings
    np.testing.assert_array_equal(project.photos[0].frame.reference.handles[1], [521.5, -900.5])
    ref["handles"][1] = [521.5, float("1e300")]
    with pytest.raises(core.ProjectFormatError, match=r"frame\.reference handle 2: is 1e\+300, beyond what a photo"):
        core.parse_project(doc)


# --------------------------------------------------------------------------- York Urban's labelled segments

YORK_SETS = (ds.YORK, "york-urban-train")
#: How far outside the border the moved ends go, perpendicular to it (px): what the database's test photos have.
JUST_OUTSIDE = (0.025, 0.075, 0.125, 0.25)


def _york_labels() -> dict:
    """photo id -> its labelled segments [(family 1..3, p0, p1)] in the project's pixels, of every shared photo."""
    for name in YORK_SETS:
        _need(name)
    out = {}
    for name in YORK_SETS:
        root = os.path.join(ds.dataset_dir(name), "YorkUrbanDB")
        for pid in sorted(d for d in os.listdir(root) if d.startswith("P")):
            with open(os.path.join(root, pid, f"{pid}_lines.json")) as fh:
                out[pid] = [(s["vp"], np.add(s["p0"], ds.YORK_SHIFT), np.add(s["p1"], ds.YORK_SHIFT))
                            for s in json.load(fh)["segments"] if np.hypot(*np.subtract(s["p0"], s["p1"])) >= 2.0]
    return out


@pytest.fixture(scope="module")
def york():
    return _york_labels()


def _york_doc(pid, segments, principal_point) -> dict:
    shapes = [{"id": f"{pid}_{axis}", "kind": "lines", "direction": axis,
               "marks": {pid: [[list(map(float, a)), list(map(float, b))] for fam, a, b in segments if fam == n]}}
              for n, axis in enumerate(ds.YORK_AXES, start=1)]
    return {"format": "trapeze.project", "version": 1, "photos": [{"id": pid, "size": list(ds.YORK_SIZE), "camera": "c"}],
            "cameras": [{"id": "c", "principal_point": principal_point}],
            "shapes": [s for s in shapes if s["marks"][pid]]}


def _onto_border(p, q, size, inside=0.5):
    """`p` moved along the segment q -> p onto the border it lies past or within `inside` px of, with the
    border's outward normal (axis, sign); None where it is not near exactly one border or the segment runs
    along it."""
    d = (p - q) / np.linalg.norm(p - q)
    near = [(axis, sign) for axis in (0, 1) for sign in (-1, 1)
            if -inside <= sign * (p[axis] - (0.0 if sign < 0 else size[axis])) <= 2.0]
    if len(near) != 1 or abs(d[near[0][0]]) < 0.2:
        return None
    axis, sign = near[0]
    if d[axis] * sign <= 0:  # the segment must run out through that border
        return None
    border = 0.0 if sign < 0 else size[axis]
    return p + (border - p[axis]) / d[axis] * d, axis, sign


def _on_and_off_the_border(segments, size, outside=JUST_OUTSIDE):
    """(segments with every end within half a pixel of a border moved along the segment onto it, the same with
    those ends moved on along it to 0.025 ... 0.25 px outside): the segments' lines are the same in both."""
    on, off, k = [], [], 0
    for fam, a, b in segments:
        ends_on, ends_off = [a, b], [a, b]
        for i, (p, q) in enumerate(((a, b), (b, a))):
            moved = _onto_border(p, q, size)
            if moved is None:
                continue
            x, axis, sign = moved
            d = (p - q) / np.linalg.norm(p - q)
            ends_on[i] = x
            ends_off[i] = x + outside[k % len(outside)] / abs(d[axis]) * d
            k += 1
        on.append((fam, *ends_on))
        off.append((fam, *ends_off))
    return on, off, k


def test_york_ends_just_outside_the_border_solve_as_on_it(york):
    """Each of the 54 shared York photos (principal point known), its labelled ends near the border once on the
    border and once 0.025 to 0.25 px past it (moved along their own segment, so each marked line stays the same
    line): read without a word, used as they are, and the focal lengths agree. Moving the marks by dp changes the
    residuals by n . dp (n the solved line's normal), and a least-squares estimate by at most
    |n . dp| / sigma of its std (its change in the covariance's metric is that of the residuals); the ends
    move along lines within a degree or so of the solved ones, so the two answers agree to a few hundredths of a
    std, where dropping a segment or clamping its end would move them by tenths."""
    pp = ds.york_reference()[:2, 2].tolist()
    moved_total, worst = 0, 0.0
    for pid, segments in york.items():
        on, off, moved = _on_and_off_the_border(segments, ds.YORK_SIZE)
        a_doc, b_doc = _york_doc(pid, on, pp), _york_doc(pid, off, pp)
        a, b = core.parse_project(a_doc), core.parse_project(copy.deepcopy(b_doc))
        assert not a.warnings and not b.warnings, (pid, b.warnings)
        for s, sd in zip(b.shapes, b_doc["shapes"]):  # used as they are: not clamped, not dropped
            assert [line.tolist() for line in s.marks[pid]] == sd["marks"][pid]
        ra, rb = core.solve(a), core.solve(b)
        fa, fb = ra.photos[pid].K[0, 0], rb.photos[pid].K[0, 0]
        shift = [float(n @ (np.array(q) - np.array(p)))
                 for s, sa, sb in zip(a.shapes, a_doc["shapes"], b_doc["shapes"])
                 for n, la, lb in zip(ra.lines[s.id].line_normals[pid], sa["marks"][pid], sb["marks"][pid])
                 for p, q in zip(la, lb)]
        bound = 1.5 * ra.photos[pid].std["fu"] * np.linalg.norm(shift) / ra.sigma_px
        assert abs(fb - fa) <= bound + 1e-9 * fa, (pid, fa, fb, bound)
        moved_total += moved
        worst = max(worst, abs(fb - fa) / ra.photos[pid].std["fu"])
    assert len(york) == 54 and moved_total > 500, moved_total
    assert worst < 0.02, worst  # measured 0.0053 std; dropping the moved segments instead: 0.57 std (median)


def _first_border_end(segments):
    """(segment index, end index) of the first labelled end the border clips, with its segments on the border."""
    on, _, _ = _on_and_off_the_border(segments, ds.YORK_SIZE)
    for n, ((_, a, b), (_, a0, b0)) in enumerate(zip(on, segments)):
        for i, (x, x0) in enumerate(((a, a0), (b, b0))):
            if not np.array_equal(x, x0):
                return on, n, i
    raise AssertionError("no end near the border")


def _name_of(pid, n, segments):
    """The mark name of segment n's lines set and its line number there, as messages give them."""
    fam = segments[n][0]
    axis = ds.YORK_AXES[fam - 1]
    line = sum(1 for f, *_ in segments[:n] if f == fam) + 1
    return f"shapes['{pid}_{axis}'].marks['{pid}']", line


def test_a_york_end_three_pixels_out_is_used_with_a_warning_naming_it(york):
    pid = "P1080008"
    pp = ds.york_reference()[:2, 2].tolist()
    on, n, i = _first_border_end(york[pid])
    base = core.solve(core.parse_project(_york_doc(pid, on, pp)))
    fam, a, b = on[n]
    p, q = (a, b) if i == 0 else (b, a)
    _, axis, _ = _onto_border(p, q, ds.YORK_SIZE, inside=1e-6)
    d = (p - q) / np.linalg.norm(p - q)
    far = list(on)
    moved = p + 3.0 / abs(d[axis]) * d  # 3 px past the border, along the segment
    far[n] = (fam, moved, b) if i == 0 else (fam, a, moved)
    project = core.parse_project(_york_doc(pid, far, pp))
    where, line = _name_of(pid, n, on)
    assert len(project.warnings) == 1 and project.warnings[0].startswith(f"{where} point {line}.{i + 1}: ")
    assert "lies 3 px outside the 640x480 image: it is used where it is" in project.warnings[0]
    result = core.solve(project)
    assert abs(result.photos[pid].K[0, 0] - base.photos[pid].K[0, 0]) < 0.1 * base.photos[pid].std["fu"]


def test_a_york_end_700_pixels_out_is_refused_naming_it_and_the_size_or_convention(york):
    pid = "P1080008"
    segments = york[pid]
    fam, a, b = segments[4]
    bad = list(segments)
    bad[4] = (fam, a, np.array([640.0 + 700.0, b[1]]))
    with pytest.raises(core.ProjectFormatError) as e:
        core.parse_project(_york_doc(pid, bad, None), source="york.json")
    where, line = _name_of(pid, 4, segments)
    message = str(e.value)
    assert message.startswith(f"york.json: {where} point {line}.2: [1340, ")
    assert "lies 700 px right of the 640x480 image, farther out than it is wide" in message
    assert "check the photo's size" in message and "pixels of the full-size photo from its top-left corner" in message


def test_every_shared_york_photo_reads_with_its_labels_as_they_are(york):
    """All 54 photos in one project, every labelled end where the database puts it (up to 1.2 px past the border):
    read, with a warning for each end more than a pixel out and for no other."""
    docs = [_york_doc(pid, segments, None) for pid, segments in york.items()]
    doc = docs[0]
    for other in docs[1:]:
        doc["photos"] += other["photos"]
        doc["shapes"] += other["shapes"]
    project = core.parse_project(doc)
    far = sum(border_verdict(p, ds.YORK_SIZE).warning is not None
              for segments in york.values() for _, a, b in segments for p in (a, b))
    past = sum(not (0 <= p[0] <= 640 and 0 <= p[1] <= 480) for segments in york.values() for _, a, b in segments
               for p in (a, b))
    assert len(project.warnings) == far and far < past  # most ends past the border are within a pixel of it
    assert all("px outside the 640x480 image" in w for w in project.warnings)
