"""Figures of a sweep, drawn from the rows of sweep.csv (dicts of plain values).

- ``plot_phase_diagram``: the paper's Fig. 1(b) made as the paper measured it: vertical
  trajectories in (n/n0, z/L), each ending where the perversion disappears, for every
  model that ran, over the biphasic boundaries of phase_diagram.csv.
- ``plot_sweep_quantities``: the summary quantities against the first varied key (a mesh
  convergence, a sweep in z or ν, ...), one line per model and per value of the other keys.
Each function writes one PNG and returns its path.
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .tables import cell_float  # noqa: E402

MODEL_STYLE = {
    "biphasic": dict(color="k", marker="x", ms=8, mew=1.8, label="biphasic model, trajectory"),
    "rod": dict(color="C0", marker="o", ms=7, mfc="none", mew=1.6, label="Kirchhoff rod"),
    "fe": dict(color="C3", marker="s", ms=7, mfc="none", mew=1.6, label="3D FE"),
}
QUANTITIES = (
    ("torque_plateau", "plateau torque M, N·mm"),
    ("torque_end", "final torque M, N·mm"),
    ("tension_end", "final tension T, N"),
    ("n_injection", "n at injection, turns"),
    ("n_absorption", "n at absorption, turns"),
    ("z_vanish_over_L", "z/L where the perversion vanishes"),
)


def draw_boundaries(ax, boundary: dict | None, z0_over_L: float) -> None:
    """The biphasic boundaries and τ₋ = 0 line of ``boundary`` (phase_diagram.csv's
    columns, or None), the natural height z0/L and the natural state (1, z0/L)."""
    if boundary is not None and "z_over_L" in boundary:
        zb = np.asarray(boundary["z_over_L"], float)
        for col, style in (("n_over_n0_upper", dict(color="C3", lw=2)),
                           ("n_over_n0_lower", dict(color="C3", lw=2)),
                           ("n_over_n0_contact", dict(color="C0", lw=1.2, ls="--"))):
            if col in boundary:
                x = np.asarray(boundary[col], float)
                label = {"n_over_n0_upper": "biphasic boundary (α = 0⁺, 1⁻)",
                         "n_over_n0_contact": "biphasic τ₋ = 0 (self-contact below)"}.get(col)
                ax.plot(x, zb, label=label, **style)
    ax.axhline(z0_over_L, color="0.4", ls=":", lw=1, label=f"z0/L = {z0_over_L:.3f}")
    ax.plot([1.0], [z0_over_L], "ko", ms=6, label="natural state (n0, z0)")


def plot_phase_diagram(boundary: dict | None, rows: list[dict], z0_over_L: float, out: Path,
                       title: str = "") -> Path:
    """Vertical trajectories and the z/L where each model's perversion vanished, over the
    biphasic boundaries (``boundary``: columns of phase_diagram.csv, or None)."""
    fig, ax = plt.subplots(figsize=(7, 6))
    draw_boundaries(ax, boundary, z0_over_L)
    seen = set()
    for r in rows:
        x = cell_float(r.get("trajectory.n_over_n0"))
        zs, ze = cell_float(r.get("trajectory.z_start")), cell_float(r.get("trajectory.z_end"))
        if not math.isfinite(x):
            continue
        ax.plot([x, x], [zs, ze], color="0.75", lw=1, zorder=0)
        for model, style in MODEL_STYLE.items():
            zv = cell_float(r.get(f"{model}_z_vanish_over_L"))
            if math.isfinite(zv):
                st = dict(style)
                if model in seen:
                    st.pop("label")
                seen.add(model)
                ax.plot([x], [zv], ls="none", **st)
                ax.plot([x, x], [zs, zv], color=style["color"], lw=0.8, alpha=0.5)
    ax.set_xlabel("n / n0")
    ax.set_ylabel("z / L")
    ax.set_xlim(-1.05, 1.05)
    ax.set_ylim(max(0.0, z0_over_L - 0.05), 1.0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower left")
    ax.set_title(title or "phase diagram from vertical trajectories", fontsize=10)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=130)
    plt.close(fig)
    return out


def plot_sweep_quantities(rows: list[dict], keys: list[str], out: Path,
                          title: str = "") -> Path | None:
    """Each summary quantity that some model has, against the first varied key; None when
    that key is not numeric or no quantity is finite."""
    if not keys or not rows:
        return None
    xkey, others = keys[0], keys[1:]
    x = np.array([cell_float(r.get(xkey)) for r in rows])
    if not np.isfinite(x).any():
        return None
    panels = []
    for q, label in QUANTITIES:
        lines = []
        for model in MODEL_STYLE:
            y = np.array([cell_float(r.get(f"{model}_{q}")) for r in rows])
            if np.isfinite(y).any():
                lines.append((model, y))
        if lines:
            panels.append((label, lines))
    if not panels:
        return None
    groups: dict[tuple, list[int]] = {}
    for i, r in enumerate(rows):
        groups.setdefault(tuple(r.get(k) for k in others), []).append(i)
    ncol = 2 if len(panels) > 1 else 1
    nrow = math.ceil(len(panels) / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(5.5 * ncol, 3.4 * nrow), squeeze=False)
    for ax, (label, lines) in zip(axes.flat, panels, strict=False):
        for model, y in lines:
            style = MODEL_STYLE[model]
            for g, (gkey, idx) in enumerate(groups.items()):
                idx = np.array(idx)[np.argsort(x[idx])]
                tag = ", ".join(f"{k.split('.')[-1]}={v}" for k, v in zip(others, gkey,
                                                                          strict=True))
                ax.plot(x[idx], y[idx], color=style["color"], marker=style["marker"],
                        mfc="none", ls=("-", "--", ":", "-.")[g % 4],
                        label=f"{model}{' ' + tag if tag else ''}")
        ax.set_ylabel(label, fontsize=9)
        ax.set_xlabel(xkey)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    for ax in list(axes.flat)[len(panels):]:
        ax.set_visible(False)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
