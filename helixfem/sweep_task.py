"""What a dask worker does for one variant: run its stages in its case directory.

``run_variant(task) -> dict`` is the only function submitted to the cluster. It takes and
returns small plain dicts (no arrays), never raises for a failing variant (the error comes
back as text, so one variant cannot take the others down), writes the stages' messages to
CASE/sweep.log and, after every stage that finishes, the marker CASE/sweep.json:

    {"case_hash": "...", "stages": ["kirchhoff", ...], "summary": {...}, "seconds": {...}}

A variant is finished when its marker holds the hash of its current case's physics keys
(``casemodel.case.physics_hash``) and every stage the sweep asks for; ``marker_status``
tells the client which variants to skip. A change of a run-only key (threads, output,
step control) keeps a variant's results: a finished one stays finished, and a partial
one continues (the solve resumes, and records the change).
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import time
import traceback
from pathlib import Path

from casemodel.case_toml import case_toml_text
from helixfem.lock import case_lock

__all__ = [
    "MARKER",
    "adopt_marker",
    "marker_status",
    "read_marker",
    "run_variant",
    "write_case_toml",
]

MARKER = "sweep.json"
LOG = "sweep.log"


# ---------------------------------------------------------------------------- case.toml


def write_case_toml(case_dir: Path, case, header: str) -> None:
    from solver.output import atomic_write_text

    case_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_text(case_dir / "case.toml", case_toml_text(case, header))


# ---------------------------------------------------------------------------- marker


def read_marker(case_dir: Path) -> dict | None:
    try:
        data = json.loads((Path(case_dir) / MARKER).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def marker_status(case_dir: Path, case_hash: str, stages) -> tuple[str, dict | None]:
    """'finished' (marker with this physics hash and all ``stages``), 'partial' (this
    hash, some stages missing), 'changed' (a marker or case.toml of other physics), or
    'new'."""
    case_dir = Path(case_dir)
    marker = read_marker(case_dir)
    if marker is not None:
        # a marker from before the sweeps knew variants by their physics keys holds the
        # hash of the whole case it was written for: it counts when that case is the
        # variant's case.toml and has these physics (not when case.toml was rewritten
        # for a changed case whose old results are still to be removed)
        if marker.get("case_hash") != case_hash and not _same_physics(
                case_dir, case_hash, written_for=marker.get("case_hash")):
            return "changed", marker
        done = set(marker.get("stages", []))
        return ("finished" if set(stages) <= done else "partial"), marker
    if (case_dir / "case.toml").exists():
        return ("partial" if _same_physics(case_dir, case_hash) else "changed"), None
    return "new", None


def adopt_marker(case_dir: Path, marker: dict, case_hash: str) -> dict:
    """The marker of ``case_dir`` rewritten with ``case_hash`` (a variant's physics hash,
    which ``marker_status`` found it to match through case.toml); returns it."""
    marker = {**marker, "case_hash": case_hash}
    _write_marker(Path(case_dir), marker)
    return marker


def _same_physics(case_dir: Path, physics: str, written_for: str | None = None) -> bool:
    """Does case_dir/case.toml hold a case with these physics keys (physics_hash), and,
    with ``written_for``, is it the case of that whole-case hash (case_hash)?"""
    from casemodel.case import CaseError, case_hash, load_case, physics_hash

    if not (case_dir / "case.toml").exists():
        return False
    try:
        case = load_case(case_dir)
    except CaseError:
        return False
    if written_for is not None and case_hash(case) != written_for:
        return False
    return physics_hash(case) == physics


def _write_marker(case_dir: Path, data: dict) -> None:
    from solver.output import atomic_write_text

    atomic_write_text(case_dir / MARKER, json.dumps(data, indent=1, sort_keys=True) + "\n")


# ---------------------------------------------------------------------------- the task

# What a variant directory holds besides case.toml and the log: removed before a variant
# whose case changed is re-run, so that no file of the old case is summarised as the new.
_OLD_OUTPUTS = ("results", "mesh", "plots", "report.html", "run.json", MARKER)


def _clear_old_results(case_dir: Path, say) -> None:
    import shutil

    for name in _OLD_OUTPUTS:
        p = case_dir / name
        if p.is_dir():
            shutil.rmtree(p)
        elif p.exists():
            p.unlink()
        else:
            continue
        say(f"removed {p} (computed for another case)")


def _scalar_summary(d: dict) -> dict:
    return {f"mesh_{k}": v for k, v in d.items()
            if isinstance(v, int | float | str) and not isinstance(v, bool)}


def _run_stages(task, case_dir, fresh, done, seconds, extra, say, marker) -> None:
    """Run the task's stages in order; after each, record it in ``done`` and the marker."""
    from helixfem.casedir import open_case

    cdir, case = open_case(case_dir)
    for stage in task["stages"]:
        t0 = time.monotonic()
        try:
            _run_stage(stage, cdir, case, case_dir, fresh, extra, say)
        finally:
            # a stage that failed has its time too: the sweep reports per variant what it
            # cost, and the failed ones were the longest (the rod's z/L ≤ 0.65 injections)
            seconds[stage] = round(time.monotonic() - t0, 3)
        if stage not in done:
            done.append(stage)
        fresh = False  # the stages after the first continue what it wrote
        _write_marker(case_dir, marker(extra))


def _run_stage(stage, cdir, case, case_dir, fresh, extra, say) -> None:
    """One stage of a variant (helixfem.stages), as _run_stages asks for it."""
    from helixfem import stages as st

    if stage == "mesh":
        _, mesh_summary = st.mesh_stage(cdir, case, overwrite=True, say=say)
        extra.update(_scalar_summary(mesh_summary))
    elif stage == "solve":
        # Continue a solve that stopped part way (its checkpoint is there), else
        # start afresh, replacing whatever partial files a run left without one.
        resume = not fresh and (case_dir / "results" / "checkpoint.npz").exists()
        code = st.solve_stage(cdir, case, resume=resume, overwrite=not resume, say=say)
        if code != 0:
            raise RuntimeError(f"solve stopped with exit code {code} "
                               "(converged steps kept; see sweep.log)")
    elif stage == "kirchhoff":
        st.kirchhoff_stage(cdir, case, overwrite=True, say=say)
    elif stage == "post":
        st.post_stage(cdir, case, say=say)
    else:
        raise ValueError(f"unknown stage {stage!r}")


def run_variant(task: dict) -> dict:
    """Run ``task['stages']`` in ``task['case_dir']`` (a case directory with its case.toml).

    task: name, case_dir, case_hash, stages (to run now), requested (all stages the sweep
    wants), done (stages already done for this hash), fresh (True: replace old results),
    trajectory (dict or None). Returns name, ok, error, stages (done), seconds, summary.
    """
    from casemodel.case import load_case
    from helixfem.sweep_summary import summarise_case

    name = task["name"]
    case_dir = Path(task["case_dir"])
    fresh = bool(task.get("fresh", False))
    done = list(task.get("done", []))
    seconds: dict = dict(task.get("seconds", {}))
    extra: dict = dict(task.get("extra", {}))
    log_path = case_dir / LOG
    t_start = time.monotonic()

    def say(msg: str) -> None:
        with open(log_path, "a", encoding="utf-8") as fh:
            fh.write(msg + "\n")

    def marker(summary: dict) -> dict:
        return {"case_hash": task["case_hash"], "name": name, "stages": done,
                "seconds": seconds, "summary": summary,
                "updated": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")}

    result = {"name": name, "ok": True, "error": "", "stages": done, "seconds": seconds,
              "summary": {}, "ran": list(task["stages"])}
    say(f"--- {_dt.datetime.now(_dt.UTC).isoformat(timespec='seconds')}: "
        f"variant {name}, stages {', '.join(task['stages'])}{' (fresh)' if fresh else ''}")
    try:
        # the variant's directory is this task's alone while it runs (helixfem.lock)
        with case_lock(case_dir, "sweep variant"):
            if fresh:
                _clear_old_results(case_dir, say)
            # The stages' progress lines and warnings go to the variant's log too, not to
            # the worker's terminal where the variants running side by side would
            # interleave.
            with open(log_path, "a", encoding="utf-8", buffering=1) as log, \
                    contextlib.redirect_stderr(log), contextlib.redirect_stdout(log):
                _run_stages(task, case_dir, fresh, done, seconds, extra, say, marker)
            summary = {**extra, **summarise_case(load_case(case_dir), case_dir / "results",
                                                 task.get("trajectory"))}
            result["summary"] = summary
            _write_marker(case_dir, marker(summary))
        say(f"variant {name}: done in {time.monotonic() - t_start:.1f} s")
    except Exception as exc:  # one variant's failure is reported, never fatal to the sweep
        msg = str(exc).strip().splitlines()
        result.update(ok=False, error=f"{type(exc).__name__}: {msg[0] if msg else ''}")
        say(traceback.format_exc())
        # What the stages wrote before the failure is summarised all the same (a solve that
        # stopped after the perversion vanished still located it); the marker is not
        # updated, so the variant is run again next time.
        try:
            result["summary"] = {**extra, **summarise_case(
                load_case(case_dir), case_dir / "results", task.get("trajectory"))}
        except Exception as again:  # nothing to summarise is not a second error
            say(f"no summary: {type(again).__name__}: {again}")
    result["stages"] = done
    result["seconds"] = seconds
    return result
