"""The exact geometry of the natural rod: the helix, its Frenet frame and the tube map.

Every node of the mesh is placed by the tube map X(θ, u, v) = r(θ) + u·N(θ) + v·B(θ) of
docs/outputs.md, with θ the helix parameter and (u, v) the coordinates in the
cross-section (mm) along the principal normal N and the binormal B. For the straight
cylinder (radius 0) the parameter is the arclength s itself, r(s) = (0, 0, s), N = e_x,
B = e_y. All functions are pure and vectorised over arrays of parameters.
"""

from __future__ import annotations

import math

import numpy as np

from casemodel.case import Geometry

__all__ = ["frame", "tube_map", "arclength_of", "parameter_of_arclength", "parameter_max"]


def _speed(geometry: Geometry) -> float:
    """|dr/dθ| = sqrt(R0² + c²), mm/rad (1 for the straight rod, parametrised by s)."""
    return 1.0 if geometry.straight else math.hypot(geometry.radius, geometry.c)


def parameter_max(geometry: Geometry) -> float:
    """Parameter at the top end: 2π|n0| rad for the helix, L mm for the straight rod."""
    return geometry.length if geometry.straight else geometry.theta_max


def arclength_of(theta: np.ndarray, geometry: Geometry) -> np.ndarray:
    """Arclength s (mm) of the centerline point with parameter θ."""
    return np.asarray(theta, dtype=float) * _speed(geometry)


def parameter_of_arclength(s: np.ndarray, geometry: Geometry) -> np.ndarray:
    """Inverse of :func:`arclength_of`."""
    return np.asarray(s, dtype=float) / _speed(geometry)


def frame(theta: np.ndarray, geometry: Geometry):
    """Centerline point r, unit tangent T, principal normal N, binormal B at θ.

    Each is an (n, 3) array (mm for r). For χ = sign(n0) the centerline is
    r(θ) = (R0 cos θ, χ R0 sin θ, c θ); N points to the helix axis and B = T × N,
    so (T, N, B) is right-handed for both chiralities.
    """
    th = np.atleast_1d(np.asarray(theta, dtype=float))
    zero, one = np.zeros_like(th), np.ones_like(th)
    if geometry.straight:
        r = np.stack([zero, zero, th], axis=1)
        t = np.stack([zero, zero, one], axis=1)
        n = np.stack([one, zero, zero], axis=1)
        b = np.stack([zero, one, zero], axis=1)
        return r, t, n, b
    R, c, chi, ell = geometry.radius, geometry.c, geometry.chirality, _speed(geometry)
    cos, sin = np.cos(th), np.sin(th)
    r = np.stack([R * cos, chi * R * sin, c * th], axis=1)
    t = np.stack([-R * sin, chi * R * cos, c * one], axis=1) / ell
    n = np.stack([-cos, -chi * sin, zero], axis=1)
    b = np.stack([chi * c * sin, -c * cos, chi * R * one], axis=1) / ell
    return r, t, n, b


def tube_map(theta: np.ndarray, u: np.ndarray, v: np.ndarray, geometry: Geometry) -> np.ndarray:
    """X(θ, u, v) = r(θ) + u N(θ) + v B(θ), (n, 3) mm."""
    r, _, n, b = frame(theta, geometry)
    return r + np.asarray(u, dtype=float)[:, None] * n + np.asarray(v, dtype=float)[:, None] * b


def invert_parameter(points: np.ndarray, geometry: Geometry, iterations: int = 12) -> np.ndarray:
    """The parameter θ of the normal plane through each point (n, 3) near the tube.

    Solves g(θ) = (X − r(θ))·r'(θ) = 0 by Newton from the point's own angle about the
    axis (unwrapped with its height). Inside a tube of radius d/2 < R0 the root is
    unique in the coil and g' = −|r'|² + R0·u < 0, so Newton converges; the caller
    verifies the result (it snaps θ to known stations).
    """
    x = np.asarray(points, dtype=float)
    if geometry.straight:
        return x[:, 2].copy()
    R, c, chi = geometry.radius, geometry.c, geometry.chirality
    phi = np.arctan2(chi * x[:, 1], x[:, 0])
    th = phi + 2 * np.pi * np.round((x[:, 2] / c - phi) / (2 * np.pi))
    for _ in range(iterations):
        cos, sin = np.cos(th), np.sin(th)
        dx = x[:, 0] - R * cos
        dy = x[:, 1] - chi * R * sin
        dz = x[:, 2] - c * th
        g = -R * sin * dx + chi * R * cos * dy + c * dz
        dg = -(R * R + c * c) - R * cos * dx - chi * R * sin * dy
        th = th - g / dg
    return th
