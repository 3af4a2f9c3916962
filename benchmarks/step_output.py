"""What a converged state costs besides Newton: the per-state work of `helixfem solve`
(helixfem.solve_stage.StateWriter) on one state of a finished run. Prints figures; asserts nothing.

    python benchmarks/step_output.py RUN_DIR STEP [--repeat 3]

For the state STEP of RUN_DIR (its VTU frame and history row), best of --repeat (s):
the handedness (FERod.chirality), the self-contact gap (solver.records.centerline_gap), the
clamp tractions (solver.tractions.clamp_traction_loads), the frame's fields
(FERod.fields), the whole VTU frame (solver.frames.FrameWriter.write, into a temporary
folder), the checkpoint (solver.output.write_checkpoint with x and x_previous), and, for
scale, one tangent assembly (whole, then split into H_ff and H_fc, and assembled straight
into the blocks as the solvers do) and one factorisation of the same state. Why: on fig2-z082's
soft stretch (default mesh, MKL on two threads, the machine to itself) a session's
buckets (tangent, factorisation, gradient, energy, back-substitution, eigenvalues) held
309 of its 454 s over 24 states: ~6 s a state went elsewhere, as much as five Newton
iterations there.
"""

from __future__ import annotations

import argparse
import dataclasses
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
from solver.fe_case import kernel_threads  # noqa: E402
from solver.hyperelastic import FERod  # noqa: E402
from solver.linear import DirectSolver  # noqa: E402
from solver.newton import FreeBlocks  # noqa: E402
from solver.records import centerline_gap  # noqa: E402


def _best(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def _state(run: Path, step: int):
    """(case, mesh, rod with the case's kernel threads, start record) of state STEP."""
    case = load_case(run / "case.toml")
    rod_mesh = load_or_build_mesh(case, run / "mesh", print)
    model = FERod(rod_mesh, case.geometry, case.material, case.solver.quadrature_order,
                  threads=kernel_threads(case.solver.threads))
    return case, rod_mesh, model, _record_from_frame(case, str(run), str(step))


def main() -> None:
    from mesh.rodgeometry import section_stations
    from solver.frames import FrameWriter
    from solver.output import write_checkpoint
    from solver.tractions import clamp_traction_loads

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path, help="a run directory with frames")
    ap.add_argument("step", type=int, help="a state of it")
    ap.add_argument("--repeat", type=int, default=3, help="best of this many")
    args = ap.parse_args()
    case, rod_mesh, model, record = _state(args.run, args.step)
    threads = model.threads
    x = record.x
    stations = section_stations(rod_mesh)
    chirality = model.chirality(x)
    blocks = FreeBlocks(model.n_dofs, model.clamped)
    solver = DirectSolver(case.solver.linear_solver)
    with tempfile.TemporaryDirectory() as tmp:
        frames = FrameWriter(Path(tmp), rod_mesh, model)
        g = model.gradient(x)
        record = dataclasses.replace(record, loads=model.loads(x, g), energy=model.energy(x))
        items = [
            ("chirality", lambda: model.chirality(x)),
            ("contact gap", lambda: centerline_gap(rod_mesh, stations, model.positions(x),
                                                   case.geometry.thickness)),
            ("clamp tractions", lambda: clamp_traction_loads(model, x)),
            ("frame fields", lambda: model.fields(x)),
            ("VTU frame", lambda: frames.write(record, chirality)),
            ("checkpoint", lambda: write_checkpoint(Path(tmp) / "checkpoint.npz",
                                                    {"x": x, "x_previous": x})),
        ]
        per_state = 0.0
        print(f"{args.run} state {args.step}: {model.n_dofs} dofs, {threads} kernel threads")
        for name, fn in items:
            t = _best(fn, args.repeat)
            per_state += t
            print(f"{name:>16}: {t:7.3f} s", flush=True)
        print(f"{'per state':>16}: {per_state:7.3f} s")

        def tangent():
            model._cache_x = None  # a fresh evaluation, not the cache
            return model.hessian(x)

        print(f"{'(tangent)':>16}: {_best(tangent, args.repeat):7.3f} s")
        h = model.hessian(x)
        print(f"{'(split)':>16}: {_best(lambda: blocks.split(h), args.repeat):7.3f} s")
        h_ff, _ = blocks.split(h)

        def tangent_in_blocks():
            model._cache_x = None
            return blocks.tangent(model, x)

        # what the solvers use: the kernel adds into H_ff and H_fc, no split
        print(f"{'(tangent, blocks)':>16}: {_best(tangent_in_blocks, args.repeat):7.3f} s")
        print(f"{'(factorise)':>16}: {_best(lambda: solver.factorize(h_ff), args.repeat):7.3f} s")
    print(f"sizes: x {np.asarray(x).nbytes / 1e6:.1f} MB")


if __name__ == "__main__":
    main()
