"""
Rivlin's torsion of a straight rod
==================================

A straight neo-Hookean cylinder (``radius = 0`` in the case file) clamped at both ends
and twisted at fixed length by turning the top clamp: the production 3D model — mesher,
Q2/P1 elements, path follower with its stability check — run through the Python API,
against Rivlin's exact solution for the incompressible cylinder. The sections turn
rigidly, so the clamps are satisfied exactly, and with ψ the twist per unit length and
a the radius

    M = π μ ψ a⁴ / 2,    N = −π μ ψ² a⁴ / 4,    E = π μ ψ² a⁴ L / 4,

a torque linear in the twist, a compressive axial force (the Poynting effect) and the
stored energy.
"""

# %%
# The case
# --------
# A cylinder of radius a = 0.5 mm and length L = 2 mm (one "coil" of pitch 2 mm), on a
# mesh of 2×2 core elements, one ring and 4 elements along the axis; the top clamp is
# turned by 0.6 turn at fixed height (z/L = 1). Every key not given keeps its default
# (E = 5 MPa, ν = 0.5 with K = 2000 μ).
import math
import os
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import helixfem

# the examples' working folder (the docs build and the tests set it)
out = Path(os.environ.get("HELIXFEM_EXAMPLES_DIR", "helixfem-examples"))
out.mkdir(parents=True, exist_ok=True)
(out / "rivlin.toml").write_text("""
[geometry]
radius = 0.0      # a straight cylinder
pitch = 2.0       # its length L, mm (one coil)
thickness = 1.0   # its diameter 2a, mm
coils = 1.0
[mesh]
core_divisions = 2
ring_divisions = 1
elements_per_coil = 4
[protocol]
path = [[1.6, 1.0]]   # turn the top clamp from n = 1 to 1.6 at z/L = 1
max_step = 0.05
""", encoding="utf-8")

case = helixfem.load_case(out / "rivlin.toml")
result = helixfem.run(case, out / "rivlin", stages=("mesh", "solve"), overwrite=True,
                      progress=False)
h = result.history
print(f"{len(h['n'])} states, {int(np.sum(h['iterations']))} Newton iterations")

# %%
# Against the exact solution
# --------------------------
a = case.geometry.thickness / 2
length = case.geometry.length
mu = case.material.shear_modulus
psi = 2 * np.pi * (h["n"] - case.geometry.coils) / length  # twist per length, 1/mm
exact = {
    "torque": np.pi * mu * psi * a**4 / 2,
    "tension": -np.pi * mu * psi**2 * a**4 / 4,
    "energy": np.pi * mu * psi**2 * a**4 * length / 4,
}

fig, axes = plt.subplots(3, 1, figsize=(5, 6.5), sharex=True)
for ax, key, unit in zip(axes, ("torque", "tension", "energy"), ("N·mm", "N", "N·mm"),
                         strict=True):
    ax.plot(psi * a, exact[key], "k-", lw=1, label="Rivlin (exact)")
    ax.plot(psi * a, h[key], "C3o", ms=4, label="3D FE")
    ax.set_ylabel(f"{key} ({unit})")
axes[0].legend()
axes[-1].set_xlabel("ψa (twist per length × radius)")
fig.tight_layout()

# %%
# Checks
# ------
# Tolerance 1 %: on this mesh the O-grid's section is 8e-4 short in area and 1.6e-3 in
# polar moment, and K = 2000 μ instead of an incompressible solid contributes
# O(μ/K) = 5e-4 (the test suite measures ≤ 0.2 % in M and ≤ 0.4 % in N on a similar
# mesh). The natural state (ψ = 0) is left out of the relative comparison.
twisted = psi > 0
for key in ("torque", "tension", "energy"):
    error = np.max(np.abs(h[key][twisted] / exact[key][twisted] - 1))
    print(f"{key}: largest relative difference from Rivlin's {error:.2%}")
    assert error < 0.01, key

# The two mandrels balance: the free nodes carry no force, so the bottom clamp's loads
# are minus the top's to the Newton tolerance (1e-8 of the reaction scale).
assert np.allclose(h["torque_bottom"], -h["torque"], rtol=0, atol=1e-6 * np.abs(h["torque"]).max())
# The loads from the stress on the sections next to the clamp, an independent
# measurement of the same torque: within 2 % (the band integral's error on this mesh).
assert np.allclose(h["torque_traction"][twisted], h["torque"][twisted], rtol=0.02)
# Every state is stable (a short thick cylinder does not buckle at this twist).
assert np.all(h["min_eigenvalue"] > 0)
print(f"at ψa = {psi[-1] * a:.3f}: M = {h['torque'][-1]:.5f} N·mm "
      f"(exact {exact['torque'][-1]:.5f}), N = {h['tension'][-1]:.5f} N "
      f"(exact {exact['tension'][-1]:.5f})")
assert math.isclose(h["n"][-1], 1.6, rel_tol=1e-12)  # the follower landed on the waypoint
