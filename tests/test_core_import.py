"""trapeze.core is plain Python: numpy and scipy, never Blender's modules."""

import subprocess
import sys

import pytest

CORE_MODULES = [
    "trapeze.core",
    "trapeze.core.project",
    "trapeze.core.result",
    "trapeze.core.errors",
    "trapeze.core.geometry",
    "trapeze.core.invariants",
    "trapeze.core.shapes",
    "trapeze.core.problem",
    "trapeze.core.linear",
    "trapeze.core.poses",
    "trapeze.core.bundle",
    "trapeze.core.covariance",
    "trapeze.core.solver",
    "trapeze.core.synthetic",
    "trapeze.core.camera_conversion",
]


@pytest.mark.parametrize("entry", ["trapeze.core", "trapeze"])
def test_importing_core_never_imports_blender(entry):
    # A fresh interpreter: in this one the Blender tests may have imported bpy.
    code = (
        "import importlib, sys\n"
        f"import {entry}\n"
        f"for m in {CORE_MODULES!r}:\n"
        "    importlib.import_module(m)\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('bpy', 'mathutils', 'gpu', 'bpy_extras', 'blf'))\n"
        "print(bad)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"


def test_core_sources_do_not_mention_blender_imports():
    import pathlib
    import re

    core = pathlib.Path(__file__).resolve().parents[1] / "core"
    pattern = re.compile(r"^\s*(import|from)\s+(bpy|mathutils|gpu|bpy_extras|blf)\b", re.M)
    offenders = [p.name for p in core.glob("*.py") if pattern.search(p.read_text())]
    assert offenders == []
