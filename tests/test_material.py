"""Pointwise neo-Hookean functions of solver.material against independent references:
finite differences of the energy, exact identities (objectivity, isochory) and linear
elasticity in the small-strain limit."""

import numpy as np
import pytest

from casemodel.case import Material
from solver import material as mat

MU = 5.0 / 3.0


def _random_F(rng, n, amplitude=0.3):
    """Well-conditioned deformation gradients (det > 0): I + a bounded perturbation."""
    return np.eye(3) + amplitude * rng.uniform(-1, 1, size=(n, 3, 3))


def test_det_minus_one_is_exact_and_free_of_cancellation():
    rng = np.random.default_rng(1)
    H = 0.4 * rng.uniform(-1, 1, size=(50, 3, 3))
    ref = np.linalg.det(np.eye(3) + H) - 1.0
    assert np.allclose(mat.det_minus_one(H), ref, rtol=0, atol=1e-14)
    # tiny strains: det(F) − 1 loses all digits below 1e-16; the expansion keeps them.
    # Reference: tr H + second-order term, exact to O(|H|³) = 1e-30 here.
    h = 1e-10 * rng.uniform(-1, 1, size=(50, 3, 3))
    tr = np.trace(h, axis1=1, axis2=2)
    series = tr + 0.5 * (tr**2 - np.einsum("nij,nji->n", h, h))
    assert np.allclose(mat.det_minus_one(h), series, rtol=1e-12, atol=0)


def _fd_stress(F, J, mu, h=1e-6):
    """Central finite differences of W_iso with respect to each F_kL."""
    out = np.zeros_like(F)
    for k in range(3):
        for L in range(3):
            dF = np.zeros((3, 3))
            dF[k, L] = h
            Fp, Fm = F + dF, F - dF
            wp = mat.isochoric_energy(Fp, np.linalg.det(Fp), mu)
            wm = mat.isochoric_energy(Fm, np.linalg.det(Fm), mu)
            out[..., k, L] = (wp - wm) / (2 * h)
    return out


def test_isochoric_stress_is_the_derivative_of_the_energy():
    rng = np.random.default_rng(2)
    F = _random_F(rng, 20)
    J = np.linalg.det(F)
    P = mat.isochoric_stress(F, J, np.linalg.inv(F), MU)
    # central differences with h = 1e-6 on O(1) entries: truncation ~1e-12, round-off
    # ~1e-16/1e-6 = 1e-10 relative to |P| ~ μ.
    assert np.allclose(P, _fd_stress(F, J, MU), rtol=0, atol=1e-8 * MU)


def test_tangents_are_the_derivatives_of_the_stresses():
    rng = np.random.default_rng(3)
    F = _random_F(rng, 10)
    J = np.linalg.det(F)
    Finv = np.linalg.inv(F)
    A = mat.isochoric_tangent(F, J, Finv, MU)
    JH = mat.jacobian_hessian(J, Finv)
    h = 1e-6
    for k in range(3):
        for L in range(3):
            dF = np.zeros((3, 3))
            dF[k, L] = h
            Fp, Fm = F + dF, F - dF
            Jp, Jm = np.linalg.det(Fp), np.linalg.det(Fm)
            Ip, Im = np.linalg.inv(Fp), np.linalg.inv(Fm)
            dP = (mat.isochoric_stress(Fp, Jp, Ip, MU) - mat.isochoric_stress(Fm, Jm, Im, MU))
            assert np.allclose(A[..., k, L], dP / (2 * h), rtol=0, atol=1e-7 * MU)
            # ∂J/∂F = J F⁻ᵀ, so d²J/dF² is its derivative
            dJ = (Jp[:, None, None] * np.swapaxes(Ip, 1, 2)
                  - Jm[:, None, None] * np.swapaxes(Im, 1, 2))
            assert np.allclose(JH[..., k, L], dJ / (2 * h), rtol=0, atol=1e-7)
    # major symmetry of a hyperelastic tangent: A_iJkL = A_kLiJ
    assert np.allclose(A, A.transpose(0, 3, 4, 1, 2), rtol=0, atol=1e-12 * MU)


def test_isochoric_energy_is_objective_and_blind_to_volume():
    rng = np.random.default_rng(4)
    F = _random_F(rng, 20)
    J = np.linalg.det(F)
    w = mat.isochoric_energy(F, J, MU)
    Q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    Q *= np.sign(np.linalg.det(Q))  # a proper rotation
    assert np.allclose(mat.isochoric_energy(Q @ F, J, MU), w, rtol=1e-13, atol=1e-13)
    # a pure dilation α I changes J by α³ and I1 by α², leaving J^{-2/3} I1 unchanged
    alpha = 1.3
    assert np.allclose(mat.isochoric_energy(alpha * F, alpha**3 * J, MU), w, rtol=1e-13)
    assert np.allclose(mat.isochoric_energy(np.eye(3), np.ones(()), MU), 0.0, atol=1e-15)


@pytest.mark.parametrize("nu", [0.0, 0.3, 0.45])
def test_small_strain_limit_is_linear_elasticity_with_E_and_nu(nu):
    """W_iso + K/2 (J − 1)² at a strain ε of 1e-5 is the linear elastic energy
    μ ε_dev:ε_dev + K/2 (tr ε)² of the same E and ν, to O(ε) relative (1e-4 allowed)."""
    law = mat.NeoHookean.from_material(Material(youngs_modulus=5.0, poisson_ratio=nu))
    assert law.shear_modulus == pytest.approx(5.0 / (2 * (1 + nu)))
    assert law.bulk_modulus == pytest.approx(5.0 / (3 * (1 - 2 * nu)))
    rng = np.random.default_rng(5)
    eps = 1e-5 * rng.uniform(-1, 1, size=(3, 3))
    eps = 0.5 * (eps + eps.T)
    F = np.eye(3) + eps
    jm1 = mat.det_minus_one(eps)
    w = mat.isochoric_energy(F, 1 + jm1, law.shear_modulus) + 0.5 * law.bulk_modulus * jm1**2
    dev = eps - np.trace(eps) / 3 * np.eye(3)
    w_lin = law.shear_modulus * np.sum(dev * dev) + 0.5 * law.bulk_modulus * np.trace(eps) ** 2
    assert w == pytest.approx(w_lin, rel=1e-4)


def test_incompressible_material_uses_the_bulk_ratio():
    law = mat.NeoHookean.from_material(Material(youngs_modulus=5.0, poisson_ratio=0.5))
    assert law.shear_modulus == pytest.approx(5.0 / 3.0)
    assert law.bulk_modulus == pytest.approx(2000.0 * 5.0 / 3.0)


def test_pressure_modes():
    X = np.array([[0.5, 0.0, 1.0], [0.5, 1.0, 0.0], [0.5, 0.5, 0.5]])  # (3, Q = 3)
    q2 = mat.pressure_modes(X, 2)
    assert q2.shape == (3, 4)
    assert np.allclose(q2[0], [1, 0, 0, 0])  # the centre: only the constant mode
    assert np.allclose(q2[1], [1, -1, 1, 0])
    assert mat.pressure_modes(X, 1).shape == (3, 1)
    with pytest.raises(ValueError):
        mat.pressure_modes(X, 3)
