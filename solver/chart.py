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

__all__ = ["cylindrical_difference", "cylindrical_increment", "cylindrical_move"]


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
