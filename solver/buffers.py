"""Reused arrays for the large per-iteration data of a path: a tangent's entries and the
upper triangle PARDISO factorises.

Each Newton iteration on the default mesh makes a 105 MB array for the tangent's
entries and a 52 MB one for PARDISO's upper triangle. A fresh array of that size is
mapped by the kernel page by page as it is first written: 0.077 s for 105 MB with
transparent huge pages and 0.115 s without, against 0.018 s to zero one that is
already mapped (`python benchmarks/newton.py buffers`, on a quiet 2-core machine).
So the arrays are kept and handed out again, once nothing outside the pool holds them.

Whether anything does is read from the array's reference count (CPython): a matrix
built on the array, a view of it or a factor that keeps it, all hold a reference, so an
array is only reused when no result made from it is alive, and no result ever changes
under its holder.
"""

from __future__ import annotations

import sys

import numpy as np

__all__ = ["BufferPool"]


def _references_when_free() -> int:
    """What sys.getrefcount reports for a pooled array that nothing else holds, in the
    pool's own loop (its slot in the list, the loop's name, getrefcount's argument: 3 on
    CPython 3.11–3.13; measured, not assumed, since interpreters differ in which
    references a loop takes)."""
    probe = [np.empty(1)]
    for array in probe:
        return sys.getrefcount(array)
    raise AssertionError("unreachable")


_FREE_REFERENCES = _references_when_free()


class BufferPool:
    """Float arrays (float64) kept for reuse; ``keep``: how many at most.

    :meth:`zeros` and :meth:`empty` hand out an array of the asked size that nothing
    else references, or a new one (kept while the pool has room). Sizes below
    ``min_size`` entries are always new: the pool is for arrays whose first touch costs
    more than zeroing them again.
    """

    def __init__(self, keep: int = 4, min_size: int = 1 << 20):
        self.keep = int(keep)
        self.min_size = int(min_size)
        self._arrays: list[np.ndarray] = []
        self.reused = 0  # arrays handed out again
        self.made = 0  # new arrays of at least min_size

    def empty(self, size: int) -> np.ndarray:
        """An array of ``size`` entries, its values unspecified."""
        size = int(size)
        if size < self.min_size:
            return np.empty(size)
        for array in self._arrays:
            if array.size == size and sys.getrefcount(array) <= _FREE_REFERENCES:
                self.reused += 1
                return array
        array = np.empty(size)
        self.made += 1
        if len(self._arrays) < self.keep:
            self._arrays.append(array)
        return array

    def zeros(self, size: int) -> np.ndarray:
        """An array of ``size`` zeros."""
        if int(size) < self.min_size:
            return np.zeros(int(size))
        array = self.empty(size)
        array.fill(0.0)
        return array
