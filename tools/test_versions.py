#!/usr/bin/env python3
"""``make test-versions``: the add-on tier (tests/blender) under every supported Blender, the whole suite under 5.3.

Each supported release runs in its own virtual environment holding that
release's bpy wheel (Blender as a Python module) with the Python and the NumPy
that Blender bundles, and the scipy that the extension zip bundles for that
Python (``build_extension.SCIPY_FOR_PYTHON``), so the tests see what a user's
Blender sees. Under 5.3, whose NumPy is 2.x (``make test`` runs on 1.26), the
core's tests run too (``Release.core``), with OpenCV for their references. The environments are cached outside the repository, in
``${XDG_CACHE_HOME:-~/.cache}/trapeze/versions/<release>/``, and re-created when
their pinned requirements change. The repository itself is put on each
environment's path (a ``.pth`` file and a link named ``trapeze``), re-made on
every run, so the cache works for any clone.

    python3 tools/test_versions.py                 every release, then a table
    python3 tools/test_versions.py --only 4.2,5.3  some of them
    python3 tools/test_versions.py -- -k border    extra pytest arguments

Exits 0 only when every release ran and none had a failure or an error.
Standard library only.
"""

from __future__ import annotations

import argparse
import glob
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(REPO, "tests", "blender"))
import build_extension  # noqa: E402  (the bundled scipy per Python lives there)

#: Test tools every environment gets (the same pins as pyproject.toml's dev extra).
COMMON = ["pytest==9.2.0", "pytest-xdist==3.6.1", "execnet==2.1.2", "pillow==12.0.0"]
#: Like `make test`: one pytest worker a core (the releases run one after another, each on both cores).
PARALLEL = ["-n", "2"]
#: What the core tests need besides (OpenCV, a reference in tests only: pyproject.toml's bench extra's pin).
CORE_TESTS = ["opencv-python-headless==4.10.0.84"]


@dataclass(frozen=True)
class Release:
    name: str
    python: str  # major.minor Blender bundles
    bpy: str
    numpy: str  # the NumPy Blender bundles (build_files/build_environment/cmake/versions.cmake)
    # Also the core's tests (tests/, not only tests/blender): the core runs inside Blender on its NumPy, and
    # `make test` sees one NumPy only (1.26). Where the NumPy differs most (a new major), a core bug hides.
    core: bool = False

    def requirements(self) -> list[str]:
        scipy = build_extension.SCIPY_FOR_PYTHON[self.python]
        return [f"bpy=={self.bpy}", f"numpy=={self.numpy}", f"scipy=={scipy}", *COMMON,
                *(CORE_TESTS if self.core else [])]

    def test_paths(self) -> list[str]:
        return ["tests"] if self.core else ["tests/blender"]


#: The supported releases, oldest first: the two LTS lines, 5.0 and the current one.
RELEASES = (
    Release("4.2", "3.11", "4.2.23", "1.24.3"),
    Release("4.5", "3.11", "4.5.17", "1.26.4"),
    Release("5.0", "3.11", "5.0.1", "1.26.4"),
    Release("5.3", "3.13", "5.3.1", "2.3.4", core=True),  # NumPy 2: the whole suite
)


def cache_dir() -> str:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "trapeze", "versions")


def _python_is(exe: str, version: str) -> bool:
    try:
        out = subprocess.run([exe, "-c", "import sys; print('%d.%d' % sys.version_info[:2])"],
                             capture_output=True, text=True, timeout=60)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return out.returncode == 0 and out.stdout.strip() == version


def find_python(version: str) -> str | None:
    """An interpreter for ``version`` (``3.13``): ``python3.13`` on PATH, else one installed by pyenv."""
    candidates = []
    exe = shutil.which(f"python{version}")
    if exe:
        candidates.append(exe)
    pyenv = shutil.which("pyenv")
    pyenv_root = os.environ.get("PYENV_ROOT") or os.path.join(os.path.expanduser("~"), ".pyenv")
    if pyenv is None and os.path.exists(os.path.join(pyenv_root, "bin", "pyenv")):
        pyenv = os.path.join(pyenv_root, "bin", "pyenv")
    if pyenv:
        out = subprocess.run([pyenv, "versions", "--bare"], capture_output=True, text=True)
        for v in sorted(out.stdout.split(), reverse=True):
            if v == version or v.startswith(version + "."):
                prefix = subprocess.run([pyenv, "prefix", v], capture_output=True, text=True).stdout.strip()
                if prefix:
                    candidates.append(os.path.join(prefix, "bin", f"python{version}"))
    # A pyenv shim on PATH exists even when pyenv has no such version selected: try each.
    return next((c for c in candidates if _python_is(c, version)), None)


def venv_python(venv: str) -> str:
    return os.path.join(venv, "bin", "python")


def ensure_venv(rel: Release, python: str, log) -> str:
    """The release's environment, (re-)created when its requirements changed; returns its folder."""
    venv = os.path.join(cache_dir(), rel.name)
    stamp = os.path.join(venv, "trapeze-requirements.txt")
    wanted = f"# python {rel.python}\n" + "\n".join(rel.requirements()) + "\n"
    if os.path.exists(stamp) and open(stamp, encoding="utf-8").read() == wanted \
            and _python_is(venv_python(venv), rel.python):
        return venv
    log(f"[{rel.name}] creating {venv} ({', '.join(rel.requirements()[:3])})")
    shutil.rmtree(venv, ignore_errors=True)
    subprocess.run([python, "-m", "venv", venv], check=True)
    req = os.path.join(venv, "requirements.in")
    with open(req, "w", encoding="utf-8") as f:
        f.write("\n".join(rel.requirements()) + "\n")
    subprocess.run([venv_python(venv), "-m", "pip", "install", "--quiet", "--disable-pip-version-check",
                    "-r", req], check=True)
    # Written last: an interrupted install leaves no stamp, so the next run starts again.
    with open(stamp, "w", encoding="utf-8") as f:
        f.write(wanted)
    return venv


def link_repo(venv: str) -> None:
    """Make ``import trapeze`` (and ``python -m trapeze``) load this clone in ``venv``."""
    site = glob.glob(os.path.join(venv, "lib", "python*", "site-packages"))[0]
    src = os.path.join(venv, "trapeze-src")
    os.makedirs(src, exist_ok=True)
    link = os.path.join(src, "trapeze")
    if os.path.lexists(link):
        os.remove(link)
    os.symlink(REPO, link, target_is_directory=True)
    with open(os.path.join(site, "trapeze-src.pth"), "w", encoding="utf-8") as f:
        f.write(src + "\n")


_CLOSING = re.compile(r"\b\d+ (passed|failed|skipped|errors?|deselected)\b.* in \d+(\.\d+)?s\b|no tests ran")
_COUNT = re.compile(r"(\d+) (passed|failed|skipped|errors?|xfailed|xpassed)")


def summary_counts(output: str) -> dict:
    """pytest's closing line (``3 failed, 62 passed, 1 skipped in 80.1s``) as counts."""
    counts = {"passed": 0, "failed": 0, "skipped": 0, "errors": 0}
    lines = [ln for ln in output.splitlines() if _CLOSING.search(ln)]
    if lines:
        for n, word in _COUNT.findall(lines[-1]):
            key = "errors" if word.startswith("error") else word
            if key in counts:
                counts[key] += int(n)
    return counts


def run_release(rel: Release, pytest_args, log, timeout: float) -> dict:
    row = {"release": rel.name, "bpy": rel.bpy, "python": rel.python, "numpy": rel.numpy,
           "passed": 0, "failed": 0, "skipped": 0, "errors": 0, "status": "", "seconds": 0.0}
    t0 = time.monotonic()
    python = find_python(rel.python)
    if python is None:
        row["status"] = f"no Python {rel.python}: install it (pyenv install {rel.python}) or put python{rel.python} on PATH"
        return row
    try:
        venv = ensure_venv(rel, python, log)
    except subprocess.CalledProcessError as e:
        row["status"] = f"could not install {' '.join(rel.requirements())}: {e}"
        return row
    link_repo(venv)
    env = {k: v for k, v in os.environ.items() if k not in {"BLENDER_USER_RESOURCES", "PYTHONPATH", "VIRTUAL_ENV"}}
    cmd = [venv_python(venv), "-m", "pytest", "-q", "-p", "no:cacheprovider", *PARALLEL, *rel.test_paths(),
           *pytest_args]
    log(f"[{rel.name}] bpy {rel.bpy}, Python {rel.python}, numpy {rel.numpy}: {' '.join(cmd[1:])}")
    # Its own session, so that a hung run (a Blender that never exits) is ended whole.
    proc = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    timed_out = threading.Event()

    def stop():
        timed_out.set()
        os.killpg(proc.pid, signal.SIGKILL)

    timer = threading.Timer(timeout, stop)
    timer.start()
    out = []
    try:
        for line in proc.stdout:
            sys.stdout.write(line)
            out.append(line)
        rc = proc.wait()
    finally:
        timer.cancel()
    row.update(summary_counts("".join(out)))
    row["seconds"] = time.monotonic() - t0
    if timed_out.is_set():
        row["status"] = f"FAILED (still running after {timeout:.0f} s: ended)"
    elif rc == 0 and row["failed"] == row["errors"] == 0 and row["passed"] > 0:
        row["status"] = "ok"
    else:
        row["status"] = f"FAILED (pytest exit {rc})"
    return row


def table(rows) -> str:
    head = ("release", "bpy", "python", "numpy", "passed", "failed", "skipped", "errors", "seconds", "status")
    cells = [head] + [tuple(str(r[k]) if k != "seconds" else f"{r[k]:.0f}" for k in head) for r in rows]
    width = [max(len(c[i]) for c in cells) for i in range(len(head))]
    return "\n".join("  ".join(c[i].ljust(width[i]) for i in range(len(head))).rstrip() for c in cells)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", help="comma-separated releases, e.g. 4.2,5.3 (default: all)")
    ap.add_argument("--timeout", type=float, default=1800.0,
                    help="seconds one release's tests may take before they are ended (default 1800)")
    ap.add_argument("pytest_args", nargs="*", help="after --: passed to pytest")
    args = ap.parse_args(argv)
    wanted = RELEASES
    if args.only:
        names = [n for n in args.only.split(",") if n]
        unknown = [n for n in names if n not in {r.name for r in RELEASES}]
        if unknown:
            ap.error(f"unknown release(s) {', '.join(unknown)}: use {', '.join(r.name for r in RELEASES)}")
        wanted = [r for r in RELEASES if r.name in names]

    def log(msg):
        print(f"test-versions: {msg}", flush=True)

    rows = [run_release(rel, args.pytest_args, log, args.timeout) for rel in wanted]
    print("\n" + table(rows))
    total = {k: sum(r[k] for r in rows) for k in ("passed", "failed", "skipped")}
    bad = [r["release"] for r in rows if r["status"] != "ok"]
    # A plain closing line, so a CI log's last line counts every release's tests.
    failed = total["failed"] + sum(r["errors"] for r in rows)  # an error is a failure here
    print(f"test-versions: {total['passed']} passed, {failed} failed, {total['skipped']} skipped")
    if bad:
        print(f"test-versions: not ok in {', '.join(bad)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
