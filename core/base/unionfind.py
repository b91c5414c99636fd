"""Disjoint sets (union-find), optionally with a ratio between each member and its root.

Used to split photos and shapes into independent groups, cameras into
independent linear systems, and a box's edge lengths into classes tied by
known ratios. The sets are small (tens of items), so there is no union by
rank; paths are not compressed so that the ratios stay exact products.
"""

from __future__ import annotations

from typing import Hashable


class UnionFind:
    """Items in disjoint sets; ``value(x) = ratio(x) * value(find(x))`` where ratios are given."""

    def __init__(self, items=()):
        self._parent: dict[Hashable, Hashable] = {}
        self._ratio: dict[Hashable, float] = {}  # of an item relative to its parent
        for x in items:
            self.add(x)

    def add(self, x) -> None:
        if x not in self._parent:
            self._parent[x] = x
            self._ratio[x] = 1.0

    def find(self, x):
        """The root of x's set (x joins as a set of its own if new)."""
        self.add(x)
        while self._parent[x] != x:
            x = self._parent[x]
        return x

    def ratio(self, x) -> float:
        """x relative to its root: the product of the ratios on the way up."""
        self.add(x)
        c = 1.0
        while self._parent[x] != x:
            c *= self._ratio[x]
            x = self._parent[x]
        return c

    def union(self, a, b, ratio: float = 1.0) -> bool:
        """Join a's set under b's root so that ``a = ratio * b``; False if already one set."""
        ra, rb = self.find(a), self.find(b)
        if ra == rb:
            return False
        self._ratio[ra] = ratio * self.ratio(b) / self.ratio(a)
        self._parent[ra] = rb
        return True

    def groups(self) -> dict:
        """Root -> members, both in the order the items were first added."""
        out: dict = {}
        for x in self._parent:
            out.setdefault(self.find(x), []).append(x)
        return out
