"""The stages behind the public API (helixfem.api) and the sweeps: each works on a
checked case directory (helixfem.casedir.open_case) and writes into it.

This is the only module that imports every stage; the stages themselves import only
the lower layers (casemodel → mesh → solver → kirchhoff → postprocess).
"""

from __future__ import annotations

import datetime as _dt
import time
from collections.abc import Callable
from pathlib import Path

from casemodel.case import Case, CaseError
from casemodel.layout import CaseDir
from helixfem.casedir import ensure_dir, open_case
from helixfem.provenance import record_stage

Say = Callable[[str], None]


def _results_exist(cdir: CaseDir) -> bool:
    return cdir.history.exists() or cdir.checkpoint.exists()


# ---------------------------------------------------------------------------- mesh


def mesh_stage(cdir: CaseDir, case: Case, overwrite: bool = False, say: Say = print):
    """Build the mesh of the case's rod and write mesh/helix.msh and mesh/helix.vtu;
    returns the mesh and its summary (mesh.quality.mesh_summary)."""
    from mesh.helix import build_rod_mesh
    from mesh.io import mesh_matches, write_mesh
    from mesh.quality import mesh_summary

    if (
        cdir.mesh.exists()
        and _results_exist(cdir)
        and not mesh_matches(cdir.mesh, case.geometry, case.mesh)
        and not overwrite
    ):
        raise CaseError(
            f"'{cdir.mesh}' does not match case.toml and results were computed on it: "
            "pass --overwrite to re-mesh (and then solve with --overwrite)"
        )
    t0 = time.monotonic()
    rod_mesh = build_rod_mesh(case.geometry, case.mesh)
    ensure_dir(cdir.mesh)
    write_mesh(rod_mesh, cdir.mesh, case.geometry, case.mesh)
    summary = mesh_summary(rod_mesh, case.geometry)
    say(format_mesh_summary(summary, cdir.mesh))
    record_stage(cdir.run_json, case, "mesh", dict(summary, wall_time=time.monotonic() - t0))
    return rod_mesh, summary


def format_mesh_summary(summary: dict, where: Path) -> str:
    keys = [
        ("nodes", "nodes"),
        ("elements", "elements"),
        ("dofs", "dofs"),
        ("min_scaled_jacobian_gauss", "min scaled Jacobian (Gauss points)"),
        ("min_scaled_jacobian_nodes", "min scaled Jacobian (nodes)"),
        ("volume_relative_error", "volume error"),
    ]
    parts = []
    for key, label in keys:
        if key in summary:
            v = summary[key]
            parts.append(f"{label} {v:.3g}" if isinstance(v, float) else f"{label} {v}")
    return f"mesh: {where}/helix.msh, helix.vtu: " + ", ".join(parts)


# ---------------------------------------------------------------------------- solve


def solve_stage(cdir: CaseDir, case: Case, resume: bool = False, overwrite: bool = False,
                say: Say = print, progress: bool = True) -> int:
    """Run the 3D FE solver along the case's protocol (helixfem.solve_stage.solve_case):
    0 when it completed, 1 when the follower stopped; run.json records it either way."""
    import json

    from helixfem.solve_stage import solve_case

    try:
        code = solve_case(case, cdir, resume=resume, overwrite=overwrite, say=say,
                          progress=progress)
    finally:
        solve_json = cdir.results / "solve.json"
        if solve_json.exists():
            info = json.loads(solve_json.read_text(encoding="utf-8"))
            record_stage(cdir.run_json, case, "solve", info)
    return code


# ---------------------------------------------------------------------------- kirchhoff


def kirchhoff_stage(cdir: CaseDir, case: Case, overwrite: bool = False,
                    say: Say = print) -> list[Path]:
    """Biphasic model and Kirchhoff clamped rod along the case's protocol, with plots."""
    t0 = time.monotonic()
    from kirchhoff.biphasic import write_biphasic_results
    from kirchhoff.rod import write_rod_results
    from postprocess.biphasic_plots import plot_biphasic

    if (cdir.results / "rod.csv").exists() and not overwrite:
        raise CaseError(
            f"'{cdir.results / 'rod.csv'}' exists: pass --overwrite to recompute the rod model"
        )
    ensure_dir(cdir.results)
    ensure_dir(cdir.plots)
    written = list(write_biphasic_results(case, cdir.results))
    written += plot_biphasic(case, cdir.results, cdir.plots)
    written += write_rod_results(case, cdir.results)
    for p in written:
        say(f"kirchhoff: wrote {p}")
    record_stage(cdir.run_json, case, "kirchhoff",
                 {"wall_time": time.monotonic() - t0, "files": [str(p) for p in written]})
    return written


# ---------------------------------------------------------------------------- post


def post_stage(cdir: CaseDir, case: Case, say: Say = print) -> list[Path]:
    """Plots, summary.json and report.html from the files the other stages left."""
    from postprocess.report import postprocess_case

    ensure_dir(cdir.plots)
    ensure_dir(cdir.results)
    t0 = time.monotonic()
    written = postprocess_case(case, cdir)
    for p in written:
        say(f"post: wrote {p}")
    record_stage(cdir.run_json, case, "post",
                 {"wall_time": time.monotonic() - t0, "files": [str(p) for p in written]})
    return written


# ---------------------------------------------------------------------------- compare

COMPARE_FILES = ("compare.csv", "compare.md", "compare_loads.png")


def compare_stage(case_paths, output, overwrite: bool = False, say: Say = print) -> list[Path]:
    """Several case directories side by side (postprocess.compare) into ``output``:
    compare.csv and compare.md (one row or column per case) and compare_loads.png (the
    paper's Fig. 2). Each case needs the results of at least one model; files of an
    earlier comparison are replaced only with ``overwrite``."""
    from postprocess.compare import (
        compare_csv,
        compare_markdown,
        comparison_row,
        plot_compare_loads,
    )
    from postprocess.summary import case_summary
    from postprocess.tables import case_tables
    from solver.output import atomic_write_text

    entries, rows = [], []
    names = [Path(p).resolve().name for p in case_paths]
    for path, name in zip(case_paths, names, strict=True):
        cdir, case = open_case(path)
        tables = case_tables(cdir.results)
        if all(t is None for t in tables.values()):
            raise CaseError(
                f"'{cdir.root}' has no results to compare (results/history.csv, rod.csv "
                "or biphasic.csv): run `helixfem solve` or `helixfem kirchhoff` on it first")
        entries.append((name, case, tables))
        rows.append(comparison_row(name, case, tables, case_summary(case, tables)))
    if len(set(names)) != len(names):
        raise CaseError(f"case directories with the same name: {', '.join(names)}; "
                        "their rows could not be told apart")
    out = Path(output)
    taken = [out / f for f in COMPARE_FILES if (out / f).exists()]
    if taken and not overwrite:
        raise CaseError(f"'{out}' already holds {', '.join(p.name for p in taken)}: "
                        "pass --overwrite to replace them, or another --output")
    ensure_dir(out)
    atomic_write_text(out / "compare.csv", compare_csv(rows))
    atomic_write_text(out / "compare.md", compare_markdown(rows))
    written = [out / "compare.csv", out / "compare.md", plot_compare_loads(entries, out)]
    for p in written:
        say(f"compare: wrote {p}")
    return written


# ---------------------------------------------------------------------------- default case

DEFAULT_CASE_TOML = """\
# The built-in default case: the paper's rod (R0 = 3.9 mm, P0 = 4.7 mm, d = 1.7 mm,
# n0 = 9.5, E = 5 MPa, nu = 0.5), stretched to z/L = 0.82 and unwound to n = -n0,
# on a coarse mesh so that it finishes in minutes. Every key not given has its default.

[mesh]
core_divisions = 1
ring_divisions = 1
elements_per_coil = 16

[protocol]
z_over_L = 0.82
"""


def new_default_case_dir(parent: Path) -> Path:
    """A new folder helixfem-YYYYmmdd-HHMMSS[-k] under ``parent`` with the default case."""
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    root = parent / f"helixfem-{stamp}"
    k = 1
    while root.exists():
        k += 1
        root = parent / f"helixfem-{stamp}-{k}"
    ensure_dir(root)
    (root / "case.toml").write_text(DEFAULT_CASE_TOML, encoding="utf-8")
    return root
