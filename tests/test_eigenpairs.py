"""The lowest eigenpairs of a state's tangent (solver/stability.py): PARDISO's inertia,
and the eigenpairs carried from the last state by block inverse iteration
(ritz_eigenpairs) against ARPACK's Lanczos (lowest_eigenpairs)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from solver.linear import DirectSolver, pardiso_available
from solver.nonlinear import FreeBlocks
from solver.stability import (
    RITZ_BLOCK,
    RITZ_ITERATIONS,
    RITZ_REFRESH,
    RITZ_TOLERANCE,
    linearise,
    lowest_eigenpairs,
    ritz_eigenpairs,
)

pytestmark = pytest.mark.skipif(not pardiso_available(), reason="needs pypardiso")

N = 600


def _chain(shift: float = 0.0, soft: float = 1e-4) -> sp.csr_matrix:
    """A free–free spring chain (stiffness 1 N/mm) held at its first node by a soft
    spring: eigenvalues from ~1e-7 to 4 N/mm, the lowest ones close together (relative
    gaps of a few), as a rod's bending modes are. ``shift`` stiffens the springs along
    the chain unevenly, a change of state."""
    k = 1.0 + shift * np.sin(np.arange(N) / 17.0) ** 2
    main = np.zeros(N)
    main[:-1] += k[:-1]
    main[1:] += k[:-1]
    main[0] += soft
    return sp.diags([main, -k[:-1], -k[:-1]], [0, 1, -1], format="csr")


class FixedTangent:
    """A model whose tangent is a given matrix (its last dof clamped)."""

    def __init__(self, h: sp.csr_matrix):
        self.h = sp.bmat([[h, None], [None, sp.identity(1)]], format="csr")
        self.n_dofs = self.h.shape[0]
        self.clamped = np.array([self.n_dofs - 1])

    def hessian(self, x):
        return self.h


def test_pardiso_reports_the_inertia():
    """The LDLᵀ factor's negative pivots are the negative eigenvalues: a chain shifted
    by −σ has exactly as many eigenvalues below σ, counted densely (σ between two
    eigenvalues, far from both compared with round-off)."""
    h = _chain()
    w = np.linalg.eigvalsh(h.toarray())
    sigma = 0.5 * (w[4] + w[5])
    factor = DirectSolver("pardiso").factorize(h - sigma * sp.identity(N, format="csr"))
    assert factor.negative_pivots == 5
    assert DirectSolver("pardiso").factorize(h).negative_pivots == 0


def test_ritz_eigenpairs_from_the_last_state_match_lanczos():
    """From the lowest RITZ_BLOCK eigenvectors of one chain, those of the changed chain
    in at most RITZ_ITERATIONS block solves, within the bound the residual test gives
    (an eigenvalue lies within RITZ_TOLERANCE/(1 − RITZ_TOLERANCE) of each, relative),
    and at most a quarter of Lanczos's solves."""
    _, start = lowest_eigenpairs(_chain(), None, RITZ_BLOCK, "superlu")
    changed = _chain(shift=0.05)
    solver = DirectSolver("pardiso")
    factor = solver.factorize(changed)
    calls = []

    def solve(b):
        calls.append(1)
        return factor.solve(b)

    counted = type(factor)(factor.method, solve, factor.shape, factor.negative_pivots)
    found = ritz_eigenpairs(counted, start, 3)
    assert found is not None
    values, vectors = found
    exact = np.linalg.eigvalsh(changed.toarray())[:3]
    bound = RITZ_TOLERANCE / (1 - RITZ_TOLERANCE)
    assert np.all(np.abs(values - exact) <= bound * exact)
    assert len(calls) <= RITZ_ITERATIONS
    assert vectors.shape == start.shape
    lanczos = []
    op = type(factor)(factor.method, lambda b: (lanczos.append(1), factor.solve(b))[1],
                      factor.shape)
    lowest_eigenpairs(changed, op, 3, solver)
    assert len(lanczos) >= 4 * len(calls)


def test_linearise_carries_the_eigenpairs_and_refreshes_them():
    """Along a path of changing chains: the first state by Lanczos, the next
    RITZ_REFRESH from the state before (ritz_age 1, 2, …), then Lanczos again; the
    lowest eigenvalue each time within the residual bound of the dense one."""
    blocks = None
    solver = DirectSolver("pardiso")
    previous = None
    ages = []
    for i in range(RITZ_REFRESH + 2):
        h = _chain(shift=0.01 * i)
        model = FixedTangent(h)
        blocks = blocks or FreeBlocks(model.n_dofs, model.clamped)
        lin = linearise(model, np.zeros(model.n_dofs), blocks, solver, True, 3, previous)
        exact = np.linalg.eigvalsh(h.toarray())[0]
        assert abs(lin.min_eigenvalue - exact) <= RITZ_TOLERANCE * exact
        ages.append(lin.ritz_age)
        previous = lin
    assert ages == [0, *range(1, RITZ_REFRESH + 1), 0]


def test_an_indefinite_tangent_goes_to_lanczos():
    """Where the inertia shows a negative eigenvalue the block start is not used: the
    critical mode of an unstable state comes from Lanczos (ritz_age 0), negative."""
    solver = DirectSolver("pardiso")
    stable = FixedTangent(_chain())
    blocks = FreeBlocks(stable.n_dofs, stable.clamped)
    first = linearise(stable, np.zeros(stable.n_dofs), blocks, solver, True, 3)
    w = np.linalg.eigvalsh(_chain().toarray())
    unstable = FixedTangent(_chain() - 0.5 * (w[0] + w[1]) * sp.identity(N, format="csr"))
    lin = linearise(unstable, np.zeros(unstable.n_dofs), blocks, solver, True, 3, first)
    assert lin.factor.negative_pivots == 1
    assert lin.ritz_age == 0 and lin.min_eigenvalue < 0 and not lin.stable
