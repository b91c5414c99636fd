"""Makes the repository's development packages importable in every test.

``bench`` (the benchmarks and their baselines) lives in the repository but is
not part of the installed ``trapeze`` package or the Blender extension, so the
tests that reuse its scenes and statistics import it as the top-level package
``bench`` from the repository root, whichever way pytest was started.
"""

import os
import sys

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if REPO not in sys.path:
    sys.path.insert(0, REPO)
