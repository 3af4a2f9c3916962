"""CSR matrices on a fixed sparsity pattern, known by the identity of its arrays.

The tangents of a path share one pattern per mesh (and one per split block), and the
solver's layers ask again and again whether a matrix has the pattern they mapped. On
the 78 k-dof rod (13 M entries) each comparison of the index arrays took ~10 ms and
scipy's canonical-format scan as long, several of each per Newton iteration. The
helpers here keep the pattern's arrays as the same objects from the assembler to the
factorisation, so that the answer is an ``is``. A pattern handed out is never changed
in place.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp


def csr_on_pattern(data: np.ndarray, indptr: np.ndarray, indices: np.ndarray,
                   shape: tuple[int, int]) -> sp.csr_matrix:
    """The CSR matrix (data, indices, indptr), flagged canonical (the caller's pattern
    is sorted and has no duplicates), whose index arrays are ``indptr`` and ``indices``
    themselves: scipy's constructor hands back new array objects for them."""
    m = sp.csr_matrix((data, indices, indptr), shape=shape)
    if m.indices.dtype == indices.dtype and m.indptr.dtype == indptr.dtype:
        m.indices, m.indptr = indices, indptr
    m.has_sorted_indices = True
    m.has_canonical_format = True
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
        if a.indptr is self._given[0] and a.indices is self._given[1]:
            return True
        return (self.indptr.shape == a.indptr.shape
                and self.indices.shape == a.indices.shape
                and np.array_equal(self.indptr, a.indptr)
                and np.array_equal(self.indices, a.indices))


def as_csr(matrix: sp.spmatrix) -> sp.csr_matrix:
    """``matrix`` itself when it is CSR already: ``sp.csr_matrix(m)`` makes a new object
    that forgets ``has_canonical_format``, and the next test of it scans the indices."""
    if isinstance(matrix, sp.csr_matrix):
        return matrix
    return sp.csr_matrix(matrix)
