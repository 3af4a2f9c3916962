"""
The Kirchhoff rod unwinding through a perversion
================================================

The finite clamped Kirchhoff rod (a discrete elastic rod, :mod:`kirchhoff.rod`) on the
paper's protocol: stretched at its natural winding n0 to z/L = 0.82, then unwound to
−n0 by the same stability-aware path follower the 3D model uses. A short rod — the
paper's section and pitch on 6 coils, 16 elements per coil — so that it runs in
seconds; the checks are those the 3D run must pass too: (+) → (+/−) → (−) with one
injection and one absorption, the plateau against the biphasic model, and the energy
balance between the snaps.
"""

# %%
# Run the protocol
# ----------------
# A case is built from a dict (the keys of ``case.toml``; every other key keeps its
# default, the paper's rod). :func:`kirchhoff.rod.write_rod_results` follows the
# protocol and writes ``rod.csv`` and the ParaView series ``rod.pvd``.
import os
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pyvista as pv

from casemodel.case import case_from_dict
from kirchhoff.biphasic import BiphasicRod, equilibrium, profile
from kirchhoff.rod import write_rod_results
from postprocess.summary import model_summary
from postprocess.tables import read_table

# the examples' working folder (the docs build and the tests set it)
out = Path(os.environ.get("HELIXFEM_EXAMPLES_DIR", "helixfem-examples")) / "kirchhoff-rod"
out.mkdir(parents=True, exist_ok=True)

case = case_from_dict({
    "geometry": {"coils": 6.0},
    "rod": {"elements_per_coil": 16},
    "protocol": {"z_over_L": 0.82, "max_step": 0.02},
    "output": {"vtu_every": 10},
})
write_rod_results(case, out)
rod_table = read_table(out / "rod.csv")

geometry = case.geometry
L, n0 = geometry.length, geometry.coils
z = 0.82 * L
summary = model_summary(rod_table, z, n0)
print(f"{len(rod_table['n'])} states; events {summary['events']}")
print(f"injection at n = {summary['injection']['n']:.4f}, "
      f"absorption at n = {summary['absorption']['n']:.4f}")

# %%
# The loads against the biphasic model
# ------------------------------------
# The biphasic model of the same rod (an infinite rod: no clamps, no perversion) along
# the same unwinding. The finite rod needs more unwinding to inject its perversion —
# a snap, where M jumps — and absorbs it early, when the perversion is one coil from
# the bottom clamp.
biphasic_rod = BiphasicRod.from_case(case)
biphasic = profile(biphasic_rod, [(n0, z), (-n0, z)], step=0.01)
unwinding = np.abs(rod_table["z"] - z) <= 1e-9 * z

fig, (ax_t, ax_m) = plt.subplots(2, 1, figsize=(5.5, 5.5), sharex=True)
for ax, key in ((ax_t, "tension"), (ax_m, "torque")):
    ax.plot(biphasic["n"], biphasic[key], color="0.6", lw=3, alpha=0.6, label="biphasic")
    ax.plot(rod_table["n"][unwinding], rod_table[key][unwinding], "C3", label="Kirchhoff rod")
for event, marker in (("injection", "v"), ("absorption", "^")):
    i = np.flatnonzero(rod_table["event"] == event)
    ax_m.plot(rod_table["n"][i], rod_table["torque"][i], "k" + marker, label=event)
ax_t.set_ylabel("T (N)")
ax_m.set_ylabel("M (N·mm)")
ax_m.set_xlabel("n (turns)")
ax_m.invert_xaxis()  # the unwinding runs from n0 to −n0, as in the paper
ax_m.legend(fontsize=8)
ax_t.set_title(f"{n0:g} coils at z/L = 0.82")
fig.tight_layout()

# %%
# The rod in its mixed state
# --------------------------
# The frame nearest the middle of the plateau, drawn as a tube coloured by the local
# handedness: red the natural one, blue the inverted one.
frames = sorted(out.glob("rod_*.vtp"))
steps = np.array([int(f.stem.split("_")[1]) for f in frames])
mixed_steps = rod_table["step"][(rod_table["state"] == "mixed") & unwinding]
middle = mixed_steps[len(mixed_steps) // 2]
frame = frames[int(np.argmin(np.abs(steps - middle)))]
line = pv.read(frame)
tube = line.tube(radius=geometry.thickness / 2, n_sides=24)
plotter = pv.Plotter(off_screen=True, window_size=(900, 300))
plotter.add_mesh(tube, scalars="handedness", cmap=["#2b59c3", "#9e9e9e", "#d1291f"],
                 clim=(-1, 1), show_scalar_bar=False, smooth_shading=True)
plotter.set_background("white")
# seen from the side, the helix axis horizontal (+z to the right)
plotter.camera_position = [(0.0, -10 * z, 0.5 * z), (0.0, 0.0, 0.5 * z), (-1.0, 0.0, 0.0)]
plotter.enable_parallel_projection()
plotter.camera.parallel_scale = 0.55 * max(2 * geometry.radius + geometry.thickness, z / 3)
plotter.add_text(f"n = {line.field_data['n'][0]:.2f}, alpha = {line.field_data['alpha'][0]:.2f}",
                 font_size=10, color="black")
plotter.show()

# %%
# Checks
# ------
# The sequence: (+), then one run of mixed states, then (−), with exactly one
# injection and one absorption, the injection a snap that releases energy.
states = [str(s) for s in rod_table["state"][unwinding]]
runs = [s for i, s in enumerate(states) if i == 0 or s != states[i - 1]]
assert runs == ["+", "mixed", "-"], runs
assert summary["events"] == {"absorption": 1, "injection": 1}
assert summary["injection"]["energy_released"] > 0.01  # N·mm
# The perversion enters at the turned top clamp and travels down.
travel = summary["perversion_travel"]
assert travel["start"] > 0.6 and travel["end"] < 0.3

# %%
# The plateau against the biphasic model at n = 0: within 5 %. Six coils leave
# boundary layers of ~0.4 coil at each clamp; measured 2.9 %.
plateau = summary["plateau_torque_mean"]
at_zero = equilibrium(biphasic_rod, 0.0, z).torque
print(f"plateau {plateau:.5f} N·mm, biphasic at n = 0 {at_zero:.5f} N·mm "
      f"({plateau / at_zero - 1:+.1%})")
assert abs(plateau / at_zero - 1) < 0.05

# %%
# The energy balance: between the snaps the energy change equals the mandrels' work
# ∫(2πM dn + T dz), per snap-free stretch of the unwinding, relative to that
# stretch's work. What is left is the trapezoidal rule's error on steps of up to
# 0.05 turn (kirchhoff.rod_output.ROD_STEP_TURNS) where M(n) bends next to the snaps:
# measured 6.4e-5, asserted 5e-4.
balance = summary["energy_balance_unwinding"]
print(f"energy balance over the unwinding: {balance['relative']:.1e} of the work")
assert balance["relative"] < 5e-4
