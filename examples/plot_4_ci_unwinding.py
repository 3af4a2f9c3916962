"""
The paper's protocol in 3D, from Python
=======================================

The whole experiment on the 3D FE rod through the Python API: ``cases/ci`` (the paper's
section and pitch on 3 coils, a 1×1×12 mesh of 27-node hexahedra, 5 475 dofs) stretched
to z/L = 0.82 and unwound from n0 = 3 to −3, then the Kirchhoff models of the same case
and the post-processing — what ``helixfem run cases/ci`` does, ~3 min of solve on 2
cores. The test suite runs this script as its end-to-end test
(``tests/test_unwind_ci.py``, which checks the run in more detail), and the
documentation's build reads that run back instead of solving it again.
"""

# %%
# Run, or read back a finished run
# --------------------------------
# ``helixfem.run`` meshes, solves, runs the Kirchhoff models and post-processes into a
# case directory; ``resume=True`` continues a run that was interrupted. A run that
# already finished (its ``results/summary.json`` is written last) is read back by
# ``helixfem.open_results`` without solving.
import os
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import helixfem

cases = Path(helixfem.__file__).resolve().parents[1] / "cases"  # the project's cases/
# the examples' working folder (the docs build and the tests set it)
directory = Path(os.environ.get("HELIXFEM_EXAMPLES_DIR", "helixfem-examples")) / "ci"

if (directory / "results" / "summary.json").exists():
    result = helixfem.open_results(directory)
else:
    result = helixfem.run(helixfem.load_case(cases / "ci"), directory, resume=True)

fe, rod, biphasic = result.history, result.rod, result.biphasic
print(f"{len(fe['n'])} stable FE states; events:")
for event in result.events:
    print(f"  {event['event']} ({event['event_kind']}) at n = {event['n']:.4f}")

# %%
# The loads of the three models
# -----------------------------
# T(n) and M(n) along the unwinding at z/L = 0.82 (the paper's Fig. 3): the 3D FE solid,
# the finite Kirchhoff rod of the same case and the biphasic model of an infinite rod.
# The FE and the rod snap into the mixed state (M jumps up) well after the biphasic
# boundary, and leave it well before the other one.
z = result.summary["z"]


def unwinding(table):
    """The rows of a model's table at the final height (the unwinding, not the stretch)."""
    return np.abs(np.asarray(table["z"], dtype=float) - z) <= 1e-6 * z


fig, (ax_t, ax_m) = plt.subplots(2, 1, figsize=(6, 5.5), sharex=True)
for table, style, label in ((biphasic, dict(color="0.6", lw=4, alpha=0.5), "biphasic"),
                            (rod, dict(color="C0", ls="--"), "Kirchhoff rod"),
                            (fe, dict(color="C3"), "3D FE")):
    rows = unwinding(table)
    ax_t.plot(table["n"][rows], table["tension"][rows], label=label, **style)
    ax_m.plot(table["n"][rows], table["torque"][rows], label=label, **style)
for event, marker in (("injection", "v"), ("absorption", "^")):
    i = np.flatnonzero(fe["event"] == event)
    ax_m.plot(fe["n"][i], fe["torque"][i], "k" + marker, label=f"FE {event}")
ax_t.set_ylabel("T (N)")
ax_m.set_ylabel("M (N·mm)")
ax_m.set_xlabel("n (turns)")
ax_m.invert_xaxis()  # the unwinding runs from n0 to −n0, as in the paper
ax_m.legend(fontsize=8, ncol=2)
ax_t.set_title("cases/ci: 3 coils at z/L = 0.82")
fig.tight_layout()

# %%
# Where the perversion is
# -----------------------
# α, the fraction of the rod with its natural handedness, and the perversion's position
# s/L: injected next to the turned top clamp, it travels down the rod.
rows = unwinding(fe)
fig, ax = plt.subplots(figsize=(6, 3))
ax.plot(fe["n"][rows], fe["alpha"][rows], "C3", label="α (FE)")
ax.plot(rod["n"][unwinding(rod)], rod["alpha"][unwinding(rod)], "C0--", label="α (rod)")
ax.plot(fe["n"][rows], fe["perversion"][rows], "k.", ms=3, label="perversion s/L (FE)")
ax.set(xlabel="n (turns)", ylim=(-0.05, 1.05))
ax.invert_xaxis()
ax.legend(fontsize=8)
fig.tight_layout()

# %%
# Checks
# ------
# The sequence (+) → (+/−) → (−) with exactly one injection and one absorption.
models = result.summary["models"]
assert models["fe"]["events"] == {"absorption": 1, "injection": 1}, models["fe"]["events"]
count = np.asarray(fe["perversions"], dtype=float)[rows]
assert count[0] == 0 and count[-1] == 0 and count.max() == 1
assert np.count_nonzero(np.diff((count > 0).astype(int))) == 2  # one run of mixed states

# %%
# The plateau torque against the biphasic model: within 5 %, the size of the coarse
# mesh's own error (M at the natural state is 2.6 % below the finest mesh's on the
# 1×1×12 mesh) plus the 3-coil rod's clamp layers; measured 2.0–2.5 %.
plateau, reference = models["fe"]["plateau_torque_mean"], models["biphasic"]["plateau_torque_mean"]
print(f"plateau: FE {plateau:.5f} N·mm, rod {models['rod']['plateau_torque_mean']:.5f}, "
      f"biphasic {reference:.5f} ({plateau / reference - 1:+.1%})")
assert abs(plateau / reference - 1) < 0.05

# %%
# The energy balance between the snaps, over the unwinding: the reported loads are the
# energy's derivatives, up to the trapezoidal rule on the follower's steps (measured
# 2.6e-4 to 4.7e-4 of the work; asserted 2e-3).
balance = models["fe"]["energy_balance_unwinding"]["relative"]
print(f"energy balance over the unwinding: {balance:.1e} of the work")
assert balance < 2e-3

# %%
# Every reported state is stable: the lowest eigenvalue of the free-free tangent is
# positive.
assert np.all(fe["min_eigenvalue"] > 0)
