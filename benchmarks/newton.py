"""Timings and a mesh-convergence study of the 3D FE rod (issue 4). Prints figures only.

    python benchmarks/newton.py assembly [--rounds 5] [--felupe-rounds 3]
        Energy, gradient, tangent per call: the numpy reference kernel, the compiled one
        (1, 2 threads), FElupe; the kernel's compile time; one Newton iteration old/new.
    python benchmarks/newton.py linear        # one factorise+solve per sparse solver
    python benchmarks/newton.py buffers [--rounds 10]
        A fresh array of the tangent's size against a reused one (numpy's huge pages on
        and off), then the tangent (into the free blocks) and its PARDISO factorisation
        with and without solver.buffers' pools, interleaved, three results held.
    python benchmarks/newton.py floor         # Newton's residual floor at K = 5000 μ
    python benchmarks/newton.py convergence   # M, T at (n0, 0.82 L) on 3+ meshes
    python benchmarks/newton.py creep CASE_DIR CHECKPOINT [--angle 1e-3] [--modes 4]
        Newton from a converged state of a run whose free nodes are turned rigidly about
        the helix axis by --angle rad (clamps kept): the residual per iteration, each
        step's components along the lowest eigenvectors of H_ff at the state, and the
        rest, with the exact tangent throughout.
    python benchmarks/newton.py variants CASE_DIR CHECKPOINT [--steps 10]
        The path followed for --steps converged steps from a run's checkpoint, with and
        without the section rotations.

All on the paper's rod (casemodel.case.default_case()) at the MeshSpec defaults unless
stated. Wall-clock figures depend on the load of the (shared) machine: the load
average is printed with them.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from casemodel.case import MeshSpec, default_case  # noqa: E402
from mesh.helix import build_rod_mesh  # noqa: E402
from solver.hyperelastic import FERod  # noqa: E402
from solver.model import free_dofs  # noqa: E402


def _load() -> str:
    return "load average {:.2f} {:.2f} {:.2f}".format(*os.getloadavg())


def paper_rod(spec: MeshSpec | None = None):
    case = default_case()
    spec = spec or case.mesh
    t = time.perf_counter()
    mesh = build_rod_mesh(case.geometry, spec)
    t_mesh = time.perf_counter() - t
    t = time.perf_counter()
    rod = FERod(mesh, case.geometry, case.material)
    t_setup = time.perf_counter() - t
    return case, rod, t_mesh, t_setup


def _skfem_to_vtk27() -> np.ndarray:
    """perm with felupe_cells = skfem_cells[:, perm], by matching reference coordinates."""
    import felupe
    import skfem

    sk = 2.0 * skfem.ElementHex2.doflocs - 1.0
    fe = felupe.TriQuadraticHexahedron().points
    return np.array([int(np.flatnonzero(np.all(np.isclose(sk, p), axis=1))[0]) for p in fe])


def _median_interleaved(calls: dict, rounds: dict) -> dict:
    """Median wall and CPU seconds (this process, all its threads) of each call: one
    warm-up round, then ``rounds[name]`` rounds in which every call still due runs once,
    in turn (A B C A B C …), so that a drift of the shared machine's load reaches all of
    them alike. CPU seconds barely depend on that load for a single-threaded call."""
    times = {name: [] for name in calls}
    for r in range(max(rounds.values()) + 1):
        for name, fn in calls.items():
            if r > rounds[name]:
                continue
            t, c = time.perf_counter(), time.process_time()
            fn()
            if r > 0:  # round 0 is the warm-up
                times[name].append((time.perf_counter() - t, time.process_time() - c))
    return {name: tuple(np.median(np.array(v), axis=0)) for name, v in times.items()}


_COMPILE_PROBE = """
import json, time
import numpy as np
from casemodel.case import Geometry, Material, MeshSpec
from mesh.helix import build_rod_mesh
from solver.hyperelastic import FERod
g = Geometry(radius=2.0, pitch=3.0, thickness=1.0, coils=1.0)
mesh = build_rod_mesh(g, MeshSpec(core_divisions=1, ring_divisions=1, elements_per_coil=6))
t = time.perf_counter(); rod = FERod(mesh, g, Material()); setup = time.perf_counter() - t
u = 1e-3 * np.ones(rod.n_dofs)
t = time.perf_counter(); rod.hessian(u); first = time.perf_counter() - t
t = time.perf_counter(); rod.hessian(2 * u); second = time.perf_counter() - t
print(json.dumps({"setup": setup, "first": first, "second": second}))
"""


def _compile_seconds() -> list[dict]:
    """The kernel's first call in a new process with an empty numba cache (compiled),
    then in another process with that cache (loaded), on a 30-element rod: FERod's
    setup (it colours the elements with a compiled function), the first tangent, a
    second one."""
    import json
    import subprocess
    import tempfile

    root = Path(__file__).resolve().parents[1]
    out = []
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache, "PYTHONPATH": str(root)}
        for _ in range(2):
            run = subprocess.run([sys.executable, "-c", _COMPILE_PROBE], env=env, cwd=root,
                                 capture_output=True, text=True, check=True)
            out.append(json.loads(run.stdout.splitlines()[-1]))
    return out


def _felupe_calls(rod, u):
    """FElupe's energy, gradient and gradient+tangent of its displacement NeoHooke on
    the same mesh, quadrature and u (its serial and its parallel=True assembly), or {}
    without FElupe."""
    try:
        import felupe as fe
    except ImportError:
        return {}, None
    perm = _skfem_to_vtk27()
    mesh = fe.Mesh(rod.reference.copy(), rod.rod_mesh.cells[:, perm].copy(), "hexahedron27")
    region = fe.RegionTriQuadraticHexahedron(mesh)
    field = fe.FieldContainer([fe.Field(region, dim=3)])
    umat = fe.NeoHooke(mu=rod.law.shear_modulus, bulk=rod.law.bulk_modulus)
    solid = fe.SolidBody(umat, field)
    field[0].values[:] = u.reshape(-1, 3)

    def energy():
        F = field.extract()
        return float((umat.function(F)[0] * region.dV).sum())

    def tangent(parallel):
        solid.assemble.vector(field, parallel=parallel)
        return solid.assemble.matrix(field, parallel=parallel)

    calls = {}
    for name, parallel in (("FElupe", False), ("FElupe parallel", True)):
        calls[name] = {"energy": energy,
                       "gradient": lambda p=parallel: solid.assemble.vector(field, parallel=p),
                       "tangent": lambda p=parallel: tangent(p)}
    label = (f"FElupe {fe.__version__} NeoHooke (displacement-based, "
             f"{region.quadrature.npoints} points)")
    return calls, (label, fe, field)


def _newton_state(rod, case):
    """The linearised response of the natural state to z0 → z0 + 1 mm (as bench_linear):
    a stretched state whose free-free tangent is positive definite."""
    import scipy.sparse.linalg as spla

    f = free_dofs(rod)
    x = rod.natural_state()
    _, grad, H = rod.energy_gradient_hessian(x)
    dc = rod.clamp_values(case.geometry.coils, case.geometry.z0 + 1.0)
    cl = rod.clamped
    x[f] = spla.splu(H[f][:, f].tocsc()).solve(-(grad[f] + H[f][:, cl] @ dc))
    x[cl] = dc
    return x


def _newton_iteration(rod, blocks, solver, x) -> dict:
    """One Newton iteration's linear algebra at x, seconds per part: the tangent pass
    (energy, gradient, tangent), the free-free split, the factorisation, the solve."""
    seconds = {}
    t = time.perf_counter()
    _, g, h = rod.energy_gradient_hessian(x)
    seconds["tangent"] = time.perf_counter() - t
    t = time.perf_counter()
    h_ff, _ = blocks.split(h)
    seconds["split"] = time.perf_counter() - t
    t = time.perf_counter()
    factor = solver.factorize(h_ff)
    seconds["factorise"] = time.perf_counter() - t
    t = time.perf_counter()
    factor.solve(-g[blocks.free])
    seconds["solve"] = time.perf_counter() - t
    seconds["iteration"] = sum(seconds.values())
    return seconds


def bench_assembly(args):
    """The numpy reference kernel, the compiled one (1 and 2 threads) and FElupe on the
    paper's rod: seconds per energy, gradient, tangent (medians, interleaved); then a
    whole Newton iteration with the old and the new kernel, alternately."""
    from solver.linear import DirectSolver
    from solver.newton import FreeBlocks

    print(f"[{_load()}]")
    probe = _compile_seconds()
    print("compiled kernel, a new process with an empty numba cache: FERod setup "
          f"{probe[0]['setup']:.1f} s, first tangent {probe[0]['first']:.1f} s "
          f"(compilation), second {probe[0]['second']:.3f} s; the next process, with that "
          f"cache: setup {probe[1]['setup']:.2f} s, first tangent {probe[1]['first']:.2f} s"
          f"  [{_load()}]")
    case, rod, t_mesh, t_setup = paper_rod()
    a = rod.assembly
    print(f"paper rod, MeshSpec defaults: {a.n_elements} hex27, {rod.n_dofs} dofs, "
          f"{a.n_quadrature} Gauss points per element, {a.nnz} nonzeros, "
          f"{a.colour_ptr.size - 1} element colours of {np.diff(a.colour_ptr).min()}–"
          f"{np.diff(a.colour_ptr).max()} elements")
    print(f"mesh {t_mesh:.2f} s, FERod setup (basis, pattern, colours) {t_setup:.2f} s  "
          f"[{_load()}]")
    mesh, g, m = rod.rod_mesh, case.geometry, case.material
    # tangent='exact': one pass per tangent ('auto' adds an energy pass, and a gradient
    # pass where a pressure is large, to choose between the tangents)
    rods = {"numpy, 1 thread": FERod(mesh, g, m, tangent="exact", kernel="numpy", threads=1),
            "numpy, 2 threads": FERod(mesh, g, m, tangent="exact", kernel="numpy", threads=2),
            "numba, 1 thread": FERod(mesh, g, m, tangent="exact", threads=1),
            "numba, 2 threads": FERod(mesh, g, m, tangent="exact", threads=2)}
    u = 1e-3 * np.random.default_rng(0).standard_normal(rod.n_dofs)
    k = iter(range(10**6))

    def fresh():  # a new x each call, so the model's cache never answers
        return u + next(k) * 1e-12

    calls = {}
    for name, r in rods.items():
        calls[name] = {"energy": lambda r=r: r.energy(fresh()),
                       "gradient": lambda r=r: r.energy_gradient(fresh()),
                       "tangent": lambda r=r: r.energy_gradient_hessian(fresh())}
    felupe, felupe_info = _felupe_calls(rod, u)
    calls.update(felupe)
    flat = {(name, what): fn for name, c in calls.items() for what, fn in c.items()}
    rounds = {key: args.felupe_rounds if key[0].startswith("FElupe") else args.rounds
              for key in flat}
    print(f"per call, wall s, median of {args.rounds} interleaved rounds after a warm-up "
          f"({args.felupe_rounds} for FElupe)  [{_load()}]")
    medians = _median_interleaved(flat, rounds)
    print(f"{'wall s (CPU s)':22s} {'energy':>15s} {'+gradient':>15s} {'+tangent':>15s}")
    for name in calls:
        print(f"{name:22s} " + " ".join(
            f"{medians[(name, w)][0]:7.3f} ({medians[(name, w)][1]:5.3f})"
            for w in ("energy", "gradient", "tangent")))
    print(f"  [{_load()}]")
    if felupe_info is not None:
        print(f"({felupe_info[0]}: its gradient column is its assemble.vector, its tangent "
              f"assemble.vector + assemble.matrix)")
    best = medians[("numba, 2 threads", "tangent")][0]
    for name in calls:
        if name != "numba, 2 threads":
            print(f"tangent, wall: {name} / numba, 2 threads = "
                  f"{medians[(name, 'tangent')][0] / best:.2f}")

    # a whole Newton iteration, old (numpy kernel on 2 threads, as [solver] threads = 0
    # gave on this machine) and new (numba, 2 threads), alternately on one state
    new, old = rods["numba, 2 threads"], rods["numpy, 2 threads"]
    x0 = _newton_state(new, case)
    blocks = FreeBlocks(new.n_dofs, new.clamped)
    solvers = {"old": DirectSolver("auto"), "new": DirectSolver("auto")}
    models = {"old": old, "new": new}
    parts = {"old": [], "new": []}
    for r in range(args.rounds + 1):
        for name in ("old", "new"):
            sec = _newton_iteration(models[name], blocks, solvers[name],
                                    x0 + next(k) * 1e-12)
            if r > 0:
                parts[name].append(sec)
    print(f"one Newton iteration at a stretched state (linearised z0 + 1 mm), wall s, median "
          f"of {args.rounds} alternating rounds after a warm-up (PARDISO: "
          f"{solvers['new'].counts})  [{_load()}]")
    keys = ("tangent", "split", "factorise", "solve", "iteration")
    print(f"{'':22s} " + " ".join(f"{key:>9s}" for key in keys))
    med = {name: {key: float(np.median([p[key] for p in parts[name]])) for key in keys}
           for name in parts}
    for name, label in (("old", "numpy, 2 threads"), ("new", "numba, 2 threads")):
        print(f"{label:22s} " + " ".join(f"{med[name][key]:9.3f}" for key in keys))
    print(f"{'old / new':22s} " + " ".join(f"{med['old'][key] / med['new'][key]:9.2f}"
                                           for key in keys))

    if felupe_info is not None:
        # cross-check the assembly: with K = 0 both are the same isochoric neo-Hookean
        _, fe, field = felupe_info
        iso = new.with_bulk_modulus(0.0)
        k_iso = iso.hessian(u)
        solid0 = fe.SolidBody(fe.NeoHooke(mu=rod.law.shear_modulus), field)
        k_fe = solid0.assemble.matrix(field).tocsr()
        g_fe = np.asarray(solid0.assemble.vector(field).todense()).ravel()
        dk = abs(k_iso - k_fe).max() / abs(k_fe).max()
        dg = np.abs(iso.gradient(u) - g_fe).max() / np.abs(g_fe).max()
        print(f"isochoric part vs FElupe on the same mesh and u: max|ΔK|/max|K| = {dk:.2e}, "
              f"max|Δg|/max|g| = {dg:.2e}")


def _solvers():
    import scipy.sparse.linalg as spla

    out = {}

    def superlu(perm, symmetric):
        opts = dict(permc_spec=perm)
        if symmetric:
            opts.update(diag_pivot_thresh=0.1, options=dict(SymmetricMode=True))
        return lambda a: spla.splu(a.tocsc(), **opts).solve

    out["superlu COLAMD"] = superlu("COLAMD", False)
    out["superlu MMD_AT_PLUS_A symmetric mode"] = superlu("MMD_AT_PLUS_A", True)
    try:
        import pypardiso

        # as solver/linear.py: without this each PyPardisoSolver() searches for MKL (6 s)
        os.environ.setdefault("PYPARDISO_MKL_RT", pypardiso.ps.libmkl._name)

        def pardiso(mtype):
            def make(a):
                s = pypardiso.PyPardisoSolver()
                s.set_matrix_type(mtype)
                m = sp.triu(a, format="csr") if mtype == -2 else sp.csr_matrix(a)
                m.sort_indices()
                s.factorize(m)
                return lambda b: s.solve(m, b)
            return make

        out["pardiso mtype 11 (nonsymmetric)"] = pardiso(11)
        out["pardiso mtype -2 (symmetric indefinite)"] = pardiso(-2)
    except ImportError:
        print("pypardiso not installed")
    try:
        from sksparse.cholmod import cholesky

        # LLᵀ needs a positive definite matrix (a stable state); LDLᵀ without pivoting
        # runs on indefinite ones but is only safe when no pivot is small
        out["cholmod supernodal LLt"] = lambda a: cholesky(a.tocsc())
        out["cholmod simplicial LDLt"] = lambda a: cholesky(a.tocsc(), mode="simplicial")
    except ImportError:
        print("scikit-sparse (CHOLMOD) not installed")
    return out


def bench_linear(args):
    case, rod, *_ = paper_rod()
    f = free_dofs(rod)
    # the tangent of a stretched state: the linearised response to z: z0 → z0 + 1 mm
    x = rod.natural_state()
    g = case.geometry
    cl = rod.clamped
    _, grad, H = rod.energy_gradient_hessian(x)
    dc = rod.clamp_values(g.coils, g.z0 + 1.0)
    import scipy.sparse.linalg as spla

    x[f] = spla.splu(H[f][:, f].tocsc()).solve(-(grad[f] + H[f][:, cl] @ dc))
    x[cl] = dc
    _, grad, H = rod.energy_gradient_hessian(x)
    A = H[f][:, f].tocsr()
    b = -grad[f]
    print(f"free-free tangent: {A.shape[0]} dofs, {A.nnz} nonzeros  [{_load()}]")
    for name, make in _solvers().items():
        try:
            t = time.perf_counter()
            solve = make(A)
            t_fact = time.perf_counter() - t
            t = time.perf_counter()
            y = solve(b)
            t_solve = time.perf_counter() - t
            res = np.linalg.norm(A @ y - b) / np.linalg.norm(b)
            print(f"{name:42s} factorise {t_fact:6.2f} s, solve {t_solve:5.2f} s, "
                  f"relative residual {res:.1e}  [{_load()}]")
        except Exception as exc:  # a solver that fails is a figure too
            print(f"{name:42s} failed: {type(exc).__name__}: {exc}")
    # what the path follower does: one pattern, thousands of factorisations of new values
    from solver.linear import DirectSolver, pardiso_available

    if pardiso_available():
        solver = DirectSolver("pardiso")
        t = time.perf_counter()
        solver.factorize(A)
        t_first = time.perf_counter() - t
        again = A + 1e-6 * sp.identity(A.shape[0], format="csr")  # new values, same pattern
        t = time.perf_counter()
        factor = solver.factorize(again)
        t_again = time.perf_counter() - t
        t = time.perf_counter()
        y = factor.solve(b)
        t_solve = time.perf_counter() - t
        res = np.linalg.norm(again @ y - b) / np.linalg.norm(b)
        print(f"{'DirectSolver pardiso LDLt (solver/linear.py)':42s} first {t_first:6.2f} s, "
              f"again (analysis kept) {t_again:5.2f} s, solve {t_solve:5.2f} s, "
              f"relative residual {res:.1e}, {factor.method}  [{_load()}]")


def _solve_by_path(rod, g, target, args):
    """The stretch (n0, z0) → target by the path follower, stability off; the state."""
    from solver.newton import NewtonControls
    from solver.path import PathControls, follow_path

    controls = PathControls(initial_step=args.step, max_step=args.step, min_step=1e-5,
                            n_scale=abs(g.coils), z_scale=g.length,
                            length_scale=max(g.radius, g.thickness),
                            predictor=args.predictor,
                            newton=NewtonControls(tolerance=1e-8, max_iterations=25))
    t = time.perf_counter()

    def progress(rec, t0=t):
        if args.verbose:
            print(f"  step {rec.step}: z/L {rec.z / g.length:.4f}, {rec.iterations} "
                  f"iterations, T {rec.loads.tension:.5g} N, "
                  f"{time.perf_counter() - t0:.0f} s", flush=True)

    res = follow_path(rod, [(g.coils, g.z0), target], controls, stability=False,
                      linear_solver=args.linear_solver, keep_states=False,
                      progress=progress)
    its = sum(r.iterations for r in res.records)
    return res.last.x, f"path: {len(res.records)} states, {its} Newton iterations"


def _solve_from(rod, x0, target, args):
    """Newton at the target from x0 (clamps reset to the target's values), or None."""
    from solver.newton import NewtonControls, newton_solve, set_clamps

    out = newton_solve(rod, set_clamps(rod, x0, *target),
                       NewtonControls(tolerance=1e-8, max_iterations=40),
                       linear_solver=args.linear_solver)
    if not out.converged:
        print(f"  Newton from the transferred state failed ({out.reason}, residuals "
              + " ".join(f"{r:.1e}" for r in out.residuals[-4:]) + ")", flush=True)
        return None, ""
    return out.x, (f"Newton from the transferred state: {out.iterations} iterations, "
                   f"{out.backtracks} halvings, residual {out.residuals[0]:.2e} → "
                   f"{out.residuals[-1]:.2e} N")


def bench_convergence(args):
    """M and T at (n0, z/L) on a list of meshes. The first mesh is solved by the path
    follower (or starts from ``--start``, a checkpoint.npz at the target on that mesh);
    with ``--transfer`` each later mesh starts Newton at the target from a solved
    mesh's state carried over by mesh.transfer (the finest with the same elements per
    coil, else the finest) (in the rod's (s, u, v) coordinates),
    and falls back to the path when Newton fails. A transferred start finds the same
    equilibrium branch as the path: the stretched (+) helix has no other stable state
    nearby, and the loads of the mesh where both were run are printed for comparison."""
    from mesh.transfer import transfer_nodal_field
    from solver.tractions import clamp_traction_loads

    case = default_case()
    g = case.geometry
    target = (g.coils, args.z_over_L * g.length)
    specs = [MeshSpec(core_divisions=c, ring_divisions=r, elements_per_coil=e)
             for c, r, e in args.meshes]
    rows = []
    solved = {}  # per elements_per_coil: (mesh, displacement (N, 3)) of the finest solved
    for k, spec in enumerate(specs):
        t = time.perf_counter()
        mesh = build_rod_mesh(g, spec)
        rod = FERod(mesh, g, case.material)
        x, how = None, ""
        if k == 0 and args.start is not None:
            x0 = np.load(args.start)["x"]
            if x0.size != rod.n_dofs:
                raise SystemExit(f"--start has {x0.size} dofs, the first mesh {rod.n_dofs}")
            x, how = _solve_from(rod, x0, target, args)
        elif solved and args.transfer:
            # the source: the finest solved mesh with the target's axial spacing if there
            # is one (a coarser spacing along the rod left Newton on 3·3·24 stalled at
            # 80 N from the 2·2·16 state), else the finest solved mesh
            same = solved.get(spec.elements_per_coil)
            source = same or max(solved.values(), key=lambda s: s[0].n_nodes)
            x0 = transfer_nodal_field(source[0], source[1], mesh).ravel()
            x, how = _solve_from(rod, x0, target, args)
        if x is None:
            x, how = _solve_by_path(rod, g, target, args)
        dt = time.perf_counter() - t
        solved[spec.elements_per_coil] = max(
            solved.get(spec.elements_per_coil, (mesh, x.reshape(-1, 3))),
            (mesh, x.reshape(-1, 3)), key=lambda s: s[0].n_nodes)
        loads = rod.loads(x, rod.gradient(x))
        tr = clamp_traction_loads(rod, x)
        rows.append((spec, rod.n_dofs, loads.torque, loads.tension))
        print(f"core {spec.core_divisions} ring {spec.ring_divisions} per-coil "
              f"{spec.elements_per_coil}: {rod.n_dofs} dofs, M {loads.torque:.7g} N·mm, "
              f"T {loads.tension:.7g} N (bottom {loads.torque_bottom:.7g}, "
              f"{loads.tension_bottom:.7g}), traction M {tr['torque_traction']:.7g} "
              f"T {tr['tension_traction']:.7g}; {how}; {dt:.0f} s  [{_load()}]",
              flush=True)
    try:  # the Kirchhoff biphasic model's pure (+) state, an independent reference
        from kirchhoff.biphasic import equilibrium, paper_rod

        ref = equilibrium(paper_rod(), target[0], target[1])
        print(f"biphasic ({ref.state}) at the same (n, z): M {ref.torque:.6g} N·mm, "
              f"T {ref.tension:.6g} N")
    except ImportError:
        pass
    finest = rows[-1]
    print("relative to the last (finest) mesh:")
    for spec, dofs, m, tt in rows:
        print(f"  core {spec.core_divisions} ring {spec.ring_divisions} per-coil "
              f"{spec.elements_per_coil:3d} ({dofs:7d} dofs): M {m / finest[2] - 1:+.3%}, "
              f"T {tt / finest[3] - 1:+.3%}")
    for k in range(len(rows) - 2):  # every run of three meshes of one family
        if _family(rows[k:k + 3]):
            _observed_order(rows[k:k + 3])


def _family(rows) -> bool:
    """Three meshes refined along the rod only (same section, growing per-coil count), or
    uniformly (every division scaled by one factor), each finer than the last: h ∝
    1/elements_per_coil in both."""
    e = [r[0].elements_per_coil for r in rows]
    if not e[0] < e[1] < e[2]:
        return False
    same_section = {(r[0].core_divisions, r[0].ring_divisions) for r in rows}
    ratios = np.array([(r[0].core_divisions / r[0].elements_per_coil,
                        r[0].ring_divisions / r[0].elements_per_coil) for r in rows])
    return len(same_section) == 1 or bool(np.allclose(ratios, ratios[0]))


def _observed_order(rows):
    """Observed order p of M and T over three meshes of one refinement family (_family):
    the root of (f1 − f2)/(f2 − f3) = (h1^p − h2^p)/(h2^p − h3^p), h = 1/per-coil, and
    the Richardson estimate."""
    from scipy.optimize import brentq

    h = np.array([1.0 / r[0].elements_per_coil for r in rows])
    print(f"meshes core {rows[0][0].core_divisions}…{rows[2][0].core_divisions}, ring "
          f"{rows[0][0].ring_divisions}…{rows[2][0].ring_divisions}:")
    for k, name in ((2, "M"), (3, "T")):
        f1, f2, f3 = (r[k] for r in rows)
        if not ((f2 - f1) * (f3 - f2) > 0 and abs(f3 - f2) > 0):
            print(f"{name}: differences {f2 - f1:.3g}, {f3 - f2:.3g}: not monotone, no order")
            continue
        target = (f1 - f2) / (f2 - f3)

        def mismatch(p, target=target):
            return (h[0]**p - h[1]**p) / (h[1]**p - h[2]**p) - target

        try:
            p = brentq(mismatch, 0.05, 20.0)
        except ValueError:
            print(f"{name}: ratio of differences {target:.3g} outside orders 0.05–20")
            continue
        extrap = f3 - (f2 - f3) * h[2]**p / (h[1]**p - h[2]**p)
        print(f"{name}: observed order {p:.2f} (h ∝ 1/per-coil {h[0]**-1:.0f}, "
              f"{h[1]**-1:.0f}, {h[2]**-1:.0f}), Richardson estimate {extrap:.7g}, "
              f"finest-mesh error {abs(f3 - extrap) / abs(extrap):.2e}")


def bench_floor(args):
    """Residual floor of Newton on a nearly incompressible rod (docs/design-notes.md: 2.5e-8 N at
    K = 5000 μ with FElupe), with J − 1 from the cancellation-free expansion
    (solver.material.det_minus_one) and, for comparison, from det(F) − 1."""
    from casemodel.case import Geometry, Material
    from solver import assembly as asm
    from solver import material as mat
    from solver.linear import factorize

    g = Geometry(radius=4.0, pitch=6.0, thickness=1.5, coils=3.0)
    material = Material(bulk_ratio=5000.0)
    mesh = build_rod_mesh(g, MeshSpec(elements_per_coil=args.per_coil))
    exact = mat.det_minus_one
    for name, jm1 in (("det_minus_one", exact),
                      ("det(F) - 1", lambda H: np.linalg.det(H + np.eye(3)) - 1.0)):
        asm.mat.det_minus_one = jm1
        try:
            # the numpy kernel: the one that calls material.det_minus_one
            rod = FERod(mesh, g, material, kernel="numpy")
            f = free_dofs(rod)
            x = rod.natural_state()
            cl = rod.clamped
            dc = rod.clamp_values(g.coils - 1 / 64, g.z0)
            _, grad, H = rod.energy_gradient_hessian(x)  # the linearised predictor
            x[f] = factorize(H[f][:, f], "superlu").solve(-(grad[f] + H[f][:, cl] @ dc))
            x[cl] = dc
            history = []
            for _ in range(args.iterations):
                e, grad, H = rod.energy_gradient_hessian(x)
                history.append(np.abs(grad[f]).max())
                dx = factorize(H[f][:, f], "superlu").solve(-grad[f])
                # backtracking on the energy (the linearised predictor is far off); the
                # energy's own round-off (μ·V·1e-14) must not reject steps near the floor
                noise = 1e-14 * rod.law.shear_modulus * rod.assembly.volume
                t = 1.0
                while t > 1e-3:
                    y = x.copy()
                    y[f] += t * dx
                    if rod.energy(y) <= e + 1e-4 * t * (grad[f] @ dx) + noise:
                        break
                    t *= 0.5
                x = y
            reaction = np.abs(grad[rod.clamped]).max()
        finally:
            asm.mat.det_minus_one = exact
        print(f"{name:14s}: {rod.n_dofs} dofs, K = 5000 μ, 1/64 turn; max|r_free| N per "
              f"iteration: " + " ".join(f"{r:.1e}" for r in history)
              + f"; max reaction {reaction:.2e} N")


def bench_creep(args):
    """Why Newton needs ~10 iterations per step on the unwinding (issue 5, 6 notes)."""
    import scipy.sparse.linalg as spla

    import solver.newton as newton
    from casemodel.case import load_case
    from helixfem.solve_stage import load_or_build_mesh
    from solver.newton import FreeBlocks, NewtonControls, newton_solve
    from solver.output import read_checkpoint

    case = load_case(args.case / "case.toml")

    rod = FERod(load_or_build_mesh(case, args.case / "mesh", print), case.geometry,
                case.material,
                case.solver.quadrature_order)
    rod.tangent = "exact"
    x = read_checkpoint(args.checkpoint)["x"]
    blocks = FreeBlocks(rod.n_dofs, rod.clamped)
    f = blocks.free
    h_ff, _ = blocks.split(rod.hessian(x))
    lu = spla.splu(h_ff.tocsc())
    mu, v = spla.eigsh(spla.LinearOperator(h_ff.shape, matvec=lu.solve), k=args.modes,
                       which="LM")
    lam = 1.0 / mu
    order = np.argsort(lam)
    lam, v = lam[order], v[:, order]
    diag = h_ff.diagonal()
    print(f"{rod.n_dofs} dofs; lowest eigenvalues of H_ff (N/mm): "
          + " ".join(f"{e:.3e}" for e in lam)
          + f"; mean diagonal {diag.mean():.3e}; {_load()}")
    p = rod.positions(x)
    c, s_ = np.cos(args.angle), np.sin(args.angle)
    q = p.copy()
    q[:, 0], q[:, 1] = c * p[:, 0] - s_ * p[:, 1], s_ * p[:, 0] + c * p[:, 1]
    y0 = (q - rod.reference).ravel()
    y0[rod.clamped] = x[rod.clamped]
    err = (y0 - x)[f]
    print("start error along the modes (mm): " + " ".join(f"{a:+.4f}" for a in v.T @ err)
          + f", rest {np.linalg.norm(err - v @ (v.T @ err)):.4f}")
    steps = []
    line_search = newton._line_search

    def recording(model, x_, e, g, p_, f_, controls):
        steps.append(p_.copy())
        return line_search(model, x_, e, g, p_, f_, controls)

    newton._line_search = recording
    try:
        res = newton_solve(rod, y0, NewtonControls(tolerance=1e-11), "superlu", blocks)
    finally:
        newton._line_search = line_search
    print(f"Newton, exact tangent: {res.reason}, {res.iterations} iterations, "
          f"{res.backtracks} halvings")
    print("  it  |g_f|/reaction   step along the modes (mm)          rest (mm)")
    for k, step in enumerate(steps):
        comp = v.T @ step
        print(f"  {k:2d}  {res.residuals[k] / res.reaction:9.2e}     "
              + " ".join(f"{a:+.4f}" for a in comp)
              + f"   {np.linalg.norm(step - v @ comp):.3e}")


class _Enough(Exception):
    pass


def bench_variants(args):
    """The same path steps from one checkpoint with and without the section rotations
    (the FE solvers' update, solver.chart.section_rotation_move) side by side: Newton
    iterations, n reached, events and wall time per variant."""
    from dataclasses import replace

    from casemodel.case import load_case
    from helixfem.solve_stage import load_or_build_mesh
    from solver.output import read_checkpoint
    from solver.path import controls_from_case, follow_path, waypoints_from_case
    from solver.records import record_from_arrays

    case = load_case(args.case / "case.toml")

    rod = FERod(load_or_build_mesh(case, args.case / "mesh", print), case.geometry,
                case.material,
                case.solver.quadrature_order)
    start = record_from_arrays(read_checkpoint(args.checkpoint))
    base = controls_from_case(case)
    print(f"{rod.n_dofs} dofs, from step {start.step} at n = {start.n:.5f}, "
          f"{args.steps} steps per variant  [{_load()}]")
    print(f"{'section rotations':>18s} {'iterations':>11s} {'n reached':>10s} "
          f"{'events':>7s} {'wall s':>8s}")
    for rotations in (False, True):
        controls = replace(base, newton=replace(base.newton, retract=rotations))
        records = []

        def on_step(r, records=records):
            records.append(r)
            if len(records) >= args.steps:
                raise _Enough

        t = time.perf_counter()
        try:
            follow_path(rod, waypoints_from_case(case), controls, on_step=on_step,
                        start=start, linear_solver=case.solver.linear_solver,
                        keep_states=False)
        except _Enough:
            pass
        wall = time.perf_counter() - t
        print(f"{str(rotations):>18s} {sum(r.iterations for r in records):11d} "
              f"{records[-1].n:10.5f} {sum(bool(r.event) for r in records):7d} "
              f"{wall:8.1f}", flush=True)


def bench_buffers(args):
    """What a fresh 105 MB array costs against a pooled one (solver/buffers.py)."""
    from numpy._core import multiarray

    from solver.buffers import BufferPool
    from solver.linear import DirectSolver
    from solver.nonlinear import FreeBlocks

    case, rod, *_ = paper_rod()
    blocks = FreeBlocks(rod.n_dofs, rod.clamped)
    x = rod.clamp_values(case.geometry.coils - 0.01, case.geometry.z0 * 1.01)
    u = rod.natural_state()
    u[rod.clamped] = x
    h_ff, _ = blocks.tangent(rod, u)
    size = h_ff.nnz
    print(f"default mesh: {rod.n_dofs} dofs, H_ff {size} entries "
          f"({8 * size / 1e6:.0f} MB)  [{_load()}]")

    def per_pass(make):
        held = []
        t0, w = os.times(), time.perf_counter()
        for _ in range(args.rounds):
            a = make()
            a += 1.0  # written once, as the kernel writes a tangent
            held = [*held[-2:], a]
        t1 = os.times()
        n = args.rounds
        return ((time.perf_counter() - w) / n, (t1.user - t0.user) / n,
                (t1.system - t0.system) / n)

    kept = np.zeros(size)

    def reused():
        kept.fill(0.0)
        return kept

    for huge in (True, False):
        multiarray._set_madvise_hugepage(huge)
        wall, user, system = per_pass(lambda: np.zeros(size))
        print(f"fresh np.zeros, huge pages {'on ' if huge else 'off'}: wall {wall:.4f} s, "
              f"user {user:.4f} s, system {system:.4f} s a pass")
    multiarray._set_madvise_hugepage(True)
    wall, user, system = per_pass(reused)
    print(f"one array zeroed again:          wall {wall:.4f} s, user {user:.4f} s, "
          f"system {system:.4f} s a pass")
    solver = DirectSolver("auto")
    solver.factorize(h_ff)
    pattern = solver._pardiso._patterns[0] if solver._pardiso is not None else None
    pools = {"pooled": (BufferPool(), BufferPool(keep=5)),
             "fresh": (BufferPool(min_size=1 << 62), BufferPool(keep=5, min_size=1 << 62))}
    times = {(what, name): [] for what in ("tangent", "factorisation") for name in pools}
    held = []
    for _ in range(args.rounds):
        for name, (tangents, uppers) in pools.items():
            rod._buffers = tangents
            if pattern is not None:
                pattern.buffers = uppers
            rod._cache_x = None
            rod.gradient(u)  # Newton has the gradient pass; the tangent is timed alone
            w = time.perf_counter()
            h = blocks.tangent(rod, u)
            times["tangent", name].append(time.perf_counter() - w)
            w = time.perf_counter()
            factor = solver.factorize(h[0])
            times["factorisation", name].append(time.perf_counter() - w)
            held = [*held[-2:], (h, factor)]  # a path holds a few states' tangents
    for (what, name), t in times.items():
        print(f"{what:>13}, {name}: median {np.median(t):.4f} s of {len(t)}  [{_load()}]")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="what", required=True)
    asb = sub.add_parser("assembly")
    asb.add_argument("--rounds", type=int, default=5, help="timed rounds per variant")
    asb.add_argument("--felupe-rounds", type=int, default=3, help="timed rounds of FElupe")
    sub.add_parser("linear")
    bu = sub.add_parser("buffers")
    bu.add_argument("--rounds", type=int, default=10, help="interleaved rounds")
    fl = sub.add_parser("floor")
    fl.add_argument("--per-coil", type=int, default=12)
    fl.add_argument("--iterations", type=int, default=9)
    c = sub.add_parser("convergence")
    c.add_argument("--z-over-L", type=float, default=0.82)
    c.add_argument("--step", type=float, default=0.02, help="path step in z/L")
    c.add_argument("--linear-solver", default="superlu")
    c.add_argument("--verbose", action="store_true", help="print every state")
    c.add_argument("--predictor", default="quadratic", help="solver.path predictor")
    c.add_argument("--meshes", type=lambda s: [tuple(map(int, m.split(","))) for m in
                                               s.split(";")],
                   default=[(1, 1, 8), (1, 1, 12), (1, 1, 24), (2, 1, 24), (2, 2, 24),
                            (3, 2, 24), (3, 2, 36)],
                   help="'core,ring,per_coil;...' in refinement order")
    c.add_argument("--start", type=Path, help="checkpoint.npz at the target, first mesh")
    c.add_argument("--transfer", action="store_true",
                   help="start each later mesh from the finest state so far")
    cr = sub.add_parser("creep")
    cr.add_argument("case", type=Path)
    cr.add_argument("checkpoint", type=Path)
    cr.add_argument("--angle", type=float, default=1e-3, help="rad")
    cr.add_argument("--modes", type=int, default=4)
    va = sub.add_parser("variants")
    va.add_argument("case", type=Path)
    va.add_argument("checkpoint", type=Path)
    va.add_argument("--steps", type=int, default=10, help="converged steps per variant")
    args = p.parse_args(argv)
    {"assembly": bench_assembly, "linear": bench_linear, "buffers": bench_buffers,
     "floor": bench_floor,
     "convergence": bench_convergence, "creep": bench_creep,
     "variants": bench_variants}[args.what](args)


if __name__ == "__main__":
    main()
