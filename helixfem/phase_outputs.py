"""The phase diagram (the paper's Fig. 1(b)) from sweep outputs: figure, table, warnings.

``helixfem phase-diagram SWEEP... [--output DIR]`` reads the sweep.csv of each sweep file
(run first with ``helixfem sweep``) and writes into DIR (default ./phase-diagram):

    phase_diagram.png   postprocess.phase_figure: boundaries, contact line, the natural
                        state, every protocol's path, the injection and absorption points
                        of the horizontal trajectories, the end points of the vertical
                        ones, the states in self-contact marked
    phase_table.csv     postprocess.phase_table: n/n0 at injection and absorption per
    phase_table.md      height, per model, and the offsets (finite rod minus biphasic)

and warns, one line per height and model, about states in self-contact. Each variant's
summary is made anew from its results (sweep.csv gives its status), so that variants
summarised by an older helixfem, or that failed part way, show what this one computes.
``helixfem
sweep`` calls :func:`write_phase_outputs` for its own rows when it has horizontal
trajectories (OUTPUT/phase_table.*, OUTPUT/plots/phase_diagram_horizontal.png).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Callable
from pathlib import Path

from casemodel.case import CaseError
from helixfem.sweep_spec import Sweep, load_sweep

__all__ = ["fresh_rows", "phase_diagram_command", "split_rows", "sweep_boundary",
           "write_phase_outputs"]

Say = Callable[[str], None]


def split_rows(rows: list[dict]) -> tuple[list[dict], list[dict]]:
    """(horizontal, vertical) rows of sweep.csv: those with an unwinding height
    (unwind_z_over_L) and those with a vertical trajectory (trajectory.n_over_n0)."""
    def has(r, k):
        try:
            return math.isfinite(float(r.get(k)))
        except (TypeError, ValueError):
            return False

    return ([r for r in rows if has(r, "unwind_z_over_L")],
            [r for r in rows if has(r, "trajectory.n_over_n0")])


def sweep_boundary(sweep: Sweep) -> dict | None:
    """phase_diagram.csv of the first variant of ``sweep`` that has one, else None."""
    from postprocess.tables import read_optional

    for v in sweep.variants:
        table = read_optional(sweep.output / v.name / "results" / "phase_diagram.csv")
        if table is not None:
            return table
    return None


def write_phase_outputs(rows: list[dict], boundary: dict | None, z0_over_L: float,
                        table_dir: Path, figure: Path, title: str, say: Say) -> list[Path]:
    """The table (table_dir/phase_table.csv, .md) of the horizontal ``rows`` and the
    figure of all ``rows``; warns about self-contact through ``say``. Returns the paths."""
    from postprocess.phase_figure import plot_phase_figure
    from postprocess.phase_table import contact_lines, phase_table, table_csv, table_markdown
    from solver.output import atomic_write_text

    horizontal, vertical = split_rows(rows)
    table = phase_table(horizontal)
    written = []
    if table:
        table_dir.mkdir(parents=True, exist_ok=True)
        written.append(table_dir / "phase_table.csv")
        atomic_write_text(written[-1], table_csv(table))
        written.append(table_dir / "phase_table.md")
        atomic_write_text(written[-1], table_markdown(table, title))
    written.append(plot_phase_figure(boundary, table, vertical, z0_over_L, figure, title))
    for line in contact_lines(table):
        say(f"warning: {line}")
    return written


def _read_rows(sweep: Sweep) -> list[dict]:
    path = sweep.output / "sweep.csv"
    if not path.exists():
        raise CaseError(f"{sweep.file}: no sweep.csv in '{sweep.output}': run "
                        f"'helixfem sweep {sweep.file}' first")
    try:
        with open(path, encoding="utf-8", newline="") as fh:
            return list(csv.DictReader(fh))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise CaseError(f"{path}: cannot be read: {exc}") from None


def fresh_rows(sweep: Sweep, rows: list[dict], say: Say) -> list[dict]:
    """The rows of ``sweep`` in its order: each sweep.csv row (status, error, seconds),
    with the summary made anew from the variant's results where it has any (cheap: a
    few CSV files), so that the figure shows what this helixfem summarises, also of
    variants summarised by an older one, or that failed part way."""
    from helixfem.sweep_summary import summarise_case

    by_name = {r.get("variant"): r for r in rows}
    out = []
    for v in sweep.variants:
        row = dict(by_name.get(v.name) or {"variant": v.name, "status": "not run"})
        results = sweep.output / v.name / "results"
        if results.is_dir():
            try:
                row.update(summarise_case(v.case, results, v.trajectory))
            except Exception as exc:  # a damaged file: the recorded summary stands
                say(f"phase-diagram: {v.name}: its results cannot be summarised again "
                    f"({type(exc).__name__}: {exc}); its sweep.csv row is used")
        out.append(row)
    return out


def phase_diagram_command(sweep_files: list[str], output: str, say: Say = print) -> int:
    """``helixfem phase-diagram``: one figure and table from the sweeps' outputs. Exit 0;
    bad input (a sweep file, a sweep not yet run) raises CaseError."""
    if not sweep_files:
        raise CaseError("phase-diagram: name at least one sweep file")
    sweeps = [load_sweep(f) for f in sweep_files]
    rows: list[dict] = []
    for s in sweeps:
        got = fresh_rows(s, _read_rows(s), say)
        missing = [r["variant"] for r in got if r.get("status") not in ("ok", "skipped")]
        if missing:
            say(f"phase-diagram: {s.file.name}: {len(missing)} variant(s) did not finish "
                f"(failed or not run; their points are what they reached): "
                f"{', '.join(missing)}")
        rows += got
    boundary = next((b for b in map(sweep_boundary, sweeps) if b is not None), None)
    if boundary is None:
        say("phase-diagram: no phase_diagram.csv in any variant: the biphasic boundaries "
            "are not drawn (run the kirchhoff stage)")
    g = sweeps[0].variants[0].case.geometry
    out = Path(output)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CaseError(f"--output {output}: cannot be created: {exc.strerror}") from None
    title = "Fig. 1(b): " + " + ".join(s.file.name for s in sweeps) + f" (n0 = {g.coils:g})"
    for p in write_phase_outputs(rows, boundary, g.z0 / g.length, out,
                                 out / "phase_diagram.png", title, say):
        say(f"phase-diagram: wrote {p}")
    return 0
