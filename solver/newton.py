"""Newton's method for the equilibrium g_f(x) = 0 at fixed clamp values, and the module
the nonlinear solvers are imported from.

:func:`newton_solve` is Newton with a backtracking line search, used along a stable
branch: it finds the equilibrium nearest the predictor, whatever its stability (the path
follower checks stability afterwards). Its companions, re-exported here:

- solver.descent.minimize_energy — a Levenberg–Marquardt (eigen-shifted Newton) descent
  used to leave an unstable state after a snap. It only ever lowers the energy, so it
  cannot fall back onto the saddle it started below (see the docstring for the measured
  reason).
- solver.constrained.constrained_minimum — Newton on E with one linear constraint
  (bordered tangent): the minima at a fixed amplitude of a critical mode, which the snap
  follows.
- solver.constrained.soft_mode_solve — the equilibrium near a state with one very soft
  mode: the constrained minima at amplitudes of that mode, the amplitude moved until the
  constraint's multiplier vanishes (the path follower's corrector on soft stretches).

All share the settings, result, block split and convergence test of solver.nonlinear.
"""

from __future__ import annotations

import math

import numpy as np

from solver.constrained import (
    SOFT_MODE_BUDGET,
    SOFT_MODE_ROUNDS,
    ConstrainedResult,
    bordered_matrix,
    constrained_minimum,
    soft_mode_solve,
)
from solver.descent import minimize_energy
from solver.nonlinear import (
    FreeBlocks,
    NewtonControls,
    NewtonResult,
    _converged,
    _diverging,
    _energy_noise,
    _finite_energy,
    _moved,
    _roundoff_level,
    _scale,
    _start,
    _try_factorize,
    residual_resolution,
    set_clamps,
)

__all__ = [
    "NewtonControls",
    "NewtonResult",
    "FreeBlocks",
    "newton_solve",
    "minimize_energy",
    "constrained_minimum",
    "ConstrainedResult",
    "soft_mode_solve",
    "bordered_matrix",
    "residual_resolution",
    "set_clamps",
    "SOFT_MODE_ROUNDS",
    "SOFT_MODE_BUDGET",
]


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
        h_ff, _ = blocks.tangent(model, x)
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
