"""Trapeze's benchmarks: ``python -m bench`` (``make bench``) runs them all and writes docs/benchmarks.md.

Importable as ``trapeze.bench`` (tests use ``trapeze.bench.datasets``) and, from
the repository root, as ``bench``.
"""
