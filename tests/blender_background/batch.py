#!/usr/bin/env python3
"""The add-on from the command line, as a user with a Blender install runs it.

    tools/blender_tier.py batch tests/blender_background/batch.py --zip build

Runs inside the Debian 13 root with its own ``python3`` (standard library
only), not inside Blender: every step below is a separate Blender process
started with a user's command line, so state passes between steps only
through files (the installed extension and its enabled state in the user
preferences, the .blend files), exactly as on a user's machine. Every step's
command and output go to stdout (the host keeps them in
``out/blender/logs/batch-batch.log`` and fails the run on any error line).

Input: the rendered synthetic project of ``render.py`` (``OUT/synthetic``:
``project.json``, ``images/``, ``truth.json``; three photos, landscape,
portrait and non-square pixels, two boxes and a trapezium) and, when the
checkout has it, the shipped example (``examples/synthetic/``, issue 4).
Each is copied to ``OUT/batch/<name>/project/``, the user's folder, and goes
through steps 2 to 4 (step 1 once).

1. ``blender --command extension install-file -r user_default -e ZIP``:
   Blender's own command line installs and enables the zip (Python 3.13,
   the bundled cp313 scipy), for every later Blender.
2. ``blender --background --python-expr "import bpy; bpy.ops.trapeze.import_project(...);
   bpy.ops.trapeze.solve(); bpy.ops.wm.save_as_mainfile(...)"``: import, solve, save.
3. A fresh Blender reopens the saved file and checks it against the truth
   (``check_scene.py solved``: data, result, cameras through
   ``world_to_camera_view``), then exports the project and compares it with
   the imported one.
4. Build (issue 4): the command lines the README's "Building the scene"
   section documents (``blender --background --python SCRIPT -- PROJECT.json
   -o SCENE.blend``, ``--python-expr``), run as written with this project's
   paths put in; a fresh Blender checks the built file (``check_scene.py
   built``); with ``--render`` the side-by-side PNGs must be written and the
   build's own "render vs photo" differences be under 3/255 (issue 4's
   criterion, here in Blender 4.3); the same command on a broken project must exit 2 with one
   ``error:`` line and leave no .blend. Until the README documents such a
   command and the add-on has ``trapeze.build_scene``, these steps are
   skipped with a ``TRAPEZE-SKIP:`` line saying why.

Prints ``TRAPEZE-BATCH: PASS`` when every step that ran passed.
"""

from __future__ import annotations

import argparse
import os
import re
import shlex
import shutil
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(os.path.dirname(HERE))
CHECK = os.path.join(HERE, "check_scene.py")
PREFIX = "TRAPEZE-BATCH:"
SKIP = "TRAPEZE-SKIP:"


class Failure(Exception):
    pass


def say(msg: str) -> None:
    print(f"batch: {msg}", flush=True)


def run(name: str, cmd: list[str], expect_rc: int = 0, marker: str | None = None,
        timeout: float = 900, cwd: str | None = None) -> subprocess.CompletedProcess:
    """One user command; its output is printed; fail unless it exits ``expect_rc``
    (and prints ``marker``, for our check scripts)."""
    say(f"--- {name}")
    print("$ " + shlex.join(cmd), flush=True)
    t0 = time.monotonic()
    proc = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                          timeout=timeout, cwd=cwd)
    took = time.monotonic() - t0
    if proc.stdout:
        print(proc.stdout.rstrip("\n"), flush=True)
    if proc.stderr:
        print("[stderr]\n" + proc.stderr.rstrip("\n"), flush=True)
    say(f"{name}: exit {proc.returncode} ({took:.1f} s)")
    if proc.returncode != expect_rc:
        raise Failure(f"{name}: exit status {proc.returncode}, expected {expect_rc}")
    if marker and marker not in proc.stdout:
        raise Failure(f"{name}: no {marker!r} line")
    return proc


def check_step(name: str, blend: str, what: str, args: argparse.Namespace, *extra: str) -> None:
    run(name, ["blender", "--background", blend, "--python-exit-code", "1", "--python", CHECK, "--",
               what, "--truth", args.truth, "--project", args.project, *extra], marker="TRAPEZE-BG: PASS")


# -- the README's build command lines -------------------------------------------------

def readme_section(text: str, title: str) -> str:
    m = re.search(rf"^##+ *{re.escape(title)}.*?$(.*?)(?=^## |\Z)", text, re.M | re.S | re.I)
    return m.group(1) if m else ""


def documented_build_commands(readme: str) -> list[str]:
    """The ``blender --background`` command lines of the README's "Building the
    scene" section (code lines; a trailing backslash continues a line)."""
    section = readme_section(readme, "Building the scene")
    lines, out, cur = section.splitlines(), [], ""
    for raw in lines:
        line = raw.strip()
        if line.startswith("$ "):
            line = line[2:]
        if cur:
            cur += " " + line.rstrip("\\").strip()
            if not line.endswith("\\"):
                out.append(cur)
                cur = ""
            continue
        line = line.strip("`")
        if re.match(r"blender\b.*--background", line) or re.match(r"blender\b.*\s-b\s", line):
            if line.endswith("\\"):
                cur = line.rstrip("\\").strip()
            else:
                out.append(line)
    return [c.split("  #")[0].strip() for c in out]


def fill_in(command: str, project: str, blend: str, render_dir: str | None) -> list[str] | None:
    """The documented command with this run's files: the first ``*.json``
    argument becomes ``project``, the one after ``-o`` ``blend``, the one
    after ``--render`` ``render_dir`` (dropped when None); a relative script
    path is taken from the repository (where a user's checkout has it)."""
    argv = shlex.split(command)
    out, i, seen_json = [], 0, False
    while i < len(argv):
        a = argv[i]
        if a in ("-o", "--output") and i + 1 < len(argv):
            out += [a, blend]
            i += 2
            continue
        if a == "--render" and i + 1 < len(argv):
            if render_dir is not None:
                out += [a, render_dir]
            i += 2
            continue
        if a.endswith(".json") and not seen_json and not a.startswith("-"):
            out.append(project)
            seen_json = True
            i += 1
            continue
        if i > 0 and argv[i - 1] == "--python" and not os.path.isabs(a):
            a = os.path.join(REPO, a)
        if "PROJECT.json" in a or "SCENE.blend" in a:  # placeholders, e.g. inside a --python-expr
            a = a.replace("PROJECT.json", project).replace("SCENE.blend", blend)
            seen_json = True
        out.append(a)
        i += 1
    if not seen_json or blend not in " ".join(out):
        return None
    return out


def build_steps(args: argparse.Namespace, work: str, name: str) -> None:
    readme_path = args.readme or os.path.join(REPO, "README.md")
    readme = open(readme_path, encoding="utf-8").read() if os.path.isfile(readme_path) else ""
    commands = documented_build_commands(readme)
    if not commands:
        print(f"{SKIP} build ({name}): README.md documents no `blender --background ... -- PROJECT.json -o SCENE.blend`"
              " command line in a 'Building the scene' section yet (issue 4)", flush=True)
        return
    probe = run("does the add-on have trapeze.build_scene?",
                ["blender", "--background", "--python-expr",
                 "import bpy; print('BUILD-OPERATOR', 'build_scene' in dir(bpy.ops.trapeze))"])
    if "BUILD-OPERATOR True" not in probe.stdout:
        print(f"{SKIP} build ({name}): the installed add-on has no trapeze.build_scene operator yet (issue 4)", flush=True)
        return
    for n, command in enumerate(commands, 1):
        blend = os.path.join(work, f"built-{n}.blend")
        render_dir = os.path.join(work, f"renders-{n}")
        argv = fill_in(command, args.project, blend, render_dir)
        if argv is None:
            say(f"README build command {n} names no PROJECT.json and -o SCENE.blend: not run: {command}")
            continue
        say(f"README command {n}: {command}")
        proc = run(f"{name}: build {n} (README)", argv)
        # The build's own render check (issue 4: under 3/255 over the meshes), here in Blender 4.3.
        mads = [float(m) for m in re.findall(r"render vs photo ([0-9.]+)/255", proc.stdout + proc.stderr)]
        if any(m >= 3.0 for m in mads):
            raise Failure(f"build {n}: render vs photo {max(mads):.2f}/255, not under 3/255")
        if not os.path.isfile(blend):
            raise Failure(f"build {n}: no {blend} written")
        if "--render" in argv:
            pngs = sorted(f for f in os.listdir(render_dir) if f.endswith(".png")) if os.path.isdir(render_dir) else []
            if not pngs:
                raise Failure(f"build {n}: --render {render_dir} wrote no PNG")
            say(f"build {n}: side-by-side renders {', '.join(pngs)}")
        check_step(f"{name}: check build {n} (fresh Blender)", blend, "built", args)
    # Bad input: the first command on a broken project exits 2 with one clear line.
    broken = os.path.join(work, "broken.json")
    with open(broken, "w") as f:
        f.write('{"format": "trapeze.project", "version": 1, "photos": [')
    blend = os.path.join(work, "broken.blend")
    argv = fill_in(commands[0], broken, blend, None)
    if argv is not None:
        proc = run(f"{name}: build a broken project (README command 1)", argv, expect_rc=2)
        errors = [ln for ln in (proc.stderr + proc.stdout).splitlines() if "error:" in ln.lower()]
        if len(errors) != 1:
            raise Failure(f"a broken project gave {len(errors)} 'error:' lines, not one: {errors}")
        if os.path.exists(blend):
            raise Failure(f"a broken project left {blend}")
        say(f"broken project refused: {errors[0].strip()}")


# -- main ---------------------------------------------------------------------------

def projects(args: argparse.Namespace) -> list[tuple[str, str]]:
    """(name, folder) of each synthetic project to run: render.py's, and the
    shipped example when the checkout has one with its truth."""
    found = [("synthetic", os.path.join(args.out, "synthetic"))]
    example = os.path.join(REPO, "examples", "synthetic")
    if all(os.path.exists(os.path.join(example, f)) for f in ("project.json", "truth.json", "images")):
        found.append(("example", example))
    else:
        print(f"{SKIP} example: no examples/synthetic/ with project.json, truth.json and images/ yet (issue 4)",
              flush=True)
    return found


def one_project(name: str, source: str, args: argparse.Namespace) -> None:
    """Import, solve, save, reopen + check + export, build: one project."""
    for f in ("project.json", "truth.json", "images"):
        if not os.path.exists(os.path.join(source, f)):
            raise Failure(f"no {source}/{f}: run tests/blender_background/render.py first "
                          "(tools/blender_tier.py all does)")
    work = os.path.join(args.out, "batch", name)
    folder = os.path.join(work, "project")
    os.makedirs(folder)
    shutil.copy(os.path.join(source, "project.json"), folder)
    shutil.copytree(os.path.join(source, "images"), os.path.join(folder, "images"))
    args.project = os.path.join(folder, "project.json")
    args.truth = os.path.join(source, "truth.json")
    solved = os.path.join(work, "solved.blend")
    exported = os.path.join(folder, "exported.json")
    say(f"=== project {name!r}: {source}")
    expr = ("import bpy; "
            f"bpy.ops.trapeze.import_project(filepath={args.project!r}); "
            "bpy.ops.trapeze.solve(); "
            f"bpy.ops.wm.save_as_mainfile(filepath={solved!r})")
    run(f"{name}: import, solve, save", ["blender", "--background", "--python-exit-code", "1", "--python-expr", expr])
    if not os.path.isfile(solved):
        raise Failure(f"no {solved} written")
    check_step(f"{name}: reopen, check against the truth, export (fresh Blender)", solved, "solved", args,
               "--export", exported)
    build_steps(args, work, name)


def main() -> int:
    ap = argparse.ArgumentParser(prog="python3 batch.py")
    ap.add_argument("--out", required=True, help="out/blender as the root sees it")
    ap.add_argument("--zip", required=True, help="the extension zip")
    ap.add_argument("--readme", default=None, help="take the build command lines from this file, not README.md")
    args = ap.parse_args()
    t0 = time.monotonic()
    try:
        if os.path.isdir(os.path.join(args.out, "batch")):
            shutil.rmtree(os.path.join(args.out, "batch"))
        run("install the extension", ["blender", "--command", "extension", "install-file",
                                      "-r", "user_default", "-e", args.zip])
        for name, source in projects(args):
            one_project(name, source, args)
    except (Failure, subprocess.TimeoutExpired) as err:
        print(f"{PREFIX} FAIL: {err}", flush=True)
        return 1
    print(f"{PREFIX} PASS ({time.monotonic() - t0:.1f} s)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
