"""What the nonlinear solvers on the free dofs of a ``ClampedModel`` share.

The solvers (solver.newton.newton_solve, solver.descent.minimize_energy,
solver.constrained.constrained_minimum and soft_mode_solve) take one set of settings
(:class:`NewtonControls`), return one result (:class:`NewtonResult`), split the tangent
into its free and clamped blocks the same way (:class:`FreeBlocks`) and share one
convergence test, defined here.

Convergence (all): ‖g_f‖ ≤ tol · max(‖g_c‖, force_floor), i.e. relative to the reaction
scale at the clamps, in the units of the gradient (N for the FE rod). An absolute
tolerance fails on the nearly incompressible rod, whose residual stagnates near 2.5e-8 N
(docs/design-notes.md). When the residual has reached its round-off floor — it stopped falling
(less than a factor 2 in one iteration) while already below ``stagnation_ratio · tol ·
scale`` — the state is accepted and flagged ``stagnated``. A residual at the level
floating point cannot resolve (10·eps·sqrt(n_f)·max|H_ii|·max|x|) is accepted as
'roundoff' (the natural state, where the reactions are round-off themselves).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from solver.linear import Factor, factorize
from solver.sparse_pattern import (
    KnownPattern,
    as_csr,
    csr_on_pattern,
    diagonal,
    diagonal_positions,
    gather,
)

__all__ = [
    "FreeBlocks",
    "NewtonControls",
    "NewtonResult",
    "residual_resolution",
    "set_clamps",
]

_EPS = np.finfo(float).eps


@dataclass(frozen=True)
class NewtonControls:
    """Settings of the nonlinear solvers.

    tolerance         ‖g_f‖ ≤ tolerance · max(‖g_c‖, force_floor) means converged.
    max_iterations    Newton iterations (factorisations) before giving up.
    force_floor       lower bound of the reaction scale, in gradient units (N): the test
                      is relative, but a state with zero reactions still needs a scale.
    stagnation_ratio  a residual that stopped decreasing is accepted below
                      stagnation_ratio · tolerance · scale (round-off floor); 0 disables.
    armijo            sufficient-decrease constant of the line search.
    max_backtracks    halvings of the step in the line search (2^-10 ≈ 1e-3 by default).
    descent_iterations  iteration budget of solver.descent.minimize_energy (a snap can travel far:
                      the injection of the 3D ci rod took 1 727 iterations; 1 000, the
                      earlier budget, stopped it unconverged).
    chord_steps       minimize_energy takes up to this many extra descent steps with
                      each factorisation (see solver.descent._chord_steps); 0: one per step.
    retract           move by the model's ``retract(x, dx)`` when it has one (the FE
                      rod's exact section rotations, solver/model.py), else by x + dx.
    extrapolate       minimize_energy doubles a well-predicted step while the
                      energy keeps falling along it (energy evaluations only).
    stall_iterations  solver.newton.newton_solve gives up ('diverging') after this many
                      iterations in a row that did not halve the residual, while it is
                      > 1e4× the tolerance; 0 never. For a path follower, whose cut step
                      is cheaper than a slow Newton (the path sets 3).
    """

    tolerance: float = 1e-8
    max_iterations: int = 20
    force_floor: float = 1e-12
    stagnation_ratio: float = 1e3
    armijo: float = 1e-4
    max_backtracks: int = 10
    descent_iterations: int = 5000
    stall_iterations: int = 0
    chord_steps: int = 4
    retract: bool = True
    extrapolate: bool = True


@dataclass
class NewtonResult:
    """Outcome of a nonlinear solve.

    x               final dof vector (the last accepted iterate when not converged).
    converged       the convergence test (or the stagnation test) passed.
    iterations      number of tangent factorisations performed.
    reason          converged: 'converged', 'stagnated', 'roundoff'; failed:
                    'max_iterations', 'nan', 'inadmissible', 'singular', 'line_search'.
    residuals       ‖g_f‖ at each iterate, N.
    reaction        ‖g_c‖ at the final iterate, N.
    energy          E at the final iterate, N·mm.
    gradient        g at the final iterate.
    backtracks      total line-search halvings.
    """

    x: np.ndarray
    converged: bool
    iterations: int
    reason: str
    residuals: list[float] = field(default_factory=list)
    reaction: float = math.nan
    energy: float = math.nan
    gradient: np.ndarray | None = None
    backtracks: int = 0

    @property
    def stagnated(self) -> bool:
        return self.reason == "stagnated"


class FreeBlocks:
    """Split a tangent into its free-free and free-clamped blocks, fast.

    The models' Hessians keep one sparsity pattern, so the positions of H_ff and H_fc in
    H.data are computed once (by extracting a matrix whose data are the entry numbers)
    and every later split is two gathers. A changed pattern is detected and re-mapped.
    A model that assembles straight into the blocks (``hessian_blocks(x, blocks)``, the
    FE rod's compiled kernel) is asked for them by :meth:`tangent` once its pattern is
    mapped: no gathers at all.
    """

    def __init__(self, n_dofs: int, clamped: np.ndarray):
        mask = np.ones(n_dofs, dtype=bool)
        mask[np.asarray(clamped, dtype=int)] = False
        self.n_dofs = n_dofs
        self.free = np.flatnonzero(mask)
        self.clamped = np.flatnonzero(~mask)
        self._pattern = None  # the KnownPattern of the mapped H
        self._maps = None
        self.layout_key = None  # a new object for every mapping (see hessian_blocks)

    def _build(self, h: sp.csr_matrix) -> None:
        numbered = sp.csr_matrix(
            (np.arange(1, h.nnz + 1, dtype=float), h.indices, h.indptr), shape=h.shape
        )
        maps = []
        for cols in (self.free, self.clamped):
            sub = numbered[self.free][:, cols].tocsr()
            sub.sort_indices()
            shape = (self.free.size, cols.size)
            on_diagonal = (diagonal_positions(sub.indptr, sub.indices, shape[0])
                           if cols is self.free else None)
            maps.append((sub.data.astype(np.int64) - 1, sub.indices.copy(), sub.indptr.copy(),
                         shape, on_diagonal))
        self._pattern = KnownPattern(h)
        self._maps = maps
        self.layout_key = object()

    def split(self, h: sp.spmatrix) -> tuple[sp.csr_matrix, sp.csr_matrix]:
        """(H_ff, H_fc) of the full tangent ``h``. Every split of one pattern shares
        the blocks' index arrays, so that the linear solver knows them by identity."""
        h = as_csr(h)
        if not h.has_canonical_format:
            h = h.copy()
            h.sum_duplicates()
        if self._pattern is None or not self._pattern.matches(h):
            self._build(h)
        out = []
        for take, indices, indptr, shape, on_diagonal in self._maps:
            out.append(csr_on_pattern(gather(h.data, take), indptr, indices, shape,
                                      on_diagonal))
        return out[0], out[1]

    def maps_pattern(self, indptr: np.ndarray, indices: np.ndarray) -> bool:
        """Is (indptr, indices) the pattern these blocks have mapped?"""
        return self._pattern is not None and self._pattern.matches_arrays(indptr, indices)

    @property
    def indptrs(self) -> tuple[np.ndarray, np.ndarray]:
        """The row pointers of the mapped H_ff and H_fc."""
        return self._maps[0][2], self._maps[1][2]

    def entry_order(self) -> np.ndarray:
        """The permutation (nnz,) of the mapped pattern's entries that puts H_ff's first
        (in its CSR order), then H_fc's, then the clamped rows'."""
        take_ff, take_fc = self._maps[0][0], self._maps[1][0]
        order = np.full(self._pattern.indices.size, -1, dtype=np.int64)
        order[take_ff] = np.arange(take_ff.size)
        order[take_fc] = take_ff.size + np.arange(take_fc.size)
        rest = order < 0
        order[rest] = take_ff.size + take_fc.size + np.arange(int(rest.sum()))
        return order

    def tangent(self, model, x: np.ndarray) -> tuple[sp.csr_matrix, sp.csr_matrix]:
        """(H_ff, H_fc) of ``model``'s Hessian at x: the numbers of
        ``split(model.hessian(x))``, assembled straight into the blocks where the model
        can (``hessian_blocks``; after a first split has mapped its pattern)."""
        assemble = getattr(model, "hessian_blocks", None)
        if assemble is None or self._maps is None:
            return self.split(model.hessian(x))
        out = []
        for (_, indices, indptr, shape, on_diagonal), data in zip(
                self._maps, assemble(x, self), strict=True):
            out.append(csr_on_pattern(data, indptr, indices, shape, on_diagonal))
        return out[0], out[1]


def set_clamps(model, x: np.ndarray, n: float, z: float) -> np.ndarray:
    """A copy of ``x`` with the clamped dofs at their values for the state (n, z)."""
    y = np.array(x, dtype=float, copy=True)
    y[model.clamped] = model.clamp_values(n, z)
    return y


def _finite_energy(model, x: np.ndarray) -> float:
    e = float(model.energy(x))
    return e if math.isfinite(e) else math.inf


def _energy_noise(e: float) -> float:
    """Round-off level of an energy value: changes below it are not measurable."""
    return 100.0 * _EPS * abs(e)


def _scale(g: np.ndarray, blocks: FreeBlocks, controls: NewtonControls) -> float:
    return max(float(np.linalg.norm(g[blocks.clamped])), controls.force_floor)


def _try_factorize(matrix: sp.spmatrix, method: str) -> Factor | None:
    try:
        factor = factorize(matrix, method)
    except (RuntimeError, ValueError, np.linalg.LinAlgError):
        return None  # exactly singular tangent
    return factor


def _start(model, x0: np.ndarray):
    """(x, E, g, None) at a copy of x0, or (x, E, g, result) with the failed NewtonResult
    when E is inf (an inverted element) or g is not finite."""
    x = np.array(x0, dtype=float, copy=True)
    e = _finite_energy(model, x)
    if not math.isfinite(e):
        return x, e, None, NewtonResult(x, False, 0, "inadmissible", energy=e)
    g = np.asarray(model.gradient(x), dtype=float)
    if not np.all(np.isfinite(g)):
        return x, e, g, NewtonResult(x, False, 0, "nan", energy=e)
    return x, e, g, None


def _diverging(residuals: list[float], scale: float, controls: NewtonControls) -> bool:
    """stall_iterations iterations without halving the residual, far (> 1e4×) from the
    tolerance: quadratic convergence is not in sight."""
    k = controls.stall_iterations
    last = residuals[-(k + 1):]
    return (k > 0 and len(last) == k + 1
            and all(b > 0.5 * a for a, b in zip(last[:-1], last[1:], strict=True))
            and last[-1] > 1e4 * controls.tolerance * scale)


def _converged(residuals: list[float], scale: float, controls: NewtonControls,
               stagnation: bool = True) -> str:
    """'converged', 'stagnated' or '' from the residual history."""
    r = residuals[-1]
    if r <= controls.tolerance * scale:
        return "converged"
    if (
        stagnation
        and controls.stagnation_ratio > 0
        and len(residuals) >= 2
        and r > 0.5 * residuals[-2]
        and r <= controls.stagnation_ratio * controls.tolerance * scale
    ):
        return "stagnated"
    return ""


def residual_resolution(model, x: np.ndarray, blocks: FreeBlocks,
                        controls: NewtonControls) -> float:
    """The smallest free residual ‖g_f‖ (N) the solvers resolve at x: the larger of the
    convergence bound tolerance·max(‖g_c‖, force_floor) and the round-off level of the
    forces (see _roundoff_level). A state whose residual is below it is an equilibrium
    as far as any solver here can tell."""
    g = np.asarray(model.gradient(x), dtype=float)
    h_ff, _ = blocks.tangent(model, x)
    return max(controls.tolerance * _scale(g, blocks, controls), _roundoff_level(h_ff, x))


def _roundoff_level(h_ff: sp.csr_matrix, x: np.ndarray) -> float:
    """‖g_f‖ that floating point cannot resolve, N: forces are differences of terms of
    size K·|x| (stiffness times coordinates), each known to eps, summed in a norm over
    n_f dofs: 10·eps·sqrt(n_f)·max|H_ii|·max|x|. A residual this small is converged
    whatever the reactions (e.g. at the natural state, where they are round-off too)."""
    n_f = h_ff.shape[0]
    if n_f == 0:
        return math.inf
    diag = float(np.max(np.abs(diagonal(h_ff))))
    return 10.0 * _EPS * math.sqrt(n_f) * diag * float(np.max(np.abs(x)))


def _moved(model, x: np.ndarray, f: np.ndarray, p: np.ndarray,
           controls: NewtonControls) -> np.ndarray:
    """x moved by the step p of the free dofs ``f`` (clamps kept): ``model.retract`` if
    the model has one and ``controls.retract``, else x + p."""
    if controls.retract and hasattr(model, "retract"):
        dx = np.zeros_like(x)
        dx[f] = p
        return model.retract(x, dx)
    y = x.copy()
    y[f] += p
    return y
