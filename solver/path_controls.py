"""The path follower's settings: :class:`PathControls` (step sizes, predictor, corrector
and snap options) and their values for a case (:func:`controls_from_case`,
:func:`waypoints_from_case`)."""

from __future__ import annotations

from dataclasses import dataclass, field

from solver.nonlinear import NewtonControls

__all__ = [
    "STALL_ITERATIONS",
    "PathControls",
    "controls_from_case",
    "waypoints_from_case",
]


#: Newton's stall limit on the path (solver.nonlinear.NewtonControls.stall_iterations): a cut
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
                                        (see step_control._next_step); off: the same length
                                        again.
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
                                        reactions' work in a step (see
                                        step_control._jumped).
    release_tolerance                   a snap that releases less than this fraction of
                                        the energy (plus the uncertainty of the work
                                        over the bracket, see snaps._no_jump) and keeps the
                                        perversion count is reported as a regular step
                                        (no event).
    segment_max_steps                   per segment of the path, its largest step
                                        (replacing max_step there); () for max_step
                                        everywhere.
    descent_corrector                   when Newton fails on a step from a state with a
                                        soft mode, the energy descent
                                        (solver.descent.minimize_energy) gets this many
                                        iterations from the same predictor before the
                                        step is cut; 0: cut at once (see
                                        correctors._correct).
    soft_ratio                          a state's lowest mode is soft when
                                        0 < λ1 < soft_ratio·λ2 (correctors._soft): its
                                        steps have the split and the descent as
                                        correctors besides Newton (split_first_ratio
                                        says which goes first).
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
                                        corrector (solver.constrained.soft_mode_solve)
                                        before the descent (see correctors._correct).
    split_first_ratio                   from a soft state with λ1 ≥ split_first_ratio·λ2,
                                        Newton alone on a step's first try (a failure
                                        cuts the step), Newton, the split and the
                                        descent on its retries; below it the split
                                        first (see correctors._correct). Why 0.01: on
                                        the ci rod Newton failed below λ1/λ2 ≈ 0.008,
                                        and above it reached further than the split
                                        (docs/design-notes.md).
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
    split_first_ratio: float = 1e-2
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
        if not 0 <= self.split_first_ratio <= self.soft_ratio:
            raise ValueError(f"split_first_ratio must be in [0, soft_ratio = "
                             f"{self.soft_ratio}], got {self.split_first_ratio}")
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
    """PathControls from a case's [protocol] and [solver] tables (casemodel.case)."""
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
