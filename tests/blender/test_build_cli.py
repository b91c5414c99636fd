"""`trapeze build` and the Blender-install script: success, progress, side-by-side renders, bad input.

Refusals are checked in-process through ``cli.main`` (they happen before bpy
is imported: marked ``nobpy``); the success paths run the real entry points
in fresh processes (``python -m trapeze build``, ``examples/blender_build.py``
with the bpy module standing in for Blender), since a build registers the
add-on in the process that runs it. The built .blend is then opened in
another fresh process and checked against the example's truth.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from trapeze import cli

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
EXAMPLE = os.path.join(REPO, "examples", "synthetic")
SENTINEL = b"an older scene, kept byte for byte"


@pytest.fixture
def example(tmp_path):
    """A copy of the shipped synthetic example (project, images, truth) in a user's folder."""
    dest = tmp_path / "proj"
    shutil.copytree(EXAMPLE, dest)
    return dest


def _env():
    env = dict(os.environ)
    env.pop("BLENDER_USER_RESOURCES", None)  # the command makes its own temporary one
    return env


def _refused(capsys, argv):
    code = cli.main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    return code, err


# --------------------------------------------------------------------------- refusals (no bpy)


@pytest.mark.nobpy
@pytest.mark.parametrize(
    "args,needle",
    [
        (["-o", "{d}/scene.txt"], "not a .blend file name"),
        (["-o", "{d}/missing/scene.blend"], "does not exist"),
        (["-o", "{d}"], "not a .blend"),
        (["-o", "{d}/scene.blend", "--render", "{d}/proj/project.json"], "is a file, not a folder"),
        (["-o", "{d}/scene.blend", "--bake-size", "4"], "--bake-size 4"),
    ],
)
def test_bad_command_lines_are_refused_in_one_line(example, capsys, args, needle):
    d = str(example.parent)
    argv = ["build", str(example / "project.json")] + [a.format(d=d) for a in args]
    code, err = _refused(capsys, argv)
    assert code == cli.EXIT_REFUSED and len(err) == 1 and err[0].startswith("trapeze: error:") and needle in err[0]
    assert not any(f.endswith(".blend") for f in os.listdir(d))


@pytest.mark.nobpy
@pytest.mark.parametrize(
    "content,needle",
    [
        (None, "no such file"),
        ("{not json", "not valid JSON"),
        ('{"format": "something.else", "version": 1}', "trapeze.project"),
    ],
)
def test_bad_projects_are_refused_before_blender_starts(tmp_path, capsys, content, needle):
    project = tmp_path / "p.json"
    if content is not None:
        project.write_text(content)
    out = tmp_path / "scene.blend"
    out.write_bytes(SENTINEL)
    code, err = _refused(capsys, ["build", str(project), "-o", str(out)])
    assert code == cli.EXIT_REFUSED and len(err) == 1 and needle in err[0] and str(project) in err[0]
    assert out.read_bytes() == SENTINEL


@pytest.mark.nobpy
@pytest.mark.parametrize("what", ["folder", "link to a folder", "link to a device"])
def test_outputs_that_cannot_take_a_scene_are_refused_as_by_solve(example, tmp_path, capsys, what):
    """-o is checked by the same rule as `trapeze solve -o` (through a link, on its target)."""
    out = tmp_path / "scene.blend"
    if what == "folder":
        out.mkdir()
    else:
        out.symlink_to(tmp_path / "proj" if what == "link to a folder" else os.devnull)
    code, err = _refused(capsys, ["build", str(example / "project.json"), "-o", str(out)])
    assert code == cli.EXIT_REFUSED and len(err) == 1 and err[0].startswith(f"trapeze: error: -o {out}")
    assert ("is a folder" if "folder" in what else "is not a regular file") in err[0]
    assert ("a link to" in err[0]) == what.startswith("link")
    assert out.is_dir() if what == "folder" else out.is_symlink()
    assert sorted(os.listdir(tmp_path)) == ["proj", "scene.blend"]


def test_a_scene_saved_through_a_link_goes_to_its_target(bscene, ext, tmp_path):
    """As `trapeze solve` writes a result: the link stays, its target gets the file."""
    import importlib

    target, link = tmp_path / "real.blend", tmp_path / "scene.blend"
    target.write_bytes(SENTINEL)
    link.symlink_to(target)
    importlib.import_module(f"{ext.__name__}.addon.batch").save_blend_atomic(str(link))
    assert link.is_symlink() and os.readlink(link) == str(target)
    assert target.read_bytes() != SENTINEL and target.read_bytes()[:4] in (b"BLEN", b"\x28\xb5\x2f\xfd")
    assert sorted(os.listdir(tmp_path)) == ["real.blend", "scene.blend"]


@pytest.mark.nobpy
def test_without_bpy_the_refusal_says_how_to_run_it(example, capsys, monkeypatch):
    monkeypatch.setattr(cli.build, "import_bpy", lambda: None)
    code, err = _refused(capsys, ["build", str(example / "project.json"), "-o", str(example / "s.blend")])
    assert code == cli.EXIT_REFUSED and len(err) == 1
    assert "pip install bpy==5.0.1" in err[0] and "blender --background --python-expr" in err[0]


@pytest.mark.nobpy
def test_blender_main_reads_the_arguments_after_the_double_dash(monkeypatch):
    seen = []
    monkeypatch.setattr(cli, "main", lambda argv: seen.append(argv) or 0)
    monkeypatch.setattr(sys, "argv", ["blender", "--background", "--python-expr", "x", "--", "P.json", "-o", "S.blend"])
    assert cli.blender_main() == 0 and seen[-1] == ["build", "P.json", "-o", "S.blend"]
    assert cli.blender_main(["solve", "P.json"]) == 0 and seen[-1] == ["solve", "P.json"]


# --------------------------------------------------------------------------- the real thing


def _check_blend(blend: str, truth_path: str) -> dict:
    """Open a built .blend in a fresh bpy process; what it holds, as plain data."""
    code = f"""
import json, os, sys, tempfile
os.environ["BLENDER_USER_RESOURCES"] = tempfile.mkdtemp()
import bpy
bpy.ops.wm.open_mainfile(filepath={blend!r})
coll = bpy.data.collections["Trapeze"]
out = {{"objects": {{}}, "images_ok": [], "scene_children": [c.name for c in bpy.context.scene.collection.children]}}
for ob in coll.objects:
    d = {{"type": ob.type}}
    if ob.type == "MESH":
        d["verts"] = [list(v.co) for v in ob.data.vertices]
        d["materials"] = [m.name for m in ob.data.materials]
        d["tex_coord_objects"] = sorted({{n.object.name for m in ob.data.materials for n in m.node_tree.nodes
                                         if n.type == "TEX_COORD" and n.object}})
    else:
        d["location"] = list(ob.matrix_world.translation)
        bg = ob.data.background_images
        d["background"] = bpy.path.abspath(bg[0].image.filepath) if len(bg) and bg[0].image else None
    out["objects"][ob.name] = d
out["images_ok"] = sorted(os.path.isfile(bpy.path.abspath(i.filepath)) for i in bpy.data.images if i.source == "FILE")
print("JSON" + json.dumps(out))
"""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=_env(), timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(next(x for x in proc.stdout.splitlines() if x.startswith("JSON"))[4:])


def test_trapeze_build_writes_the_scene_and_side_by_side_renders(ext, example, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    blend = out / "scene.blend"
    blend.write_bytes(SENTINEL)  # replaced, whole, at the end
    proc = subprocess.run(
        [sys.executable, "-m", "trapeze", "build", str(example / "project.json"), "-o", str(blend),
         "--render", str(out / "renders")],
        capture_output=True, text=True, env=_env(), cwd=str(tmp_path), timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    err = proc.stderr
    for stage in ("solving", "cameras: photo 3 of 3 (right)", "shapes: shape 2 of 2 (tall)", "saving",
                  "rendering: photo 1 of 3 (left)"):
        assert f"trapeze: {stage}" in err
    assert "error" not in err.lower() and proc.stdout.strip() == ""
    assert sorted(os.listdir(out)) == ["renders", "scene.blend"]  # no temporary file left
    assert blend.read_bytes()[:7] == b"BLENDER" or blend.read_bytes()[:4] == b"\x28\xb5\x2f\xfd"  # plain or zstd
    # the side-by-side PNGs: photo | render, and their fit on stderr
    from PIL import Image

    for pid in ("left", "front", "right"):
        im = Image.open(out / "renders" / f"{pid}.png")
        assert im.size == (2 * 640 + 4, 480)
        line = next(x for x in err.splitlines() if f"renders/{pid}.png" in x)
        mad = float(line.split("render vs photo ")[1].split("/255")[0])
        assert mad < 3.0, line
    # a fresh Blender reads the scene back: the collection, the cameras where the truth has them
    truth = json.load(open(example / "truth.json"))
    seen = _check_blend(str(blend), str(example / "truth.json"))
    assert seen["scene_children"] == ["Trapeze"]
    obs = seen["objects"]
    assert sorted(obs) == ["front", "left", "long", "right", "tall"]
    for pid, t in truth["photos"].items():
        C = -np.array(t["R"]).T @ np.array(t["t"])
        assert np.linalg.norm(np.array(obs[pid]["location"]) - C) < 0.02 * np.linalg.norm(C)  # 0.3 px marks
        assert os.path.samefile(obs[pid]["background"], example / "images" / f"{pid}.png")
        assert pid in obs["long"]["tex_coord_objects"] or pid in obs["tall"]["tex_coord_objects"]
    for sid in ("long", "tall"):
        true = truth["shapes"][sid]["corners"]
        got = np.array(obs[sid]["verts"])
        for lab, X in true.items():
            i, j, k = map(int, lab)
            assert np.linalg.norm(got[i + 2 * j + 4 * k] - np.array(X)) < 0.01
    assert all(seen["images_ok"])


def test_a_project_that_fails_to_solve_writes_nothing(ext, example, tmp_path):
    """Refused after Blender started (the solve fails): exit 2, one line, the old .blend untouched."""
    doc = json.load(open(example / "project.json"))
    for s in doc["shapes"]:
        s["known"] = {"angles_deg": {}, "lengths": {}, "ratios": {}}
    doc["photos"] = doc["photos"][:1]
    for s in doc["shapes"]:
        s["marks"] = {k: v for k, v in s["marks"].items() if k == doc["photos"][0]["id"]}
    doc["cameras"][0]["principal_point"] = None
    (example / "bad.json").write_text(json.dumps(doc))
    blend = tmp_path / "scene.blend"
    blend.write_bytes(SENTINEL)
    proc = subprocess.run([sys.executable, "-m", "trapeze", "build", str(example / "bad.json"), "-o", str(blend)],
                          capture_output=True, text=True, env=_env(), timeout=300)
    assert proc.returncode == 2, proc.stderr[-2000:]
    errors = [x for x in proc.stderr.splitlines() if "error" in x.lower()]
    assert len(errors) == 1 and errors[0].startswith("trapeze: error:") and "Traceback" not in proc.stderr
    assert blend.read_bytes() == SENTINEL and sorted(os.listdir(tmp_path)) == ["proj", "scene.blend"]


def test_the_blender_script_shares_the_code_path(ext, example, tmp_path):
    """examples/blender_build.py (what `blender --background --python` runs), here under the bpy module."""
    blend = tmp_path / "s.blend"
    proc = subprocess.run([sys.executable, os.path.join(REPO, "examples", "blender_build.py"), "--",
                           str(example / "project.json"), "-o", str(blend), "--bake", "--bake-size", "256"],
                          capture_output=True, text=True, env=_env(), cwd=str(tmp_path), timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "trapeze: baking: shape 2 of 2 (tall)" in proc.stderr
    seen = _check_blend(str(blend), str(example / "truth.json"))
    assert seen["objects"]["long"]["materials"] == ["Trapeze Baked long"]
