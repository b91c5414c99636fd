"""Makes the repository's development packages importable in every test.

``bench`` (the benchmarks and their baselines) lives in the repository but is
not part of the installed ``trapeze`` package or the Blender extension, so the
tests that reuse its scenes and statistics import it as the top-level package
``bench`` from the repository root, whichever way pytest was started; helpers
that both test trees share (``import_graph``) are imported from tests/.
"""

import os
import sys

import pytest

TESTS = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(TESTS)
# The repository root for `bench`; tests/ itself for helpers the test trees share (import_graph).
for path in (REPO, TESTS):
    if path not in sys.path:
        sys.path.insert(0, path)


# --------------------------------------------------------------------------- parallel runs (pytest-xdist)

#: Fixtures of these scopes are computed once a worker: the tests sharing one should share a worker too.
SHARED_SCOPES = ("module", "class")


@pytest.hookimpl(tryfirst=True)  # before xdist's worker reads the marks (--dist loadgroup)
def pytest_collection_modifyitems(items):
    """Tests that share a module- or class-scoped fixture are put in one xdist group, named after the fixture.

    `make test` runs pytest-xdist with ``--dist loadgroup``: tests of one group go to one worker, the others
    wherever a worker is free. Without this a costly module fixture (a Monte-Carlo run, a render, the
    extension's zip) would be computed again in each worker that gets one of its tests. Tests linked through
    any shared fixture land in one group (union-find over the fixtures). Fixtures asked for at run time
    (``request.getfixturevalue``) are not seen: such tests name the fixtures as arguments instead. Without
    xdist the mark changes nothing.
    """
    parent: dict[str, str] = {}

    def find(x: str) -> str:
        while parent.setdefault(x, x) != x:
            x = parent[x]
        return x

    shared_of = {}
    for item in items:
        info = getattr(item, "_fixtureinfo", None)
        defs = info.name2fixturedefs.items() if info is not None else ()
        shared = sorted(f"{d[-1].baseid}::{name}" for name, d in defs if d and d[-1].scope in SHARED_SCOPES)
        for a in shared[1:]:
            parent[find(a)] = find(shared[0])
        shared_of[item] = shared
    for item, shared in shared_of.items():
        if shared:
            item.add_marker(pytest.mark.xdist_group(find(shared[0])))
