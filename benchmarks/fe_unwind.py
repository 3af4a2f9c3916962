"""Benchmark of the FE rod's whole protocol (stretch, then n0 → −n0) with the path
follower: wall time, steps, Newton iterations, and where the time goes.

    python benchmarks/fe_unwind.py [CASE_DIR] [--start CHECKPOINT | --frame RUN:STEP]
                                   [--save FILE] [--steps] [--max-steps K] [--stop-n N]
                                   [--linear-solver auto|superlu|pardiso] [--threads K]
                                   [--no-soft-split] [--fast-iterations K] [--fast-only]
                                   [--soft-ratio R] [--first-step H] [--split-first-ratio R]

CASE_DIR (default cases/ci) is a case directory; its mesh/ is used if it matches, else
the mesh is built in memory. --start resumes from a results/checkpoint.npz (e.g. to time
a snap alone); --frame RUN:STEP starts from the state STEP of a finished run of the same
case (its solution VTU and history row: any stretch of a run can be timed again).
--steps prints a line per converged step. --linear-solver overrides the case's
[solver] linear_solver (two runs side by side compare solvers); --max-steps stops after
K converged steps, --stop-n after the first state with n below N; --threads overrides
[solver] threads (the element kernels' threads; PARDISO's are MKL_NUM_THREADS's);
--no-soft-split turns [solver] soft_mode_split off (side by side: the soft-mode
corrector against the descent-first one); --fast-iterations overrides the step
control's growth threshold (measured on the ci rod's (−) branch, 47 steps from its state
at n = −1.08: 6 → 355 iterations, 2 cuts; 10 → 343 iterations, 13 cuts: longer steps
fail more often, the steps are held by Newton's reach, not the threshold); --fast-only
turns PathControls.step_cost off (the step control before 2026-12-14: a slow step keeps
its length); --soft-ratio sets PathControls.soft_ratio; --first-step sets the first step from
--frame (normalised; default 1e-3). Ctrl-C
prints the figures so far. Nothing is written; asserts nothing (the physics checks are in tests/).

Buckets (wall seconds, inclusive of what they call): energy / gradient / tangent
assembly (FERod evaluations at levels 0/1/2, cache hits excluded), factorisations,
back-substitutions, eigenvalues (shift-invert Lanczos, whose solves are also counted as
back-substitutions), snaps (whole descents, inclusive of their own assembly and
factorisations).
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import replace
from pathlib import Path

import solver.linear as linear
import solver.snaps as snaps
from casemodel.case import load_case
from solver.fe_case import kernel_threads
from solver.hyperelastic import FERod
from solver.output import read_checkpoint, write_checkpoint
from solver.path import PathError, controls_from_case, follow_path, waypoints_from_case
from solver.profile import BUCKETS, Profile, profile_evaluations
from solver.records import record_from_arrays, record_to_arrays

PROFILE = Profile()


def _instrument(model: FERod, solver: linear.DirectSolver) -> None:
    profile_evaluations(model, PROFILE)  # the snap's softer copies too
    solver.profile = PROFILE  # every factorisation of the path goes through it
    snaps.snap_to_stable = PROFILE.wrap("snaps", snaps.snap_to_stable)


def _report(wall, records, model):
    steps = len(records)
    iterations = sum(r.iterations for r in records)
    events = [r for r in records if r.event]
    print(f"\ndofs {model.n_dofs}, steps {steps}, Newton iterations {iterations} "
          f"(events' descents included), cuts {sum(r.cuts for r in records)}, "
          f"wall {wall:.1f} s")
    for r in events:
        info = r.event_info or {}
        print(f"  {r.event:10s} n = {r.n:.5f}: M {info.get('torque_before', float('nan')):.5g}"
              f" → {info.get('torque_after', float('nan')):.5g} N·mm, released "
              f"{info.get('energy_released', float('nan')):.3g} N·mm, descent iterations "
              f"{info.get('descent_iterations')}")
    print(f"{'bucket':16s} {'calls':>7s} {'seconds':>9s} {'share':>6s}")
    for name in (*BUCKETS, "snaps"):
        seconds = PROFILE.seconds.get(name, 0.0)
        print(f"{name:16s} {PROFILE.calls.get(name, 0):7d} {seconds:9.1f} "
              f"{100 * seconds / max(wall, 1e-9):5.0f}%")


def _record_from_frame(case, run_dir: str, step: str):
    """A start record from the state ``step`` of a finished run of ``case``: the
    displacement of its VTU frame (float64, the solver's own state), and the stage and
    arc of its history row. The record has no state before it, so the first step uses
    the linear predictor; the next step is tried at 1e-3 (normalised)."""
    import numpy as np

    from postprocess.tables import read_table
    from solver.output import read_pvd, read_vtu_point_arrays
    from solver.path import StepRecord

    run = Path(run_dir) / "results"
    k = int(step)
    history = read_table(run / "history.csv")
    row = int(np.flatnonzero(history["step"] == k)[0])
    frame = dict(read_pvd(run / "solution.pvd"))[float(k)]
    x = read_vtu_point_arrays(run / frame, ["displacement"])["displacement"]
    n, z = float(history["n"][row]), float(history["z"][row])
    n_a, z_a = waypoints_from_case(case)[int(history["stage"][row])]  # the segment's start
    controls = controls_from_case(case)
    arc = math.hypot((n - n_a) / controls.n_scale, (z - z_a) / controls.z_scale)
    return StepRecord(step=k, stage=int(history["stage"][row]), n=n, z=z,
                      x=np.asarray(x, dtype=float).ravel(), energy=math.nan, loads=None,
                      iterations=0, min_eigenvalue=math.nan, arc=arc, next_step=1e-3)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("case", nargs="?", default="cases/ci", type=Path)
    ap.add_argument("--start", type=Path, help="a checkpoint.npz to resume from")
    ap.add_argument("--steps", action="store_true", help="print every converged step")
    ap.add_argument("--save", type=Path, help="write each converged state here (a "
                    "checkpoint.npz for --start, e.g. to time the snap that follows)")
    ap.add_argument("--linear-solver", choices=linear.METHODS,
                    help="override the case's [solver] linear_solver")
    ap.add_argument("--max-steps", type=int, default=0, help="stop after K steps")
    ap.add_argument("--threads", type=int, help="override the case's [solver] threads")
    ap.add_argument("--frame", help="RUN_DIR:STEP, start from that state of a finished run")
    ap.add_argument("--stop-n", type=float, help="stop after the first state with n < N")
    ap.add_argument("--no-soft-split", action="store_true",
                    help="[solver] soft_mode_split = false")
    ap.add_argument("--fast-iterations", type=int,
                    help="override PathControls.fast_iterations (a step that converged in "
                    "at most this many iterations makes the next one bigger)")
    ap.add_argument("--fast-only", action="store_true",
                    help="PathControls.step_cost = False: only a fast step grows")
    ap.add_argument("--soft-ratio", type=float,
                    help="override PathControls.soft_ratio (a state is soft when "
                    "λ1 < soft_ratio·λ2)")
    ap.add_argument("--split-first-ratio", type=float,
                    help="override PathControls.split_first_ratio (from a soft state "
                    "with λ1 < R·λ2 the split corrector first, else Newton first; "
                    "R = soft_ratio: the split first on every soft state)")
    ap.add_argument("--first-step", type=float, default=1e-3,
                    help="the first step from --frame (normalised; default 1e-3)")
    args = ap.parse_args()

    from helixfem.solve_stage import load_or_build_mesh

    case = load_case(args.case / "case.toml")
    mesh_dir = args.case / "mesh"
    if not (mesh_dir / "helix.vtu").exists():
        from mesh.helix import build_rod_mesh
        rod_mesh = build_rod_mesh(case.geometry, case.mesh)
    else:
        rod_mesh = load_or_build_mesh(case, mesh_dir, print)
    threads = kernel_threads(case.solver.threads if args.threads is None else args.threads)
    model = FERod(rod_mesh, case.geometry, case.material, case.solver.quadrature_order,
                  threads=threads, softest_bulk_ratio=case.solver.snap_softest_bulk_ratio)
    start = record_from_arrays(read_checkpoint(args.start)) if args.start else None
    if args.frame:
        start = replace(_record_from_frame(case, *args.frame.rsplit(":", 1)),
                        next_step=args.first_step)
    records = []
    solver = linear.DirectSolver(args.linear_solver or case.solver.linear_solver)
    _instrument(model, solver)
    t0 = time.perf_counter()

    def on_step(r):
        records.append(r)
        if ((args.max_steps and len(records) >= args.max_steps)
                or (args.stop_n is not None and r.n < args.stop_n)):
            raise KeyboardInterrupt
        if args.save:
            write_checkpoint(args.save, record_to_arrays(r, 0, 0))
        if args.steps or r.event:
            print(f"{r.step:5d} n={r.n:9.5f} z={r.z:8.3f} M={r.loads.torque:10.5f} "
                  f"T={r.loads.tension:9.5f} it={r.iterations:3d} cuts={r.cuts} "
                  f"h={r.step_size:.4g} λ={r.min_eigenvalue:.3g} {r.event} "
                  f"{time.perf_counter() - t0:7.1f}s", flush=True)

    try:
        overrides = {"soft_mode_split": not args.no_soft_split,
                     "step_cost": not args.fast_only}
        if args.soft_ratio is not None:
            overrides["soft_ratio"] = args.soft_ratio
        if args.fast_iterations is not None:
            overrides["fast_iterations"] = args.fast_iterations
        if args.split_first_ratio is not None:
            overrides["split_first_ratio"] = args.split_first_ratio
        controls = controls_from_case(case, **overrides)
        follow_path(model, waypoints_from_case(case), controls,
                    on_step=on_step, start=start, linear_solver=solver,
                    stability=case.solver.stability, keep_states=False)
    except PathError as exc:
        print(f"stopped: {exc}")
    except KeyboardInterrupt:
        print(f"stopped after {len(records)} steps" if records and (
            (args.max_steps and len(records) >= args.max_steps)
            or (args.stop_n is not None and records[-1].n < args.stop_n)) else "interrupted")
    _report(time.perf_counter() - t0, records, model)
    print(f"linear solver {solver.method}: {solver.counts or 'no PARDISO'}; "
          f"element kernel threads {threads}")


if __name__ == "__main__":
    main()
