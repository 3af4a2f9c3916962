"""Passages of the FE rod through itself, found from the linking number of its frames.

The solver has no contact, so a snap's descent can carry one stretch of the rod through
another; the states on both sides may be free of overlap (history.csv's contact_gap
cannot see it), but the ribbon of the centre line and a material line on the surface
has changed its linking number (mesh.linking), by ±2 a passage. Along a contact-free
path it stays what it was in the natural state: on the default-mesh fig3 run 10 at
every state checked, through the injection and the absorption.

Which frames: the first, the last, every event's frame and the last frame before each
event (a run's frames are every [output] vtu_every-th state and every snap), so a
passage is bracketed by the two frames between which the linking number changed. The
material line: in each cross-section the node farthest from the axis in the first
frame (the outside of the coil; the O-grid's node there is the same one in every
section of a uniform helix). Each frame costs ~1 s on the default mesh (the O(m²)
pairs of segments). Pure functions on arrays, and one reader of a run's frames.
"""

from __future__ import annotations

import math

import numpy as np

from mesh.linking import end_angle, rod_linking

__all__ = ["format_passages", "frame_ribbon", "passage_frames", "self_passages"]


def frame_ribbon(points: np.ndarray, arclength: np.ndarray, edge: np.ndarray | None = None):
    """(centre (m, 3), surface (m, 3), edge): the section centres (the mean of each
    section's nodes, sections by equal reference arclength, s ascending) and the
    material line of the nodes ``edge`` (one per section, in that order); ``edge``
    None picks, in each section, the node farthest from the z axis in ``points``."""
    points = np.asarray(points, dtype=float)
    key = np.round(np.asarray(arclength, dtype=float) / max(float(np.max(arclength)), 1e-300),
                   9)
    _, station = np.unique(key, return_inverse=True)
    count = np.bincount(station).astype(float)
    centre = np.stack([np.bincount(station, weights=points[:, i]) / count for i in range(3)],
                      axis=1)
    if edge is None:
        radial = np.hypot(points[:, 0], points[:, 1])
        order = np.lexsort((-radial, station))  # by section, the farthest first
        first = np.flatnonzero(np.r_[True, np.diff(station[order]) != 0])
        edge = order[first]
    return centre, points[edge], edge


def self_passages(frames: list[dict], n0: float) -> tuple[list[dict], list[dict]]:
    """``frames``: dicts step, n (turns), points (N, 3) current positions, mm, and
    arclength (N,) mm, in path order, the first one's state contact-free (the natural or
    stretched state). Returns (the linking number of each frame: dicts step, n,
    linking; the passages: dicts step_before, step_after, n_before, n_after,
    linking_before, linking_after, between consecutive frames whose numbers differ)."""
    rows: list[dict] = []
    edge, ends = None, math.nan
    for f in frames:
        centre, surface, edge = frame_ribbon(f["points"], f["arclength"], edge)
        turns = float(f["n"]) - n0
        if not math.isfinite(ends):
            ends = end_angle(centre, surface, turns)
        rows.append({"step": int(f["step"]), "n": float(f["n"]),
                     "linking": rod_linking(centre, surface, turns, ends)})
    passages = [{"step_before": a["step"], "step_after": b["step"], "n_before": a["n"],
                 "n_after": b["n"], "linking_before": a["linking"],
                 "linking_after": b["linking"]}
                for a, b in zip(rows[:-1], rows[1:], strict=True)
                if a["linking"] != b["linking"]]
    return rows, passages


def passage_frames(frame_steps: list[int], event_steps: list[int]) -> list[int]:
    """The frames to check, in order: the first, the last, each event's and the last one
    before each event (of the frames that exist, ``frame_steps``, ascending)."""
    steps = sorted(set(frame_steps))
    if not steps:
        return []
    keep = {steps[0], steps[-1]}
    for e in event_steps:
        before = [s for s in steps if s < e]
        if before:
            keep.add(before[-1])
        if e in steps:
            keep.add(e)
    return sorted(keep)


def format_passages(passages: list[dict]) -> list[str]:
    """Sentences for the report."""
    return [f"The rod passed through itself between steps {p['step_before']} and "
            f"{p['step_after']} (n = {p['n_before']:.4f} → {p['n_after']:.4f}): the "
            f"linking number of its centre line and a surface line went "
            f"{p['linking_before']} → {p['linking_after']}. The solver has no contact, "
            f"so a rod that cannot pass through itself would not take this path; the "
            f"states after it are not states of the real rod's protocol."
            for p in passages]
