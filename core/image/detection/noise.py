"""An image's noise level, robust to its edges."""

from __future__ import annotations

import numpy as np


def noise_sigma(grey: np.ndarray) -> float:
    """The image noise (grey levels, std) from the finest Laplacian's median absolute value (Immerkaer 1996's
    idea, robust to edges by the median)."""
    lap = grey[1:-1, 1:-1] * 4 - grey[:-2, 1:-1] - grey[2:, 1:-1] - grey[1:-1, :-2] - grey[1:-1, 2:]
    return float(1.4826 * np.median(np.abs(lap)) / np.sqrt(20.0))
