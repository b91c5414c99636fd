"""Build Trapeze's Blender extension zips (``make extension`` runs this; the install test too).

1. Fetch the scipy wheels (the version pinned in pyproject.toml) into
   ``wheels/`` with pip: CPython 3.11 (Blender 4.2 to 5.0) for Linux x64,
   Windows x64, macOS x64 and arm64, and CPython 3.13 for Linux x64 (Debian's
   Blender 4.3). Blender installs, per machine, only the wheels whose platform
   and Python version match (``_extensions_wheel_filter_for_this_system`` in
   ``bl_pkg/bl_extension_ops.py``), so one Linux zip serves both Pythons.
2. Stage a copy of the source in ``build/extension/trapeze`` whose manifest
   lists those wheels and the platforms (the manifest in git lists none, so it
   stays valid without wheels present).
3. Run Blender's own ``blender_ext.py validate`` and
   ``build --split-platforms``: one zip per platform in ``dist/``.

Only the standard library and pip are used; Blender's tool is found in the
bpy wheel (``bpy.utils.system_resource('SCRIPTS')`` without importing bpy).

    python tests/blender/build_extension.py [--platforms linux-x64,...] [--out dist]
"""

from __future__ import annotations

import argparse
import glob
import os
import re
import shutil
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

#: Blender platform -> [(python version, pip --platform tag, file glob of the wheel)].
WHEEL_SPECS = {
    "linux-x64": [
        ("3.11", "manylinux_2_28_x86_64", "*cp311-cp311-manylinux*x86_64.whl"),
        ("3.13", "manylinux_2_28_x86_64", "*cp313-cp313-manylinux*x86_64.whl"),
    ],
    "windows-x64": [("3.11", "win_amd64", "*cp311-cp311-win_amd64.whl")],
    "macos-x64": [("3.11", "macosx_10_14_x86_64", "*cp311-cp311-macosx_*_x86_64.whl")],
    "macos-arm64": [("3.11", "macosx_12_0_arm64", "*cp311-cp311-macosx_*_arm64.whl")],
}
PLATFORMS = tuple(WHEEL_SPECS)

#: Source folders never copied into the staging tree (the manifest's own
#: ``paths_exclude_pattern`` then filters what is left).
_SKIP = {".git", ".venv", "build", "dist", "wheels", "out", "__pycache__", ".pytest_cache", "trapeze.egg-info"}


def scipy_version() -> str:
    text = open(os.path.join(ROOT, "pyproject.toml"), encoding="utf-8").read()
    m = re.search(r'"scipy==([0-9][^"]*)"', text)
    if not m:
        raise SystemExit("pyproject.toml pins no scipy version (expected \"scipy==X.Y.Z\")")
    return m.group(1)


def blender_ext_script() -> str:
    """Path of Blender's extension tool inside the installed bpy wheel."""
    import importlib.util

    spec = importlib.util.find_spec("bpy")
    if spec is None or not spec.submodule_search_locations:
        raise SystemExit("the bpy wheel is not installed: run `make venv`")
    base = list(spec.submodule_search_locations)[0]
    hits = glob.glob(os.path.join(base, "*", "scripts", "addons_core", "bl_pkg", "cli", "blender_ext.py"))
    if not hits:
        raise SystemExit(f"blender_ext.py not found under {base}")
    return sorted(hits)[-1]


def fetch_wheels(wheels_dir: str, platforms, version: str, python=sys.executable) -> list[str]:
    """Download the missing wheels; return the wheel files for ``platforms``."""
    os.makedirs(wheels_dir, exist_ok=True)
    files = []
    for plat in platforms:
        for pyver, tag, pattern in WHEEL_SPECS[plat]:
            have = sorted(glob.glob(os.path.join(wheels_dir, f"scipy-{version}-" + pattern.lstrip("*"))))
            if not have:
                cmd = [
                    python, "-m", "pip", "download", f"scipy=={version}", "--no-deps", "--only-binary=:all:",
                    "--python-version", pyver, "--implementation", "cp", "--platform", tag,
                    "-d", wheels_dir, "--quiet", "--disable-pip-version-check",
                ]
                subprocess.run(cmd, check=True)
                have = sorted(glob.glob(os.path.join(wheels_dir, f"scipy-{version}-" + pattern.lstrip("*"))))
            if not have:
                raise SystemExit(f"no scipy {version} wheel for Python {pyver} on {tag}")
            files.append(have[-1])
    return files


def manifest_for_build(text: str, wheels: list[str], platforms) -> str:
    """The git manifest plus ``wheels`` and ``platforms`` (top-level keys, so before the first table)."""
    lines = text.splitlines()
    first_table = next(i for i, line in enumerate(lines) if line.strip().startswith("["))
    added = [
        "# Added by build_extension.py for this build only.",
        "platforms = [" + ", ".join(f'"{p}"' for p in platforms) + "]",
        "wheels = [",
        *[f'  "./wheels/{os.path.basename(w)}",' for w in wheels],
        "]",
        "",
    ]
    out = "\n".join(lines[:first_table] + added + lines[first_table:]) + "\n"
    # The staged tree's wheels/ holds exactly the listed wheels: do not exclude it.
    return out.replace('"/wheels/", ', "").replace('"/wheels/",', "")


def stage(stage_dir: str, wheels: list[str], platforms) -> None:
    if os.path.exists(stage_dir):
        shutil.rmtree(stage_dir)

    def ignore(folder, names):
        rel = os.path.relpath(folder, ROOT)
        return [n for n in names if n in _SKIP or (rel == "." and n in {"build", "dist"})]

    shutil.copytree(ROOT, stage_dir, ignore=ignore, symlinks=False)
    os.makedirs(os.path.join(stage_dir, "wheels"))
    for w in wheels:
        shutil.copy2(w, os.path.join(stage_dir, "wheels", os.path.basename(w)))
    src = open(os.path.join(ROOT, "blender_manifest.toml"), encoding="utf-8").read()
    with open(os.path.join(stage_dir, "blender_manifest.toml"), "w", encoding="utf-8") as f:
        f.write(manifest_for_build(src, wheels, platforms))


def run_tool(*args) -> str:
    proc = subprocess.run([sys.executable, blender_ext_script(), *args], capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"blender_ext.py {' '.join(args)} failed:\n{proc.stdout}{proc.stderr}")
    return proc.stdout


def build(out_dir: str, platforms=PLATFORMS, wheels_dir: str | None = None, stage_dir: str | None = None) -> list[str]:
    """Fetch, stage, validate, build; return the zips written."""
    version = scipy_version()
    wheels_dir = wheels_dir or os.path.join(ROOT, "wheels")
    stage_dir = stage_dir or os.path.join(ROOT, "build", "extension", "trapeze")
    wheels = fetch_wheels(wheels_dir, platforms, version)
    # The manifest in git must validate on its own too (no wheels).
    run_tool("validate", ROOT)
    stage(stage_dir, wheels, platforms)
    run_tool("validate", stage_dir)
    os.makedirs(out_dir, exist_ok=True)
    before = set(glob.glob(os.path.join(out_dir, "*.zip")))
    run_tool("build", "--source-dir", stage_dir, "--output-dir", out_dir, "--split-platforms")
    zips = sorted(set(glob.glob(os.path.join(out_dir, "*.zip"))) | before)
    wanted = [z for z in zips if any(z.endswith(f"-{p.replace('-', '_')}.zip") for p in platforms)]
    return wanted


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--platforms", default=",".join(PLATFORMS), help="comma-separated Blender platforms")
    ap.add_argument("--out", default=os.path.join(ROOT, "dist"), help="folder for the zips")
    ap.add_argument("--wheels", default=os.path.join(ROOT, "wheels"), help="folder for the downloaded wheels")
    args = ap.parse_args(argv)
    platforms = [p for p in args.platforms.split(",") if p]
    unknown = [p for p in platforms if p not in WHEEL_SPECS]
    if unknown:
        ap.error(f"unknown platforms {unknown}: use {', '.join(PLATFORMS)}")
    for z in build(args.out, platforms, args.wheels):
        print(f"{os.path.relpath(z)}  {os.path.getsize(z) / 1e6:.1f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
