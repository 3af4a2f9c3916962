"""Benchmark and studies of the Kirchhoff clamped rod (kirchhoff/rod.py).

    python benchmarks/rod_bench.py protocol CASE_DIR [--tree DIR] [--out DIR]
        a case's whole protocol on the rod, as `helixfem` runs it
        (kirchhoff.rod_output.write_rod_results): one line of wall and CPU time, states,
        Newton iterations, and the physics to compare — the events (kind, n), the
        plateau (mean M over the mixed states, and the mean over whole turns of n, which
        the states' spacing does not weigh, and over the mixed states' n range), the
        perversion's travel. --tree: run the
        project's code from another checkout DIR (e.g. an export of an older commit),
        so that old and new are timed by the same script.
    python benchmarks/rod_bench.py retract CASE_DIR [--at 6 2 0] [--dn 0.03 0.06 0.1]
        Newton's iterations for one unwinding step of dn turns from states of the case's
        protocol at n = --at (the linear predictor, the case's tolerance), with and
        without KirchhoffRod.retract (NewtonControls.retract).
    python benchmarks/rod_bench.py compare CASE_DIR --old DIR [--rounds 2]
        `protocol` of the old tree and of this one, in turn (old, new, old, new …: the
        machine's load drifts), each in its own process; prints every run's line, the
        medians, and the differences of the physics (events' n, plateau, travel).

    python benchmarks/rod_bench.py unwind [--epc 24] [--coils 9.5] [--z 0.82] [--out DIR]
                                          [--breakdown]
        the paper's protocol, n0 → −n0, with the shared path follower: wall time, steps,
        Newton iterations, the events (n, M before/after: the jumps), and the biphasic
        model's boundaries beside them (the extra unwinding the finite rod needs).
        --breakdown: where the wall time went (rod energy/gradient/Hessian, sparse
        factorisations, eigenvalues, tangent splits, output), by timers around those
        functions (no profiler overhead), with the load average.
    python benchmarks/rod_bench.py calls [--coils 9.5] [--epcs 24 72] [--repeat 7]
        time per call of energy, gradient and gradient+Hessian at a perturbed helix (best
        of --repeat, each at a new x so that the rod's one-state cache cannot answer).
    python benchmarks/rod_bench.py convergence [--epcs 12 24 48 96]
        M and T at fixed states of the paper's protocol against elements per coil:
        relative differences to the finest and the observed order.
    python benchmarks/rod_bench.py plateau [--coils 20] [--epc 24] [--n-stop 0]
        a long rod: M, T and α in the mixed state against the biphasic model at the same z.
    python benchmarks/rod_bench.py clamps [--coils 4.75 9.5 19 38] [--epc 72] [--z 0.82]
        the stretched natural winding (n0, z) of rods of the paper's section and pitch but
        different lengths against the biphasic (+) helix: what the clamps add to M and T.

Prints timings; asserts nothing (the physics checks are in tests/test_rod.py).
On a loaded 2-core machine run it with OPENBLAS_NUM_THREADS=1: with OpenBLAS's default two
threads the ARPACK eigenvalue estimates of the follower took 25 ms instead of 3–4 ms each
(unwind at 24 el./coil: 12.9 s against 1.9 s; same results).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import numpy as np


def _tree_from_argv():
    """--tree DIR: put that checkout first on sys.path, before the project is imported."""
    if "--tree" in sys.argv:
        tree = sys.argv[sys.argv.index("--tree") + 1]
        sys.path.insert(0, str(Path(tree).resolve()))


_tree_from_argv()

from casemodel.case import case_from_dict, load_case  # noqa: E402
from kirchhoff.rod import KirchhoffRod  # noqa: E402
from solver.newton import NewtonControls  # noqa: E402
from solver.path import controls_from_case, follow_path, waypoints_from_case  # noqa: E402


def _case(coils, epc, z_over_L, path=None):
    tables = {"geometry": {"coils": coils}, "rod": {"elements_per_coil": epc},
              "protocol": {"z_over_L": z_over_L}}
    if path is not None:
        tables["protocol"]["path"] = path
    return case_from_dict(tables)


def _biphasic(case):
    try:
        from kirchhoff import biphasic
    except ImportError:
        return None, None
    return biphasic, biphasic.BiphasicRod.from_case(case)


@contextlib.contextmanager
def _timed(totals):
    """Timers around the functions the rod's path following spends its time in (patched
    module attributes, restored on exit): totals[name] = [seconds, calls], exclusive (a
    factorisation inside the eigenvalue estimate counts as a factorisation only)."""
    import kirchhoff.rod_output as ro
    import solver.nonlinear as nl
    import solver.stability as ss

    children = []  # time spent in timed calls nested in the open ones

    def wrap(owner, name, label):
        inner = getattr(owner, name)

        def timed(*a, **k):
            children.append(0.0)
            t0 = time.perf_counter()
            try:
                return inner(*a, **k)
            finally:
                elapsed = time.perf_counter() - t0
                cell = totals[label]
                cell[0] += elapsed - children.pop()
                cell[1] += 1
                if children:
                    children[-1] += elapsed

        return inner, timed

    targets = [(KirchhoffRod, "energy", "rod energy"),
               (KirchhoffRod, "gradient", "rod gradient"),
               (KirchhoffRod, "hessian", "rod Hessian (+gradient)"),
               (KirchhoffRod, "chirality", "rod chirality"),
               (nl, "factorize", "factorisations"), (ss, "factorize", "factorisations"),
               (ss, "lowest_eigenpairs", "eigenvalues (ARPACK, dense eigh)"),
               (nl.FreeBlocks, "split", "FreeBlocks.split"),
               (ro, "contact_gap", "output: contact_gap"),
               (ro, "atomic_write_text", "output: files"), (ro, "write_pvd", "output: files"),
               (ro.HistoryFile, "append", "output: files")]
    saved = []
    for owner, name, label in targets:
        inner, timed = wrap(owner, name, label)
        saved.append((owner, name, inner))
        setattr(owner, name, timed)
    try:
        yield
    finally:
        for owner, name, inner in reversed(saved):
            setattr(owner, name, inner)


def unwind(args):
    from kirchhoff.rod_output import write_rod_results

    case = _case(args.coils, args.epc, args.z)
    out = Path(args.out or tempfile.mkdtemp(prefix="rod_bench_"))
    counts = {"steps": 0, "iterations": 0}

    def progress(rec):
        counts["steps"] += 1
        counts["iterations"] += rec.iterations

    totals = defaultdict(lambda: [0.0, 0])
    load0 = os.getloadavg()
    with _timed(totals) if args.breakdown else contextlib.nullcontext():
        t0 = time.perf_counter()
        write_rod_results(case, out, on_progress=progress)
        wall = time.perf_counter() - t0
    load1 = os.getloadavg()
    rod = KirchhoffRod.from_case(case)
    print(f"paper protocol n0 = {args.coils} -> {-args.coils} at z/L = {args.z}, "
          f"{args.epc} el./coil ({rod.n_dofs} dofs): {wall:.1f} s, {counts['steps']} states, "
          f"{counts['iterations']} Newton iterations; results in {out}")
    print(f"load average (1, 5, 15 min) before {_load(load0)}, after {_load(load1)}")
    if args.breakdown:
        for label, (sec, n) in sorted(totals.items(), key=lambda kv: -kv[1][0]):
            print(f"  {label:36s} {sec:7.2f} s {n:6d} calls {1e3 * sec / max(n, 1):7.3f} ms")
        rest = wall - sum(sec for sec, _ in totals.values())
        print(f"  {'rest (follower, predictor, Python)':36s} {rest:7.2f} s")
    rows = _read_csv(out / "rod.csv")
    print("event        kind          n        M_before    M_after     T_before    T_after")
    marks = []
    for i, r in enumerate(rows):
        if not r["event"]:
            continue
        before = rows[i - 1]
        m_b = float(r["torque_before"] or before["torque"])
        t_b = float(r["tension_before"] or before["tension"])
        marks.append((r["event"], float(r["n"])))
        print(f"{r['event']:12s} {r['event_kind']:12s} {float(r['n']):8.4f} {m_b:11.5f} "
              f"{float(r['torque']):11.5f} {t_b:10.5f} {float(r['tension']):10.5f}")
    bp, brod = _biphasic(case)
    if bp is not None:
        d = bp.phase_diagram(brod, [args.z])
        upper = float(d["n_over_n0_upper"][0]) * abs(args.coils)
        lower = float(d["n_over_n0_lower"][0]) * abs(args.coils)
        print(f"biphasic boundaries at z/L = {args.z}: injection n = {upper:.4f}, "
              f"absorption n = {lower:.4f}")
        for event, n in marks:
            ref = upper if n > 0 else lower
            print(f"  {event:12s} rod n = {n:8.4f}  biphasic n = {ref:8.4f}  "
                  f"extra unwinding {ref - n:+.4f} turns")


def _load(values):
    return ", ".join(f"{v:.2f}" for v in values)


def calls(args):
    """Per-call times of the rod's energy, gradient and gradient+Hessian."""
    for epc in args.epcs:
        rod = KirchhoffRod.from_case(_case(args.coils, epc, 0.82))
        rng = np.random.default_rng(0)
        x0 = rod.natural_state() + 0.01 * rng.standard_normal(rod.n_dofs)
        states = [x0 + 1e-9 * k for k in range(2)]  # alternate: a new x at every call
        inner = max(5, int(round(2000 / rod.n_dofs)))
        out = {}
        for name in ("energy", "gradient", "gradient_and_hessian"):
            fn = getattr(rod, name)
            best = math.inf
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                for k in range(inner):
                    fn(states[k % 2])
                best = min(best, (time.perf_counter() - t0) / inner)
            out[name] = best
        print(f"n0 = {args.coils}, {epc} el./coil ({rod.n_dofs} dofs): "
              + ", ".join(f"{k} {1e3 * v:.3f} ms" for k, v in out.items())
              + f"  (best of {args.repeat} x {inner}; load {_load(os.getloadavg())})")


def _read_csv(path):
    lines = Path(path).read_text().strip().split("\n")
    cols = lines[0].split(",")
    return [dict(zip(cols, line.split(","), strict=True)) for line in lines[1:]]


def _loads_at(case, stops, stability=False):
    """M, T at the waypoints ``stops`` (indices into the path) of the case's protocol."""
    rod = KirchhoffRod.from_case(case)
    controls = controls_from_case(case, predictor="quadratic",
                                  newton=NewtonControls(tolerance=1e-10))
    res = follow_path(rod, waypoints_from_case(case), controls, keep_states=False,
                      linear_solver="superlu", stability=stability)
    wp = waypoints_from_case(case)
    out = []
    for k in stops:
        n, z = wp[k]
        rec = next(r for r in res.records if abs(r.n - n) < 1e-12 and abs(r.z - z) < 1e-9)
        out.append((rec.loads.torque, rec.loads.tension))
    return np.array(out), rod.n_dofs


def convergence(args):
    path = [[9.5, 0.82], [7.0, 0.82]]
    rows = {}
    for epc in args.epcs:
        t0 = time.perf_counter()
        loads, dofs = _loads_at(_case(9.5, epc, 0.82, path), [1, 2])
        rows[epc] = loads
        print(f"epc {epc:4d} ({dofs:5d} dofs, {time.perf_counter() - t0:6.1f} s): "
              f"(n0, 0.82L): M = {loads[0, 0]:.7f} T = {loads[0, 1]:.7f}   "
              f"(7, 0.82L): M = {loads[1, 0]:.7f} T = {loads[1, 1]:.7f}")
    epcs = sorted(rows)
    finest = rows[epcs[-1]]
    for epc in epcs[:-1]:
        rel = np.abs(rows[epc] - finest) / np.abs(finest)
        print(f"epc {epc:4d}: |Δ|/|finest|  M {rel[0, 0]:.2e} T {rel[0, 1]:.2e} | "
              f"M {rel[1, 0]:.2e} T {rel[1, 1]:.2e}")
    for a, b, c in zip(epcs, epcs[1:], epcs[2:], strict=False):
        d1, d2 = np.abs(rows[a] - rows[b]), np.abs(rows[b] - rows[c])
        order = np.log(d1 / d2) / math.log(b / a)
        print(f"observed order from {a}, {b}, {c}: M {order[0, 0]:.2f} T {order[0, 1]:.2f} | "
              f"M {order[1, 0]:.2f} T {order[1, 1]:.2f}")


def plateau(args):
    from kirchhoff.rod_output import write_rod_results

    coils, z = args.coils, args.z
    case = _case(coils, args.epc, z, path=[[coils, z], [args.n_stop, z]])
    out = Path(args.out or tempfile.mkdtemp(prefix="rod_plateau_"))
    t0 = time.perf_counter()
    write_rod_results(case, out)
    print(f"n0 = {coils}, z/L = {z}, {args.epc} el./coil: {time.perf_counter() - t0:.1f} s")
    bp, brod = _biphasic(case)
    rows = _read_csv(out / "rod.csv")
    mixed = [r for r in rows if r["state"] == "mixed"]
    print(f"{len(mixed)} mixed states of {len(rows)}")
    for r in mixed[:: max(1, len(mixed) // 12)]:
        n, zz = float(r["n"]), float(r["z"])
        b = bp.equilibrium(brod, n, zz)
        print(f"n = {n:8.4f}  M rod {float(r['torque']):.5f} bi {b.torque:.5f} "
              f"({float(r['torque']) / b.torque - 1:+.2%})  T rod {float(r['tension']):.5f} "
              f"bi {b.tension:.5f} ({float(r['tension']) / b.tension - 1:+.2%})  "
              f"alpha rod {float(r['alpha']):.4f} bi {b.alpha:.4f}")
    _plateau_means(mixed, bp, brod)


def _plateau_means(mixed, bp, brod):
    """The plateau's M and T averaged over whole turns of the interior (one turn kept off
    each end of the mixed range: the snaps' neighbourhoods), which removes the
    once-per-turn oscillation, against the biphasic model's; and max |Δα| there."""
    n = np.array([float(r["n"]) for r in mixed])
    if n.size < 3 or n.max() - n.min() < 3.0:
        return
    hi = n.max() - 1.0
    turns = math.floor(hi - (n.min() + 1.0))
    lo = hi - turns
    keep = [r for r, v in zip(mixed, n, strict=True) if lo <= v <= hi]
    nn = np.array([float(r["n"]) for r in keep])
    order = np.argsort(nn)
    nn = nn[order]
    rod = {k: np.array([float(keep[i][k]) for i in order]) for k in ("torque", "tension", "alpha")}
    bi = [bp.equilibrium(brod, v, float(keep[i]["z"])) for v, i in zip(nn, order, strict=True)]
    ref = {"torque": np.array([b.torque for b in bi]), "tension": np.array([b.tension for b in bi]),
           "alpha": np.array([b.alpha for b in bi])}
    span = nn[-1] - nn[0]

    def mean(v):
        return float(np.sum(0.5 * (v[1:] + v[:-1]) * np.diff(nn)) / span)

    print(f"interior n in [{nn[0]:.3f}, {nn[-1]:.3f}] ({turns} whole turns, {nn.size} states):")
    for k, name in (("torque", "M"), ("tension", "T")):
        a, b = mean(rod[k]), mean(ref[k])
        print(f"  mean {name}: rod {a:.5f}, biphasic {b:.5f} ({a / b - 1:+.2%}); rod's "
              f"range {rod[k].min():.5f} … {rod[k].max():.5f}")
    print(f"  max |alpha rod − alpha biphasic| {np.abs(rod['alpha'] - ref['alpha']).max():.4f}")


def clamps(args):
    """The clamps' share of M and T at (n0, z): the rod against the infinite helix."""
    for coils in args.coils:
        case = _case(coils, args.epc, args.z, path=[[coils, args.z]])
        rod = KirchhoffRod.from_case(case)
        t0 = time.perf_counter()
        res = follow_path(rod, waypoints_from_case(case), controls_from_case(case),
                          keep_states=False, stability=False)
        r = res.records[-1]
        bp, brod = _biphasic(case)
        b = bp.equilibrium(brod, coils, r.z)
        print(f"n0 = {coils:6.2f}: M rod {r.loads.torque:.6f} biphasic {b.torque:.6f} "
              f"({r.loads.torque / b.torque - 1:+.2%})  T rod {r.loads.tension:.6f} "
              f"biphasic {b.tension:.6f} ({r.loads.tension / b.tension - 1:+.2%})  "
              f"E rod {r.energy:.5f} biphasic {b.energy:.5f}  "
              f"({time.perf_counter() - t0:.1f} s)")


def _whole_turn_mean(n, m):
    """Mean of M(n) over the largest whole number of turns inside the n range of the
    mixed states, trapezoidal in n: the once-per-turn oscillation averages out and the
    states' spacing carries no weight (unlike the mean over the states)."""
    order = np.argsort(n)
    n, m = n[order], m[order]
    turns = math.floor(n[-1] - n[0]) if n.size > 1 else 0
    if turns < 1:
        return math.nan
    lo = 0.5 * (n[0] + n[-1]) - 0.5 * turns
    grid = np.linspace(lo, lo + turns, 400 * turns + 1)
    values = np.interp(grid, n, m)
    return float(np.sum(0.5 * (values[1:] + values[:-1]) * np.diff(grid)) / turns)


def _n_mean(n, m):
    """Mean of M(n) over the whole n range of the mixed states, trapezoidal in n."""
    order = np.argsort(n)
    n, m = n[order], m[order]
    span = n[-1] - n[0] if n.size > 1 else 0.0
    return float(np.sum(0.5 * (m[1:] + m[:-1]) * np.diff(n)) / span) if span > 0 else math.nan


def protocol(args):
    from kirchhoff.rod_output import write_rod_results
    from postprocess.summary import model_summary, unwinding_rows
    from postprocess.tables import read_table

    case = load_case(Path(args.case_dir) / "case.toml")
    counts = {"states": 0, "iterations": 0}

    def progress(rec):
        counts["states"] += 1
        counts["iterations"] += rec.iterations

    with contextlib.ExitStack() as stack:
        out = args.out or stack.enter_context(tempfile.TemporaryDirectory(prefix="rod_"))
        t0, c0 = time.perf_counter(), time.process_time()
        write_rod_results(case, out, on_progress=progress)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        table = read_table(Path(out) / "rod.csv")
    z = case.protocol.z_over_L * case.geometry.length
    summary = model_summary(table, z, case.geometry.coils)
    rows = unwinding_rows(table, z)
    mixed = np.array([str(v) == "mixed" for v in table["state"][rows]], dtype=bool)
    events = [(str(table["event"][k]), str(table["event_kind"][k]), float(table["n"][k]))
              for k in range(len(table["n"])) if table["event"][k]]
    travel = summary["perversion_travel"] or {}
    result = dict(
        wall=wall, cpu=cpu, states=counts["states"], iterations=counts["iterations"],
        events=events, plateau=summary["plateau_torque_mean"],
        plateau_turns=_whole_turn_mean(table["n"][rows][mixed], table["torque"][rows][mixed]),
        plateau_n=_n_mean(table["n"][rows][mixed], table["torque"][rows][mixed]),
        travel=[travel.get("start", math.nan), travel.get("end", math.nan),
                travel.get("backtrack", math.nan)],
        load=os.getloadavg()[0])
    if args.json:
        print(json.dumps(result))
    else:
        print(_protocol_line(result), flush=True)


def _protocol_line(r):
    events = ", ".join(f"{e} ({k}) n = {n:.4f}" for e, k, n in r["events"]) or "no events"
    start, end, back = r["travel"]
    return (f"{r['wall']:6.1f} s wall {r['cpu']:6.1f} s CPU, {r['states']} states, "
            f"{r['iterations']} iterations; {events}; plateau M {r['plateau']:.6f} "
            f"(over n {r.get('plateau_n', math.nan):.6f}, whole turns "
            f"{r['plateau_turns']:.6f}) N·mm; perversion s/L {start:.4f} → "
            f"{end:.4f} (backtrack {back:.4f}); load {r['load']:.2f}")


def retract(args):
    import dataclasses

    from solver.linear import DirectSolver
    from solver.newton import FreeBlocks, newton_solve, set_clamps
    from solver.stability import linearise

    case = load_case(Path(args.case_dir) / "case.toml")
    rod = KirchhoffRod.from_case(case)
    z = case.protocol.z_over_L * case.geometry.length
    targets = sorted(args.at, reverse=True)
    states = {}

    class _Enough(Exception):
        pass

    def on_step(rec):
        for n in targets:
            if n not in states and abs(rec.z - z) < 1e-9 * z and rec.n <= n:
                states[n] = (rec.n, rec.x.copy())
        if len(states) == len(targets):
            raise _Enough

    with contextlib.suppress(_Enough):
        follow_path(rod, waypoints_from_case(case), controls_from_case(case),
                    on_step=on_step, keep_states=False)
    blocks = FreeBlocks(rod.n_dofs, rod.clamped)
    f, c = blocks.free, blocks.clamped
    base = controls_from_case(case).newton
    print("state n   dn     iterations with retract / without (x: not converged)")
    for n_target in targets:
        n, x = states[n_target]
        lin = linearise(rod, x, blocks, DirectSolver("auto"), eigen=False)
        g = rod.gradient(x)
        for dn in args.dn:
            y = set_clamps(rod, x, n - dn, z)
            dc = y[c] - x[c]
            y[f] = x[f] - lin.factor.solve(g[f] + lin.h_fc @ dc)
            cells = []
            for on in (True, False):
                res = newton_solve(rod, y, dataclasses.replace(base, retract=on),
                                   DirectSolver("auto"), blocks)
                cells.append(f"{res.iterations}{'' if res.converged else 'x'}")
            print(f"{n:8.4f} {dn:5.3f}  {cells[0]:>4} / {cells[1]}")


def compare(args):
    script = Path(__file__).resolve()
    here = script.parents[1]
    runs = {"old": [], "new": []}
    for _ in range(args.rounds):
        for name, tree in (("old", Path(args.old).resolve()), ("new", here)):
            cmd = [sys.executable, str(script), "protocol", str(Path(args.case_dir).resolve()),
                   "--json", "--tree", str(tree)]
            done = subprocess.run(cmd, capture_output=True, text=True, check=True,
                                  cwd=str(tree))
            r = json.loads(done.stdout.strip().splitlines()[-1])
            runs[name].append(r)
            print(f"{name}: {_protocol_line(r)}", flush=True)
    for name in ("old", "new"):
        rs = runs[name]
        print(f"median {name}: {float(np.median([r['wall'] for r in rs])):.1f} s wall, "
              f"{float(np.median([r['cpu'] for r in rs])):.1f} s CPU")
    old, new = runs["old"][0], runs["new"][0]
    if [e[:2] for e in old["events"]] != [e[:2] for e in new["events"]]:
        print("events differ: old", old["events"], "new", new["events"])
    else:
        dn = [b[2] - a[2] for a, b in zip(old["events"], new["events"], strict=True)]
        print("events' n new − old: " + ", ".join(f"{e[0]} {d:+.2e}" for e, d in
                                                 zip(old["events"], dn, strict=True)))
    for key in ("plateau", "plateau_n", "plateau_turns"):
        print(f"{key}: new/old − 1 = {new[key] / old[key] - 1:+.2e}")
    print("perversion travel new − old (start, end, backtrack): " + ", ".join(
        f"{b - a:+.2e}" for a, b in zip(old["travel"], new["travel"], strict=True)))


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    sub = p.add_subparsers(dest="what", required=True)
    r = sub.add_parser("protocol")
    r.add_argument("case_dir")
    r.add_argument("--tree")
    r.add_argument("--out")
    r.add_argument("--json", action="store_true")
    rt = sub.add_parser("retract")
    rt.add_argument("case_dir")
    rt.add_argument("--at", type=float, nargs="+", default=[6.0, 2.0, 0.0])
    rt.add_argument("--dn", type=float, nargs="+", default=[0.03, 0.06, 0.1])
    cm = sub.add_parser("compare")
    cm.add_argument("case_dir")
    cm.add_argument("--old", required=True)
    cm.add_argument("--rounds", type=int, default=2)
    u = sub.add_parser("unwind")
    u.add_argument("--epc", type=int, default=24)
    u.add_argument("--coils", type=float, default=9.5)
    u.add_argument("--z", type=float, default=0.82)
    u.add_argument("--out")
    u.add_argument("--breakdown", action="store_true")
    k = sub.add_parser("calls")
    k.add_argument("--coils", type=float, default=9.5)
    k.add_argument("--epcs", type=int, nargs="+", default=[24, 72])
    k.add_argument("--repeat", type=int, default=7)
    c = sub.add_parser("convergence")
    c.add_argument("--epcs", type=int, nargs="+", default=[12, 24, 48, 96])
    q = sub.add_parser("plateau")
    q.add_argument("--coils", type=float, default=20.0)
    q.add_argument("--epc", type=int, default=24)
    q.add_argument("--z", type=float, default=0.82)
    q.add_argument("--n-stop", type=float, default=0.0)
    q.add_argument("--out")
    cl = sub.add_parser("clamps")
    cl.add_argument("--coils", type=float, nargs="+", default=[4.75, 9.5, 19.0, 38.0])
    cl.add_argument("--epc", type=int, default=72)
    cl.add_argument("--z", type=float, default=0.82)
    args = p.parse_args()
    {"unwind": unwind, "calls": calls, "convergence": convergence, "plateau": plateau,
     "clamps": clamps, "protocol": protocol, "retract": retract,
     "compare": compare}[args.what](args)


if __name__ == "__main__":
    main()
