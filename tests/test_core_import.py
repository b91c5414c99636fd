"""trapeze.core is plain Python (numpy and scipy, never Blender's modules), in stages that import one way.

core's subpackages are layered (docs/architecture.md): each imports only itself and those before it in
LAYERS; the modules form no cycle; the command line imports core only (the add-on in one place: the
``build`` command's run, which needs Blender).
"""

import ast
import pathlib
import subprocess
import sys

import pytest
from import_graph import find_cycle, upward_imports  # tests/import_graph.py, on sys.path through tests/conftest.py

ROOT = pathlib.Path(__file__).resolve().parents[1]
CORE_DIR = ROOT / "core"
#: core's stages, lowest first: each imports only those before it (and itself).
LAYERS = ["base", "camera", "model", "io", "solving", "image", "scene", "tool"]
CORE_FILES = sorted(CORE_DIR.rglob("*.py"))


def _name(path: pathlib.Path) -> str:
    """'solving.bundle' for core/solving/bundle.py, 'solving' for its __init__.py, '' for core's own."""
    parts = path.relative_to(CORE_DIR).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


# Every module of the package, found rather than listed, so a new one is covered.
CORE_MODULES = sorted("trapeze.core" + (f".{_name(p)}" if _name(p) else "") for p in CORE_FILES)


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

    pattern = re.compile(r"^\s*(import|from)\s+(bpy|mathutils|gpu|bpy_extras|blf)\b", re.M)
    offenders = [str(p.relative_to(CORE_DIR)) for p in CORE_FILES if pattern.search(p.read_text())]
    assert offenders == []


def _known(name: str) -> str | None:
    """`name` ("solving.bundle", "solving", "solving.bundle.Bundle") as the core module it names, or None."""
    parts = name.split(".")
    for n in range(len(parts), 0, -1):
        stem = CORE_DIR.joinpath(*parts[:n])
        if stem.with_suffix(".py").exists() or (stem / "__init__.py").exists():
            return ".".join(parts[:n])
    return None


def _core_imports(path: pathlib.Path):
    """(core module imported, line, at module level?) for each import of a core module in the file `path`."""
    tree = ast.parse(path.read_text())
    top = set(map(id, tree.body))
    here = _name(path).split(".") if _name(path) else []
    package = here if path.name == "__init__.py" else here[:-1]
    for node in ast.walk(tree):
        targets = []
        if isinstance(node, ast.ImportFrom) and node.level:
            base = package[: len(package) - (node.level - 1)]
            if node.level - 1 > len(package):
                continue  # above core: not a core module
            stem = base + (node.module.split(".") if node.module else [])
            targets = [".".join(stem + [a.name]) for a in node.names]  # `from . import x`: x may be a module
            targets = [_known(t) for t in targets]
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            names = [node.module] if isinstance(node, ast.ImportFrom) else [a.name for a in node.names]
            if isinstance(node, ast.ImportFrom) and node.module == "trapeze.core":
                names = [f"trapeze.core.{a.name}" for a in node.names]
            targets = [_known(n[len("trapeze.core."):]) for n in names if n and n.startswith("trapeze.core.")]
        for target in {t for t in targets if t}:
            yield target, node.lineno, id(node) in top


def _import_graph() -> dict:
    """{'solving.bundle': ['base.geometry', ...], ...}: every core module and the core modules it imports."""
    return {_name(p): sorted({m for m, _, _ in _core_imports(p)} - {_name(p)}) for p in CORE_FILES if _name(p)}


def test_the_checks_find_a_cycle_and_an_upward_import():
    # negative controls: the checks below could otherwise pass by never looking
    assert find_cycle({"a": ["b"], "b": ["c"], "c": ["a"], "d": ["a"]}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": ["b"], "b": [], "c": ["a", "b"]}) is None
    made_up = {"base.geometry": ["base.errors"], "model.shapes": ["base.geometry", "solving.linear"],
               "solving.linear": ["model.shapes"], "extra.x": ["base.errors"]}
    assert upward_imports(made_up, ["base", "model", "solving"]) == [
        "extra.x -> base.errors", "model.shapes -> solving.linear"]
    assert upward_imports({"solving.linear": ["model.shapes", "solving.lines"]}, ["model", "solving"]) == []
    graph = _import_graph()  # it reads the real imports: relative ones of both levels, and `from . import x`
    assert "model.project_model" in graph["model.shapes"] and "model.shapes" in graph["io.project_reader"]
    assert "solving.mark_weights" in graph["solving.checks"] and "base.geometry" in graph["solving.bundle"]


def test_core_is_its_stages():
    """core/ holds its __init__ and the LAYERS subpackages, nothing else: a new module goes in a stage."""
    loose = sorted(p.name for p in CORE_DIR.glob("*.py") if p.name != "__init__.py")
    stages = sorted(p.name for p in CORE_DIR.iterdir() if p.is_dir() and (p / "__init__.py").exists())
    assert loose == [] and stages == sorted(LAYERS)


def test_core_modules_import_one_way():
    """The modules of core/ form an acyclic import graph (late imports included)."""
    graph = _import_graph()
    assert find_cycle(graph) is None, f"import cycle: {' -> '.join(find_cycle(graph))}"


def test_core_stages_import_only_those_below():
    bad = upward_imports(_import_graph(), LAYERS)
    assert bad == [], f"imports against core's stages ({' < '.join(LAYERS)}): {bad}"


def _cli_imports():
    """(module, line, function it sits in or None) of each package-relative import in cli/."""
    for path in sorted((ROOT / "cli").glob("*.py")):
        tree = ast.parse(path.read_text())
        funcs = [f for f in ast.walk(tree) if isinstance(f, ast.FunctionDef)]
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.level >= 2:
                inside = next((f.name for f in funcs if f.lineno <= node.lineno <= f.end_lineno), None)
                target = (node.module or ",".join(a.name for a in node.names)).split(".")[0]
                yield f"{path.stem}:{node.lineno}", target, inside
            elif isinstance(node, (ast.Import, ast.ImportFrom)):
                names = [node.module] if isinstance(node, ast.ImportFrom) else [a.name for a in node.names]
                for n in names:
                    if n and n.startswith("trapeze.") and not n.startswith("trapeze.core"):
                        yield f"{path.stem}:{node.lineno}", n.split(".")[1], None


def test_the_command_line_imports_only_core():
    found = list(_cli_imports())
    assert any(t == "core" for _, t, _ in found)  # it reads the real imports
    bad = [f"{where} -> {t}" for where, t, func in found
           if t != "core" and not (where.startswith("build:") and t == "addon" and func == "run")]
    assert bad == [], f"cli/ imports core only (the add-on in build's run, which needs Blender): {bad}"


def test_every_late_import_states_its_reason():
    """An import inside a function hides a dependency; each one says why it is there."""
    bad = []
    for p in CORE_FILES:
        lines = p.read_text().splitlines()
        tree = ast.parse("\n".join(lines))
        top = set(map(id, tree.body))
        for node in ast.walk(tree):
            if isinstance(node, (ast.Import, ast.ImportFrom)) and id(node) not in top:
                if "# late import:" not in lines[node.lineno - 1]:
                    bad.append(f"{p.relative_to(CORE_DIR)}:{node.lineno}")
    assert bad == [], f"imports inside functions without a '# late import: <reason>' comment: {bad}"


def _private_crossings(path: pathlib.Path) -> list:
    """'file:line name' for each private name (``_x``) one module takes from another: imported or read off it."""
    tree = ast.parse(path.read_text())
    modules, bad = set(), []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module != "__future__":
            for a in node.names:
                modules.add(a.asname or a.name)
                if a.name.startswith("_") and not a.name.startswith("__"):
                    bad.append(f"{path.name}:{node.lineno} {a.name}")
        elif isinstance(node, ast.Import):
            modules.update((a.asname or a.name).split(".")[0] for a in node.names)
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in modules
                and node.attr.startswith("_") and not node.attr.startswith("__") and node.value.id not in ("np", "sys")):
            bad.append(f"{path.name}:{node.lineno} {node.value.id}.{node.attr}")
    return bad


def test_no_private_name_crosses_a_module():
    """A name shared between modules is public: no ``from m import _x``, no ``m._x`` (core, addon, operators, cli)."""
    assert _private_crossings_of("from .jsonio import BadNumber, _kind\nfrom . import shapes\nshapes._Lengths\n") == [
        "x.py:1 _kind", "x.py:3 shapes._Lengths"]  # negative control
    bad = [b for pkg in ("core", "addon", "operators", "cli") for p in sorted((ROOT / pkg).rglob("*.py"))
           for b in _private_crossings(p)]
    assert bad == [], f"private names used across modules: make them public where they are shared: {bad}"


def _private_crossings_of(text: str) -> list:
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        p = pathlib.Path(d) / "x.py"
        p.write_text(text)
        return _private_crossings(p)
