"""Hostile and malformed input: one line naming the field, never a traceback,
a hang or a half-written file (issue 9, section 3).

The contract (core/base/errors.py): load_project, parse_project(_text),
result_from_dict / result_from_text and solve raise nothing but TrapezeError
for any input. The fuzz tests below hold the core to it by mutating the shipped
examples field by field with deterministic seeds; the named cases are the
tracebacks fuzzing found, each pinned to the field its message must name.
"""

from __future__ import annotations

import copy
import json
import os
import random
import stat
import subprocess
import sys
import warnings

import numpy as np
import pytest

from trapeze import cli, core
from trapeze.core.base.errors import TrapezeError
from trapeze.core.io import MAX_FILE_BYTES, MAX_JSON_DEPTH

HERE = os.path.dirname(os.path.abspath(__file__))
EXAMPLES = {name: os.path.join(HERE, "..", "examples", name, "project.json") for name in ("synthetic", "chessboard")}
SENTINEL = b'{"an": "older result"}\n'


def example(name="synthetic") -> dict:
    with open(EXAMPLES[name], encoding="utf-8") as f:
        return json.load(f)


def refused(text_or_dict, match=None) -> str:
    """The message of the TrapezeError that parsing raises (any other exception fails the test)."""
    with pytest.raises(TrapezeError) as exc:
        if isinstance(text_or_dict, str):
            core.parse_project_text(text_or_dict, source="p.json")
        else:
            core.parse_project(text_or_dict, source="p.json")
    message = str(exc.value)
    if match is not None:
        for needle in [match] if isinstance(match, str) else match:
            assert needle in message, message
    assert "\n" not in message
    return message


def _mark_text(digits: str) -> str:
    """The synthetic example's text with its first mark's u replaced by `digits` (raw JSON)."""
    d = example()
    d["shapes"][0]["marks"]["left"]["000"] = ["@@U@@", 300.0]
    return json.dumps(d).replace('"@@U@@"', digits)


# --------------------------------------------------------------------------- numbers


@pytest.mark.parametrize("digits", ["9" * 400, "-" + "9" * 400, "9" * 5000, "1e999", "NaN", "-Infinity"])
def test_a_mark_no_double_holds_names_the_mark(digits):
    refused(_mark_text(digits), ["shapes['long'].marks['left'] corner 000", "not numbers"])


@pytest.mark.parametrize(
    "where, path",
    [
        ("photos['left'].size", ("photos", 0, "size", 1)),
        ("cameras['camera'].skew", ("cameras", 0, "skew")),
        ("cameras['camera'].focal_px", ("cameras", 0, "focal_px")),
        ("shapes['long'].known.lengths.a", ("shapes", 0, "known", "lengths", "a")),
        ("project.note", ("note",)),  # an unknown field is written back: it must be valid too
        ("photos['left'].exif.iso", ("photos", 0, "exif")),
    ],
)
@pytest.mark.parametrize("digits", ["9" * 400, "9" * 5000, "NaN"])
def test_a_number_no_double_holds_names_its_field(where, path, digits):
    d = example()
    node = d
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = {"iso": "@@N@@"} if path[-1] == "exif" else "@@N@@"
    message = refused(json.dumps(d).replace('"@@N@@"', digits), where)
    assert "Traceback" not in message


def test_a_finite_huge_prior_is_refused_and_a_large_valid_one_kept():
    d = example()
    d["cameras"][0]["focal_px"] = 1e300
    refused(d, ["cameras['camera'].focal_px", "1e+300"])
    d["shapes"][0]["known"]["lengths"]["a"] = 1.6e9  # a length in a small unit: fine
    d["cameras"][0]["focal_px"] = None
    assert core.parse_project(d).shapes[0].lengths["a"] == 1.6e9


@pytest.mark.parametrize("size", [[640, 2**63], [2**31, 480], [640, -480], [640.5, 480], [640, True], [640, "480"]])
def test_photo_sizes_are_positive_whole_and_below_2_to_the_31(size):
    d = example()
    for p in d["photos"]:
        p["size"] = size
    refused(d, "photos['left'].size")


def test_the_largest_size_blender_takes_is_accepted():
    d = example()
    for p in d["photos"]:
        p["size"] = [2**31 - 1, 2**31 - 1]
    assert core.parse_project(d).photos[0].size == (2**31 - 1, 2**31 - 1)


# --------------------------------------------------------------------------- structure


@pytest.mark.parametrize("depth", [MAX_JSON_DEPTH, 1000, 2000, 100000])
def test_deep_nesting_is_refused_before_it_is_decoded(depth):
    text = json.dumps(example())[:-1] + ', "ignored": ' + "[" * depth + "]" * depth + "}"
    refused(text, ["nested", str(depth + 1), f"more than the {MAX_JSON_DEPTH}"])


def test_nesting_within_the_limit_is_an_ignored_field():
    inner = MAX_JSON_DEPTH - 1  # the top-level object is one level
    text = json.dumps(example())[:-1] + ', "ignored": ' + "[" * inner + "]" * inner + "}"
    project = core.parse_project_text(text)
    assert "project.ignored: unknown field ignored" in project.warnings
    assert core.project_to_dict(project)["ignored"] == json.loads("[" * inner + "]" * inner)


def test_brackets_inside_strings_are_not_nesting():
    d = example()
    d["note"] = "[[[{{{" * 100 + '\\"' + "]]]"
    assert core.parse_project(json.loads(json.dumps(d))).extra["note"] == d["note"]
    core.parse_project_text(json.dumps(d))


def test_a_python_tree_nested_thousands_deep_is_refused_without_recursion():
    d = example()
    deep: list = []
    node = deep
    for _ in range(50000):
        node.append([])
        node = node[0]
    d["photos"][0]["exif"] = deep
    refused(d, ["photos[0].exif", f"more than {MAX_JSON_DEPTH} levels"])


@pytest.mark.parametrize(
    "path, value, where",
    [
        (("shapes", 0, "kind"), {}, "shapes['long'].kind"),
        (("shapes", 0, "kind"), ["parallelepiped"], "shapes['long'].kind"),
        (("shapes", 0, "known"), [], "shapes['long'].known"),
        (("shapes", 0, "known", "angles_deg"), False, "shapes['long'].known.angles_deg"),
        (("shapes", 0, "known", "lengths", "a"), True, "shapes['long'].known.lengths.a"),
        (("shapes", 0, "known", "lengths", "a"), "1.6", "shapes['long'].known.lengths.a"),
        (("shapes", 0, "marks", "left", "000"), {"u": 1, "v": 2}, "shapes['long'].marks['left'] corner 000"),
        (("shapes", 0, "marks", "left", "000", 0), None, "shapes['long'].marks['left'] corner 000"),
        (("shapes", 0, "marks", "left", "000", 0), True, "shapes['long'].marks['left'] corner 000"),
        (("shapes", 0, "id"), {}, "shapes[0].id"),
        (("photos", 0, "id"), 7, "photos[0].id"),
        (("photos", 0, "camera"), ["camera"], "photos['left'].camera"),
        (("photos", 0, "image"), {}, "photos['left'].image"),
        (("cameras", 0, "principal_point"), [True, 1], "cameras['camera'].principal_point"),
        (("cameras", 0, "aspect"), [], "cameras['camera'].aspect"),
        (("units",), None, "units"),
        (("version",), True, "version"),
        (("version",), 1.0, "version"),
        (("photos",), {}, "photos"),
        (("shapes",), "none", "shapes"),
    ],
)
def test_a_field_of_the_wrong_json_type_names_the_field(path, value, where):
    d = example()
    node = d
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    refused(d, where)


def test_a_missing_format_says_it_is_missing_and_what_it_should_be():
    d = example()
    del d["format"]
    message = refused(d, ["format: is missing", '"format": "trapeze.project"'])
    assert "null" not in message


def test_non_json_values_from_python_are_refused():
    d = example()
    d["photos"][0]["exif"] = {1: "a"}
    refused(d, ["photos[0].exif", "not a string"])
    d = example()
    d["photos"][0]["exif"] = {"tags": {"a", "b"}}
    refused(d, ["photos[0].exif.tags", "set"])


# --------------------------------------------------------------------------- ids


@pytest.mark.parametrize("bad", ["a\ud800", "\udfff", "a\x00b"])
@pytest.mark.parametrize("which", ["photos", "cameras", "shapes"])
def test_ids_that_cannot_be_names_are_refused(which, bad):
    d = example()
    d[which][0]["id"] = bad
    message = refused(json.dumps(d), f"{which}[0].id")
    assert ("NUL" in message) if "\x00" in bad else ("surrogate" in message)
    message.encode("utf-8")  # the message itself can be printed


def test_an_image_path_with_a_nul_is_refused():
    d = example()
    d["photos"][1]["image"] = "images/front\x00.png"
    refused(d, ["photos['front'].image", "NUL"])


def test_unicode_ids_round_trip(tmp_path):
    d = example()
    names = {"left": "façade ouest", "front": "正面 🏠", "right": "Ünïcödé"}
    for p in d["photos"]:
        p["id"] = names[p["id"]]
    for s in d["shapes"]:
        s["id"] = s["id"] + " Ω"
        s["marks"] = {names[k]: v for k, v in s["marks"].items()}
    d["cameras"][0]["id"] = "Nikon D750 «b»"
    for p in d["photos"]:
        p["camera"] = "Nikon D750 «b»"
    project = core.parse_project(d)
    path = tmp_path / "p.json"
    core.save_project(project, str(path))
    back = core.load_project(str(path))
    assert [p.id for p in back.photos] == list(names.values())
    assert core.project_to_dict(back) == core.project_to_dict(project)
    result = core.solve(back, uncertainty=False)
    assert set(result.photos) == set(names.values())


# --------------------------------------------------------------------------- files


def test_a_device_is_refused_without_reading_it():
    if not os.path.exists("/dev/zero"):
        pytest.skip("no /dev/zero here")
    with pytest.raises(TrapezeError, match=r"/dev/zero: is not a regular file \(a character device\)"):
        core.load_project("/dev/zero")


def test_a_fifo_is_refused_without_blocking(tmp_path):
    if not hasattr(os, "mkfifo"):
        pytest.skip("no FIFOs here")
    fifo = tmp_path / "p.json"
    os.mkfifo(fifo)
    # In a child with a timeout: a reader that blocks would hang the test run.
    code = f"from trapeze import cli; raise SystemExit(cli.main(['solve', {str(fifo)!r}]))"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr == f"trapeze: error: {fifo}: is not a regular file (a pipe): save the project to a file and give its path\n"


def test_a_file_over_the_cap_is_refused_without_reading_it(tmp_path):
    big = tmp_path / "big.json"
    with open(big, "wb") as f:
        f.truncate(MAX_FILE_BYTES + 1)  # sparse: nothing is written
    with pytest.raises(TrapezeError, match=r"big.json: is 67,108,865 bytes, more than the 64 MiB \(67,108,864 bytes\) a project file may have"):
        core.load_project(str(big))


def test_a_folder_and_bad_utf8_are_refused(tmp_path):
    with pytest.raises(TrapezeError, match="is a folder, not a project file"):
        core.load_project(str(tmp_path))
    bad = tmp_path / "latin1.json"
    bad.write_bytes(json.dumps({"format": "trapeze.project", "units": "é"}).encode("latin-1").replace(b"\\u00e9", b"\xe9"))
    with pytest.raises(TrapezeError, match=r"latin1.json: is not UTF-8 text \(byte \d+\)"):
        core.load_project(str(bad))


# --------------------------------------------------------------------------- writing


def run_main(capsys, *args):
    code = cli.main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture
def project_file(tmp_path):
    path = tmp_path / "p.json"
    path.write_text(json.dumps(example()))
    return path


@pytest.fixture
def quick_solver(monkeypatch):
    """core.solve without the refinement: these tests are about files."""
    real = core.solve
    monkeypatch.setattr(core, "solve", lambda project, **kw: real(project, refine=False, uncertainty=False))


def test_output_through_a_symlink_writes_the_target_and_keeps_the_link(tmp_path, capsys, quick_solver, project_file):
    target = tmp_path / "results" / "r.json"
    target.parent.mkdir()
    target.write_bytes(SENTINEL)
    os.chmod(target, 0o640)
    link = tmp_path / "link.json"
    link.symlink_to(target)
    code, _, err = run_main(capsys, "solve", str(project_file), "-o", str(link), "-q")
    assert (code, err) == (0, "")
    assert link.is_symlink() and os.readlink(link) == str(target)
    assert json.loads(target.read_text())["format"] == "trapeze.result"
    assert stat.S_IMODE(os.stat(target).st_mode) == 0o640  # the file keeps its mode
    assert sorted(os.listdir(target.parent)) == ["r.json"]
    # a dangling link: its target is created
    target.unlink()
    code, _, err = run_main(capsys, "solve", str(project_file), "-o", str(link), "-q")
    assert code == 0 and link.is_symlink() and json.loads(target.read_text())["format"] == "trapeze.result"


def test_help_documents_symlinks_and_devices(capsys):
    with pytest.raises(SystemExit):
        cli.main(["solve", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "symbolic link, the link stays and the file it points to gets the result" in text
    assert "A device, pipe or folder is not a result file" in text


@pytest.mark.parametrize("device", ["/dev/null", "/proc/version"])
def test_output_that_is_not_a_file_says_what_is_wrong(capsys, quick_solver, project_file, device):
    if not os.path.exists(device):
        pytest.skip(f"no {device} here")
    before = os.stat(device)
    code, out, err = run_main(capsys, "solve", str(project_file), "-o", device)
    assert code == 2 and out == "" and len(err.splitlines()) == 1
    assert err.startswith(f"trapeze: error: -o {device}: ")
    assert "No such file" not in err
    if device == "/dev/null":
        assert "is not a regular file" in err
        assert stat.S_ISCHR(os.stat(device).st_mode) and os.stat(device).st_rdev == before.st_rdev
    else:
        assert "cannot create files in /proc (it does not accept new files)" in err


def test_out_dir_that_refuses_files_is_refused_before_solving(capsys, monkeypatch, project_file):
    if not os.path.isdir("/proc/self"):
        pytest.skip("no /proc here")
    calls = []
    monkeypatch.setattr(core, "solve", lambda project, **kw: calls.append(project))
    code, _, err = run_main(capsys, "solve", str(project_file), "--out-dir", "/proc/self")
    assert code == 2 and calls == []
    assert err == "trapeze: error: --out-dir /proc/self: cannot create files in it (it does not accept new files): choose another folder\n"


SIGNAL_SCRIPT = """
import os, signal, sys
from trapeze import cli
# As in a terminal, whatever this test's parent ignores (a background job ignores SIGINT).
signal.signal(signal.SIGINT, signal.default_int_handler)
signal.signal(signal.SIGTERM, signal.SIG_DFL)
real_replace = os.replace

def replace(src, dst):
    # The signal arrives while the temporary file exists, before it is moved.
    os.kill(os.getpid(), signal.{sig})
    real_replace(src, dst)

os.replace = replace
sys.exit(cli.main(["solve", sys.argv[1], "-o", sys.argv[2], "-q", "--no-refine"]))
"""


@pytest.mark.parametrize("sig, code, word", [("SIGTERM", 143, "terminated"), ("SIGINT", 130, "interrupted")])
def test_a_signal_during_the_write_leaves_no_temporary_file(tmp_path, project_file, sig, code, word):
    out = tmp_path / "out"
    out.mkdir()
    result = out / "r.json"
    result.write_bytes(SENTINEL)
    proc = subprocess.run(
        [sys.executable, "-c", SIGNAL_SCRIPT.format(sig=sig), str(project_file), str(result)],
        capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == code, proc.stderr
    assert proc.stderr == f"trapeze: {word}\n"
    assert os.listdir(out) == ["r.json"] and result.read_bytes() == SENTINEL


def test_main_restores_the_signal_handlers(capsys, quick_solver, project_file):
    import signal

    before = signal.getsignal(signal.SIGTERM)
    run_main(capsys, "solve", str(project_file), "-q")
    assert signal.getsignal(signal.SIGTERM) is before


# --------------------------------------------------------------------------- the command line on hostile files


def test_hostile_files_through_the_entry_point(tmp_path):
    """The cases fuzzing found, in one batch of the real command: one line
    each naming the field, no traceback, the batch goes on, exit 2."""
    d = example()
    cases = {
        "int400": (_mark_text("9" * 400), "shapes['long'].marks['left'] corner 000"),
        "int5000": (_mark_text("9" * 5000), "shapes['long'].marks['left'] corner 000"),
        "deep2000": (json.dumps(d)[:-1] + ', "x": ' + "[" * 2000 + "]" * 2000 + "}", "nested 2001 levels deep"),
        "kind": (json.dumps({**d, "shapes": [{**d["shapes"][0], "kind": {}}]}), "shapes['long'].kind"),
        "tall": (json.dumps({**d, "photos": [{**p, "size": [640, 2**63]} for p in d["photos"]]}), "photos['left'].size"),
        "surrogate": (json.dumps({**d, "shapes": [{**d["shapes"][0], "id": "\ud800"}]}), "shapes[0].id"),
    }
    paths = []
    for name, (text, _) in cases.items():
        paths.append(str(tmp_path / f"{name}.json"))
        with open(paths[-1], "w", encoding="utf-8") as f:
            f.write(text)
    proc = subprocess.run(
        [sys.executable, "-m", "trapeze", "solve", *paths, "--out-dir", str(tmp_path / "out")],
        capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and "Warning" not in proc.stderr
    lines = proc.stderr.splitlines()
    assert lines[-1] == f"trapeze: 0 of {len(cases)} projects solved, {len(cases)} failed"
    assert len(lines) == len(cases) + 1
    for line, path, (_, needle) in zip(lines, paths, cases.values()):
        assert line.startswith(f"trapeze: error: {path}: ") and needle in line, line
    assert os.listdir(tmp_path / "out") == []


# --------------------------------------------------------------------------- fuzzing the examples

PLACEHOLDERS = {  # raw JSON text a dict cannot hold, put in place of these strings
    "@@NAN@@": "NaN",
    "@@INF@@": "-Infinity",
    "@@EXP@@": "1e999",
    "@@INT400@@": "9" * 400,
    "@@INT5000@@": "-" + "9" * 5000,
    "@@DEEP@@": "[" * 300 + "]" * 300,
}
MUTATIONS = [
    None, True, False, {}, [], "", "x", "\ud800", "a\x00", 0, -1, 0.5, 1e-300, -1e300, 1e300, 2**63, 2**31,
    [1, 2], [[1, 2]], {"a": 1}, [None, None], *PLACEHOLDERS,
]
DELETE = object()


def _paths(value, path=()):
    yield path
    if isinstance(value, dict):
        for k, v in value.items():
            yield from _paths(v, path + (k,))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            yield from _paths(v, path + (i,))


def _mutated(base, path, value) -> str:
    d = copy.deepcopy(base)
    node = d
    for key in path[:-1]:
        node = node[key]
    if value is DELETE:
        del node[path[-1]]
    elif isinstance(value, tuple):  # ("scale", factor)
        node[path[-1]] = node[path[-1]] * value[1]
    else:
        node[path[-1]] = value
    text = json.dumps(d)
    for key, raw in PLACEHOLDERS.items():
        text = text.replace(json.dumps(key), raw)
    return text


def _fuzz_cases(seed: int, per_path: int, marks: float = 1.0):
    """(name, text) for every field of both examples (but only a fraction
    `marks` of the many alike mark coordinates): `per_path` random
    replacements, its deletion and, for numbers, a rescaling."""
    rng = random.Random(seed)
    for name in EXAMPLES:
        base = example(name)
        for path in list(_paths(base))[1:]:
            if "marks" in path and len(path) > 4 and rng.random() > marks:
                continue
            node = base
            for key in path:
                node = node[key]
            values = rng.sample(MUTATIONS, per_path) + [DELETE]
            if isinstance(node, (int, float)) and not isinstance(node, bool):
                values.append(("scale", rng.choice([1.01, 0.5, -1.0, 1e6, 1e-6])))
            for value in values:
                yield f"{name}:{path}={value!r:.30}", _mutated(base, path, value)


def _solve_quietly(project, **kwargs):
    """solve() with every RuntimeWarning an error: none may reach the user."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        return core.solve(project, **kwargs)


def test_fuzzed_examples_are_solved_or_refused_never_crash():
    """Every mutation: a TrapezeError or a Project; a sample of the Projects
    is solved: a Result with finite numbers or a TrapezeError, and no
    RuntimeWarning. Deterministic (fixed seeds)."""
    parsed, refusals = [], 0
    for name, text in _fuzz_cases(seed=9, per_path=2, marks=0.3):
        try:
            parsed.append((name, core.parse_project_text(text, source=name)))
        except TrapezeError as e:
            refusals += 1
            assert "\n" not in str(e), (name, str(e))
    assert refusals > 500 and len(parsed) > 100  # the mutations reach both outcomes
    rng = random.Random(3)
    solved = 0
    for name, project in rng.sample(parsed, 16):
        try:
            result = _solve_quietly(project, refine=rng.random() < 0.7)
        except TrapezeError:
            continue
        solved += 1
        data = core.result_to_dict(result)  # raises on a NaN or infinity
        back = core.result_from_dict(json.loads(json.dumps(data, allow_nan=False)))
        for ph in back.photos.values():
            assert np.allclose(ph.R @ ph.R.T, np.eye(3), atol=1e-9), name
    assert solved > 5


def _result_paths():
    project = core.load_project(EXAMPLES["synthetic"])
    data = core.result_to_dict(core.solve(project, uncertainty=True))
    return data, list(_paths(data))[1:]


def test_fuzzed_results_are_read_or_refused_never_crash():
    """result_from_dict on every field of a real result replaced by wrong
    types and values: a Result whose numbers are usable, or a TrapezeError."""
    data, paths = _result_paths()
    rng = random.Random(5)
    accepted = refusals = 0
    for path in rng.sample(paths, 120):
        for value in rng.sample(MUTATIONS, 3) + [DELETE]:
            text = _mutated(data, path, value)
            try:
                result = core.result_from_text(text, source="r.json")
            except TrapezeError as e:
                refusals += 1
                assert "\n" not in str(e) and str(e).startswith("r.json: "), str(e)
                continue
            accepted += 1
            for ph in result.photos.values():
                assert ph.K.shape == (3, 3) and np.all(np.isfinite(ph.K)) and ph.K[0, 0] > 0
                assert np.allclose(ph.R @ ph.R.T, np.eye(3), atol=1e-6) and np.linalg.det(ph.R) > 0
                assert ph.t.shape == (3,) and np.all(np.isfinite(ph.t))
    assert refusals > 100 and accepted > 10


@pytest.mark.parametrize(
    "change, where",
    [
        (lambda d: d["photos"]["left"]["t"].__setitem__(0, "@@NAN@@"), "photos['left'].t"),
        (lambda d: d["photos"]["left"].__setitem__("R", [[1, 0, 0], [0, 1, 0], [0, 0, -1]]), "photos['left'].R: is not a rotation"),
        (lambda d: d["photos"]["left"].__setitem__("R", [[1.1, 0, 0], [0, 1, 0], [0, 0, 1]]), "photos['left'].R: is not a rotation"),
        (lambda d: d["photos"]["left"].__setitem__("K", [[500, 0, 320], [0, 500, 240]]), "photos['left'].K"),
        (lambda d: d["photos"]["left"]["K"][2].__setitem__(2, 0.0), "photos['left'].K: is not a camera matrix"),
        (lambda d: d["photos"]["left"]["K"][0].__setitem__(0, -500.0), "photos['left'].K: the focal lengths"),
        (lambda d: d["shapes"]["long"]["corners"].pop("111"), "shapes['long'].corners.111"),
        (lambda d: d.pop("format"), "format: it is missing"),
    ],
)
def test_a_malformed_result_names_the_field(change, where):
    data, _ = _result_paths()
    change(data)
    text = json.dumps(data)
    for key, raw in PLACEHOLDERS.items():
        text = text.replace(json.dumps(key), raw)
    with pytest.raises(TrapezeError) as exc:
        core.result_from_text(text, source="r.json")
    assert where in str(exc.value)


# --------------------------------------------------------------------------- no numpy warnings


def _one_photo(shapes, size=(1000, 800), camera=None) -> dict:
    return {
        "format": "trapeze.project",
        "version": 1,
        "photos": [{"id": "p", "size": list(size), "camera": "c"}],
        "cameras": [camera or {"id": "c", "principal_point": "center"}],
        "shapes": shapes,
    }


def _scaled_to_the_largest_photo() -> dict:
    """The synthetic example on photos of 2^31 - 1 pixels, marks scaled alike:
    the largest coordinates a valid project has (a 400-digit size once made
    the collinearity checks overflow, 26 warnings before a wrong refusal)."""
    d = example()
    f = (2**31 - 1) / 640
    for p in d["photos"]:
        p["size"] = [2**31 - 1, 2**31 - 1]
    for s in d["shapes"]:
        for m in s["marks"].values():
            for lab, (u, v) in m.items():
                m[lab] = [u * f, v * f]
    return d


_AFFINE_BOX = {  # every parallel edge parallel in the image: vanishing points at infinity
    f"{i}{j}{k}": [400.0 + 200 * i - 120 * j, 500.0 + 50 * i + 60 * j - 200 * k]
    for i in (0, 1) for j in (0, 1) for k in (0, 1)
}
_FRONTO_RECT = [[100.0, 100.0], [500.0, 100.0], [100.0, 400.0], [500.0, 400.0]]
RIGHT = {"ab": 90, "bc": 90, "ca": 90}

DEGENERATE = {
    "fronto-parallel rectangle": _one_photo(
        [{"id": "r", "kind": "trapezium", "known": {"r": 1, "angle_deg": 90}, "marks": {"p": _FRONTO_RECT}}]
    ),
    "affine box": _one_photo([{"id": "b", "kind": "parallelepiped", "known": {"angles_deg": RIGHT}, "marks": {"p": _AFFINE_BOX}}]),
    "affine box, principal point free": _one_photo(
        [{"id": "b", "kind": "parallelepiped", "known": {"angles_deg": RIGHT}, "marks": {"p": _AFFINE_BOX}}], camera={"id": "c"}
    ),
    "tiny box": _one_photo(
        [{"id": "b", "kind": "parallelepiped", "known": {"angles_deg": RIGHT},
          "marks": {"p": {k: [500 + (u - 400) / 40, 400 + (v - 500) / 40] for k, (u, v) in _AFFINE_BOX.items()}}}]
    ),
    "largest photos": _scaled_to_the_largest_photo(),
    # 2^63 px high once raised LinAlgError; the tallest valid photo must not.
    "tallest photos": {
        **example("chessboard"),
        "photos": [{**p, "size": [640, 2**31 - 1]} for p in example("chessboard")["photos"]],
    },
    "skew 5000": {**example(), "cameras": [{**example()["cameras"][0], "skew": 5000}]},
    "focal 1e-10": {**example(), "cameras": [{**example()["cameras"][0], "focal_px": 1e-10}]},
    "aspect 1e12": {**example(), "cameras": [{**example()["cameras"][0], "aspect": 1e12}]},
}


@pytest.mark.parametrize(
    "name, refine",
    [(name, True) for name in ("fronto-parallel rectangle", "affine box", "tiny box", "largest photos", "tallest photos")]
    + [(name, False) for name in DEGENERATE],
)
def test_degenerate_input_gives_no_numpy_warning(name, refine):
    project = core.parse_project(copy.deepcopy(DEGENERATE[name]))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            core.solve(project, refine=refine)
        except TrapezeError:
            pass
    assert [f"{w.filename}:{w.lineno}: {w.message}" for w in caught if issubclass(w.category, RuntimeWarning)] == []


def test_a_closed_stdout_is_one_line_not_a_traceback(project_file):
    # The reading end is closed long before the child has solved (a fresh
    # interpreter and a solve take a tenth of a second at least).
    proc = subprocess.Popen(
        [sys.executable, "-m", "trapeze", "solve", str(project_file), "-q", "--no-refine", "-o", "-"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    proc.stdout.close()
    err = proc.stderr.read()
    assert proc.wait(timeout=120) == 2
    assert err == f"trapeze: error: {project_file}: stdout was closed before the whole result was written: use -o RESULT.json\n"


def test_the_atomic_writer_replaces_only_regular_files(tmp_path):
    if os.path.exists("/dev/null"):
        with pytest.raises(OSError, match="not a regular file"):
            core.write_json_atomic("/dev/null", {"a": 1})
        assert stat.S_ISCHR(os.stat("/dev/null").st_mode)
    with pytest.raises(OSError, match="not a regular file"):
        core.write_json_atomic(str(tmp_path), {"a": 1})
    with pytest.raises(ValueError):  # NaN is not JSON: nothing is created
        core.write_json_atomic(str(tmp_path / "r.json"), {"a": float("nan")})
    assert os.listdir(tmp_path) == []


def test_keys_with_control_characters_are_quoted_printably():
    """Messages and warnings quote the file's keys; a NUL would cut a Blender
    report short and a lone surrogate cannot be printed at all."""
    d = example()
    d["photos"][0]["lens\x00\ud800"] = "50mm"
    warning = [w for w in core.parse_project(d).warnings if w.startswith("photos['left'].lens")]
    assert warning == ["photos['left'].lens\\x00\\ud800: unknown field ignored"]
    d = example()
    d["shapes"][0]["marks"]["left"]["0\x1b1"] = [1.0, 1.0]
    message = refused(d, "is not a corner label")
    assert "0\\x1b1" in message and message.isprintable()


@pytest.mark.parametrize("code, reason", [("EACCES", "no permission to write there"), ("EROFS", "a read-only file system")])
def test_an_unwritable_folder_is_named_before_solving(tmp_path, capsys, monkeypatch, project_file, code, reason):
    """(Simulated: these tests may run as root, whom permissions do not stop.)"""
    import errno
    import tempfile

    def mkstemp(*args, **kwargs):
        raise OSError(getattr(errno, code), os.strerror(getattr(errno, code)))

    calls = []
    monkeypatch.setattr(core, "solve", lambda project, **kw: calls.append(project))
    monkeypatch.setattr(tempfile, "mkstemp", mkstemp)
    out = tmp_path / "r.json"
    code_, _, err = run_main(capsys, "solve", str(project_file), "-o", str(out))
    assert code_ == 2 and calls == []
    assert err == f"trapeze: error: -o {out}: cannot create files in {tmp_path} ({reason}): choose another path\n"
