"""The project file: reading, validation messages, lossless writing."""

import json

import numpy as np
import pytest

from trapeze import core
from devkit import synthetic as syn


def _text(d):
    return json.dumps(d)


def _example():
    return {
        "format": "trapeze.project",
        "version": 1,
        "units": "m",
        "photos": [
            {"id": "front", "image": "images/front.jpg", "size": [1024, 768], "camera": "body"},
            {"id": "side", "size": [1024, 768]},
        ],
        "cameras": [{"id": "body", "skew": 0, "aspect": 1.0, "principal_point": "center", "focal_px": None}],
        "shapes": [
            {
                "id": "house",
                "kind": "parallelepiped",
                "known": {"angles_deg": {"ab": 90, "bc": 90, "ca": 90}, "lengths": {"c": 6.5}, "ratios": {"b/a": 0.7}},
                "marks": {
                    "front": {
                        "000": [412.3, 530.1], "100": [702.8, 545.0], "010": [301.2, 498.7], "001": [410.9, 210.4],
                        "101": [705.1, 230.2], "011": [298.8, 188.0], "110": [590.0, 515.2],
                    }
                },
            },
            {
                "id": "window",
                "kind": "trapezium",
                "known": {"r": 1.0, "angle_deg": 90, "t": None, "isosceles": False},
                "marks": {"front": [[450.0, 300.0], [520.0, 302.0], [451.0, 380.0], [519.0, 381.0]]},
            },
        ],
    }


def test_the_contract_example_reads_with_every_field():
    p = core.parse_project(_example(), source="x.json", base_dir="/data/proj")
    assert [ph.id for ph in p.photos] == ["front", "side"]
    body = p.camera("body")
    assert (body.skew, body.aspect, body.principal_point, body.focal_px) == (0.0, 1.0, "center", None)
    # a photo without a camera gets a camera of its own with the defaults
    side = p.camera(p.photo("side").camera)
    assert side.implicit and (side.skew, side.aspect, side.principal_point, side.focal_px) == (0.0, 1.0, None, None)
    house = p.shape("house")
    assert house.lengths == {"c": 6.5} and house.ratios == {"b/a": 0.7} and len(house.marks["front"]) == 7
    win = p.shape("window")
    assert win.r == 1.0 and win.angle_deg == 90.0 and win.t is None and list(win.marks["front"]) == ["X1", "X2", "X3", "X4"]
    assert p.image_path(p.photo("front")) == "/data/proj/images/front.jpg"
    assert p.warnings == []


def test_writing_is_lossless():
    d = _example()
    d["photos"][0]["exif"] = {"make": "x"}  # unknown fields survive a round trip
    p = core.parse_project(d)
    assert p.warnings == ["photos['front'].exif: unknown field ignored"]
    out = core.project_to_dict(p)
    again = core.project_to_dict(core.parse_project(out))
    assert out == again
    assert out["photos"][0]["exif"] == {"make": "x"} and "camera" not in out["photos"][1]
    for a, b in zip(out["shapes"], d["shapes"]):
        assert a["marks"] == json.loads(json.dumps(b["marks"]))


def test_save_is_atomic_and_reads_back(tmp_path):
    proj, _ = syn.box_scene(3, n_photos=2, n_boxes=1).project(noise_px=0.3, rng=1)
    path = tmp_path / "p.json"
    core.save_project(proj, str(path))
    back = core.load_project(str(path))
    for s, t in zip(proj.shapes, back.shapes):
        for pid in s.marks:
            for lab in s.marks[pid]:
                assert np.array_equal(s.marks[pid][lab], t.marks[pid][lab])  # exact doubles
    assert [f.name for f in tmp_path.iterdir()] == ["p.json"]  # no temporary left behind


def test_cyclic_corners_map_to_the_papers_order():
    cyc = np.array([[0, 0], [10, 0], [10, 5], [0, 5]], float)  # around the shape
    X = core.trapezium_from_cyclic(cyc)
    assert np.array_equal(X, [[0, 0], [10, 0], [0, 5], [10, 5]])  # X1X2 || X3X4, same way
    assert np.array_equal(core.trapezium_to_cyclic(X), cyc)


@pytest.mark.parametrize(
    "mutate, field",
    [
        (lambda d: d.update(format="other"), "format"),
        (lambda d: d.update(version=2), "version"),
        (lambda d: d["photos"].append(dict(d["photos"][0])), "photos['front'].id"),
        (lambda d: d["photos"][0].update(camera="nope"), "photos['front'].camera"),
        (lambda d: d["photos"][0].update(size=[0, 768]), "photos['front'].size"),
        (lambda d: d["shapes"][1].update(kind="circle"), "shapes['window'].kind"),
        (lambda d: d["shapes"][1]["marks"].update(ghost=[[1, 1]] * 4), "shapes['window'].marks['ghost']"),
        # marks are named as the sidebar and the solver name them: corner X1, not the list's [0]
        (lambda d: d["shapes"][1]["marks"]["front"].__setitem__(0, [float("nan"), 3.0]), "shapes['window'].marks['front'] corner X1"),
        (lambda d: d["shapes"][1]["marks"]["front"].__setitem__(0, [2100.0, 3.0]), "shapes['window'].marks['front'] corner X1"),
        (lambda d: d["shapes"][0]["marks"]["front"].pop("110"), None),  # 6 corners: still fine
    ],
)
def test_bad_fields_are_named(mutate, field):
    d = _example()
    mutate(d)
    if field is None:
        core.parse_project(d)
        return
    with pytest.raises(core.TrapezeError) as e:
        core.parse_project(d, source="p.json")
    assert e.value.field.startswith(field) or field in str(e.value)
    assert "\n" not in str(e.value) and ": " in str(e.value)


def test_too_few_box_corners_and_coincident_marks():
    d = _example()
    for lab in ("110", "011", "101"):
        d["shapes"][0]["marks"]["front"].pop(lab)
    with pytest.raises(core.ProjectFormatError, match="at least six corners"):
        core.parse_project(d)
    d = _example()
    d["shapes"][1]["marks"]["front"][1] = [450.3, 300.2]
    with pytest.raises(core.DegenerateInputError, match="same point"):
        core.parse_project(d)


def test_the_reader_and_writer_use_the_stated_conventions():
    """The implicit body, the format's name and version and the corner labels come from core.base.conventions."""
    from trapeze.core.base import conventions as cv

    p = core.parse_project(_example())
    side = p.photo("side")
    body = p.camera(side.camera)
    assert body.implicit and body.id == cv.implicit_body_id("side") == "@photo:side"
    assert cv.photo_of_implicit_body(body.id) == "side"
    d = core.project_to_dict(p)
    assert (d["format"], d["version"]) == (cv.PROJECT_FORMAT, cv.PROJECT_VERSION) == ("trapeze.project", 1)
    assert "camera" not in d["photos"][1] and [c["id"] for c in d["cameras"]] == ["body"]  # implicit: not written
    assert p.shape("window").labels() == cv.TRAPEZIUM_LABELS == ("X1", "X2", "X3", "X4")
    assert core.BOX_LABELS == cv.BOX_LABELS and len(set(cv.BOX_LABELS)) == 8
    # clicked round the shape, X1 X2 X4 X3, is the paper's order after trapezium_from_cyclic
    clicked = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    paper = core.trapezium_from_cyclic(clicked)
    by_label = dict(zip(cv.TRAPEZIUM_CYCLIC_LABELS, clicked))
    assert np.array_equal(paper, np.array([by_label[lab] for lab in cv.TRAPEZIUM_LABELS]))


def test_marked_shapes_share_their_marks_and_kept_fields_and_keep_their_own_fields_order():
    """Every marked kind takes marks, extra and known_extra from one base: keyword-only (a kind's own fields
    follow the id positionally, as they always did) and a fresh dict for each shape."""
    from trapeze.core.model import project_model as pm

    assert pm.Trapezium("t", 1.5, 80.0).r == 1.5 and pm.Trapezium("t", 1.5, 80.0).angle_deg == 80.0
    assert pm.CoHemline("c", 1.0, 2.0).r2 == 2.0 and pm.Lines("l", "z").direction == "z"
    assert pm.Point("p", np.zeros(3), {"shape": "t"}).on == {"shape": "t"}
    for kind in (pm.Trapezium, pm.Parallelepiped, pm.CoHemline, pm.Lines, pm.Point):
        a, b = kind("a"), kind("b", marks={"p0": {}}, extra={"x": 1}, known_extra={"y": 2})
        assert (a.marks, a.extra, a.known_extra) == ({}, {}, {}) and (b.marks, b.extra, b.known_extra) == (
            {"p0": {}}, {"x": 1}, {"y": 2})
        a.marks["p1"] = {}
        assert kind("c").marks == {}  # not one dict shared by every shape
    with pytest.raises(TypeError):
        pm.Lines("l", "z", {"p0": []})  # marks only by name: no kind's own field can be taken for them


def test_messages_name_marks_from_1_as_the_sidebar_and_the_solver_do():
    """Line i's point j is "point i.j" (the label of the sidebar, of mark_cov_px2 and of the solver's messages),
    a trapezium's corners X1..X4, a box's its labels: not the file's list indices from 0."""
    sc = syn.lines_scene(3, counts={"x": 3, "y": 2, "z": 2}, priors={"principal_point": "center"})
    doc = json.loads(json.dumps(core.project_to_dict(sc.project()[0])))
    lines_y = next(s for s in doc["shapes"] if s["id"] == "lines_y")
    lines_y["marks"]["p0"][1][0] = [-3.0, lines_y["marks"]["p0"][1][0][1]]  # the file's [1][0]
    project = core.parse_project(doc)
    (warning,) = project.warnings
    assert warning.startswith("shapes['lines_y'].marks['p0'] point 2.1: [-3, ")
    labels, points = project.shape("lines_y").marked_points("p0")
    assert labels[int(np.flatnonzero(points[:, 0] == -3.0)[0])] == "2.1"
    lines_y["marks"]["p0"][1][1] = [lines_y["marks"]["p0"][1][0][0] + 0.2, lines_y["marks"]["p0"][1][0][1]]
    with pytest.raises(core.DegenerateInputError, match=r"marks\['p0'\]: points 2\.1 and 2\.2 are at the same point"):
        core.parse_project(doc)
    d = _example()
    d["shapes"][1]["marks"]["front"][3] = [d["shapes"][1]["marks"]["front"][3][0], 5000.0]
    with pytest.raises(core.ProjectFormatError, match=r"shapes\['window'\]\.marks\['front'\] corner X4: \[519, 5000\]"):
        core.parse_project(d)


def test_a_lines_only_distortion_is_told_what_lines_need():
    """Two-point lines leave an estimated distortion free: the refusal says what lines need (3+ points along
    them, near the edges), not that four corners fit any distortion (there are none)."""
    sc = syn.lines_scene(3, counts={"x": 3, "y": 3, "z": 3}, priors={"principal_point": "center", "distortion": None})
    doc = json.loads(json.dumps(core.project_to_dict(sc.project()[0])))
    for s in doc["shapes"]:
        s["marks"] = {pid: [[line[0], line[-1]] for line in lines] for pid, lines in s["marks"].items()}
    with pytest.raises(core.UnderdeterminedError) as e:
        core.solve(core.parse_project(doc))
    message = str(e.value)
    assert "lens distortion (distortion null) is not measured" in message and "corners" not in message
    assert "a line's two points fit a straight line under any distortion" in message
    assert "mark 3 or more points along lines" in message and "near the image's edges" in message


def test_the_box_faces_are_defined_once():
    """BOX_FACES (by title) holds BOX_QUADS's six faces, in its order, each a cycle round its face."""
    from trapeze.core.model.project_model import BOX_FACES, BOX_QUADS

    assert list(BOX_FACES) == ["ab (k=0)", "ab (k=1)", "ac (j=0)", "ac (j=1)", "bc (i=0)", "bc (i=1)"]
    for (name, quad), face in zip(BOX_QUADS.items(), BOX_FACES.values()):
        assert set(face) == set(quad)
        axis = "ijk".index(name[0])
        assert {lab[axis] for lab in quad} == {name[1]}  # the four corners with that index fixed
        for cycle in (quad, face):  # neighbours differ in one index: an edge of the box, not a diagonal
            assert all(sum(a != b for a, b in zip(cycle[n], cycle[(n + 1) % 4])) == 1 for n in range(4))
