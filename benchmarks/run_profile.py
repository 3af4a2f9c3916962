"""The figures of a `helixfem solve` run, from the files it left: steps and Newton
iterations per phase of the protocol, each snap's descent, the solve sessions (a run
interrupted and resumed has several) and where their time went.

    python benchmarks/run_profile.py CASE_DIR

Phases: the stretch (stage 0), then the unwinding cut at its events — the natural
helix (+) before the injection, the mixed state (+/−) between injection and absorption,
the inverted helix (−) after it. Each event row is listed alone, with its descent (its
iterations are the Newton iterations of its step plus the descent's). The time buckets
are results/solve.json's (solver.profile): energy/gradient/tangent assembly,
factorisations, back-substitutions, eigenvalues; a session solved before the profile was
recorded has none, and its wall time is then only in the sessions' table. This prints
what a finished or partial run did; it runs nothing (benchmarks/fe_unwind.py times a
stretch of a run again, with the same buckets).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from postprocess.tables import read_table
from solver.profile import BUCKETS, merged

SIDES = {0: "(+)", 1: "(+/−)"}


def phases(history: dict) -> list[tuple[str, np.ndarray]]:
    """(label, row indices) in the order of the run: 'stretch', then the unwinding's
    stretches between events (labelled by the perversions they carry) and the events."""
    stage = history["stage"].astype(int)
    events = np.array([str(e or "") for e in history["event"]], dtype=object)
    rows = np.arange(len(stage))
    out = [("stretch", rows[stage == 0])] if (stage == 0).any() else []
    current: list[int] = []
    absorbed = False

    def close():
        if current:
            count = history["perversions"][current[-1]]
            side = "(−)" if absorbed and count == 0 else SIDES.get(int(count > 0), "(+/−)")
            out.append((side, np.array(current)))

    for i in rows[stage > 0]:
        if events[i]:
            close()
            current = []
            out.append((events[i], np.array([i])))
            absorbed = absorbed or events[i] == "absorption"
        else:
            current.append(i)
    close()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("case", type=Path)
    args = ap.parse_args()
    res = args.case / "results"
    if not (res / "history.csv").is_file() or not (res / "solve.json").is_file():
        ap.error(f"case: '{args.case}' has no results/history.csv and results/solve.json "
                 "(give the directory of a solved case)")
    history = read_table(res / "history.csv")
    solve = json.loads((res / "solve.json").read_text(encoding="utf-8"))
    sessions = solve.get("sessions", [solve])
    events = {int(e["step"]): e for e in solve.get("events", [])}

    total_its = int(np.nansum(history["iterations"]))
    print(f"run {args.case}: {len(history['step'])} states to n = {history['n'][-1]:.5g}, "
          f"z = {history['z'][-1]:.5g} mm; {total_its} Newton iterations; completed: "
          f"{solve.get('completed')}")
    print(f"\n{'phase':12s} {'states':>6s} {'n from':>9s} {'n to':>9s} {'iterations':>10s} "
          f"{'per state':>9s}")
    for label, idx in phases(history):
        its = int(np.nansum(history["iterations"][idx]))
        line = (f"{label:12s} {idx.size:6d} {history['n'][idx[0]]:9.5f} "
                f"{history['n'][idx[-1]]:9.5f} {its:10d} {its / idx.size:9.1f}")
        ev = events.get(int(history["step"][idx[0]])) if label in ("injection", "absorption",
                                                                   "snap") else None
        if ev is not None and ev.get("descent_iterations") is None:
            line += "   continuous (the perversion count changed on the branch: no snap)"
        elif ev is not None:
            wall = ev.get("wall_time")
            line += (f"   descent {ev.get('descent_iterations')} iterations"
                     f"{'' if wall is None else f' in {wall:.0f} s'}, released "
                     f"{ev.get('energy_released', float('nan')):.4g} N·mm")
        print(line)

    print(f"\n{'session':7s} {'from step':>9s} {'steps':>6s} {'iterations':>10s} "
          f"{'wall s':>8s} {'s/iteration':>11s}  stopped")
    for k, s in enumerate(sessions, 1):
        its = int(s.get("iterations", 0))
        wall = float(s.get("wall_time", 0.0))
        start = s.get("resumed_from")
        print(f"{k:7d} {'-' if start is None else start:>9} {s.get('steps', 0):6d} {its:10d} "
              f"{wall:8.0f} {wall / its if its else float('nan'):11.2f}  "
              f"{s.get('stopped') or ('completed' if s.get('completed') else '')}")
    print(f"{'all':7s} {'':9s} {solve.get('steps', 0):6d} {solve.get('iterations', 0):10d} "
          f"{float(solve.get('wall_time', 0.0)):8.0f}")
    print("(a session stopped inside a snap has that descent's iterations in its wall time "
          "only: they are counted with the step that completes the snap)")

    profiled = [s for s in sessions if s.get("time")]
    if not profiled:
        print("\nno session of this run recorded a profile")
        return
    wall = sum(float(s.get("wall_time", 0.0)) for s in profiled)
    time = merged(s["time"] for s in profiled)
    print(f"\nwhere the time went ({len(profiled)} profiled session(s), {wall:.0f} s; buckets "
          "are inclusive, the eigenvalues' solves are back-substitutions too):")
    print(f"{'bucket':16s} {'calls':>8s} {'seconds':>9s} {'share':>6s} {'ms/call':>8s}")
    for name in (*BUCKETS, *sorted(set(time) - set(BUCKETS))):
        if name in time:
            t = time[name]
            print(f"{name:16s} {t['calls']:8d} {t['seconds']:9.1f} "
                  f"{100 * t['seconds'] / max(wall, 1e-9):5.0f}% "
                  f"{1e3 * t['seconds'] / max(t['calls'], 1):8.1f}")


if __name__ == "__main__":
    main()
