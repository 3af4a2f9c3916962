"""CSR matrices on a fixed sparsity pattern, known by the identity of its arrays.

The tangents of a path share one pattern per mesh (and one per split block), and the
solver's layers ask again and again whether a matrix has the pattern they mapped. On
the 78 k-dof rod (13 M entries) each comparison of the index arrays took ~10 ms and
scipy's canonical-format scan as long, several of each per Newton iteration. The
helpers here keep the pattern's arrays as the same objects from the assembler to the
factorisation, so that the answer is an ``is``. A pattern handed out is never changed
in place.

The blocks a solver takes from a tangent are gathers of its entries (:func:`gather`),
on both cores: on that rod a Newton iteration gathered 13 M entries for H_ff and 6.5 M
for its upper triangle (41 and 36 ms with numpy's fancy indexing, 17 and 9 ms here),
and scanned every row for the diagonal (15 ms; :func:`diagonal` reads it from stored
positions).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numba import njit, prange


@njit(parallel=True, cache=True, nogil=True)
def _gather(source, index, out):
    for i in prange(index.size):
        out[i] = source[index[i]]


#: Below this many entries :func:`gather` is numpy's own (one thread). A parallel region
#: waits for its slowest thread, and on a busy machine a worker thread may wait a time
#: slice to be scheduled: the Kirchhoff rod's 57 k-entry gathers (7 936 of them in the
#: paper's protocol, both cores busy with other runs) took 0.87 ms on average on numba's
#: threads, against a median of 0.13 ms and 0.06 ms with fancy indexing.
PARALLEL_GATHER_MIN = 1 << 20


def gather(source: np.ndarray, index: np.ndarray, out: np.ndarray | None = None
           ) -> np.ndarray:
    """``source[index]`` for a 1-D float array and an integer index array: on numba's
    threads from PARALLEL_GATHER_MIN entries on, else numpy's fancy indexing (a copy,
    bit for bit the same either way); into ``out`` (index.size,) when given."""
    if index.size < PARALLEL_GATHER_MIN:
        if out is None:
            return source[index]
        np.take(source, index, out=out)
        return out
    if out is None:
        out = np.empty(index.size, dtype=source.dtype)
    _gather(np.ascontiguousarray(source), np.ascontiguousarray(index), out)
    return out


def diagonal_positions(indptr: np.ndarray, indices: np.ndarray, n: int) -> np.ndarray:
    """Positions in ``data`` of the diagonal entries a_ii of a canonical CSR pattern
    (n, ·), −1 where a_ii is not stored."""
    rows = np.repeat(np.arange(n), np.diff(indptr)[:n])
    on = np.flatnonzero(indices[:rows.size] == rows)
    positions = np.full(n, -1, dtype=np.int64)
    positions[rows[on]] = on
    return positions


def diagonal(a: sp.csr_matrix) -> np.ndarray:
    """The diagonal of ``a``: from the positions :func:`csr_on_pattern` stored with it
    when it has them, else scipy's scan of every row."""
    positions = getattr(a, "diagonal_positions", None)
    if positions is None:
        return a.diagonal()
    return np.where(positions >= 0, a.data[positions], 0.0)


def csr_on_pattern(data: np.ndarray, indptr: np.ndarray, indices: np.ndarray,
                   shape: tuple[int, int],
                   diagonal_at: np.ndarray | None = None) -> sp.csr_matrix:
    """The CSR matrix (data, indices, indptr), flagged canonical (the caller's pattern
    is sorted and has no duplicates), whose index arrays are ``indptr`` and ``indices``
    themselves: scipy's constructor hands back new array objects for them.
    ``diagonal_at``: the pattern's :func:`diagonal_positions`, kept with the matrix as
    ``diagonal_positions`` for :func:`diagonal`."""
    m = sp.csr_matrix((data, indices, indptr), shape=shape)
    if m.indices.dtype == indices.dtype and m.indptr.dtype == indptr.dtype:
        m.indices, m.indptr = indices, indptr
    m.has_sorted_indices = True
    m.has_canonical_format = True
    if diagonal_at is not None:
        m.diagonal_positions = diagonal_at
    return m


class KnownPattern:
    """The CSR pattern of a matrix seen once: a copy of its index arrays, and the arrays
    themselves, so that a later matrix on the same arrays is matched with ``is`` and
    any other by comparing the copy."""

    def __init__(self, a: sp.csr_matrix):
        self.indptr, self.indices = a.indptr.copy(), a.indices.copy()
        self._given = (a.indptr, a.indices)

    def matches(self, a: sp.csr_matrix) -> bool:
        """Has ``a`` this pattern?"""
        return self.matches_arrays(a.indptr, a.indices)

    def matches_arrays(self, indptr: np.ndarray, indices: np.ndarray) -> bool:
        """Is (indptr, indices) this pattern?"""
        if indptr is self._given[0] and indices is self._given[1]:
            return True
        return (self.indptr.shape == indptr.shape
                and self.indices.shape == indices.shape
                and np.array_equal(self.indptr, indptr)
                and np.array_equal(self.indices, indices))


def as_csr(matrix: sp.spmatrix) -> sp.csr_matrix:
    """``matrix`` itself when it is CSR already: ``sp.csr_matrix(m)`` makes a new object
    that forgets ``has_canonical_format``, and the next test of it scans the indices."""
    if isinstance(matrix, sp.csr_matrix):
        return matrix
    return sp.csr_matrix(matrix)
