"""The camera prior "distortion" in the project file: absent (none), null (estimate), a value (known)."""

import copy
import json
import pathlib

import pytest

from trapeze import core
from trapeze.core.io import NO_DISTORTION, RadialDistortion

MINIMAL = pathlib.Path(__file__).resolve().parents[1] / "examples" / "minimal" / "project.json"


def _project(**distortion):
    doc = json.loads(MINIMAL.read_text())
    if distortion:
        doc["cameras"][0]["distortion"] = distortion["value"]
    return doc


def _body(project):
    return project.cameras[0]


def test_absent_is_a_pinhole_camera_and_writes_nothing():
    project = core.parse_project(_project())
    assert _body(project).distortion == NO_DISTORTION
    assert "distortion" not in core.project_to_dict(project)["cameras"][0]
    assert not any("distortion" in w for w in project.warnings)


def test_null_means_estimate_it_and_survives_a_round_trip():
    project = core.parse_project(_project(value=None))
    assert _body(project).distortion is None
    written = core.project_to_dict(project)
    assert "distortion" in written["cameras"][0] and written["cameras"][0]["distortion"] is None
    assert core.parse_project(written).cameras[0].distortion is None
    assert not any("distortion" in w for w in project.warnings)  # the solver estimates it: nothing to warn of


def test_a_value_is_known_and_round_trips_exactly():
    value = {"model": "radial", "k1": -0.28, "k2": 0.09}
    project = core.parse_project(_project(value=value))
    assert _body(project).distortion == RadialDistortion(k1=-0.28, k2=0.09)
    written = core.project_to_dict(project)
    assert written["cameras"][0]["distortion"] == value
    assert core.parse_project(written).cameras[0].distortion == _body(project).distortion
    # model defaults to radial, k2 to 0; unknown fields inside are kept with a warning, like everywhere
    short = core.parse_project(_project(value={"k1": 0.05, "lens": "kit zoom"}))
    assert _body(short).distortion.k1 == 0.05 and _body(short).distortion.k2 == 0.0
    assert _body(short).distortion.model == "radial"
    assert "cameras['camera'].distortion.lens: unknown field ignored" in short.warnings
    assert core.project_to_dict(short)["cameras"][0]["distortion"] == {"model": "radial", "k1": 0.05, "k2": 0.0, "lens": "kit zoom"}


@pytest.mark.parametrize(
    "value, where, fix",
    [
        ("radial", "cameras['camera'].distortion", "null to estimate it"),
        ([-0.28, 0.09], "cameras['camera'].distortion", "null to estimate it"),
        (True, "cameras['camera'].distortion", "null to estimate it"),
        ({"model": "fisheye", "k1": 0.1}, "cameras['camera'].distortion.model", 'use "radial"'),
        ({"model": None, "k1": 0.1}, "cameras['camera'].distortion.model", 'use "radial"'),
        ({"model": "radial", "k2": 0.1}, "cameras['camera'].distortion.k1", "give k1"),
        ({"k1": None, "k2": 0.1}, "cameras['camera'].distortion.k1", "give both numbers"),
        ({"k1": -0.2, "k2": None}, "cameras['camera'].distortion.k2", "give both numbers"),
        ({"k1": "-0.2"}, "cameras['camera'].distortion.k1", "give a number"),
        ({"k1": False}, "cameras['camera'].distortion.k1", "give a number"),
        ({"k1": 1e300}, "cameras['camera'].distortion.k1", "beyond what a photo can determine"),
    ],
)
def test_a_malformed_distortion_is_refused_naming_the_field(value, where, fix):
    with pytest.raises(core.ProjectFormatError) as info:
        core.parse_project(_project(value=value))
    assert info.value.field == where and fix in str(info.value)
    assert "\n" not in str(info.value)


def test_a_known_distortion_that_folds_inside_the_photo_is_refused():
    # 640 x 480 with f = 400: corners 1.0 focal lengths out, beyond k1 = -0.3's fold (0.70).
    doc = _project(value={"model": "radial", "k1": -0.3, "k2": 0.0})
    doc["cameras"][0]["focal_px"] = 400.0
    with pytest.raises(core.ProjectFormatError, match="folds over 0.703 focal lengths.*inside photo 'front'") as info:
        core.parse_project(doc)
    assert info.value.field == "cameras['camera'].distortion"
    # the same lens with a k2 that unfolds it, or a longer focal length, or an unknown one, is accepted
    ok = copy.deepcopy(doc)
    ok["cameras"][0]["distortion"]["k2"] = 0.1
    core.parse_project(ok)
    ok = copy.deepcopy(doc)
    ok["cameras"][0]["focal_px"] = 600.0  # corners at 0.67
    core.parse_project(ok)
    ok = copy.deepcopy(doc)
    ok["cameras"][0]["focal_px"] = None
    core.parse_project(ok)


def test_the_file_on_disk_round_trips(tmp_path):
    doc = _project(value={"model": "radial", "k1": -0.12, "k2": 0.01})
    path = tmp_path / "p.json"
    path.write_text(json.dumps(doc))
    project = core.load_project(str(path))
    core.save_project(project, str(tmp_path / "q.json"))
    again = core.load_project(str(tmp_path / "q.json"))
    assert again.cameras[0].distortion == RadialDistortion(k1=-0.12, k2=0.01)
