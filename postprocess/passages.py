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
frame, or in the natural state for the solve's own check (the outside of the coil; the
O-grid's node there is the same one in every section of a uniform helix). Each frame
costs ~1 s on the default mesh (the O(m²) pairs of segments). On arrays; the frames are
read by postprocess.report.
"""

from __future__ import annotations

import numpy as np

from mesh.linking import end_angle, rod_linking
from mesh.rodgeometry import frame_centerline, frame_sections

__all__ = ["Ribbon", "format_passages", "passage_frames", "self_passages"]


class Ribbon:
    """The linking number of a rod's states, all measured on one ribbon: the section
    centres (mesh.rodgeometry.frame_centerline) and, in each section, the node farthest
    from the z axis in the ``reference`` positions (N, 3) mm (the natural state, or a
    run's first frame), whose end angle (mesh.linking.end_angle) at ``turns`` (n − n0)
    fixes the closure for every later state. ``arclength`` (N,) mm: the nodes' reference
    arclength, which groups them into sections."""

    def __init__(self, reference: np.ndarray, arclength: np.ndarray, turns: float = 0.0):
        self.arclength = np.asarray(arclength, dtype=float)
        reference = np.asarray(reference, dtype=float)
        station = frame_sections(self.arclength)
        radial = np.hypot(reference[:, 0], reference[:, 1])
        order = np.lexsort((-radial, station))  # by section, the farthest first
        self.edge = order[np.flatnonzero(np.r_[True, np.diff(station[order]) != 0])]
        self.ends = end_angle(*self._lines(reference), turns)

    def _lines(self, points: np.ndarray):
        _, centre = frame_centerline(points, self.arclength)
        return centre, points[self.edge]

    def linking(self, points: np.ndarray, turns: float) -> int:
        """The linking number (mesh.linking.rod_linking) of the state whose current
        node positions are ``points``, the clamp turned by ``turns`` from n0."""
        return rod_linking(*self._lines(np.asarray(points, dtype=float)), turns, self.ends)


def self_passages(frames: list[dict], n0: float) -> tuple[list[dict], list[dict]]:
    """``frames``: dicts step, n (turns), points (N, 3) current positions, mm, and
    arclength (N,) mm, in path order, the first one's state contact-free (the natural or
    stretched state). Returns (the linking number of each frame: dicts step, n,
    linking; the passages: dicts step_before, step_after, n_before, n_after,
    linking_before, linking_after, between consecutive frames whose numbers differ)."""
    if not frames:
        return [], []
    first = frames[0]
    ribbon = Ribbon(first["points"], first["arclength"], float(first["n"]) - n0)
    rows = [{"step": int(f["step"]), "n": float(f["n"]),
             "linking": ribbon.linking(f["points"], float(f["n"]) - n0)} for f in frames]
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
