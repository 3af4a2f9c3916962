"""Transfer of nodal fields between two meshes of the same rod (mesh/transfer.py)."""

import numpy as np
import pytest

from casemodel.case import Geometry, MeshSpec
from mesh.helix import build_rod_mesh
from mesh.transfer import transfer_nodal_field

RIGHT = Geometry(radius=3.9, pitch=4.7, thickness=1.7, coils=2.5)
COARSE = MeshSpec(core_divisions=1, ring_divisions=1, elements_per_coil=8)
FINE = MeshSpec(core_divisions=2, ring_divisions=1, elements_per_coil=12)


@pytest.fixture(scope="module")
def meshes():
    return build_rod_mesh(RIGHT, COARSE), build_rod_mesh(RIGHT, FINE)


def _linear(m):
    """A field linear in the rod coordinates (s, u, v), 3 components."""
    s, (u, v) = m.arclength, m.section.T
    return np.column_stack([0.3 * s + u - 2.0 * v, 5.0 - 0.01 * s + 4.0 * u, v])


def test_linear_fields_are_carried_exactly_both_ways(meshes):
    # exact up to rounding of the barycentric weights (values ~ 70, eps·70·10 ~ 1e-13),
    # also on the rim nodes, which lie outside the coarse polygon of the section
    coarse, fine = meshes
    assert np.abs(transfer_nodal_field(coarse, _linear(coarse), fine) - _linear(fine)).max() < 1e-10
    assert np.abs(transfer_nodal_field(fine, _linear(fine), coarse) - _linear(coarse)).max() < 1e-10


def test_smooth_field_error_falls_with_the_source_spacing(meshes):
    # the reference positions themselves, X = r(s) + u N(s) + v B(s): linear
    # interpolation over tetrahedra errs by O(h²) (h_s² from the curved centerline,
    # h_s·h_u from the turning section), so halving every spacing of the source must
    # cut the error ~4× asymptotically; a first-order transfer would cut it 2×. Measured
    # into a 3·2·20 mesh: 6.1× from 1·1·8 to 2·2·16, 4.3× from 2·2·16 to 4·4·32; into
    # this 2·1·12 mesh 9×, the coarsest source not yet asymptotic: only the lower bound
    coarse, fine = meshes
    finer = build_rod_mesh(RIGHT, MeshSpec(core_divisions=2, ring_divisions=2,
                                           elements_per_coil=16))
    e1 = np.abs(transfer_nodal_field(coarse, coarse.points, fine) - fine.points).max()
    e2 = np.abs(transfer_nodal_field(finer, finer.points, fine) - fine.points).max()
    assert e1 < 0.5  # mm, against a coil radius of 3.9
    assert e1 / e2 > 3.0


def test_wrong_field_size_is_refused(meshes):
    coarse, fine = meshes
    with pytest.raises(ValueError, match="rows"):
        transfer_nodal_field(coarse, fine.points, fine)
