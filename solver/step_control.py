"""Step control of the path follower: the state it keeps between steps, the polyline the
steps land on, whether a converged step stayed on its branch (:func:`_jumped`) and the
size of the next step (:func:`_next_step`), in the normalised plane (n/n_scale,
z/z_scale)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from solver.model import Loads
from solver.nonlinear import NewtonResult
from solver.path_controls import PathControls
from solver.stability import Linearisation


@dataclass
class _State:
    """The follower's state between steps: an accepted equilibrium and its tangent."""

    x: np.ndarray
    gradient: np.ndarray
    energy: float
    lin: Linearisation
    stage: int
    arc: float
    n: float
    z: float
    h: float
    step: int
    x_previous: np.ndarray | None = None  # the state before, on the same stage
    arc_previous: float = math.nan
    # the regular, cut-free step that reached this state on its stage: its length and
    # Newton iterations (NaN, 0 otherwise), what _next_step compares the next one with
    last_step: float = math.nan
    last_iterations: int = 0
    perversions: int | None = None  # len(model.chirality(x).perversions), when asked


class _Segments:
    """The polyline: normalised segment lengths and exact points along it."""

    def __init__(self, waypoints: Sequence[tuple[float, float]], controls: PathControls):
        self.points = [(float(n), float(z)) for n, z in waypoints]
        if len(self.points) < 1:
            raise ValueError("follow_path needs at least one waypoint")
        self.lengths = [
            math.hypot((b[0] - a[0]) / controls.n_scale, (b[1] - a[1]) / controls.z_scale)
            for a, b in zip(self.points[:-1], self.points[1:], strict=True)
        ]

    def __len__(self) -> int:
        return len(self.lengths)

    def point(self, stage: int, arc: float) -> tuple[float, float]:
        if arc >= self.lengths[stage]:
            return self.points[stage + 1]
        (n0, z0), (n1, z1) = self.points[stage], self.points[stage + 1]
        t = arc / self.lengths[stage]
        return n0 + t * (n1 - n0), z0 + t * (z1 - z0)


def _perversions(model, x: np.ndarray) -> int:
    return len(model.chirality(x).perversions)


def _phase_change_inside(model, state: _State, x_new: np.ndarray, step_len: float,
                         locate: float, controls) -> bool:
    """With ``controls.locate_phase_changes``: does the number of perversions change
    between state and x_new across a step longer than the located bracket (and still
    cuttable above min_step)? Then the step is cut as towards a critical point."""
    if not controls.locate_phase_changes or step_len <= locate \
            or step_len * controls.cut < controls.min_step:
        return False
    if state.perversions is None:
        state.perversions = _perversions(model, state.x)
    return _perversions(model, x_new) != state.perversions


def _next_step(state: _State, step_len: float, iterations: int, cuts: int, same: bool,
               controls: PathControls, cap: float) -> float:
    """The next step's size after an accepted one of length ``step_len`` from ``state``
    whose converged try took ``iterations`` Newton iterations, after ``cuts`` cuts.

    After a cut: the step that converged. A fast step (≤ fast_iterations): ×growth.
    Otherwise the cost per unit of path, iterations/length, decides, against the
    regular step before (state.last_step, on the same stage, no cut):
    - this step was the longer one: ×growth again if it cost less per unit of path,
      else back to the length before;
    - it was as long: ×growth (a probe) if it took no more iterations;
    - else the same length.
    Why not the fast rule alone: on the nearly incompressible rod Newton's iterations
    have a floor of 5–8 whatever the step (the corrector's work on the stiff volumetric
    modes and, from a soft state, on the split-off mode), and a step cut near a critical
    point never grew again. Measured on the default-mesh fig2-z093 run past its
    absorption: 0.002-turn steps at 7 iterations each, the same count as the
    0.018–0.027-turn steps of its plateau, which would have been ~3 000 steps to −n0."""
    if cuts:
        return step_len
    if iterations <= controls.fast_iterations:
        return min(state.h * controls.growth, cap)
    h_prev, n_prev = state.last_step, state.last_iterations
    if not controls.step_cost or not same or not math.isfinite(h_prev) or n_prev <= 0:
        return state.h
    if step_len > h_prev * (1.0 + 1e-9):
        if iterations / step_len < n_prev / h_prev:
            return min(state.h * controls.growth, cap)
        return h_prev
    if step_len >= h_prev * (1.0 - 1e-9) and iterations <= n_prev:
        return min(state.h * controls.growth, cap)
    return state.h


def _jumped(model, state: _State, res: NewtonResult, n_new: float, z_new: float,
            controls: PathControls) -> bool:
    """Did Newton leave the branch? Along a branch dE = 2πM dn + T dz, so the energy
    change of a step must match the clamps' work, the trapezoidal rule in (n, z) over
    the loads at both ends (:func:`_clamp_work`), up to the rule's O(h³) error; a
    converged state that misses it by more than ``jump_tolerance`` of the step's work
    lies on another branch (Newton slid across a fold). Such a step is cut like a failed
    one, which bisects towards the fold."""
    work = _clamp_work(model.loads(state.x, state.gradient), model.loads(res.x, res.gradient),
                       n_new - state.n, z_new - state.z)
    de = res.energy - state.energy
    noise = 1e3 * np.finfo(float).eps * max(abs(res.energy), abs(state.energy))
    return abs(de - work) > controls.jump_tolerance * max(abs(work), abs(de)) + noise


def _clamp_work(loads_a: Loads, loads_b: Loads, dn: float, dz: float) -> float:
    """The clamps' work from state A to state B, N·mm: the trapezoidal rule in (n, z),
    ½(2π(M_A + M_B)·Δn + (T_A + T_B)·Δz), over the turned clamp's loads (Loads.torque,
    N·mm, and tension, N: the energy's derivatives in n/2π and z, docs/outputs.md).

    Why not ½(g_c,A + g_c,B)·Δx_c, the rule along each clamped dof's chord: a clamp's
    torque reaches the rod as a couple of large opposite forces on nodes a section apart,
    each moving on an arc about the axis, and along each chord the rule is off by
    ~(R/d)·Δφ²/12 of the torque's work (R the helix radius, d the couple's arm, Δφ the
    clamp's turn). On the Kirchhoff rod's fig3 protocol the converged steps of 0.03–0.06
    turn missed the energy change by 6–35 % of that work, and 140 of its 160 failed
    tries were such 'jumps' off a branch they had not left; with the rule in (n, z) its
    steps grew to the case's max_step (260 states instead of 473; the rod now caps them
    at 0.05 turn, kirchhoff.rod_output.ROD_STEP_TURNS), and its steps' energy changes
    matched the work to 8e-4 (median; 1.2e-2 at the 99th percentile, near M = 0). The FE
    rod's clamp faces spread the couple over the section: 0.9 % (median) on the ci rod
    against 7e-4."""
    return (math.pi * (loads_a.torque + loads_b.torque) * dn
            + 0.5 * (loads_a.tension + loads_b.tension) * dz)
