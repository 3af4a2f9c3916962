"""The linking number of the rod's ribbon (mesh/linking.py) and the passages of a rod
through itself found with it (postprocess/passages.py), against closed-form cases."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mesh.linking import end_angle, linking_number, rod_linking
from postprocess.passages import passage_frames, self_passages

THETA = np.linspace(0.0, 2 * math.pi, 240, endpoint=False)


def circle(centre, u, v, radius=1.0):
    return np.asarray(centre) + radius * (np.outer(np.cos(THETA), u) + np.outer(np.sin(THETA), v))


@pytest.mark.parametrize("block", [7, 256])
def test_gauss_linking_of_closed_curves(block):
    """Hopf link: ±1; two circles apart: 0; a (2, 1) torus curve around a circle: ±2. The
    segment-pair formula is exact, so the values are integers to round-off (1e-9), in
    blocks of any size."""
    a = circle([0, 0, 0], [1, 0, 0], [0, 1, 0])
    hopf = circle([1, 0, 0], [1, 0, 0], [0, 0, 1])
    apart = circle([5, 0, 0], [1, 0, 0], [0, 0, 1])
    torus = np.column_stack([(1 + 0.3 * np.cos(2 * THETA)) * np.cos(THETA),
                             (1 + 0.3 * np.cos(2 * THETA)) * np.sin(THETA),
                             0.3 * np.sin(2 * THETA)])
    assert abs(abs(linking_number(a, hopf, block)) - 1) < 1e-9
    assert abs(linking_number(a, apart, block)) < 1e-9
    assert abs(abs(linking_number(a, torus, block)) - 2) < 1e-9


def ribbon(turns: float, twist: float, coils: float = 0.0, length: float = 100.0):
    """A clamped rod from z = 0 to length: its centre line a helix of ``coils`` + turns
    coils of radius 4 about the z axis (coils = 0: straight, on the axis), and a surface
    line 0.8 mm off it whose offset turns ``twist`` times about z along the rod."""
    z = np.linspace(0.0, length, 201)
    phase = 2 * math.pi * (coils + turns) * z / length if coils else 0 * z
    radius = 4.0 if coils else 0.0
    centre = np.column_stack([radius * np.cos(phase), radius * np.sin(phase), z])
    angle = 2 * math.pi * twist * z / length
    return centre, centre + 0.8 * np.column_stack([np.cos(angle), np.sin(angle), 0 * z])


@pytest.mark.parametrize("coils", [0.0, 3.0])
def test_the_rods_linking_number_is_constant_as_its_clamp_turns(coils):
    """Turning the top clamp by any number of turns, the ribbon twisting with it: the
    closure undoes the turns, so the number stays that of the unturned rod."""
    ends = end_angle(*ribbon(0.0, 0.0, coils), 0.0)
    values = {rod_linking(*ribbon(t, t, coils), t, ends) for t in (0.0, 0.3, 1.0, 2.5, -1.7)}
    assert values == {rod_linking(*ribbon(0.0, 0.0, coils), 0.0, ends)}


def test_two_more_turns_of_twist_at_the_same_clamp_are_a_passage():
    """The same clamp (0.3 turn) with two more turns of twist along the rod: the ends are
    held as before, yet the number differs by 2, as after one stretch passed through
    another."""
    ends = end_angle(*ribbon(0.0, 0.0), 0.0)
    base = rod_linking(*ribbon(0.3, 0.3), 0.3, ends)
    assert rod_linking(*ribbon(0.3, 2.3), 0.3, ends) - base == 2
    assert rod_linking(*ribbon(0.3, -1.7), 0.3, ends) - base == -2


def frame(step: int, turns: float, twist: float) -> dict:
    """A frame of a 'mesh' of four nodes a section around a straight rod 5 mm off the axis
    (so that one node of each section is the farthest from the axis)."""
    z = np.linspace(0.0, 100.0, 101)
    points, arclength = [], []
    for k in range(4):
        angle = 2 * math.pi * twist * z / 100.0 + k * math.pi / 2
        points.append(np.column_stack([5 + 0.8 * np.cos(angle), 0.8 * np.sin(angle), z]))
        arclength.append(z)
    return {"step": step, "n": 9.5 + turns, "points": np.vstack(points),
            "arclength": np.concatenate(arclength)}


def test_self_passages_bracket_the_change_between_frames():
    frames = [frame(0, 0.0, 0.0), frame(10, -0.4, -0.4), frame(11, -0.41, 1.59),
              frame(20, -1.0, 1.0)]
    rows, passages = self_passages(frames, 9.5)
    assert [r["linking"] - rows[0]["linking"] for r in rows] == [0, 0, 2, 2]
    assert passages == [{"step_before": 10, "step_after": 11, "n_before": 9.1,
                         "n_after": 9.09, "linking_before": rows[0]["linking"],
                         "linking_after": rows[0]["linking"] + 2}]


def test_the_frames_checked():
    """The first, the last, each event's and the last one before each event."""
    assert passage_frames([0, 10, 20, 25, 30, 40], [25, 33]) == [0, 20, 25, 30, 40]
    assert passage_frames([], [3]) == []
