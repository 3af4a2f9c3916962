"""The path follower's predictor: the start of a step's corrector at the new clamps,
extrapolated from the tangent at the last equilibrium ('linear', 'quadratic'; in the
model's chart where it has one), see :func:`_predict`."""

from __future__ import annotations

import math

import numpy as np

from solver.nonlinear import FreeBlocks, set_clamps
from solver.path_controls import PathControls
from solver.step_control import _Segments, _State


def _predict(model, state: _State, stage: int, arc_new: float, n: float, z: float,
             segments: _Segments, controls: PathControls, blocks: FreeBlocks) -> np.ndarray:
    """Start of Newton at (n, z): new clamps, free dofs predicted from the tangent at x_A.

    'linear': δx_f = −H_ff⁻¹(g_f + H_fc δx_c) for the clamp increment δx_c.
    'quadratic': x_f(A + h) = x_A + h·t + h²·q with t = −H_ff⁻¹ H_fc c'(s) the tangent
    (c' the clamp velocity along the segment, central differences over 1e-5) and q
    fitted to the state before (x_P at A − h_P): q = (x_P − x_A + h_P·t)/h_P². Measured
    on the FE rod (hex8, 1.5 coils, unwinding steps of 0.0075 turns): initial residual
    16.7 N with 'linear' (its error is the O(h²) rigid-rotation term times the bulk
    modulus), 0.10 N with 'quadratic'; Newton iterations 9–13 → 3.

    A model with a chart (chart_increment / chart_difference / chart_move, see
    solver/model.py) has both extrapolations done in its coordinates instead of the
    dofs': the FE rod's cylindrical ones make a rotation about the axis exact; on the ci
    rod's unwinding the error stays O(h³) but its constant is 5× smaller
    (solver/chart.py). The predictor of lower energy is used (_lower_energy).
    """
    y = set_clamps(model, state.x, n, z)
    if controls.predictor == "none" or state.lin.factor is None:
        return y
    f, c = blocks.free, blocks.clamped
    solve = state.lin.factor.solve
    charted = hasattr(model, "chart_move")
    if (controls.predictor == "quadratic" and state.x_previous is not None
            and state.stage == stage):
        h, h_p = arc_new - state.arc, state.arc - state.arc_previous
        delta = 1e-5
        n_hi, z_hi = segments.point(stage, state.arc + delta)
        n_lo, z_lo = segments.point(stage, max(state.arc - delta, 0.0))
        span = (state.arc + delta) - max(state.arc - delta, 0.0)
        # clamp_values follows model.clamped; h_fc's columns follow blocks.clamped (sorted)
        order = np.argsort(np.asarray(model.clamped), kind="stable")
        velocity = (model.clamp_values(n_hi, z_hi)
                    - model.clamp_values(n_lo, z_lo))[order] / span
        t = -np.asarray(solve(state.lin.h_fc @ velocity), dtype=float)
        q = (state.x_previous[f] - state.x[f] + h_p * t) / h_p**2
        y[f] = state.x[f] + h * t + h * h * q
        if not charted:
            return y
        rate = np.zeros(model.n_dofs)
        rate[f], rate[c] = t, velocity
        tq = model.chart_increment(state.x, rate)
        q = (model.chart_difference(state.x, state.x_previous) + h_p * tq) / h_p**2
        in_chart = y.copy()
        in_chart[f] = model.chart_move(state.x, h * tq + h * h * q)[f]
        return _lower_energy(model, y, in_chart)
    dx = y - state.x
    dx[f] = -np.asarray(solve(state.gradient[f] + state.lin.h_fc @ dx[c]), dtype=float)
    y[f] = state.x[f] + dx[f]
    if not charted:
        return y
    in_chart = y.copy()
    in_chart[f] = model.chart_move(state.x, model.chart_increment(state.x, dx))[f]
    return _lower_energy(model, y, in_chart)


def _lower_energy(model, y_a: np.ndarray, y_b: np.ndarray) -> np.ndarray:
    """The predictor of lower energy. Both have the clamps of the new state, where the
    equilibrium sought is the energy's minimum: the lower one is nearer to it in the
    energy norm. Why choose: measured on the 3-coil ci rod, the cylindrical chart cuts
    the predictor residual 5× in the unwinding (1.13 N against 5.53 N at steps of
    0.012 turns) but doubles to decuples it in the stretch at fixed n (12 N against
    7 N at Δz = 0.04 L): the stretching sections tilt about radial axes, which no
    cylindrical coordinate makes linear. An energy evaluation costs ~1/15 of a
    tangent."""
    e_a, e_b = float(model.energy(y_a)), float(model.energy(y_b))
    return y_b if e_b < e_a or not math.isfinite(e_a) else y_a
