"""Build Trapeze's Blender extension zips (``make extension`` runs this; the install test too).

1. Fetch the scipy wheels into ``wheels/`` with pip, one scipy per Python
   that Blender bundles (:data:`SCIPY_FOR_PYTHON`): CPython 3.11 (Blender 4.2
   to 5.0) and CPython 3.13 (Blender 5.1 on, and Debian's Blender 4.3), for
   each platform that release line ships on (:data:`WHEEL_SPECS`). Blender
   installs, per machine, only the wheels whose platform and Python version
   match (``_extensions_wheel_filter_for_this_system`` in
   ``bl_pkg/bl_extension_ops.py``, the same rule in 4.2 and 5.3), so one zip
   per platform serves both Pythons.
2. Stage the files git tracks (``git ls-files``: an untracked scene.blend or
   renders/ folder in the clone never goes into a zip) in
   ``build/extension/trapeze``, with a manifest that lists those wheels and
   the platforms (the manifest in git lists none, so it stays valid without
   wheels present).
3. Run Blender's own ``blender_ext.py validate`` and
   ``build --split-platforms``: one zip per platform in ``dist/``.

Only the standard library, git and pip are used; Blender's tool is found in
the bpy wheel (``bpy.utils.system_resource('SCRIPTS')`` without importing bpy).

    python tests/blender/build_extension.py [--platforms linux-x64,...] [--out dist]
"""

from __future__ import annotations

import argparse
import glob
import os
import shutil
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

#: The scipy bundled for each Python that Blender bundles, chosen so that it
#: imports with that Blender's NumPy: 1.15.3 needs numpy >= 1.23.5 (Blender 4.2
#: bundles 1.24.3; 4.5 and 5.0 bundle 1.26.4); 1.17.1 needs numpy >= 1.26.4,
#: < 2.7 (Blender 5.1 on bundles NumPy 2.x). Each wheel's own Requires-Dist says so.
SCIPY_FOR_PYTHON = {"3.11": "1.15.3", "3.13": "1.17.1"}

#: Blender platform -> [(python version, pip --platform tags, file glob of the wheel)].
#: pip does not widen a manylinux tag to older glibc versions (scipy 1.15.3's
#: Linux wheel is manylinux_2_17), so both are named; Blender takes any
#: manylinux wheel of its architecture. Blender 5.0 dropped Intel Macs, so
#: macos-x64 needs no CPython 3.13 wheel.
_LINUX = "manylinux_2_28_x86_64 manylinux_2_17_x86_64"
WHEEL_SPECS = {
    "linux-x64": [
        ("3.11", _LINUX, "*cp311-cp311-manylinux*x86_64.whl"),
        ("3.13", _LINUX, "*cp313-cp313-manylinux*x86_64.whl"),
    ],
    "windows-x64": [
        ("3.11", "win_amd64", "*cp311-cp311-win_amd64.whl"),
        ("3.13", "win_amd64", "*cp313-cp313-win_amd64.whl"),
    ],
    "macos-x64": [("3.11", "macosx_10_14_x86_64", "*cp311-cp311-macosx_*_x86_64.whl")],
    "macos-arm64": [
        ("3.11", "macosx_12_0_arm64", "*cp311-cp311-macosx_*_arm64.whl"),
        ("3.13", "macosx_12_0_arm64", "*cp313-cp313-macosx_*_arm64.whl"),
    ],
}
PLATFORMS = tuple(WHEEL_SPECS)


def scipy_version(python: str) -> str:
    """The scipy version bundled for ``python`` (``"3.11"``)."""
    try:
        return SCIPY_FOR_PYTHON[python]
    except KeyError:
        raise SystemExit(f"no scipy is bundled for Python {python}: add it to SCIPY_FOR_PYTHON") from None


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


def fetch_wheels(wheels_dir: str, platforms, python=sys.executable) -> list[str]:
    """Download the missing wheels; return the wheel files for ``platforms``."""
    os.makedirs(wheels_dir, exist_ok=True)
    files = []
    for plat in platforms:
        for pyver, tags, pattern in WHEEL_SPECS[plat]:
            version = scipy_version(pyver)
            glob_pattern = os.path.join(wheels_dir, f"scipy-{version}-" + pattern.lstrip("*"))
            have = sorted(glob.glob(glob_pattern))
            if not have:
                cmd = [
                    python, "-m", "pip", "download", f"scipy=={version}", "--no-deps", "--only-binary=:all:",
                    "--python-version", pyver, "--implementation", "cp",
                    *[arg for tag in tags.split() for arg in ("--platform", tag)],
                    "-d", wheels_dir, "--quiet", "--disable-pip-version-check",
                ]
                subprocess.run(cmd, check=True)
                have = sorted(glob.glob(glob_pattern))
            if not have:
                raise SystemExit(f"no scipy {version} wheel for Python {pyver} on {tags}")
            files.append(have[-1])
    return files


def tracked_files(root: str = ROOT) -> list[str]:
    """The files git tracks in ``root`` (relative paths) that exist in the working tree."""
    try:
        proc = subprocess.run(["git", "-C", root, "ls-files", "-z", "--cached"], capture_output=True, check=True)
    except (OSError, subprocess.CalledProcessError) as e:
        raise SystemExit(f"the extension is packed from the files git tracks, but `git ls-files` failed in {root}: "
                         f"build it from a git clone ({e})") from None
    names = [n for n in proc.stdout.decode("utf-8").split("\0") if n]
    # A tracked file deleted in the working tree is not packed.
    return [n for n in names if os.path.isfile(os.path.join(root, n))]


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


def stage(stage_dir: str, wheels: list[str], platforms, root: str = ROOT) -> None:
    """Copy the tracked files of ``root`` and ``wheels`` into ``stage_dir``, with the build manifest."""
    if os.path.exists(stage_dir):
        shutil.rmtree(stage_dir)
    for rel in tracked_files(root):
        dst = os.path.join(stage_dir, rel)
        os.makedirs(os.path.dirname(dst), exist_ok=True)
        shutil.copy2(os.path.join(root, rel), dst)
    os.makedirs(os.path.join(stage_dir, "wheels"))
    for w in wheels:
        shutil.copy2(w, os.path.join(stage_dir, "wheels", os.path.basename(w)))
    src = open(os.path.join(root, "blender_manifest.toml"), encoding="utf-8").read()
    with open(os.path.join(stage_dir, "blender_manifest.toml"), "w", encoding="utf-8") as f:
        f.write(manifest_for_build(src, wheels, platforms))


def run_tool(*args) -> str:
    proc = subprocess.run([sys.executable, blender_ext_script(), *args], capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"blender_ext.py {' '.join(args)} failed:\n{proc.stdout}{proc.stderr}")
    return proc.stdout


def build(out_dir: str, platforms=PLATFORMS, wheels_dir: str | None = None, stage_dir: str | None = None) -> list[str]:
    """Fetch, stage, validate, build; return the zips written."""
    wheels_dir = wheels_dir or os.path.join(ROOT, "wheels")
    stage_dir = stage_dir or os.path.join(ROOT, "build", "extension", "trapeze")
    wheels = fetch_wheels(wheels_dir, platforms)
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
