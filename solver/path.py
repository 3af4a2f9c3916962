"""The stability-aware path follower shared by the 3D FE rod and the Kirchhoff rod.

:func:`follow_path` drives any ``solver.model.ClampedModel`` along a polyline of
waypoints in (n, z) and hands every converged, stable state to ``on_step`` as soon as
it is found. One load step from the equilibrium x_A at (n_A, z_A) to (n_B, z_B):

1. Predictor — from the tangent factorised at x_A (pitfalls.md: a kinematic predictor
   changes the volume of the incompressible rod; these do not): 'quadratic',
   x_A + h·t + h²·q with t = −H_ff⁻¹H_fc·c' the response to the clamp velocity and q the
   curvature fitted to the state before on the same segment; 'linear' (default), the
   linearised response H_ff δx_f = −(g_f + H_fc δx_c) to the clamp increment (also
   used by 'quadratic' where there is no state before: the first step of a segment,
   after a snap). See _predict for the
   measurement on the FE rod.
2. Corrector — Newton with line search (solver.newton.newton_solve); from a state with a
   soft mode, first that mode split off (solver.newton.soft_mode_solve), then the energy
   descent, then Newton (see _correct).
3. Stability — the lowest eigenvalues of H_ff at the new state, from the factorisation
   that also serves the next predictor (solver.stability.linearise).
4. Step control — in the normalised plane (n/n_scale, z/z_scale) = (n/|n0|, z/L):
   grow by ``growth`` after a step that converged in ≤ ``fast_iterations`` iterations
   with no cut, cut by ``cut`` when Newton fails or the new state is unstable, land
   exactly on every waypoint, and raise :class:`PathError` below ``min_step``. A step
   whose energy change does not match the reactions' work (Newton slid across a fold
   onto another branch) counts as failed.
5. Loss of stability — the cuts bisect the step towards the critical point, reporting
   the stable states on the way; once a failing step is ≤ ``locate_tolerance`` the
   critical point lies inside it, and the follower snaps: from the unstable equilibrium
   at B (a bifurcation) or from x_A with the clamps of B (a fold, where no equilibrium is
   left nearby), it descends the energy along the critical mode to a stable state at B
   (solver.stability.snap_to_stable) and reports it with an event.

Resuming from a record (``start=record``) repeats exactly the arithmetic of the
uninterrupted run (the tangent at the record is rebuilt the same way, eigen-solvers
are seeded), so the resumed records equal the uninterrupted ones bit for bit as long
as the model and the linear solver are deterministic — and as long as the record
keeps ``x_previous`` and ``arc_previous`` (the quadratic predictor's data; without
them the first resumed step uses the linear predictor and converges to the same
equilibrium only within the Newton tolerance).
"""

from __future__ import annotations

import contextlib
import math
import signal
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from solver.linear import DirectSolver, as_direct_solver
from solver.model import Loads
from solver.newton import (
    FreeBlocks,
    NewtonControls,
    NewtonResult,
    minimize_energy,
    newton_solve,
    set_clamps,
    soft_mode_solve,
)
from solver.stability import Linearisation, classify_event, linearise, snap_to_stable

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


#: Newton's stall limit on the path (solver.newton.NewtonControls.stall_iterations): a cut
#: step costs less than a Newton that stopped converging
STALL_ITERATIONS = 3


@dataclass(frozen=True)
class PathControls:
    """Step control of :func:`follow_path`. Step sizes are distances in the normalised
    plane (n/n_scale, z/z_scale); for a case n_scale = |n0| and z_scale = L.

    initial_step, min_step, max_step   first, smallest and largest step.
    growth, cut                         step factors after a fast step / a failure.
    fast_iterations                     a step that converged in at most this many Newton
                                        iterations (without a cut) makes the next bigger.
    step_cost                           after a slower step, its iterations per unit of
                                        path against the step before decide the next
                                        (see _next_step); off: the same length again.
    locate_tolerance                    a failing step this short brackets the critical
                                        point: snap instead of cutting further
                                        (raised to min_step if below it).
    snap_amplitude                      first step along the critical mode in a snap, in
                                        units of length_scale (the search along the mode
                                        goes up to 1000× that).
    length_scale                        mm; 0: the largest |dof| of the natural state
                                        (1 if that is 0). A case sets max(R0, d).
    n_eigenvalues                       eigenvalues nearest zero computed per state.
    predictor                           'quadratic' (linearised response to the clamp
                                        velocity plus the curvature fitted to the state
                                        before; 'linear' where there is none), 'linear'
                                        (linearised response to the clamp increment) or
                                        'none' (old free dofs, new clamps).
    jump_tolerance                      largest relative mismatch of energy change and
                                        reactions' work in a step (see _jumped).
    release_tolerance                   a snap that releases less than this fraction of
                                        the energy (plus the uncertainty of the work
                                        over the bracket, see _no_jump) and keeps the
                                        perversion count is reported as a regular step
                                        (no event).
    segment_max_steps                   per segment of the path, its largest step
                                        (replacing max_step there); () for max_step
                                        everywhere.
    descent_corrector                   when Newton fails on a step from a state with a
                                        soft mode, the energy descent
                                        (solver.newton.minimize_energy) gets this many
                                        iterations from the same predictor before the
                                        step is cut; 0: cut at once (see _correct).
    soft_ratio                          a state's lowest mode is soft when
                                        0 < λ1 < soft_ratio·λ2 (_soft): its steps are
                                        corrected by the split and the descent first.
                                        Why 0.05, not 0.01 (before 2026-12-14): past
                                        fig2-z088's absorption (default mesh) λ1/λ2
                                        went 0.021 → 0.003 → 0.011 → 0.053 (λ2 ≈
                                        2.3e-7 N/mm), and where it was above 0.01
                                        plain Newton failed (4 cuts of 20 iterations,
                                        then a fold 'snap' releasing ~1e-6 N·mm). From
                                        its state 460, side by side: 0.01 reached
                                        n = −4.0348 in 6 steps, 215 iterations, 438 s;
                                        0.05 reached −4.0619 in 6 steps, 119
                                        iterations, 454 s, no snap. The ci rod's whole
                                        protocol: 1 505 → 1 476 iterations, 224 → 233 s;
                                        the Kirchhoff rod's (fig3): 5 809 → 4 578, 77
                                        → 67 s; the same events.
    soft_mode_split                     from a state with a soft mode, try the split
                                        corrector (solver.newton.soft_mode_solve)
                                        before the descent (see _correct).
    snap_extrapolate                    a snap's energy descent doubles its
                                        well-predicted steps while the energy falls
                                        (NewtonControls.extrapolate; the path's own
                                        descents keep ``newton``'s). Off: the doubled
                                        steps overshot the valleys of a snap and the
                                        trust region shrank after each (measured by
                                        benchmarks/snap_descent.py, README).
    locate_phase_changes                a converged, stable step across which the number of
                                        perversions (model.chirality) changes is cut
                                        like a failed one until it is no longer than
                                        locate_tolerance: the continuous injections and
                                        absorptions are then located as the snaps are,
                                        not left to the step size. Off by default (the
                                        FE rod); the Kirchhoff rod turns it on
                                        (kirchhoff/rod_output.py), whose steps grew to
                                        0.03–0.1 turn where its absorption lies.
    newton                              nonlinear solver settings.
    """

    initial_step: float = 0.004
    min_step: float = 1e-5
    max_step: float = 0.02
    growth: float = 1.5
    cut: float = 0.5
    fast_iterations: int = 6
    step_cost: bool = True
    locate_tolerance: float = 1e-4
    n_scale: float = 1.0
    z_scale: float = 1.0
    snap_amplitude: float = 1e-3
    length_scale: float = 0.0
    n_eigenvalues: int = 3
    predictor: str = "linear"
    jump_tolerance: float = 0.2
    release_tolerance: float = 1e-9
    segment_max_steps: tuple = ()
    descent_corrector: int = 30
    soft_ratio: float = 5e-2
    soft_mode_split: bool = True
    snap_extrapolate: bool = False
    locate_phase_changes: bool = False
    newton: NewtonControls = field(
        default_factory=lambda: NewtonControls(stall_iterations=STALL_ITERATIONS))

    def __post_init__(self):
        if not 0 < self.min_step <= self.initial_step <= self.max_step:
            raise ValueError(
                "steps must satisfy 0 < min_step <= initial_step <= max_step, got "
                f"{self.min_step}, {self.initial_step}, {self.max_step}"
            )
        if not 0 < self.cut < 1 or self.growth < 1:
            raise ValueError(f"need 0 < cut < 1 and growth >= 1, got {self.cut}, {self.growth}")
        if self.predictor not in ("quadratic", "linear", "none"):
            raise ValueError(
                f"predictor '{self.predictor}': allowed 'quadratic', 'linear', 'none'")
        if self.n_scale <= 0 or self.z_scale <= 0:
            raise ValueError("n_scale and z_scale must be > 0")
        if not 0 < self.soft_ratio < 1:
            raise ValueError(f"soft_ratio must be in (0, 1), got {self.soft_ratio}")
        if self.descent_corrector < 0:
            raise ValueError(f"descent_corrector must be >= 0, got {self.descent_corrector}")
        if any(not cap >= self.min_step for cap in self.segment_max_steps):
            raise ValueError(f"segment_max_steps must be >= min_step, got "
                             f"{self.segment_max_steps}")

    def max_step_on(self, stage: int) -> float:
        """The largest step on segment ``stage``."""
        caps = self.segment_max_steps
        return float(caps[stage]) if stage < len(caps) else self.max_step


def controls_from_case(case, **overrides) -> PathControls:
    """PathControls from a case's [protocol] and [solver] tables (helixfem.case)."""
    p, s, g = case.protocol, case.solver, case.geometry
    points = p.waypoints(g)
    # segments at constant n stretch the rod: no snap there, so the stretch may have its
    # own, larger cap (measured on fig3's stretch: 0.04 instead of 0.01 gave the same end
    # state to 6 digits with 21 steps instead of 66, 712 s instead of 2 312 s)
    caps = tuple(p.stretch_max_step if (p.stretch_max_step > 0 and abs(b[0] - a[0]) < 1e-12)
                 else p.max_step for a, b in zip(points[:-1], points[1:], strict=True))
    base = dict(
        initial_step=p.initial_step,
        min_step=p.min_step,
        max_step=p.max_step,
        locate_tolerance=max(p.min_step, min(1e-4, p.initial_step)),
        n_scale=abs(g.coils),
        z_scale=g.length,
        length_scale=max(g.radius, g.thickness),
        predictor=getattr(s, "predictor", "linear"),
        soft_mode_split=getattr(s, "soft_mode_split", True),
        segment_max_steps=caps,
        newton=NewtonControls(tolerance=s.tolerance, max_iterations=s.max_iterations,
                              stall_iterations=STALL_ITERATIONS,
                              descent_iterations=getattr(s, "snap_iterations",
                                                         NewtonControls.descent_iterations),
                              retract=getattr(s, "section_rotations", True)),
    )
    base.update(overrides)
    return PathControls(**base)


def waypoints_from_case(case) -> list[tuple[float, float]]:
    """The case's protocol as absolute (n, z) waypoints: z = (z/L)·L, mm."""
    length = case.geometry.length
    return [(n, zl * length) for n, zl in case.protocol.waypoints(case.geometry)]


class DescentStore:
    """Where a snap's energy descent keeps its progress (the interface; solver.run has
    the file-backed one). ``save(step, n, z, x, energy)`` receives every accepted iterate
    of the descent that leaves the stable state number ``step`` at (n, z), and its energy
    (N·mm) — an implementation decides how often to write; ``load(step, n, z, n_dofs)``
    returns the iterate saved for that snap or None; ``clear()`` forgets it once the snap
    is over; ``note(label, energy)`` hears of a descent iterate that is not saved (a
    softer stage's, labelled by it: solver.stability._descend), for progress only;
    ``save_stage(step, n, z, it)`` / ``load_stage(...)`` keep a softer stage's iterate
    (solver.stability.StageIterate) so that a chain resumes inside its stage. The
    latest of the two kinds is the snap's progress. The in-memory default below serves
    the tests."""

    def __init__(self) -> None:
        self._saved: tuple[int, float, float, np.ndarray] | None = None
        self._stage = None

    def save(self, step: int, n: float, z: float, x: np.ndarray,
             energy: float = math.nan) -> None:
        self._saved = (int(step), float(n), float(z), np.array(x, dtype=float, copy=True))
        self._stage = None

    def load(self, step: int, n: float, z: float, n_dofs: int) -> np.ndarray | None:
        if self._saved is None:
            return None
        s, n_s, z_s, x = self._saved
        return x.copy() if _same_snap(s, n_s, z_s, step, n, z) and x.shape == (n_dofs,) \
            else None

    def clear(self) -> None:
        self._saved = None
        self._stage = None

    def note(self, label: str, energy: float = math.nan) -> None:
        pass

    # a softer stage's iterate (solver.stability.StageIterate): the latest progress of
    # a snap is either it or a saved iterate, whichever came last
    def save_stage(self, step: int, n: float, z: float, it) -> None:
        self._saved = None
        self._stage = (int(step), float(n), float(z),
                       replace(it, x=np.array(it.x, dtype=float), y=np.array(it.y, dtype=float)))

    def load_stage(self, step: int, n: float, z: float, n_dofs: int):
        if self._stage is None or self._saved is not None:
            return None
        s, n_s, z_s, it = self._stage
        return it if _same_snap(s, n_s, z_s, step, n, z) and it.x.shape == (n_dofs,) \
            else None


def _same_snap(step_saved, n_saved, z_saved, step, n, z) -> bool:
    """Does progress saved for the snap after state ``step_saved`` at (n, z) belong to
    this one? The resumed follower re-locates the critical point from the same stable
    state: the same bracket to round-off, but any (n, z) within it is accepted (1e-3
    turn/mm)."""
    return step_saved == step and abs(n_saved - n) <= 1e-3 and abs(z_saved - z) <= 1e-3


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
    """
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

    def lin_at(x: np.ndarray) -> Linearisation:
        return linearise(model, x, blocks, linear_solver, stability, controls.n_eigenvalues)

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
                         amplitude, lin_at, deliver, result, descent_store, length_scale)
    result.completed = True
    return result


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


def _advance(model, state, segments, controls, blocks, linear_solver, stability, amplitude,
             lin_at, deliver, result, store=None, length_scale: float = 1.0) -> _State:
    """One accepted step (with its cuts, and a snap if the path lost stability).
    length_scale (mm) bounds the soft-mode corrector's moves (_correct)."""
    stage, arc = state.stage, state.arc
    seg_len = segments.lengths[stage]
    h_try = min(state.h, controls.max_step_on(stage))
    cuts = 0
    newton_iterations = 0
    locate = controls.locate_tolerance * (1 + 1e-9)  # a failure this short snaps
    predicting = controls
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
                       fallback=cuts > 0 or step_len <= locate)
        newton_iterations += res.iterations
        failure, lin_new = "newton", None
        if res.converged and _jumped(state, res, blocks, controls):
            failure = "jump"
        elif res.converged:
            lin_new = lin_at(res.x)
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
                            store)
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
            raise PathError(
                f"path following stopped on stage {stage} going from n = {state.n:.8g}, "
                f"z = {state.z:.8g} mm to n = {n_new:.8g}, z = {z_new:.8g} mm: {reason} "
                f"after {res.iterations} iterations, and the step {h_try:.3g} would be "
                f"below min_step = {controls.min_step:.3g}; the last converged state "
                f"(step {state.step}) is n = {state.n:.8g}, z = {state.z:.8g} mm",
                n_new, z_new, stage, result)


def _perversions(model, x: np.ndarray) -> int:
    return len(model.chirality(x).perversions)


def _phase_change_inside(model, state: _State, x_new: np.ndarray, step_len: float,
                         locate: float, controls: PathControls) -> bool:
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
             max_move: float = 1.0, fallback: bool = True) -> NewtonResult:
    """The equilibrium nearest the predictor y: Newton; from a state with a ``soft``
    mode (_soft) the Levenberg–Marquardt descent of the energy first, with
    ``controls.descent_corrector`` iterations, and Newton from the same y only if it
    fails. Before both, when ``soft_mode`` = (mode, λ) of that state is given, the
    soft mode split off (solver.newton.soft_mode_solve, moves ≤ ``max_move`` mm); if
    it fails and not ``fallback``, the step fails at once (the follower passes
    fallback=False on a step's first try, unless its failure would be a snap, not a
    cut: after the split failed there, the descent and Newton failed too, 10 times out
    of 10 on the ci and default-mesh fig3 rods' soft stretches, at 50 factorisations
    each, while the cut step converged by the split every time).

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
    balance test (_jumped) and stability test still decide whether it is on the branch.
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
    if soft and soft_mode is not None:
        split = soft_mode_solve(model, y, soft_mode[0], soft_mode[1], max_move,
                                controls.newton, linear_solver, blocks)
        if split.converged or not fallback:
            return split
        spent = split.iterations
    if soft and controls.descent_corrector > 0:
        budget = replace(controls.newton, descent_iterations=controls.descent_corrector)
        alt = minimize_energy(model, y, budget, linear_solver, blocks)
        if alt.converged or alt.reason in ("inadmissible", "nan"):
            return replace(alt, iterations=alt.iterations + spent)
        spent += alt.iterations
    res = newton_solve(model, y, controls.newton, linear_solver, blocks)
    return replace(res, iterations=res.iterations + spent)


def _jumped(state: _State, res: NewtonResult, blocks: FreeBlocks,
            controls: PathControls) -> bool:
    """Did Newton leave the branch? Along a branch dE = g_c·dx_c (the reactions' work),
    so the energy change of a step must match the trapezoidal work ½(g_c,A + g_c,B)·Δx_c
    up to the rule's O(h³) error; a converged state that misses it by more than
    ``jump_tolerance`` of the step's work lies on another branch (Newton slid across a
    fold). Such a step is cut like a failed one, which bisects towards the fold."""
    c = blocks.clamped
    dc = res.x[c] - state.x[c]
    work = 0.5 * float((state.gradient[c] + res.gradient[c]) @ dc)
    de = res.energy - state.energy
    noise = 1e3 * np.finfo(float).eps * max(abs(res.energy), abs(state.energy))
    return abs(de - work) > controls.jump_tolerance * max(abs(work), abs(de)) + noise


def _no_jump(info: dict, controls: PathControls) -> bool:
    """A descent that kept the number of perversions and released no more energy than
    can be told from zero did not snap. That is release_tolerance of the energy (1e-9
    by default: round-off of the energies and of the work is ~1e-12 of them) plus the
    uncertainty of the trapezoidal work over the bracket, half the difference of its
    left and right rules, ½|Δg_c·Δx_c| (``work_uncertainty``). Why the second term:
    approaching a fold M(n) bends like √(n_f − n), the trapezoid's error grows, and on
    the 3D fig3 rod past the absorption (E = 10.66 N·mm, steps of 6e-4 turn) every
    descent that found the same branch again 'released' 1.1–1.3e-8 N·mm, just above
    1e-9·E, against an uncertainty of ~7e-8: eight such 'snaps' were recorded. A real
    snap releases a finite energy while the uncertainty vanishes with the located
    bracket (the truss's fold of tests/test_path.py: below 1 % of its release)."""
    scale = max(abs(info["energy_before"]), abs(info["energy_after"]), abs(info["work"]))
    limit = controls.release_tolerance * scale + info.get("work_uncertainty", 0.0)
    return (info["perversions_before"] == info["perversions_after"]
            and info["energy_released"] <= limit)


def _snap(model, state, res: NewtonResult, lin_new, failure, n_new, z_new, arc, arc_new,
          stage, segments, controls, blocks, linear_solver, amplitude, store=None):
    """Descend to a stable state at (n_new, z_new) past a critical point; None if none.
    The event's info has its wall time (s, the descent's; a resumed snap's counts from
    its resumption)."""
    t0 = time.perf_counter()
    if failure == "unstable":
        kind = "bifurcation"
        x_from, lin_from, e_from = res.x, lin_new, res.energy
        n_from, z_from = n_new, z_new
        g_from = res.gradient
    else:
        kind = "fold"
        x_from = set_clamps(model, state.x, n_new, z_new)
        lin_from, e_from = state.lin, state.energy
        n_from, z_from = state.n, state.z
        g_from = state.gradient
    # past a fold the last stable state, with the clamps moved on, is out of equilibrium
    # by a resolvable force and the descent starts from it; only an unstable start (a
    # bifurcation) needs the relaxation along its critical mode, which at a fold of the
    # ci rod's plateau cost ~85 s (3 constrained families) to find the same branch again
    mode = lin_from.mode if kind == "bifurcation" or not lin_from.stable else None
    saved = None if store is None else store.load(state.step, n_new, z_new, model.n_dofs)
    if saved is not None:
        saved = set_clamps(model, saved, n_new, z_new)
    in_stage = None if store is None or saved is not None else store.load_stage(
        state.step, n_new, z_new, model.n_dofs)
    if in_stage is not None:
        in_stage = replace(in_stage, x=set_clamps(model, in_stage.x, n_new, z_new),
                           y=set_clamps(model, in_stage.y, n_new, z_new))
    outcome = snap_to_stable(
        model, x_from, mode, lin_from.min_eigenvalue, blocks,
        replace(controls.newton, extrapolate=controls.snap_extrapolate), amplitude,
        linear_solver, start=saved,
        on_accept=None if store is None else (
            lambda x, e: store.save(state.step, n_new, z_new, x, e)),
        on_progress=None if store is None else store.note,
        on_stage=None if store is None else (
            lambda it: store.save_stage(state.step, n_new, z_new, it)),
        resume_stage=in_stage)
    if outcome is None:
        # the store keeps the descent's last iterate: a run stopped here (the descent's
        # budget spent) resumes it with a new budget
        return None
    if store is not None:
        store.clear()
    x_before = res.x if kind == "bifurcation" else state.x
    loads_before = model.loads(x_before, g_from)
    g_after = outcome.result.gradient
    loads_after = model.loads(outcome.x, g_after)
    c = blocks.clamped
    # trapezoidal, as in _jumped: its error is O(Δ³) where the descent found the same
    # branch again, so such a non-snap releases ~nothing; the first-order g_A·Δx_c left
    # O(Δ²) ~ 1e-9·E there (measured on the ci rod's mixed state, Δn ~ 1e-4), above
    # release_tolerance, and each was reported as a 'snap'. For a real snap Δx_c is the
    # located bracket, and the jump of g_c across it changes the work negligibly.
    dx_c = outcome.x[c] - x_before[c]
    work = 0.5 * float((g_from[c] + g_after[c]) @ dx_c) if kind == "fold" else 0.0
    # half the difference of the left and right rules (_no_jump)
    uncertainty = 0.5 * abs(float((g_after[c] - g_from[c]) @ dx_c)) if kind == "fold" else 0.0
    chi_b, chi_a = model.chirality(x_before), model.chirality(outcome.x)
    n_lo, z_lo = segments.point(stage, arc)
    info = dict(
        kind=kind,
        n_before=n_from, z_before=z_from, energy_before=e_from,
        torque_before=loads_before.torque, tension_before=loads_before.tension,
        alpha_before=chi_b.alpha, perversions_before=len(chi_b.perversions),
        min_eigenvalue_before=lin_from.min_eigenvalue,
        energy_after=outcome.result.energy,
        torque_after=loads_after.torque, tension_after=loads_after.tension,
        alpha_after=chi_a.alpha, perversions_after=len(chi_a.perversions),
        work=work, work_uncertainty=uncertainty,
        energy_released=e_from + work - outcome.result.energy,
        n_lo=n_lo, z_lo=z_lo, n_hi=n_new, z_hi=z_new,
        descent_iterations=outcome.iterations, descent_rounds=outcome.rounds,
        mode_sign=outcome.sign,
        wall_time=time.perf_counter() - t0,
    )
    new = _State(outcome.x, g_after, outcome.result.energy, outcome.linearisation, stage,
                 arc_new, n_new, z_new, controls.initial_step, state.step + 1)
    return new, info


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
