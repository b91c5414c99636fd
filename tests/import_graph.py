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
