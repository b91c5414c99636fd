"""Makes the repository's development packages importable in every test.

``bench`` (the benchmarks and their baselines) lives in the repository but is
not part of the installed ``trapeze`` package or the Blender extension, so the
tests that reuse its scenes and statistics import it as the top-level package
``bench`` from the repository root, whichever way pytest was started; helpers
that both test trees share (``import_graph``) are imported from tests/.
"""

import os
import sys

TESTS = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(TESTS)
# The repository root for `bench`; tests/ itself for helpers the test trees share (import_graph).
for path in (REPO, TESTS):
    if path not in sys.path:
        sys.path.insert(0, path)
