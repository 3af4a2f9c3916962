"""Clamp loads from the stress against the nodal reactions under mesh refinement (issue 7).

For each mesh the rod is stretched at n = n0 from its natural state to z = 0.82 L
(fixed steps in z/L, the linearised response as predictor, Newton, steps halved on
failure; no stability check: the stretch is stable), and at the first step and at
(n0, 0.82 L) it prints the reactions (FERod.loads), the band integral of the stress that
history.csv records as torque_traction / tension_traction (solver.tractions) and the
pointwise face integral ∫ P·N dA (solver.face_traction), with their relative
differences from the reactions.

    python benchmarks/tractions.py [--fig3] [--only ci|fig3] [--states DIR]

Meshes: the ci rod (3 coils of the paper's section and pitch, order 2) with
elements_per_coil 8, 12, 18 and core/ring divisions 1/1 and 2/2; with --fig3 also the
paper's rod (9.5 coils) at the default mesh of cases/fig3 (order 2, core 2, ring 1, 24
per coil; 78 k dofs, about 30 min here). --states DIR keeps each mesh's solved states in
DIR/NAME.npz and reuses them on the next call (the tables then take seconds).
"""

import argparse
import json
import sys
import time
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from casemodel.case import case_from_dict  # noqa: E402
from mesh.helix import build_rod_mesh  # noqa: E402
from solver.hyperelastic import FERod  # noqa: E402
from solver.linear import factorize  # noqa: E402
from solver.newton import FreeBlocks, NewtonControls, newton_solve, set_clamps  # noqa: E402
from solver.tractions import clamp_traction_loads  # noqa: E402

Z_OVER_L = 0.82
CI_MESHES = [(8, 1, 1), (12, 1, 1), (18, 1, 1), (8, 2, 2), (12, 2, 2), (18, 2, 2)]


def _case(name: str, mesh: dict):
    raw = tomllib.loads((ROOT / "cases" / name / "case.toml").read_text())
    raw.setdefault("mesh", {}).update(mesh)
    return case_from_dict(raw)


def stretch(model, case, z_over_l: float, dz: float = 0.02, say=print):
    """States (x, z) along the stretch at n = n0 to z_over_l·L: the first and the last."""
    g = case.geometry
    blocks = FreeBlocks(model.n_dofs, model.clamped)
    f, c = blocks.free, blocks.clamped
    controls = NewtonControls(tolerance=case.solver.tolerance, max_iterations=12)
    x, zl = model.natural_state(), g.z0 / g.length
    kept, h, t0 = [], dz, time.perf_counter()
    while zl < z_over_l - 1e-12:
        z_new = min(zl + h, z_over_l)
        _, grad, hess = model.energy_gradient_hessian(x)
        h_ff, h_fc = blocks.split(hess)
        y = set_clamps(model, x, g.coils, z_new * g.length)
        # predictor: the linearised response to the clamp increment
        y[f] = x[f] - np.asarray(factorize(h_ff).solve(grad[f] + h_fc @ (y[c] - x[c])))
        res = newton_solve(model, y, controls, "auto", blocks)
        if not res.converged:
            h *= 0.5
            if h < 1e-4:
                raise RuntimeError(f"stretch stuck at z/L = {zl:.4f}")
            continue
        x, zl = res.x, z_new
        if not kept or zl >= z_over_l - 1e-12:
            kept.append((x.copy(), zl * g.length))
        if res.iterations <= 5:
            h = min(1.5 * h, 4 * dz)
        say(f"\r  z/L = {zl:.4f}, {time.perf_counter() - t0:.0f} s", end="", flush=True)
    say("")
    return kept


def rows_for(name: str, case, states_dir: Path | None):
    g = case.geometry
    t0 = time.perf_counter()
    rod_mesh = build_rod_mesh(g, case.mesh)
    model = FERod(rod_mesh, g, case.material, case.solver.quadrature_order)
    store = states_dir / f"{name}.npz" if states_dir else None
    if store is not None and store.exists():
        data = np.load(store)
        states = list(zip(data["x"], data["z"], strict=True))
    else:
        states = stretch(model, case, Z_OVER_L)
        if store is not None:
            store.parent.mkdir(parents=True, exist_ok=True)
            np.savez(store, x=np.array([s[0] for s in states]),
                     z=np.array([s[1] for s in states]))
    out = []
    for x, z in states:
        loads = model.loads(x, model.gradient(x))
        tr = clamp_traction_loads(model, x)
        out.append({"mesh": name, "dofs": model.n_dofs, "z_over_L": z / g.length,
                    "M": loads.torque, "T": loads.tension,
                    "M_band": tr["torque_traction"], "T_band": tr["tension_traction"],
                    "M_face": tr["torque_face"], "T_face": tr["tension_face"],
                    "seconds": time.perf_counter() - t0})
    return out


def print_table(rows):
    rel = lambda a, b: (a - b) / abs(b)  # noqa: E731
    head = (f"{'mesh':>22} {'dofs':>6} {'z/L':>6} {'M react':>11} {'M band':>11} "
            f"{'dM band':>8} {'dM face':>8} {'T react':>10} {'T band':>10} {'dT band':>9} "
            f"{'dT face':>8}")
    print(head)
    for r in rows:
        print(f"{r['mesh']:>22} {r['dofs']:6d} {r['z_over_L']:6.3f} {r['M']:11.5g} "
              f"{r['M_band']:11.5g} {100 * rel(r['M_band'], r['M']):+7.2f}% "
              f"{100 * rel(r['M_face'], r['M']):+7.1f}% {r['T']:10.5g} {r['T_band']:10.5g} "
              f"{100 * rel(r['T_band'], r['T']):+8.3f}% {100 * rel(r['T_face'], r['T']):+7.1f}%")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--fig3", action="store_true", help="also the fig3 default mesh")
    parser.add_argument("--only", choices=["ci", "fig3"], help="only one family")
    parser.add_argument("--states", type=Path, help="folder to keep/reuse solved states")
    args = parser.parse_args(argv)
    meshes = []
    if args.only != "fig3":
        meshes += [(f"ci e{e} c{c} r{r}", "ci", {"elements_per_coil": e, "core_divisions": c,
                                                  "ring_divisions": r}) for e, c, r in CI_MESHES]
    if args.fig3 or args.only == "fig3":
        meshes.append(("fig3 default e24 c2 r1", "fig3", {}))
    rows = []
    for name, case_name, mesh in meshes:
        print(f"{name}: {json.dumps(mesh)}", flush=True)
        rows += rows_for(name.replace(" ", "_"), _case(case_name, mesh), args.states)
    print("\nfirst stretch step (linear regime) and (n0, 0.82 L); d = (x − reaction)/|reaction|")
    print_table(sorted(rows, key=lambda r: (r["z_over_L"] > 0.5, r["dofs"])))


if __name__ == "__main__":
    main()
