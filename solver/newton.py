"""Equilibrium and energy-minimisation solvers on the free dofs of a ``ClampedModel``.

Four solvers share one convergence test and one block split of the tangent:

- :func:`newton_solve` — Newton's method for g_f(x) = 0 at fixed clamp values, with a
  backtracking line search. Used along a stable branch: it finds the equilibrium nearest
  the predictor, whatever its stability (the path follower checks stability afterwards).
- :func:`minimize_energy` — a Levenberg–Marquardt (eigen-shifted Newton) descent used to
  leave an unstable state after a snap. It only ever lowers the energy, so it cannot fall
  back onto the saddle it started below (see the docstring for the measured reason).
- :func:`constrained_minimum` — Newton on E with one linear constraint (bordered
  tangent): the minima at a fixed amplitude of a critical mode, which the snap follows.
- :func:`soft_mode_solve` — the equilibrium near a state with one very soft mode: the
  constrained minima at amplitudes of that mode, the amplitude moved until the
  constraint's multiplier vanishes (the path follower's corrector on soft stretches).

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
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from solver.linear import Factor, factorize

__all__ = [
    "NewtonControls",
    "NewtonResult",
    "FreeBlocks",
    "newton_solve",
    "minimize_energy",
    "constrained_minimum",
    "ConstrainedResult",
    "soft_mode_solve",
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
    descent_iterations  iteration budget of :func:`minimize_energy` (a snap can travel far:
                      the injection of the 3D ci rod took 1 727 iterations; 1 000, the
                      earlier budget, stopped it unconverged).
    chord_steps       :func:`minimize_energy` takes up to this many extra descent steps
                      with each factorisation (see _chord_steps); 0: one per step.
    retract           move by the model's ``retract(x, dx)`` when it has one (the FE
                      rod's exact section rotations, solver/model.py), else by x + dx.
    extrapolate       :func:`minimize_energy` doubles a well-predicted step while the
                      energy keeps falling along it (energy evaluations only).
    stall_iterations  :func:`newton_solve` gives up ('diverging') after this many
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


def bordered_matrix(h: sp.spmatrix, d: np.ndarray) -> sp.csr_matrix:
    """[[H, d], [dᵀ, 0]] as CSR, the zero corner stored explicitly (PARDISO's symmetric
    LDLᵀ needs every diagonal entry in the pattern; SuperLU on this matrix, one dense row
    and column, filled > 20 GB on the 78 k-dof rod and was killed). The same matrix as
    ``sp.bmat([[H, d], [dᵀ, 0]])`` (zeros of d not stored), built by inserting one entry
    at the end of each row instead. cProfile of `benchmarks/fe_unwind.py
    /work/runs/fig2-z082 --frame /work/runs/fig2-z082:505 --max-steps 4 --threads 1`
    (its soft stretch, 79 bordered tangents in 4 steps): sp.bmat 45.3 s of 350 s; this,
    in a run where the element kernels took 0.51 of the time they had there, 14.1 s
    (23 s at that speed)."""
    h = sp.csr_matrix(h)
    if not h.has_canonical_format:
        h = h.copy()
        h.sum_duplicates()
    n = h.shape[0]
    d = np.asarray(d, dtype=float)
    nz = np.flatnonzero(d)
    ends = h.indptr[1:][nz]  # each such row's new entry goes after its last one
    indices = np.concatenate([np.insert(h.indices, ends, n), nz, [n]])
    data = np.concatenate([np.insert(h.data, ends, d[nz]), d[nz], [0.0]])
    per_row = np.diff(h.indptr)
    per_row[nz] += 1
    indptr = np.concatenate([[0], np.cumsum(per_row), [per_row.sum() + nz.size + 1]])
    return sp.csr_matrix((data, indices.astype(h.indices.dtype, copy=False),
                          indptr.astype(h.indptr.dtype, copy=False)), shape=(n + 1, n + 1))


class FreeBlocks:
    """Split a tangent into its free-free and free-clamped blocks, fast.

    The models' Hessians keep one sparsity pattern, so the positions of H_ff and H_fc in
    H.data are computed once (by extracting a matrix whose data are the entry numbers)
    and every later split is two gathers. A changed pattern is detected and re-mapped.
    """

    def __init__(self, n_dofs: int, clamped: np.ndarray):
        mask = np.ones(n_dofs, dtype=bool)
        mask[np.asarray(clamped, dtype=int)] = False
        self.n_dofs = n_dofs
        self.free = np.flatnonzero(mask)
        self.clamped = np.flatnonzero(~mask)
        self._pattern = None  # (indptr, indices) of the mapped H
        self._maps = None

    def _build(self, h: sp.csr_matrix) -> None:
        numbered = sp.csr_matrix(
            (np.arange(1, h.nnz + 1, dtype=float), h.indices, h.indptr), shape=h.shape
        )
        maps = []
        for cols in (self.free, self.clamped):
            sub = numbered[self.free][:, cols].tocsr()
            sub.sort_indices()
            maps.append((sub.data.astype(np.int64) - 1, sub.indices.copy(), sub.indptr.copy(),
                         (self.free.size, cols.size)))
        self._pattern = (h.indptr.copy(), h.indices.copy())
        self._maps = maps

    def split(self, h: sp.spmatrix) -> tuple[sp.csr_matrix, sp.csr_matrix]:
        """(H_ff, H_fc) of the full tangent ``h``."""
        h = sp.csr_matrix(h)
        if not h.has_canonical_format:
            h = h.copy()
            h.sum_duplicates()
        same = (
            self._pattern is not None
            and self._pattern[0].shape == h.indptr.shape
            and self._pattern[1].shape == h.indices.shape
            and np.array_equal(self._pattern[0], h.indptr)
            and np.array_equal(self._pattern[1], h.indices)
        )
        if not same:
            self._build(h)
        out = []
        for take, indices, indptr, shape in self._maps:
            out.append(sp.csr_matrix((h.data[take], indices, indptr), shape=shape))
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


def newton_solve(
    model,
    x0: np.ndarray,
    controls: NewtonControls = NewtonControls(),
    linear_solver: str = "auto",
    blocks: FreeBlocks | None = None,
) -> NewtonResult:
    """Newton's method on the free dofs of ``model`` from ``x0`` (clamps as set in x0).

    Each Newton iteration factorises H_ff and takes p = −H_ff⁻¹ g_f, then backtracks
    (halving):
    - on the energy (Armijo, E(x+αp) ≤ E + c α g·p) when p is a descent direction whose
      predicted decrease is above the energy's round-off level;
    - otherwise on the residual (‖g_f(x+αp)‖² ≤ (1 − 2cα)‖g_f‖²): near convergence the
      energy is flat to round-off, and on an indefinite tangent p need not descend.
    A trial with E = inf or NaN (an inverted element) is always rejected. With
    ``controls.stall_iterations`` = k > 0, Newton gives up early ('diverging') after k
    iterations in a row that did not halve the residual while it is far from the
    tolerance: a step too long for its predictor, which a path follower then cuts,
    costs k + 1 factorisations instead of max_iterations (measured on the ci rod with
    k = 3: the failed unwinding steps stalled at ‖g_f‖ ~ 1e-2 N from the second
    iteration on and used all 20).
    """
    blocks = blocks or FreeBlocks(model.n_dofs, model.clamped)
    f = blocks.free
    x, e, g, failed = _start(model, x0)
    if failed is not None:
        return failed
    residuals: list[float] = []
    backtracks = 0
    iterations = 0

    def result(converged: bool, reason: str) -> NewtonResult:
        return NewtonResult(x, converged, iterations, reason, residuals, scale, e, g,
                            backtracks)

    while True:
        r = float(np.linalg.norm(g[f]))
        scale = _scale(g, blocks, controls)
        residuals.append(r)
        done = _converged(residuals, scale, controls)
        if done:
            return result(True, done)
        if iterations >= controls.max_iterations:
            return result(False, "max_iterations")
        if _diverging(residuals, scale, controls):
            return result(False, "diverging")
        h_ff, _ = blocks.split(model.hessian(x))
        if r <= _roundoff_level(h_ff, x):
            return result(True, "roundoff")
        iterations += 1
        factor = _try_factorize(h_ff, linear_solver)
        if factor is None:
            return result(False, "singular")
        p = -np.asarray(factor.solve(g[f]), dtype=float)
        if not np.all(np.isfinite(p)):
            return result(False, "nan")
        step = _line_search(model, x, e, g, p, f, controls)
        if step is None:
            # no trial lowers the merit: at a round-off floor that is stagnation
            near = r <= controls.stagnation_ratio * controls.tolerance * scale
            return result(near, "stagnated" if near else "line_search")
        x, e, g, halvings = step
        backtracks += halvings
        if not np.all(np.isfinite(g)):
            return result(False, "nan")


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
    h_ff, _ = blocks.split(model.hessian(x))
    return max(controls.tolerance * _scale(g, blocks, controls), _roundoff_level(h_ff, x))


def _roundoff_level(h_ff: sp.csr_matrix, x: np.ndarray) -> float:
    """‖g_f‖ that floating point cannot resolve, N: forces are differences of terms of
    size K·|x| (stiffness times coordinates), each known to eps, summed in a norm over
    n_f dofs: 10·eps·sqrt(n_f)·max|H_ii|·max|x|. A residual this small is converged
    whatever the reactions (e.g. at the natural state, where they are round-off too)."""
    n_f = h_ff.shape[0]
    if n_f == 0:
        return math.inf
    diag = float(np.max(np.abs(h_ff.diagonal())))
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


def _line_search(model, x, e, g, p, f, controls):
    """Backtracking along p; returns (x, E, g, halvings) or None when every trial fails."""
    slope = float(g[f] @ p)
    use_energy = slope < 0 and -slope > _energy_noise(e)
    r2 = float(g[f] @ g[f])
    alpha = 1.0
    for halvings in range(controls.max_backtracks + 1):
        y = _moved(model, x, f, alpha * p, controls)
        ey = _finite_energy(model, y)
        if math.isfinite(ey):
            if use_energy:
                if ey <= e + controls.armijo * alpha * slope:
                    return y, ey, np.asarray(model.gradient(y), dtype=float), halvings
            else:
                gy = np.asarray(model.gradient(y), dtype=float)
                ry2 = float(gy[f] @ gy[f]) if np.all(np.isfinite(gy)) else math.inf
                if ry2 <= (1.0 - 2.0 * controls.armijo * alpha) * r2:
                    return y, ey, gy, halvings
        alpha *= 0.5
    return None


def minimize_energy(
    model,
    x0: np.ndarray,
    controls: NewtonControls = NewtonControls(),
    linear_solver: str = "auto",
    blocks: FreeBlocks | None = None,
    shift: float = 0.0,
    trace: list | None = None,
    on_accept: Callable[[np.ndarray, float], None] | None = None,
) -> NewtonResult:
    """Descend the energy over the free dofs from ``x0`` to a local minimum.

    Levenberg–Marquardt on the energy (a trust region in the form of an eigen-shift):
    the step solves (H_ff + τI) p = −g_f, is accepted only if the energy falls with a
    ratio ρ = ΔE / (g·p + ½ pᵀH_ff p) > 0.1, and τ (N/mm) is divided by 4 after a good
    step (ρ > 0.75; to 0 once negligible, which is plain Newton with quadratic
    convergence) and multiplied by 4 after a poor or rejected one (τ large makes the
    step a short steepest descent). ``shift`` is the starting τ, e.g. 2·|λ_min| at an
    unstable start, which makes H_ff + τI positive definite at once.

    Why not Newton with a line search: started beside a saddle (the unstable symmetric
    column of tests/test_path.py, perturbed by 1e-3 along the critical mode), plain
    Newton goes back to the saddle in a few iterations because its step points at the
    nearest stationary point; this descent cannot, since the saddle lies above every
    accepted iterate. Why not pseudo-dynamics: its step is bounded by the stiffest mode,
    hundreds of steps on the stiff 3D rod, where one LM step costs one factorisation.

    Converged means the residual test of :func:`newton_solve`; the caller checks the
    stability of the minimum found (a descent can stop on a degenerate saddle).
    ``trace``, if a list, receives (τ, accepted, ρ, E, ‖g_f‖) per iteration.
    ``on_accept(x, E)`` is called with every accepted iterate (a long descent saves its
    progress there, see solver.path's descent store).
    """
    blocks = blocks or FreeBlocks(model.n_dofs, model.clamped)
    f = blocks.free
    x, e, g, failed = _start(model, x0)
    if failed is not None:
        return failed
    tau = max(float(shift), 0.0)
    good, just_raised = 0, False
    residuals: list[float] = []
    iterations = 0
    h_ff = None
    while True:
        r = float(np.linalg.norm(g[f]))
        scale = _scale(g, blocks, controls)
        residuals.append(r)
        # with τ > 0 the steps converge linearly, which is not a round-off floor: the
        # stagnation test only applies to plain Newton steps (τ = 0)
        done = _converged(residuals, scale, controls, stagnation=tau == 0.0)
        if done:
            return NewtonResult(x, True, iterations, done, residuals, scale, e, g)
        if iterations >= controls.descent_iterations:
            return NewtonResult(x, False, iterations, "max_iterations", residuals, scale, e, g)
        if h_ff is None:
            h_ff, _ = blocks.split(model.hessian(x))
            if r <= _roundoff_level(h_ff, x):
                return NewtonResult(x, True, iterations, "roundoff", residuals, scale, e, g)
            diag = np.abs(h_ff.diagonal())
            tau_unit = float(diag.mean()) if diag.size and diag.mean() > 0 else 1.0
        iterations += 1
        a = h_ff + tau * sp.identity(f.size, format="csr") if tau > 0 else h_ff
        factor = _try_factorize(a, linear_solver)
        p = None if factor is None else -np.asarray(factor.solve(g[f]), dtype=float)
        accepted = False
        rho = -1.0
        tau_needed = 0.0  # a lower bound of the shift that makes H_ff + τI definite
        if p is not None and np.all(np.isfinite(p)):
            slope = float(g[f] @ p)
            curvature = float(p @ (h_ff @ p))
            predicted = slope + 0.5 * curvature
            if curvature <= 0 and p @ p > 0:
                tau_needed = -2.0 * curvature / float(p @ p)
            y = _moved(model, x, f, p, controls)
            ey = _finite_energy(model, y)
            if math.isfinite(ey) and slope < 0:
                noise = _energy_noise(e) + _energy_noise(ey)
                if -predicted > noise and ey < e:
                    rho = (ey - e) / predicted
                    accepted = rho > 0.1
                elif -predicted <= noise and ey <= e + noise:
                    # energy flat to round-off: judge the step by the residual instead
                    gy = np.asarray(model.gradient(y), dtype=float)
                    if np.all(np.isfinite(gy)) and np.linalg.norm(gy[f]) < r:
                        accepted, rho = True, 1.0
            if controls.extrapolate and accepted and (curvature < 0 or rho > 0.75):
                # negative curvature along p, or a model that predicted the decrease well:
                # the energy may keep falling beyond the step, so extrapolate along it
                # (energy evaluations only; measured to save factorisations in the long
                # soft valleys of the clamped helix when the path follower was written.
                # A snap's descent does without since 2026-12-13: the doubled steps left
                # its valleys and the trust region shrank after each, PathControls.
                # snap_extrapolate).
                alpha = 1.0
                while alpha < 1024.0:
                    y2 = _moved(model, x, f, 2.0 * alpha * p, controls)
                    e2 = _finite_energy(model, y2)
                    if not e2 < ey:
                        break
                    y, ey, alpha = y2, e2, 2.0 * alpha
            if accepted:
                x, e = y, ey
                g = np.asarray(model.gradient(x), dtype=float)
                if not np.all(np.isfinite(g)):
                    return NewtonResult(x, False, iterations, "nan", residuals, scale, e, g)
                h_ff = None  # new point, new tangent
                x, e, g = _chord_steps(model, x, e, g, f, factor, controls)
                if on_accept is not None:
                    on_accept(x, e)
        if trace is not None:
            trace.append((tau, accepted, rho, e, r))
        good = good + 1 if accepted and rho > 0.75 else 0
        if good and (good >= 2 or not just_raised):
            # lower τ after a good step — but after a rejection, only after two in a
            # row: in the long soft valleys of the helix the τ that just failed fails
            # again, and each failure costs a factorisation (measured on two descents of
            # the 3-coil Kirchhoff rod after its snap: 306 → 142 and 160 → 134 iterations)
            tau = tau / 4.0 if tau > 1e-10 * tau_unit else 0.0
            tau = max(tau, tau_needed)  # stay definite along the negative curvature seen
            just_raised = False
        elif not accepted or rho < 0.25:
            # negative curvature along p (the Rayleigh quotient) bounds the shift needed
            # from below: jump there at once instead of creeping up by factors of 4.
            tau = max(4.0 * tau, tau_needed, 1e-8 * tau_unit)
            just_raised = True
        if not accepted:
            # the residual of the unchanged iterate is not a new measurement
            residuals.pop()


def _chord_steps(model, x, e, g, f, factor, controls: NewtonControls):
    """Up to ``controls.chord_steps`` further steps p = −(H_ff + τI)⁻¹ g_f with the
    factorisation of the step just accepted, each kept only if it descends (Armijo on
    the energy). In the long valleys of a snap the tangent changes slowly while every
    factorisation costs ~10 energy evaluations. Measured side by side on the ci rod's
    injection descent, to the same minimum (E = 2.6965454 N·mm): 1 475 factorisations
    and 1 545 such steps in 404 s, against 1 734 factorisations in 431 s (the chord
    steps' gradients eat most of the saving); on the 9.5-coil Kirchhoff rod's unwinding
    5 794 Newton iterations instead of 7 004."""
    for _ in range(controls.chord_steps):
        p = -np.asarray(factor.solve(g[f]), dtype=float)
        slope = float(g[f] @ p)
        if not (np.all(np.isfinite(p)) and slope < 0):
            break
        y = _moved(model, x, f, p, controls)
        ey = _finite_energy(model, y)
        if not (math.isfinite(ey) and ey <= e + controls.armijo * slope
                and e - ey > _energy_noise(e)):
            break
        gy = np.asarray(model.gradient(y), dtype=float)
        if not np.all(np.isfinite(gy)):
            break
        x, e, g = y, ey, gy
    return x, e, g


@dataclass
class ConstrainedResult:
    """A minimum of E on the hyperplane direction·(x_f − reference_f) = offset·|direction|².

    x, converged, iterations, energy, gradient as in NewtonResult; multiplier μ of the
    constraint (g_f + μ·direction = 0), so that the energy along the family of constrained
    minima changes as dE/d(offset) = −μ·|direction|². curvature: d²E/d(offset)² along
    that family at x, N/mm·|direction|⁴ (with ``curvature=True``: the bordered tangent
    at x solved for a unit change of the offset gives dμ/d(offset); else NaN)."""

    x: np.ndarray
    converged: bool
    iterations: int
    energy: float
    gradient: np.ndarray | None
    multiplier: float
    curvature: float = math.nan


def constrained_minimum(
    model,
    x0: np.ndarray,
    reference: np.ndarray,
    direction: np.ndarray,
    offset: float,
    controls: NewtonControls = NewtonControls(),
    linear_solver: str = "auto",
    blocks: FreeBlocks | None = None,
    curvature: bool = False,
    stall: bool = False,
) -> ConstrainedResult:
    """Newton on the Lagrangian E + μ·c with c = direction·(x_f − reference_f) −
    offset·|direction|², over the free dofs, from x0 (bordered tangent
    [[H_ff, d], [dᵀ, 0]] factorised as one sparse matrix). The constraint is linear, so
    after the first step every iterate satisfies it and the steps descend E on the plane
    (Armijo with halving; a trial with E = inf is rejected; x + dx, not the model's
    retract, which would leave the plane at second order). Used to follow a soft
    critical mode far from a saddle, where a straight move along the mode meets the stiff
    modes at second order (see solver.stability.snap_to_stable). ``curvature``: also
    return d²E/d(offset)² at the minimum found (one more factorisation, counted).
    ``stall``: give up as newton_solve does ('diverging': controls.stall_iterations
    iterations on the plane without halving the residual, far from the tolerance).
    ``iterations`` counts the bordered factorisations."""
    blocks = blocks or FreeBlocks(model.n_dofs, model.clamped)
    f = blocks.free
    d = np.asarray(direction, dtype=float)
    dd = float(d @ d)
    x = np.array(x0, dtype=float, copy=True)
    e = _finite_energy(model, x)
    g = np.asarray(model.gradient(x), dtype=float)
    if not (math.isfinite(e) and np.all(np.isfinite(g))):
        return ConstrainedResult(x, False, 0, e, g, math.nan)
    mu = -float(g[f] @ d) / dd

    def bordered_at(h_ff):
        return bordered_matrix(h_ff, d)

    def second_derivative(h_ff) -> float:
        # differentiating g_f + μd = 0 and d·x_f = offset·|d|² in the offset:
        # [[H, d], [dᵀ, 0]]·(dx, dμ) = (0, |d|²), and d²E/d(offset)² = −|d|²·dμ
        factor = _try_factorize(bordered_at(h_ff), linear_solver)
        if factor is None:
            return math.nan
        unit = np.zeros(f.size + 1)
        unit[-1] = dd
        return -dd * float(np.asarray(factor.solve(unit), dtype=float)[-1])

    residuals: list[float] = []
    iterations = 0  # factorisations of the bordered tangent
    while True:
        c = float(d @ (x[f] - reference[f])) - offset * dd
        r = g[f] + mu * d
        rn = float(np.linalg.norm(r))
        scale = _scale(g, blocks, controls)
        h_ff, _ = blocks.split(model.hessian(x))
        small_c = abs(c) <= 1e-12 * max(abs(offset) * dd, 1e-300) + 1e-14 * math.sqrt(dd)
        if small_c and (rn <= controls.tolerance * scale or rn <= _roundoff_level(h_ff, x)):
            if not curvature:
                return ConstrainedResult(x, True, iterations, e, g, mu)
            return ConstrainedResult(x, True, iterations + 1, e, g, mu,
                                     second_derivative(h_ff))
        residuals.append(rn)
        # with ``stall``, newton_solve's test: on the fig3 rod's soft stretch the split's
        # first constrained minimum from a step's predictor too far off used all 20
        # iterations before the step was cut
        if iterations == controls.max_iterations or (
                stall and small_c and _diverging(residuals, scale, controls)):
            break
        iterations += 1
        factor = _try_factorize(bordered_at(h_ff), linear_solver)
        if factor is None:
            break
        sol = np.asarray(factor.solve(-np.concatenate([r, [c]])), dtype=float)
        if not np.all(np.isfinite(sol)):
            break
        dx, dmu = sol[:-1], float(sol[-1])
        slope = float(g[f] @ dx)
        use_energy = small_c and slope < 0 and -slope > _energy_noise(e)
        alpha, accepted = 1.0, False
        for _ in range(controls.max_backtracks + 1):
            y = x.copy()
            y[f] += alpha * dx
            ey = _finite_energy(model, y)
            if math.isfinite(ey):
                if use_energy:
                    accepted = ey <= e + controls.armijo * alpha * slope
                    gy = np.asarray(model.gradient(y), dtype=float) if accepted else None
                else:
                    gy = np.asarray(model.gradient(y), dtype=float)
                    mu_y = mu + alpha * dmu
                    accepted = (not small_c) or np.linalg.norm(gy[f] + mu_y * d) < rn
                if accepted:
                    break
            alpha *= 0.5
        if not accepted or not np.all(np.isfinite(gy)):
            break
        x, e, g, mu = y, ey, gy, mu + alpha * dmu
    return ConstrainedResult(x, False, iterations, e, g, mu)


#: soft_mode_solve gives up after this many rounds (constrained minima), or once its
#: factorisations reach SOFT_MODE_BUDGET × controls.max_iterations: a failing split
#: must not cost much more than the descent and Newton that follow it. Measured since
#: the round-off test below: the splits that converged took 3–16 factorisations on the
#: ci rod's soft stretch and 6–14 on the default-mesh fig3 rod's; the ones that failed
#: took 64 and 77 under a budget of 3 (ci), and the descent and Newton after them
#: failed too. 13 rounds on the quartic valley of tests/test_newton.py.
SOFT_MODE_ROUNDS = 30
SOFT_MODE_BUDGET = 2


def soft_mode_solve(
    model,
    x0: np.ndarray,
    mode: np.ndarray,
    curvature: float,
    max_move: float,
    controls: NewtonControls = NewtonControls(),
    linear_solver: str = "auto",
    blocks: FreeBlocks | None = None,
) -> NewtonResult:
    """The equilibrium near ``x0`` when the tangent has one very soft mode.

    ``mode`` (over the free dofs) is that mode at a nearby state and ``curvature`` its
    eigenvalue there (N/mm, > 0). With φ = mode/|mode|, F(a) = min E on the plane
    φ·(x_f − x0_f) = a is found by :func:`constrained_minimum` (Newton on the stiff
    modes, quadratically convergent however soft φ is), and the scalar a is moved until
    F′(a) = −μ, the multiplier, vanishes: then g_f = −μφ = 0 and the constrained minimum
    is an equilibrium. The moves are Newton steps on F′ with F″ the secant of the last
    two rounds (``curvature`` at first; after a move that was not such a step, the exact
    F″ from the bordered tangent, ConstrainedResult.curvature; a value that is not
    positive is replaced by the last positive one, so every move goes down F), bisected
    back into the last bracket of a sign change of μ, and no longer than ``max_move``
    (mm) on any dof. A constrained minimum that fails is retried from the last one with
    half the move (three times). It gives up after SOFT_MODE_ROUNDS rounds or
    SOFT_MODE_BUDGET·max_iterations factorisations. Why the exact F″ only after a move
    that was not a Newton step: a secant across a capped move spans a strongly curved
    F′ (the quartic valley of tests/test_newton.py crept towards its root by ~1e-3 a
    round), while on the FE rod the secants converge in 2–5 rounds and the exact F″
    costs a factorisation a round (ci rod past its absorption, 10 steps: 82 iterations
    with it every round, 59 without).

    Why: near an almost-fold of the clamped rod (the 3-coil ci rod just past its
    absorption, λ_min down to 3e-10 N/mm) the equilibrium moves along the soft mode by
    millimetres per 1e-3 turn. Newton's step along that mode is the residual over λ,
    far outside the region where the energy is quadratic in it, and both Newton and the
    Levenberg–Marquardt descent failed on most steps there (n = −0.0325 … −0.05: 31
    steps and 987 factorisations, with 10 cuts). Split off, the soft amplitude is a
    scalar root, found in 2–5 rounds of 1–7 iterations each: 6 steps and 75
    factorisations over the same stretch (measured 2026-12-13 with
    benchmarks/fe_unwind.py --frame, see solver.path._correct).

    Returns a NewtonResult: converged when ‖g_f‖ ≤ tolerance·max(‖g_c‖, floor);
    ``iterations`` counts the bordered factorisations of all rounds.
    """
    blocks = blocks or FreeBlocks(model.n_dofs, model.clamped)
    f = blocks.free
    phi = np.asarray(mode, dtype=float)
    phi = phi / float(np.linalg.norm(phi))
    largest = float(np.max(np.abs(phi)))
    move_cap = float(max_move) / largest if largest > 0 else math.inf
    k = float(curvature)
    if not (k > 0 and math.isfinite(k)):
        raise ValueError(f"soft_mode_solve needs a positive curvature, got {curvature}")
    x0 = np.asarray(x0, dtype=float)
    a, start, iterations = 0.0, x0, 0
    seen: list[tuple[float, float]] = []  # (a, μ) of the converged rounds
    last = None  # the last converged constrained minimum
    failures = 0
    guessed = False  # was the last move capped or bisected (not a Newton step on F′)?
    roundoff = None  # the forces' round-off level, N
    for _ in range(SOFT_MODE_ROUNDS):
        cm = constrained_minimum(model, start, x0, phi, a, controls, linear_solver, blocks,
                                 curvature=guessed, stall=True)
        iterations += cm.iterations
        if iterations >= SOFT_MODE_BUDGET * controls.max_iterations and not cm.converged:
            break
        if not cm.converged:
            if last is None or failures == 3:
                break
            failures += 1
            a = 0.5 * (a + seen[-1][0])  # half the move, from the last minimum
            start = last.x.copy()
            start[f] += (a - seen[-1][0]) * phi
            continue
        last, mu = cm, cm.multiplier
        scale = _scale(cm.gradient, blocks, controls)
        r = float(np.linalg.norm(cm.gradient[f]))
        # converged as newton_solve and minimize_energy judge it: below the tolerance,
        # or below the forces' round-off level (the constrained minimum's own test).
        # Without the second, on the 78 k-dof fig3 rod past its absorption the split
        # reached μ ~ 1e-12 and ‖g_f‖ = 3e-9 N in 5 rounds, under a round-off level
        # of > 3e-7 N, and then spent its budget moving a by nothing (4 steps there:
        # ~110 factorisations each, the split's 52–61 of them wasted).
        # (the round-off level of the first round serves them all: H's diagonal and |x|
        # hardly change within a step, and each re-evaluation re-split H_ff)
        if roundoff is None and r > controls.tolerance * scale:
            roundoff = residual_resolution(model, cm.x, blocks, controls)
        if r <= controls.tolerance * scale or r <= roundoff:
            reason = "converged" if r <= controls.tolerance * scale else "roundoff"
            return NewtonResult(cm.x, True, iterations, reason, [r], scale, cm.energy,
                                cm.gradient)
        if cm.curvature > 0 and math.isfinite(cm.curvature):
            k = cm.curvature
        elif seen and a != seen[-1][0]:
            secant = -(mu - seen[-1][1]) / (a - seen[-1][0])
            if secant > 0:
                k = secant
        seen.append((a, mu))
        newton_move = mu / k
        target = a + min(max(newton_move, -move_cap), move_cap)
        guessed = abs(newton_move) > move_cap
        opposite = [b for b, m in seen if m * mu < 0]
        if opposite:
            # the root lies between a and the nearest amplitude of the other sign
            b = min(opposite, key=lambda v: abs(v - a))
            if not min(a, b) < target < max(a, b):
                target, guessed = 0.5 * (a + b), True
        start = cm.x.copy()
        start[f] += (target - a) * phi
        a = target
        if iterations >= SOFT_MODE_BUDGET * controls.max_iterations:
            break
    if last is None:
        return NewtonResult(x0, False, iterations, "max_iterations")
    return NewtonResult(last.x, False, iterations, "max_iterations",
                        [float(np.linalg.norm(last.gradient[f]))], math.nan, last.energy,
                        last.gradient)
