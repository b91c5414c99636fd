"""The Blender side's imports run one way: operators -> addon -> core.

Read from the source with ``ast`` (no Blender needed): no addon or core module
imports operators, no core module imports addon, the modules inside addon/
form no cycle, and an import inside a function (which is how a cycle hides)
in addon/, operators/ or the root ``__init__`` carries a ``# late import:
<reason>`` comment on the line above it (core/ is another layer's: it
imports nothing of these).
"""

from __future__ import annotations

import ast
import os

import pytest
from import_graph import find_cycle  # tests/import_graph.py, on sys.path through tests/conftest.py

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
PACKAGES = ("addon", "operators", "core")
LAYER = {"core": 0, "addon": 1, "operators": 2}


def _modules():
    """{'addon.scene_io': path, ...} for every module of the three packages (and the root __init__)."""
    out = {"": os.path.join(ROOT, "__init__.py")}
    for pkg in PACKAGES:
        for folder, dirs, files in sorted(os.walk(os.path.join(ROOT, pkg))):  # core's stages are subpackages
            dirs[:] = sorted(d for d in dirs if d != "__pycache__")
            prefix = os.path.relpath(folder, ROOT).replace(os.sep, ".")
            for name in sorted(files):
                if name.endswith(".py"):
                    out[prefix if name == "__init__.py" else f"{prefix}.{name[:-3]}"] = os.path.join(folder, name)
    return out


def _resolve(mod: str, is_pkg: bool, node: ast.ImportFrom) -> list[str]:
    """The package modules a relative ``from ... import ...`` names (absolute imports are outside the package)."""
    if not node.level:
        return []
    parts = mod.split(".") if mod else []
    base = parts if is_pkg else parts[:-1]
    base = base[: len(base) - (node.level - 1)] if node.level > 1 else base
    target = ".".join(base + ([node.module] if node.module else []))
    names = [target] if node.module else []
    # `from . import x` / `from ..addon import x`: x may be a module
    names += [f"{target}.{a.name}" if target else a.name for a in node.names]
    return names


def _imports(mod: str, path: str):
    """[(imported module, line, inside a function)] of one module."""
    with open(path, encoding="utf-8") as f:
        text = f.read()
    tree = ast.parse(text, path)
    is_pkg = path.endswith("__init__.py")
    found = []

    def walk(node, in_func):
        for child in ast.iter_child_nodes(node):
            inner = in_func or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            if isinstance(child, ast.ImportFrom):
                for target in _resolve(mod, is_pkg, child):
                    found.append((target, child.lineno, in_func))
                if not child.level:
                    found.append((f"<abs>{child.module}", child.lineno, in_func))
            elif isinstance(child, ast.Import):
                for a in child.names:
                    found.append((f"<abs>{a.name}", child.lineno, in_func))
            walk(child, inner)

    walk(tree, False)
    return text.splitlines(), found


MODULES = _modules()


def _layer(mod: str):
    top = mod.split(".")[0]
    return LAYER.get(top)


@pytest.mark.nobpy
@pytest.mark.parametrize("mod", sorted(m for m in MODULES if m))
def test_imports_run_one_way(mod):
    _, found = _imports(mod, MODULES[mod])
    here = _layer(mod)
    upward = [
        f"line {line}: {target}" for target, line, _ in found
        if not target.startswith("<abs>") and _layer(target) is not None and _layer(target) > here
    ]
    assert not upward, f"{mod} imports a package above it (operators -> addon -> core): {upward}"


@pytest.mark.nobpy
@pytest.mark.parametrize("mod", sorted(m for m in MODULES if not m.startswith("core")))
def test_late_imports_say_why(mod):
    lines, found = _imports(mod, MODULES[mod])
    silent = sorted({
        line for _, line, in_func in found
        if in_func and "# late import:" not in lines[line - 2] and "# late import:" not in lines[line - 1]
    })
    assert not silent, f"{mod}: imports inside a function without a '# late import: <reason>' comment, lines {silent}"


def _graph(pkg: str) -> dict:
    graph = {}
    for mod, path in MODULES.items():
        if mod == pkg or mod.startswith(pkg + "."):
            _, found = _imports(mod, path)
            graph[mod] = {t for t, _, _ in found if t in MODULES and t != mod and t.startswith(pkg + ".")}
    return graph


@pytest.mark.nobpy
@pytest.mark.parametrize("pkg", ["addon", "operators"])
def test_no_cycle_inside_a_package(pkg):
    assert find_cycle(_graph(pkg)) is None, f"import cycle in {pkg}/: {' -> '.join(find_cycle(_graph(pkg)))}"


@pytest.mark.nobpy
def test_the_checks_catch_a_cycle_and_an_upward_import():
    # negative control: the checks above must be able to fail
    assert find_cycle({"a.x": {"a.y"}, "a.y": {"a.z"}, "a.z": {"a.x"}}) == ["a.x", "a.y", "a.z", "a.x"]
    assert find_cycle({"a.x": {"a.y"}, "a.y": set()}) is None
    node = ast.parse("from ..operators import bridge").body[0]
    assert _resolve("addon.overlay", False, node) == ["operators", "operators.bridge"]
    assert _layer("operators.bridge") > _layer("addon.overlay")
    node = ast.parse("from . import scene_io").body[0]
    assert _resolve("addon", True, node) == ["addon.scene_io"]
