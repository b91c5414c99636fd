"""`trapeze solve`: outputs, exit statuses, one-line refusals, nothing overwritten.

Three kinds of tests:
* the real entry point (`python -m trapeze`, and the installed `trapeze`
  script) through subprocess, a few launches only: bad inputs in one batch,
  one bad project alone, --help, and (once the solver lands) the success path;
* the same `main()` in-process, for each bad input and for the command line's
  own logic, with `core.solve` replaced by a stand-in where the solver's
  output is not the point;
* validation gaps in `core/io/__init__.py`, as strict xfails.
"""

from __future__ import annotations

import copy
import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from trapeze import cli, core
from trapeze.core.base.errors import TrapezeError, UnderdeterminedError

NOT_WRITTEN = "the solver is not written yet"
W, H = 1024, 768
K_TRUE = np.array([[1100.0, 0.0, 520.0], [0.0, 1100.0, 380.0], [0.0, 0.0, 1.0]])
BOX_LEN = {"a": 2.0, "b": 1.5, "c": 1.2}
LABELS = [f"{i}{j}{k}" for i in (0, 1) for j in (0, 1) for k in (0, 1)]
VISIBLE = [lab for lab in LABELS if lab != "110"]  # seen from the -x -y side, above
SENTINEL = b'{"an": "older result", "keep": "me byte for byte"}\n'


# --------------------------------------------------------------------------- a synthetic project


def _look_at(centre, target):
    z = np.asarray(target, float) - centre
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    R = np.array([x, np.cross(z, x), z])
    return R, -R @ centre


def _pixels(R, t, X):
    x = (K_TRUE @ (R @ np.asarray(X, float).T + t[:, None])).T
    assert np.all(x[:, 2] > 0)
    return x[:, :2] / x[:, 2:3]


AZ, EL, DIST = np.radians(235.0), np.radians(28.0), 7.0
CAM_C = np.array([1.0, 0.75, 0.6]) + DIST * np.array([np.cos(EL) * np.cos(AZ), np.cos(EL) * np.sin(AZ), np.sin(EL)])
R_TRUE, T_TRUE = _look_at(CAM_C, [1.0, 0.75, 0.6])
BOX_CORNERS = {lab: np.array([int(lab[0]) * 2.0, int(lab[1]) * 1.5, int(lab[2]) * 1.2]) for lab in LABELS}
WINDOW = np.array([[0.5, 0.0, 0.3], [1.5, 0.0, 0.3], [0.5, 0.0, 0.9], [1.5, 0.0, 0.9]])  # X1..X4, on face j=0


def good_project() -> dict:
    """One photo of a cuboid (7 corners, edge a = 2 known) with a rectangular
    window on its j = 0 face. The box is the world frame of the contract
    (000 at the origin, a along +X, c up), so the truth is (K_TRUE, R_TRUE, T_TRUE).
    One photo cannot tell how far the window is (its size and depth trade
    off), so the window's width is given: that fixes where it is."""
    uv = dict(zip(VISIBLE, _pixels(R_TRUE, T_TRUE, [BOX_CORNERS[lab] for lab in VISIBLE])))
    return {
        "format": "trapeze.project",
        "version": 1,
        "units": "m",
        "photos": [{"id": "front", "image": "front.jpg", "size": [W, H], "camera": "body"}],
        "cameras": [{"id": "body", "skew": 0, "aspect": 1.0, "principal_point": None, "focal_px": None}],
        "shapes": [
            {
                "id": "house",
                "kind": "parallelepiped",
                "known": {"angles_deg": {"ab": 90, "bc": 90, "ca": 90}, "lengths": {"a": 2.0}, "ratios": {}},
                "marks": {"front": {lab: [float(u), float(v)] for lab, (u, v) in uv.items()}},
            },
            {
                "id": "window",
                "kind": "trapezium",
                "known": {"r": 1.0, "angle_deg": 90, "t": None, "isosceles": False, "length": 1.0},
                "marks": {"front": [[float(u), float(v)] for u, v in _pixels(R_TRUE, T_TRUE, WINDOW)]},
            },
        ],
    }


def fake_result(project=None) -> core.Result:
    """What a solver would return for good_project(), with made-up uncertainties."""
    photo = core.PhotoResult(
        K=K_TRUE.copy(),
        R=R_TRUE.copy(),
        t=T_TRUE.copy(),
        rms_px=0.25,
        std={"fu": 2.5, "fv": 2.5, "u0": 1.5, "v0": 1.25, "s": 0.0},
    )
    box = core.ShapeResult(
        kind="parallelepiped",
        corners=dict(BOX_CORNERS),
        lengths=dict(BOX_LEN),
        angles_deg={"ab": 90.0, "bc": 90.0, "ca": 90.0},
        std={"lengths": {"a": 0.0, "b": 0.01, "c": 0.02}, "angles_deg": {"ab": 0.0, "bc": 0.0, "ca": 0.0}},
    )
    return core.Result(photos={"front": photo}, shapes={"house": box}, warnings=["window: made-up warning"])


# --------------------------------------------------------------------------- bad inputs


def _mut(fn):
    d = good_project()
    fn(d)
    return d


def _box(d):
    return d["shapes"][0]


def _win(d):
    return d["shapes"][1]


def _set(obj, key, value):
    obj[key] = value


NAN_TEXT = json.dumps(good_project()).replace(
    json.dumps(good_project()["shapes"][0]["marks"]["front"]["100"]), "[NaN, 400.0]", 1
)
INF_TEXT = json.dumps(good_project()).replace(
    json.dumps(good_project()["shapes"][0]["marks"]["front"]["001"]), "[300.0, 1e999]", 1
)


def _second_photo(d, size, camera="body"):
    d["photos"].append({"id": "side", "size": size, "camera": camera})


def _collinear_window(d):
    w = _win(d)["marks"]["front"]
    p, q = np.array(w[0]), np.array(w[1])
    w[2] = list(map(float, p + 0.5 * (q - p)))  # X3 on the line X1 X2


def _coincident(d):
    m = _box(d)["marks"]["front"]
    m["101"] = [m["100"][0] + 0.3, m["100"][1] - 0.2]


#: (case id, project dict or raw text, substrings the one error line must contain)
BAD_CASES = [
    ("not-json", '{"format": "trapeze.project", "version": 1, "photos": [', ["not valid JSON", "line 1"]),
    ("empty-file", "", ["not valid JSON"]),
    ("wrong-format", _mut(lambda d: _set(d, "format", "fspy.project")), ["format", "fspy.project"]),
    ("no-format", _mut(lambda d: d.pop("format")), ["format", "trapeze.project"]),
    ("newer-version", _mut(lambda d: _set(d, "version", 2)), ["version", "newer", "update Trapeze"]),
    ("version-string", _mut(lambda d: _set(d, "version", "1")), ["version", "integer"]),
    ("no-photos", _mut(lambda d: _set(d, "photos", [])), ["photos", "add at least one photo"]),
    ("bad-size", _mut(lambda d: _set(d["photos"][0], "size", [1024, 0])), ["photos['front'].size", "whole pixels"]),
    (
        "unknown-photo-in-marks",
        _mut(lambda d: _set(_box(d)["marks"], "ghost", {"000": [1, 1]})),
        ["shapes['house'].marks['ghost']", "does not define"],
    ),
    (
        "duplicate-photo-id",
        _mut(lambda d: d["photos"].append(dict(d["photos"][0]))),
        ["photos['front'].id", "used by two photos"],
    ),
    (
        "duplicate-shape-id",
        _mut(lambda d: _set(_win(d), "id", "house")),
        ["shapes['house'].id", "used by two shapes"],
    ),
    (
        "duplicate-camera-id",
        _mut(lambda d: d["cameras"].append({"id": "body"})),
        ["cameras['body'].id", "used by two cameras"],
    ),
    ("nan-mark", NAN_TEXT, ["shapes['house'].marks['front'] corner 100", "not numbers"]),
    ("infinite-mark", INF_TEXT, ["shapes['house'].marks['front'] corner 001", "not numbers"]),
    (  # farther out than the image is wide: no photo of that size holds it (nearer, it is a warning)
        "mark-outside-image",
        _mut(lambda d: _set(_box(d)["marks"]["front"], "000", [2100.0, 200.0])),
        ["shapes['house'].marks['front'] corner 000", "right of the 1024x768 image", "check the photo's size"],
    ),
    (
        "negative-mark",
        _mut(lambda d: _set(_win(d)["marks"]["front"], 1, [-1030.0, 200.0])),
        ["shapes['window'].marks['front'] corner X2", "left of"],
    ),
    ("unknown-kind", _mut(lambda d: _set(_win(d), "kind", "circle")), ["shapes['window'].kind", "circle"]),
    (
        "unknown-corner-label",
        _mut(lambda d: _set(_box(d)["marks"]["front"], "120", [100.0, 100.0])),
        ["shapes['house'].marks['front'].120", "not a corner label"],
    ),
    (
        "too-few-corners",
        _mut(lambda d: [_box(d)["marks"]["front"].pop(k) for k in ("111", "011", "101")]),
        ["shapes['house'].marks['front']", "4 corners marked", "mark at least six corners"],
    ),
    (
        "trapezium-three-points",
        _mut(lambda d: _win(d)["marks"]["front"].pop()),
        ["shapes['window'].marks['front']", "expected 4 points"],
    ),
    ("collinear-marks", _mut(_collinear_window), ["shapes['window'].marks['front']", "lie on one line"]),
    ("coincident-marks", _mut(_coincident), ["shapes['house'].marks['front']", "100 and 101", "same point"]),
    ("trapezium-without-r", _mut(lambda d: _win(d)["known"].pop("r")), ["shapes['window'].known.r", "missing"]),
    (
        "impossible-angles",
        _mut(lambda d: _set(_box(d)["known"], "angles_deg", {"ab": 170, "bc": 170, "ca": 170})),
        ["shapes['house'].known.angles_deg", "no box has these three angles"],
    ),
    (
        "unknown-camera",
        _mut(lambda d: _set(d["photos"][0], "camera", "nikon")),
        ["photos['front'].camera", "nikon", "does not define"],
    ),
    (
        "one-body-two-sizes",
        _mut(lambda d: _second_photo(d, [800, 600])),
        ["photos['side'].camera", "800x600", "same size"],
    ),
    (
        "box-never-six-corners",
        _mut(lambda d: _set(_box(d)["marks"], "front", {k: _box(d)["marks"]["front"][k] for k in ("000", "100", "101", "001")})),
        ["shapes['house'].marks", "no photo shows six corners"],
    ),
]
BAD_IDS = [c[0] for c in BAD_CASES]


def _write_case(folder, case_id, content) -> str:
    path = os.path.join(folder, f"{case_id}.json")
    with open(path, "w", encoding="utf-8") as f:
        f.write(content if isinstance(content, str) else json.dumps(content, indent=1))
    return path


def _assert_one_refusal_line(line: str, path: str, needles) -> None:
    assert line.startswith("trapeze: error: "), line
    assert path in line, line
    for needle in needles:
        assert needle in line, f"{needle!r} not in {line!r}"
    assert "Traceback" not in line and "\n" not in line


def test_the_bad_cases_are_refused_by_the_loader_not_by_the_solver():
    """Guard for the table: every bad case fails in core.load_project already
    (so these tests do not pass merely because the solver is unfinished)."""
    for case_id, content, _needles in BAD_CASES:
        text = content if isinstance(content, str) else json.dumps(content)
        with pytest.raises(TrapezeError):
            core.parse_project_text(text, source=case_id)
    core.parse_project(good_project())  # and the good project is accepted


# --------------------------------------------------------------------------- helpers


def run_cli(*args, cwd):
    """The real entry point: `python -m trapeze ...` in a fresh interpreter."""
    return subprocess.run(
        [sys.executable, "-m", "trapeze", *args], cwd=cwd, capture_output=True, text=True, timeout=120
    )


def run_main(capsys, *args):
    code = cli.main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


def _lines(err: str) -> list[str]:
    return [line for line in err.splitlines() if line.strip()]


@pytest.fixture
def good_file(tmp_path):
    path = tmp_path / "house.json"
    path.write_text(json.dumps(good_project(), indent=1))
    return path


@pytest.fixture
def fake_solver(monkeypatch):
    """core.solve replaced by a stand-in that records its calls."""
    calls = []

    def solve(project, **kwargs):
        calls.append((project, kwargs))
        return fake_result(project)

    monkeypatch.setattr(core, "solve", solve)
    return calls


def _solver_missing() -> bool:
    try:
        core.solve(core.parse_project(good_project()))
    except TrapezeError as e:
        return str(e) == NOT_WRITTEN
    except Exception:
        return False  # a solver that crashes is a solver: let the tests show it
    return False


@pytest.fixture(scope="module")
def real_solver():
    if _solver_missing():
        pytest.skip(f"core.solve still raises {NOT_WRITTEN!r}; these tests run by themselves once it lands")


# --------------------------------------------------------------------------- bad input: real entry point


def test_batch_of_bad_projects_through_the_entry_point(tmp_path):
    """Every bad file: one line naming its field, no traceback, its existing
    result untouched, nothing new written; the batch goes on; exit status 2."""
    src = tmp_path / "in"
    out = tmp_path / "out"
    src.mkdir()
    out.mkdir()
    paths = [_write_case(str(src), cid, content) for cid, content, _ in BAD_CASES]
    paths.append(str(src / "missing.json"))
    for p in paths:
        (out / (os.path.basename(p)[: -len(".json")] + ".result.json")).write_bytes(SENTINEL)
    before = sorted(os.listdir(out))

    proc = run_cli("solve", *paths, "--out-dir", str(out), cwd=tmp_path)

    assert proc.returncode == 2, proc.stderr
    assert proc.stdout == ""
    assert "Traceback" not in proc.stderr
    lines = _lines(proc.stderr)
    errors = [line for line in lines if line.startswith("trapeze: error: ")]
    assert len(errors) == len(paths), proc.stderr
    assert lines[-1] == f"trapeze: 0 of {len(paths)} projects solved, {len(paths)} failed"
    assert len(lines) == len(paths) + 1
    for (cid, _content, needles), path in zip(BAD_CASES, paths):
        mine = [line for line in errors if f" {path}: " in line]
        assert len(mine) == 1, (cid, mine)
        _assert_one_refusal_line(mine[0], path, needles)
    missing = [line for line in errors if f" {paths[-1]}: " in line]
    assert len(missing) == 1 and "no such file" in missing[0]
    assert sorted(os.listdir(out)) == before  # no new files, no temporary files left
    for name in before:
        assert (out / name).read_bytes() == SENTINEL


def test_one_bad_project_gives_exactly_one_line_and_keeps_the_old_result(tmp_path):
    bad = _write_case(str(tmp_path), "coincident", _mut(_coincident))
    result = tmp_path / "house.result.json"
    result.write_bytes(SENTINEL)
    proc = run_cli("solve", bad, "-o", str(result), cwd=tmp_path)
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert len(proc.stderr.splitlines()) == 1, proc.stderr
    _assert_one_refusal_line(proc.stderr.strip(), bad, ["shapes['house'].marks['front']", "same point"])
    assert result.read_bytes() == SENTINEL


# --------------------------------------------------------------------------- bad input: each case in-process


@pytest.mark.parametrize("case_id, content, needles", BAD_CASES, ids=BAD_IDS)
def test_bad_project_is_refused_with_one_line(tmp_path, capsys, case_id, content, needles):
    path = _write_case(str(tmp_path), case_id, content)
    out = tmp_path / "result.json"
    out.write_bytes(SENTINEL)
    code, stdout, err = run_main(capsys, "solve", path, "-o", str(out))
    assert code == 2
    assert stdout == ""
    assert len(err.splitlines()) == 1, err
    _assert_one_refusal_line(err.strip(), path, needles)
    assert out.read_bytes() == SENTINEL
    assert sorted(os.listdir(tmp_path)) == sorted([os.path.basename(path), "result.json"])


def test_a_missing_project_file(tmp_path, capsys):
    code, _, err = run_main(capsys, "solve", str(tmp_path / "nope.json"), "-o", str(tmp_path / "r.json"))
    assert code == 2 and len(err.splitlines()) == 1
    assert "nope.json: no such file: check the path" in err
    assert not (tmp_path / "r.json").exists()


def test_solver_refusal_is_one_line_too(tmp_path, capsys, monkeypatch, good_file):
    """A TrapezeError from the solver (here a stand-in) is shown like a loader's:
    one line (even from a multi-line message), prefixed with the project."""

    def solve(project, **kwargs):
        raise UnderdeterminedError("the focal length is not fixed:\n  mark a second face or give focal_px")

    monkeypatch.setattr(core, "solve", solve)
    out = tmp_path / "r.json"
    out.write_bytes(SENTINEL)
    code, stdout, err = run_main(capsys, "solve", str(good_file), "-o", str(out))
    assert code == 2 and stdout == ""
    assert err == (
        f"trapeze: error: {good_file}: the focal length is not fixed: mark a second face or give focal_px\n"
    )
    assert out.read_bytes() == SENTINEL


# --------------------------------------------------------------------------- bugs: one line, exit 70


def _boom_once(monkeypatch):
    def solve(project, **kwargs):
        if not solve.called:
            solve.called = True
            raise ZeroDivisionError("boom")
        return fake_result(project)

    solve.called = False
    monkeypatch.setattr(core, "solve", solve)


def test_a_bug_is_one_line_exits_70_and_the_batch_goes_on(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("TRAPEZE_DEBUG", raising=False)
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    a.write_text(json.dumps(good_project()))
    b.write_text(json.dumps(good_project()))
    _boom_once(monkeypatch)
    code, _, err = run_main(capsys, "solve", str(a), str(b), "-q", "--out-dir", str(tmp_path / "out"))
    assert code == cli.EXIT_BUG == 70
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    assert err.startswith(f"trapeze: internal error while solving {a}: ZeroDivisionError: boom: this is a bug in Trapeze")
    assert "TRAPEZE_DEBUG=1" in err
    assert not (tmp_path / "out" / "a.result.json").exists()
    assert (tmp_path / "out" / "b.result.json").exists()


def test_trapeze_debug_adds_the_traceback(tmp_path, capsys, monkeypatch, good_file):
    monkeypatch.setenv("TRAPEZE_DEBUG", "1")
    _boom_once(monkeypatch)
    code, _, err = run_main(capsys, "solve", str(good_file), "-o", str(tmp_path / "r.json"))
    assert code == 70
    assert "Traceback (most recent call last)" in err and "ZeroDivisionError: boom" in err
    assert f"internal error while solving {good_file}: ZeroDivisionError: boom" in err.splitlines()[-1]


def test_a_bug_outside_a_project_is_one_line_too(capsys, monkeypatch, good_file):
    """An exception before any project's own guard (here: planning the outputs) is still a bug, not a traceback."""
    monkeypatch.delenv("TRAPEZE_DEBUG", raising=False)

    def broken(*args):
        raise RuntimeError("no plan")

    monkeypatch.setattr(cli.solve, "_plan_outputs", broken)
    code, _, err = run_main(capsys, "solve", str(good_file))
    assert code == 70 and len(err.splitlines()) == 1 and "Traceback" not in err
    assert err.startswith(f"trapeze: internal error while running trapeze solve {good_file}: RuntimeError: no plan")


def test_a_result_that_cannot_be_written_leaves_the_old_file(tmp_path, capsys, monkeypatch, good_file):
    """A NaN in a result is a bug (exit 70); the atomic write leaves the old file
    and no temporary file behind."""
    monkeypatch.delenv("TRAPEZE_DEBUG", raising=False)

    def solve(project, **kwargs):
        r = fake_result(project)
        r.photos["front"].K[0, 0] = np.nan
        return r

    monkeypatch.setattr(core, "solve", solve)
    out = tmp_path / "r.json"
    out.write_bytes(SENTINEL)
    code, _, err = run_main(capsys, "solve", str(good_file), "-o", str(out))
    assert code == 70 and "Traceback" not in err and "internal error" in err and "ValueError" in err
    assert out.read_bytes() == SENTINEL
    assert sorted(os.listdir(tmp_path)) == ["house.json", "r.json"]


# --------------------------------------------------------------------------- outputs (stand-in solver)


def test_writes_the_result_and_a_summary(tmp_path, capsys, fake_solver, good_file):
    d = good_project()
    d["photos"][0]["lens"] = "50mm"  # an unknown field: a warning, not an error
    good_file.write_text(json.dumps(d))
    out = tmp_path / "house.result.json"
    code, stdout, err = run_main(capsys, "solve", str(good_file), "-o", str(out))
    assert code == 0 and stdout == ""
    assert json.loads(out.read_text()) == core.result_to_dict(fake_result())
    back = core.result_from_dict(json.loads(out.read_text()))
    assert np.allclose(back.photos["front"].K, K_TRUE)
    lines = err.splitlines()
    assert lines[0].startswith(f"{good_file} -> {out}: 1 photo, 1 box, linear+bundle, RMS 0 px")
    assert lines[1] == "  photo front: f 1100.0 ± 2.5 px, principal point (520.0, 380.0) ± (1.5, 1.2), RMS 0.25 px"
    assert lines[2] == (
        "  shape house (parallelepiped): a 2 (known), b 1.5 ± 0.01, c 1.2 ± 0.02 m; "
        "angles ab 90.00 (known), bc 90.00 (known), ca 90.00 (known) deg"
    )
    assert "  warning: photos['front'].lens: unknown field ignored" in lines
    assert "  warning: window: made-up warning" in lines
    assert len(lines) == 5


def test_quiet_prints_nothing(tmp_path, capsys, fake_solver, good_file):
    code, stdout, err = run_main(capsys, "solve", str(good_file), "-o", str(tmp_path / "r.json"), "-q")
    assert (code, stdout, err) == (0, "", "")
    assert (tmp_path / "r.json").exists()


def test_dash_o_dash_prints_the_result_on_stdout(tmp_path, capsys, fake_solver, good_file):
    code, stdout, err = run_main(capsys, "solve", str(good_file), "-o", "-")
    assert code == 0
    assert json.loads(stdout) == core.result_to_dict(fake_result())
    assert err.startswith(f"{good_file} -> stdout: ") and "no result file written" not in err
    assert os.listdir(tmp_path) == ["house.json"]


def test_without_output_only_the_summary_is_printed(tmp_path, capsys, fake_solver, good_file):
    """No -o and no --out-dir: the summary on stderr, no JSON anywhere, nothing written, and the last line
    says how to write the result."""
    code, stdout, err = run_main(capsys, "solve", str(good_file))
    lines = err.splitlines()
    assert code == 0 and stdout == ""
    assert lines[0].startswith(f"{good_file}: 1 photo, 1 box, linear+bundle, RMS ")
    assert lines[1].startswith("  photo front: f 1100.0 ± 2.5 px")
    assert lines[-1] == "trapeze: no result file written: -o RESULT.json writes one (-o - prints it on stdout)"
    assert os.listdir(tmp_path) == ["house.json"]
    assert run_main(capsys, "solve", str(good_file), "-q") == (0, "", "")


def test_several_projects_without_output_are_each_summarised(tmp_path, capsys, fake_solver, good_file):
    other = tmp_path / "other.json"
    other.write_text(good_file.read_text())
    code, stdout, err = run_main(capsys, "solve", str(good_file), str(other))
    heads = [line for line in err.splitlines() if not line.startswith("  ")]
    assert code == 0 and stdout == "" and len(fake_solver) == 2
    assert heads[0].startswith(f"{good_file}: 1 photo") and heads[1].startswith(f"{other}: 1 photo")
    assert heads[2:] == ["trapeze: 2 of 2 projects solved", "trapeze: no result file written: -o RESULT.json writes "
                         "one (--out-dir DIR for several projects, -o - prints it on stdout)"]
    assert sorted(os.listdir(tmp_path)) == ["house.json", "other.json"]


def test_options_reach_the_solver(tmp_path, capsys, fake_solver, good_file):
    run_main(capsys, "solve", str(good_file), "-q")
    run_main(capsys, "solve", str(good_file), "-q", "--no-refine")
    run_main(capsys, "solve", str(good_file), "-q", "--no-uncertainty", "--no-refine")
    assert [kw for _, kw in fake_solver] == [
        {"refine": True, "uncertainty": True},
        {"refine": False, "uncertainty": True},
        {"refine": False, "uncertainty": False},
    ]
    assert isinstance(fake_solver[0][0], core.Project) and fake_solver[0][0].photos[0].id == "front"


def test_batch_writes_one_result_per_project(tmp_path, capsys, fake_solver):
    a, b = tmp_path / "a.json", tmp_path / "b.project.json"
    a.write_text(json.dumps(good_project()))
    b.write_text(json.dumps(good_project()))
    out = tmp_path / "new" / "folder"
    code, stdout, err = run_main(capsys, "solve", str(a), str(b), "--out-dir", str(out))
    assert code == 0 and stdout == ""
    assert sorted(os.listdir(out)) == ["a.result.json", "b.project.result.json"]
    assert err.splitlines()[-1] == "trapeze: 2 of 2 projects solved"


def test_batch_goes_on_past_a_bad_project(tmp_path, capsys, fake_solver):
    good1, good2 = tmp_path / "one.json", tmp_path / "two.json"
    good1.write_text(json.dumps(good_project()))
    good2.write_text(json.dumps(good_project()))
    bad = _write_case(str(tmp_path), "bad", _mut(lambda d: _set(d["photos"][0], "camera", "nikon")))
    out = tmp_path / "out"
    code, _, err = run_main(capsys, "solve", str(good1), bad, str(good2), "--out-dir", str(out))
    assert code == 2
    assert sorted(os.listdir(out)) == ["one.result.json", "two.result.json"]
    errors = [line for line in err.splitlines() if line.startswith("trapeze: error:")]
    assert len(errors) == 1 and bad in errors[0] and "photos['front'].camera" in errors[0]
    assert err.splitlines()[-1] == "trapeze: 2 of 3 projects solved, 1 failed"
    assert len(fake_solver) == 2


# --------------------------------------------------------------------------- the command line itself


def test_several_projects_need_out_dir_for_their_results(tmp_path, capsys, fake_solver, good_file):
    for extra in (["-o", str(tmp_path / "r.json")], ["-o", "-"]):
        with pytest.raises(SystemExit) as exc:
            cli.main(["solve", str(good_file), str(good_file), *extra])
        assert exc.value.code == 2
        assert "--out-dir" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        cli.main(["solve", str(good_file), "-o", "r.json", "--out-dir", str(tmp_path)])
    assert exc.value.code == 2
    assert "not allowed with" in capsys.readouterr().err
    assert fake_solver == [] and sorted(os.listdir(tmp_path)) == ["house.json"]


def test_refuses_to_overwrite_the_project(tmp_path, capsys, fake_solver, good_file):
    before = good_file.read_bytes()
    code, _, err = run_main(capsys, "solve", str(good_file), "-o", str(good_file))
    assert code == 2 and len(err.splitlines()) == 1
    assert "would overwrite the project" in err
    assert good_file.read_bytes() == before and fake_solver == []
    # the same through --out-dir: x.result.json given as a project next to x.json;
    # only the project whose result would overwrite the other is refused
    other = tmp_path / "house.result.json"
    other.write_text(json.dumps(good_project()))
    code, _, err = run_main(capsys, "solve", str(good_file), str(other), "--out-dir", str(tmp_path), "-q")
    assert code == 2
    assert err == (
        f"trapeze: error: {good_file}: its result {other} would overwrite the project {other}: rename one of them\n"
    )
    assert json.loads(other.read_text()) == good_project()
    assert len(fake_solver) == 1 and (tmp_path / "house.result.result.json").exists()


def test_refuses_only_the_projects_whose_results_clash(tmp_path, capsys, fake_solver):
    """--out-dir DIR maps x/house.json and y/house.json to DIR/house.result.json:
    both are refused, each naming the other; a third project is still solved."""
    (tmp_path / "x").mkdir()
    (tmp_path / "y").mkdir()
    a, b, c = tmp_path / "x" / "house.json", tmp_path / "y" / "house.json", tmp_path / "shed.json"
    for p in (a, b, c):
        p.write_text(json.dumps(good_project()))
    out = tmp_path / "out"
    code, _, err = run_main(capsys, "solve", str(a), str(c), str(b), "--out-dir", str(out))
    assert code == 2
    errors = [line for line in err.splitlines() if line.startswith("trapeze: error:")]
    assert errors == [
        f"trapeze: error: {a}: its result {out / 'house.result.json'} would also be the result of {b}: "
        "rename one of them or solve them in separate batches",
        f"trapeze: error: {b}: its result {out / 'house.result.json'} would also be the result of {a}: "
        "rename one of them or solve them in separate batches",
    ]
    assert err.splitlines()[-1] == "trapeze: 1 of 3 projects solved, 2 failed"
    assert sorted(os.listdir(out)) == ["shed.result.json"]
    assert len(fake_solver) == 1


def test_refuses_unusable_output_paths(tmp_path, capsys, fake_solver, good_file):
    code, _, err = run_main(capsys, "solve", str(good_file), "-o", str(tmp_path / "no" / "r.json"))
    assert code == 2 and len(err.splitlines()) == 1 and "does not exist" in err
    code, _, err = run_main(capsys, "solve", str(good_file), "-o", str(tmp_path))
    assert code == 2 and len(err.splitlines()) == 1 and "is a folder" in err
    code, _, err = run_main(capsys, "solve", str(good_file), "--out-dir", str(good_file))
    assert code == 2 and len(err.splitlines()) == 1 and "is a file, not a folder" in err
    assert fake_solver == [] and sorted(os.listdir(tmp_path)) == ["house.json"]


def test_no_command_prints_help_and_fails(capsys):
    code, _, err = run_main(capsys)
    assert code == 2 and "solve" in err and "usage:" in err


def test_help_through_the_entry_point(tmp_path):
    proc = run_cli("solve", "--help", cwd=tmp_path)
    assert proc.returncode == 0
    for needle in ("--out-dir", "-o RESULT.json", "stdout", "--no-refine", "--quiet", "Exit status"):
        assert needle in proc.stdout


def test_the_installed_console_script(tmp_path):
    """pyproject's `trapeze = "trapeze.cli:main"`, as installed in this environment."""
    script = shutil.which("trapeze", path=os.path.dirname(sys.executable))
    if script is None:
        pytest.skip("no `trapeze` script next to this interpreter (package not installed with pip -e)")
    proc = subprocess.run([script, "--help"], cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and "solve" in proc.stdout


def test_importing_the_command_line_does_not_import_blender():
    code = "import sys, trapeze.cli, trapeze.__main__; print(sorted(m for m in ('bpy', 'mathutils', 'gpu') if m in sys.modules))"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"


# --------------------------------------------------------------------------- success path (real solver)


def _assert_matches_truth(result_dict, rtol=1e-6):
    res = core.result_from_dict(result_dict)
    ph = res.photos["front"]
    assert np.linalg.norm(ph.K - K_TRUE) / np.linalg.norm(K_TRUE) < rtol
    assert np.abs(ph.R - R_TRUE).max() < rtol
    assert np.linalg.norm(ph.t - T_TRUE) / np.linalg.norm(T_TRUE) < rtol
    box = res.shapes["house"]
    for lab in LABELS:
        assert np.linalg.norm(box.corners[lab] - BOX_CORNERS[lab]) < rtol * 3.0
    for name, value in BOX_LEN.items():
        assert box.lengths[name] == pytest.approx(value, rel=rtol)
    assert np.abs(res.shapes["window"].points() - WINDOW).max() < rtol * 3.0


def test_solve_writes_the_true_solution(tmp_path, real_solver, good_file):
    out = tmp_path / "house.result.json"
    out.write_bytes(SENTINEL)  # an older result is replaced
    proc = run_cli("solve", str(good_file), "-o", str(out), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == ""
    _assert_matches_truth(json.loads(out.read_text()))
    assert "photo front: f 1100.0" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_solve_to_stdout_with_the_real_solver(tmp_path, real_solver, good_file):
    proc = run_cli("solve", str(good_file), "-q", "-o", "-", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    _assert_matches_truth(json.loads(proc.stdout))
    assert os.listdir(tmp_path) == ["house.json"]


def test_batch_with_the_real_solver_linear_only(tmp_path, real_solver, good_file):
    """--no-refine: the linear solution alone is exact on noise-free marks; a
    bad project in the middle of the batch changes nothing for the others."""
    other = tmp_path / "copy.json"
    other.write_text(good_file.read_text())
    bad = _write_case(str(tmp_path), "bad", _mut(_coincident))
    out = tmp_path / "out"
    proc = run_cli("solve", str(good_file), bad, str(other), "--out-dir", str(out), "--no-refine", cwd=tmp_path)
    assert proc.returncode == 2
    assert sorted(os.listdir(out)) == ["copy.result.json", "house.result.json"]
    for name in ("copy.result.json", "house.result.json"):
        _assert_matches_truth(json.loads((out / name).read_text()))
    errors = [line for line in proc.stderr.splitlines() if line.startswith("trapeze: error:")]
    assert len(errors) == 1 and bad in errors[0] and "same point" in errors[0]
    assert "Traceback" not in proc.stderr


# --------------------------------------------------------------------------- validation (once gaps in core/io/__init__.py)


def _load(d_or_text):
    text = d_or_text if isinstance(d_or_text, str) else json.dumps(d_or_text)
    return core.parse_project_text(text, source="p.json")


def test_refuses_duplicate_keys_in_an_object():
    d = good_project()
    m = d["shapes"][0]["marks"]["front"]
    text = json.dumps(d).replace(f'"000": {json.dumps(m["000"])}', f'"000": {json.dumps(m["000"])}, "000": [10.0, 10.0]')
    assert text.count('"000"') == 2
    with pytest.raises(TrapezeError, match=r"000.*(twice|duplicate)"):
        _load(text)


def test_refuses_trapezium_marked_in_cyclic_order():
    """X1 X2 X4 X3 must be a convex quadrilateral (all depths q positive); marks
    given around the shape (X1 X2 X3 X4 cyclic) make X3->X4 point against X1->X2."""
    d = good_project()
    w = d["shapes"][1]["marks"]["front"]
    w[2], w[3] = w[3], w[2]
    with pytest.raises(TrapezeError, match=r"shapes\['window'\]\.marks\['front'\].*order"):
        _load(d)


def test_refuses_box_with_two_corner_labels_swapped():
    """The image of a face (a parallelogram in front of the camera) is a convex
    quadrilateral in cyclic label order; swapping 100 and 101 makes the face
    ac (j=0), 000 100 101 001, self-intersecting."""
    d = good_project()
    m = d["shapes"][0]["marks"]["front"]
    m["100"], m["101"] = m["101"], m["100"]
    with pytest.raises(TrapezeError, match=r"shapes\['house'\]\.marks\['front'\]"):
        _load(d)


def test_refuses_contradicting_ratios():
    d = good_project()
    d["shapes"][0]["known"]["lengths"] = {}
    d["shapes"][0]["known"]["ratios"] = {"b/a": 2.0, "c/b": 3.0, "c/a": 5.0}  # c/a must be 6
    with pytest.raises(TrapezeError, match=r"shapes\['house'\]\.known\.ratios"):
        _load(d)


def test_refuses_lengths_contradicting_ratios_through_a_chain():
    d = good_project()
    d["shapes"][0]["known"]["lengths"] = {"a": 2.0, "c": 7.0}
    d["shapes"][0]["known"]["ratios"] = {"b/a": 0.75, "c/b": 2.0}  # b = 1.5, so c must be 3
    with pytest.raises(TrapezeError, match=r"shapes\['house'\]\.known"):
        _load(d)


def test_refuses_impossible_isosceles_angle():
    """Isosceles with r < 1 puts X3 above the inside of X1X2: the angle at X1 is acute."""
    d = good_project()
    d["shapes"][1]["known"] = {"r": 0.5, "angle_deg": 100.0, "isosceles": True}
    with pytest.raises(TrapezeError, match=r"shapes\['window'\]\.known"):
        _load(d)


def test_refuses_reserved_camera_ids():
    """'@photo:<id>' names the implicit body of a photo without a camera; a user
    body of that name silently merges with it."""
    d = good_project()
    d["cameras"].append({"id": "@photo:side", "focal_px": 500.0})
    d["photos"].append({"id": "side", "size": [W, H]})  # gets the implicit body '@photo:side'
    with pytest.raises(TrapezeError, match=r"cameras\['@photo:side'\]"):
        _load(d)


# --------------------------------------------------------------------------- the README's minimal example

EXAMPLES = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "examples")


def test_the_minimal_example_recovers_the_rendered_camera_and_box(tmp_path, capsys):
    """examples/minimal: one photo of the synthetic render (marks with 0.3 px of
    noise), one cuboid with one known length. The truth it was rendered from is
    examples/synthetic/truth.json; every recovered number is within three of its
    own standard deviations of it (the std use 0.54 px, above the marks' 0.3 px:
    they can only be cautious), and the summary says the std rest on few dof."""
    project = os.path.join(EXAMPLES, "minimal", "project.json")
    with open(os.path.join(EXAMPLES, "synthetic", "truth.json"), encoding="utf-8") as f:
        truth = json.load(f)
    assert os.path.isfile(os.path.join(EXAMPLES, "minimal", core.load_project(project).photos[0].image))
    out = tmp_path / "minimal.result.json"
    code, _, err = run_main(capsys, "solve", project, "-o", str(out))
    assert code == 0, err
    result = core.load_result(str(out))
    ph = result.photos["front"]
    K_true = np.array(truth["photos"]["front"]["K"])
    for key, (i, j) in {"fu": (0, 0), "u0": (0, 2), "v0": (1, 2)}.items():
        assert 0 < ph.std[key] and abs(ph.K[i, j] - K_true[i, j]) <= 3 * ph.std[key], key
    assert ph.rms_px < 0.5  # 0.3 px of noise per coordinate, 14 coordinates, 11 unknowns
    box, box_true = result.shapes["long"], truth["shapes"]["long"]["params"]["lengths"]
    assert box.lengths["a"] == pytest.approx(1.6) and box.std["lengths"]["a"] == 0
    for edge in "bc":
        assert abs(box.lengths[edge] - box_true[edge]) <= 3 * box.std["lengths"][edge], edge
    assert "3 residual dof" in err and "residual degrees of freedom" in err


# --------------------------------------------------------------------------- what the summaries count and say


def _counted(kinds, photos=1, lines=0) -> core.Result:
    shapes = {f"s{i}": core.ShapeResult(kind=k, corners={}, lengths={}, angles_deg={}) for i, k in enumerate(kinds)}
    line_sets = {f"l{i}": core.model.result_model.LinesResult(direction=np.array([1.0, 0, 0]), axis="x") for i in range(lines)}
    return core.Result(photos={f"p{i}": fake_result().photos["front"] for i in range(photos)}, shapes=shapes,
                       lines=line_sets)


@pytest.mark.parametrize("kinds, photos, lines, said", [
    ([], 1, 2, "1 photo, 2 lines sets"),  # an imported fSpy file: no "0 shapes"
    ([], 1, 1, "1 photo, 1 lines set"),
    (["parallelepiped"], 1, 0, "1 photo, 1 box"),
    (["parallelepiped", "parallelepiped", "trapezium"], 2, 0, "2 photos, 2 boxes, 1 trapezium"),
    (["trapezium"] * 3, 4, 2, "4 photos, 3 trapezia, 2 lines sets"),
    (["parallelepiped"] + ["point"] * 8 + ["face"] * 5, 3, 0, "3 photos, 1 box, 8 points, 5 faces"),
    (["point", "face"], 2, 1, "2 photos, 1 lines set, 1 point, 1 face"),
    ([], 0, 0, "0 photos, no shapes"),
])
def test_the_summary_counts_what_the_project_has_by_kind(kinds, photos, lines, said):
    result = _counted(kinds, photos, lines)
    assert core.io.summary.contents(result) == said
    assert core.io.summary.headline(result).startswith(said + ", linear+bundle, RMS ")


def test_the_summary_writes_no_exponent_for_a_wide_std_and_says_a_known_principal_point():
    ph = copy.deepcopy(fake_result().photos["front"])
    ph.std.update(fu=102.4, fv=102.4, u0=0.0, v0=0.0)
    assert core.io.summary.photo_line("p", ph) == (
        "photo p: f 1100.0 ± 100 px, principal point (520.0, 380.0) (known), RMS 0.25 px")
    ph.std.update(u0=130.0, v0=1.25)
    assert "principal point (520.0, 380.0) ± (130, 1.2)" in core.io.summary.photo_line("p", ph)
    assert core.io.summary.plus_minus(0.5, 0.012, ".4g", ".2g") == "0.5 ± 0.012"


def _build_report(objects=(), photo_faces=None, renders=(), lines=2, kinds=(), warnings=()):
    from types import SimpleNamespace

    result = _counted(list(kinds), 1, lines)
    result.photos = {"photo": result.photos["p0"]}
    build = SimpleNamespace(objects=list(objects), cameras=["photo"], photo_faces=photo_faces or {},
                            neutral_faces={})
    return SimpleNamespace(project="P.json", blend="S.blend", result=result, build=build, renders=list(renders),
                           warnings=list(warnings))


def _check(**kw):
    from types import SimpleNamespace

    fields = dict(photo="photo", mad_255=None, coverage=0.0, path="r/photo.png", align_median_px=None,
                  align_p95_px=None, align_tiles=0, photo_size=(1024, 768), render_size=(1024, 768))
    return SimpleNamespace(**{**fields, **kw})


def test_the_build_summary_of_a_lines_project(capsys):
    """An imported fSpy file builds a camera and no mesh: the summary says so in words, not "0 shapes", "1
    cameras" or "no photo to compare over the 0 % of the image" (the photo is there; there is no mesh)."""
    cli.build._print_build_summary(_build_report(renders=[_check()]), 1.5)
    err = capsys.readouterr().err.splitlines()
    assert err[0] == ("P.json -> S.blend: 1 photo, 2 lines sets; built 1 camera and no meshes (no box, trapezium or "
                      "face to make one of), RMS 0 px, 1.5 s")
    assert err[1].startswith("  photo photo: f 1100.0 ± 2.5 px") and "textures" not in err[1]
    assert err[2] == ("  r/photo.png: the photo beside the render from its camera: no mesh is in view, so nothing was "
                      "compared")
    assert len(err) == 3


@pytest.mark.parametrize("check, said", [
    (dict(photo_size=None, coverage=0.11),
     "the render alone: the photo's image is missing or unreadable, so nothing was compared"),
    (dict(photo_size=(800, 600), coverage=0.11),
     "not compared: the photo's image is 800x600, the render from its camera 1024x768 (the photo's size in the project)"),
    (dict(coverage=0.00004), "not compared: the meshes cover only 0.004 % of the image"),
    (dict(mad_255=1.234, coverage=0.19, align_median_px=0.26, align_p95_px=0.53, align_tiles=62),
     "render vs photo 1.23/255 mean absolute difference over the 19 % of the image the meshes cover; the other "
     "photos' textures 0.26 px from the photo (median; 95 % within 0.53 px, 62 tiles)"),
    (dict(mad_255=0.0, coverage=0.19),
     "render vs photo 0.00/255 mean absolute difference over the 19 % of the image the meshes cover; too little of it "
     "is textured from the other photos to measure how well they align"),
])
def test_the_build_summary_says_what_each_render_check_compared(capsys, check, said):
    report = _build_report(objects=["house"], photo_faces={"photo": 1}, kinds=["parallelepiped"], lines=0,
                           renders=[_check(**check)])
    cli.build._print_build_summary(report, 2.0)
    err = capsys.readouterr().err.splitlines()
    assert err[0].startswith("P.json -> S.blend: 1 photo, 1 box; built 1 camera and 1 mesh, RMS ")
    assert err[1].endswith("; textures 1 face")
    assert err[2] == f"  r/photo.png: {said}"


def _has_bpy() -> bool:
    import importlib.util

    return importlib.util.find_spec("bpy") is not None


@pytest.mark.blender
@pytest.mark.skipif(not _has_bpy(), reason="trapeze build needs the bpy module (the dev extra installs it)")
def test_trapeze_build_warns_once_for_a_missing_image(tmp_path):
    """The minimal example copied without its photo: the build says once that the image is missing (the loader
    and the builder each used to), and its render check says it compared nothing."""
    shutil.copy(os.path.join(EXAMPLES, "minimal", "project.json"), tmp_path / "project.json")
    proc = run_cli("build", "project.json", "-o", "s.blend", "--render", "renders", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    about = [line for line in proc.stderr.splitlines() if "front.png" in line and line.lstrip().startswith("warning:")]
    assert len(about) == 1 and "missing or unreadable" in about[0], proc.stderr
    assert "project.json -> s.blend: 1 photo, 1 box; built 1 camera and 1 mesh, RMS " in proc.stderr
    assert "renders/front.png: the render alone: the photo's image is missing or unreadable" in proc.stderr
    assert "left neutral grey (no photo with a readable image sees them): long: " in proc.stderr
    assert "no photo to compare" not in proc.stderr and "1 cameras" not in proc.stderr


def test_inside_blender_every_subcommand_is_taken_by_its_name(monkeypatch):
    """`blender ... -- snap P.json -o S.json` runs snap (it used to become `build snap ...`); a bare project
    is a build."""
    import argparse

    sub = next(a for a in cli.build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    assert set(cli.COMMANDS) == set(sub.choices)
    seen = []
    monkeypatch.setattr(cli, "main", lambda argv: seen.append(argv) or 0)
    for command in cli.COMMANDS:
        assert cli.blender_main([command, "P.json"]) == 0 and seen[-1] == [command, "P.json"]
    cli.blender_main(["P.json", "-o", "S.blend"])
    assert seen[-1] == ["build", "P.json", "-o", "S.blend"]


def test_repeated_warnings_are_folded_into_one_line_with_the_names(tmp_path, capsys):
    """Five photos without marks give one warning line (the first photo's, then the count and the others'
    names), not five: a thousand-photo project's warnings must not bury the rest."""
    doc = good_project()
    extra = [f"spare{i}" for i in range(5)]
    doc["photos"] += [{"id": pid, "image": "front.jpg", "size": [W, H], "camera": "body"} for pid in extra]
    path = tmp_path / "spares.json"
    path.write_text(json.dumps(doc))
    code, out, err = run_main(capsys, "solve", str(path))
    assert code == 0, err
    about = [line for line in _lines(err) if "has no marks" in line]
    assert len(about) == 1, err
    assert "photo 'spare0' has no marks" in about[0] and "4 more like it" in about[0], about
    assert all(f"'{pid}'" in about[0] for pid in extra[1:]), about
