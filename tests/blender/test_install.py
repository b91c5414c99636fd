"""The built Linux zip installs and enables the way Blender does it, and disabling removes it all.

Builds ``trapeze-<version>-linux_x64.zip`` with build_extension.py (Blender's
own blender_ext.py; scipy wheels from wheels/, fetched with pip when
missing), then in a fresh bpy process with its own user resources:
``extensions.package_install_files(enable_on_install=True)``, checks what is
registered (operators, panels, properties, menus, preferences, the bundled
scipy), disables, and checks that all of it is gone.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile

import pytest

import build_extension

SCRIPT = r"""
import json, os, sys
os.environ["BLENDER_USER_RESOURCES"] = {res!r}
import bpy, addon_utils
MOD = "bl_ext.user_default.trapeze"
# Where Blender unpacks the extensions' wheels. First on the path, made before the install, so
# that the add-on imports the zip's scipy (as in a Blender that has no other), not this
# environment's: the bundled wheel must import with this Blender's NumPy.
site = os.path.join({res!r}, "extensions", ".local", "lib", "python%d.%d" % sys.version_info[:2], "site-packages")
os.makedirs(site)
sys.path.insert(0, site)
out = {{}}
def registered():
    return {{
        "types": sorted(n for n in dir(bpy.types) if n.startswith("TRAPEZE_")),
        "scene_prop": hasattr(bpy.types.Scene, "trapeze"),
        "object_prop": hasattr(bpy.types.Object, "trapeze"),
        "ops": sorted(n for n in dir(bpy.ops.trapeze)),
        "ops_ok": [n for n in ("solve", "mark", "import_project") if _op_ok(n)],
        "import_menu": any(getattr(f, "__module__", "").startswith(MOD) for f in bpy.types.TOPBAR_MT_file_import._dyn_ui_initialize()),
        "export_menu": any(getattr(f, "__module__", "").startswith(MOD) for f in bpy.types.TOPBAR_MT_file_export._dyn_ui_initialize()),
        "prefs": MOD in bpy.context.preferences.addons,
        "modules": sorted(m for m in sys.modules if m.startswith(MOD)),
    }}
def _op_ok(name):
    try:
        getattr(bpy.ops.trapeze, name).get_rna_type()
        return True
    except (KeyError, AttributeError):
        return False
r = bpy.ops.extensions.package_install_files(filepath={zip!r}, repo="user_default", enable_on_install=True)
out["install"] = sorted(r)
out["on"] = registered()
import scipy, scipy.optimize, numpy
import glob
out["scipy"] = [scipy.__version__, scipy.__file__, sorted(os.path.basename(p) for p in glob.glob(os.path.join(site, "scipy-*.dist-info")))]
out["scipy_in_site"] = os.path.realpath(scipy.__file__).startswith(os.path.realpath(site) + os.sep)
out["numpy"] = numpy.__version__
out["core_ok"] = sys.modules[MOD + ".core"].solve is not None
addon_utils.disable(MOD, default_set=True)
out["off"] = registered()
print("JSON" + json.dumps(out))
"""


@pytest.fixture(scope="module")
def linux_zip():
    out = tempfile.mkdtemp(prefix="trapeze-dist-")
    try:
        build_extension.fetch_wheels(os.path.join(build_extension.ROOT, "wheels"), ["linux-x64"])
    except subprocess.CalledProcessError as e:  # pip could not reach the package index
        pytest.skip(f"could not fetch the scipy wheels to build the zip: {e}")
    # Past the download, a SystemExit is Blender's validate/build refusing the
    # extension: that is a broken extension, so it fails the test.
    try:
        zips = build_extension.build(out, ["linux-x64"], stage_dir=os.path.join(out, "stage", "trapeze"))
    except SystemExit as e:
        pytest.fail(f"building the extension zip failed: {e}")
    assert len(zips) == 1 and zips[0].endswith("-linux_x64.zip")
    return zips[0]


def test_install_enable_disable(ext, linux_zip, tmp_path):
    res = str(tmp_path / "res")
    code = SCRIPT.format(res=res, zip=linux_zip)
    env = {k: v for k, v in os.environ.items() if k != "BLENDER_USER_RESOURCES"}
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    out = json.loads(next(x for x in proc.stdout.splitlines() if x.startswith("JSON"))[4:])
    assert out["install"] == ["FINISHED"]
    on, off = out["on"], out["off"]
    assert {"TRAPEZE_OT_solve", "TRAPEZE_OT_mark", "TRAPEZE_PT_photos", "TRAPEZE_PT_solve", "TRAPEZE_UL_photos"} <= set(on["types"])
    assert on["scene_prop"] and on["object_prop"] and on["prefs"]
    assert on["ops_ok"] == ["solve", "mark", "import_project"]
    assert on["import_menu"] and on["export_menu"]
    assert out["core_ok"]
    # the zip's wheel for this Python (not the other one) was unpacked into the extensions' own site-packages
    version = build_extension.scipy_version("%d.%d" % sys.version_info[:2])
    assert out["scipy"][2] == [f"scipy-{version}.dist-info"]
    assert out["scipy"][0] == version
    assert out["scipy_in_site"], out["scipy"][1]  # the extension's scipy, imported with this Blender's numpy
    # disabled: nothing of ours is left registered
    assert off["types"] == []
    assert not off["scene_prop"] and not off["object_prop"] and not off["prefs"]
    assert off["ops_ok"] == []
    assert not off["import_menu"] and not off["export_menu"]


def test_manifest_in_git_validates_without_wheels():
    text = open(os.path.join(build_extension.ROOT, "blender_manifest.toml"), encoding="utf-8").read()
    assert "wheels" not in [line.split("=")[0].strip() for line in text.splitlines()]
    build_extension.run_tool("validate", build_extension.ROOT)


def test_build_manifest_lists_every_wheel():
    wheels = [f"/w/scipy-1.17.1-cp311-cp311-{t}.whl" for t in ("win_amd64", "macosx_12_0_arm64")]
    text = open(os.path.join(build_extension.ROOT, "blender_manifest.toml"), encoding="utf-8").read()
    out = build_extension.manifest_for_build(text, wheels, ["windows-x64", "macos-arm64"])
    import tomllib

    data = tomllib.loads(out)
    assert data["wheels"] == [f"./wheels/{os.path.basename(w)}" for w in wheels]
    assert data["platforms"] == ["windows-x64", "macos-arm64"]
    assert "/wheels/" not in data["build"]["paths_exclude_pattern"]
    assert data["permissions"]["files"]
    assert "write" in data["permissions"]["files"]  # results, built scenes, baked textures: not read only


def test_zip_holds_only_tracked_files(linux_zip):
    """Every file in the zip is a file git tracks, or a listed wheel, or the build manifest."""
    import zipfile

    tracked = set(build_extension.tracked_files())
    with zipfile.ZipFile(linux_zip) as z:
        names = [n for n in z.namelist() if not n.endswith("/")]
    wheels = [n for n in names if n.startswith("wheels/")]
    version = {build_extension.scipy_version(py) for py in build_extension.SCIPY_FOR_PYTHON}
    assert sorted(n.split("-")[1] for n in wheels) == sorted(version)
    assert set(names) - set(wheels) - tracked == set()
    assert "blender_manifest.toml" in names and "__init__.py" in names


@pytest.mark.nobpy
def test_stage_copies_tracked_files_only(tmp_path):
    """The README's `trapeze build ... -o scene.blend --render renders/` leaves untracked files in
    the clone: staging (what `make extension` zips) takes what git tracks, nothing else."""
    repo = tmp_path / "repo"
    (repo / "core").mkdir(parents=True)
    tracked = {"blender_manifest.toml": open(os.path.join(build_extension.ROOT, "blender_manifest.toml")).read(),
               "__init__.py": "def register():\n    pass\n", "core/solver.py": "X = 1\n"}
    for rel, text in tracked.items():
        (repo / rel).write_text(text)
    (repo / "scene.blend").write_bytes(b"BLENDER")
    (repo / "renders").mkdir()
    (repo / "renders" / "left.png").write_bytes(b"PNG")
    (repo / "core" / "scratch.py").write_text("untracked\n")
    subprocess.run(["git", "init", "-q", str(repo)], check=True)
    subprocess.run(["git", "-C", str(repo), "add", *tracked], check=True)
    stage = tmp_path / "stage"
    build_extension.stage(str(stage), [], ["linux-x64"], root=str(repo))
    staged = {os.path.relpath(os.path.join(d, f), stage) for d, _, fs in os.walk(stage) for f in fs}
    assert staged == set(tracked)
    assert (stage / "core" / "solver.py").read_text() == "X = 1\n"
