"""Clamp loads from the stress (solver/tractions.py: band integral; solver/face_traction.py:
pointwise face integral).

Checked against: a homogeneous deformation (the traction is the closed-form P·N, the
moment follows from the face's centroid or the band's weighted centroid), the exact
finite torsion of an incompressible neo-Hookean cylinder, and the residual reactions on
a helix under mesh refinement.
"""

import math

import numpy as np
import pytest

from casemodel.case import case_from_dict
from mesh.helix import build_rod_mesh
from solver.hyperelastic import FERod
from solver.path import PathControls, follow_path
from solver.tractions import (
    BAND_FRACTION,
    clamp_faces,
    clamp_traction_loads,
)


def _model(geometry, mesh):
    case = case_from_dict({"geometry": geometry, "mesh": mesh})
    rod_mesh = build_rod_mesh(case.geometry, case.mesh)
    return case, rod_mesh, FERod(rod_mesh, case.geometry, case.material)


CYLINDER = {"radius": 0.0, "pitch": 4.0, "thickness": 1.7, "coils": 1.0}
COARSE = {"core_divisions": 1, "ring_divisions": 1, "elements_per_coil": 2}


def _neo_hookean_P(F, mu, kappa):
    """P of the mixed energy for a homogeneous F, where the condensed pressure is exactly
    K (J − 1): μ J^{-2/3} (F − I1/3 F⁻ᵀ) + K (J − 1) J F⁻ᵀ (written out independently)."""
    J = np.linalg.det(F)
    FiT = np.linalg.inv(F).T
    return mu * J ** (-2 / 3) * (F - np.trace(F.T @ F) / 3 * FiT) + kappa * (J - 1) * J * FiT


@pytest.mark.parametrize("order", [1, 2])
def test_homogeneous_deformation_gives_the_closed_form_loads(order):
    case, rod_mesh, model = _model(CYLINDER, {**COARSE, "order": order})
    F = np.array([[1.0, 0.02, 0.05], [0.01, 0.98, -0.04], [0.0, 0.03, 1.1]])
    x = (rod_mesh.points @ F.T - rod_mesh.points).ravel()
    loads = clamp_traction_loads(model, x)
    P = _neo_hookean_P(F, case.material.shear_modulus, case.material.bulk_modulus)
    L = case.geometry.length
    # the straight prism's face area from its volume (independent of the face quadrature)
    area = model.assembly.volume / L
    t_top = P @ np.array([0.0, 0.0, 1.0]) * area  # uniform traction × area, N

    def moment(lever):  # (F (0, 0, lever)) × t_top, about z
        fx = F @ np.array([0.0, 0.0, lever])
        return fx[0] * t_top[1] - fx[1] * t_top[0]

    # face: ∫ x dA = F ∫ X dA = F (0, 0, L) A on the top face, 0 on the bottom face;
    # round-off only: the integrands are polynomials the face rule integrates exactly
    assert loads["tension_face"] == pytest.approx(t_top[2], rel=1e-10)
    assert loads["tension_face_bottom"] == pytest.approx(-t_top[2], rel=1e-10)
    assert loads["torque_face"] == pytest.approx(moment(L), rel=1e-9)
    assert abs(loads["torque_face_bottom"]) < 1e-10 * abs(moment(L))
    # band: ∫ P ∇w dV = P ∮ w N dA, the lateral part cancelling on the symmetric section;
    # the moment's lever is the band's w′-weighted centroid, L − ℓ/2 at the top and ℓ/2
    # at the bottom (this homogeneous state is not an equilibrium with free sides, so
    # the band is not the face load here: the test checks the band's geometry and that
    # the element rule integrates the polynomial weight exactly)
    ell = BAND_FRACTION * L
    assert loads["tension_traction"] == pytest.approx(t_top[2], rel=1e-10)
    assert loads["tension_traction_bottom"] == pytest.approx(-t_top[2], rel=1e-10)
    assert loads["torque_traction"] == pytest.approx(moment(L - ell / 2), rel=1e-9)
    assert loads["torque_traction_bottom"] == pytest.approx(-moment(ell / 2), rel=1e-9)


def test_face_area_vectors_are_outward_and_cover_the_section():
    # helix: the end faces are normal to the tangent, which points out of the top face
    case, rod_mesh, _ = _model({"coils": 1.0}, {**COARSE, "elements_per_coil": 12})
    g = case.geometry
    tangent = np.array([0.0, g.radius, g.c]) / math.hypot(g.radius, g.c)  # θ = 0 and 2π
    for group, sign in (("bottom", -1.0), ("top", 1.0)):
        faces = clamp_faces(rod_mesh, group)
        total = faces.area.sum(axis=(0, 1))
        # a plane face: |Σ N dA| equals the area; 1.5 %: the 5-element O-grid's
        # quadratic arcs cut off about 1.2 % of the circle π d²/4
        assert np.linalg.norm(total) == pytest.approx(faces.reference_area, rel=1e-12)
        assert total / np.linalg.norm(total) == pytest.approx(sign * tangent, abs=1e-12)
        assert faces.reference_area == pytest.approx(g.area, rel=0.015)


def _follow(model, geometry, path, h):
    ctl = PathControls(initial_step=h, max_step=h, min_step=1e-5, n_scale=1.0,
                       z_scale=geometry.length)
    return follow_path(model, path, ctl, stability=False, linear_solver="superlu").last


def test_finite_torsion_of_a_cylinder_matches_the_exact_solution():
    # Incompressible neo-Hookean cylinder twisted by ψ per length at fixed length:
    # τ_θz = μ ψ r, so M = μ ψ ∫ r² dA and N = −μ ψ² ∫ r² dA / 2 (Poynting effect;
    # Rivlin's exact solution). ∫ r² dA is taken on the mesh's own face so that the
    # 2 % polar-moment deficit of the coarse section is not counted as an error.
    case, rod_mesh, model = _model(CYLINDER, COARSE)
    g = case.geometry
    dn = 0.05  # turns over L = 4 mm: surface shear ψ d/2 = 0.067
    record = _follow(model, g, [(1.0, g.z0), (1.0 + dn, g.z0)], h=0.02)
    faces = clamp_faces(rod_mesh, "top")
    xq = np.einsum("fqa,fai->fqi", faces.phi, rod_mesh.points[rod_mesh.cells[faces.elements]])
    polar = float((np.linalg.norm(faces.area, axis=-1) * (xq[..., 0] ** 2 + xq[..., 1] ** 2))
                  .sum())
    psi = 2 * math.pi * dn / g.length
    mu = case.material.shear_modulus
    m_exact, n_exact = mu * psi * polar, -0.5 * mu * psi**2 * polar
    loads = clamp_traction_loads(model, record.x)
    # measured on this 10-element mesh: band 0.04 % (M) and 0.05 % (T) off, the
    # reactions 0.03 % and 0.09 %, the face integral 0.2 % and 0.4 %; K = 2000 μ
    # instead of ∞ contributes ~1e-4
    assert loads["torque_traction"] == pytest.approx(m_exact, rel=0.003)
    assert loads["tension_traction"] == pytest.approx(n_exact, rel=0.005)
    assert loads["torque_face"] == pytest.approx(m_exact, rel=0.01)
    assert loads["tension_face"] == pytest.approx(n_exact, rel=0.01)
    assert record.loads.torque == pytest.approx(m_exact, rel=0.003)
    assert record.loads.tension == pytest.approx(n_exact, rel=0.005)
    assert loads["torque_traction_bottom"] == pytest.approx(-loads["torque_traction"], rel=0.01)


def test_traction_approaches_the_reactions_under_refinement_on_a_helix():
    # A 1-coil helix unwound by 0.01 turn on the coarsest section (5 elements), refined
    # along the rod. The axial loads are small resultants of much larger bending stresses
    # (T ≈ 7e-5 N against ∫|σ| dA ≈ 2e-2 N), so a stress-based load is a sensitive
    # measure of the stress error. Measured (band − reaction)/reaction at 8/12/18/24
    # elements per coil: M −8.1 %, −2.0 %, −0.44 %, −0.14 % (≈ h^3.7: the moment
    # imbalance of the discrete stress, module docstring of solver/tractions.py; a 2/2
    # section gives the same figures, so the axial resolution of the coil is what counts);
    # T −0.28 %, +0.10 %, +0.061 %, +0.026 %. The pointwise face integral: M +260 %,
    # +130 %, +52 %, +22 % — the singular clamp edge (kept as a diagnostic).
    diffs, reactions, face = [], [], []
    for epc in (8, 12, 18):
        case, rod_mesh, model = _model({"coils": 1.0}, {**COARSE, "elements_per_coil": epc})
        g = case.geometry
        record = _follow(model, g, [(1.0, g.z0), (0.99, g.z0)], h=0.1)
        loads = clamp_traction_loads(model, record.x)
        r = record.loads
        diffs.append((abs(loads["torque_traction"] / r.torque - 1),
                      abs(loads["tension_traction"] / r.tension - 1)))
        face.append(abs(loads["torque_face"] / r.torque - 1))
        reactions.append(r.torque)
        # the bottom band reads the bottom mandrel's loads (≈ −top at equilibrium)
        assert loads["torque_traction_bottom"] == pytest.approx(-loads["torque_traction"],
                                                                rel=1e-2)
    # the reactions themselves converge (measured −5.34e-3, −5.13e-3, −5.07e-3 N·mm)
    assert reactions[-1] == pytest.approx(reactions[0], rel=0.07)
    # agreement: 1 % in M and 0.2 % in T at 18 per coil (measured 0.44 %, 0.061 %); the
    # paper's default mesh has 24 per coil (benchmarks/tractions.py)
    assert diffs[2][0] < 0.01 and diffs[2][1] < 2e-3
    # shrinking: measured ratios M 0.24, 0.22 and T 0.36, 0.60 per refinement step
    for coarse, fine in zip(diffs[:-1], diffs[1:], strict=True):
        assert fine[0] < 0.5 * coarse[0]
        assert fine[1] < 0.8 * coarse[1]
    # the pointwise face integral converges too, slowly, and is far worse
    assert face[0] > face[1] > face[2] > 10 * diffs[2][0]


@pytest.mark.parametrize("order", [1, 2])
def test_the_compiled_stress_equals_numpys_on_a_bent_and_twisted_helix(order):
    # solver.stress_kernel against the numpy reference (a 'numpy' model) at a state far
    # from homogeneous: a helix with every node moved by a smooth field of 5 % strain.
    # The band loads are sums of element terms that cancel to ~1e-5 of their size (the
    # torque is a couple of opposite forces), so the two summation orders agree to
    # ~1e-16 / 1e-5: bound 1e-9 of the load; the fields are pointwise, bound 1e-9 of
    # their largest value.
    case, rod_mesh, model = _model({"coils": 1.0},
                                   {**COARSE, "elements_per_coil": 8, "order": order})
    p = rod_mesh.points
    x = 0.05 * np.stack([np.sin(p[:, 2]) * p[:, 1], np.cos(p[:, 0]) * p[:, 2],
                         np.sin(p[:, 1] + p[:, 0])], axis=1).ravel()
    assert model.kernel == "numba"
    compiled = clamp_traction_loads(model, x)
    fields = model.fields(x)
    reference = FERod(rod_mesh, case.geometry, case.material, kernel="numpy")
    expected = clamp_traction_loads(reference, x)
    expected_fields = reference.fields(x)
    for key, value in expected.items():
        assert compiled[key] == pytest.approx(value, rel=1e-9, abs=1e-12), key
    for where in ("cell", "point"):
        for key, value in expected_fields[where].items():
            scale = float(np.abs(value).max())
            assert np.abs(fields[where][key] - value).max() <= 1e-9 * scale, (where, key)
    assert abs(expected["torque_traction"]) > 1e-6  # a load, not zero against zero
