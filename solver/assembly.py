"""Batched total-Lagrangian assembly on hexahedral meshes, built on scikit-fem.

scikit-fem supplies the reference geometry: the mesh, the scalar basis with the shape
function gradients dN/dX at the quadrature points, the quadrature weights times the
Jacobian (dV) and the element-to-node maps. Everything constitutive is then done by
the element kernels below, over all elements and quadrature points at once, never with
scikit-fem's per-basis-pair forms, which cost 160 s per tangent on the paper's rod
(docs/design-notes.md).

Dofs are nodal displacements, interleaved: dof 3·node + i is component i (x, y, z) of
the node's displacement, mm. The sparsity pattern of the tangent is built once, from
the node pattern (which nodes share an element): every pair of nodes that does gives a
dense 3×3 block, so row 3·n + i of the CSR pattern holds the columns 3·m + k of the
nodes m in node n's row, in order. An element's entry ((a, i), (b, k)) then sits at
``indptr[3 n_a + i] + pos3[e, a, b] + k`` in ``csr.data``, with pos3 the (E, A, A) map
of 3 × the position of node n_b in node n_a's row (8 MB on the paper's rod, against
72 MB for a per-entry index).

Two element kernels evaluate the condensed mixed energy of ``solver.material``
(energy, internal forces and tangent from one pass): the compiled, fused one of
``solver.fused_kernel`` (what the FE rod uses; it adds into the global arrays itself,
colour by colour, see :attr:`HexAssembly.colours`), and the batched numpy reference
:func:`mixed_neo_hookean` with :func:`evaluate_numpy` (element matrices, then one
``bincount`` into ``csr.data``), which the tests and benchmarks compare it with.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numba import njit

from solver import material as mat
from solver.sparse_pattern import csr_on_pattern

__all__ = ["BlockScatter", "ElementResult", "HexAssembly", "block_scatter", "contract_tangent",
           "deformation_gradient", "dof_pattern", "evaluate_numpy", "greedy_colours",
           "inverse_3x3", "mixed_neo_hookean", "node_pattern"]

# Elements per chunk: bounds the (chunk, Q, 3, 3, 3, 3) tangent and (chunk, 81, 81)
# intermediates to a few tens of MB for hex27 with 27 quadrature points.
DEFAULT_CHUNK = 256


def _skfem_mesh(points: np.ndarray, cells: np.ndarray, order: int):
    import skfem

    if order == 2:
        return skfem.MeshHex2(np.ascontiguousarray(points.T), np.ascontiguousarray(cells.T))
    if order == 1:
        return skfem.MeshHex(np.ascontiguousarray(points.T), np.ascontiguousarray(cells.T))
    raise ValueError(f"element order {order}: allowed 1 or 2")


def node_pattern(cells: np.ndarray, n_nodes: int) -> tuple[np.ndarray, np.ndarray,
                                                          np.ndarray]:
    """The node pattern of a mesh: (node_indptr (N + 1,), node_indices, position (E, A,
    A)) with node_indices[node_indptr[n]:node_indptr[n + 1]] the nodes sharing an
    element with node n, sorted, and position[e, a, b] the place of node cells[e, b] in
    the row of node cells[e, a]."""
    cells = np.asarray(cells, dtype=np.int64)
    ne, na = cells.shape
    keys = (cells[:, :, None] * n_nodes + cells[:, None, :]).ravel()
    unique, inverse = np.unique(keys, return_inverse=True)
    rows = unique // n_nodes
    node_indptr = np.searchsorted(rows, np.arange(n_nodes + 1))
    row_of_key = np.repeat(cells.ravel(), na)  # the row of each (e, a, b) key
    position = (inverse.reshape(-1) - node_indptr[row_of_key]).reshape(ne, na, na)
    return node_indptr, unique % n_nodes, position


def dof_pattern(node_indptr: np.ndarray, node_indices: np.ndarray, position: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The CSR pattern (indptr, indices) of the interleaved 3-dof-per-node matrix whose
    node blocks are dense 3×3 on the node pattern, and pos3 = 3·position, the element
    map of the module docstring. int32 indices (PARDISO's) while nnz < 2³¹."""
    degree = np.diff(node_indptr)
    nnz = 9 * int(node_indptr[-1])
    dtype = np.int32 if nnz < 2**31 else np.int64
    # row 3n + i starts after the 9·deg entries of the nodes before n and i rows of 3·deg
    starts = (9 * node_indptr[:-1, None] + 3 * degree[:, None] * np.arange(3)).ravel()
    indptr = np.append(starts, nnz).astype(dtype)
    indices = np.empty(nnz, dtype=dtype)
    _block_row_indices(node_indptr, node_indices, indices)
    return indptr, indices, (3 * position).astype(dtype)


@njit(cache=True)
def _block_row_indices(node_indptr, node_indices, out):
    """The columns 3m + k (m in node n's row, k = 0, 1, 2) of each of node n's three dof
    rows, one after the other, into out (nnz,)."""
    pos = 0
    for n in range(node_indptr.size - 1):
        for _ in range(3):
            for j in range(node_indptr[n], node_indptr[n + 1]):
                for k in range(3):
                    out[pos] = 3 * node_indices[j] + k
                    pos += 1


@njit(cache=True)
def greedy_colours(cells, n_nodes):
    """Colour of each element (E,) such that elements sharing a node differ: each
    element, in order, takes the lowest colour none of its neighbours has."""
    ne, na = cells.shape
    start = np.zeros(n_nodes + 1, dtype=np.int64)
    for e in range(ne):
        for a in range(na):
            start[cells[e, a] + 1] += 1
    for n in range(n_nodes):
        start[n + 1] += start[n]
    fill = start[:-1].copy()
    node_elements = np.empty(start[-1], dtype=np.int64)
    for e in range(ne):
        for a in range(na):
            n = cells[e, a]
            node_elements[fill[n]] = e
            fill[n] += 1
    colour = np.full(ne, -1, dtype=np.int64)
    taken = np.full(ne + 1, -1, dtype=np.int64)  # taken[c] == e: a neighbour of e has c
    for e in range(ne):
        for a in range(na):
            n = cells[e, a]
            for k in range(start[n], start[n + 1]):
                c = colour[node_elements[k]]
                if c >= 0:
                    taken[c] = e
        c = 0
        while taken[c] == e:
            c += 1
        colour[e] = c
    return colour


class HexAssembly:
    """Reference geometry, dof maps and the fixed sparsity pattern of a hex mesh.

    points (N, 3) mm, cells (E, 8 | 27) in scikit-fem's ElementHex1/ElementHex2 local
    order, order 1 | 2, intorder: Gauss degree of exactness (0: 3 for hex8 → 8 points,
    5 for hex27 → 27 points). ``skfem_mesh`` may be passed when the mesher already made
    one; its element e must be cell e (checked node by node).

    Attributes: grad (E, Q, A, 3) dN_a/dX_J, 1/mm, and the same laid out gradT (E, A,
    3, Q) (quadrature index innermost, for the compiled kernel); dV (E, Q) quadrature
    weight × det dX/dξ, mm³; parent (3, Q) quadrature points in [0, 1]³; element_dofs
    (E, 3A); n_dofs; indptr/indices of the CSR pattern (nnz entries), pos3 (E, A, A)
    its element map (module docstring); colour_ptr/colour_elements: the element colours
    (:attr:`colours`) as a CSR list of the elements of each colour.
    """

    def __init__(self, points, cells, order, intorder=0, skfem_mesh=None,
                 chunk=DEFAULT_CHUNK):
        import skfem

        points = np.asarray(points, dtype=float)
        cells = np.asarray(cells, dtype=np.int64)
        self.order = int(order)
        self.chunk = int(chunk)
        element = {1: skfem.ElementHex1, 2: skfem.ElementHex2}[self.order]()
        if intorder <= 0:
            intorder = 3 if self.order == 1 else 5
        mesh = skfem_mesh if skfem_mesh is not None else _skfem_mesh(points, cells, self.order)
        basis = skfem.Basis(mesh, element, intorder=intorder)
        # scikit-fem may number its dofs differently from our nodes: require that its
        # local dof a of element e sits on our node cells[e, a].
        dof_xyz = basis.doflocs[:, basis.element_dofs].transpose(2, 1, 0)  # (E, A, 3)
        if dof_xyz.shape != points[cells].shape or not np.allclose(
            dof_xyz, points[cells], rtol=0, atol=1e-12 * max(1.0, np.abs(points).max())
        ):
            raise ValueError("cells are not in scikit-fem's local node order of the element")
        # scikit-fem's own hexahedra (init_tensor) map with det dX/dξ < 0: its reference
        # node order is left-handed. Either orientation gives correct dN/dX; what must not
        # happen is a sign change (an inverted or misnumbered element) or det = 0.
        det = basis.mapping.detDF(basis.X)  # signed, (E, Q)
        sign = np.sign(np.median(det))
        if sign == 0 or np.any(det * sign <= 0):
            bad = np.unique(np.nonzero(det * sign <= 0)[0])
            raise ValueError(
                f"{bad.size} elements have a reference Jacobian of the wrong sign or zero "
                f"(first: {bad[:5].tolist()}): inverted or misnumbered nodes"
            )
        grads = np.stack([b[0].grad for b in basis.basis])  # (A, 3, E, Q)
        self.grad = np.ascontiguousarray(grads.transpose(2, 3, 0, 1))  # (E, Q, A, 3)
        self.gradT = np.ascontiguousarray(grads.transpose(2, 0, 1, 3))  # (E, A, 3, Q)
        self.dV = np.ascontiguousarray(basis.dx)  # (E, Q)
        ne, nq, na = self.grad.shape[:3]
        self.parent = np.asarray(basis.X)
        self.n_elements, self.n_quadrature, self.n_local_nodes = ne, nq, na
        self.n_nodes = points.shape[0]
        self.n_dofs = 3 * self.n_nodes
        self.cells = np.ascontiguousarray(cells)
        self.element_dofs = (3 * cells[:, :, None] + np.arange(3)).reshape(cells.shape[0], -1)
        self.indptr, self.indices, self.pos3 = dof_pattern(*node_pattern(self.cells,
                                                                         self.n_nodes))
        self.nnz = self.indices.size
        self._grad_aqj = None
        self._scatter = None
        self._full_blocks = None
        self._colours()

    @property
    def grad_aqj(self) -> np.ndarray:
        """The gradients laid out (E, A, Q·3), for the numpy kernel's Gram matrix of the
        stiffness (made on first use)."""
        if self._grad_aqj is None:
            ne, na = self.n_elements, self.n_local_nodes
            self._grad_aqj = np.ascontiguousarray(
                self.grad.transpose(0, 2, 1, 3).reshape(ne, na, -1))
        return self._grad_aqj

    @property
    def full_blocks(self) -> BlockScatter:
        """The pattern itself as the compiled kernel's :class:`BlockScatter`: every
        node free, the whole matrix its free-free block."""
        if self._full_blocks is None:
            self._full_blocks = BlockScatter(
                3 * np.arange(self.n_nodes, dtype=np.int64),
                self.pos3.astype(np.int32, copy=False), self.indptr.astype(np.int64),
                np.zeros(1, dtype=np.int64), self.nnz, 0)
        return self._full_blocks

    @property
    def scatter(self) -> np.ndarray:
        """Slot in csr.data of every element matrix entry, (E·3A·3A,) in the order of
        (E, 3A, 3A) (the numpy path's ``bincount``; made on first use)."""
        if self._scatter is None:
            rows = self.indptr[3 * self.cells[:, :, None] + np.arange(3)]  # (E, A, 3)
            slots = (rows[:, :, :, None, None] + self.pos3[:, :, None, :, None]
                     + np.arange(3, dtype=self.indptr.dtype))
            self._scatter = slots.reshape(-1)
        return self._scatter

    @property
    def colours(self) -> np.ndarray:
        """Colour of each element (E,): elements sharing a node have different colours
        (greedy, in element order), so the elements of one colour can add into the
        global arrays concurrently without two of them touching one entry."""
        return self._colour

    def _colours(self) -> None:
        self._colour = greedy_colours(self.cells, self.n_nodes)
        order = np.argsort(self._colour, kind="stable")
        counts = np.bincount(self._colour)
        self.colour_elements = order.astype(np.int64)
        self.colour_ptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)

    @property
    def volume(self) -> float:
        """Reference volume of the mesh, mm³."""
        return float(self.dV.sum())

    def gather(self, u: np.ndarray) -> np.ndarray:
        """Element displacements (E, A, 3) from the dof vector u (n_dofs,), mm."""
        return u[self.element_dofs].reshape(self.n_elements, self.n_local_nodes, 3)

    def assemble_vector(self, fe: np.ndarray) -> np.ndarray:
        """Global vector (n_dofs,) from element vectors (E, 3A)."""
        return np.bincount(self.element_dofs.ravel(), weights=fe.ravel(), minlength=self.n_dofs)

    def assemble_matrix(self, ke: np.ndarray) -> sp.csr_matrix:
        """Global CSR matrix from element matrices (E, 3A, 3A), on the fixed pattern."""
        return self.csr(np.bincount(self.scatter, weights=ke.ravel(), minlength=self.nnz))

    def csr(self, data: np.ndarray) -> sp.csr_matrix:
        """The CSR matrix with values ``data`` (nnz,) on the fixed pattern, flagged
        canonical (sorted, no duplicates: true by construction), which spares its users
        scipy's O(nnz) check."""
        return csr_on_pattern(data, self.indptr, self.indices, (self.n_dofs,) * 2)

    def chunks(self):
        """Slices of at most ``chunk`` elements covering all elements."""
        for start in range(0, self.n_elements, self.chunk):
            yield slice(start, min(start + self.chunk, self.n_elements))


@dataclass(frozen=True)
class BlockScatter:
    """Where the compiled kernel adds the element stiffness entries: straight into the
    free-free block H_ff and the free-clamped block H_fc of the tangent, whose rows are
    the free dofs and whose columns the free / clamped dofs, each in ascending order
    (solver.nonlinear.FreeBlocks' layout). The clamps hold whole nodes, so both blocks
    keep the pattern's dense 3×3 node blocks.

    row (N,): the first row 3·(free node number) of each node in the blocks, −1 for a
    clamped node (its rows are not assembled); pos3 (E, A, A): for node b in the row of
    node a of element e, ≥ 0 the offset of its three columns in H_ff's row, else −1 −
    the offset in H_fc's; indptr_ff / indptr_fc: the blocks' CSR row pointers; nnz_ff,
    nnz_fc: their entries.
    """

    row: np.ndarray
    pos3: np.ndarray
    indptr_ff: np.ndarray
    indptr_fc: np.ndarray
    nnz_ff: int
    nnz_fc: int


def block_scatter(assembly: HexAssembly, order: np.ndarray, free: np.ndarray,
                  indptr_ff: np.ndarray, indptr_fc: np.ndarray) -> BlockScatter:
    """The :class:`BlockScatter` of ``assembly``'s pattern into the free blocks: order
    (nnz,) the permutation that puts each entry of the pattern at its place in H_ff's
    data (first), H_fc's (next) or after them (the clamped rows); free: the free dofs,
    ascending (whole nodes); indptr_ff / indptr_fc: the blocks' row pointers.
    ValueError when the blocks are not made of the pattern's node blocks."""
    a = assembly
    n_ff = int(indptr_ff[-1])
    node_free = np.zeros(a.n_nodes, dtype=bool)
    node_free[free[::3] // 3] = True
    if free.size != 3 * int(node_free.sum()) or np.any(
            free != (3 * np.flatnonzero(node_free)[:, None] + np.arange(3)).ravel()):
        raise ValueError("the free dofs are not whole nodes")
    row = np.full(a.n_nodes, -1, dtype=np.int64)
    row[node_free] = 3 * np.arange(int(node_free.sum()))
    ra = row[a.cells]  # (E, A)
    full_rows = 3 * a.cells[:, :, None] + np.arange(3)  # (E, A, 3) rows in the pattern
    target = order[a.indptr[full_rows][:, :, :, None] + a.pos3[:, :, None, :]]  # (E,A,3,A)
    safe = np.where(ra >= 0, ra, 0)[:, :, None] + np.arange(3)  # (E, A, 3)
    in_ff = target < n_ff
    offset = np.where(in_ff, target - indptr_ff[safe][..., None],
                      -1 - (target - n_ff - indptr_fc[safe][..., None]))
    kept = ra >= 0
    # the three rows of a node share their columns: one offset per (e, a, b)
    if not np.all((offset == offset[:, :, :1])[kept]):
        raise ValueError("the blocks' rows do not keep the pattern's node blocks")
    # int32 as the pattern's own pos3 (an offset within one row): the kernel reads one
    # per node pair, and a single dtype keeps it one compiled specialisation
    pos3 = np.where(kept[:, :, None], offset[:, :, 0], 0).astype(np.int32)
    return BlockScatter(row, np.ascontiguousarray(pos3), indptr_ff.astype(np.int64),
                        indptr_fc.astype(np.int64), n_ff, int(indptr_fc[-1]))


@dataclass
class ElementResult:
    """Output of the element kernel on a chunk of elements.

    energy (E,) N·mm (inf where inadmissible); force (E, 3A) N; stiffness (E, 3A, 3A)
    N/mm or None; admissible: all J > 0 and finite; max_pressure: max |p_h| over the
    quadrature points, MPa.
    """

    energy: np.ndarray
    force: np.ndarray | None
    stiffness: np.ndarray | None
    admissible: bool
    max_pressure: float = math.nan


def deformation_gradient(grad: np.ndarray, ue: np.ndarray) -> np.ndarray:
    """Displacement gradients H = Grad u, (E, Q, 3, 3), from dN/dX (E, Q, A, 3) and
    element displacements (E, A, 3)."""
    return np.einsum("eai,eqaJ->eqiJ", ue, grad, optimize=True)


def inverse_3x3(F: np.ndarray, J: np.ndarray) -> np.ndarray:
    """F⁻¹ = adj(F) / J for (..., 3, 3) arrays, given J = det F (explicit cofactors:
    several times faster than batched LAPACK on millions of 3×3 matrices)."""
    a = np.empty_like(F)
    a[..., 0, 0] = F[..., 1, 1] * F[..., 2, 2] - F[..., 1, 2] * F[..., 2, 1]
    a[..., 0, 1] = F[..., 0, 2] * F[..., 2, 1] - F[..., 0, 1] * F[..., 2, 2]
    a[..., 0, 2] = F[..., 0, 1] * F[..., 1, 2] - F[..., 0, 2] * F[..., 1, 1]
    a[..., 1, 0] = F[..., 1, 2] * F[..., 2, 0] - F[..., 1, 0] * F[..., 2, 2]
    a[..., 1, 1] = F[..., 0, 0] * F[..., 2, 2] - F[..., 0, 2] * F[..., 2, 0]
    a[..., 1, 2] = F[..., 0, 2] * F[..., 1, 0] - F[..., 0, 0] * F[..., 1, 2]
    a[..., 2, 0] = F[..., 1, 0] * F[..., 2, 1] - F[..., 1, 1] * F[..., 2, 0]
    a[..., 2, 1] = F[..., 0, 1] * F[..., 2, 0] - F[..., 0, 0] * F[..., 2, 1]
    a[..., 2, 2] = F[..., 0, 0] * F[..., 1, 1] - F[..., 0, 1] * F[..., 1, 0]
    return a / J[..., None, None]


def mixed_neo_hookean(law: mat.NeoHookean, grad: np.ndarray, dV: np.ndarray,
                      modes: np.ndarray, mass_inv: np.ndarray, ue: np.ndarray,
                      want_force: bool = True, want_stiffness: bool = False,
                      grad_aqj: np.ndarray | None = None,
                      pressure_geometric: bool = True,
                      stiffness_out: np.ndarray | None = None) -> ElementResult:
    """Condensed mixed neo-Hookean element energies, forces, stiffnesses (one pass).

    grad (E, Q, A, 3) dN/dX; dV (E, Q) mm³; modes (Q, P) pressure modes at the
    quadrature points; mass_inv (E, P, P) inverse element pressure mass matrices, 1/mm³;
    ue (E, A, 3) element displacements, mm; grad_aqj: optional copy of grad laid out
    (E, A, Q·3) (saves a transpose per call). See ``solver.material`` for the energy.
    pressure_geometric=False leaves out the geometric stiffness of the pressure,
    p_h ∂²J/∂F² (the p_h J terms of c3 and c4 below): the exact Hessian minus that term,
    for Newton iterations far from equilibrium (see ``solver.hyperelastic``).
    stiffness_out: optional (E, 3A, 3A) array the stiffness is written into (the
    caller's slice of all elements' matrices: saves a copy of the largest array).

    The stiffness never forms the fourth-order tangent: with G_a = dN_a/dX, the spatial
    gradients g_a = F⁻ᵀ G_a and f_a = F G_a, the tangent of ``material`` contracts to

        K[(a,i),(b,k)] = Σ_q dV [ c1 δ_ik G_a·G_b + c2 (f_ai g_bk + g_ai f_bk)
                                  + c3 g_ai g_bk + c4 g_ak g_bi ]  +  K b_eᵀ M_e⁻¹ b_e

    with c1 = μJ^{-2/3}, c2 = −2/3 c1, c3 = 2/9 c1 I1 + p_h J, c4 = 1/3 c1 I1 − p_h J.
    The c2, c3 and pressure terms are one stacked matmul Lᵀ R over an inner dimension
    of 2Q + P, with L = [f; g; b] and R = [c2 g; c2 f + c3 g; K M⁻¹ b]; the c4 term (its
    component indices swapped) and the c1 term (block diagonal in the components) are
    two smaller ones. Every pass over the (E, 3A, 3A) array costs as much as a matmul
    here, so fewer, longer matmuls are faster (benchmarks/newton.py assembly).
    """
    ne, nq, na, _ = grad.shape
    H = deformation_gradient(grad, ue)
    F = H + np.eye(3)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        jm1 = mat.det_minus_one(H)  # J − 1 without cancellation
        J = 1.0 + jm1
        admissible = bool(np.all(J > 0) and np.all(np.isfinite(J)))
        # μ/2 [(J^{-2/3} − 1) I1 + (I1 − 3)]: no O(1) difference (solver.fused_kernel)
        i1m3 = 2.0 * np.einsum("eqii->eq", H) + np.einsum("eqij,eqij->eq", H, H)
        e23 = np.expm1((-2.0 / 3.0) * np.log1p(jm1))
        i1 = 3.0 + i1m3
        jm23 = 1.0 + e23
        w_iso = 0.5 * law.shear_modulus * (e23 * i1 + i1m3)
        g = np.einsum("qp,eq->ep", modes, jm1 * dV)  # ∫ q (J − 1) dV, (E, P)
        mg = np.einsum("epr,er->ep", mass_inv, g)  # M⁻¹ g
        energy = (w_iso * dV).sum(axis=1) + 0.5 * law.bulk_modulus * np.einsum("ep,ep->e", g, mg)
    if not admissible:
        bad = ~(J > 0).all(axis=1) | ~np.isfinite(energy)
        energy = np.where(bad, np.inf, energy)
    ph = law.bulk_modulus * (mg @ modes.T)  # condensed pressure p_h, MPa, (E, Q)
    max_pressure = float(np.abs(ph).max(initial=0.0))
    if not (want_force or want_stiffness):
        return ElementResult(energy, None, None, admissible, max_pressure)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        Finv = inverse_3x3(F, J)
        c1 = law.shear_modulus * jm23
        # P = c1 (F − I1/3 F⁻ᵀ) + p_h J F⁻ᵀ, so P·G_a = c1 f_a + (p_h J − c1 I1/3) g_a
        gs = np.matmul(grad, Finv)  # g_a = F⁻ᵀ G_a: [e,q,a,i] = Σ_J G_aJ F⁻¹_Ji
        fs = np.matmul(grad, np.swapaxes(F, -1, -2))  # f_a = F G_a
        pj = ph * J
        wf = (c1 * dV)[..., None, None]
        wg = ((pj - c1 * i1 / 3.0) * dV)[..., None, None]
        force = (wf * fs + wg * gs).sum(axis=1).reshape(ne, 3 * na)
        if not want_stiffness:
            return ElementResult(energy, force, None, admissible, max_pressure)
        m = 3 * na
        gv = gs.reshape(ne, nq, m)
        fv = fs.reshape(ne, nq, m)
        pg = pj if pressure_geometric else 0.0
        c2 = ((-2.0 / 3.0) * c1 * dV)[..., None]
        c3 = (((2.0 / 9.0) * c1 * i1 + pg) * dV)[..., None]
        c4 = ((c1 * i1 / 3.0 - pg) * dV)[..., None]
        # b_p = ∫ q_p J g dV: the rank-P term of the condensed pressure, K bᵀ M⁻¹ b
        b = np.matmul((modes.T[None] * (J * dV)[:, None, :]), gv)  # (E, P, 3A)
        left = np.concatenate([fv, gv, b], axis=1)
        right = np.concatenate(
            [c2 * gv, c2 * fv + c3 * gv, law.bulk_modulus * np.matmul(mass_inv, b)], axis=1)
        if stiffness_out is not None and not stiffness_out.flags.c_contiguous:
            raise ValueError("stiffness_out must be C-contiguous (it is reshaped in place)")
        K = np.matmul(np.swapaxes(left, 1, 2), right, out=stiffness_out)
        w4 = np.matmul(np.swapaxes(gv, 1, 2), c4 * gv).reshape(ne, na, 3, na, 3)
        K5 = K.reshape(ne, na, 3, na, 3)
        K5 += w4.transpose(0, 1, 4, 3, 2)  # c4 g_ak g_bi: swap the component indices
        if grad_aqj is None:
            grad_aqj = grad.transpose(0, 2, 1, 3).reshape(ne, na, nq * 3)
        gw = grad_aqj * np.repeat(c1 * dV, 3, axis=1)[:, None, :]
        S = np.matmul(gw, np.swapaxes(grad_aqj, 1, 2))  # Σ_q c1 dV G_a·G_b, (E, A, A)
        for i in range(3):
            K5[:, :, i, :, i] += S
    return ElementResult(energy, force, K, admissible, max_pressure)


def evaluate_numpy(assembly: HexAssembly, law: mat.NeoHookean, modes: np.ndarray,
                   mass_inv: np.ndarray, u: np.ndarray, level: int,
                   pressure_geometric: bool = True, map_chunks=map) -> dict:
    """The numpy reference of ``solver.fused_kernel.evaluate`` (same arguments and
    result): :func:`mixed_neo_hookean` over the element chunks, then the element
    vectors and matrices summed into the global ones. ``map_chunks(fn, chunks)``: the
    map that runs the chunks (FERod passes a thread pool's); the sums are taken in chunk
    order whatever runs them."""
    a = assembly
    ue = a.gather(np.asarray(u, dtype=float))
    force = np.empty((a.n_elements, 3 * a.n_local_nodes)) if level >= 1 else None
    stiff = (np.empty((a.n_elements, 3 * a.n_local_nodes, 3 * a.n_local_nodes))
             if level >= 2 else None)

    def kernel(sl):
        return sl, mixed_neo_hookean(
            law, a.grad[sl], a.dV[sl], modes, mass_inv[sl], ue[sl],
            want_force=level >= 1, want_stiffness=level >= 2, grad_aqj=a.grad_aqj[sl],
            pressure_geometric=pressure_geometric,
            stiffness_out=stiff[sl] if level >= 2 else None)

    energy, admissible, max_pressure = 0.0, True, 0.0
    for sl, r in map_chunks(kernel, list(a.chunks())):
        energy += float(r.energy.sum())
        admissible &= r.admissible
        max_pressure = max(max_pressure, r.max_pressure)
        if level >= 1:
            force[sl] = r.force
    out = {"level": level, "energy": energy if admissible else math.inf,
           "admissible": admissible, "max_pressure": max_pressure}
    if not math.isfinite(out["energy"]):
        out["energy"] = math.inf
    if level >= 1:
        out["gradient"] = a.assemble_vector(force)
    if level >= 2:
        out["hessian"] = a.assemble_matrix(stiff)
    return out


def contract_tangent(grad: np.ndarray, D: np.ndarray) -> np.ndarray:
    """K[e, (a,i), (b,k)] = Σ_q Σ_JL grad[e,q,a,J] D[e,q,i,J,k,L] grad[e,q,b,L].

    Two stacked matmuls (BLAS): first over J at each quadrature point, then over
    (q, L) at once per element, which is where the flops are (≈ 1 MFlop per hex27).
    """
    ne, nq, na, _ = grad.shape
    Dt = D.transpose(0, 1, 3, 2, 4, 5).reshape(ne, nq, 3, 27)  # [e,q,J,(i,k,L)]
    T = np.matmul(grad, Dt)  # [e,q,a,(i,k,L)]
    T = T.reshape(ne, nq, na * 9, 3).transpose(0, 2, 1, 3).reshape(ne, na * 9, nq * 3)
    G = grad.transpose(0, 1, 3, 2).reshape(ne, nq * 3, na)  # [e,(q,L),b]
    K = np.matmul(T, G)  # [e,(a,i,k),b]
    return K.reshape(ne, na, 3, 3, na).transpose(0, 1, 2, 4, 3).reshape(ne, 3 * na, 3 * na)
