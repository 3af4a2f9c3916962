"""Self-contact detection (postprocess/contact.py) on curves with known distances."""

import numpy as np
import pytest

from postprocess.contact import contact_warnings, format_contact, self_contact


def _helix(radius, pitch, coils, m=2000):
    t = np.linspace(0, 2 * np.pi * coils, m)
    c = pitch / (2 * np.pi)
    pts = np.column_stack([radius * np.cos(t), radius * np.sin(t), c * t])
    s = t * np.hypot(radius, c)
    return pts, s


def test_helix_with_coils_further_apart_than_d_has_no_contact():
    # adjacent coils of the paper's rod are 4.7 mm apart along the axis, more than d = 1.7
    pts, s = _helix(3.9, 4.7, 9.5)
    assert self_contact(pts, s, 1.7) == []


def test_collapsed_coils_are_found_with_their_overlap():
    # pitch 1.0 mm < d = 1.7 mm: each coil overlaps the next by about d − pitch
    pts, s = _helix(3.9, 1.0, 3.0)
    found = self_contact(pts, s, 1.7)
    assert found, "collapsed coils must be reported"
    closest = min(p.distance for p in found)
    # the closest non-neighbouring points are one coil apart: distance ≈ the pitch (to
    # the sampling of 2000 points: 0.04 mm spacing)
    assert closest == pytest.approx(1.0, abs=0.01)
    assert max(p.penetration for p in found) == pytest.approx(0.7, abs=0.01)


def test_a_hairpin_is_located_where_the_two_legs_come_close():
    # two straight legs 1.0 mm apart joined by a half circle, d = 1.7: legs overlap
    leg = np.linspace(0.0, 20.0, 201)
    arc = np.linspace(0, np.pi, 30)[1:-1]
    pts = np.concatenate([
        np.column_stack([np.zeros_like(leg), np.zeros_like(leg), leg]),
        np.column_stack([0.5 - 0.5 * np.cos(arc), np.zeros_like(arc), 20 + 0.5 * np.sin(arc)]),
        np.column_stack([np.ones_like(leg), np.zeros_like(leg), leg[::-1]]),
    ])
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    found = self_contact(pts, s, 1.7)
    assert len(found) == 1  # one contact region, the two legs
    a, b = found[0].s_over_L
    assert found[0].distance == pytest.approx(1.0, abs=1e-9)
    assert a < 0.5 < b  # one point on each leg
    warnings = contact_warnings([{"step": 7, "n": 1.5, "z": 10.0, "s": s, "centerline": pts}],
                                1.7)
    assert warnings[0]["step"] == 7
    text = format_contact(warnings, 1.7)
    assert "step 7" in text[0] and "not physical" in text[0]


def test_neighbours_along_the_rod_are_not_contact():
    # a straight rod sampled finely: every point has neighbours closer than d
    z = np.linspace(0, 50, 1001)
    pts = np.column_stack([np.zeros_like(z), np.zeros_like(z), z])
    assert self_contact(pts, z, 1.7) == []
