"""trapeze.core is plain Python: numpy and scipy, never Blender's modules."""

import ast
import pathlib
import subprocess
import sys

import pytest
from import_graph import find_cycle  # tests/import_graph.py, on sys.path through tests/conftest.py

CORE_DIR = pathlib.Path(__file__).resolve().parents[1] / "core"
# Every module of the package, found rather than listed, so a new one is covered.
CORE_MODULES = ["trapeze.core"] + sorted(f"trapeze.core.{p.stem}" for p in CORE_DIR.glob("*.py") if p.stem != "__init__")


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
    import re

    core = CORE_DIR
    pattern = re.compile(r"^\s*(import|from)\s+(bpy|mathutils|gpu|bpy_extras|blf)\b", re.M)
    offenders = [p.name for p in core.glob("*.py") if pattern.search(p.read_text())]
    assert offenders == []


def _core_imports(path: pathlib.Path):
    """(module imported, line, at module level?) for each import of a core module in `path`."""
    tree = ast.parse(path.read_text())
    top = set(map(id, tree.body))
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level == 1:
            # "from . import a, b" imports modules a and b; "from .a import x" imports a
            names = [a.name for a in node.names] if node.module is None else [node.module.split(".")[0]]
            for name in names:
                if (CORE_DIR / f"{name}.py").exists():
                    yield name, node.lineno, id(node) in top
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            mod = node.module if isinstance(node, ast.ImportFrom) else None
            for name in [mod] if mod else [a.name for a in node.names]:
                if name and name.startswith("trapeze.core."):
                    yield name.split(".")[2], node.lineno, id(node) in top


def _import_graph():
    return {p.stem: sorted({m for m, _, _ in _core_imports(p)}) for p in CORE_DIR.glob("*.py") if p.stem != "__init__"}


def test_the_cycle_finder_finds_a_cycle():
    # negative control: the check below could otherwise pass by never looking
    assert find_cycle({"a": ["b"], "b": ["c"], "c": ["a"], "d": ["a"]}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": ["b"], "b": [], "c": ["a", "b"]}) is None
    graph = _import_graph()
    assert "project_model" in graph["shapes"] and "shapes" in graph["project_reader"]  # it reads the real imports


def test_core_modules_import_one_way():
    """The modules of core/ form an acyclic import graph (late imports included)."""
    assert find_cycle(_import_graph()) is None, f"import cycle: {' -> '.join(find_cycle(_import_graph()))}"


def test_every_late_import_states_its_reason():
    """An import inside a function hides a dependency; each one says why it is there."""
    bad = []
    for p in sorted(CORE_DIR.glob("*.py")):
        lines = p.read_text().splitlines()
        tree = ast.parse("\n".join(lines))
        top = set(map(id, tree.body))
        for node in ast.walk(tree):
            if isinstance(node, (ast.Import, ast.ImportFrom)) and id(node) not in top:
                if "# late import:" not in lines[node.lineno - 1]:
                    bad.append(f"{p.name}:{node.lineno}")
    assert bad == [], f"imports inside functions without a '# late import: <reason>' comment: {bad}"
