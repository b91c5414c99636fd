"""examples/fspy/house.fspy, the README's fSpy sample: what examples/fspy_example.py writes, and imported and
solved it gives back the camera it was made from (examples/fspy/truth.json) to round-off.

The sample's segments are exact projections of the house's edges and a ground line, and its principal
point mode (Default, the image centre) is where the camera has it, so the solution is the known camera
exactly: the tolerances are round-off (a few 1e-12 here), not noise.
"""

from __future__ import annotations

import importlib.util
import json
import os
import sys

import numpy as np
import pytest

from trapeze import cli, core
from trapeze.core.io import fspy

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FOLDER = os.path.join(REPO, "examples", "fspy")
SAMPLE = os.path.join(FOLDER, "house.fspy")


def _truth() -> dict:
    with open(os.path.join(FOLDER, "truth.json"), encoding="utf-8") as f:
        return json.load(f)


def _script():
    spec = importlib.util.spec_from_file_location("fspy_example", os.path.join(REPO, "examples", "fspy_example.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_sample_is_what_its_script_writes():
    script = _script()
    with open(SAMPLE, "rb") as f:
        committed = fspy.read_fspy(f.read(), SAMPLE)
    made = fspy.read_fspy(script.fspy_bytes(), "made")
    assert committed.state == made.state and committed.image == made.image
    assert _truth() == json.loads(json.dumps(script.truth()))
    with open(os.path.join(REPO, "examples", "house", "images", "photo0.png"), "rb") as f:
        assert committed.image == f.read()  # the house example's photo, as rendered


def _import_and_solve(tmp_path, capsys) -> tuple[str, str]:
    project = tmp_path / "house.json"
    assert cli.main(["import-fspy", SAMPLE, "-o", str(project)]) == 0
    imported = capsys.readouterr().err
    assert sorted(os.listdir(tmp_path)) == ["house.json", "house.png"]
    result = tmp_path / "house.result.json"
    assert cli.main(["solve", str(project), "-o", str(result)]) == 0
    return imported, str(result)


def test_importing_and_solving_the_sample_gives_back_its_camera(tmp_path, capsys):
    truth = _truth()
    imported, result_path = _import_and_solve(tmp_path, capsys)
    assert "fSpy's stored camera: f 640 px, principal point (320, 240) px" in imported
    assert "frame: origin at (241.129, 384.2) px, reference distance 6 m along x" in imported
    result = core.load_result(result_path)
    (photo,) = result.photos.values()
    K, R, t = (np.array(truth[k]) for k in "KRt")
    assert np.allclose(photo.K, K, rtol=0, atol=1e-9 * K[0, 0])
    assert np.allclose(photo.R, R, rtol=0, atol=1e-9)
    assert np.allclose(photo.t, t, rtol=0, atol=1e-9 * np.linalg.norm(t))
    assert sorted(lr.axis for lr in result.lines.values()) == ["x", "y"]


@pytest.mark.blender
@pytest.mark.skipif(importlib.util.find_spec("bpy") is None, reason="trapeze build needs the bpy module")
def test_building_the_imported_sample_says_it_has_no_meshes(tmp_path, capsys):
    """A lines project builds its camera and no mesh: the build summary says that in words (not "0 shapes"
    or "1 cameras"), and the render check says nothing was compared because no mesh is in view (the photo is
    there)."""
    import subprocess

    _import_and_solve(tmp_path, capsys)
    argv = [sys.executable, "-m", "trapeze", "build", "house.json", "-o", "house.blend", "--render", "r"]
    proc = subprocess.run(argv, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert ("house.json -> house.blend: 1 photo, 2 lines sets; built 1 camera and no meshes (no box, trapezium or face "
            "to make one of), RMS ") in proc.stderr
    assert "r/photo.png: the photo beside the render from its camera: no mesh is in view, so nothing was compared" in (
        proc.stderr)
    assert "0 shapes" not in proc.stderr and "1 cameras" not in proc.stderr and "0 %" not in proc.stderr
    assert "warning: photo" not in proc.stderr  # its photo is there (house.png, beside the project)
