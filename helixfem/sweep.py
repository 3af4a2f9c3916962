"""``helixfem sweep SWEEP``: run the variants of a sweep file through dask.distributed.

Each variant (see helixfem.sweep_spec) gets its own case directory OUTPUT/NAME with a full
case.toml. Variants whose marker (OUTPUT/NAME/sweep.json) holds their case hash and all the
stages asked for are skipped; a variant whose case changed is re-run from scratch; one that
stopped part way continues with the stages it lacks (a solve resumes from its checkpoint).
The others are submitted, one task per variant, to a dask.distributed Client: a
LocalCluster on this machine by default, or the scheduler at ``--scheduler ADDRESS``. Both
go through the same submit/as_completed code; on a cluster the output folder must be on a
file system that the workers share with this machine.

When the tasks are back, OUTPUT/sweep.csv holds one row per variant (the varied keys and
the summaries of helixfem.sweep_summary), OUTPUT/sweep.md the same as a short table, and
OUTPUT/plots/ the figures (the phase diagram of vertical trajectories over the biphasic
boundaries, and the summaries against the first varied key). When variants are horizontal
trajectories (the paper's protocol), OUTPUT/phase_table.csv and .md and
plots/phase_diagram_horizontal.png give their injection and absorption points
(helixfem.phase_outputs), and a warning names every height with states in self-contact.
A finished variant is not run again, but its summary is made anew from its results, so
that what a newer helixfem summarises reaches it.

The sweep holds the lock of OUTPUT (helixfem.lock) while it runs, so that two sweeps
never share an output, and each task the lock of its variant's directory, so that no
other stage writes there meanwhile.
"""

from __future__ import annotations

import csv
import io
import logging
import math
import time
import uuid
from collections.abc import Callable
from contextlib import contextmanager
from pathlib import Path

from casemodel.case import CaseError
from casemodel.layout import CaseDir
from helixfem.lock import case_lock
from helixfem.sweep_progress import SweepProgress
from helixfem.sweep_spec import STAGES, TRAJECTORY_KEYS, Sweep, Variant, load_sweep
from helixfem.sweep_task import adopt_marker, marker_status, run_variant, write_case_toml

__all__ = ["plan_sweep", "run_sweep", "sweep_rows", "write_sweep_outputs"]

Say = Callable[[str], None]

# sweep.csv: the columns that come first, then the summaries in the order of the models.
_MODEL_ORDER = ("mesh_", "biphasic_", "rod_", "fe_", "boundary_")


# ---------------------------------------------------------------------------- plan


def plan_sweep(sweep: Sweep, say: Say = print) -> tuple[list[dict], dict[str, dict]]:
    """Decide per variant: skip it (finished) or a task to run. Writes the case.toml of
    every variant that runs. Returns (tasks, {name: marker of the finished variants})."""
    tasks, finished = [], {}
    for v in sweep.variants:
        cdir = sweep.output / v.name
        status, marker = marker_status(cdir, v.hash, sweep.stages)
        if marker is not None and status in ("finished", "partial") \
                and marker.get("case_hash") != v.hash:
            # a marker of the same physics under the old whole-case hash takes the new one
            # before case.toml is rewritten below, so that it still matches after that
            with case_lock(cdir, "sweep"):
                marker = adopt_marker(cdir, marker, v.hash)
        if status == "finished":
            finished[v.name] = _resummarised(cdir, v, marker, say)
            continue
        done = list(marker.get("stages", [])) if status == "partial" and marker else []
        todo = [s for s in sweep.stages if s not in done]
        if "post" in sweep.stages and "post" not in todo:
            todo.append("post")  # the report is redrawn from whatever the other stages left
        todo = [s for s in STAGES if s in todo]
        if status == "changed":
            old = (marker or {}).get("case_hash", "")
            say(f"sweep: variant {v.name}: case changed (hash {old[:10] or '?'} → "
                f"{v.hash[:10]}): its old results are removed and it is re-run")
        elif status == "partial":
            say(f"sweep: variant {v.name}: incomplete, continuing with {', '.join(todo)}")
        cdir.mkdir(parents=True, exist_ok=True)
        with case_lock(cdir, "sweep"):  # not while another process works there
            write_case_toml(cdir, v.case, _header(sweep, v))
        extra = {k: val for k, val in ((marker or {}).get("summary") or {}).items()
                 if k.startswith("mesh_")} if status == "partial" else {}
        tasks.append({
            "name": v.name, "case_dir": str(cdir.resolve()), "case_hash": v.hash,
            "stages": todo, "requested": list(sweep.stages), "done": done,
            "fresh": status == "changed", "trajectory": v.trajectory, "extra": extra,
            "seconds": dict((marker or {}).get("seconds", {})) if status == "partial" else {},
        })
    return tasks, finished


def _resummarised(cdir: Path, v: Variant, marker: dict, say: Say) -> dict:
    """The marker of a finished variant with its summary made anew from its results (a
    few CSV files: cheap), so that the quantities a newer helixfem summarises reach the
    variants run before it; the marker's own summary when that fails."""
    from helixfem.sweep_summary import summarise_case

    old = dict(marker.get("summary") or {})
    try:
        new = summarise_case(v.case, cdir / "results", v.trajectory)
    except Exception as exc:  # a damaged result file: keep what the run recorded
        say(f"sweep: variant {v.name}: its results cannot be summarised again "
            f"({type(exc).__name__}: {exc}); the recorded summary is used")
        return marker
    mesh = {k: val for k, val in old.items() if k.startswith("mesh_")}
    return {**marker, "summary": {**mesh, **new}}


def _header(sweep: Sweep, v: Variant) -> str:
    varied = ", ".join(f"{k} = {val!r}" for k, val in v.values.items())
    lines = [f"Variant '{v.name}' of the sweep {sweep.file.name} (base: {sweep.base}).",
             f"Varied: {varied}."]
    if v.trajectory:
        t = v.trajectory
        lines.append(f"Vertical trajectory at n/n0 = {t['n_over_n0']!r}: unwound at z/L = "
                     f"{t['z_start']!r}, then raised to z/L = {t['z_end']!r}.")
    lines.append("Written by helixfem sweep with every key, so this file alone reproduces it.")
    return "\n".join(lines)


# ---------------------------------------------------------------------------- dask


@contextmanager
def _dask_client(scheduler: str | None, workers: int, say: Say):
    """A dask.distributed Client: on a new LocalCluster (one single-threaded worker process
    per core asked for: the stages use whole cores and are not thread-safe with gmsh), or
    connected to the scheduler at ``scheduler``. Closed (and the cluster shut down) on exit."""
    from distributed import Client, LocalCluster

    cluster = None
    if scheduler:
        try:
            client = Client(scheduler, timeout="30s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise CaseError(f"--scheduler {scheduler}: cannot connect: {exc}") from None
        say(f"sweep: connected to the dask scheduler at {scheduler} "
            f"({len(client.scheduler_info().get('workers', {}))} workers)")
    else:
        try:
            import bokeh  # noqa: F401  (the dashboard needs it)

            dashboard = ":0"
        except ImportError:
            dashboard = None
        # memory_limit=0: no memory-based pausing or killing of workers. One FE variant of
        # the paper's rod on a fine mesh may need more than a worker's share of the RAM
        # (dask's default), and a worker killed there would only repeat the same solve.
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               dashboard_address=dashboard, silence_logs=logging.ERROR,
                               memory_limit=0)
        client = Client(cluster)
        link = f", dashboard {client.dashboard_link}" if dashboard else ""
        say(f"sweep: LocalCluster with {workers} worker process(es){link}")
    try:
        yield client
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


#: seconds between two looks at the variants' futures (and redraws of the bar)
POLL = 1.0


def _run_tasks(client, tasks: list[dict], say: Say, results: dict[str, dict],
               progress: SweepProgress) -> None:
    """Submit one task per variant and collect the results into ``results`` as they finish
    (any order), with ``progress`` redrawn meanwhile; on an interrupt the unfinished tasks
    are cancelled."""
    futures = {}
    token = uuid.uuid4().hex[:8]  # keys unique per run: a shared scheduler never mixes runs
    for t in tasks:
        fut = client.submit(run_variant, t, key=f"helixfem-sweep-{t['name']}-{token}",
                            pure=False, retries=0)
        futures[fut] = t["name"]
    pending = dict(futures)
    try:
        while pending:
            ready = [fut for fut in pending if fut.done()]
            for fut in ready:
                name = pending.pop(fut)
                try:
                    res = fut.result()
                except Exception as exc:  # the worker itself died (killed, segfault, ...)
                    res = {"name": name, "ok": False,
                           "error": f"{type(exc).__name__}: {exc}", "stages": [],
                           "seconds": {}, "summary": {}}
                results[name] = res
                took = sum(res.get("seconds", {}).values())
                k = len(results)
                if res["ok"]:
                    say(f"sweep: [{k}/{len(tasks)}] {name}: done ({took:.1f} s)")
                else:
                    say(f"sweep: [{k}/{len(tasks)}] {name}: FAILED after {took:.1f} s: "
                        f"{res['error']}")
            progress.update(set(results))
            if pending and not ready:
                time.sleep(POLL)
    except KeyboardInterrupt:
        client.cancel(list(futures))
        raise
    finally:
        progress.close()


# ---------------------------------------------------------------------------- gather


def sweep_rows(sweep: Sweep, results: dict[str, dict], finished: dict[str, dict]) -> list[dict]:
    """One row per variant, in the order of the sweep: varied keys, status, summaries, and
    for vertical trajectories each model's z_vanish minus the biphasic boundary."""
    rows = []
    for v in sweep.variants:
        row: dict = {"variant": v.name}
        row.update(v.values)
        if v.trajectory:
            for k in TRAJECTORY_KEYS:
                if k in v.trajectory:
                    row.setdefault(f"trajectory.{k}", v.trajectory[k])
        if v.name in finished:
            m = finished[v.name]
            status, error, summary, seconds = "skipped", "", m.get("summary", {}), m.get(
                "seconds", {})
        elif v.name in results:
            r = results[v.name]
            status = "ok" if r["ok"] else "failed"
            error, summary, seconds = r["error"], r.get("summary", {}), r.get("seconds", {})
        else:
            status, error, summary, seconds = "not run", "", {}, {}
            reached = _interrupted_at(sweep.output / v.name, v.hash, sweep.stages)
            if reached:
                status, error = "interrupted", f"{reached}; the sweep resumes it"
        row.update(status=status, error=error, case_hash=v.hash[:12],
                   seconds=round(sum(seconds.values()), 3))
        row.update(summary)
        zb = summary.get("boundary_z_over_L")
        if zb is not None:
            for model in ("biphasic", "rod", "fe"):
                zm = summary.get(f"{model}_z_vanish_over_L")
                if zm is not None:
                    row[f"{model}_minus_boundary"] = zm - zb
        rows.append(row)
    return rows


def _interrupted_at(case_dir: Path, case_hash: str, stages) -> str:
    """'solve stopped at state K (n = …)' for a variant of these physics whose solve
    saved a checkpoint and did not finish (a sweep stopped by Ctrl-C or kill), else '':
    the checkpoint's state, the one its resume starts from."""
    from solver.output import read_checkpoint

    layout = CaseDir(Path(case_dir))
    status, _ = marker_status(layout.root, case_hash, stages)
    if status != "partial" or not layout.checkpoint.exists():
        return ""
    try:
        ck = read_checkpoint(layout.checkpoint)
        return f"solve stopped at state {int(ck['step'])} (n = {float(ck['n']):.5g})"
    except (OSError, KeyError, TypeError, ValueError):  # unreadable: the resume says why
        return "solve stopped at its last saved state"


def _columns(rows: list[dict], first: list[str]) -> list[str]:
    cols = list(first)
    rest = []
    for r in rows:
        rest += [k for k in r if k not in cols and k not in rest]

    def rank(k):
        for i, p in enumerate(_MODEL_ORDER):
            if k.startswith(p):
                return i
        return len(_MODEL_ORDER)

    return cols + sorted(rest, key=lambda k: (rank(k), rest.index(k)))


def _is_number(v) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _cell(v) -> str:
    from solver.output import format_value

    return format_value(v)


def _short(v) -> str:
    if isinstance(v, float):
        return "" if math.isnan(v) else f"{v:.4g}"
    return "" if v is None else str(v)


def write_sweep_outputs(sweep: Sweep, rows: list[dict], say: Say = print) -> list[Path]:
    """OUTPUT/sweep.csv (every column), OUTPUT/sweep.md (the main ones) and the plots."""
    from postprocess.sweep_plots import plot_phase_diagram, plot_sweep_quantities
    from postprocess.tables import read_optional
    from solver.output import atomic_write_text

    first = ["variant", *sweep.keys]
    first += [k for k in (f"trajectory.{t}" for t in TRAJECTORY_KEYS)
              if any(k in r for r in rows) and k not in first]
    first += ["status", "error", "case_hash", "seconds"]
    cols = _columns(rows, first)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in rows:
        w.writerow([_cell(r.get(c)) for c in cols])
    written = [sweep.output / "sweep.csv"]
    atomic_write_text(written[0], buf.getvalue())

    main = [c for c in cols if c in first and c not in ("case_hash", "error")]
    main += [c for c in cols if c not in main and any(
        c.endswith(s) for s in ("_torque_plateau", "_n_injection", "_n_absorption",
                                "_torque_end", "_tension_end", "_z_vanish_over_L",
                                "_z_vanish_bracket", "boundary_z_over_L", "_minus_boundary",
                                "mesh_dofs", "_injection_n_over_n0", "_absorption_n_over_n0",
                                "_contact_states", "eq6_plateau_torque"))]
    main = [c for c in main if c in first or any(_short(r.get(c)) for r in rows)]
    md = [f"# Sweep {sweep.file.name}", "", *([sweep.description, ""] if sweep.description else []),
          "| " + " | ".join(main) + " |", "|" + "---|" * len(main)]
    md += ["| " + " | ".join(_short(r.get(c)) for c in main) + " |" for r in rows]
    errors = [r for r in rows if r["status"] == "failed"]
    if errors:
        md += ["", "Failed variants:", ""] + [f"- {r['variant']}: {r['error']}" for r in errors]
    written.append(sweep.output / "sweep.md")
    atomic_write_text(written[1], "\n".join(md) + "\n")

    plots = sweep.output / "plots"
    plots.mkdir(parents=True, exist_ok=True)
    traj = [v for v in sweep.variants if v.trajectory]
    if traj:
        boundary = None
        for v in traj:  # the biphasic boundaries of the first variant that has them
            boundary = read_optional(sweep.output / v.name / "results" / "phase_diagram.csv")
            if boundary is not None:
                break
        g = traj[0].case.geometry
        written.append(plot_phase_diagram(boundary, rows, g.z0 / g.length,
                                          plots / "phase_diagram.png",
                                          title=f"{sweep.file.name}: n0 = {g.coils:g}"))
    if any(_is_number(r.get("unwind_z_over_L")) for r in rows):
        # horizontal trajectories: the phase-diagram table and figure of this sweep alone
        from helixfem.phase_outputs import sweep_boundary, write_phase_outputs

        g = sweep.variants[0].case.geometry
        written += write_phase_outputs(rows, sweep_boundary(sweep), g.z0 / g.length,
                                       sweep.output, plots / "phase_diagram_horizontal.png",
                                       f"{sweep.file.name}: n0 = {g.coils:g}", say)
    p = plot_sweep_quantities(rows, list(sweep.keys), plots / "summary.png",
                              title=sweep.file.name)
    if p is not None:
        written.append(p)
    for p in written:
        say(f"sweep: wrote {p}")
    return written


# ---------------------------------------------------------------------------- entry point


def run_sweep(sweep_file, scheduler: str | None = None, workers: int = 2,
              say: Say = print, progress: bool = True, progress_stream=None) -> int:
    """Run a sweep file (the ``helixfem sweep`` subcommand). Returns the exit code: 0 when
    every variant succeeded (or was already finished), 1 when any failed. Bad input in the
    sweep file raises CaseError before anything runs. The sweep's progress bar
    (helixfem.sweep_progress; ``progress`` False: none) goes to ``progress_stream``,
    stderr by default."""
    t0 = time.monotonic()
    if not scheduler and (isinstance(workers, bool) or not isinstance(workers, int)
                          or workers < 1):
        raise CaseError(f"--workers {workers!r}: allowed an integer >= 1")
    sweep = load_sweep(sweep_file)
    try:
        sweep.output.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CaseError(f"{sweep.file}: output '{sweep.output}': cannot be created: "
                        f"{exc.strerror}") from None
    with case_lock(sweep.output, "sweep"):
        return _run_locked(sweep, scheduler, workers, say, t0,
                           {"stream": progress_stream, "enabled": progress})


def _run_locked(sweep: Sweep, scheduler: str | None, workers: int, say: Say,
                t0: float, bar: dict) -> int:
    say(f"sweep: {sweep.file}: {len(sweep.variants)} variants ({sweep.mode} of "
        f"{', '.join(sweep.keys)}), stages {', '.join(sweep.stages)}, in {sweep.output}")
    tasks, finished = plan_sweep(sweep, say)
    if finished:
        say(f"sweep: {len(finished)} variant(s) already finished, skipped")
    results: dict[str, dict] = {}
    if tasks:
        progress = SweepProgress(tasks, {v.name: v.case for v in sweep.variants}, **bar)
        try:
            with _dask_client(scheduler, workers, say) as client:
                _run_tasks(client, tasks, say, results, progress)
        except KeyboardInterrupt:
            # What finished is gathered all the same; the rest is 'interrupted' (a solve
            # that saved states: it resumes) or 'not run', and runs when the sweep is
            # started again.
            write_sweep_outputs(sweep, sweep_rows(sweep, results, finished), say)
            raise
    else:
        say("sweep: nothing to run")
    rows = sweep_rows(sweep, results, finished)
    write_sweep_outputs(sweep, rows, say)
    failed = [r for r in results.values() if not r["ok"]]
    say(f"sweep: {len(tasks) - len(failed)} run, {len(finished)} skipped, {len(failed)} failed "
        f"in {time.monotonic() - t0:.1f} s")
    for r in failed:
        say(f"sweep: failed: {r['name']}: {r['error']}")
    return 1 if failed else 0
