"""The cycle finder both import-direction tests use (tests/test_core_import.py, tests/blender/test_imports.py)."""

from __future__ import annotations


def find_cycle(graph: dict) -> list | None:
    """One cycle of a directed graph {node: [successors]} as a list of nodes ending where it starts, or None.

    Depth-first, in sorted order, so the cycle reported is the same on every run.
    """
    state: dict = {}  # "open": on the current path; "done": fully explored

    def visit(node, path):
        state[node] = "open"
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == "open":
                return path[path.index(nxt):] + [nxt]
            if nxt not in state:
                found = visit(nxt, path + [nxt])
                if found:
                    return found
        state[node] = "done"
        return None

    for start in sorted(graph):
        if start not in state:
            found = visit(start, [start])
            if found:
                return found
    return None


def upward_imports(graph: dict, order: list) -> list:
    """Imports against a layering, as "module -> imported" strings; [] when every import runs down.

    ``graph``: {module: [imported modules]}, each named "layer.rest" ("solving.bundle"); ``order``: the layers,
    lowest first. A module may import its own layer and the layers before it in ``order``; a module of a
    layer not in ``order`` is a violation itself (a new layer must be placed).
    """
    rank = {layer: i for i, layer in enumerate(order)}
    bad = []
    for mod in sorted(graph):
        here = rank.get(mod.split(".")[0])
        for target in sorted(graph[mod]):
            there = rank.get(target.split(".")[0])
            if here is None or there is None or there > here:
                bad.append(f"{mod} -> {target}")
    return bad
