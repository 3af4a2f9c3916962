"""``helixfem post CASE``: figures, renderings, comparison table and report.html.

Works only from the files a run left in the case directory (results/*.csv, solve.json,
the VTU frames, mesh/), so it can be re-run alone, in seconds. Whatever is missing (no
FE run yet, no rod model) is left out and said so in the report's warnings.

Written:
  plots/loads.png, chirality.png, energy.png, phase_diagram_models.png,
  traction_check.png           comparison plots (postprocess.plots)
  plots/state_*.png, states.png, unwinding.gif
                               renderings of the FE rod (postprocess.render)
  results/summary.json         comparison quantities (postprocess.summary)
  results/contact.csv          self-contact regions of the FE states (postprocess.contact)
  report.html                  one self-contained page (figures embedded)
"""

from __future__ import annotations

import base64
import csv
import dataclasses
import html
import json
import math
import time
from pathlib import Path

import numpy as np

from mesh.rodgeometry import frame_centerline
from postprocess import plots
from postprocess.contact import contact_warnings, format_contact
from postprocess.passages import format_passages, passage_frames, self_passages
from postprocess.summary import FLICKER_WINDOW, case_summary, write_summary
from postprocess.tables import case_tables, read_optional

__all__ = ["postprocess_case", "fe_centerlines", "fe_self_passages", "frame_centerline",
           "write_contact_csv",
           "report_html"]

# the traction/reaction difference above which the report warns (issue 7: < 1 % expected
# at the resolution of the paper's case)
TRACTION_WARN = 0.01


# ---------------------------------------------------------------------------- inputs


def _read_json(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def _frames(results: Path) -> list[tuple[float, str]]:
    from solver.output import read_pvd

    pvd = results / "solution.pvd"
    if not pvd.exists():
        return []
    return [(t, f) for t, f in read_pvd(pvd) if (results / f).exists()]


def fe_centerlines(cdir, frames: list[tuple[float, str]], history: dict) -> list[dict]:
    """Section centres of every FE frame: dicts step, n, z, s (mm), centerline (m, 3).

    The frames share one mesh, so its points and arclengths are read from the first
    frame and only the displacement from the others (solver.output's VTU reader: 7 ms a
    default-mesh frame of fig3, against meshio's 45 ms for all twenty arrays)."""
    steps = np.asarray(history["step"], dtype=float).astype(int) if history else np.array([])
    out = []
    reference = None
    for t, name in frames:
        wanted = ("displacement",) if reference is not None else (
            "Points", "displacement", "arclength")
        arrays = _frame_arrays(cdir.results / name, wanted)
        if "displacement" not in arrays:
            continue
        if reference is None:
            if "arclength" not in arrays:
                continue
            reference = (arrays["Points"], arrays["arclength"])
        points, arclength = reference
        if arrays["displacement"].shape != points.shape:  # not the first frame's mesh
            arrays = _frame_arrays(cdir.results / name, ("Points", "displacement",
                                                         "arclength"))
            points, arclength = arrays["Points"], arrays["arclength"]
        s, c = frame_centerline(points + arrays["displacement"], arclength)
        i = np.flatnonzero(steps == int(t))
        n = float(history["n"][i[0]]) if i.size else math.nan
        z = float(history["z"][i[0]]) if i.size else math.nan
        out.append({"step": int(t), "n": n, "z": z, "s": s, "centerline": c})
    return out


def fe_self_passages(cdir, frames: list[tuple[float, str]], history: dict, n0: float):
    """postprocess.passages.self_passages over the frames it asks for (the first, the
    last, each event's and the one before each event) of an FE run."""
    steps = np.asarray(history["step"], dtype=float).astype(int)
    events = [int(steps[i]) for i, e in enumerate(history.get("event", [])) if e]
    names = {int(t): name for t, name in frames}
    wanted = passage_frames(list(names), events)
    states, reference = [], None
    for step in wanted:
        arrays = _frame_arrays(cdir.results / names[step], ("Points", "displacement",
                                                             "arclength"))
        if "displacement" not in arrays or "arclength" not in arrays:
            continue
        if reference is None:
            reference = arrays["Points"].shape
        if arrays["Points"].shape != reference:  # not the first frame's mesh
            continue
        i = np.flatnonzero(steps == step)
        if not i.size:
            continue
        states.append({"step": step, "n": float(history["n"][i[0]]),
                       "points": arrays["Points"] + arrays["displacement"],
                       "arclength": arrays["arclength"]})
    return self_passages(states, n0)


def _frame_arrays(path: Path, names: tuple[str, ...]) -> dict[str, np.ndarray]:
    """The named point arrays ('Points' for the coordinates) of a frame; meshio reads
    the layouts the fast reader does not (e.g. frames written by other tools)."""
    from solver.output import read_vtu_point_arrays

    try:
        return read_vtu_point_arrays(path, names)
    except ValueError:
        import meshio

        frame = meshio.read(path)
        data = {"Points": frame.points, **frame.point_data}
        return {k: data[k] for k in names if k in data}


def write_contact_csv(warnings: list[dict], path: Path) -> Path:
    cols = ["step", "n", "z", "s_over_L_a", "s_over_L_b", "distance", "penetration"]
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for row in warnings:
            w.writerow([repr(row[c]) if isinstance(row[c], float) else row[c] for c in cols])
    return path


# ---------------------------------------------------------------------------- warnings


def _warnings(case, tables, summary, solve, contact_text, frames) -> list[str]:
    out = []
    g = case.geometry
    if tables.get("fe") is None:
        out.append("No FE results (results/history.csv): run `helixfem solve CASE`.")
    if tables.get("rod") is None:
        out.append("No Kirchhoff rod results (results/rod.csv): run `helixfem kirchhoff CASE`.")
    if tables.get("biphasic") is None and not g.straight:
        out.append("No biphasic model results (results/biphasic.csv): run "
                   "`helixfem kirchhoff CASE`.")
    if solve is not None and solve.get("stopped"):
        out.append(f"The FE run stopped before the end of the protocol: {solve['stopped']}")
    fe = summary["models"].get("fe")
    if fe is not None and not g.straight:
        n_end = case.protocol.waypoints(g)[-1][0]
        if fe["n_range"][0] > n_end + 1e-9 and n_end < fe["n_range"][1]:
            out.append(f"The FE unwinding reached n = {fe['n_range'][0]:.4g}, not the "
                       f"protocol's end n = {n_end:g}.")
    check = summary.get("traction_check")
    if tables.get("fe") is not None and check is None:
        out.append("history.csv has no clamp loads from the stress "
                   "(torque_traction, tension_traction): the mesh-quality check was not made.")
    if check is not None:
        for load, label in (("torque", "M"), ("tension", "T")):
            d = check[load]["max_relative_difference"]
            if d > TRACTION_WARN:
                out.append(
                    f"Clamp load {label}: the load from the stress and the residual reaction "
                    f"differ by up to {100 * d:.2g} % of max |{label}| (median "
                    f"{100 * check[load]['median_relative_difference']:.2g} %): the mesh "
                    "does not resolve the stress well (the difference falls about as h⁴ "
                    "with the element length along the rod); refine [mesh] "
                    "elements_per_coil.")
    if tables.get("fe") is not None and not frames:
        out.append("No VTU frames (results/solution.pvd): no renderings and no "
                   "self-contact check.")
    out += contact_text
    return out


# ---------------------------------------------------------------------------- html


def _img(path: Path, alt: str, width: str = "100%") -> str:
    mime = "image/gif" if path.suffix == ".gif" else "image/png"
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return (f'<figure><img src="data:{mime};base64,{data}" alt="{html.escape(alt)}" '
            f'style="max-width:{width}"><figcaption>{html.escape(alt)}</figcaption></figure>')


def _fmt(v, digits: int = 4) -> str:
    if v is None:
        return "—"
    if isinstance(v, dict):  # event counts: injections / absorptions / other snaps
        named = ("injection", "absorption")
        other = sum(c for k, c in v.items() if k not in named)
        return html.escape(" / ".join(str(v.get(k, 0)) for k in named) + f" / {other}")
    if isinstance(v, float):
        if not math.isfinite(v):
            return "—"
        return f"{v:.{digits}g}"
    return html.escape(str(v))


def _table(headers: list[str], rows: list[list], cls: str = "") -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in headers)
    body = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in r) + "</tr>" for r in rows)
    return f'<table class="{cls}"><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>'


def _comparison_rows(summary: dict) -> list[list]:
    models = summary["models"]
    keys = [("fe", "3D FE"), ("rod", "Kirchhoff rod"), ("biphasic", "biphasic"),
            ("eq6", "eq. (6)")]

    def get(m, *path):
        v = models.get(m)
        for p in path:
            if v is None:
                return None
            v = v.get(p)
        return v

    quantities = [
        ("plateau torque, mean over the mixed state (N·mm)", ("plateau_torque_mean",)),
        ("torque at n = 0 (N·mm)", ("torque_at_n0",)),
        ("injection winding n (turns)", ("injection", "n")),
        ("injection winding n/n0", ("injection", "n_over_n0")),
        ("torque jump at injection (N·mm)", ("injection", "torque_jump")),
        ("energy released at injection (N·mm)", ("injection", "energy_released")),
        ("absorption winding n (turns)", ("absorption", "n")),
        ("absorption winding n/n0", ("absorption", "n_over_n0")),
        ("torque jump at absorption (N·mm)", ("absorption", "torque_jump")),
        ("energy released at absorption (N·mm; 0: continuous)",
         ("absorption", "energy_released")),
        ("tension at n = 0 (N)", ("tension_at_n0",)),
        ("oscillation of M on the plateau: period (turns)", ("oscillation", "period")),
        ("oscillation of M on the plateau: amplitude (N·mm)", ("oscillation", "amplitude")),
        ("perversion position s/L, first mixed state", ("perversion_travel", "start")),
        ("perversion position s/L, last mixed state", ("perversion_travel", "end")),
        ("perversion's largest step back (s/L; 0: monotonic)",
         ("perversion_travel", "backtrack")),
        ("injections / absorptions / other snaps", ("events",)),
        (f"continuous injection–absorption pairs within {FLICKER_WINDOW:g} turn, not "
         "counted above (a perversion at one coil from a clamp, counted or not)",
         ("flickers",)),
        ("energy balance between snaps: largest |ΔE − ∫(2πM dn + T dz)| (N·mm)",
         ("energy_balance", "max_error")),
        ("the same relative to Σ|work| of its stretch", ("energy_balance", "relative")),
        ("the same over the unwinding alone (relative)",
         ("energy_balance_unwinding", "relative")),
    ]
    return [[html.escape(label)] + [_fmt(get(k, *path)) for k, _ in keys]
            for label, path in quantities], [name for _, name in keys]


def _parameter_rows(case) -> list[list]:
    g, m = case.geometry, case.material
    rows = []
    for table in ("geometry", "material", "mesh", "protocol", "solver", "output", "rod"):
        obj = getattr(case, table)
        for f in dataclasses.fields(obj):
            rows.append([f"[{table}] {f.name}", _fmt(getattr(obj, f.name)),
                         html.escape(f.metadata.get("doc", ""))])
    derived = [
        ("L (arclength)", g.length, "mm"), ("z0 = |n0| P0", g.z0, "mm"),
        ("z0/L", g.z0 / g.length, ""), ("κ0", g.kappa0, "1/mm"), ("τ0", g.tau0, "1/mm"),
        ("B = E π d⁴/64", m.youngs_modulus * g.second_moment, "N·mm²"),
        ("C = B/(1 + ν)", m.youngs_modulus * g.second_moment / (1 + m.poisson_ratio),
         "N·mm²"),
        ("μ, K", f"{m.shear_modulus:.4g}, {m.bulk_modulus:.4g}", "MPa"),
    ]
    rows += [[html.escape(a), _fmt(b), html.escape(c)] for a, b, c in derived]
    return rows


def _run_rows(cdir, tables, solve, run) -> list[list]:
    rows = []
    meta = _read_json(cdir.mesh / "helix.json")
    if meta:
        rows.append(["mesh", f"{meta.get('elements')} hexahedra of order {meta.get('order')}, "
                     f"{meta.get('nodes')} nodes, {3 * int(meta.get('nodes', 0))} dofs"])
    fe = tables.get("fe")
    if fe is not None and len(fe.get("n", [])):
        it = np.asarray(fe.get("iterations", []), dtype=float)
        rows.append(["FE states", f"{len(fe['n'])} converged stable states, "
                     f"{int(np.nansum(it))} Newton iterations"])
        if "min_eigenvalue" in fe and np.isfinite(fe["min_eigenvalue"]).any():
            rows.append(["lowest eigenvalue of H_ff over the states",
                         f"{np.nanmin(fe['min_eigenvalue']):.4g} N/mm"])
    if solve:
        sessions = len(solve.get("sessions", [solve]))
        rows.append(["FE solve", f"{solve.get('steps')} steps, {solve.get('iterations')} "
                     f"Newton iterations, {_fmt(solve.get('wall_time'))} s in {sessions} "
                     f"solve session{'s' if sessions > 1 else ''}, completed: "
                     f"{solve.get('completed')}"
                     + (f", stopped: {html.escape(str(solve['stopped']))}"
                        if solve.get("stopped") else "")])
        spent = solve.get("time") or {}
        profiled = sum(float(x.get("wall_time", 0.0)) for x in solve.get("sessions", [solve])
                       if x.get("time"))
        if spent and profiled > 0:
            # solver.profile's buckets, inclusive (the eigenvalues' solves are also
            # back-substitutions)
            rows.append(["FE solve time", ", ".join(
                f"{name} {100 * v['seconds'] / profiled:.0f} % ({v['calls']} calls)"
                for name, v in spent.items()) + f" of {_fmt(profiled)} s profiled"])
        for ev in solve.get("events", []):
            rows.append([f"event: {html.escape(str(ev.get('event')))}",
                         f"step {ev.get('step')}, n = {_fmt(ev.get('n'))}, kind "
                         f"{html.escape(str(ev.get('kind', '')))}, energy released "
                         f"{_fmt(ev.get('energy_released'))} N·mm"])
    if run:
        for key in ("versions", "timings", "case_hash"):
            if key in run:
                rows.append([key, html.escape(json.dumps(run[key], default=str))])
    for key, label in (("rod", "rod model rows"), ("biphasic", "biphasic model rows")):
        t = tables.get(key)
        if t is not None:
            rows.append([label, str(len(t.get("n", [])))])
    return rows


CSS = """
body{font-family:sans-serif;max-width:1100px;margin:1em auto;color:#222;line-height:1.35}
h1{font-size:1.5em}h2{font-size:1.2em;border-bottom:1px solid #ccc;margin-top:1.6em}
table{border-collapse:collapse;margin:0.5em 0}td,th{border:1px solid #ccc;padding:3px 8px;
font-size:0.9em;text-align:left}th{background:#f2f2f2}table.num td+td{text-align:right}
figure{margin:0.8em 0}figcaption{font-size:0.85em;color:#555}
.warn{background:#fff4e5;border-left:4px solid #f0a020;padding:0.4em 0.8em;margin:0.3em 0}
.ok{background:#eef8ee;border-left:4px solid #3a3;padding:0.4em 0.8em}
"""


def report_html(case, cdir, tables, summary, figures: list[tuple[Path, str]],
                warnings: list[str], solve, run) -> str:
    """The page as a string (every figure embedded as data: URIs: one self-contained file)."""
    g = case.geometry
    z_l = summary["z_over_L"]
    comp_rows, comp_heads = _comparison_rows(summary)
    parts = [
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>",
        f"<title>helixfem report: {html.escape(cdir.root.name)}</title>",
        f"<style>{CSS}</style></head><body>",
        f"<h1>helixfem report: {html.escape(cdir.root.name)}</h1>",
        f"<p>Helical elastomer rod (R0 = {g.radius:g} mm, P0 = {g.pitch:g} mm, d = "
        f"{g.thickness:g} mm, n0 = {g.coils:g}, L = {g.length:.4g} mm, z0/L = "
        f"{g.z0 / g.length:.4f}) clamped at both ends, stretched to z/L = {z_l:.4g} and "
        f"unwound to n = {case.protocol.waypoints(g)[-1][0]:g}. Signs: M and T are the "
        "torque and axial force the top mandrel exerts on the rod (M about +z, T > 0 "
        "pulls); on the paper's plateau M &lt; 0. Generated "
        f"{html.escape(time.strftime('%Y-%m-%d %H:%M:%S'))}.</p>",
        "<h2>Warnings</h2>",
    ]
    if warnings:
        parts += [f'<div class="warn">{html.escape(w)}</div>' for w in warnings]
    else:
        parts.append('<div class="ok">None.</div>')
    parts += [
        "<h2>Comparison of the models</h2>",
        "<p>Along the unwinding at the final height. Plateau: mean of M over the states "
        "with a perversion (FE, rod) or α strictly between 0 and 1 (biphasic). Jumps: "
        "M just after the snap minus M just before (the biphasic loads are continuous "
        "at its phase boundaries: 0 by construction). Eq. (6): the paper's "
        "plateau estimate −B Γ z z0 √(1 − (z0/L)²)/(R0 L²).</p>",
        _table(["quantity"] + comp_heads, comp_rows, "num"),
    ]
    check = summary.get("traction_check")
    if check is not None:
        parts.append("<p>Clamp loads, from the stress (the traction on the sections "
                     "near the top clamp, weighted) against the residual reactions (all FE "
                     "states, relative to max |load| over the run): "
                     + "; ".join(f"{k}: max {100 * v['max_relative_difference']:.3g} %, "
                                 f"median {100 * v['median_relative_difference']:.3g} %"
                                 for k, v in check.items()) + ".</p>")
    parts.append("<h2>Figures</h2>")
    parts += [_img(p, cap) for p, cap in figures]
    parts += ["<h2>Run</h2>", _table(["item", "value"], _run_rows(cdir, tables, solve, run)),
              "<h2>Parameters</h2>",
              _table(["key", "value", "meaning"], _parameter_rows(case)),
              "</body></html>"]
    return "\n".join(parts)


# ---------------------------------------------------------------------------- the stage

_CAPTIONS = {
    "loads.png": "T(n) and M(n) along the unwinding: 3D FE, Kirchhoff rod and biphasic "
                 "model (analog of the paper's Figs. 2 and 3); markers: snaps (▼ injection, "
                 "▲ absorption), at the state after the snap.",
    "chirality.png": "α (fraction of the rod with its natural handedness) and the "
                     "perversion's position s/L against n.",
    "energy.png": "Stored elastic energy against n for the three models, with the "
                  "biphasic model's energy of each phase where it exists (the paper's "
                  "Fig. 2c: the physical state is the lowest).",
    "phase_diagram_models.png": "Phase diagram (n/n0, z/L): biphasic boundaries of the "
                                "mixed state, with the FE's and the rod model's injection "
                                "and absorption points.",
    "traction_check.png": "Clamp loads of the FE: residual reactions against the "
                          "loads from the first Piola–Kirchhoff stress on the sections near "
                          "the top clamp; their difference is a mesh-quality indicator.",
    "phase_diagram.png": "Biphasic phase diagram (kirchhoff stage).",
    "biphasic_profiles.png": "Biphasic profiles (kirchhoff stage).",
    "states.png": "The FE rod at the states of the paper's Fig. 3 insets (red: natural "
                  "handedness, blue: inverted). The short red stretches next to a clamp "
                  "in the mixed and inverted states are the clamps' boundary layers (a "
                  "clamp holds the natural helix's end frame): part of α, not counted as "
                  "perversions (mesh.rodgeometry.clamped_rod_chirality).",
    "unwinding.gif": "The whole protocol (FE), coloured by handedness.",
}


def postprocess_case(case, cdir) -> list[Path]:
    """Make every plot, rendering, results/summary.json, results/contact.csv and
    report.html of the case directory ``cdir`` (casemodel.CaseDir) from the files a run
    left there; plots/ and results/ are made when absent (the app checks first that
    they can be: helixfem.casedir.ensure_dir). Returns the paths written."""
    from solver.output import atomic_write_text

    for folder in (cdir.plots, cdir.results):
        folder.mkdir(parents=True, exist_ok=True)
    res = cdir.results
    tables = case_tables(res)
    phase = read_optional(res / "phase_diagram.csv")
    solve = _read_json(res / "solve.json")
    run = _read_json(cdir.run_json)
    written: list[Path] = []

    drawn = [
        plots.plot_loads(case, tables, cdir.plots),
        plots.plot_chirality(case, tables, cdir.plots),
        plots.plot_energy(case, tables, cdir.plots),
        plots.plot_phase_diagram(case, tables, phase, cdir.plots),
    ]
    fe = tables["fe"]
    if fe is not None and np.isfinite(fe.get("torque_traction", [np.nan])).any():
        drawn.append(plots.plot_traction_check(case, tables["fe"], cdir.plots))
    written += [p for p in drawn if p is not None]

    summary = case_summary(case, tables)
    frames = _frames(res) if tables["fe"] is not None else []
    contact_text: list[str] = []
    if frames:
        states = fe_centerlines(cdir, frames, tables["fe"])
        contact = contact_warnings(states, case.geometry.thickness)
        written.append(write_contact_csv(contact, res / "contact.csv"))
        contact_text = format_contact(contact, case.geometry.thickness)
        summary["self_contact"] = {"states_checked": len(states),
                                   "states_in_contact": len({c["step"] for c in contact}),
                                   "regions": len(contact)}
        linking, passages = fe_self_passages(cdir, frames, tables["fe"], case.geometry.coils)
        summary["self_passages"] = {"frames_checked": [r["step"] for r in linking],
                                    "linking": [r["linking"] for r in linking],
                                    "passages": passages}
        contact_text = contact_text + format_passages(passages)
    written.append(write_summary(summary, res / "summary.json"))

    renders: list[Path] = []
    if frames:
        from postprocess import render

        g = case.geometry
        z_max = float(np.nanmax(tables["fe"]["z"]))
        width = 2 * g.radius + g.thickness
        snaps = render.select_snapshots(tables["fe"])
        states_png = render.render_states(res, frames, tables["fe"], snaps, cdir.plots,
                                          z_max, width)
        written += states_png
        if states_png:
            renders.append(render.snapshot_panel(states_png, [s[0] for s in snaps],
                                                 cdir.plots))
        gif = render.render_animation(res, frames, tables["fe"], cdir.plots, z_max, width)
        if gif is not None:
            renders.append(gif)
        written += renders

    warnings = _warnings(case, tables, summary, solve, contact_text, frames)
    order = ["loads.png", "chirality.png", "energy.png", "phase_diagram_models.png",
             "traction_check.png", "states.png", "unwinding.gif", "phase_diagram.png",
             "biphasic_profiles.png"]
    available = {p.name: p for p in written + [cdir.plots / "phase_diagram.png",
                                               cdir.plots / "biphasic_profiles.png"]
                 if p.exists()}
    figures = [(available[k], _CAPTIONS[k]) for k in order if k in available]
    page = report_html(case, cdir, tables, summary, figures, warnings, solve, run)
    atomic_write_text(cdir.report, page)
    written.append(cdir.report)
    return written
