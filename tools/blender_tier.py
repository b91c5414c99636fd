#!/usr/bin/env python3
"""The Blender 4.3 test tier: scripts run inside a real Blender in a Debian 13 root.

Host side (the machine's Python 3.11, standard library only; needs root).
The root is built and entered by ``tools/blender-root.sh``; inside it the
repository is bound read-only at ``/trapeze/repo`` and ``out/`` read-write at
``/trapeze/out``; every run gets a fresh ``/tmp`` holding ``HOME`` and
``BLENDER_USER_RESOURCES``, so nothing persists in the root.

    tools/blender_tier.py root                  build the root unless healthy
    tools/blender_tier.py zip                   build the extension zip, print its path
    tools/blender_tier.py background SCRIPT [--zip ZIP] [-- ARGS]
        blender --background --factory-startup --python SCRIPT -- [--zip Z] [--out D] ARGS
    tools/blender_tier.py batch SCRIPT [--zip ZIP]
        python3 SCRIPT --out D --zip Z    (the root's Python: runs Blender command lines)
    tools/blender_tier.py ui SCRIPT [--zip ZIP] [-- ARGS]
        xvfb-run -a -s "-screen 0 1280x800x24" blender --factory-startup
            --enable-event-simulate --python SCRIPT -- [--zip Z] [--out D] ARGS
    tools/blender_tier.py all                   what `make test-blender` runs
    tools/blender_tier.py screenshots           what `make screenshots` runs: the marking,
                                                detect and tools scenarios, their shots
                                                cropped into docs/img/

A run passes when Blender exits 0, its output holds the script's PASS line
(``TRAPEZE-BG: PASS`` / ``TRAPEZE-BATCH: PASS`` / ``TRAPEZE-UI: PASS``) and no line of the output
looks like an error (a Python traceback, an ``Error:`` report, a GPU/shader
error, a crash). The output of each run is kept in ``out/blender/logs/``.
Paths given to the scripts (``--zip``, ``--out``) are translated to where
the root sees them.
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import re
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
ROOT_SH = REPO / "tools" / "blender-root.sh"
OUT = REPO / "out"
LOGS = OUT / "blender" / "logs"
GUEST_REPO = "/trapeze/repo"
GUEST_OUT = "/trapeze/out"
GUEST_EXTRA = "/trapeze/extra"
SCREEN = "1280x800x24"

#: What `all` (make test-blender) runs, in this order: scripts of
#: tests/blender_background/ under `blender --background` (render.py makes the
#: synthetic project the others use), batch drivers there (the root's python3
#: running user-level Blender command lines), then tests/blender_ui/ in the UI.
BACKGROUND_SCRIPTS = ["smoke.py", "render.py"]
BATCH_SCRIPTS = ["batch.py"]
UI_SCRIPTS = ["demo.py", "marking.py", "detect.py", "tools.py"]
#: Scripts that use the rendered synthetic project (``--synthetic DIR``);
#: run on their own, they get render.py run first when it is missing.
NEEDS_SYNTHETIC = {"batch.py", "marking.py"}
SYNTHETIC = OUT / "blender" / "synthetic"
MARKERS = {"background": "TRAPEZE-BG: PASS", "batch": "TRAPEZE-BATCH: PASS", "ui": "TRAPEZE-UI: PASS"}
SKIP_PREFIX = "TRAPEZE-SKIP:"

#: The README's screenshots (`make screenshots`): docs/img/SHOT <- out/ui/SHOT, made by the UI
#: scenario tests/blender_ui/SCRIPT, cropped to a rectangle of the layout it saves
#: (out/ui/<script's name>-layout.json), scaled (per cent), 256 colours.
README_SHOTS = [
    ("marking.py", "marking-guide.png", "area", 70),
    ("marking.py", "marking-magnifier.png", "viewport", 70),
    ("marking.py", "marking-solved.png", "marks", 100),
    ("marking.py", "marking-sidebar.png", "sidebar", 100),
    ("detect.py", "detect-lines.png", "area", 70),
    ("detect.py", "detect-solved.png", "viewport", 70),
    ("tools.py", "tools-lines.png", "marks", 100),
    ("tools.py", "tools-point.png", "marks", 100),
    ("tools.py", "tools-face.png", "marks", 100),
]
DOCS_IMG = REPO / "docs" / "img"

#: Lines of Blender's output that fail a run.
ERROR_PATTERNS = [
    r"Traceback \(most recent call last\)",
    r"^Error\b",
    r"^ERROR\b",
    r"\bError: Python\b",
    r"Exception ignored",
    r"(?i)shader.*(error|fail)",
    r"(?i)\bGPU.*(error|fail)",
    r"\bGL_INVALID|GL error|EGL_BAD|GLX.*(error|fail)",
    r"(?i)segmentation fault|\bAborted\b|core dumped",
    r"Writing: .*\.crash\.txt",
    r"XIO: *fatal|Xlib: *connection|xvfb-run: error",
    r"Unable to (open|find) display",
]
#: Lines that match an error pattern but are known to be harmless.
IGNORE_PATTERNS: list[str] = []


def log(msg: str) -> None:
    print(f"blender-tier: {msg}", flush=True)


def root_sh(*args: str, **kw) -> subprocess.CompletedProcess:
    return subprocess.run(["bash", str(ROOT_SH), *args], **kw)


def ensure_root() -> float:
    t0 = time.monotonic()
    proc = root_sh("ensure")
    if proc.returncode != 0:
        raise SystemExit(f"building the Debian 13 root failed (exit {proc.returncode})")
    return time.monotonic() - t0


# -- the extension zip ---------------------------------------------------------

def has_make_target(name: str) -> bool:
    makefile = REPO / "Makefile"
    return makefile.exists() and re.search(rf"^{re.escape(name)}\s*:", makefile.read_text(), re.M) is not None


def venv_blender_ext() -> Path | None:
    hits = sorted(REPO.glob(".venv/lib/python3.*/site-packages/bpy/*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
    return hits[-1] if hits else None


def build_zip() -> Path:
    """The Linux x64 extension zip: ``make extension`` (bundled scipy wheels)
    when the Makefile has that target, else a plain build without wheels,
    with the bpy wheel's blender_ext.py or, lacking the venv, the root's
    Blender 4.3 (``blender --command extension build``)."""
    if has_make_target("extension"):
        log("make extension EXT_PLATFORMS=linux-x64")
        subprocess.run(["make", "--no-print-directory", "-C", str(REPO), "extension",
                        "EXT_PLATFORMS=linux-x64"], check=True)
        zips = sorted(glob.glob(str(REPO / "dist" / "*linux_x64*.zip")), key=os.path.getmtime)
        if not zips:
            raise SystemExit("make extension made no dist/*linux_x64*.zip")
        return Path(zips[-1])
    out = OUT / "blender" / "dist"
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    tool = venv_blender_ext()
    if tool is not None:
        log(f"no `make extension` yet: plain build with {tool.relative_to(REPO)}")
        subprocess.run([str(REPO / ".venv" / "bin" / "python"), str(tool), "build",
                        "--source-dir", str(REPO), "--output-dir", str(out)], check=True)
    else:
        log("no `make extension` and no .venv: plain build with the root's Blender")
        rc = root_sh("run", "--ro-bind", f"{REPO}:{GUEST_REPO}", "--bind", f"{OUT}:{GUEST_OUT}", "--",
                     "blender", "--command", "extension", "build", "--source-dir", GUEST_REPO,
                     "--output-dir", f"{GUEST_OUT}/blender/dist").returncode
        if rc != 0:
            raise SystemExit(f"blender --command extension build failed (exit {rc})")
    zips = sorted(out.glob("*.zip"))
    if len(zips) != 1:
        raise SystemExit(f"expected one zip in {out}, found {zips}")
    return zips[0]


# -- running scripts in the root -------------------------------------------------

class Paths:
    """Host paths -> paths inside the root, with the binds that make them so."""

    def __init__(self) -> None:
        OUT.mkdir(parents=True, exist_ok=True)
        self.binds = ["--ro-bind", f"{REPO}:{GUEST_REPO}", "--bind", f"{OUT.resolve()}:{GUEST_OUT}"]
        self.extra = 0

    def guest(self, host: str | Path, writable: bool = False) -> str:
        p = Path(host).resolve()
        for base, guest in ((OUT.resolve(), GUEST_OUT), (REPO, GUEST_REPO)):
            if p == base or base in p.parents:
                if guest == GUEST_REPO and writable:
                    break
                return guest + "/" + str(p.relative_to(base)) if p != base else guest
        # Elsewhere: bind the file's folder.
        folder = p if p.is_dir() else p.parent
        self.extra += 1
        g = f"{GUEST_EXTRA}/{self.extra}"
        self.binds += ["--bind" if writable else "--ro-bind", f"{folder}:{g}"]
        return g if p.is_dir() else f"{g}/{p.name}"


@dataclass
class RunResult:
    name: str
    ok: bool
    seconds: float
    log: Path
    why: str
    skipped: list[str] | None = None  # TRAPEZE-SKIP: lines (parts not run yet, and why)


def scan(text: str) -> list[str]:
    bad = []
    for line in text.splitlines():
        if any(re.search(p, line) for p in ERROR_PATTERNS) and not any(re.search(p, line) for p in IGNORE_PATTERNS):
            bad.append(line)
    return bad


def run_script(mode: str, script: str | Path, zip_path: str | Path | None = None,
               out_dir: str | Path | None = None, args: list[str] | None = None,
               name: str | None = None, timeout: float = 900) -> RunResult:
    """Run a script inside the root (``mode``: 'background' or 'ui': in
    Blender; 'batch': with the root's python3, a driver of Blender command lines)."""
    paths = Paths()
    script = Path(script).resolve()
    name = name or f"{mode}-{script.stem}"
    marker = MARKERS[mode]
    out_dir = Path(out_dir) if out_dir else (OUT / ("ui" if mode == "ui" else "blender"))
    out_dir.mkdir(parents=True, exist_ok=True)
    script_args = ["--out", paths.guest(out_dir, writable=True)]
    if zip_path:
        script_args += ["--zip", paths.guest(zip_path)]
    if script.name in NEEDS_SYNTHETIC and mode != "batch":
        script_args += ["--synthetic", paths.guest(SYNTHETIC)]
    script_args += args or []
    python = ["--python-exit-code", "1", "--python", paths.guest(script), "--", *script_args]
    if mode == "batch":
        cmd = ["python3", paths.guest(script), *script_args]
    elif mode == "background":
        cmd = ["blender", "--background", "--factory-startup", *python]
    else:
        cmd = ["xvfb-run", "-a", "-s", f"-screen 0 {SCREEN}",
               "blender", "--factory-startup", "--enable-event-simulate", *python]
    if mode != "batch":
        # Blender writes its crash report into the run's own /tmp, which goes with the run: print it into the
        # log so that a crash can be read afterwards (the exit status stays Blender's).
        cmd = ["sh", "-c", '"$@"; rc=$?; if [ -f /tmp/blender.crash.txt ]; then echo "--- /tmp/blender.crash.txt:";'
               ' cat /tmp/blender.crash.txt; fi; exit $rc', "sh", *cmd]
    env = ["--env", "BLENDER_USER_RESOURCES=/tmp/blender-user", "--env", "HOME=/tmp/home"]
    LOGS.mkdir(parents=True, exist_ok=True)
    logfile = LOGS / f"{name}.log"
    t0 = time.monotonic()
    with open(logfile, "w") as f:
        f.write("$ " + " ".join(cmd) + "\n")
        f.flush()
        try:
            proc = root_sh("run", *paths.binds, *env, "--chdir", GUEST_OUT, "--", *cmd,
                           stdout=f, stderr=subprocess.STDOUT, timeout=timeout)
            rc = proc.returncode
        except subprocess.TimeoutExpired:
            rc = None
    seconds = time.monotonic() - t0
    text = logfile.read_text(errors="replace")
    problems = []
    if rc is None:
        problems.append(f"timed out after {timeout:.0f} s")
    elif rc != 0:
        problems.append(f"exit status {rc}")
    if marker not in text:
        problems.append(f"no '{marker}' line")
    bad = scan(text)
    if bad:
        problems.append(f"{len(bad)} error line(s) in the log, first: {bad[0].strip()!r}")
    skipped = [line.split(SKIP_PREFIX, 1)[1].strip() for line in text.splitlines() if SKIP_PREFIX in line]
    return RunResult(name, not problems, seconds, logfile, "; ".join(problems), skipped)


def report(result: RunResult, verbose_fail: bool = True) -> None:
    status = "PASS" if result.ok else "FAIL"
    log(f"{status} {result.name} ({result.seconds:.1f} s) log: {result.log.relative_to(REPO)}"
        + ("" if result.ok else f": {result.why}"))
    for why in result.skipped or ():
        log(f"  SKIPPED in {result.name}: {why}")
    if not result.ok and verbose_fail:
        tail = result.log.read_text(errors="replace").splitlines()[-40:]
        print("\n".join("    " + line for line in tail), flush=True)


def cmd_all() -> int:
    t0 = time.monotonic()
    timings = {}
    timings["root"] = ensure_root()
    t = time.monotonic()
    zip_path = build_zip()
    timings["zip"] = time.monotonic() - t
    log(f"extension zip: {zip_path.relative_to(REPO) if REPO in zip_path.parents else zip_path}"
        f" ({zip_path.stat().st_size / 1e6:.1f} MB)")
    for stale in list((OUT / "ui").glob("*.png")):
        stale.unlink()
    bg = REPO / "tests" / "blender_background"
    results = [run_script("background", bg / name, zip_path) for name in BACKGROUND_SCRIPTS]
    results += [run_script("batch", bg / name, zip_path) for name in BATCH_SCRIPTS]
    results += [run_script("ui", REPO / "tests" / "blender_ui" / name, zip_path) for name in UI_SCRIPTS]
    for r in results:
        report(r)
    total = time.monotonic() - t0
    passed = sum(r.ok for r in results)
    failed = len(results) - passed
    shots = sorted(str(p.relative_to(REPO)) for p in (OUT / "ui").glob("*.png"))
    print()
    print("Blender 4.3 tier summary")
    print(f"  root {timings['root']:.1f} s, zip {timings['zip']:.1f} s, "
          + ", ".join(f"{r.name} {r.seconds:.1f} s" for r in results) + f"; total {total:.1f} s")
    print(f"  screenshots: {', '.join(shots) if shots else 'none'}")
    for r in results:
        for why in r.skipped or ():
            print(f"  skipped in {r.name}: {why}")
    print(f"blender: {passed} passed, {failed} failed", flush=True)
    return 0 if failed == 0 else 1


def cmd_screenshots() -> int:
    """Run the scenarios of README_SHOTS and crop their screenshots into
    docs/img/ (ImageMagick inside the root)."""
    ensure_root()
    zip_path = build_zip()
    scripts = list(dict.fromkeys(script for script, *_ in README_SHOTS))
    if NEEDS_SYNTHETIC & set(scripts) and not (REPO / "examples" / "synthetic" / "truth.json").exists() \
            and not (SYNTHETIC / "truth.json").exists():
        first = run_script("background", REPO / "tests" / "blender_background" / "render.py", zip_path)
        report(first)
        if not first.ok:
            return 1
    layouts = {}
    for script in scripts:
        stem = Path(script).stem
        for stale in (OUT / "ui").glob(f"{stem}-*"):
            stale.unlink()
        result = run_script("ui", REPO / "tests" / "blender_ui" / script, zip_path)
        report(result)
        if not result.ok:
            return 1
        layouts[script] = json.loads((OUT / "ui" / f"{stem}-layout.json").read_text())
    DOCS_IMG.mkdir(parents=True, exist_ok=True)
    commands = []
    for script, shot, rect, scale in README_SHOTS:
        x, y, w, h = layouts[script]["rects"][rect]
        commands.append(f"convert {GUEST_OUT}/ui/{shot} -crop {w}x{h}+{x}+{y} +repage -resize {scale}% "
                        f"-strip +dither -colors 256 -define png:compression-level=9 PNG8:/trapeze/img/{shot}")
    rc = root_sh("run", "--ro-bind", f"{REPO}:{GUEST_REPO}", "--bind", f"{OUT.resolve()}:{GUEST_OUT}",
                 "--bind", f"{DOCS_IMG}:/trapeze/img", "--", "sh", "-ec", "\n".join(commands)).returncode
    if rc != 0:
        log(f"cropping the screenshots failed (exit {rc})")
        return 1
    for _script, shot, *_ in README_SHOTS:
        p = DOCS_IMG / shot
        log(f"{p.relative_to(REPO)} ({p.stat().st_size / 1e3:.0f} kB)")
    return 0


def main(argv: list[str] | None = None) -> int:
    if os.geteuid() != 0:
        raise SystemExit("the Blender tier needs root (debootstrap, chroot, mount)")
    argv = list(sys.argv[1:] if argv is None else argv)
    extra: list[str] = []
    if "--" in argv:
        i = argv.index("--")
        argv, extra = argv[:i], argv[i + 1:]
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    sub.add_parser("root", help="build the Debian 13 root unless it is healthy")
    sub.add_parser("zip", help="build the extension zip and print its path")
    sub.add_parser("all", help="root, zip, background and UI smoke tests (make test-blender)")
    sub.add_parser("screenshots", help="the UI scenarios of the README's screenshots, cropped into docs/img (make screenshots)")
    for mode in ("background", "batch", "ui"):
        p = sub.add_parser(mode, help=f"run a script in the root ({mode})")
        p.add_argument("script")
        p.add_argument("--zip", help="extension zip to hand to the script ('build': build it first)")
        p.add_argument("--out", help="output folder for the script (default out/ui or out/blender)")
        p.add_argument("--timeout", type=float, default=900)
    a = ap.parse_args(argv)
    if a.cmd == "root":
        ensure_root()
        return 0
    if a.cmd == "zip":
        print(build_zip())
        return 0
    if a.cmd == "all":
        return cmd_all()
    if a.cmd == "screenshots":
        return cmd_screenshots()
    ensure_root()
    zip_path = build_zip() if a.zip == "build" else a.zip
    if Path(a.script).name in NEEDS_SYNTHETIC and not (SYNTHETIC / "truth.json").exists():
        log(f"{a.script} needs the synthetic project: running render.py first")
        first = run_script("background", REPO / "tests" / "blender_background" / "render.py", zip_path)
        report(first)
        if not first.ok:
            return 1
    result = run_script(a.cmd, a.script, zip_path, a.out, extra, timeout=a.timeout)
    report(result)
    return 0 if result.ok else 1


if __name__ == "__main__":
    sys.exit(main())
