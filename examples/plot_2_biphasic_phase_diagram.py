"""
The biphasic model: phase diagram and profiles
==============================================

The paper's biphasic model (its eqs. 1–6) describes an infinite rod at winding n and
height z as a fraction α of a uniform helix of the natural handedness (+) and 1 − α of
an inverted one (−), and neglects the perversion between them and the clamps. Here, for
the paper's rod (R0 = 3.9 mm, P0 = 4.7 mm, d = 1.7 mm, n0 = 9.5, E = 5 MPa, ν = 0.5):
the phase diagram of Fig. 1(b), the unwinding profiles M(n), T(n), α(n) at the three
heights of Fig. 2, and three checks against values computed independently of the
model's solver.
"""

# %%
# The rod and its phase diagram
# -----------------------------
# :func:`kirchhoff.biphasic.phase_diagram` gives, at each height z/L, the two
# boundaries of the mixed state in n/n0 (α → 1⁻ and α → 0⁺) and the line inside it
# where the (−) helix's torsion vanishes (below it the (−) helix would pass through
# itself).
import math

import matplotlib.pyplot as plt
import numpy as np

from kirchhoff.biphasic import (
    PAPER_Z_OVER_L,
    equilibrium,
    paper_rod,
    phase_diagram,
    plateau_torque_eq6,
    profile,
)

rod = paper_rod()
L, n0 = rod.length, rod.n0
print(f"L = {L:.2f} mm, z0/L = {rod.u0:.4f}, n0 = {n0}")

heights = np.linspace(0.25, 0.99, 75)
diagram = phase_diagram(rod, heights)

fig, ax = plt.subplots(figsize=(5.5, 4))
ax.fill_betweenx(heights, diagram["n_over_n0_lower"], diagram["n_over_n0_upper"],
                 color="0.9", label="mixed (+/−)")
ax.plot(diagram["n_over_n0_upper"], heights, "C3", label="α → 1⁻")
ax.plot(diagram["n_over_n0_lower"], heights, "C0", label="α → 0⁺")
ax.plot(diagram["n_over_n0_contact"], heights, "k--", lw=1, label="τ− = 0")
for z in PAPER_Z_OVER_L:
    ax.axhline(z, color="0.5", lw=0.6)
ax.set(xlabel="n / n0", ylabel="z / L", xlim=(-1.05, 1.05), ylim=(0.2, 1.0),
       title="biphasic phase diagram, the paper's rod")
ax.legend(loc="lower left", fontsize=8)
fig.tight_layout()

# %%
# Unwinding at the paper's three heights
# --------------------------------------
# :func:`kirchhoff.biphasic.profile` follows a polyline of states (n, z) in mm and
# inserts the exact crossings of the phase boundaries as rows with an ``event``.
profiles = {z: profile(rod, [(n0, z * L), (-n0, z * L)], step=0.01) for z in PAPER_Z_OVER_L}
colours = {0.93: "C0", 0.88: "C2", 0.82: "C3"}

fig, axes = plt.subplots(3, 1, figsize=(5.5, 7), sharex=True)
for z, p in profiles.items():
    for ax, key in zip(axes, ("tension", "torque", "alpha"), strict=True):
        ax.plot(p["n"], p[key], colours[z], label=f"z/L = {z}")
    mixed = p["state"] == "mixed"
    axes[1].plot(p["n"][mixed], plateau_torque_eq6(rod, p["z"][mixed]), colours[z],
                 ls=":", lw=1)
axes[0].set_ylabel("T (N)")
axes[1].set_ylabel("M (N·mm)")
axes[2].set_ylabel("α")
axes[2].set_xlabel("n (turns)")
axes[2].invert_xaxis()  # the unwinding runs from n0 to −n0, as in the paper
axes[0].legend(fontsize=8)
axes[1].set_title("dotted: the paper's eq. (6)", fontsize=9)
fig.tight_layout()

for z, p in profiles.items():
    events = {str(e): float(n) for e, n in zip(p["event"], p["n"], strict=True) if e}
    print(f"z/L = {z}: injection at n = {events['injection']:.4f}, "
          f"absorption at n = {events['absorption']:.4f}")

# %%
# Check 1: the loads are the energy's derivatives
# -----------------------------------------------
# With the project's signs dE = 2πM dn + T dz, so along an unwinding at fixed z the
# energy change must equal the work ∫ 2πM dn. The trapezoidal rule on steps of 0.01 n0
# has an error of order h²·M″ relative to the work; 1e-5 bounds it here (measured:
# 7e-8 to 3e-7 at the three heights).
for z, p in profiles.items():
    n, torque, energy = p["n"], p["torque"], p["energy"]
    work = np.sum(np.pi * (torque[1:] + torque[:-1]) * np.diff(n))
    error = abs(energy[-1] - energy[0] - work) / np.sum(np.abs(np.pi * torque[:-1] * np.diff(n)))
    print(f"z/L = {z}: ΔE = {energy[-1] - energy[0]:.6f} N·mm, ∫2πM dn = {work:.6f} N·mm, "
          f"relative difference {error:.1e}")
    assert error < 1e-5

# %%
# Check 2: the plateau against the paper's eq. (6)
# ------------------------------------------------
# The paper's closed form M ≈ −B Γ z z0 √(1 − (z0/L)²) / (R0 L²), at n = 0, is within
# 1 % of the model for z/L ≥ 0.8, as the paper states.
for z in PAPER_Z_OVER_L:
    state = equilibrium(rod, 0.0, z * L)
    eq6 = float(plateau_torque_eq6(rod, z * L))
    print(f"z/L = {z}: M(0) = {state.torque:.6f} N·mm, eq. (6) {eq6:.6f} N·mm")
    assert state.state == "mixed"
    assert math.isclose(state.torque, eq6, rel_tol=0.01)

# %%
# Check 3: the two helices add up to the clamps' state
# ----------------------------------------------------
# A mixed state is a length αL of the (+) helix and (1 − α)L of the (−) one, each with
# its curvature κ and torsion τ. Each helix rises by τ/√(κ² + τ²) and winds
# √(κ² + τ²)/2π turns per unit of arclength (the (−) one the other way), so the sum
# must give back the height z and the winding n of the clamps: the paper's eqs. (3a),
# (3b), written again here from the geometry of a helix. Tolerance: 1e-9 of L and of
# n0, the tie lines' Newton tolerance.
for z, p in profiles.items():
    rows = np.flatnonzero(p["state"] == "mixed")[::10]
    a = p["alpha"][rows]
    k_plus = np.hypot(p["kappa_plus"][rows], p["tau_plus"][rows])
    k_minus = np.hypot(p["kappa_minus"][rows], p["tau_minus"][rows])
    height = L * (a * p["tau_plus"][rows] / k_plus + (1 - a) * p["tau_minus"][rows] / k_minus)
    winding = L / (2 * np.pi) * (a * k_plus - (1 - a) * k_minus)
    print(f"z/L = {z}: {rows.size} mixed states, largest |Δz|/L = "
          f"{np.max(np.abs(height - p['z'][rows])) / L:.1e}, largest |Δn|/n0 = "
          f"{np.max(np.abs(winding - p['n'][rows])) / n0:.1e}")
    assert np.allclose(height, p["z"][rows], rtol=0, atol=1e-9 * L)
    assert np.allclose(winding, p["n"][rows], rtol=0, atol=1e-9 * n0)
