"""Development code beside tests/ and bench/: synthetic scenes with known cameras and shapes.

Not part of the product: neither the wheel (pyproject's packages) nor the Blender extension (the manifest's
excludes) holds it. Importable as ``devkit`` from the repository root (tests/conftest.py puts the root on
sys.path, as for ``bench``).
"""
