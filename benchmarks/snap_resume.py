"""A snap interrupted inside a softer stage of its descent, resumed there, against the
same snap uninterrupted: the state after it, the descent iterations and the wall time.
Prints figures; asserts nothing.

    python benchmarks/snap_resume.py RUN_DIR STEP [--stop-after K]

RUN_DIR is a finished `helixfem solve` of a case whose snap follows its state STEP
(e.g. a run of cases/ci and the state before its injection). From that state the
follower runs to the snap three times with a results/descent.npz-like store written on
every iterate: once through; once stopped at the K-th iterate of a softer stage (the
interruption a session's end makes); once resumed from what the stopped one kept.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from fe_unwind import _record_from_frame  # noqa: E402

from casemodel.case import load_case  # noqa: E402
from helixfem.descent_file import DescentFile  # noqa: E402
from helixfem.solve_stage import load_or_build_mesh  # noqa: E402
from solver.hyperelastic import FERod  # noqa: E402
from solver.linear import DirectSolver  # noqa: E402
from solver.output import read_checkpoint  # noqa: E402
from solver.path import controls_from_case, follow_path, waypoints_from_case  # noqa: E402


class _Snapped(Exception):
    pass


class _Stopped(Exception):
    pass


class _StopInStage(DescentFile):
    def __init__(self, path, after):
        super().__init__(path, interval=0.0)
        self.after, self.kept = after, []

    def save_stage(self, step, n, z, it):
        super().save_stage(step, n, z, it)
        self.kept.append(it.stage)
        if len(self.kept) >= self.after:
            raise _Stopped


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("step", type=int)
    ap.add_argument("--stop-after", type=int, default=40)
    args = ap.parse_args()
    case = load_case(args.run / "case.toml")

    rod_mesh = load_or_build_mesh(case, args.run / "mesh", print)
    start = _record_from_frame(case, str(args.run), str(args.step))

    def snap(store):
        model = FERod(rod_mesh, case.geometry, case.material, case.solver.quadrature_order,
                      threads=1)
        got = []

        def on_step(record):
            got.append(record)
            if record.event:
                raise _Snapped

        t = time.perf_counter()
        try:
            follow_path(model, waypoints_from_case(case), controls_from_case(case),
                        on_step=on_step, start=start,
                        linear_solver=DirectSolver(case.solver.linear_solver),
                        stability=True, keep_states=True, descent_store=store)
        except _Snapped:
            return got[-1], time.perf_counter() - t
        raise SystemExit(f"no snap after state {args.step}")

    scratch = args.run / "results" / "snap_resume.npz"
    scratch.unlink(missing_ok=True)
    full, t_full = snap(DescentFile(scratch, interval=0.0))
    scratch.unlink(missing_ok=True)
    cut = _StopInStage(scratch, args.stop_after)
    try:
        snap(cut)
    except _Stopped:
        pass
    kept = read_checkpoint(scratch)
    again, t_again = snap(DescentFile(scratch, interval=0.0))
    scratch.unlink(missing_ok=True)
    for name, r, t in (("through", full, t_full), ("resumed", again, t_again)):
        if r is again:
            print(f"stopped at the {len(cut.kept)}th iterate of stage {cut.kept[-1]} "
                  f"(descent.npz keys {sorted(kept)})")
        print(f"{name}: {r.event} at n = {r.n:.6f}, E after {r.energy:.12g} N·mm, "
              f"M {r.loads.torque:.10g} N·mm, "
              f"{r.event_info['descent_iterations']} descent iterations, {t:.1f} s")
    print(f"|ΔE|/E {abs(again.energy - full.energy) / abs(full.energy):.1e}, "
          f"max|Δx| {float(np.abs(again.x - full.x).max()):.1e} mm")


if __name__ == "__main__":
    main()
