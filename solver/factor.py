"""The factor of a square sparse matrix, as the direct solvers hand it around."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

__all__ = ["Factor"]


@dataclass
class Factor:
    """A factorised square sparse matrix. ``solve(b)`` accepts (n,) or (n, k) arrays.
    ``negative_pivots``: the number of negative eigenvalues of a symmetric matrix (its
    inertia, from the LDLᵀ pivots), where the factorisation knows it; else None."""

    method: str
    solve: Callable[[np.ndarray], np.ndarray]
    shape: tuple[int, int]
    negative_pivots: int | None = None
