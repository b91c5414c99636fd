"""Helpers for scripts run inside a real Blender in background mode.

Started by ``tools/blender_tier.py background SCRIPT -- ARGS`` as::

    blender --background --factory-startup --python-exit-code 1 --python SCRIPT -- ARGS

with ``BLENDER_USER_RESOURCES`` and ``HOME`` in a fresh temporary folder, so
nothing is written to the root's home. A script is a function given to
:func:`main`; :func:`main` prints ``TRAPEZE-BG: PASS`` or ``TRAPEZE-BG: FAIL``
(the host runner requires the first) and exits with 0 or 1. ``sys.exit``
inside a ``--python`` script does exit Blender with that status.

::

    import os, sys
    sys.path.insert(0, os.path.dirname(__file__))
    import bgtest

    def scenario(args):
        bgtest.install_extension(args.zip)
        ...

    bgtest.main(scenario)
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import traceback
from collections.abc import Callable
from typing import Any

import bpy

RESULT_PREFIX = "TRAPEZE-BG:"
MODULE = "bl_ext.user_default.trapeze"


class Failure(AssertionError):
    """A check failed."""


def check(condition: Any, message: str) -> None:
    if not condition:
        raise Failure(message)


def script_args(argv: list[str] | None = None) -> list[str]:
    argv = sys.argv if argv is None else argv
    return argv[argv.index("--") + 1:] if "--" in argv else []


def parse_args(argv: list[str] | None = None, **extra: dict[str, Any]) -> argparse.Namespace:
    """``--zip FILE`` (the extension), ``--out DIR``, plus ``extra`` options
    given as ``name=dict(argparse keyword arguments)``."""
    p = argparse.ArgumentParser(prog="blender --background ... --python SCRIPT --")
    p.add_argument("--zip", default=None)
    p.add_argument("--out", default=os.path.join(os.getcwd(), "out", "blender"))
    for name, kwargs in extra.items():
        p.add_argument("--" + name.replace("_", "-"), **kwargs)
    return p.parse_args(script_args(argv))


def install_extension(zip_path: str, module: str = MODULE) -> None:
    """Install and enable an extension zip as Blender's Install from Disk
    does; fail unless ``module`` is then enabled."""
    check(zip_path and os.path.isfile(zip_path), f"no extension zip at {zip_path!r}")
    result = bpy.ops.extensions.package_install_files(
        filepath=zip_path, repo="user_default", enable_on_install=True)
    check(result == {"FINISHED"}, f"package_install_files returned {result}")
    check(module in bpy.context.preferences.addons, f"{module} is not enabled after installing {zip_path}")


def main(scenario: Callable[[argparse.Namespace], None], args: argparse.Namespace | None = None) -> None:
    """Run ``scenario(args)`` and exit Blender with its status."""
    args = args or parse_args()
    check(bpy.app.background, "bgtest is for --background runs")
    t0 = time.monotonic()
    try:
        scenario(args)
    except Exception:
        traceback.print_exc()
        print(f"{RESULT_PREFIX} FAIL ({time.monotonic() - t0:.1f} s)", flush=True)
        sys.stdout.flush()
        sys.exit(1)
    print(f"{RESULT_PREFIX} PASS ({time.monotonic() - t0:.1f} s)", flush=True)
    sys.exit(0)
