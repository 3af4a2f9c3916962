"""Several cases side by side: the analog of the paper's Fig. 2 and one row of figures
per case.

The paper's Fig. 2 shows T(n) (a) and M(n) (b) of the same rod unwound at three
heights, z/L = 0.93 (blue), 0.88 (green) and 0.82 (red), with the biphasic model as
thick lines. :func:`plot_compare_loads` draws that for any set of cases, with the 3D FE
history as solid lines and the Kirchhoff clamped rod as dashed ones;
:func:`comparison_row` gathers what a physicist reads off those curves, per case:
where each model injects and absorbs the perversion, the plateau torque (the FE's
against the biphasic model's at the same n), the once-per-turn oscillation, and the
loads where the unwinding ends. Pure functions: tables and summaries in (see
postprocess.summary.case_summary), plain rows and PNG paths out.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .plots import EVENT_MARK, event_rows, save_figure  # noqa: E402
from .summary import mixed_mask, unwinding_rows  # noqa: E402

#: the paper's colours for its three heights (Fig. 2); other heights take the next free
#: colour of matplotlib's cycle
PAPER_COLORS = {0.93: "tab:blue", 0.88: "tab:green", 0.82: "tab:red"}

#: compare.csv's columns, in order (n in turns, M in N·mm, T in N)
COLUMNS = (
    "case", "z_over_L", "n0",
    "fe_n_end", "fe_events", "fe_flickers",
    "injection_n_fe", "injection_kind_fe", "injection_released_fe",
    "injection_n_rod", "injection_n_biphasic", "injection_extra_unwinding_fe",
    "absorption_n_fe", "absorption_kind_fe", "absorption_n_rod", "absorption_n_biphasic",
    "plateau_torque_fe", "plateau_torque_rod", "plateau_torque_biphasic",
    "plateau_torque_biphasic_same_n", "plateau_fe_vs_biphasic_same_n", "plateau_torque_eq6",
    "oscillation_period_fe", "oscillation_amplitude_fe",
    "torque_end_fe", "tension_end_fe", "torque_end_rod", "tension_end_rod",
    "torque_end_biphasic", "tension_end_biphasic",
    "energy_balance_unwinding_fe",
)


def height_colors(z_over_L: list[float]) -> list[str]:
    """A colour per case: the paper's for its heights (within 0.005 of one of its three)
    while no earlier case took it, else the first of matplotlib's cycle not yet used."""
    used: list[str] = []
    cycle = [f"C{k}" for k in range(10)]
    for z_l in z_over_L:
        paper = next((c for z, c in PAPER_COLORS.items() if abs(z_l - z) < 5e-3), None)
        if paper is None or paper in used:
            paper = next((c for c in cycle + list(PAPER_COLORS.values())
                          if c not in used and c not in PAPER_COLORS.values()), "k")
        used.append(paper)
    return used


def _get(d: dict | None, *keys):
    for k in keys:
        if not isinstance(d, dict):
            return None
        d = d.get(k)
    return d


def _end_loads(table: dict | None, z_final: float, n0: float) -> tuple[float, float]:
    """(M, T) of the last unwinding row if it is at n = −n0 (within 1e-6 turn), else NaN:
    a run that stopped short has no end loads to compare."""
    if table is None:
        return math.nan, math.nan
    rows = unwinding_rows(table, z_final)
    if rows.size == 0 or abs(float(table["n"][rows[-1]]) + n0) > 1e-6 * max(1.0, abs(n0)):
        return math.nan, math.nan
    i = rows[-1]
    return float(table["torque"][i]), float(table["tension"][i])


def plateau_at_same_n(fe: dict | None, biphasic: dict | None, z_final: float) -> float:
    """The biphasic torque (N·mm) averaged over the FE history's mixed rows, each taken at
    that row's n (linear interpolation along the biphasic unwinding): the FE plateau's
    reference on the same stretch of n, since the two models are mixed over different
    ranges of n (the finite rod injects later and absorbs earlier)."""
    if fe is None or biphasic is None:
        return math.nan
    rows = unwinding_rows(fe, z_final)
    brows = unwinding_rows(biphasic, z_final)
    if rows.size == 0 or brows.size < 2:
        return math.nan
    mixed = mixed_mask(fe, rows)
    if not mixed.any():
        return math.nan
    n_b = np.asarray(biphasic["n"], dtype=float)[brows]
    m_b = np.asarray(biphasic["torque"], dtype=float)[brows]
    order = np.argsort(n_b)
    n_fe = np.asarray(fe["n"], dtype=float)[rows][mixed]
    return float(np.mean(np.interp(n_fe, n_b[order], m_b[order])))


def _num(v) -> float:
    return math.nan if v is None else float(v)


def comparison_row(name: str, case, tables: dict, summary: dict) -> dict:
    """One row of compare.csv: ``tables`` {'fe', 'rod', 'biphasic'} (any None) and the
    case's ``summary`` (postprocess.summary.case_summary of the same tables)."""
    g = case.geometry
    z_final = summary["z"]
    models = summary["models"]
    fe = models.get("fe")
    row: dict = {"case": name, "z_over_L": summary["z_over_L"], "n0": g.coils}
    fe_rows = (unwinding_rows(tables["fe"], z_final) if tables.get("fe") is not None
               else np.array([], dtype=int))
    row["fe_n_end"] = float(tables["fe"]["n"][fe_rows[-1]]) if fe_rows.size else math.nan
    events = _get(fe, "events") or {}
    row["fe_events"] = ", ".join(f"{k} {v}" for k, v in events.items())
    row["fe_flickers"] = _get(fe, "flickers") if fe is not None else None
    for kind in ("injection", "absorption"):
        row[f"{kind}_n_fe"] = _num(_get(fe, kind, "n"))
        row[f"{kind}_kind_fe"] = _get(fe, kind, "kind") or ""
        for model in ("rod", "biphasic"):
            row[f"{kind}_n_{model}"] = _num(_get(models.get(model), kind, "n"))
    row["injection_released_fe"] = _num(_get(fe, "injection", "energy_released"))
    # the finite rod injects only after extra unwinding past the biphasic boundary
    row["injection_extra_unwinding_fe"] = row["injection_n_biphasic"] - row["injection_n_fe"]
    for model in ("fe", "rod", "biphasic", "eq6"):
        row[f"plateau_torque_{model}"] = _num(_get(models.get(model), "plateau_torque_mean"))
    same_n = plateau_at_same_n(tables.get("fe"), tables.get("biphasic"), z_final)
    row["plateau_torque_biphasic_same_n"] = same_n
    row["plateau_fe_vs_biphasic_same_n"] = (row["plateau_torque_fe"] / same_n - 1.0
                                            if same_n else math.nan)
    row["oscillation_period_fe"] = _num(_get(fe, "oscillation", "period"))
    row["oscillation_amplitude_fe"] = _num(_get(fe, "oscillation", "amplitude"))
    for model in ("fe", "rod", "biphasic"):
        m, t = _end_loads(tables.get(model), z_final, g.coils)
        row[f"torque_end_{model}"], row[f"tension_end_{model}"] = m, t
    row["energy_balance_unwinding_fe"] = _num(_get(fe, "energy_balance_unwinding",
                                                   "relative"))
    return {k: row[k] for k in COLUMNS}


def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return "" if not math.isfinite(v) else f"{v:.8g}"
    return str(v)


def compare_csv(rows: list[dict]) -> str:
    """compare.csv's text: COLUMNS, one line per case (empty cells: not available)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(COLUMNS)
    for r in rows:
        w.writerow([_cell(r[k]) for k in COLUMNS])
    return buf.getvalue()


_MD_ROWS = (
    ("z/L", "z_over_L", "{:.3g}"),
    ("FE: n where the run ends", "fe_n_end", "{:.4f}"),
    ("FE events", "fe_events", "{}"),
    ("injection n: FE", "injection_n_fe", "{:.4f}"),
    ("injection n: rod model", "injection_n_rod", "{:.4f}"),
    ("injection n: biphasic boundary", "injection_n_biphasic", "{:.4f}"),
    ("extra unwinding to inject, FE (turns)", "injection_extra_unwinding_fe", "{:.4f}"),
    ("energy released at the injection, FE (N·mm)", "injection_released_fe", "{:.4g}"),
    ("absorption n: FE", "absorption_n_fe", "{:.4f}"),
    ("absorption n: rod model", "absorption_n_rod", "{:.4f}"),
    ("absorption n: biphasic boundary", "absorption_n_biphasic", "{:.4f}"),
    ("plateau M, FE mean (N·mm)", "plateau_torque_fe", "{:.5g}"),
    ("plateau M, biphasic at the FE's n", "plateau_torque_biphasic_same_n", "{:.5g}"),
    ("FE against it", "plateau_fe_vs_biphasic_same_n", "{:+.2%}"),
    ("plateau M, rod model mean", "plateau_torque_rod", "{:.5g}"),
    ("plateau M, eq. (6)", "plateau_torque_eq6", "{:.5g}"),
    ("oscillation period, FE (turns)", "oscillation_period_fe", "{:.4f}"),
    ("oscillation amplitude, FE (N·mm)", "oscillation_amplitude_fe", "{:.2g}"),
    ("M at −n0: FE / rod / biphasic (N·mm)",
     ("torque_end_fe", "torque_end_rod", "torque_end_biphasic"), "{:.4f}"),
    ("T at −n0: FE / rod / biphasic (N)",
     ("tension_end_fe", "tension_end_rod", "tension_end_biphasic"), "{:.4f}"),
    ("energy balance over the unwinding, FE (of the work)",
     "energy_balance_unwinding_fe", "{:.2g}"),
)


def _fmt(fmt: str, v) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)) or v == "":
        return "–"
    return fmt.format(v)


def compare_markdown(rows: list[dict]) -> str:
    """compare.md: the figures as a table with one column per case (– : not available,
    e.g. a run that has not reached −n0)."""
    lines = ["| | " + " | ".join(r["case"] for r in rows) + " |",
             "|---|" + "---|" * len(rows)]
    for label, key, fmt in _MD_ROWS:
        keys = key if isinstance(key, tuple) else (key,)
        cells = [" / ".join(_fmt(fmt, r[k]) for k in keys) for r in rows]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot_compare_loads(entries: list[tuple[str, object, dict]], out: Path) -> Path:
    """compare_loads.png: T(n) above M(n) for every case (``entries``: (name, case,
    tables)), one colour per height; FE solid with its events marked, the rod model
    dashed, the biphasic model thick and pale (the paper's Fig. 2)."""
    fig, (ax_t, ax_m) = plt.subplots(2, 1, figsize=(8.0, 8.0), sharex=True)
    styles = {"biphasic": dict(lw=3.0, alpha=0.3), "rod": dict(lw=1.0, ls="--"),
              "fe": dict(lw=1.5)}
    heights = [case.protocol.waypoints(case.geometry)[-1][1] for _, case, _ in entries]
    kinds = set()
    for (name, case, tables), color in zip(entries, height_colors(heights), strict=True):
        g = case.geometry
        z_final = case.protocol.waypoints(g)[-1][1] * g.length
        for model in ("biphasic", "rod", "fe"):
            t = tables.get(model)
            if t is None:
                continue
            rows = unwinding_rows(t, z_final)
            if rows.size == 0:
                continue
            label = f"{name} (z/L = {z_final / g.length:.3g})" if model == "fe" else None
            ax_t.plot(t["n"][rows], t["tension"][rows], color=color, label=label,
                      **styles[model])
            ax_m.plot(t["n"][rows], t["torque"][rows], color=color, **styles[model])
            if model == "fe":
                for i, kind in event_rows(t, rows):
                    kinds.add(kind)
                    marker, _ = EVENT_MARK.get(kind, ("x", kind))
                    for ax, col in ((ax_t, "tension"), (ax_m, "torque")):
                        ax.plot(t["n"][i], t[col][i], marker, ms=8, mfc="none", mew=1.5,
                                color=color)
    for model, label in (("fe", "3D FE"), ("rod", "Kirchhoff clamped rod"),
                         ("biphasic", "biphasic model (eqs. 1–6)")):
        ax_m.plot([], [], color="gray", label=label, **styles[model])
    for kind in [k for k in EVENT_MARK if k in kinds]:
        marker, label = EVENT_MARK[kind]
        ax_m.plot([], [], marker, color="gray", mfc="none", label=f"{label}, FE")
    ax_t.set_ylabel("(a) tension T (N)")
    ax_m.set_ylabel("(b) torque M (N·mm)")
    ax_m.set_xlabel("winding number n (turns)")
    ax_m.axhline(0, color="gray", lw=0.5)
    ax_m.invert_xaxis()  # the experiment runs from n0 down to −n0, left to right
    ax_t.legend(fontsize=8, loc="best")
    ax_m.legend(fontsize=8, loc="best")
    ax_t.set_title("Unwinding at several heights (the paper's Fig. 2)", fontsize=10)
    return save_figure(fig, (ax_t, ax_m), Path(out) / "compare_loads.png")
