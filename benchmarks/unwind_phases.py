"""A case end to end in a fresh directory, timed per phase, checked against a reference run.

    python benchmarks/unwind_phases.py CASE_DIR [--reference RUN_DIR] [--output DIR]
                                       [--set solver.snap_seed=none ...]

Copies CASE_DIR's case.toml (and its mesh/, if any) into a fresh directory (--output, or
a temporary one), runs ``helixfem.solve`` there, and prints one row per phase of the
protocol (stretch, (+), each event, (+/−), (−)): states, Newton iterations, iterations per
state, wall time, and the time per iteration split into assembly (energy, gradient,
tangent), factorisation and the rest (back-substitutions, eigenvalues, the outputs).
With --reference (a finished run of the same case, e.g. the documented one), the
physics checks of issue "A paper figure in minutes" against it: the events (kind and
n), the plateau torque at the same n, the once-per-turn oscillation (period and
amplitude), the energy balance over the unwinding, the tractions against the reactions,
and that every reported state is stable. --set KEY=VALUE overrides a case key (e.g.
``solver.snap_seed=none`` for the run without the rod's seed, side by side). Prints
figures; asserts nothing. The machine's load (os.getloadavg) is printed with them.
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import sys
import tempfile
import time
import tomllib
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import helixfem.solve_stage as stage  # noqa: E402
from helixfem.api import load_case, solve  # noqa: E402
from postprocess.summary import model_summary, traction_check  # noqa: E402
from postprocess.tables import read_table  # noqa: E402
from solver.profile import Profile  # noqa: E402

ASSEMBLY = ("energy", "gradient", "tangent")


class _Clocked:
    """Wraps StateWriter: the wall clock and the profile's seconds at every state."""

    marks: list[tuple[int, float, dict]] = []
    profiles: list[Profile] = []


def _instrument() -> None:
    writer_call = stage.StateWriter.__call__

    def clocked(self, record):
        writer_call(self, record)
        seconds = dict(_Clocked.profiles[-1].seconds) if _Clocked.profiles else {}
        _Clocked.marks.append((record.step, time.perf_counter(), seconds))

    class KeptProfile(Profile):
        def __init__(self, *a, **k):
            super().__init__(*a, **k)
            _Clocked.profiles.append(self)

    stage.StateWriter.__call__ = clocked
    stage.Profile = KeptProfile


def _phases(history: dict) -> list[tuple[str, np.ndarray]]:
    from run_profile import phases

    return phases(history)


def _fresh(case_dir: Path, output: Path | None, overrides: list[str]) -> Path:
    out = Path(output) if output else Path(tempfile.mkdtemp(prefix="helixfem-bench-"))
    if out.exists() and any(out.iterdir()):
        raise SystemExit(f"{out} is not empty: give a new --output")
    out.mkdir(parents=True, exist_ok=True)
    text = (case_dir / "case.toml").read_text(encoding="utf-8")
    if overrides:
        data = tomllib.loads(text)
        for item in overrides:
            key, _, value = item.partition("=")
            table, _, name = key.partition(".")
            try:
                parsed = tomllib.loads(f"v = {value}")["v"]
            except tomllib.TOMLDecodeError:
                parsed = value
            data.setdefault(table, {})[name] = parsed
        text = "\n".join(f"[{t}]\n" + "\n".join(f"{k} = {_toml(v)}" for k, v in keys.items())
                         for t, keys in data.items()) + "\n"
    (out / "case.toml").write_text(text, encoding="utf-8")
    if (case_dir / "mesh").is_dir():
        shutil.copytree(case_dir / "mesh", out / "mesh")
    return out


def _toml(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return f'"{v}"'
    return repr(v)


def phase_table(history: dict, marks, t0: float) -> None:
    steps = np.asarray(history["step"], dtype=int)
    by_step = {s: (t, sec) for s, t, sec in marks}
    print(f"\n{'phase':12s} {'states':>6s} {'iter':>6s} {'it/st':>6s} {'wall s':>8s} "
          f"{'s/iter':>7s} {'assembly':>8s} {'factor':>7s} {'rest':>6s}")
    prev_t, prev_sec = t0, {}
    for label, rows in _phases(history):
        if rows.size == 0:
            continue
        last = int(steps[rows[-1]])
        t, sec = by_step.get(last, (math.nan, {}))
        wall = t - prev_t
        its = int(np.nansum(np.asarray(history["iterations"], dtype=float)[rows]))
        d = {k: sec.get(k, 0.0) - prev_sec.get(k, 0.0) for k in set(sec) | set(prev_sec)}
        assembly = sum(d.get(k, 0.0) for k in ASSEMBLY)
        factor = d.get("factorise", 0.0)
        per = max(its, 1)
        print(f"{label:12s} {rows.size:6d} {its:6d} {its / rows.size:6.1f} {wall:8.1f} "
              f"{wall / per:7.3f} {assembly / per:8.3f} {factor / per:7.3f} "
              f"{(wall - assembly - factor) / per:6.3f}")
        prev_t, prev_sec = t, sec


def checks(run: Path, reference: Path, case) -> None:
    """The physics of the new run against the reference run, printed side by side."""
    new, ref = (read_table(p / "results" / "history.csv") for p in (run, reference))
    z = float(case.protocol.z_over_L * case.geometry.length)
    n0 = case.geometry.coils
    a, b = model_summary(new, z, n0), model_summary(ref, z, n0)
    print("\nphysics against the reference run")
    for key in ("injection", "absorption"):
        ea, eb = a[key], b[key]
        print(f"  {key:10s} n = {ea['n']} ({ea.get('kind')}) against {eb['n']} "
              f"({eb.get('kind')})")
    print(f"  events {a['events']} against {b['events']}")
    # the plateau at the same n: the reference's torque interpolated at the new mixed n
    rows = np.flatnonzero(np.abs(np.asarray(new["z"]) - z) < 1e-6 * z)
    mixed = rows[np.nan_to_num(np.asarray(new["perversions"], dtype=float)[rows]) >= 1]
    rrows = np.flatnonzero(np.abs(np.asarray(ref["z"]) - z) < 1e-6 * z)
    rmixed = rrows[np.nan_to_num(np.asarray(ref["perversions"], dtype=float)[rrows]) >= 1]
    if mixed.size and rmixed.size:
        n_ref, m_ref = ref["n"][rmixed], ref["torque"][rmixed]
        order = np.argsort(n_ref)
        inside = (new["n"][mixed] >= n_ref.min()) & (new["n"][mixed] <= n_ref.max())
        m_new = float(np.mean(new["torque"][mixed][inside]))
        m_same = float(np.mean(np.interp(new["n"][mixed][inside], n_ref[order],
                                         m_ref[order])))
        print(f"  plateau M {m_new:.6g} N·mm against {m_same:.6g} at the same n "
              f"({100 * (m_new / m_same - 1):+.3f} %)")
    for name, s in (("new", a), ("reference", b)):
        osc, eb = s["oscillation"] or {}, s["energy_balance_unwinding"] or {}
        print(f"  {name:9s}: oscillation period {osc.get('period')} turn, amplitude "
              f"{osc.get('amplitude')} N·mm; energy balance (unwinding) "
              f"{eb.get('relative')} of the work")
    tr = traction_check(new, z) or {}
    print(f"  tractions against reactions: {tr}")
    eig = np.asarray(new["min_eigenvalue"], dtype=float)
    print(f"  states with λ_min ≤ 0: {int(np.sum(eig <= 0))} of {eig.size}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("case", type=Path)
    ap.add_argument("--reference", type=Path)
    ap.add_argument("--output", type=Path)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = ap.parse_args()
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    run = _fresh(args.case, args.output, args.set)
    case = load_case(run)
    _instrument()
    print(f"run in {run}; load average {os.getloadavg()}")
    t0 = time.perf_counter()
    solve(case, run, progress=True)
    wall = time.perf_counter() - t0
    history = read_table(run / "results" / "history.csv")
    print(f"solve: {wall:.1f} s, {history['n'].size} states, "
          f"{int(np.nansum(history['iterations']))} Newton iterations; "
          f"load average after {os.getloadavg()}")
    phase_table(history, _Clocked.marks, t0)
    if args.reference:
        checks(run, args.reference, case)


if __name__ == "__main__":
    main()
