"""The detected segments of one image: ends, points along the edge, their variance across."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Segments:
    """Detected segments of one image, full-resolution project pixels.

    ``p0``, ``p1``: (N, 2) end points; ``points[i]``: (k, 2) points along segment i, every few px, on the
    edge; ``var_across[i]``: (k,) their variance across the edge (px^2); ``normal``: (N, 2) unit normals
    pointing along the edge's gradient (dark to light); ``size``: (W, H) of the image.
    """

    p0: np.ndarray
    p1: np.ndarray
    points: list = field(default_factory=list)
    var_across: list = field(default_factory=list)
    normal: np.ndarray | None = None
    size: tuple = (0, 0)
    factor: int = 1

    def __len__(self) -> int:
        return len(self.p0)

    @property
    def length(self) -> np.ndarray:
        return np.hypot(*(self.p1 - self.p0).T)

    def subset(self, keep) -> "Segments":
        idx = np.flatnonzero(np.asarray(keep)) if np.asarray(keep).dtype == bool else np.asarray(keep, int)
        return Segments(self.p0[idx], self.p1[idx], [self.points[i] for i in idx], [self.var_across[i] for i in idx],
                        None if self.normal is None else self.normal[idx], self.size, self.factor)

    @classmethod
    def from_endpoints(cls, p0, p1, size, factor=1) -> "Segments":
        """Segments known by their ends only (another detector's output): the ends are the points, 1 px^2 across."""
        p0, p1 = np.asarray(p0, float).reshape(-1, 2), np.asarray(p1, float).reshape(-1, 2)
        pts = [np.array([a, b]) for a, b in zip(p0, p1)]
        t = p1 - p0
        n = np.column_stack([-t[:, 1], t[:, 0]]) / np.maximum(np.hypot(*t.T), 1e-12)[:, None]
        return cls(p0, p1, pts, [np.ones(2) for _ in pts], n, tuple(size), factor)
