"""Trapeze's benchmarks: ``python -m bench`` (``make bench``) runs them all and writes docs/benchmarks.md.

Development code, not product: it lives in the repository and is neither part
of the installed ``trapeze`` package nor of the Blender extension. Run it and
import it from the repository root, as the top-level package ``bench`` (the
tests do, through tests/conftest.py); it uses Trapeze as the installed package
``trapeze``.
"""
