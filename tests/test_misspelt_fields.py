"""A misspelt field is refused ("did you mean"), an unrelated unknown one kept with a warning, and every refusal
carries the warnings read or solved before it (issue 21, section 2)."""

from __future__ import annotations

import copy
import difflib
import json

import pytest

from trapeze import core
from trapeze.cli import main
from devkit import synthetic as syn
from trapeze.core.io.project_reader import CAMERA_FIELDS, MISSPELLING_CUTOFF, SHAPE_FIELDS


def _lines_doc(principal_point=None):
    """One photo of three directions' lines (x, y, z), the principal point free: it solves as it is."""
    sc = syn.lines_scene(3, counts={"x": 3, "y": 2, "z": 2}, priors={"principal_point": principal_point})
    return json.loads(json.dumps(core.project_to_dict(sc.project()[0])))


def _box_doc():
    with open("examples/minimal/project.json") as fh:
        doc = json.load(fh)
    doc["shapes"].append({"id": "window", "kind": "trapezium", "known": {"r": 1.0},
                          "marks": {"front": [[250.0, 200.0], [300.0, 202.0], [251.0, 260.0], [299.0, 261.0]]}})
    return doc


def _rename(obj: dict, old: str, new: str) -> None:
    obj[new] = obj.pop(old)


def _shape(doc, sid):
    return next(s for s in doc["shapes"] if s["id"] == sid)


def _refusal(doc) -> str:
    with pytest.raises(core.ProjectFormatError) as e:
        core.parse_project(doc, source="p.json")
    assert "\n" not in str(e.value)
    return str(e.value)


@pytest.fixture(autouse=True)
def _at_the_repository(monkeypatch, request):
    monkeypatch.chdir(request.config.rootpath)


def test_the_issues_typos_are_refused_with_the_field_meant():
    """Each of them solved to another answer (a free principal point, a free direction: f 685 for 675) or was
    refused for another cause ("mark a third direction", "known.r is missing") with the warning lost."""
    doc = _lines_doc()
    core.solve(core.parse_project(copy.deepcopy(doc)))  # as it is, it solves
    cases = []
    bad = copy.deepcopy(doc)
    _rename(bad["cameras"][0], "principal_point", "principle_point")
    bad["cameras"][0]["principle_point"] = "center"
    cases.append((bad, "cameras['cam'].principle_point", "principal_point"))
    bad = copy.deepcopy(doc)
    _rename(_shape(bad, "lines_z"), "direction", "directon")
    cases.append((bad, "shapes['lines_z'].directon", "direction"))
    bad = copy.deepcopy(doc)
    _rename(_shape(bad, "lines_y"), "marks", "mark")
    cases.append((bad, "shapes['lines_y'].mark", "marks"))
    bad = _box_doc()
    _rename(_shape(bad, "window"), "known", "know")
    cases.append((bad, "shapes['window'].know", "known"))
    for bad, where, meant in cases:
        message = _refusal(bad)
        assert message.startswith(f"p.json: {where}: is not a field of this object") and "is missing" not in message
        assert message.endswith(f"did you mean {meant!r}?"), message


#: (fields of the object, a name): the name's similarity to the nearest field, and whether that is a misspelling.
NEAR_THE_CUTOFF = [
    (CAMERA_FIELDS, "focal_pix", True),  # 0.94
    (CAMERA_FIELDS, "Focal_PX", True),  # case is no difference
    ({"id", "size", "image", "camera", "frame"}, "camera_id", True),  # 0.80: at the cutoff
    (SHAPE_FIELDS[None], "mark_cov", True),  # "mark_cov_px2" without its unit
    ({"r", "angle_deg", "t", "isosceles", "length"}, "angle", True),  # "angle_deg" without its unit
    ({"r", "angle_deg", "t", "isosceles", "length"}, "lenght", True),  # 0.83
    (CAMERA_FIELDS, "focal_mm", False),  # 0.77 to "focal", 0.75 to "focal_px": just below
    (CAMERA_FIELDS, "focal_length", False),  # 0.60
    ({"model", "k1", "k2"}, "k3", False),  # 0.5: a coefficient the model has not, not a typo
    ({"id", "size", "image", "camera", "frame"}, "exif", False),
    (CAMERA_FIELDS, "x_principal_point", False),  # a tool's own field: never a misspelling
]


@pytest.mark.parametrize("known, name, misspelt", NEAR_THE_CUTOFF)
def test_both_sides_of_the_cutoff(known, name, misspelt):
    from trapeze.core.io.project_reader import misspelt as meant

    stems = {k.lower() for k in known} | {k.lower().rsplit("_", 1)[0] for k in known if k.endswith(("_deg", "_px", "_px2"))}
    best = max(difflib.SequenceMatcher(None, name.lower(), k).ratio() for k in stems)
    if not name.startswith("x_"):
        assert (best >= MISSPELLING_CUTOFF) == misspelt, best
    assert (meant(name, known) is not None) == misspelt


def test_misspelt_and_unknown_fields_in_a_file():
    doc = _box_doc()
    doc["cameras"][0]["focal_pix"] = 700
    assert _refusal(copy.deepcopy(doc)).endswith("cameras['camera'].focal_pix: is not a field of this object (its fields: "
                                                 "aspect, distortion, focal_px, id, principal_point, skew): did you mean "
                                                 "'focal_px'?")
    del doc["cameras"][0]["focal_pix"]
    doc["cameras"][0]["focal_mm"] = 35  # unrelated: kept, and written back as it came
    doc["x_mytool"] = {"version": 3}
    doc["photos"][0]["exif"] = {"make": "x"}
    project = core.parse_project(doc)
    assert project.warnings == ["project.x_mytool: unknown field ignored",
                                "cameras['camera'].focal_mm: unknown field ignored",
                                "photos['front'].exif: unknown field ignored"]
    out = core.project_to_dict(project)
    assert out["x_mytool"] == {"version": 3} and out["cameras"][0]["focal_mm"] == 35
    assert out["photos"][0]["exif"] == {"make": "x"}


def test_a_misspelt_required_field_is_named_before_its_absence():
    doc = _box_doc()
    _rename(doc, "format", "fromat")
    assert _refusal(doc) == "p.json: fromat: is not a field of this object, and 'format' is missing: did you mean 'format'?"
    doc = _box_doc()
    _rename(doc["photos"][0], "id", "ID")
    assert _refusal(doc).startswith("p.json: photos[0].ID: is not a field of this object, and 'id' is missing")
    doc = _box_doc()
    _rename(doc["shapes"][1], "kind", "knd")
    assert _refusal(doc).endswith("did you mean 'kind'?")


# --------------------------------------------------------------------------- refusals carry the warnings before them


def test_a_readers_refusal_carries_the_warnings_read_before_it():
    doc = _box_doc()
    doc["x_mytool"] = 1
    _shape(doc, "window")["marks"]["front"][2] = [251.0, 1300.0]  # past the 640x480 photo by more than its height
    with pytest.raises(core.ProjectFormatError) as e:
        core.parse_project(doc)
    assert "corner X3" in str(e.value) and e.value.warnings == ["project.x_mytool: unknown field ignored"]


def test_a_solvers_refusal_carries_the_readers_and_its_own_warnings():
    """Two directions and the principal point free: refused ("mark a third direction..."), after an unknown field
    and a photo without marks; both warnings come with the refusal."""
    doc = _lines_doc()
    doc["shapes"] = [s for s in doc["shapes"] if s["id"] != "lines_z"]
    doc["x_mytool"] = 1
    doc["photos"].append({"id": "unmarked", "size": [1024, 768]})
    project = core.parse_project(doc)
    with pytest.raises(core.TrapezeError) as e:
        core.solve(project)
    assert "principal_point" in str(e.value)
    assert e.value.warnings[0] == "project.x_mytool: unknown field ignored"
    assert "photo 'unmarked' has no marks: it was not solved" in e.value.warnings


def test_the_command_line_prints_the_warnings_then_the_refusal(tmp_path, capsys):
    doc = _lines_doc()
    doc["shapes"] = [s for s in doc["shapes"] if s["id"] != "lines_z"]
    doc["cameras"][0]["x_note"] = "two directions only"
    path = tmp_path / "p.json"
    path.write_text(json.dumps(doc))
    assert main(["solve", str(path), "-o", str(tmp_path / "r.json")]) == 2
    lines = capsys.readouterr().err.splitlines()
    assert lines[0] == "trapeze: warning: cameras['cam'].x_note: unknown field ignored"
    assert len(lines) == 2 and lines[1].startswith(f"trapeze: error: {path}: ") and "principal_point" in lines[1]
    assert not (tmp_path / "r.json").exists()


def test_a_points_on_is_checked_against_both_of_its_forms():
    """`on` is {"point", "direction"} or {"shape", "face"}: a misspelling of either form is refused; the other
    form's field, where it does not belong, is ignored with a warning."""
    doc = json.loads(json.dumps(core.project_to_dict(syn.house_scene(0).project()[0])))
    top = next(s for s in doc["shapes"] if s["kind"] == "point" and "point" in (s.get("on") or {}))
    top["on"]["pont"] = top["on"].pop("point")
    assert _refusal(copy.deepcopy(doc)).endswith("did you mean 'point'?")
    top["on"]["point"] = top["on"].pop("pont")
    top["on"]["face"] = "k0"
    assert f"shapes[{top['id']!r}].on.face: unknown field ignored" in core.parse_project(doc).warnings
