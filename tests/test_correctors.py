"""The path follower's corrector from soft states (solver/correctors.py): which solver
goes first, and the fallbacks, on the curved soft valley of tests/test_newton.py."""

from __future__ import annotations

import numpy as np
import pytest
from test_newton import CurvedSoftValley

from solver.constrained import soft_mode_solve
from solver.correctors import _correct
from solver.newton import FreeBlocks, NewtonControls, newton_solve
from solver.path_controls import PathControls

CONTROLS = PathControls(newton=NewtonControls(tolerance=1e-10), descent_corrector=0)
MODE = np.array([1.0, 0.0])  # the valley's soft direction q, over the free dofs (q, p)


def _corrected(model, y, newton_first, fallback=True):
    blocks = FreeBlocks(model.n_dofs, model.clamped)
    return _correct(model, y, CONTROLS, "superlu", blocks, soft=True,
                    soft_mode=(MODE, model.eps), max_move=0.5, fallback=fallback,
                    newton_first=newton_first)


def test_newton_first_takes_newtons_equilibrium_where_it_converges():
    """A mildly soft valley (ε = 0.05) from a start 0.01 off its equilibrium along q:
    Newton converges, and the corrector returns Newton's result with its iterations.
    The split first converges to the same equilibrium by its own, different count of
    factorisations. Measured: Newton 7 iterations, the split 5 here."""
    m = CurvedSoftValley(eps=0.05)
    w = 0.2 ** 3 + m.eps * 0.2  # the equilibrium q = 0.2
    y = np.array([0.21, m.c * 0.21 ** 2, w])
    newton = newton_solve(m, y, CONTROLS.newton, "superlu")
    split = soft_mode_solve(m, y, MODE, m.eps, 0.5, CONTROLS.newton, "superlu")
    assert newton.converged and split.converged
    assert newton.iterations != split.iterations  # else the test could not tell them apart
    first = _corrected(m, y, newton_first=True)
    assert first.converged and first.iterations == newton.iterations
    assert first.x[0] == pytest.approx(0.2, abs=1e-9)
    later = _corrected(m, y, newton_first=False)
    assert later.converged and later.iterations == split.iterations


def test_newton_first_falls_back_to_the_split_where_newton_fails():
    """The very soft valley (ε = 1e-10) with the clamp moved: Newton's first step along
    q is r/ε = 1e7 and it fails (tests/test_newton.py). On a step's first try
    (fallback=False) that fails the step, to be cut; on a retry the split from the same
    start then finds q = 0.1, and the corrector's count is both solvers' iterations."""
    m = CurvedSoftValley()
    y = np.array([0.0, 0.0, 1e-3])
    newton = newton_solve(m, y, CONTROLS.newton, "superlu")
    assert not newton.converged
    split = soft_mode_solve(m, y, MODE, m.eps, 0.5, CONTROLS.newton, "superlu")
    res = _corrected(m, y, newton_first=True)
    assert res.converged and res.x[0] == pytest.approx(0.1, abs=1e-8)
    assert res.iterations == newton.iterations + split.iterations
    first_try = _corrected(m, y, newton_first=True, fallback=False)
    assert not first_try.converged and first_try.iterations == newton.iterations


def test_split_first_ratio_must_lie_within_the_soft_ratio():
    """The split leads on the softest states only: split_first_ratio ∈ [0, soft_ratio]."""
    assert PathControls().split_first_ratio <= PathControls().soft_ratio
    with pytest.raises(ValueError, match="split_first_ratio"):
        PathControls(soft_ratio=0.05, split_first_ratio=0.1)
    with pytest.raises(ValueError, match="split_first_ratio"):
        PathControls(split_first_ratio=-0.01)
