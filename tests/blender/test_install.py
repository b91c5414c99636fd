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
import scipy, scipy.optimize
import glob
site = os.path.join({res!r}, "extensions", ".local", "lib", "python%d.%d" % sys.version_info[:2], "site-packages")
out["scipy"] = [scipy.__version__, scipy.__file__, sorted(os.path.basename(p) for p in glob.glob(os.path.join(site, "scipy-*.dist-info")))]
out["core_ok"] = sys.modules[MOD + ".core"].solve is not None
addon_utils.disable(MOD, default_set=True)
out["off"] = registered()
print("JSON" + json.dumps(out))
"""


@pytest.fixture(scope="module")
def linux_zip():
    out = tempfile.mkdtemp(prefix="trapeze-dist-")
    try:
        zips = build_extension.build(out, ["linux-x64"], stage_dir=os.path.join(out, "stage", "trapeze"))
    except (subprocess.CalledProcessError, SystemExit) as e:  # pip could not reach the package index
        pytest.skip(f"could not fetch the scipy wheels to build the zip: {e}")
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
    # the zip's cp311 wheel (not the cp313 one) was unpacked into the extensions' own site-packages
    version = build_extension.scipy_version()
    assert out["scipy"][2] == [f"scipy-{version}.dist-info"]
    assert out["scipy"][0] == version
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
