"""The compiled, fused element kernel (solver.fused_kernel) against the numpy reference
(solver.assembly.evaluate_numpy), against finite differences of itself, and the fixed
sparsity pattern and element colours it adds into.

Coarse two-coil helices (60 elements; hex27 with 27 Gauss points and the P1 pressure,
hex8 with 8 points and P0) at a random state of |u| ~ 0.01 mm against elements ~0.5
mm: J stays positive, and K(J − 1) gives pressures up to ~700 μ, so the pressure terms
dominate as they do in a load step's predictor.

Tolerances. Kernel against reference: 1e-12 relative to the largest entry. The two
compute the same sums in a different order (numpy's BLAS blocks and pairwise sums
against the kernel's row loops, vectorised with reassociation and fused
multiply-adds), so they agree to round-off, ~eps × (number of terms) × (the size of
the terms over the size of the sum); measured 2e-16 to 1.1e-15 here. 1e-12 leaves
three orders of magnitude for cancellation and still fails any wrong term, which is
O(1e-3..1) relative. Finite differences: central, step h = 1e-6 along a random
direction of unit entries (mm), truncation O(h²) (measured 6e-10 relative for the
energy, 3e-11 for the gradient) and round-off ~eps·|Π|/h (~2e-8 N·mm against g·d of
order 10² N·mm); 1e-7 relative fails a wrong term by four orders of magnitude.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from casemodel.case import Geometry, Material, MeshSpec
from mesh.helix import build_rod_mesh
from solver import assembly as asm
from solver import fused_kernel
from solver.hyperelastic import FERod

GEOMETRY = Geometry(radius=2.0, pitch=3.0, thickness=1.0, coils=2.0)
ROUND_OFF = 1e-12  # kernel against reference (module docstring)
FD_STEP, FD_TOLERANCE = 1e-6, 1e-7


@pytest.fixture(scope="module", params=[2, 1], ids=["hex27", "hex8"])
def rod(request):
    spec = MeshSpec(order=request.param, core_divisions=1, ring_divisions=1,
                    elements_per_coil=6)
    return FERod(build_rod_mesh(GEOMETRY, spec), GEOMETRY, Material(), tangent="exact")


@pytest.fixture(scope="module")
def state(rod):
    return 0.01 * np.random.default_rng(rod.assembly.order).standard_normal(rod.n_dofs)


def _numba(rod, u, level, geometric=True, threads=1):
    return fused_kernel.evaluate(rod.assembly, rod.law, rod.modes, rod.mass_inv, u, level,
                                 geometric, threads=threads)


def _numpy(rod, u, level, geometric=True):
    return asm.evaluate_numpy(rod.assembly, rod.law, rod.modes, rod.mass_inv, u, level,
                              geometric)


def _max_rel(a, b) -> float:
    """max |a − b| / max |b| for vectors or sparse matrices."""
    if sp.issparse(b):
        return float(abs(a - b).max() / abs(b).max())
    return float(np.abs(a - b).max() / np.abs(b).max())


@pytest.mark.parametrize("geometric", [True, False])
def test_kernel_equals_the_numpy_reference(rod, state, geometric):
    """Energy, gradient, tangent (with and without the pressure's geometric
    stiffness) and the max pressure, to round-off; the state has large pressures."""
    new, ref = _numba(rod, state, 2, geometric), _numpy(rod, state, 2, geometric)
    assert ref["max_pressure"] > 100 * rod.law.shear_modulus
    assert new["energy"] == pytest.approx(ref["energy"], rel=ROUND_OFF)
    assert new["max_pressure"] == pytest.approx(ref["max_pressure"], rel=ROUND_OFF)
    assert _max_rel(new["gradient"], ref["gradient"]) <= ROUND_OFF
    assert _max_rel(new["hessian"], ref["hessian"]) <= ROUND_OFF
    assert new["admissible"] and ref["admissible"]


def test_tangent_is_symmetric_entry_for_entry(rod, state):
    """The element stiffness is computed on its upper triangle and mirrored, and the
    entries (r, c) and (c, r) receive the same element values in the same (colour)
    order: the tangent is symmetric exactly, not merely to round-off."""
    h = _numba(rod, state, 2)["hessian"]
    assert (h != h.T).nnz == 0
    assert h.has_canonical_format and h.has_sorted_indices
    h_check = h.copy()
    h_check.has_canonical_format = False  # scipy's own check of the flags we set
    h_check.sum_duplicates()
    assert np.array_equal(h_check.indices, h.indices)


def test_gradient_and_tangent_match_finite_differences(rod, state):
    d = np.random.default_rng(11).standard_normal(rod.n_dofs)
    full = _numba(rod, state, 2)
    plus, minus = _numba(rod, state + FD_STEP * d, 1), _numba(rod, state - FD_STEP * d, 1)
    slope = full["gradient"] @ d
    assert (plus["energy"] - minus["energy"]) / (2 * FD_STEP) == pytest.approx(
        slope, rel=FD_TOLERANCE)
    hd = full["hessian"] @ d
    fd = (plus["gradient"] - minus["gradient"]) / (2 * FD_STEP)
    assert np.linalg.norm(fd - hd) <= FD_TOLERANCE * np.linalg.norm(hd)


def test_lower_levels_give_the_same_bits_as_the_full_pass(rod, state):
    """The energy-only and gradient-only passes (line searches, the energy descent)
    are the first part of the tangent's pass: identical values, not just close."""
    full = _numba(rod, state, 2)
    assert _numba(rod, state, 0)["energy"] == full["energy"]
    gradient_only = _numba(rod, state, 1)
    assert gradient_only["energy"] == full["energy"]
    assert np.array_equal(gradient_only["gradient"], full["gradient"])
    assert "hessian" not in gradient_only


def test_result_does_not_depend_on_the_thread_count(rod, state):
    """One colour at a time, no two threads add into one entry and each entry gets its
    contributions in colour order, so 1 and 2 threads give the same bits."""
    one, two = _numba(rod, state, 2, threads=1), _numba(rod, state, 2, threads=2)
    assert one["energy"] == two["energy"]
    assert np.array_equal(one["gradient"], two["gradient"])
    assert np.array_equal(one["hessian"].data, two["hessian"].data)


def test_natural_state_has_exactly_no_energy_and_no_forces(rod):
    """At u = 0 (F = I, J = 1, I1 = 3) every term of the energy and of P·G_a is an exact
    zero, whatever the compiler fuses: Newton's convergence test at the natural state
    (solver.newton, the paths' start) must see 0, not round-off."""
    r = _numba(rod, np.zeros(rod.n_dofs), 1)
    assert r["energy"] == 0.0 and r["max_pressure"] == 0.0
    assert not np.any(r["gradient"])


def test_inverted_element_gives_infinite_energy(rod):
    u = np.zeros(rod.n_dofs)
    node = rod.rod_mesh.cells[0, -1]
    u[3 * node:3 * node + 3] = [5.0, 0.0, 0.0]  # pushed through the element's faces
    r = _numba(rod, u, 1)
    assert r["energy"] == np.inf and not r["admissible"]
    assert _numba(rod, np.full(rod.n_dofs, np.nan), 0)["energy"] == np.inf


def test_pattern_and_scatter_equal_scipys_coo_to_csr(rod, state):
    """The node-block pattern (assembly.node_pattern / dof_pattern) and the kernel's
    additions into it, against scipy summing the numpy element matrices from COO
    triplets: an independent check of the pattern both kernels share."""
    a = rod.assembly
    r = asm.mixed_neo_hookean(rod.law, a.grad, a.dV, rod.modes, rod.mass_inv,
                              a.gather(state), want_stiffness=True)
    rows = np.repeat(a.element_dofs, a.element_dofs.shape[1], axis=1).ravel()
    cols = np.tile(a.element_dofs, (1, a.element_dofs.shape[1])).ravel()
    coo = sp.coo_matrix((r.stiffness.ravel(), (rows, cols)), shape=(a.n_dofs,) * 2).tocsr()
    coo.sum_duplicates()
    coo.sort_indices()
    h = _numba(rod, state, 2)["hessian"]
    assert np.array_equal(h.indptr, coo.indptr) and np.array_equal(h.indices, coo.indices)
    assert _max_rel(h, coo) <= ROUND_OFF


def test_elements_of_one_colour_share_no_node(rod):
    """The colours (HexAssembly.colours, greedy): an element shares no node with
    another of its colour, and a node with at least one of each lower colour (else the
    greedy choice would have taken that colour); colour_elements lists each once."""
    a = rod.assembly
    assert np.array_equal(np.sort(a.colour_elements), np.arange(a.n_elements))
    assert np.array_equal(a.colours[a.colour_elements],
                          np.repeat(np.arange(a.colour_ptr.size - 1), np.diff(a.colour_ptr)))
    incidence = sp.csr_matrix((np.ones(a.cells.size), a.cells.ravel(),
                               np.arange(0, a.cells.size + 1, a.cells.shape[1])))
    neighbours = (incidence @ incidence.T).astype(bool).astype(float)  # self included
    n_colours = a.colours.max() + 1
    one_hot = sp.csr_matrix((np.ones(a.n_elements), a.colours, np.arange(a.n_elements + 1)),
                            shape=(a.n_elements, n_colours))
    per_colour = (neighbours @ one_hot).toarray()  # neighbours of each colour
    own = per_colour[np.arange(a.n_elements), a.colours]
    assert np.all(own == 1)  # itself only
    lower = np.arange(n_colours)[None, :] < a.colours[:, None]
    assert np.all(per_colour[lower] > 0)


def test_fe_rod_uses_the_kernel_and_keeps_the_reference(rod, state):
    """FERod (kernel='numba', the default) and FERod(kernel='numpy') agree, and a bad
    kernel name is refused with the allowed ones."""
    ref = FERod(rod.rod_mesh, GEOMETRY, Material(), tangent="exact", kernel="numpy")
    e, g, h = rod.energy_gradient_hessian(state)
    e_ref, g_ref, h_ref = ref.energy_gradient_hessian(state)
    assert e == pytest.approx(e_ref, rel=ROUND_OFF)
    assert _max_rel(g, g_ref) <= ROUND_OFF and _max_rel(h, h_ref) <= ROUND_OFF
    with pytest.raises(ValueError, match="allowed 'numba', 'numpy'"):
        FERod(rod.rod_mesh, GEOMETRY, Material(), kernel="fortran")


def test_tangent_assembled_into_the_free_blocks_equals_the_split(rod, state):
    """FreeBlocks.tangent on the FE rod: after the first split has mapped the pattern,
    the kernel adds the entries straight into H_ff and H_fc (no whole matrix is
    assembled: ``hessian`` is not called), and the blocks hold the split's numbers
    bit for bit (each entry receives its element contributions in the same order either
    way), on the blocks' own index arrays."""
    from solver.nonlinear import FreeBlocks

    blocks = FreeBlocks(rod.n_dofs, rod.clamped)
    whole = rod.hessian
    first = blocks.tangent(rod, state)  # maps the pattern from a whole Hessian
    calls = []
    rod.hessian = lambda x: calls.append(x) or whole(x)
    try:
        for u in (state, 1.5 * state):  # the second through the cached scatter
            h_ff, h_fc = blocks.tangent(rod, u)
            split_ff, split_fc = blocks.split(whole(u))
            assert np.array_equal(h_ff.data, split_ff.data)
            assert np.array_equal(h_fc.data, split_fc.data)
            assert h_ff.indices is split_ff.indices and h_fc.indptr is split_fc.indptr
    finally:
        del rod.hessian
    assert not calls
    assert np.array_equal(first[0].data, blocks.split(whole(state))[0].data)
    free, clamped = blocks.free, blocks.clamped
    dense = whole(state).toarray()
    assert np.array_equal(first[1].toarray(), dense[np.ix_(free, clamped)])
