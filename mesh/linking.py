"""The linking number of the rod's centre line with a line on its surface: the invariant
that tells a rod which passed through itself from one that did not.

The FE rod has no contact, so a snap's descent may carry one stretch of the rod through
another. The states before and after can both be free of overlap (contact_gap ≥ 0),
yet they are not connected by any contact-free motion: the ribbon formed by the centre
line and a material line on the surface has changed its linking number, by ±2 for a
passage of one stretch through another. Along a contact-free path the linking number is
constant once the open ribbon is closed so that the closure undoes the turned clamp
(:func:`rod_linking`): far from the rod, straight up from the top end, out, down and
back to the bottom end, with the surface line's offset turned back by the clamp's
turns on the way. :func:`linking_number` is Gauss's double integral for closed
polylines, summed exactly per pair of segments (the solid angle of the quadrilateral
they span; Klenin & Langowski, Biopolymers 54, 307 (2000)), so the result is an
integer to round-off however close the two lines are.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["end_angle", "linking_number", "rod_linking"]


def _unit(v: np.ndarray) -> np.ndarray:
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(norm > 0, norm, 1.0)


def linking_number(a: np.ndarray, b: np.ndarray, block: int = 256) -> float:
    """Gauss's linking number of two closed polylines a (m, 3) and b (k, 3) (first
    point repeated at the end, or not: the closing segment is added when missing).
    Segment pairs in blocks of ``block`` rows of a, so the memory stays ~block·k."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if not np.array_equal(a[0], a[-1]):
        a = np.vstack([a, a[:1]])
    if not np.array_equal(b[0], b[-1]):
        b = np.vstack([b, b[:1]])
    p3, p4 = b[:-1][None], b[1:][None]
    total = 0.0
    segments = a.shape[0] - 1
    for start in range(0, segments, block):
        stop = min(start + block, segments)
        p1, p2 = a[start:stop][:, None], a[start + 1:stop + 1][:, None]
        r13, r14, r23, r24 = p3 - p1, p4 - p1, p3 - p2, p4 - p2
        n1, n2 = _unit(np.cross(r13, r14)), _unit(np.cross(r14, r24))
        n3, n4 = _unit(np.cross(r24, r23)), _unit(np.cross(r23, r13))
        omega = sum(np.arcsin(np.clip(np.sum(u * v, axis=-1), -1.0, 1.0))
                    for u, v in ((n1, n2), (n2, n3), (n3, n4), (n4, n1)))
        sign = np.sign(np.sum(np.cross(p4 - p3, p2 - p1) * r13, axis=-1))
        total += float(np.sum(omega * sign))
    return total / (4.0 * math.pi)


def _end_angles(centre: np.ndarray, surface: np.ndarray):
    d_top, d_bottom = surface[-1] - centre[-1], surface[0] - centre[0]
    return (d_top, d_bottom, math.atan2(d_top[1], d_top[0]),
            math.atan2(d_bottom[1], d_bottom[0]))


def end_angle(centre: np.ndarray, surface: np.ndarray, turns: float) -> float:
    """The angle, rad, from the top end's offset (surface − centre, about z) to the bottom
    end's once the clamp's ``turns`` are undone, in [0, 2π): the same for every state
    of one rod, since the clamps hold both ends. Measured once (on any state) and passed
    to :func:`rod_linking`, it fixes the branch of the closure's turn for all states."""
    _, _, top, bottom = _end_angles(np.asarray(centre, float), np.asarray(surface, float))
    return (bottom - top + 2 * math.pi * turns) % (2 * math.pi)


def rod_linking(centre: np.ndarray, surface: np.ndarray, turns: float, ends: float,
                far: float | None = None, samples: int = 64) -> int:
    """The linking number of a clamped rod's centre line (m, 3) and a material line on
    its surface (m, 3), both from the bottom clamp (first point) to the top one, mm,
    the rod's axis along z through the origin; ``turns``: the top clamp's rotation
    about z from the reference state, in turns (n − n0); ``ends``: the rod's
    :func:`end_angle`. Closed as the module says, at ``far`` mm from the rod (default
    10× its extent), the offset turned back by ``turns`` over ``samples`` points of the
    closure. An integer: constant along a contact-free path, changed by a passage of
    the rod through itself."""
    centre = np.asarray(centre, dtype=float)
    surface = np.asarray(surface, dtype=float)
    extent = float(np.ptp(centre, axis=0).max()) + float(np.abs(centre).max())
    far = 10.0 * extent if far is None else float(far)
    top, bottom = centre[-1], centre[0]
    d_top, d_bottom, angle_top, angle_bottom = _end_angles(centre, surface)
    radius_top, radius_bottom = np.hypot(*d_top[:2]), np.hypot(*d_bottom[:2])
    # the offset turns from the top end's back to the bottom end's on the way up from
    # the top, the clamp's turns undone, on the branch of ``ends`` (the same for every
    # state); from there on it stays the bottom end's, square to every leg of the
    # closure: the legs out and in run square to it
    rest = angle_bottom - angle_top + 2 * math.pi * turns
    rest = ends + (rest - ends + math.pi) % (2 * math.pi) - math.pi
    gap = rest - 2 * math.pi * turns
    up = np.linspace(0.0, 1.0, samples + 1)[1:]
    angle = angle_top + up * gap
    radius = radius_top + up * (radius_bottom - radius_top)
    height = d_top[2] + up * (d_bottom[2] - d_top[2])
    rise = top + far * up[:, None] * [0, 0, 1]
    surface_rise = rise + np.column_stack([radius * np.cos(angle), radius * np.sin(angle),
                                           height])
    out = np.array([-math.sin(angle_bottom), math.cos(angle_bottom), 0.0]) * far
    corners = np.array([rise[-1], rise[-1] + out, bottom - [0, 0, far] + out,
                        bottom - [0, 0, far], bottom])
    legs = np.vstack([np.linspace(p, q, samples + 1)[1:]
                      for p, q in zip(corners[:-1], corners[1:], strict=True)])[:-1]
    a = np.vstack([centre, rise, legs])
    b = np.vstack([surface, surface_rise, legs + d_bottom])
    return int(round(linking_number(a, b)))
