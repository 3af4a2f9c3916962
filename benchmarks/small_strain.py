"""Small-strain stiffnesses of the clamped helix at its natural state: FE against the
pure (+) state of the biphasic model (issue 4).

dT/dz (N/mm) and dM/dn (N·mm per turn) of the FE rod come from its linearised response
at u = 0: the clamp increment of a lift δz (or a turn δn) of the top mandrel, the free
dofs from H_ff δu_f = −H_fc δu_c, the reactions H δu at the top clamp. The biphasic
values are centred differences of the (+) state: stretching at n = n0 and winding up
(n > n0) at z = z0 both stay in the pure (+) state. The clamps (which forbid the end
sections to rotate about their tangent and normal) and the thickness (d/R0 ≈ 0.44) make
the two differ.

    python benchmarks/small_strain.py [core_divisions ring_divisions elements_per_coil]
"""

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from casemodel.case import MeshSpec, default_case  # noqa: E402
from kirchhoff.biphasic import BiphasicRod, equilibrium  # noqa: E402
from mesh.helix import build_rod_mesh  # noqa: E402
from solver.hyperelastic import FERod  # noqa: E402
from solver.linear import factorize  # noqa: E402
from solver.newton import FreeBlocks  # noqa: E402


def fe_stiffness(case, spec):
    g = case.geometry
    t0 = time.perf_counter()
    model = FERod(build_rod_mesh(g, spec), g, case.material)
    x0 = model.natural_state()
    h = model.hessian(x0)
    blocks = FreeBlocks(model.n_dofs, model.clamped)
    h_ff, h_fc = blocks.split(h)
    factor = factorize(h_ff)
    order = np.argsort(model.clamped, kind="stable")
    out = {}
    for name, (dn, dz) in {"dM/dn": (1e-6, 0.0), "dT/dz": (0.0, 1e-6)}.items():
        du = np.zeros(model.n_dofs)
        dc = (model.clamp_values(g.coils + dn, g.z0 + dz) - model.clamp_values(g.coils, g.z0))
        du[blocks.clamped] = dc[order]
        du[blocks.free] = -factor.solve(h_fc @ du[blocks.clamped])
        loads = model.loads(du, h @ du)
        out[name] = loads.torque / dn if dn else loads.tension / dz
        out[name + " bottom"] = -(loads.torque_bottom / dn if dn else loads.tension_bottom / dz)
    return out, model.n_dofs, time.perf_counter() - t0


def biphasic_stiffness(case):
    rod = BiphasicRod.from_case(case)
    g = case.geometry
    h = 1e-4
    m = [equilibrium(rod, g.coils + s, g.z0).torque for s in (h, 2 * h)]
    t = [equilibrium(rod, g.coils, g.z0 + s).tension for s in (h, 2 * h)]
    # one-sided second-order differences: the (−) side of n0 is already mixed
    return {"dM/dn": (4 * m[0] - m[1]) / (2 * h), "dT/dz": (4 * t[0] - t[1]) / (2 * h)}


def main():
    case = default_case()
    specs = [MeshSpec(core_divisions=1, ring_divisions=1, elements_per_coil=12),
             MeshSpec(core_divisions=1, ring_divisions=1, elements_per_coil=24),
             MeshSpec()]
    if len(sys.argv) == 4:
        c, r, e = map(int, sys.argv[1:])
        specs = [MeshSpec(core_divisions=c, ring_divisions=r, elements_per_coil=e)]
    bi = biphasic_stiffness(case)
    print(f"paper's rod at its natural state: biphasic (+) dM/dn = {bi['dM/dn']:.6g} N·mm/turn,"
          f" dT/dz = {bi['dT/dz']:.6g} N/mm")
    for spec in specs:
        fe, dofs, wall = fe_stiffness(case, spec)
        print(f"FE core {spec.core_divisions} ring {spec.ring_divisions} "
              f"{spec.elements_per_coil}/coil ({dofs} dofs, {wall:.1f} s): "
              f"dM/dn = {fe['dM/dn']:.6g} ({100 * (fe['dM/dn'] / bi['dM/dn'] - 1):+.2f} %), "
              f"dT/dz = {fe['dT/dz']:.6g} ({100 * (fe['dT/dz'] / bi['dT/dz'] - 1):+.2f} %); "
              f"bottom mandrel: {fe['dM/dn bottom']:.6g}, {fe['dT/dz bottom']:.6g}")


if __name__ == "__main__":
    main()
