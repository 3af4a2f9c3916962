"""A snap's energy descent with and without the extrapolation of well-predicted steps
(PathControls.snap_extrapolate, NewtonControls.extrapolate), side by side in one run.
Prints figures; asserts nothing.

    python benchmarks/snap_descent.py snap RUN_DIR STEP
    python benchmarks/snap_descent.py stage RUN_DIR DESCENT_NPZ [--iterations K]
    python benchmarks/snap_descent.py rod CASE_DIR
    python benchmarks/snap_descent.py chain RUN_DIR STEP [--softest 20 200 ...]
    python benchmarks/snap_descent.py seed RUN_DIR STEP

``snap``: from state STEP of a finished `helixfem solve` in RUN_DIR (e.g. a run of
cases/ci and the state before its injection) the follower runs to the snap once per
setting; printed: the descent's iterations (factorisations, accepted and rejected), the
wall time, the energy and torque after (the same minimum is expected).

``stage``: a softer stage's iterate saved by an interrupted snap (a copy of
results/descent.npz with ``stage``), descended K iterations at that stage per setting;
printed: the energy decrease and the accepted steps (on the default mesh a stage of
fig2-z088's injection ran ~2 h, too long to run to its end twice here).

``rod``: the case's whole protocol on the Kirchhoff rod (kirchhoff.rod_output, the same
follower and descent) per setting, into temporary directories; printed: wall time, the
iterations summed over rod.csv (a snap's row carries its descent's), the events, and the
largest torque difference between the two runs.

``chain``: as ``snap``, once per K/μ of the chain's softest stage (FERod
softest_bulk_ratio; 20 is the default, a value at or above the rod's own K/μ/2 descends
the rod alone); printed as ``snap``.

``seed``: as ``snap``, with and without the Kirchhoff rod's state beyond the event as the
descent's start (kirchhoff.seed); printed as ``snap``, plus the rod's own wall time.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from fe_unwind import _record_from_frame  # noqa: E402

from casemodel.case import load_case  # noqa: E402
from helixfem.solve_stage import load_or_build_mesh  # noqa: E402
from solver.hyperelastic import FERod  # noqa: E402
from solver.linear import DirectSolver  # noqa: E402
from solver.newton import FreeBlocks, minimize_energy  # noqa: E402
from solver.path import controls_from_case, follow_path, waypoints_from_case  # noqa: E402

SETTINGS = (("extrapolated", True), ("plain LM", False))  # before and since 2026-12-13


class _Snapped(Exception):
    pass


def _rod(run: Path, softest_bulk_ratio: float | None = None):
    """The case of RUN and its FE rod (one kernel thread); the chain's softest stage is
    the case's [solver] snap_softest_bulk_ratio unless given."""
    case = load_case(run / "case.toml")
    if softest_bulk_ratio is None:
        softest_bulk_ratio = case.solver.snap_softest_bulk_ratio
    rod_mesh = load_or_build_mesh(case, run / "mesh", print)
    model = FERod(rod_mesh, case.geometry, case.material, case.solver.quadrature_order,
                  threads=1, softest_bulk_ratio=softest_bulk_ratio)
    return case, model


def snap(run: Path, step: int) -> None:
    case, model = _rod(run)
    base = controls_from_case(case)
    for name, extrapolate in SETTINGS:
        _snap_once(name, case, model, run, step,
                   dataclasses.replace(base, snap_extrapolate=extrapolate))


def chain(run: Path, step: int, softest: list[float]) -> None:
    for ratio in softest:
        case, model = _rod(run, ratio)
        stages = ", ".join(m.label for m in model.volumetric_continuation()) or "none"
        _snap_once(f"from {ratio:g}", case, model, run, step, controls_from_case(case))
        print(f"{'':>12}  (softer stages: {stages})", flush=True)


def seed(run: Path, step: int) -> None:
    from kirchhoff.seed import rod_seeds

    case, model = _rod(run)
    controls = controls_from_case(case)
    _snap_once("descent", case, model, run, step, controls)
    snap_seed, seeds = rod_seeds(case, model.rod_mesh)
    _snap_once("rod seed", case, model, run, step, controls, snap_seed)
    print(f"{'':>12}  (the Kirchhoff rod: {len(seeds.records)} states, "
          f"{seeds.wall_time:.1f} s)", flush=True)


def _snap_once(name: str, case, model, run: Path, step: int, controls,
               snap_seed=None) -> None:
    start = _record_from_frame(case, str(run), str(step))
    got = []

    def on_step(record, got=got):
        got.append(record)
        if record.event:
            raise _Snapped

    t = time.perf_counter()
    try:
        follow_path(model, waypoints_from_case(case), controls, on_step=on_step,
                    start=start, linear_solver=DirectSolver(case.solver.linear_solver),
                    stability=True, keep_states=False, snap_seed=snap_seed)
        raise SystemExit(f"no snap after state {step}")
    except _Snapped:
        r = got[-1]
    print(f"{name:>12}: {r.event} at n = {r.n:.6f}, "
          f"{r.event_info['descent_iterations']} descent iterations, "
          f"{time.perf_counter() - t:.1f} s to the snap's end; E after "
          f"{r.energy:.10g} N·mm, M after {r.loads.torque:.8g} N·mm, "
          f"alpha {r.event_info.get('alpha_after', float('nan')):.4f}, "
          f"seed '{r.event_info.get('seed', '')}'", flush=True)


def stage(run: Path, descent_npz: Path, iterations: int) -> None:
    case, model = _rod(run)
    saved = np.load(descent_npz)
    if "stage" not in saved.files:
        raise SystemExit(f"{descent_npz} holds no softer stage's iterate")
    soft = model.volumetric_continuation()[int(saved["stage"])]
    blocks = FreeBlocks(model.n_dofs, model.clamped)
    base = dataclasses.replace(controls_from_case(case).newton,
                               descent_iterations=iterations)
    e0 = float(soft.energy(saved["x"]))
    print(f"{soft.label} iterate of step {int(saved['step'])} (n = {float(saved['n']):.5f})"
          f": E = {e0:.8f} N·mm; {iterations} iterations each")
    for name, extrapolate in SETTINGS:
        trace: list = []
        t = time.perf_counter()
        res = minimize_energy(soft, saved["x"], dataclasses.replace(base,
                                                                    extrapolate=extrapolate),
                              DirectSolver(case.solver.linear_solver), blocks, trace=trace)
        accepted = sum(1 for row in trace if row[1])
        print(f"{name:>12}: E {res.energy:.8f} N·mm (ΔE {res.energy - e0:.3e}), "
              f"{accepted} of {res.iterations} steps accepted, converged {res.converged}, "
              f"{time.perf_counter() - t:.1f} s", flush=True)


def rod(case_dir: Path) -> None:
    import kirchhoff.rod_output as rod_output
    from postprocess.tables import read_table

    case = load_case(case_dir / "case.toml")
    tables = []
    for name, extrapolate in SETTINGS:
        rod_output.controls_from_case = functools.partial(controls_from_case,
                                                          snap_extrapolate=extrapolate)
        with tempfile.TemporaryDirectory() as tmp:
            t = time.perf_counter()
            rod_output.write_rod_results(case, tmp)
            wall = time.perf_counter() - t
            table = read_table(Path(tmp) / "rod.csv")
        rod_output.controls_from_case = controls_from_case
        tables.append(table)
        events = [f"{table['event'][k]} at n = {table['n'][k]:.4f} "
                  f"({int(table['iterations'][k])} iterations)"
                  for k in range(len(table["n"])) if table["event"][k]]
        print(f"{name:>12}: {wall:.1f} s, {len(table['n'])} states, "
              f"{int(np.nansum(table['iterations']))} iterations; "
              f"{', '.join(events) or 'no events'}", flush=True)
    a, b = tables
    if a["n"].shape == b["n"].shape and np.allclose(a["n"], b["n"]):
        print(f"max |ΔM| over the states: {np.abs(a['torque'] - b['torque']).max():.2e} N·mm")
    else:
        print("the two runs took different states: compare the events above")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="what", required=True)
    a = sub.add_parser("snap")
    a.add_argument("run", type=Path)
    a.add_argument("step", type=int)
    b = sub.add_parser("stage")
    b.add_argument("run", type=Path)
    b.add_argument("descent_npz", type=Path)
    b.add_argument("--iterations", type=int, default=60)
    c = sub.add_parser("rod")
    c.add_argument("case_dir", type=Path)
    d = sub.add_parser("chain")
    d.add_argument("run", type=Path)
    d.add_argument("step", type=int)
    d.add_argument("--softest", type=float, nargs="+", default=[20.0, 200.0])
    e = sub.add_parser("seed")
    e.add_argument("run", type=Path)
    e.add_argument("step", type=int)
    args = ap.parse_args()
    if args.what == "snap":
        snap(args.run, args.step)
    elif args.what == "seed":
        seed(args.run, args.step)
    elif args.what == "chain":
        chain(args.run, args.step, args.softest)
    elif args.what == "stage":
        stage(args.run, args.descent_npz, args.iterations)
    else:
        rod(args.case_dir)


if __name__ == "__main__":
    main()
