"""run.json: what ran on a case — versions, the case's hash, timings and events per stage.

Each stage adds its own entry and keeps the others', so run.json of a case directory
always tells which version of each stage produced the files next to it, and from which
case: each entry holds the full case it ran with ("case", "case_hash"). The solve writes
its entry when it starts too, so that a solve killed without a word leaves the case its
states belong to. A run.json that cannot be read stops the stage (CaseError) instead of
being replaced: it is the only record of where the results came from.
"""

from __future__ import annotations

import datetime as _dt
import json
import platform
import sys
from importlib import metadata
from pathlib import Path

from casemodel.case import Case, CaseError, case_hash, case_to_dict
from helixfem import __version__

PACKAGES = ("numpy", "scipy", "gmsh", "scikit-fem", "meshio", "pyvista", "vtk",
            "matplotlib", "dask", "distributed", "pypardiso")


def versions() -> dict[str, str]:
    """Versions of helixfem, Python and the installed dependencies ('' when absent)."""
    out = {"helixfem": __version__, "python": sys.version.split()[0],
           "platform": platform.platform()}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = ""
    return out


def read_run_json(run_json: Path) -> dict:
    """The record of ``run_json``; {} when there is none.

    Raises
    ------
    CaseError
        The file exists but cannot be read as a JSON object: the message names it and
        what to do.
    """
    if not run_json.exists():
        return {}
    try:
        data = json.loads(run_json.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        reason = getattr(exc, "strerror", None) or str(exc)
        raise CaseError(
            f"'{run_json}' cannot be read ({reason}): it records the case the results "
            "were made from; restore it, or remove it to go on without that record"
        ) from None
    if not isinstance(data, dict):
        raise CaseError(f"'{run_json}' is not a record of stages (a JSON object): restore "
                        "it, or remove it to go on without that record")
    return data


def stage_case(data: dict, stage: str) -> dict | None:
    """The case the results of ``stage`` were made from, by the record ``data`` of
    run.json: the stage's own entry, else (a run.json written before entries held
    their case) the case of the last stage recorded; None when there is neither."""
    entry = (data.get("stages") or {}).get(stage)
    if isinstance(entry, dict) and isinstance(entry.get("case"), dict):
        return entry["case"]
    if entry is not None and isinstance(data.get("case"), dict):
        return data["case"]
    return None


def record_stage(run_json: Path, case: Case, stage: str, info: dict,
                 finished: bool = True) -> dict:
    """Add or replace the entry of ``stage`` in ``run_json`` (written atomically), with
    the case it ran with; ``finished=False`` marks an entry written as the stage starts
    (its "started" time instead of "finished")."""
    from solver.output import atomic_write_text

    data = read_run_json(run_json)
    stages = data.setdefault("stages", {})
    for other in stages.values():  # entries of an older version: their case was the last
        if isinstance(other, dict) and "case" not in other and "case" in data:
            other["case"], other["case_hash"] = data["case"], data.get("case_hash")
    data["case_hash"] = case_hash(case)
    data["case"] = case_to_dict(case)
    data["versions"] = versions()
    entry = dict(info)
    now = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
    if finished:
        entry["finished"] = now
    else:
        entry["started"] = now
    entry["case_hash"] = data["case_hash"]
    entry["case"] = data["case"]
    stages[stage] = entry
    atomic_write_text(run_json, json.dumps(data, indent=1, default=_plain) + "\n")
    return data


def _plain(value):
    try:
        return float(value)
    except (TypeError, ValueError):
        return str(value)
