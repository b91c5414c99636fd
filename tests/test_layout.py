"""Functions a reader can hold: no product function over 100 lines, no product class over 400.

A function or method is counted from its ``def`` line (its decorators excluded) to its last line, its
docstring and comments included: that is what a reader has to hold. A class the same way from ``class``.
The product is what ships: core/, addon/, operators/, cli/ and the root __init__.py (not tests/, bench/,
devkit/, tools/ or examples/).
"""

import ast
import pathlib

ROOT = pathlib.Path(__file__).resolve().parents[1]
PRODUCT_DIRS = ("core", "addon", "operators", "cli")
MAX_FUNCTION_LINES = 100
MAX_CLASS_LINES = 400

#: Long definitions still to split, as "path:qualified.name" (each with the helper or issue that splits it).
#: Empty: operators/mark.py, the last long module (helper P2-tool's, issue 23 pass 2), is thin since its tool
#: logic moved to addon/mark_tool.py and addon/mark_edits.py. A name here that is no longer long fails the
#: test, so the set cannot go stale.
PENDING: set[str] = set()


def product_files() -> list[pathlib.Path]:
    files = [ROOT / "__init__.py"]
    for d in PRODUCT_DIRS:
        files += sorted((ROOT / d).rglob("*.py"))
    return files


def long_definitions(text: str, where: str = "x.py") -> list[str]:
    """'where:Qualified.name (N lines)' for each function over MAX_FUNCTION_LINES and class over MAX_CLASS_LINES."""
    found = []

    def walk(node, prefix):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                name = prefix + child.name
                lines = child.end_lineno - child.lineno + 1
                limit = MAX_CLASS_LINES if isinstance(child, ast.ClassDef) else MAX_FUNCTION_LINES
                if lines > limit:
                    found.append(f"{where}:{name} ({lines} lines)")
                walk(child, name + ".")
            else:
                walk(child, prefix)  # a def inside an if or a with is still a def

    walk(ast.parse(text), "")
    return found


def _made_up(body_lines: int, indent: str = "    ") -> str:
    return "".join(f"{indent}x{i} = {i}\n" for i in range(body_lines))


def test_the_checker_finds_a_long_function_a_long_method_and_a_long_class():
    # negative controls: a checker that never looks would pass the real test below
    exactly = "def f():\n" + _made_up(99)  # def line + 99 = 100 lines: allowed
    over = "@decorator\ndef g():\n" + _made_up(100)  # 101 lines from def; the decorator not counted
    assert long_definitions(exactly) == []
    assert long_definitions(over) == ["x.py:g (101 lines)"]
    method = "class C:\n    def m(self):\n" + _made_up(100, " " * 8)
    assert long_definitions(method) == ["x.py:C.m (101 lines)"]
    nested = "if True:\n    def h():\n        def inner():\n" + _made_up(100, " " * 12)
    assert long_definitions(nested) == ["x.py:h (102 lines)", "x.py:h.inner (101 lines)"]
    methods = "".join(f"    def m{i}(self):\n" + _made_up(49, " " * 8) for i in range(8))  # 8 x 50 lines
    assert long_definitions("class Short:\n" + methods) == ["x.py:Short (401 lines)"]
    assert long_definitions("class Short:\n" + methods[: methods.rindex("\n", 0, -1) + 1]) == []  # 400 lines


def test_the_checker_reads_the_whole_product():
    names = {str(p.relative_to(ROOT)) for p in product_files()}
    assert {"__init__.py", "core/solving/solver.py", "addon/overlay.py", "operators/mark.py", "cli/solve.py"} <= names
    assert not any(n.startswith(("tests/", "bench/", "devkit/")) for n in names)


def test_no_product_function_over_100_lines_nor_class_over_400():
    found = [d for p in product_files() for d in long_definitions(p.read_text(), str(p.relative_to(ROOT)))]
    bad = [d for d in found if d.split(" (")[0] not in PENDING]
    assert bad == [], f"split these at their seams (functions <= {MAX_FUNCTION_LINES} lines, " \
                      f"classes <= {MAX_CLASS_LINES}): {bad}"
    stale = PENDING - {d.split(" (")[0] for d in found}
    assert stale == set(), f"no longer long, take them out of PENDING: {sorted(stale)}"
