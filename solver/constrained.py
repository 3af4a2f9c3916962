"""Minima of the energy with one linear constraint, over the free dofs of a
``ClampedModel``, and the soft-mode split built on them.

- :func:`constrained_minimum` — Newton on E with one linear constraint (the bordered
  tangent of :func:`bordered_matrix`): the minima at a fixed amplitude of a critical
  mode, which the snap follows.
- :func:`soft_mode_solve` — the equilibrium near a state with one very soft mode: the
  constrained minima at amplitudes of that mode, the amplitude moved until the
  constraint's multiplier vanishes (the path follower's corrector on soft stretches).

Settings, result and convergence test: solver.nonlinear.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from solver.nonlinear import (
    FreeBlocks,
    NewtonControls,
    NewtonResult,
    _diverging,
    _energy_noise,
    _finite_energy,
    _roundoff_level,
    _scale,
    _try_factorize,
    residual_resolution,
)

__all__ = [
    "ConstrainedResult",
    "SOFT_MODE_BUDGET",
    "SOFT_MODE_ROUNDS",
    "bordered_matrix",
    "constrained_minimum",
    "soft_mode_solve",
]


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
        h_ff, _ = blocks.tangent(model, x)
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
    benchmarks/fe_unwind.py --frame, see solver.correctors._correct).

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
