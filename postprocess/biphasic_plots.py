"""Figures of the biphasic model: the analogs of the paper's Fig. 1(b) and Fig. 2.

Reads only the CSV files that kirchhoff.biphasic.write_biphasic_results wrote
(results/biphasic.csv, phase_diagram.csv, biphasic_paper_profiles.csv), so this stage
does not import the model.

plots/phase_diagram.png    the (n/n0, z/L) plane: mixed region and its two boundaries
                           (α → 1⁻, α → 0⁺), the τ− = 0 self-contact line, the natural
                           state, the extended region z > z0 shaded, the case's path.
plots/biphasic_profiles.png
                           T(n), M(n) and the energies of the three branches, for the
                           case along its protocol (top row) and for the paper's rod at
                           z/L = 0.93, 0.88, 0.82 (bottom row, as in Fig. 2).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from postprocess.tables import read_table  # noqa: E402

__all__ = ["plot_biphasic", "plot_phase_diagram", "plot_profiles"]

# The paper's colours in Fig. 2: blue 0.93, green 0.88, red 0.82.
PAPER_COLOURS = {0.93: "tab:blue", 0.88: "tab:green", 0.82: "tab:red"}
BRANCH_STYLE = {
    "energy_plus": dict(color="tab:orange", ls="--", label="pure (+), α = 1"),
    "energy_minus": dict(color="tab:purple", ls="--", label="pure (−), α = 0"),
    "energy_mixed": dict(color="tab:cyan", ls="-", lw=2.5, alpha=0.7, label="mixed (+/−)"),
}


def _moving_n_rows(table) -> np.ndarray:
    """Rows of the protocol segments along which n changes (the unwinding), in order:
    a stretch at fixed n would be a vertical line in a plot against n."""
    stage = table["stage"].astype(int)
    keep = np.zeros(stage.size, dtype=bool)
    for s in np.unique(stage):
        rows = stage == s
        n = table["n"][rows]
        if np.ptp(n) > 1e-9 * max(1.0, np.max(np.abs(n))):
            keep |= rows
    return np.flatnonzero(keep)


def _mark_events(ax, n, y, event):
    for kind, marker in (("injection", "v"), ("absorption", "^")):
        sel = event == kind
        if np.any(sel):
            ax.plot(n[sel], y[sel], marker, color="k", ms=7, zorder=5)
            for x in n[sel]:
                ax.axvline(x, color="0.5", ls=":", lw=0.8)


def plot_phase_diagram(case, phase: dict, profile: dict | None, out_path: Path) -> Path:
    """Fig. 1(b) analog from the phase-diagram table (and the case's path if given)."""
    g = case.geometry
    z0_L = g.z0 / g.length
    zl = phase["z_over_L"]
    up, lo, ct = phase["n_over_n0_upper"], phase["n_over_n0_lower"], phase["n_over_n0_contact"]
    # Close each boundary at the straight rod (n = 0, z = L), the limit of the model's
    # boundaries, when it is computed up to the top; where the two-helix family stops
    # short (ν < 0.5 on the α → 0⁺ side, tie_lines.beyond_family) the curve is left
    # open and marked.
    def closed(n_b):
        ok = np.isfinite(n_b)
        if np.any(ok) and zl[ok][-1] > 0.99:
            return np.append(n_b[ok], 0.0), np.append(zl[ok], 1.0), True
        return n_b[ok], zl[ok], False

    upc, zup, _ = closed(up)
    loc, zlo, lo_closed = closed(lo)
    both = np.isfinite(up) & np.isfinite(lo)

    fig, ax = plt.subplots(figsize=(9.6, 5.4))
    ax.axhspan(z0_L, 1.0, color="0.88", zorder=0, label="extended, z > z0")
    ax.axhline(z0_L, color="k", ls=":", lw=1.0)
    ax.text(-0.6, z0_L + 0.008, "z = z0", fontsize=8, va="bottom")
    zf = np.append(zl[both], 1.0) if lo_closed else zl[both]
    ax.fill_betweenx(zf, np.append(lo[both], 0.0) if lo_closed else lo[both],
                     np.append(up[both], 0.0) if lo_closed else up[both],
                     color="tab:red", alpha=0.15, lw=0, zorder=1)
    ax.plot(upc, zup, "-", color="tab:red", lw=2, label="boundary α → 1⁻ (injection)")
    ax.plot(loc, zlo, "--", color="tab:red", lw=2, label="boundary α → 0⁺ (absorption)")
    if not lo_closed and loc.size:
        ax.plot(loc[-1], zlo[-1], "rx", ms=8,
                label="end of the (+)/(−) tie-line family (model range)")
    ax.plot(ct, zl, "-", color="tab:blue", lw=2,
            label="τ− = 0: below, the (−) part is in self-contact")
    if profile is not None:
        ax.plot(profile["n_over_n0"], profile["z_over_L"], "-", color="0.25", lw=0.8,
                label="this case's protocol")
        ev = profile["event"]
        sel = (ev == "injection") | (ev == "absorption")
        ax.plot(profile["n_over_n0"][sel], profile["z_over_L"][sel], "kD", ms=4,
                label="protocol crosses a boundary")
    ax.plot([1.0], [z0_L], "ko", ms=8, zorder=6, label=f"natural state (1, z0/L = {z0_L:.3f})")
    mid = len(zl) // 2
    ax.text(0.0, zl[mid] if np.isfinite(zl[mid]) else 0.5, "(+/−)", ha="center",
            va="center", fontsize=13)
    ax.text(0.93, 0.93, "(+)", ha="center", fontsize=13)
    ax.text(-0.93, 0.93, "(−)", ha="center", fontsize=13)
    ax.set_xlim(-1.1, 1.1)
    ax.set_ylim(0.0, 1.0)
    ax.set_xlabel("winding n / n0")
    ax.set_ylabel("height z / L")
    nu = case.material.poisson_ratio
    ax.set_title(f"Biphasic phase diagram (n0 = {g.coils:g}, z0/L = {z0_L:.3f}, ν = {nu:g})",
                 fontsize=10)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0)
    ax.grid(alpha=0.25)
    fig.tight_layout()
    fig.savefig(out_path, dpi=140)
    plt.close(fig)
    return out_path


def _profile_row(axes, table, rows, colour, label, eq6=True):
    n = table["n"][rows]
    ev = table["event"][rows]
    axes[0].plot(n, table["tension"][rows], "-", color=colour, lw=1.6, label=label)
    axes[1].plot(n, table["torque"][rows], "-", color=colour, lw=1.6, label=label)
    _mark_events(axes[0], n, table["tension"][rows], ev)
    _mark_events(axes[1], n, table["torque"][rows], ev)
    if eq6:
        mixed = table["state"][rows] == "mixed"
        if np.any(mixed):
            axes[1].plot(n[mixed], table["torque_plateau_eq6"][rows][mixed], ":",
                         color=colour, lw=1.2)


def _energy_panel(ax, table, rows, title):
    n = table["n"][rows]
    for key, style in BRANCH_STYLE.items():
        ax.plot(n, table[key][rows], **style)
    ax.plot(n, table["energy"][rows], "-", color="k", lw=0.9, label="least energy (physical)")
    _mark_events(ax, n, table["energy"][rows], table["event"][rows])
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("winding n (turns)")
    ax.set_ylabel("strain energy E (N·mm)")
    ax.legend(fontsize=6.5)


def plot_profiles(case, profile: dict, paper: dict | None, out_path: Path) -> Path:
    """Fig. 2 analog: T(n), M(n) and the branch energies, for the case and the paper."""
    nrows = 2 if paper is not None else 1
    fig, axs = plt.subplots(nrows, 3, figsize=(14, 4.3 * nrows), squeeze=False)
    rows = _moving_n_rows(profile)
    zl = profile["z_over_L"][rows]
    zlab = f"z/L = {zl[0]:.3g}" if zl.size and np.ptp(zl) < 1e-9 else "along the protocol"
    g = case.geometry
    _profile_row(axs[0], profile, rows, "k", f"this case, {zlab}")
    _energy_panel(axs[0, 2], profile, rows, f"(c) this case: energies of the three branches, "
                                            f"{zlab}")
    axs[0, 0].set_title(f"(a) tension, this case (n0 = {g.coils:g}, "
                        f"E = {case.material.youngs_modulus:g} MPa, "
                        f"ν = {case.material.poisson_ratio:g})", fontsize=9)
    axs[0, 1].set_title("(b) torque; dotted: plateau of eq. (6)", fontsize=9)
    if paper is not None:
        for z in sorted(PAPER_COLOURS, reverse=True):
            sel = np.flatnonzero(np.abs(paper["z_over_L"] - z) < 1e-9)
            _profile_row(axs[1], paper, sel, PAPER_COLOURS[z], f"z/L = {z:g}")
        sel = np.flatnonzero(np.abs(paper["z_over_L"] - 0.82) < 1e-9)
        _energy_panel(axs[1, 2], paper, sel, "(c) paper's rod: energies of the three "
                                             "branches, z/L = 0.82")
        axs[1, 0].set_title("(a) tension, paper's rod (n0 = 9.5, z0/L = 0.19, ν = 0.5)",
                            fontsize=9)
        axs[1, 1].set_title("(b) torque, paper's rod; dotted: eq. (6)", fontsize=9)
    for r in range(nrows):
        axs[r, 0].set_ylabel("tension T (N)")
        axs[r, 1].set_ylabel("torque M (N·mm)")
        for c in range(2):
            axs[r, c].set_xlabel("winding n (turns)")
            axs[r, c].axhline(0.0, color="0.6", lw=0.6)
            axs[r, c].grid(alpha=0.25)
            axs[r, c].legend(fontsize=7)
        axs[r, 2].grid(alpha=0.25)
    axs[0, 0].plot([], [], "kv", label="injection (α → 1⁻)")
    axs[0, 0].plot([], [], "k^", label="absorption (α → 0⁺)")
    axs[0, 0].legend(fontsize=7)
    fig.suptitle("Biphasic model: loads and energies while unwinding (cf. the paper's Fig. 2)",
                 fontsize=11)
    fig.tight_layout()
    fig.savefig(out_path, dpi=120)
    plt.close(fig)
    return out_path


def plot_biphasic(case, results_dir, plots_dir) -> list[Path]:
    """Draw plots/phase_diagram.png and plots/biphasic_profiles.png from the CSV files of
    kirchhoff.biphasic.write_biphasic_results. Returns the paths written."""
    results_dir, plots_dir = Path(results_dir), Path(plots_dir)
    if not (results_dir / "biphasic.csv").exists():
        return []  # e.g. a straight rod: write_biphasic_results wrote nothing
    plots_dir.mkdir(parents=True, exist_ok=True)
    profile = read_table(results_dir / "biphasic.csv")
    phase = read_table(results_dir / "phase_diagram.csv")
    paper_path = results_dir / "biphasic_paper_profiles.csv"
    paper = read_table(paper_path) if paper_path.exists() else None
    return [
        plot_phase_diagram(case, phase, profile, plots_dir / "phase_diagram.png"),
        plot_profiles(case, profile, paper, plots_dir / "biphasic_profiles.png"),
    ]
