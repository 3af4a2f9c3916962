"""The 3D hyperelastic finite-element rod as a ``solver.model.ClampedModel``.

Dofs are the nodal displacements u (mm, interleaved: dof 3·node + i) of the rod's
hexahedral mesh (8- or 27-node). The stored energy is the condensed mixed neo-Hookean
energy of ``solver.material``::

    Π(u) = Σ_e [ ∫_e μ/2 (J^{-2/3} I1 − 3) dV + (K/2) ∫_e (Π_h(J − 1))² dV ]

(Π_h: element L2 projection on P1 pressures for hex27, P0 for hex8), with its exact
gradient (N) and Hessian (N/mm), assembled by the compiled element kernel of
``solver.fused_kernel`` on the pattern of ``solver.assembly``.

Newton far from equilibrium. A load step on the nearly incompressible rod starts from
a predictor whose element pressures are far too large: the linearised response to a
clamp rotation changes volumes to second order in the rotation, and K(J − 1) at
K = 2000–5000 μ turns that into tens of MPa against μ ≈ 1.7 MPa. The pressure's
geometric stiffness p_h ∂²J/∂F² then dominates the exact Hessian and makes it strongly
indefinite, and Newton wanders into states whose pointwise J − 1 oscillates by ±20 %
inside the elements (measured: 3-coil rod, K = 5000 μ, 1/64 turn; it never converged,
with or without line search). Leaving that one term out while the residual is large
gives a (nearly) positive definite matrix whose Newton directions descend: the same
step converged in 3 such iterations + 2 exact ones (|r| 22 N → 3.5e-10 N). So with
``tangent="auto"`` (the default), ``hessian(x)`` is the exact Hessian when the free
residual is small, ‖g_free‖_∞ ≤ ``exact_below``·‖g_clamped‖_∞ (always at converged
states, hence for predictors and stability checks), or when no pressure is large,
max |p_h| ≤ ``pressure_below``·μ (then the exact Newton converges quadratically: the
modified one would only converge linearly, which on a soft spring with reactions of
1e-5 N stalled the line search at 3e-8 N); otherwise it is the Hessian without the
pressure's geometric stiffness. pressure_below = 2: the equilibria of the ci rod at
z = 0.82 L carry max |p_h| ≈ 0.21 μ, its unwinding predictors 2.5–30 μ; after one
modified iteration the pressures are back near the physical ones and the exact
tangent takes over. With 0.1 (below the physical pressures) the modified tangent was
kept down to ‖g_f‖ ~ 1e-2 N, where it stalls (convergence factor ~0.99 per iteration):
20 of the first 63 steps of the ci run failed and were cut, against 4 with 2.
``tangent="exact"`` always gives d²Π/du².

Clamps (docs/outputs.md): every dof of the 'bottom' and 'top' node groups is clamped.
The bottom face is fixed (u = 0); the top face moves rigidly, x = Rz(φ)·X + w·e_z with
φ = 2π(n − n0) and w = z − z0 (a finite rotation about the helix axis, the z axis).
The loads are the consistent nodal reactions: the gradient at the clamped dofs is the
force each mandrel exerts on the rod, summed into the axial force and the moment about
the z axis at the current node positions.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import scipy.sparse as sp

from solver import assembly as asm
from solver import chart, fused_kernel
from solver import material as mat
from solver.buffers import BufferPool
from solver.model import Chirality, Loads

__all__ = ["FERod"]


class FERod:
    """Hyperelastic FE rod clamped at both ends (implements ``ClampedModel``).

    rod_mesh: ``mesh.rodmesh.RodMesh``; geometry: ``casemodel.case.Geometry`` (n0, z0,
    chirality); material: ``casemodel.case.Material``; quadrature_order: Gauss degree of
    exactness, 0 for the element's default (8 points for hex8, 27 for hex27).

    energy(x) is ``math.inf`` when det F ≤ 0 (or is not finite) at any quadrature
    point, so a path follower can cut its step. The last evaluation is cached, so
    energy/gradient/hessian at the same x cost one assembly.

    kernel: 'numba' (default), the compiled element kernel of ``solver.fused_kernel``,
    or 'numpy', the batched numpy reference of ``solver.assembly`` (for comparisons:
    the same results to round-off, 3–5 times the CPU time per evaluation on the paper's
    rod, ``benchmarks/newton.py assembly``).

    tangent: 'auto' (default) or 'exact', see the module docstring; exact_below: the
    relative free residual, pressure_below: the max |p_h|/μ, below either of which
    'auto' returns the exact Hessian. softest_bulk_ratio: K/μ of the first softer rod
    of a snap's descent (:meth:`volumetric_continuation`; the case key
    [solver] snap_softest_bulk_ratio, whose default this is).
    """

    def __init__(self, rod_mesh, geometry, material, quadrature_order: int = 0,
                 chunk: int = asm.DEFAULT_CHUNK, skfem_mesh=None, tangent: str = "auto",
                 exact_below: float = 1e-2, pressure_below: float = 2.0, threads: int = 1,
                 softest_bulk_ratio: float = 200.0, kernel: str = "numba"):
        self.rod_mesh = rod_mesh
        self.softest_bulk_ratio = float(softest_bulk_ratio)
        # the compiled kernel's threads (numba's, capped at its pool: the cores), each
        # colour of elements shared among them, so the result has the same bits on any
        # number. The numpy reference runs element chunks on this many threads (its
        # kernels release the GIL), summed in chunk order; there, with threads > 1 the
        # chunk is capped so that every thread has one, which can change the last bits
        # against threads = 1.
        self.threads = max(int(threads), 1)
        if kernel not in ("numba", "numpy"):
            raise ValueError(f"kernel '{kernel}': allowed 'numba', 'numpy'")
        self.kernel = kernel
        self._pool = None
        self.geometry = geometry
        self.material = material
        self.law = mat.NeoHookean.from_material(material)
        if tangent not in ("auto", "exact"):
            raise ValueError(f"tangent '{tangent}': allowed 'auto', 'exact'")
        self.tangent = tangent
        self.exact_below = float(exact_below)
        self.pressure_below = float(pressure_below)
        if self.threads > 1:  # at least one chunk per thread
            chunk = min(chunk, -(-len(rod_mesh.cells) // self.threads))
        self.assembly = asm.HexAssembly(rod_mesh.points, rod_mesh.cells, rod_mesh.order,
                                        intorder=quadrature_order, skfem_mesh=skfem_mesh,
                                        chunk=chunk)
        a = self.assembly
        self.n_dofs = a.n_dofs
        self.reference = np.asarray(rod_mesh.points, dtype=float)
        self.bottom_nodes = np.asarray(rod_mesh.groups["bottom"], dtype=np.int64)
        self.top_nodes = np.asarray(rod_mesh.groups["top"], dtype=np.int64)
        if np.intersect1d(self.bottom_nodes, self.top_nodes).size:
            raise ValueError("the 'bottom' and 'top' node groups overlap")
        dofs = lambda nodes: (3 * nodes[:, None] + np.arange(3)).ravel()  # noqa: E731
        self.bottom_dofs = dofs(self.bottom_nodes)
        self.top_dofs = dofs(self.top_nodes)
        self.clamped = np.concatenate([self.bottom_dofs, self.top_dofs])
        self._free_mask = np.ones(self.n_dofs, dtype=bool)
        self._free_mask[self.clamped] = False
        self.modes = mat.pressure_modes(a.parent, rod_mesh.order)  # (Q, P)
        mass = np.einsum("qp,qr,eq->epr", self.modes, self.modes, a.dV)
        self.mass_inv = np.linalg.inv(mass)  # (E, P, P), 1/mm³
        self._cache_x = None
        self._cache = {}
        self._block_scatter = None  # (FreeBlocks.layout_key, assembly.BlockScatter)
        # the tangents' entry arrays, reused once no matrix holds them (solver.buffers);
        # the softer copies of a snap share it
        self._buffers = BufferPool()
        self._stations = None  # section stations of mesh.rodgeometry, on first chirality

    # ------------------------------------------------------------------ states
    def natural_state(self) -> np.ndarray:
        """u = 0: the stress-free natural helix at (n0, z0)."""
        return np.zeros(self.n_dofs)

    def clamp_values(self, n: float, z: float) -> np.ndarray:
        """x[clamped] at winding n (turns), height z (mm): bottom u = 0, top the exact
        rigid motion Rz(2π(n − n0))·X + (z − z0)·e_z − X."""
        phi = 2.0 * math.pi * (n - self.geometry.coils)
        c, s = math.cos(phi), math.sin(phi)
        X = self.reference[self.top_nodes]
        moved = np.column_stack([c * X[:, 0] - s * X[:, 1], s * X[:, 0] + c * X[:, 1],
                                 X[:, 2] + (z - self.geometry.z0)])
        return np.concatenate([np.zeros(self.bottom_dofs.size), (moved - X).ravel()])

    def positions(self, x: np.ndarray) -> np.ndarray:
        """Current node positions X + u, (N, 3) mm."""
        return self.reference + np.asarray(x).reshape(-1, 3)

    # ------------------------------------------------------------------ predictor chart
    # (optional ClampedModel extension, solver/model.py): the path follower extrapolates
    # in cylindrical coordinates about the helix axis, see solver/chart.py
    @property
    def _axis_radius(self) -> float:
        """mm: nodes nearer the axis than this keep Cartesian increments."""
        return 0.25 * self.geometry.thickness

    def chart_increment(self, x: np.ndarray, dx: np.ndarray) -> np.ndarray:
        """Linearised cylindrical increment (dr, dθ, dz) per node of dof increments dx."""
        dq = chart.cylindrical_increment(self.positions(x), np.asarray(dx).reshape(-1, 3),
                                         self._axis_radius)
        return dq.ravel()

    def chart_difference(self, x_from: np.ndarray, x_to: np.ndarray) -> np.ndarray:
        """(r, θ, z) of the nodes in x_to minus those in x_from (θ wrapped)."""
        return chart.cylindrical_difference(self.positions(x_from), self.positions(x_to),
                                            self._axis_radius).ravel()

    def chart_move(self, x: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """The dof vector whose nodes are those of x moved by cylindrical increments dq."""
        p = chart.cylindrical_move(self.positions(x), np.asarray(dq).reshape(-1, 3),
                                   self._axis_radius)
        return (p - self.reference).ravel()

    # ------------------------------------------------------------------ solver update
    @property
    def stations(self):
        """The section stations of the mesh (mesh.rodgeometry.section_stations), cached."""
        if self._stations is None:
            from mesh.rodgeometry import section_stations

            self._stations = section_stations(self.rod_mesh)
        return self._stations

    def retract(self, x: np.ndarray, dx: np.ndarray) -> np.ndarray:
        """x moved by the increment dx (the solvers' update, solver/model.py): each
        cross-section's rigid rotation and each chord of the centre line between two
        sections turned as a rod's (solver.chart.rod_rotation_move); the clamped dofs get
        x + dx exactly (the solvers pass dx = 0 there, so the clamps stay where they are
        to the last bit)."""
        st = self.stations
        p = chart.rod_rotation_move(self.positions(x), np.asarray(dx).reshape(-1, 3),
                                    st.nodes, st.weights)
        y = (p - self.reference).ravel()
        y[self.clamped] = np.asarray(x)[self.clamped] + np.asarray(dx)[self.clamped]
        return y

    # ------------------------------------------------------------------ snap descent
    # (optional ClampedModel extension, solver/model.py): solver.stability.snap_to_stable
    # descends these softer rods first
    def with_bulk_modulus(self, bulk_modulus: float) -> FERod:
        """This rod with the bulk modulus K (MPa) in place of its own: the same mesh,
        dofs, clamps and μ, sharing the assembly data (nothing is rebuilt), with its own
        evaluation cache."""
        other = copy.copy(self)
        other.law = mat.NeoHookean(self.law.shear_modulus, float(bulk_modulus))
        other._cache_x, other._cache = None, {}
        return other

    @property
    def label(self) -> str:
        """K/μ of this rod, naming a softer stage on the progress bar."""
        return f"K/μ={self.law.bulk_modulus / self.law.shear_modulus:g}"

    def volumetric_continuation(self) -> list[FERod]:
        """Softer rods for a long snap descent, softest first: K/μ = softest_bulk_ratio,
        ×10, … below half of this rod's own K/μ (none when the first is not).

        Why: a snap moves whole coils through finite rotations, and a Newton step
        changes volumes to second order in the rotation it takes, which K = 2000 μ
        penalises: the descent's trust region stays small for hundreds of steps. On a
        softer rod the same rotations are cheap, and each stage starts the next one ×10
        stiffer close to its minimum. Measured on the ci rod's injection (the descent
        after the relaxation along the mode, same minimum E = 2.69658 N·mm, M after
        −0.061398 N·mm): 702 iterations in one descent at K/μ = 2000; 149 + 35 + 12 with
        the stages 20, 200, 2000; with the single stage 20: 170 + 128; from K/μ = 5 it
        found a minimum that the true rod has as a saddle (C/B = 1/(1 + ν) of the rod
        changes with ν, and with it where the helix bifurcates), hence no softer than
        20. The whole snap from the ci run's state 57 (`benchmarks/snap_descent.py
        chain`): 166 descent iterations (38.6 s) from 20, 237 (44.0 s) from 200, 449
        (65.3 s) on the rod alone, the same minimum. On the default-mesh paper's rod
        the K/μ = 20 stage went back to the symmetric state on all three fig2
        injections (the chain is then retried without it, ~30 min lost on fig2-z082)
        and K/μ = 200 alone carried each (fig2-z082's in its second round): hence 200
        by default.
        """
        mu, k = self.law.shear_modulus, self.law.bulk_modulus
        ratios = []
        ratio = self.softest_bulk_ratio
        while ratio * mu < 0.5 * k:
            ratios.append(ratio)
            ratio *= 10.0
        return [self.with_bulk_modulus(r * mu) for r in ratios]

    # ------------------------------------------------------------------ energy
    def _evaluate(self, x: np.ndarray, level: int, blocks=None) -> dict:
        """level 0: energy; 1: + gradient; 2: + Hessian ('hessian', or with ``blocks``, a
        ``solver.assembly.BlockScatter``, its free blocks' data 'hessian_blocks', see
        :meth:`hessian_blocks`). Cached on the last x."""
        x = np.asarray(x, dtype=float)
        if self._cache_x is not None and np.array_equal(x, self._cache_x):
            if self._cache.get("level", -1) >= level and (
                    level < 2 or self._cache.get("blocks") is blocks):
                return self._cache
        geometric = True
        if level >= 2 and self.tangent == "auto":
            # the energy pass (~1/15 of a tangent) gives the pressures; the gradient, for
            # the residual test, is only needed when a pressure is large
            small = self._evaluate(x, 0)["max_pressure"] <= (self.pressure_below
                                                              * self.law.shear_modulus)
            geometric = small or self.near_equilibrium(x, self._evaluate(x, 1)["gradient"])
        if self.kernel == "numba":
            out = fused_kernel.evaluate(self.assembly, self.law, self.modes, self.mass_inv, x,
                                        level, geometric, threads=self.threads,
                                        blocks=blocks, zeros=self._buffers.zeros)
        else:
            out = asm.evaluate_numpy(self.assembly, self.law, self.modes, self.mass_inv, x,
                                     level, geometric, map_chunks=self._map)
        if level >= 2:
            out["exact_hessian"] = geometric
            out["blocks"] = blocks
        self._cache_x = x.copy()
        self._cache = out
        return out

    def _map(self, fn, items):
        """fn over items, in order; on ``threads`` threads when there are several."""
        if self.threads == 1 or len(items) < 2:
            return map(fn, items)
        if self._pool is None:
            from concurrent.futures import ThreadPoolExecutor

            self._pool = ThreadPoolExecutor(self.threads, thread_name_prefix="assembly")
        return self._pool.map(fn, items)

    def near_equilibrium(self, x: np.ndarray, gradient: np.ndarray) -> bool:
        """‖g_free‖_∞ ≤ exact_below · ‖g_clamped‖_∞: where 'auto' uses the exact Hessian
        (a state with no reactions, e.g. the natural one, counts as near)."""
        g = np.asarray(gradient)
        free = np.abs(g[self._free_mask]).max(initial=0.0)
        return bool(free <= self.exact_below * np.abs(g[self.clamped]).max(initial=0.0))

    def energy(self, x: np.ndarray) -> float:
        """Stored energy Π, N·mm; inf for an inverted quadrature point or NaN."""
        return self._evaluate(x, 0)["energy"]

    def gradient(self, x: np.ndarray) -> np.ndarray:
        """dΠ/du, (n_dofs,) N: nodal internal forces."""
        return self._evaluate(x, 1)["gradient"]

    def hessian(self, x: np.ndarray) -> sp.csr_matrix:
        """d²Π/du², symmetric CSR (n_dofs, n_dofs) N/mm, fixed sparsity pattern (with
        tangent='auto', without the pressure's geometric stiffness far from equilibrium)."""
        return self._evaluate(x, 2)["hessian"]

    def hessian_blocks(self, x: np.ndarray, free_blocks) -> tuple[np.ndarray, np.ndarray]:
        """The data of H_ff and H_fc of :meth:`hessian` at x, in the layout of
        ``free_blocks`` (a solver.nonlinear.FreeBlocks that has split this rod's
        Hessian), added there by the compiled kernel itself: the same numbers as the
        split, without the whole matrix and its two gathers (on the default mesh 0.313
        against 0.427 s a tangent on one thread, 0.189 against 0.227 s on two). The
        numpy kernel assembles the whole matrix and splits it."""
        if self.kernel != "numba":
            h_ff, h_fc = free_blocks.split(self.hessian(x))
            return h_ff.data, h_fc.data
        scatter = self._block_scatter
        if scatter is None or scatter[0] is not free_blocks.layout_key:
            a = self.assembly
            if not free_blocks.maps_pattern(a.indptr, a.indices):
                raise ValueError("free_blocks has mapped another pattern than this rod's")
            order, (ff_indptr, fc_indptr) = free_blocks.entry_order(), free_blocks.indptrs
            scatter = (free_blocks.layout_key,
                       asm.block_scatter(self.assembly, order, free_blocks.free,
                                         ff_indptr, fc_indptr))
            self._block_scatter = scatter
        return self._evaluate(x, 2, scatter[1])["hessian_blocks"]

    def energy_gradient(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        r = self._evaluate(x, 1)
        return r["energy"], r["gradient"]

    def energy_gradient_hessian(self, x: np.ndarray) -> tuple[float, np.ndarray, sp.csr_matrix]:
        """Energy, gradient and Hessian from one assembly pass."""
        r = self._evaluate(x, 2)
        return r["energy"], r["gradient"], r["hessian"]

    # ------------------------------------------------------------------ loads
    def _axial_loads(self, x, gradient, nodes):
        pos = self.positions(x)[nodes]
        f = np.asarray(gradient).reshape(-1, 3)[nodes]
        torque = float(np.sum(pos[:, 0] * f[:, 1] - pos[:, 1] * f[:, 0]))
        return torque, float(f[:, 2].sum())

    def loads(self, x: np.ndarray, gradient: np.ndarray) -> Loads:
        """Axial torque (N·mm about +z) and force (N along +z) that each mandrel exerts
        on the rod, from the consistent reactions gradient[clamped] at current positions."""
        mt, tt = self._axial_loads(x, gradient, self.top_nodes)
        mb, tb = self._axial_loads(x, gradient, self.bottom_nodes)
        return Loads(torque=mt, tension=tt, torque_bottom=mb, tension_bottom=tb)

    # ------------------------------------------------------------------ handedness
    def chirality(self, x: np.ndarray) -> Chirality:
        """Local handedness along the rod from the section centroids of the current
        positions (``mesh.rodgeometry``; perversions counted over runs of at least one
        coil, as for the Kirchhoff rod; the section stations are cached)."""
        from mesh.rodgeometry import clamped_rod_chirality, section_centerline

        st = self.stations
        s, line = section_centerline(self.rod_mesh, self.positions(x), st)
        coil = st.length / max(abs(self.geometry.coils), 1.0)
        return clamped_rod_chirality(s, line, self.geometry.chirality, st.length, coil)

    # ------------------------------------------------------------------ output
    def fields(self, x: np.ndarray) -> dict:
        """Post-processed fields for VTU output (see ``solver.fields``)."""
        from solver.fields import element_fields

        return element_fields(self, np.asarray(x, dtype=float))
