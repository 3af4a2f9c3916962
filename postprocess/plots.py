"""Comparison plots of a case: FE, Kirchhoff rod and biphasic model on the same axes.

Every function takes the tables (dicts of columns, see postprocess.tables) and the
case, draws one figure and returns the path of the PNG it wrote. Missing models are
simply left out of the figure, so the plots can be drawn after any subset of stages.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .summary import settled_events, unwinding_rows  # noqa: E402

STYLE = {
    "fe": dict(color="C3", lw=1.6, label="3D FE (neo-Hookean solid)"),
    "rod": dict(color="C0", lw=1.2, label="Kirchhoff clamped rod"),
    "biphasic": dict(color="k", lw=2.6, alpha=0.35, label="biphasic model (eqs. 1–6)"),
}
EVENT_MARK = {"injection": ("v", "injection"), "absorption": ("^", "absorption"),
              "snap": ("x", "snap")}


def save_figure(fig, axes, path: Path) -> Path:
    """Grid the axes, lay out, write the PNG and free the figure."""
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def _model_rows(tables: dict, z_final: float, column: str):
    """(key, table, rows at the final height) of each model whose table has ``column``,
    in drawing order (biphasic under the rod under the FE)."""
    for key in ("biphasic", "rod", "fe"):
        t = tables.get(key)
        if t is None or column not in t:
            continue
        rows = unwinding_rows(t, z_final)
        if rows.size:
            yield key, t, rows


def event_rows(table: dict, rows: np.ndarray):
    """(row, event) of the events the summary counts (flickers dropped, settled_events)."""
    if table.get("event") is None:
        return []
    labels, _ = settled_events(table, rows)
    return [(int(i), str(e)) for i, e in zip(rows, labels, strict=True) if e]


def _mark_events(ax, table, rows, ycol, color):
    for i, kind in event_rows(table, rows):
        marker, _ = EVENT_MARK.get(kind, ("x", kind))
        ax.plot(table["n"][i], table[ycol][i], marker, ms=9, mfc="none", mew=1.8, color=color)


def plot_loads(case, tables: dict, out: Path) -> Path:
    """M(n) and T(n) along the unwinding (the analog of the paper's Figs. 2 and 3)."""
    g = case.geometry
    z_final = case.protocol.waypoints(g)[-1][1] * g.length
    fig, (ax_t, ax_m) = plt.subplots(2, 1, figsize=(7.5, 7.5), sharex=True)
    for key, t, rows in _model_rows(tables, z_final, "n"):
        x = t["n"][rows]
        ax_t.plot(x, t["tension"][rows], **STYLE[key])
        ax_m.plot(x, t["torque"][rows], **STYLE[key])
        _mark_events(ax_t, t, rows, "tension", STYLE[key]["color"])
        _mark_events(ax_m, t, rows, "torque", STYLE[key]["color"])
    present = {str(e) for t in tables.values() if t is not None
               for e in t.get("event", []) if str(e)}
    for kind, (marker, label) in EVENT_MARK.items():
        if kind in present:
            ax_m.plot([], [], marker, color="gray", mfc="none",
                      label=f"{label} (state after it)")
    if not g.straight:
        from postprocess.summary import eq6_plateau_torque

        m6 = eq6_plateau_torque(g, case.material, z_final)
        ax_m.axhline(m6, color="C2", lw=1.0, ls="--", label=f"eq. (6) plateau, {m6:.3g} N·mm")
    ax_t.set_ylabel("tension T (N)")
    ax_m.set_ylabel("torque M (N·mm)")
    ax_m.set_xlabel("winding number n (turns)")
    ax_m.axhline(0, color="gray", lw=0.5)
    ax_m.invert_xaxis()  # the experiment runs from n0 down to −n0, left to right
    ax_t.set_title(
        f"Unwinding at z/L = {z_final / g.length:.3g}  "
        f"(n0 = {g.coils:g}, z0/L = {g.z0 / g.length:.3f}, R0 = {g.radius:g} mm, "
        f"d = {g.thickness:g} mm)", fontsize=10)
    ax_m.legend(fontsize=8, loc="best")
    return save_figure(fig, (ax_t, ax_m), out / "loads.png")


def plot_chirality(case, tables: dict, out: Path) -> Path:
    """α(n) and the perversion's position s/L against n, for every model that has them."""
    g = case.geometry
    z_final = case.protocol.waypoints(g)[-1][1] * g.length
    fig, (ax_a, ax_s) = plt.subplots(2, 1, figsize=(7.5, 6), sharex=True)
    for key, t, rows in _model_rows(tables, z_final, "alpha"):
        ax_a.plot(t["n"][rows], t["alpha"][rows], **STYLE[key])
        if "perversion" in t and np.isfinite(t["perversion"][rows]).any():
            ax_s.plot(t["n"][rows], t["perversion"][rows], ".", ms=3,
                      color=STYLE[key]["color"], label=STYLE[key]["label"])
    ax_a.set_title(f"Handedness along the unwinding at z/L = {z_final / g.length:.3g}: α(n) and "
                   "the perversion's position\n(the first one when there are several; the "
                   "clamps' boundary layers keep the natural winding, so α > 0 in (−))",
                   fontsize=9)
    ax_a.set_ylabel("α (fraction with natural handedness)")
    ax_a.set_ylim(-0.05, 1.05)
    fe = tables.get("fe")
    if fe is not None and "event" in fe:
        for i in unwinding_rows(fe, z_final):
            if str(fe["event"][i]):
                for ax in (ax_a, ax_s):
                    ax.axvline(fe["n"][i], color=STYLE["fe"]["color"], lw=0.6, ls=":")
    # mesh.rodgeometry.clamped_rod_chirality counts a perversion only between runs of at
    # least one coil: within a coil of a clamp it merges with the clamp's layer, and the
    # count's drop there is the absorption (the track ends on this line)
    coil = 1.0 / max(abs(g.coils), 1.0)
    for level in (coil, 1.0 - coil):
        ax_s.axhline(level, color="0.5", lw=0.8, ls="--")
    ax_s.text(0.99, coil + 0.02, "one coil from a clamp: a perversion nearer\nthan this "
              "merges with the clamp's layer (absorbed)", transform=ax_s.get_yaxis_transform(),
              fontsize=7, color="0.35", ha="right", va="bottom")
    ax_s.set_ylabel("perversion position s/L\n(0: bottom clamp, 1: top clamp)")
    ax_s.set_ylim(-0.05, 1.05)
    ax_s.set_xlabel("winding number n (turns)")
    ax_s.invert_xaxis()
    ax_a.legend(fontsize=8)
    return save_figure(fig, (ax_a, ax_s), out / "chirality.png")


#: the biphasic model's three phases (the paper's Fig. 2c): column, label, line style
PHASE_ENERGIES = (("energy_plus", "(+) helix", ":"), ("energy_minus", "(−) helix", "-."),
                  ("energy_mixed", "mixed (+/−)", "--"))


def plot_energy(case, tables: dict, out: Path) -> Path:
    """Stored energy against n along the unwinding for the three models, with the
    biphasic model's energy of each phase where that phase exists (the paper's Fig. 2c:
    the physical state is the lowest)."""
    g = case.geometry
    z_final = case.protocol.waypoints(g)[-1][1] * g.length
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    b = tables.get("biphasic")
    if b is not None:
        rows = unwinding_rows(b, z_final)
        for column, label, ls in PHASE_ENERGIES:
            if column in b and rows.size and np.isfinite(b[column][rows]).any():
                ax.plot(b["n"][rows], b[column][rows], color="0.45", lw=0.9, ls=ls,
                        label=f"biphasic, {label}")
    for key, t, rows in _model_rows(tables, z_final, "energy"):
        ax.plot(t["n"][rows], t["energy"][rows], **STYLE[key])
        _mark_events(ax, t, rows, "energy", STYLE[key]["color"])
    ax.set_xlabel("winding number n (turns)")
    ax.set_ylabel("stored energy E (N·mm = mJ)")
    ax.set_title(f"Stored elastic energy along the unwinding at z/L = {z_final / g.length:.3g}"
                 "  (▽ injection, △ absorption)", fontsize=10)
    ax.invert_xaxis()
    ax.legend(fontsize=8)
    return save_figure(fig, (ax,), out / "energy.png")


def snap_points(table: dict, n0: float, length: float) -> list[tuple[str, float, float]]:
    """(event, n/n0, z/L) of each recorded snap, at the state before the snap."""
    ev = table.get("event")
    if ev is None:
        return []
    out = []
    for i, kind in enumerate(ev):
        if isinstance(kind, str) and kind:
            out.append((kind, table["n"][i] / n0, table["z"][i] / length))
    return out


def plot_phase_diagram(case, tables: dict, phase: dict | None, out: Path) -> Path:
    """Biphasic boundaries with the FE's and the rod's injection and absorption points,
    and the case's protocol path."""
    g = case.geometry
    fig, ax = plt.subplots(figsize=(7, 6))
    if phase is not None:
        zl = phase["z_over_L"]
        ax.fill_betweenx(zl, phase["n_over_n0_lower"], phase["n_over_n0_upper"],
                         color="C1", alpha=0.2, label="mixed state (+/−), biphasic model")
        ax.plot(phase["n_over_n0_upper"], zl, "-", color="0.25", lw=1.5,
                label="biphasic boundaries (α → 1⁻ right, α → 0⁺ left)")
        ax.plot(phase["n_over_n0_lower"], zl, "-", color="0.25", lw=1.5)
        if "n_over_n0_contact" in phase:
            ax.plot(phase["n_over_n0_contact"], zl, "b-", lw=1.2,
                    label="τ− = 0: (−) coils in contact to its left")
        ok = np.isfinite(phase["n_over_n0_upper"])
        if ok.any():
            k = int(np.flatnonzero(ok)[len(np.flatnonzero(ok)) // 3])
            ax.text(0.5 * (phase["n_over_n0_upper"][k] + phase["n_over_n0_lower"][k]), zl[k],
                    "(+/−)", ha="center", fontsize=11)
        ax.text(0.93, 0.6, "(+)", ha="center", fontsize=11)
        ax.text(-0.93, 0.6, "(−)", ha="center", fontsize=11)
    path_pts = np.array(case.protocol.waypoints(g))
    ax.plot(path_pts[:, 0] / g.coils, path_pts[:, 1], ":", color="0.4", lw=1.2,
            label="protocol path of this case")
    ax.plot([1.0], [g.z0 / g.length], "ko", label="natural state (n0, z0)")
    for key, marker in (("fe", "s"), ("rod", "o")):
        t = tables.get(key)
        if t is None:
            continue
        for kind, x, y in snap_points(t, g.coils, g.length):
            face = STYLE[key]["color"] if kind == "injection" else "none"
            ax.plot(x, y, marker, ms=9, color=STYLE[key]["color"], mfc=face, mew=1.8)
        ax.plot([], [], marker, color=STYLE[key]["color"], ms=8,
                label=f"{STYLE[key]['label']}: injection (filled), absorption (open)")
    ax.axhline(g.z0 / g.length, color="gray", ls=":", lw=1)
    ax.set_xlabel("n / n0 (winding number over natural winding)")
    ax.set_ylabel("z / L (height over arclength)")
    ax.set_xlim(-1.05, 1.05)
    ax.set_ylim(0, 1)
    ax.legend(fontsize=7.5, loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=2,
              frameon=False)
    ax.set_title(f"Phase diagram, z0/L = {g.z0 / g.length:.3f}, n0 = {g.coils:g}", fontsize=10)
    return save_figure(fig, (ax,), out / "phase_diagram_models.png")


def plot_traction_check(case, history: dict, out: Path) -> Path:
    """Clamp loads of the FE from the residual reactions and from the stress (the
    traction on the sections near the top clamp, weighted: solver.tractions), against the
    state index, and their difference relative to max |reaction| over the run (the
    mesh-quality indicator; relative to the state's own reaction it would blow up where
    a load crosses zero, as M does early in the stretch), for the whole protocol."""
    step = np.asarray(history["step"], dtype=float)
    fig, axes = plt.subplots(3, 1, figsize=(7.5, 7.5), sharex=True)
    for ax, load, unit in ((axes[0], "torque", "M (N·mm)"), (axes[1], "tension", "T (N)")):
        ax.plot(step, history[load], "-", color="C3", lw=1.6, label="residual reactions")
        ax.plot(step, history[load + "_traction"], "--", color="k", lw=1.0,
                label="from the stress (sections near the top clamp)")
        ax.set_ylabel(unit)
        ax.legend(fontsize=8)
        scale = np.nanmax(np.abs(history[load])) or 1.0
        rel = (np.asarray(history[load + "_traction"]) - np.asarray(history[load])) / scale
        axes[2].plot(step, 100 * rel, label=f"{unit.split()[0]}: (traction − reaction) / "
                                            f"max|{unit.split()[0]}|")
    for k in np.flatnonzero([bool(str(e)) for e in history.get("event", [])]):
        for ax in axes:
            ax.axvline(step[k], color="gray", lw=0.6, ls=":")
    axes[2].axhline(1, color="r", lw=0.6, ls="--")
    axes[2].axhline(-1, color="r", lw=0.6, ls="--")
    axes[2].set_ylabel("difference (%)")
    axes[2].set_xlabel("state (step of the protocol; dotted: snaps)")
    axes[2].legend(fontsize=8)
    axes[0].set_title("FE clamp loads: reactions vs stress (mesh-quality "
                      "indicator; dashed red: ±1 %)", fontsize=10)
    return save_figure(fig, axes, out / "traction_check.png")
