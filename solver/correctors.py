"""The path follower's corrector: from a step's predictor to the equilibrium nearest it
(:func:`_correct`) — Newton, and from a state with a soft mode (:func:`_soft`) first the
soft-mode split and the energy descent."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from solver.constrained import soft_mode_solve
from solver.descent import minimize_energy
from solver.newton import newton_solve
from solver.nonlinear import NewtonResult
from solver.path_controls import PathControls
from solver.stability import Linearisation


def _soft(lin: Linearisation | None, ratio: float) -> bool:
    """Is the lowest mode of the state soft: 0 < λ1 < ratio·λ2?"""
    if lin is None or lin.eigenvalues.size < 2:
        return False
    lam1, lam2 = float(lin.eigenvalues[0]), float(lin.eigenvalues[1])
    return 0.0 < lam1 < ratio * lam2


def _soft_mode(lin: Linearisation) -> tuple[np.ndarray, float] | None:
    """(mode, λ1) of a soft state for the split corrector, or None without a mode."""
    if lin.mode is None or not lin.min_eigenvalue > 0:
        return None
    return lin.mode, lin.min_eigenvalue


def _correct(model, y, controls: PathControls, linear_solver, blocks,
             soft: bool = True, soft_mode: tuple[np.ndarray, float] | None = None,
             max_move: float = 1.0, fallback: bool = True,
             newton_first: bool = False) -> NewtonResult:
    """The equilibrium nearest the predictor y: Newton; from a state with a ``soft``
    mode (_soft) the Levenberg–Marquardt descent of the energy first, with
    ``controls.descent_corrector`` iterations, and Newton from the same y only if it
    fails. Before both, when ``soft_mode`` = (mode, λ) of that state is given, the
    soft mode split off (solver.constrained.soft_mode_solve, moves ≤ ``max_move`` mm); if
    it fails and not ``fallback``, the step fails at once (the follower passes
    fallback=False on a step's first try, unless its failure would be a snap, not a
    cut: after the split failed there, the descent and Newton failed too, 10 times out
    of 10 on the ci and default-mesh fig3 rods' soft stretches, at 50 factorisations
    each, while the cut step converged by the split every time).

    With ``newton_first`` (the follower passes it from a soft state with
    λ1 ≥ PathControls.split_first_ratio·λ2) Newton goes first; on a step's first try
    (not ``fallback``) its failure fails the step, to be cut, and on a retry the split,
    the descent and no second Newton follow. Why: with the sections' rotations and the
    centre line's update (solver.chart.rod_rotation_move) Newton reaches further than
    the split past the absorptions, except at the bottom of the near-fold. From the
    default-mesh fig3 run's state 380 (n = −4.8024, λ1/λ2 = 0.012), 20 steps
    (benchmarks/fe_unwind.py --frame): Newton alone reached n = −5.409 in 136
    iterations, the split first −4.852 in 163. On the ci rod's whole protocol the
    split took 1 196 iterations in 173 states split-first on every soft state, 1 270
    in 176 with Newton first on every one and the split after its failures, 1 152 in
    169 with Newton first from λ1 ≥ 0.01 λ2 (there Newton failed below λ1/λ2 ≈ 0.008).

    Why the split first: past the ci rod's absorption the path passes an almost-fold
    (λ_min 3e-10 N/mm), where the state moves millimetres along the soft mode per 1e-3
    turn and the descent and Newton both failed on most steps. Measured on the ci rod
    from the state after its injection (n = 1.32) to n = −0.3, side by side: 87 steps,
    750 iterations, 245 s without the split; 50 steps, 599 iterations, 107 s with it;
    around the almost-fold alone (n = −0.0325 … −0.05, benchmarks/fe_unwind.py
    --frame): 987 → 75 factorisations, 339 → 28 s. On the plateau the split converges
    in the descent's ~8–10 iterations (fig3 on the default mesh: 8.2 a step against
    9.2 before).

    Why: on the plateau of the mixed state the perversion's translation is a mode of
    λ ~ 1e-8 N/mm (measured on the ci rod at n ≈ 0), and a predictor's error along it
    turns into a Newton step ~ r/λ far outside the quadratic region, which the line
    search's 10 halvings cannot shorten enough: Newton stalled at ‖g_f‖ ~ 1e-4 N and
    the steps were cut to 1e-4 (a few thousand steps per turn). The descent bounds that
    step by its trust region. What it finds is a local minimum: the caller's energy
    balance test (solver.step_control._jumped) and stability test still decide whether
    it is on the branch.
    Only from a state with a ``soft`` mode (_soft): elsewhere a failed Newton means a
    step too long, which a cut fixes for less, and the descent is the slower corrector
    (8 steps of the ci rod's (+) branch: 115 iterations descent-first against 59).
    (On the 9.5-coil Kirchhoff rod's unwinding, whose plateau states are soft too, the
    gate saves little: 6 369 Newton iterations with the corrector off, 7 110 with it
    everywhere, 7 004 gated.) Why the descent first there: from soft states Newton's
    full steps zig-zag along the soft modes and mostly spent all their 20 iterations
    before failing, where the descent — steps accepted on the energy, extrapolated
    along themselves, chord steps — converged from the same predictor in 1–24. Measured
    side by side, 25 steps of the ci rod past its absorption (λ_min 2e-7 → 6e-10
    N/mm): 620 iterations and 243 s descent-first, 795 and 283 s Newton-first; the
    Kirchhoff rod's whole protocol, same events: 1 888 → 1 761 iterations (ci),
    6 265 → 6 083 (fig3 coarse). The iterations reported are those of all solvers
    tried."""
    spent = 0
    if soft and newton_first:
        first = newton_solve(model, y, controls.newton, linear_solver, blocks)
        if first.converged or not fallback:
            return first
        spent = first.iterations
    if soft and soft_mode is not None:
        split = soft_mode_solve(model, y, soft_mode[0], soft_mode[1], max_move,
                                controls.newton, linear_solver, blocks)
        if split.converged or not fallback:
            return replace(split, iterations=split.iterations + spent)
        spent += split.iterations
    if soft and controls.descent_corrector > 0:
        budget = replace(controls.newton, descent_iterations=controls.descent_corrector)
        alt = minimize_energy(model, y, budget, linear_solver, blocks)
        if alt.converged or alt.reason in ("inadmissible", "nan"):
            return replace(alt, iterations=alt.iterations + spent)
        spent += alt.iterations
    if soft and newton_first:
        return replace(first, iterations=spent)
    res = newton_solve(model, y, controls.newton, linear_solver, blocks)
    return replace(res, iterations=res.iterations + spent)
