"""run.json: what ran on a case — versions, the case's hash, timings and events per stage.

Each stage adds its own entry and keeps the others', so run.json of a case directory
always tells which version of each stage produced the files next to it.
"""

from __future__ import annotations

import datetime as _dt
import json
import platform
import sys
from importlib import metadata
from pathlib import Path

from casemodel.case import Case, case_hash, case_to_dict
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


def record_stage(run_json: Path, case: Case, stage: str, info: dict) -> dict:
    """Add or replace the entry of ``stage`` in ``run_json`` (written atomically)."""
    from solver.output import atomic_write_text

    try:
        data = json.loads(run_json.read_text(encoding="utf-8")) if run_json.exists() else {}
    except (OSError, json.JSONDecodeError):
        data = {}  # a damaged provenance file is replaced, never a reason to stop a run
    data["case_hash"] = case_hash(case)
    data["case"] = case_to_dict(case)
    data["versions"] = versions()
    stages = data.setdefault("stages", {})
    entry = dict(info)
    entry["finished"] = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
    stages[stage] = entry
    atomic_write_text(run_json, json.dumps(data, indent=1, default=_plain) + "\n")
    return data


def _plain(value):
    try:
        return float(value)
    except (TypeError, ValueError):
        return str(value)
