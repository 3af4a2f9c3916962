"""The stability-aware path follower shared by the 3D FE rod and the Kirchhoff rod.

:func:`follow_path` drives any ``solver.model.ClampedModel`` along a polyline of
waypoints in (n, z) and hands every converged, stable state to ``on_step`` as soon as
it is found. One load step from the equilibrium x_A at (n_A, z_A) to (n_B, z_B):

1. Predictor — from the tangent factorised at x_A (docs/design-notes.md: a kinematic predictor
   changes the volume of the incompressible rod; these do not): 'quadratic',
   x_A + h·t + h²·q with t = −H_ff⁻¹H_fc·c' the response to the clamp velocity and q the
   curvature fitted to the state before on the same segment; 'linear' (default), the
   linearised response H_ff δx_f = −(g_f + H_fc δx_c) to the clamp increment (also
   used by 'quadratic' where there is no state before: the first step of a segment,
   after a snap). See solver.predictor._predict for the measurement on the FE rod.
2. Corrector — Newton with line search (solver.newton.newton_solve); from a state with a
   soft mode, first that mode split off (solver.constrained.soft_mode_solve), then the
   energy descent, then Newton (see solver.correctors._correct).
3. Stability — the lowest eigenvalues of H_ff at the new state, from the factorisation
   that also serves the next predictor (solver.stability.linearise).
4. Step control (solver.step_control) — in the normalised plane (n/n_scale, z/z_scale)
   = (n/|n0|, z/L): grow by ``growth`` after a step that converged in ≤
   ``fast_iterations`` iterations with no cut, cut by ``cut`` when Newton fails or the
   new state is unstable, land exactly on every waypoint, and raise :class:`PathError`
   below ``min_step``. A step whose energy change does not match the reactions' work
   (Newton slid across a fold onto another branch) counts as failed.
5. Loss of stability — the cuts bisect the step towards the critical point, reporting
   the stable states on the way; once a failing step is ≤ ``locate_tolerance`` the
   critical point lies inside it, and the follower snaps: from the unstable equilibrium
   at B (a bifurcation) or from x_A with the clamps of B (a fold, where no equilibrium is
   left nearby), it descends the energy along the critical mode to a stable state at B
   (solver.stability.snap_to_stable, driven by solver.snaps) and reports it with an
   event.

Resuming from a record (``start=record``) repeats exactly the arithmetic of the
uninterrupted run (the tangent at the record is rebuilt the same way, eigen-solvers
are seeded), so the resumed records equal the uninterrupted ones bit for bit as long
as the model and the linear solver are deterministic — and as long as the record
keeps ``x_previous`` and ``arc_previous`` (the quadratic predictor's data; without
them the first resumed step uses the linear predictor and converges to the same
equilibrium only within the Newton tolerance).

This module is the driver (:func:`follow_path`, one step with its cuts and snap, the
records it delivers); its settings are solver.path_controls', and it re-exports
:class:`PathControls`, :func:`controls_from_case`, :func:`waypoints_from_case` and
:class:`DescentStore` (solver.snaps) so that callers import the follower from here.
"""

from __future__ import annotations

import contextlib
import math
import signal
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from solver.blas_threads import sequential_openblas
from solver.correctors import _correct, _soft, _soft_mode
from solver.linear import DirectSolver, as_direct_solver
from solver.model import Loads
from solver.newton import newton_solve
from solver.nonlinear import FreeBlocks, set_clamps
from solver.path_controls import PathControls, controls_from_case, waypoints_from_case
from solver.predictor import _predict
from solver.snaps import DescentStore, _no_jump, _snap
from solver.stability import Linearisation, classify_event, linearise
from solver.step_control import _jumped, _next_step, _phase_change_inside, _Segments, _State

__all__ = [
    "DescentStore",
    "PathControls",
    "PathError",
    "PathResult",
    "StepRecord",
    "controls_from_case",
    "follow_path",
    "waypoints_from_case",
]


@dataclass(frozen=True)
class StepRecord:
    """One converged, stable state on the path.

    step            counter, 0 for the start state.
    stage           index of the protocol segment the state lies on (ends included).
    n, z            winding number (turns) and height (mm).
    x               dof vector (None in PathResult.records when keep_states=False).
    energy          stored energy, N·mm.
    loads           solver.model.Loads from the reactions.
    iterations      Newton iterations of the accepted step (plus descent iterations
                    for a snap).
    min_eigenvalue  lowest eigenvalue of H_ff found, N/mm (NaN with stability off).
    event           '' or 'injection', 'absorption', 'snap'.
    event_info      None, or for an event: kind ('fold' | 'bifurcation'), the state
                    before (n_before, z_before, energy_before, torque_before,
                    tension_before, alpha_before, perversions_before,
                    min_eigenvalue_before), after (energy_after, torque_after,
                    tension_after, alpha_after, perversions_after), work (mandrel
                    work from before to after, N·mm, trapezoidal),
                    energy_released = energy_before + work − energy_after, the bracket
                    of the critical point (n_lo, z_lo, n_hi, z_hi), descent_iterations,
                    descent_rounds, mode_sign.
    arc             normalised distance along the segment ``stage``.
    step_size       normalised size of the step that reached this state.
    next_step       normalised size of the next step to try (resume state).
    residual        ‖g_f‖ at the state, gradient units (N).
    cuts            step cuts before this step was accepted.
    x_previous, arc_previous   the state before on the same stage and its arc (None,
                    NaN after a stage change or a snap): the quadratic predictor's data,
                    needed in ``start`` for a bit-for-bit resume.
    """

    step: int
    stage: int
    n: float
    z: float
    x: np.ndarray | None
    energy: float
    loads: Loads
    iterations: int
    min_eigenvalue: float
    event: str = ""
    event_info: dict | None = None
    arc: float = 0.0
    step_size: float = 0.0
    next_step: float = 0.0
    residual: float = 0.0
    cuts: int = 0
    x_previous: np.ndarray | None = None
    arc_previous: float = math.nan


@dataclass
class PathResult:
    """All records delivered (x dropped if keep_states=False, except in ``last`` and
    ``events``), the events among them, the last record, and whether the path ended."""

    records: list[StepRecord]
    events: list[StepRecord]
    last: StepRecord | None
    completed: bool


class PathError(RuntimeError):
    """The path follower could not continue. ``n``, ``z`` the state it failed to reach;
    ``result`` the PathResult of everything delivered before (also handed to on_step)."""

    def __init__(self, message: str, n: float, z: float, stage: int, result: PathResult):
        super().__init__(message)
        self.n, self.z, self.stage, self.result = n, z, stage, result


#: the signals held back while a record is delivered: Ctrl-C, and SIGTERM (``kill``, a
#: batch system's stop) when the program handles it (helixfem's command line turns it
#: into the same interrupt as Ctrl-C)
DEFERRED_SIGNALS = (signal.SIGINT, signal.SIGTERM)


@contextlib.contextmanager
def _interrupts_deferred():
    """Hold back Ctrl-C (and a handled SIGTERM) while a record is being delivered: the
    callbacks (which write files) finish, then the interrupt is raised. Only the main
    thread gets signals; a signal ignored or left to the default action is left alone."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {sig: signal.getsignal(sig) for sig in DEFERRED_SIGNALS}
    previous = {sig: h for sig, h in previous.items() if callable(h)}
    caught = []
    for sig in previous:
        signal.signal(sig, lambda signum, frame: caught.append((signum, frame)))
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if caught:
            signum, frame = caught[0]
            previous[signum](signum, frame)


def follow_path(
    model,
    waypoints_nz: Sequence[tuple[float, float]],
    controls: PathControls = PathControls(),
    on_step: Callable[[StepRecord], None] | None = None,
    start: StepRecord | None = None,
    linear_solver: str | DirectSolver = "auto",
    stability: bool = True,
    progress: Callable[[StepRecord], None] | None = None,
    keep_states: bool = True,
    descent_store: DescentStore | None = None,
    snap_seed: Callable[[int, float, float, int], np.ndarray | None] | None = None,
) -> PathResult:
    """Follow the stable equilibria of ``model`` along ``waypoints_nz`` [(n, z mm), ...].

    The first waypoint is the start: without ``start``, the equilibrium there is solved
    from ``model.natural_state()`` and delivered as step 0. With ``start`` (a StepRecord
    delivered by an earlier run, x included) the run continues after it.
    ``on_step(record)`` then ``progress(record)`` receive each converged stable state
    as it is found; Ctrl-C during them is held until they return. With
    ``stability=False`` no eigenvalues are computed and no snap is attempted.
    Raises PathError (with the records so far) when the step falls below min_step.
    ``descent_store`` keeps the progress of a snap's energy descent (see DescentStore),
    so that a run interrupted during a long snap resumes near where it stopped.
    ``snap_seed(stage, n, z, perversions)``, if given, is asked at each snap for a start
    of the descent at (n, z) with another perversion count than the state before (a dof
    vector, e.g. the Kirchhoff rod's state carried onto the mesh, kirchhoff.seed) or
    None; a seed's descent is kept only where it ends stable, below the snap's start and
    with another count (solver.stability.descend_from_seed), else the snap descends from
    the critical state as without it.
    """
    with sequential_openblas():  # solver/blas_threads.py: the cores for MKL and numba
        return _follow_path(model, waypoints_nz, controls, on_step, start, linear_solver,
                            stability, progress, keep_states, descent_store, snap_seed)


def _follow_path(model, waypoints_nz, controls, on_step, start, linear_solver, stability,
                 progress, keep_states, descent_store, snap_seed) -> PathResult:
    """follow_path's body (its arguments, in its order)."""
    controls = replace(
        controls, locate_tolerance=max(controls.locate_tolerance, controls.min_step)
    )
    # one solver for the whole path, so that PARDISO analyses the tangent's pattern once
    linear_solver = as_direct_solver(linear_solver)
    blocks = FreeBlocks(model.n_dofs, model.clamped)
    segments = _Segments(waypoints_nz, controls)
    x_nat = np.asarray(model.natural_state(), dtype=float)
    length_scale = controls.length_scale
    if length_scale <= 0:
        length_scale = float(np.max(np.abs(x_nat))) if x_nat.size else 0.0
    if length_scale <= 0:
        length_scale = 1.0
    amplitude = controls.snap_amplitude * length_scale
    result = PathResult([], [], None, False)

    def deliver(record: StepRecord) -> None:
        result.last = record
        result.records.append(
            record if keep_states else replace(record, x=None, x_previous=None))
        if record.event:
            result.events.append(record)
        with _interrupts_deferred():
            if on_step is not None:
                on_step(record)
            if progress is not None:
                progress(record)

    def lin_at(x: np.ndarray, previous: Linearisation | None = None) -> Linearisation:
        return linearise(model, x, blocks, linear_solver, stability, controls.n_eigenvalues,
                         previous)

    if start is None:
        n, z = segments.points[0]
        x0 = set_clamps(model, x_nat, n, z)
        res = newton_solve(model, x0, controls.newton, linear_solver, blocks)
        if not res.converged:
            raise PathError(
                f"no equilibrium at the start (n = {n:.6g}, z = {z:.6g} mm): Newton "
                f"{res.reason} after {res.iterations} iterations", n, z, 0, result)
        lin = lin_at(res.x)
        if stability and not lin.stable:
            raise PathError(
                f"the start state (n = {n:.6g}, z = {z:.6g} mm) is unstable: lowest "
                f"eigenvalue {lin.min_eigenvalue:.4g} N/mm", n, z, 0, result)
        state = _State(res.x, res.gradient, res.energy, lin, 0, 0.0, n, z,
                       controls.initial_step, 0)
        deliver(_record(model, state, res.iterations, 0.0, 0, "", None))
    else:
        if start.x is None:
            raise ValueError("start record has no state x (keep_states=False drops it)")
        x = np.array(start.x, dtype=float, copy=True)
        g = np.asarray(model.gradient(x), dtype=float)
        # plain Python numbers: a record read back from a file may hold numpy scalars
        state = _State(x, g, float(model.energy(x)), lin_at(x), int(start.stage),
                       float(start.arc), float(start.n), float(start.z),
                       float(start.next_step), int(start.step),
                       None if start.x_previous is None else np.array(start.x_previous,
                                                                      dtype=float),
                       float(start.arc_previous))
        # the step that reached the record, for _next_step (a regular one: same stage,
        # no cut, no event; a record of an older run without them counts as none)
        if (start.x_previous is not None and int(start.cuts) == 0 and not start.event
                and float(start.step_size) > 0):
            state.last_step = float(start.step_size)
            state.last_iterations = int(start.iterations)

    while state.stage < len(segments):
        remaining = segments.lengths[state.stage] - state.arc
        if remaining <= 1e-12 * max(segments.lengths[state.stage], 1.0):
            state.stage, state.arc = state.stage + 1, 0.0
            state.x_previous, state.arc_previous = None, math.nan  # new direction
            continue
        state = _advance(model, state, segments, controls, blocks, linear_solver, stability,
                         amplitude, lin_at, deliver, result, descent_store, length_scale,
                         snap_seed)
    result.completed = True
    return result


def _advance(model, state, segments, controls, blocks, linear_solver, stability, amplitude,
             lin_at, deliver, result, store=None, length_scale: float = 1.0,
             snap_seed=None) -> _State:
    """One accepted step (with its cuts, and a snap if the path lost stability).
    length_scale (mm) bounds the soft-mode corrector's moves (_correct)."""
    stage, arc = state.stage, state.arc
    seg_len = segments.lengths[stage]
    h_try = min(state.h, controls.max_step_on(stage))
    cuts = 0
    newton_iterations = 0
    locate = controls.locate_tolerance * (1 + 1e-9)  # a failure this short snaps
    predicting = controls
    snap_failures: list[str] = []  # why each snap tried from this state found nothing
    while True:
        remaining = seg_len - arc
        landing = h_try >= remaining or remaining - h_try < controls.min_step
        arc_new = seg_len if landing else arc + h_try
        step_len = remaining if landing else h_try
        n_new, z_new = segments.point(stage, arc_new)
        y = _predict(model, state, stage, arc_new, n_new, z_new, segments, predicting,
                     blocks)
        soft = _soft(state.lin, controls.soft_ratio)
        split = soft and controls.soft_mode_split
        res = _correct(model, y, controls, linear_solver, blocks, soft,
                       _soft_mode(state.lin) if split else None, length_scale,
                       fallback=cuts > 0 or step_len <= locate,
                       newton_first=not _soft(state.lin, controls.split_first_ratio))
        newton_iterations += res.iterations
        failure, lin_new = "newton", None
        if res.converged and _jumped(model, state, res, n_new, z_new, controls):
            failure = "jump"
        elif res.converged:
            lin_new = lin_at(res.x, state.lin)
            crossed = _phase_change_inside(model, state, res.x, step_len, locate, controls)
            if (not stability or lin_new.stable) and not crossed:
                same = state.stage == stage and state.arc < arc_new
                # the converged try's iterations, the record's: a resume rebuilds
                # last_iterations from the record, so the rule sees the same numbers
                h_next = _next_step(state, step_len, res.iterations, cuts, same,
                                    controls, controls.max_step_on(stage))
                regular = cuts == 0 and same
                new = _State(res.x, res.gradient, res.energy, lin_new, stage, arc_new, n_new,
                             z_new, max(h_next, controls.min_step), state.step + 1,
                             state.x if same else None, state.arc if same else math.nan,
                             step_len if regular else math.nan,
                             res.iterations if regular else 0)
                deliver(_record(model, new, res.iterations, step_len, cuts, "", None))
                return new
            failure = "unstable" if stability and not lin_new.stable else "phase"
        if (stability and failure == "newton" and soft and step_len <= locate
                and predicting.predictor == "quadratic" and state.x_previous is not None):
            # before a snap from a soft state, the same step once more from the linear
            # predictor: the quadratic one extrapolates the last step's motion along the
            # soft mode, which there can be millimetres per 1e-4 turn and erratic. On
            # the default-mesh fig3 rod past its absorption (state 536, n = −4.7855,
            # λ1 = 1.1e-9 N/mm) every corrector failed from the quadratic predictor at
            # 7.8e-5 (normalised), and the snap that followed took 335 descent
            # iterations (~8 min) to 'release' 1.2e-6 N·mm; from the linear one the split
            # converged at the same step in 10 factorisations.
            predicting = replace(controls, predictor="linear")
            continue
        if stability and step_len <= locate:
            snapped = _snap(model, state, res, lin_new, failure, n_new, z_new, arc, arc_new,
                            stage, segments, controls, blocks, linear_solver, amplitude,
                            store, snap_seed, snap_failures)
            if snapped is not None:
                new, info = snapped
                event = classify_event(info["perversions_before"], info["perversions_after"])
                iterations = newton_iterations + info["descent_iterations"]
                if _no_jump(info, controls):
                    # the descent found the same branch again (Newton only failed on a
                    # very soft mode): a regular step, no event, no step growth
                    new.h = step_len
                    event, info = "", None
                deliver(_record(model, new, iterations, step_len, cuts, event, info))
                return new
        cuts += 1
        h_try = step_len * controls.cut
        if h_try < controls.min_step:
            reason = {"unstable": "unstable state", "jump": "jump off the branch"}.get(
                failure, f"Newton {res.reason}")
            snapped_note = f"; {snap_failures[-1]}" if snap_failures else ""
            raise PathError(
                f"path following stopped on stage {stage} going from n = {state.n:.8g}, "
                f"z = {state.z:.8g} mm to n = {n_new:.8g}, z = {z_new:.8g} mm: {reason} "
                f"after {res.iterations} iterations, and the step {h_try:.3g} would be "
                f"below min_step = {controls.min_step:.3g}; the last converged state "
                f"(step {state.step}) is n = {state.n:.8g}, z = {state.z:.8g} mm"
                f"{snapped_note}",
                n_new, z_new, stage, result)


def _record(model, state: _State, iterations: int, step_len: float, cuts: int, event: str,
            info: dict | None) -> StepRecord:
    g = state.gradient
    free = np.ones(model.n_dofs, dtype=bool)
    free[model.clamped] = False
    return StepRecord(
        step=state.step,
        stage=state.stage,
        n=state.n,
        z=state.z,
        x=state.x,
        energy=state.energy,
        loads=model.loads(state.x, g),
        iterations=iterations,
        min_eigenvalue=state.lin.min_eigenvalue,
        event=event,
        event_info=info,
        arc=state.arc,
        step_size=step_len,
        next_step=state.h,
        residual=float(np.linalg.norm(g[free])),
        cuts=cuts,
        x_previous=state.x_previous,
        arc_previous=state.arc_previous,
    )
