"""Cylindrical coordinates about the helix axis, in which the predictor extrapolates.

Why: the clamp turns about the z axis, and most of the rod's motion in an unwinding step
is a rotation about that axis by an angle that varies along the rod. Extrapolated in
Cartesian coordinates (linear or quadratic in the step), a rotation by θ leaves an error
of O(θ²) or O(θ³)·r in the positions; in the nearly incompressible rod that error
changes element volumes and the bulk modulus (K = 2000 μ) turns it into pressures of
tens of μ, which Newton then spends its iterations removing (measured on the 3-coil ci
rod: quadratic predictor, steps of 0.034 turns, max |p| 30 μ and 8–9 iterations).
The same increments taken in (r, θ, z) move every node along an exact circle, so a
rigid rotation about the axis is extrapolated without error at any angle.

Pure functions on positions p (N, 3), mm. Nodes closer to the axis than ``r_min`` (a
straight rod's centre line) keep Cartesian increments: θ is undefined there and e_θ/r
would amplify any increment.
"""

from __future__ import annotations

import numpy as np

__all__ = ["cylindrical_difference", "cylindrical_increment", "cylindrical_move",
           "rod_rotation_move", "section_rotation_move"]


def _polar(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return np.hypot(p[:, 0], p[:, 1]), np.arctan2(p[:, 1], p[:, 0])


def cylindrical_increment(p: np.ndarray, dp: np.ndarray, r_min: float) -> np.ndarray:
    """The linearised increment (dr, dθ, dz) at positions ``p`` of Cartesian increments
    ``dp`` (both (N, 3), mm); rows with r < r_min are returned as dp itself."""
    r, theta = _polar(p)
    c, s = np.cos(theta), np.sin(theta)
    out = np.array(dp, dtype=float, copy=True)
    far = r >= r_min
    out[far, 0] = c[far] * dp[far, 0] + s[far] * dp[far, 1]
    out[far, 1] = (-s[far] * dp[far, 0] + c[far] * dp[far, 1]) / r[far]
    return out


def cylindrical_difference(p_from: np.ndarray, p_to: np.ndarray, r_min: float) -> np.ndarray:
    """(r, θ, z)(p_to) − (r, θ, z)(p_from) per node, θ wrapped to (−π, π]; rows whose
    p_from is within r_min of the axis are the Cartesian difference."""
    r0, t0 = _polar(p_from)
    r1, t1 = _polar(p_to)
    out = np.asarray(p_to, dtype=float) - p_from
    far = r0 >= r_min
    out[far, 0] = r1[far] - r0[far]
    out[far, 1] = np.angle(np.exp(1j * (t1[far] - t0[far])))
    return out


def cylindrical_move(p: np.ndarray, dq: np.ndarray, r_min: float) -> np.ndarray:
    """Positions p moved by cylindrical increments dq = (dr, dθ, dz) (rows within r_min
    of the axis: Cartesian increments), the inverse of :func:`cylindrical_difference`."""
    r, theta = _polar(p)
    out = np.asarray(p, dtype=float) + dq
    far = r >= r_min
    rn, tn = r[far] + dq[far, 0], theta[far] + dq[far, 1]
    out[far, 0] = rn * np.cos(tn)
    out[far, 1] = rn * np.sin(tn)
    return out


def _rotation_matrices(omega: np.ndarray) -> np.ndarray:
    """exp([ω]×), (m, 3, 3), of rotation vectors ω (m, 3) (Rodrigues' formula)."""
    theta = np.linalg.norm(omega, axis=1)
    k = np.zeros((omega.shape[0], 3, 3))
    k[:, 0, 1], k[:, 0, 2], k[:, 1, 2] = -omega[:, 2], omega[:, 1], -omega[:, 0]
    k -= np.swapaxes(k, 1, 2)
    small = theta < 1e-8
    t = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - theta**2 / 6.0, np.sin(t) / t)[:, None, None]
    b = np.where(small, 0.5 - theta**2 / 24.0, (1.0 - np.cos(t)) / t**2)[:, None, None]
    return np.eye(3) + a * k + b * (k @ k)


def _section_fit(p: np.ndarray, dp: np.ndarray, nodes: np.ndarray, weights: np.ndarray):
    """Per section: centroid c, its increment dc, the nodes' offsets r = p − c, the rotation
    vector ω that fits the relative increments best (Σ w |dr − ω × r|² → min) and what
    is left of them, dr − ω × r."""
    w = weights[..., None]
    ps, dps = p[nodes], dp[nodes]  # (m, k, 3)
    c = (w * ps).sum(axis=1)
    dc = (w * dps).sum(axis=1)
    r = ps - c[:, None]
    dr = dps - dc[:, None]
    rr = (w[..., 0] * np.einsum("mki,mki->mk", r, r)).sum(axis=1)
    inertia = rr[:, None, None] * np.eye(3) - np.einsum("mk,mki,mkj->mij", weights, r, r)
    moment = (w * np.cross(r, dr)).sum(axis=1)
    omega = np.linalg.solve(inertia, moment[..., None])[..., 0]
    return c, dc, r, dr - np.cross(omega[:, None, :], r), omega


def section_rotation_move(p: np.ndarray, dp: np.ndarray, nodes: np.ndarray,
                          weights: np.ndarray) -> np.ndarray:
    """Positions p (N, 3) moved by increments dp (N, 3), mm, with each cross-section's
    rigid rotation taken exactly (a co-rotational update).

    ``nodes`` (m, k) lists the nodes of each of the m sections, ``weights`` (m, k) their
    area weights (summing to 1 per section; mesh.rodgeometry.section_stations). Per
    section: centroid c and its increment dc, and the rotation vector ω that fits the
    relative increments best, Σ w |dr − ω × r|² → min (r = p − c, dr = dp − dc). The
    nodes go to c + dc + R(ω)(r + dr − ω × r): to first order p + dp, but a section that
    turns by θ stays the same shape instead of being stretched by ~θ²/2. Why: a Newton
    step on the slender rod turns sections through its soft bending and twisting modes,
    and the linearised rotation's O(θ²) error, acting on the stiff section, comes back
    as the next iterate's residual (measured on the ci rod: steps of 0.034 turns took
    8 iterations, 6 with this update; 0.06 turns diverged, and converged in 12).
    Nodes not listed keep p + dp.
    """
    p = np.asarray(p, dtype=float)
    dp = np.asarray(dp, dtype=float)
    c, dc, r, rest, omega = _section_fit(p, dp, nodes, weights)
    return _place_sections(p + dp, nodes, c + dc, omega, r + rest)


def rod_rotation_move(p: np.ndarray, dp: np.ndarray, nodes: np.ndarray,
                      weights: np.ndarray) -> np.ndarray:
    """:func:`section_rotation_move` with the centre line moved as a rod's: the sections
    (``nodes``, m × k) in order along the rod, each chord d between consecutive centroids
    turned by the mean rotation ω̄ of its two sections, d → R(ω̄)(d + Δd − ω̄ × d), the
    centroids summed from the first section's c + dc, and the mismatch at the last
    section (second order in the step) taken off along the rod in proportion to
    arclength, so that both end sections go to c + dc.

    Why: moved by c + dc, a chord that turns by θ lengthens by ~θ²/2, and the rod's
    stretching stiffness turns that into the next iterate's residual: on the plateau of
    the paper's rod a Newton step along the soft modes left a residual 10–100× above its
    start, which the next step removed (iterations alternate between the two). Measured
    on the built-in default case's plateau (benchmarks/fe_unwind.py RUN --frame RUN:169
    --max-steps 14 --first-step 0.003): 106 Newton iterations to n = 2.939 against 163
    to 3.025 with the centroids moved by c + dc (211 against 390 iterations per turn).
    A rigid rotation about the line through the two end centroids is taken exactly.
    Nodes not listed keep p + dp.
    """
    p = np.asarray(p, dtype=float)
    dp = np.asarray(dp, dtype=float)
    c, dc, r, rest, omega = _section_fit(p, dp, nodes, weights)
    chord, dchord = np.diff(c, axis=0), np.diff(dc, axis=0)
    mean = 0.5 * (omega[1:] + omega[:-1])
    turned = np.einsum("mij,mj->mi", _rotation_matrices(mean),
                       chord + dchord - np.cross(mean, chord))
    centre = np.empty_like(c)
    centre[0] = c[0] + dc[0]
    centre[1:] = centre[0] + np.cumsum(turned, axis=0)
    arclength = np.concatenate([[0.0], np.cumsum(np.linalg.norm(chord, axis=1))])
    mismatch = centre[-1] - (c[-1] + dc[-1])
    centre -= (arclength / max(arclength[-1], np.finfo(float).tiny))[:, None] * mismatch
    return _place_sections(p + dp, nodes, centre, omega, r + rest)


def _place_sections(out: np.ndarray, nodes: np.ndarray, centre: np.ndarray,
                    omega: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """``out`` with each section's nodes at centre + R(ω) offsets."""
    out[nodes] = centre[:, None] + np.einsum("mij,mkj->mki", _rotation_matrices(omega),
                                             offsets)
    return out
