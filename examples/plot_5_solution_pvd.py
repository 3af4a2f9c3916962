"""
Reading solution.pvd with pyvista
=================================

Every converged state of a 3D run is a VTU frame of the deformed rod, listed in
``results/solution.pvd`` (a ParaView time series). Each frame holds the reference mesh
with the point data ``displacement``, ``arclength`` and ``handedness`` (+1 natural, −1
inverted), and the state's n, z, M, T, E and α as field data (``docs/outputs.md``).
Here the ci run of the previous example is read back with pyvista, its state in the
middle of the plateau drawn coloured by handedness — the perversion is where red meets
blue — and the frame checked against the run's history and the clamps' kinematics.
"""

# %%
# Open the series
# ---------------
# The ci run of the previous example (run here if it is not there yet, ~4 min).
# pyvista's PVD reader lists the frames by their time value, which is the step.
import os
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pyvista as pv

import helixfem

cases = Path(helixfem.__file__).resolve().parents[1] / "cases"  # the project's cases/
# the examples' working folder (the docs build and the tests set it)
out = Path(os.environ.get("HELIXFEM_EXAMPLES_DIR", "helixfem-examples"))
directory = out / "ci"
if (directory / "results" / "summary.json").exists():
    result = helixfem.open_results(directory)
else:
    result = helixfem.run(helixfem.load_case(cases / "ci"), directory, resume=True)
history = result.history

reader = pv.get_reader(str(result.solution_pvd))
print(f"{len(reader.time_values)} frames, steps {reader.time_values[0]:g} … "
      f"{reader.time_values[-1]:g}")

# %%
# The state in the middle of the plateau
# --------------------------------------
# The mixed states are the rows with one perversion; the middle one's frame is read
# and its reference points moved by the displacement.
mixed = np.flatnonzero(np.asarray(history["perversions"], dtype=float) > 0)
row = mixed[len(mixed) // 2]
step = int(history["step"][row])
reader.set_active_time_value(float(step))
frame = reader.read()[0]  # the series' one block: an UnstructuredGrid of hex27 cells
print(f"step {step}: {frame.n_points} points, {frame.n_cells} cells, "
      f"point data {list(frame.point_data)}")
state = {name: float(frame.field_data[name][0]) for name in frame.field_data}
print(f"n = {state['n']:.4f}, M = {state['torque']:.5f} N·mm, α = {state['alpha']:.3f}")

rod = frame.warp_by_vector("displacement")
surface = rod.extract_surface(nonlinear_subdivision=2, algorithm="dataset_surface")
plotter = pv.Plotter(off_screen=True, window_size=(1200, 360))
plotter.set_background("white")
plotter.add_mesh(surface, scalars="handedness", cmap=["#2b59c3", "#9e9e9e", "#d1291f"],
                 clim=(-1, 1), smooth_shading=True, specular=0.3, show_scalar_bar=False)
plotter.add_text(f"cases/ci at n = {state['n']:.2f}, z/L = 0.82: natural handedness red, "
                 f"inverted blue", font_size=11, color="black")
# the helix axis z across the picture, seen slightly from above
length = float(history["z"][row])
plotter.camera.focal_point = (0.0, 0.0, 0.5 * length)
plotter.camera.position = (-0.5 * length, -1.3 * length, 0.5 * length)
plotter.camera.up = (-1.0, 0.0, 0.0)
plotter.camera.zoom(2.1)
plotter.show(screenshot=out / "ci-rod.png")

# %%
# The handedness along the rod
# ----------------------------
# ``handedness`` at the nodes against the arclength: the natural-handed run from the
# bottom clamp, the perversion, the inverted run, and the top clamp's natural-handed
# boundary layer.
s = np.asarray(frame.point_data["arclength"])
handedness = np.asarray(frame.point_data["handedness"])
stations = np.unique(s)
along = np.array([handedness[s == v][0] for v in stations])
L = stations[-1]
fig, ax = plt.subplots(figsize=(6, 2.2))
ax.step(stations / L, along, where="mid", color="k")
ax.axvline(history["perversion"][row], color="C1", ls="--", label="perversion (history.csv)")
ax.set(xlabel="s / L", ylabel="handedness", yticks=[-1, 0, 1])
ax.legend(fontsize=8, loc="lower left")
fig.tight_layout()

# %%
# Checks
# ------
# The frame's field data are the state the history recorded for that step (the same
# binary doubles).
for name in ("n", "z", "torque", "tension", "energy", "alpha"):
    assert np.isclose(state[name], history[name][row], rtol=1e-12, atol=0), name

# %%
# The clamps: the bottom face does not move, and the top face is the rigid motion of
# the top mandrel, x = Rz(φ)·X + (z − z0)·e_z with φ = 2π(n − n0), to round-off.
case = result.case
n0, z0 = case.geometry.coils, case.geometry.z0
X, u = np.asarray(frame.points), np.asarray(frame.point_data["displacement"])
bottom, top = s == 0.0, np.isclose(s, L, rtol=1e-12)
phi = 2 * np.pi * (state["n"] - n0)
Rz = np.array([[np.cos(phi), -np.sin(phi), 0.0], [np.sin(phi), np.cos(phi), 0.0],
               [0.0, 0.0, 1.0]])
assert np.abs(u[bottom]).max() == 0.0
assert np.allclose(X[top] + u[top], X[top] @ Rz.T + [0.0, 0.0, state["z"] - z0],
                   rtol=0, atol=1e-9)

# %%
# The handedness at the nodes against α and the perversion's position: α is the
# natural-handed fraction of the arclength and the perversion is where the handedness
# changes, both computed by the solver on its own stations along the centerline; the
# nodes see them to within one element along the rod.
element = L / (case.mesh.elements_per_coil * abs(n0))
natural = np.sum(np.diff(stations) * (along[1:] == 1)) / L
print(f"natural-handed fraction of the nodes' arclength {natural:.3f}, α {state['alpha']:.3f}")
assert abs(natural - state["alpha"]) <= element / L
changes = 0.5 * (stations[1:] + stations[:-1])[np.diff(along) != 0]
assert np.min(np.abs(changes - history["perversion"][row] * L)) <= element
assert set(np.unique(along)) == {-1, 1}  # a mixed state: both handednesses
