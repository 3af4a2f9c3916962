"""The Levenberg–Marquardt descent of the energy over the free dofs of a
``ClampedModel``: :func:`minimize_energy`, which leaves an unstable state after a snap
and corrects the path's steps from soft states. It only ever lowers the energy, so it
cannot fall back onto the saddle it started below (see its docstring for the measured
reason). Settings, result and convergence test: solver.nonlinear.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import scipy.sparse as sp

from solver.nonlinear import (
    FreeBlocks,
    NewtonControls,
    NewtonResult,
    _converged,
    _energy_noise,
    _finite_energy,
    _moved,
    _roundoff_level,
    _scale,
    _start,
    _try_factorize,
)
from solver.sparse_pattern import diagonal

__all__ = ["minimize_energy"]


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

    Converged means the residual test of solver.newton.newton_solve; the caller checks the
    stability of the minimum found (a descent can stop on a degenerate saddle). It stops
    unconverged ('stalled') when every trial is rejected and the shift has grown until
    the step no longer changes x in floating point.
    ``trace``, if a list, receives (τ, accepted, ρ, E, ‖g_f‖) per iteration.
    ``on_accept(x, E)`` is called with every accepted iterate (a long descent saves its
    progress there, see solver.snaps.DescentStore).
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
            h_ff, _ = blocks.tangent(model, x)
            if r <= _roundoff_level(h_ff, x):
                return NewtonResult(x, True, iterations, "roundoff", residuals, scale, e, g)
            diag = np.abs(diagonal(h_ff))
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
            if p is not None and _below_resolution(p, x):
                # the shift has grown until the step no longer moves x in floating point:
                # every trial from here is x itself. Met where the energy is inf on every
                # side of a boundary the descent ran into (the Kirchhoff rod's frame
                # singularity in the snap of its z/L = 0.65 injection: τ rose ×4 per
                # rejected step to 1e30 N/mm and the descent spent its whole budget of
                # 20 000 iterations at one iterate)
                return NewtonResult(x, False, iterations, "stalled", residuals, scale, e, g)


def _below_resolution(p: np.ndarray, x: np.ndarray) -> bool:
    """Is the step p too small to change any coordinate of x (mm) in floating point?"""
    return float(np.max(np.abs(p), initial=0.0)) <= 4.0 * np.finfo(float).eps * max(
        float(np.max(np.abs(x), initial=0.0)), 1.0)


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
