"""The paper's Fig. 1(b) from all models: one figure in the (n/n0, z/L) plane.

:func:`plot_phase_figure` draws, over the biphasic boundaries, the τ− = 0 contact line,
the natural height and the natural state (postprocess.sweep_plots.draw_boundaries):

- each protocol's path, faintly: the horizontal trajectories (stretch at n0 to z, unwind
  to −n0) of the rows of postprocess.phase_table, and the vertical ones (stretch, unwind
  to n, by way of n_via when given, raise z) of the vertical sweep rows;
- per height and model the injection (filled marker) and absorption (open marker) points:
  3D FE squares, Kirchhoff rod circles, biphasic model × and +;
- the end points of the vertical trajectories, where each model's perversion vanished
  (triangles);
- where a run that failed stopped (an open X in the model's colour);
- self-contact: a state in contact is ringed in magenta, and the stretch of each
  horizontal trajectory in contact is drawn as a thick magenta band.
Returns the PNG's path.
"""

from __future__ import annotations

import math
import textwrap
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from .sweep_plots import draw_boundaries  # noqa: E402
from .tables import cell_float  # noqa: E402

__all__ = ["plot_phase_figure"]

STYLE = {
    "fe": dict(color="C3", marker="s", ms=7, label="3D FE"),
    "rod": dict(color="C0", marker="o", ms=6, label="Kirchhoff rod"),
    "biphasic": dict(color="k", marker="x", ms=6, label="biphasic model"),
}
PATH = dict(color="0.8", lw=0.7, zorder=0)
CONTACT = dict(color="m", alpha=0.35, lw=6, solid_capstyle="butt", zorder=1)
RING = dict(ls="none", marker="o", ms=14, mfc="none", mec="m", mew=1.5, zorder=4)


def _vertical_path(r: dict, z0_over_L: float) -> tuple[list[float], list[float]] | None:
    x, zs, ze = (cell_float(r.get(f"trajectory.{k}")) for k in ("n_over_n0", "z_start", "z_end"))
    if not all(map(math.isfinite, (x, zs, ze))):
        return None
    via = cell_float(r.get("trajectory.n_via_over_n0"))
    xs = [1.0, 1.0] + ([via] if math.isfinite(via) else []) + [x, x]
    zs_ = [z0_over_L, zs] + ([zs] if math.isfinite(via) else []) + [zs, ze]
    return xs, zs_


def plot_phase_figure(boundary: dict | None, table: list[dict], vertical: list[dict],
                      z0_over_L: float, out: Path, title: str = "") -> Path:
    """Fig. 1(b): ``table`` the rows of postprocess.phase_table.phase_table (horizontal
    trajectories), ``vertical`` sweep rows with trajectory.* keys (may be empty)."""
    fig, ax = plt.subplots(figsize=(10, 6.5))
    draw_boundaries(ax, boundary, z0_over_L)
    labelled: set = set()

    def mark(model, x, z, filled, contact, what):
        if not (math.isfinite(x) and math.isfinite(z)):
            return
        st = dict(STYLE[model])
        label = f"{st.pop('label')}, {what}"
        st["mfc"] = st["color"] if filled else "none"
        if model == "biphasic" and not filled:  # a cross has no face: '+' for absorption
            st["marker"] = "+"
        ax.plot([x], [z], ls="none", mew=1.5, zorder=3,
                label=None if label in labelled else label, **st)
        labelled.add(label)
        if contact:
            ax.plot([x], [z], label=None if "contact" in labelled else
                    "state in self-contact", **RING)
            labelled.add("contact")

    for r in table:
        z = r["z_over_L"]
        ax.plot([1.0, 1.0, -1.0], [z0_over_L, z, z], **PATH)
        for model in STYLE:
            lo = cell_float(r.get(f"contact_from_{model}"))
            hi = cell_float(r.get(f"contact_to_{model}"))
            if math.isfinite(lo) and math.isfinite(hi):
                ax.plot([lo, hi] if hi > lo else [lo - 0.005, lo + 0.005], [z, z],
                        label=None if "band" in labelled else
                        "self-contact along the unwinding", **CONTACT)
                labelled.add("band")
            stop = cell_float(r.get(f"stopped_at_{model}"))
            if math.isfinite(stop):
                st = {k: v for k, v in STYLE[model].items() if k != "label"}
                label = f"{STYLE[model]['label']}: stopped here (run failed)"
                ax.plot([stop], [z], ls="none", mew=1.5, zorder=3, **{**st, "marker": "X",
                        "mfc": "none"}, label=None if label in labelled else label)
                labelled.add(label)
            mark(model, cell_float(r.get(f"injection_{model}")), z, True,
                 bool(r.get(f"injection_contact_{model}")), "injection")
            mark(model, cell_float(r.get(f"absorption_{model}")), z, False,
                 bool(r.get(f"absorption_contact_{model}")), "absorption")
    for r in vertical:
        path = _vertical_path(r, z0_over_L)
        if path is None:
            continue
        ax.plot(*path, **PATH)
        x = cell_float(r.get("trajectory.n_over_n0"))
        for model in ("fe", "rod", "biphasic"):
            zv = cell_float(r.get(f"{model}_z_vanish_over_L"))
            if not math.isfinite(zv):
                continue
            st = dict(STYLE[model])
            label = f"{st.pop('label')}, vertical: perversion gone"
            st.update(marker="^", mfc="none" if model != "biphasic" else st["color"])
            ax.plot([x], [zv], ls="none", mew=1.5, zorder=3,
                    label=None if label in labelled else label, **st)
            labelled.add(label)
            if cell_float(r.get(f"{model}_contact_states")) > 0:
                ax.plot([x], [zv], label=None if "contact" in labelled else
                        "state in self-contact", **RING)
                labelled.add("contact")
    ax.set_xlabel("n / n0")
    ax.set_ylabel("z / L")
    ax.set_xlim(-1.05, 1.05)
    ax.set_ylim(max(0.0, z0_over_L - 0.05), 1.0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    # a title naming several sweep files is wider than the axes: wrapped, not clipped
    ax.set_title(textwrap.fill(title or "phase diagram (Fig. 1(b))", 90), fontsize=10)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=130)
    plt.close(fig)
    return out
