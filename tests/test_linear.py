"""The direct solvers behind solver.linear.factorize."""

import numpy as np
import pytest
import scipy.sparse as sp

from solver.linear import factorize, half_bandwidths


def _banded_matrix(n=300, kl=3, ku=5, seed=1):
    rng = np.random.default_rng(seed)
    diags = [rng.standard_normal(n - abs(k)) for k in range(-kl, ku + 1)]
    a = sp.diags(diags, list(range(-kl, ku + 1)), format="csr")
    return a + sp.identity(n, format="csr") * 8.0  # diagonally dominant: regular


def test_auto_takes_the_banded_lu_on_a_banded_matrix_and_agrees_with_superlu():
    a = _banded_matrix()
    assert half_bandwidths(a) == (3, 5)
    banded, superlu = factorize(a, "auto"), factorize(a, "superlu")
    assert banded.method == "banded" and superlu.method == "superlu"
    b = np.random.default_rng(2).standard_normal((300, 2))
    for rhs in (b[:, 0], b):
        x = banded.solve(rhs)
        # both are backward stable on a well-conditioned matrix (cond ~ 10): 1e-12
        assert np.abs(a @ x - rhs).max() < 1e-12
        assert np.abs(x - superlu.solve(rhs)).max() < 1e-12


def test_wide_matrices_stay_with_superlu():
    a = _banded_matrix().tolil()
    a[0, 299] = a[299, 0] = 0.5  # one far entry (a bordered row, a wide FE tangent)
    assert factorize(a.tocsr(), "auto").method == "superlu"


def test_singular_banded_matrix_raises_like_superlu():
    a = _banded_matrix().tolil()
    a[10, :] = 0.0
    for method in ("auto", "superlu"):
        with pytest.raises(RuntimeError):
            factorize(a.tocsr(), method)


def test_banded_lu_sums_duplicate_entries_of_a_non_canonical_matrix():
    """A COO-built matrix can hold one entry twice (assembly does); the banded path
    must sum them, as SuperLU does, and leave the caller's matrix untouched."""
    a = _banded_matrix()
    twice = np.repeat(np.arange(a.nnz), 2)  # every stored entry split in two halves
    dup = sp.csr_matrix((0.5 * a.data[twice], a.indices[twice], 2 * a.indptr), shape=a.shape)
    assert dup.nnz == 2 * a.nnz and not dup.has_canonical_format
    b = np.random.default_rng(4).standard_normal(300)
    nnz = dup.nnz
    x = factorize(dup, "auto").solve(b)
    assert dup.nnz == nnz
    assert np.abs(a @ x - b).max() < 1e-12
