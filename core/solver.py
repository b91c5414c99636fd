"""Top-level solve: linear start, refinement, uncertainty (being written)."""

from __future__ import annotations

from .errors import TrapezeError


def solve(project, *, refine: bool = True, uncertainty: bool = True, warm_start=None):
    raise TrapezeError("the solver is not written yet")
