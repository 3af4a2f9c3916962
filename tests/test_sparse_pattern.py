"""The gathers and the stored diagonal of solver.sparse_pattern, the blocks FreeBlocks
splits with them, and the OpenBLAS limit a path is followed under
(solver/blas_threads.py)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from threadpoolctl import ThreadpoolController, threadpool_info

import solver.sparse_pattern as sparse_pattern
from solver.blas_threads import sequential_openblas
from solver.model import Chirality, Loads
from solver.nonlinear import FreeBlocks
from solver.path import PathControls, follow_path
from solver.sparse_pattern import csr_on_pattern, diagonal, diagonal_positions, gather


def _random_symmetric(n: int = 300, density: float = 0.03, seed: int = 0) -> sp.csr_matrix:
    a = sp.random(n, n, density=density, random_state=seed, format="csr")
    a = (a + a.T).tocsr()
    a.sum_duplicates()
    a.sort_indices()
    return a


@pytest.mark.parametrize("parallel_from", [0, 1 << 20])
def test_gather_is_fancy_indexing(monkeypatch, parallel_from):
    """On numba's threads (every size from 0 on) and below the threshold alike."""
    monkeypatch.setattr(sparse_pattern, "PARALLEL_GATHER_MIN", parallel_from)
    rng = np.random.default_rng(1)
    source = rng.standard_normal(10_000)
    for index in (rng.integers(0, source.size, 7_000),
                  rng.integers(0, source.size, 7_000).astype(np.int32),
                  np.empty(0, dtype=np.int64)):
        assert np.array_equal(gather(source, index), source[index])


def test_the_stored_diagonal_is_scipys_with_and_without_missing_entries():
    """Positions found once give the same diagonal as scipy's scan, 0 where a_ii is
    not stored (half of this matrix's diagonal is left out)."""
    a = _random_symmetric()
    a.setdiag(np.where(np.arange(a.shape[0]) % 2 == 0, 3.0, 0.0))
    a.eliminate_zeros()
    positions = diagonal_positions(a.indptr, a.indices, a.shape[0])
    assert np.count_nonzero(positions < 0) == a.shape[0] // 2
    m = csr_on_pattern(a.data * 2.0, a.indptr, a.indices, a.shape, positions)
    assert np.array_equal(diagonal(m), m.diagonal())
    assert np.array_equal(diagonal(a), a.diagonal())  # no positions: scipy's own


def test_free_blocks_carry_their_diagonal():
    """H_ff from FreeBlocks.split is H[free][:, free] entry for entry, H_fc likewise,
    and its stored diagonal is its diagonal, on a second tangent of the pattern too."""
    h = _random_symmetric()
    h.setdiag(np.arange(1.0, h.shape[0] + 1.0))
    clamped = np.array([0, 5, 17, 299])
    blocks = FreeBlocks(h.shape[0], clamped)
    for scale in (1.0, -2.5):
        hs = csr_on_pattern(h.data * scale, h.indptr, h.indices, h.shape)
        h_ff, h_fc = blocks.split(hs)
        free = blocks.free
        assert (h_ff != hs[free][:, free]).nnz == 0
        assert (h_fc != hs[free][:, clamped]).nnz == 0
        assert np.array_equal(diagonal(h_ff), h_ff.diagonal())


def _openblas_threads() -> list[int]:
    return [d["num_threads"] for d in threadpool_info() if d["internal_api"] == "openblas"]


@pytest.mark.skipif(not _openblas_threads(), reason="numpy and scipy without OpenBLAS")
def test_a_path_is_followed_on_one_openblas_thread():
    """Inside follow_path every OpenBLAS runs one thread (the model sees it), and the
    limits from before (two threads here) come back after it."""
    with ThreadpoolController().select(internal_api="openblas").limit(limits=2):
        before = _openblas_threads()
        if max(before) < 2:
            pytest.skip("OpenBLAS runs one thread on this machine")
        _follow_a_spring(before)


def _follow_a_spring(before: list[int]) -> None:
    seen = []

    class Spring:
        """E = ½ (x0 − z)² + ½ x0²: one free dof, one clamped."""

        n_dofs, clamped = 2, np.array([1])

        def natural_state(self):
            return np.zeros(2)

        def clamp_values(self, n, z):
            return np.array([z])

        def energy(self, x):
            seen.append(_openblas_threads())
            return 0.5 * (x[0] - x[1]) ** 2 + 0.5 * x[0] ** 2

        def gradient(self, x):
            return np.array([2.0 * x[0] - x[1], x[1] - x[0]])

        def hessian(self, x):
            return sp.csr_matrix(np.array([[2.0, -1.0], [-1.0, 1.0]]))

        def loads(self, x, g):
            return Loads(0.0, float(g[1]), 0.0, -float(g[1]))

        def chirality(self, x):
            return Chirality(1.0, (), np.array([0.5]), np.array([1]))

    controls = PathControls(initial_step=0.5, max_step=0.5, z_scale=1.0)
    follow_path(Spring(), [(0.0, 0.0), (0.0, 1.0)], controls, linear_solver="superlu")
    assert seen and all(threads == [1] * len(before) for threads in seen)
    assert _openblas_threads() == before
    with sequential_openblas():
        assert _openblas_threads() == [1] * len(before)
    assert _openblas_threads() == before
