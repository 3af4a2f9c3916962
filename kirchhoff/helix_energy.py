"""Elastic energy of a uniform helix of the biphasic model, with its first two derivatives.

A uniform helical piece of an inextensible, unshearable Kirchhoff rod is fixed by two
numbers per unit arclength: the rate ω (rad/mm) at which its tangent turns about the
helix axis +z (its winding density, 2π n / L for a whole rod in that state) and the axial
component u = cos θ of its unit tangent (its extension density, z / L). Its curvature and
torsion are κ = |ω| sin θ and τ = |ω| cos θ (eq. (3) of the paper read backwards), and its
energy per unit length, eq. (2), is

    f±(ω, u) = B/2 (|ω| s − κ0)² + C/2 (ω u − τ0)²,   s = sqrt(1 − u²),

where the branch is the sign of ω: ω > 0 is the natural (+) handedness, ω < 0 the
inverted (−) one (the paper's ± τ± is ω u). Each branch is a smooth function that we
extend analytically across ω = 0; at ω = 0 they meet with a concave kink, which is why
a mixed state always exists at n = 0.

Everything here is dimensionless: ω is measured in units of k0 = sqrt(κ0² + τ0²) (so ω is
n / n0 of a rod in that uniform state), energies per length in units of B k0². The
problem then has two parameters only, Γ = C/B and u0 = z0/L = τ0/k0 (s0 = κ0/k0). The
derivatives are the loads: ∂f/∂ω is the axial torque M in units of B k0, ∂f/∂u the
axial tension T in units of B k0² (dE = 2π M dn + T dz, docs/outputs.md).

The functions are written with numpy operations so that they take floats or arrays of
any (broadcastable) shape.
"""

from __future__ import annotations

import numpy as np

__all__ = ["energy", "gradient", "hessian", "energy_and_derivatives"]


def _pieces(w, u, branch, u0):
    s = np.sqrt(1.0 - u * u)
    s0 = np.sqrt(1.0 - u0 * u0)
    a = w * s - branch * s0  # (|ω| s − κ0)·branch, in units of k0: sign-free in f
    b = w * u - u0  # ω u − τ0, in units of k0
    return s, a, b


def energy(w, u, branch, gamma, u0):
    """f±(ω, u) / (B k0²) for ``branch`` +1 (natural handedness) or −1 (inverted).

    w: ω / k0; u: axial tangent component in (−1, 1); gamma: Γ = C/B; u0: z0/L.
    """
    _, a, b = _pieces(w, u, branch, u0)
    return 0.5 * a * a + 0.5 * gamma * b * b


def gradient(w, u, branch, gamma, u0):
    """(∂f/∂ω, ∂f/∂u): the torque M / (B k0) and the tension T / (B k0²) of the helix."""
    s, a, b = _pieces(w, u, branch, u0)
    s_u = -u / s
    return a * s + gamma * b * u, a * w * s_u + gamma * b * w


def hessian(w, u, branch, gamma, u0):
    """(f_ωω, f_ωu, f_uu) of the dimensionless energy density."""
    s, a, b = _pieces(w, u, branch, u0)
    s_u = -u / s
    s_uu = -1.0 / (s * s * s)
    f_ww = s * s + gamma * u * u
    f_wu = -w * u + a * s_u + gamma * (w * u + b)
    f_uu = w * w * s_u * s_u + a * w * s_uu + gamma * w * w
    return f_ww, f_wu, f_uu


def energy_and_derivatives(w, u, branch, gamma, u0):
    """f, (f_ω, f_u), (f_ωω, f_ωu, f_uu) in one pass (the Newton solvers' inner call)."""
    s, a, b = _pieces(w, u, branch, u0)
    s_u = -u / s
    f = 0.5 * a * a + 0.5 * gamma * b * b
    g = (a * s + gamma * b * u, a * w * s_u + gamma * b * w)
    h = (
        s * s + gamma * u * u,
        -w * u + a * s_u + gamma * (w * u + b),
        w * w * s_u * s_u - a * w / (s * s * s) + gamma * w * w,
    )
    return f, g, h
