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

STYLE = {
    "fe": dict(color="C3", lw=1.6, label="3D FE (neo-Hookean solid)"),
    "rod": dict(color="C0", lw=1.2, label="Kirchhoff clamped rod"),
    "biphasic": dict(color="k", lw=2.6, alpha=0.35, label="biphasic model (eqs. 1–6)"),
}
EVENT_MARK = {"injection": ("v", "injection"), "absorption": ("^", "absorption"),
              "snap": ("x", "snap")}


def unwinding_rows(table: dict, z_final: float, rtol: float = 1e-6) -> np.ndarray:
    """Indices of the rows at the final height (the unwinding stage of the protocol)."""
    z = table["z"]
    return np.flatnonzero(np.abs(z - z_final) <= rtol * max(abs(z_final), 1.0))


def _events(table: dict, rows: np.ndarray):
    ev = table.get("event")
    if ev is None:
        return []
    return [(i, str(ev[i])) for i in rows if isinstance(ev[i], str) and ev[i]]


def _mark_events(ax, table, rows, ycol, color):
    for i, kind in _events(table, rows):
        marker, _ = EVENT_MARK.get(kind, ("x", kind))
        ax.plot(table["n"][i], table[ycol][i], marker, ms=9, mfc="none", mew=1.8, color=color)


def plot_loads(case, tables: dict, out: Path) -> Path:
    """M(n) and T(n) along the unwinding (the analog of the paper's Figs. 2 and 3)."""
    g = case.geometry
    z_final = case.protocol.waypoints(g)[-1][1] * g.length
    fig, (ax_t, ax_m) = plt.subplots(2, 1, figsize=(7.5, 7.5), sharex=True)
    for key in ("biphasic", "rod", "fe"):
        t = tables.get(key)
        if t is None or "n" not in t:
            continue
        rows = unwinding_rows(t, z_final)
        if rows.size == 0:
            continue
        x = t["n"][rows]
        ax_t.plot(x, t["tension"][rows], **STYLE[key])
        ax_m.plot(x, t["torque"][rows], **STYLE[key])
        _mark_events(ax_t, t, rows, "tension", STYLE[key]["color"])
        _mark_events(ax_m, t, rows, "torque", STYLE[key]["color"])
    for marker, label in EVENT_MARK.values():
        ax_m.plot([], [], marker, color="gray", mfc="none", label=label)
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
    for ax in (ax_t, ax_m):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    path = out / "loads.png"
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def plot_chirality(case, tables: dict, out: Path) -> Path:
    """α(n) and the perversion's position s/L against n, for every model that has them."""
    g = case.geometry
    z_final = case.protocol.waypoints(g)[-1][1] * g.length
    fig, (ax_a, ax_s) = plt.subplots(2, 1, figsize=(7.5, 6), sharex=True)
    for key in ("biphasic", "rod", "fe"):
        t = tables.get(key)
        if t is None or "alpha" not in t:
            continue
        rows = unwinding_rows(t, z_final)
        if rows.size == 0:
            continue
        ax_a.plot(t["n"][rows], t["alpha"][rows], **STYLE[key])
        if "perversion" in t and np.isfinite(t["perversion"][rows]).any():
            ax_s.plot(t["n"][rows], t["perversion"][rows], ".", ms=3,
                      color=STYLE[key]["color"], label=STYLE[key]["label"])
    ax_a.set_ylabel("α (fraction with natural handedness)")
    ax_a.set_ylim(-0.05, 1.05)
    ax_s.set_ylabel("perversion position s/L")
    ax_s.set_ylim(-0.05, 1.05)
    ax_s.set_xlabel("winding number n (turns)")
    ax_s.invert_xaxis()
    ax_a.legend(fontsize=8)
    for ax in (ax_a, ax_s):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    path = out / "chirality.png"
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def plot_energy(case, tables: dict, out: Path) -> Path:
    """Stored energy against n along the unwinding for the three models."""
    g = case.geometry
    z_final = case.protocol.waypoints(g)[-1][1] * g.length
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    for key in ("biphasic", "rod", "fe"):
        t = tables.get(key)
        if t is None or "energy" not in t:
            continue
        rows = unwinding_rows(t, z_final)
        if rows.size:
            ax.plot(t["n"][rows], t["energy"][rows], **STYLE[key])
            _mark_events(ax, t, rows, "energy", STYLE[key]["color"])
    ax.set_xlabel("winding number n (turns)")
    ax.set_ylabel("stored energy E (N·mm = mJ)")
    ax.invert_xaxis()
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path = out / "energy.png"
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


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
    """Biphasic boundaries with the FE's and the rod's injection and absorption points."""
    g = case.geometry
    fig, ax = plt.subplots(figsize=(6.5, 5))
    if phase is not None:
        zl = phase["z_over_L"]
        ax.fill_betweenx(zl, phase["n_over_n0_lower"], phase["n_over_n0_upper"],
                         color="C1", alpha=0.2, label="mixed state (+/−), biphasic")
        ax.plot(phase["n_over_n0_upper"], zl, "r-", lw=1.5, label="biphasic boundary")
        ax.plot(phase["n_over_n0_lower"], zl, "r-", lw=1.5)
        if "n_over_n0_contact" in phase:
            ax.plot(phase["n_over_n0_contact"], zl, "b-", lw=1.2, label="τ− = 0 (contact)")
    ax.plot([1.0], [g.z0 / g.length], "ko", label="natural state")
    for key, marker in (("fe", "s"), ("rod", "o")):
        t = tables.get(key)
        if t is None:
            continue
        for kind, x, y in snap_points(t, g.coils, g.length):
            face = STYLE[key]["color"] if kind == "injection" else "none"
            ax.plot(x, y, marker, ms=8, color=STYLE[key]["color"], mfc=face)
        ax.plot([], [], marker, color=STYLE[key]["color"],
                label=f"{STYLE[key]['label']}: injection (filled), absorption (open)")
    ax.axhline(g.z0 / g.length, color="gray", ls=":", lw=1)
    ax.set_xlabel("n / n0")
    ax.set_ylabel("z / L")
    ax.set_xlim(-1.05, 1.05)
    ax.set_ylim(0, 1)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    path = out / "phase_diagram_models.png"
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path
