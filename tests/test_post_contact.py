"""Self-contact detection (mesh/contact.py, gathered by postprocess/contact.py) and the
contact gap of history.csv, on curves with known distances."""

import math

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from mesh.contact import contact_gap, self_contact
from postprocess.contact import contact_warnings, format_contact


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


def _closest_approach_of_adjacent_coils(radius, pitch):
    """min over φ near 2π of |r(θ + φ) − r(θ)| = sqrt(2R²(1 − cos φ) + c²φ²) (exact)."""
    c = pitch / (2 * np.pi)
    res = minimize_scalar(lambda p: 2 * radius**2 * (1 - math.cos(p)) + c**2 * p**2,
                          bounds=(np.pi, 2 * np.pi), method="bounded",
                          options={"xatol": 1e-12})
    return math.sqrt(res.fun)


def test_gap_of_a_natural_helix_is_the_clearance_between_adjacent_coils():
    # the paper's rod: closest approach 4.62 mm (not the pitch 4.70: the nearest point
    # of the next coil is 0.22 rad short of a full turn), so the gap is 2.92 mm; not the
    # chord at the exclusion Δs = 2d (3.3 mm), which every smooth rod has
    pts, s = _helix(3.9, 4.7, 9.5, m=4000)
    exact = _closest_approach_of_adjacent_coils(3.9, 4.7)
    assert exact == pytest.approx(4.62, abs=0.005)
    # sampling: Δs = 0.06 mm, the distance is quadratic about its minimum
    assert contact_gap(pts, s, 1.7) == pytest.approx(exact - 1.7, abs=1e-3)


def test_gap_is_minus_the_deepest_overlap_exactly_where_contact_is_found():
    pts, s = _helix(3.9, 1.0, 3.0)
    found = self_contact(pts, s, 1.7)
    assert contact_gap(pts, s, 1.7) == pytest.approx(-max(p.penetration for p in found),
                                                     rel=1e-12)
    # coils just clear of each other: no contact, a small positive gap
    pts, s = _helix(3.9, 1.8, 3.0)
    assert self_contact(pts, s, 1.7) == []
    assert contact_gap(pts, s, 1.7) == pytest.approx(
        _closest_approach_of_adjacent_coils(3.9, 1.8) - 1.7, abs=2e-3)


def test_gap_of_a_straight_rod_is_undefined():
    z = np.linspace(0, 50, 1001)
    pts = np.column_stack([np.zeros_like(z), np.zeros_like(z), z])
    assert math.isnan(contact_gap(pts, z, 1.7))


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
    assert contact_gap(pts, s, 1.7) == pytest.approx(1.0 - 1.7, abs=1e-9)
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


def test_fe_history_gap_on_the_natural_mesh():
    # solver.records' contact_gap from the section centroids of a coarse helix mesh in its
    # natural state: the adjacent-coil clearance, to the sampling of the stations
    # (h/2 = 1.04 mm apart here: the quadratic minimum is then within ~0.03 mm)
    from casemodel.case import case_from_dict
    from mesh.helix import build_rod_mesh
    from mesh.rodgeometry import section_stations
    from solver.records import centerline_gap

    case = case_from_dict({"geometry": {"coils": 2.0},
                           "mesh": {"core_divisions": 1, "ring_divisions": 1,
                                    "elements_per_coil": 12}})
    rod_mesh = build_rod_mesh(case.geometry, case.mesh)
    gap = centerline_gap(rod_mesh, section_stations(rod_mesh), rod_mesh.points,
                         case.geometry.thickness)
    assert gap == pytest.approx(_closest_approach_of_adjacent_coils(3.9, 4.7) - 1.7, abs=0.05)


def _gap_by_definition(pts, s, thickness, exclude):
    """contact_gap's definition evaluated literally: all pairs, as norms of differences."""
    d = np.linalg.norm(pts[:, None, :] - pts[None, :, :], axis=2)
    far = np.abs(s[:, None] - s[None, :]) > exclude
    pad = np.pad(d, ((0, 0), (1, 1)), constant_values=np.inf)
    local = far & (d <= pad[:, :-2]) & (d <= pad[:, 2:])
    closest_any = d[far].min() if far.any() else math.inf
    closest = closest_any if closest_any < thickness else (
        d[local].min() if local.any() else math.inf)
    return closest - thickness if math.isfinite(closest) else math.nan


def test_compiled_gap_equals_its_definition_on_curves_in_and_out_of_contact():
    """contact_gap (compiled, row by row) against the definition over all pairs in numpy:
    helices in contact, clear, far apart, a perturbed perversion-like curve and a nearly
    straight one (NaN). Equal to the rounding of the distances (1e-12 mm: the two sum
    the squares in other orders and the definition takes the norm before comparing)."""
    rng = np.random.default_rng(11)
    curves = [_helix(3.9, pitch, 4.0, m=500) for pitch in (1.0, 1.8, 4.7, 9.0)]
    pts, s = _helix(3.9, 6.0, 4.0, m=500)
    pts = np.column_stack([pts[:, 0], pts[:, 1] * np.tanh(4 * (s / s[-1] - 0.5)), pts[:, 2]])
    curves.append((pts + 0.05 * rng.standard_normal(pts.shape), s))
    z = np.linspace(0, 200, 500)
    curves.append((np.column_stack([0.01 * np.sin(z), np.zeros_like(z), z]), z))
    for pts, s in curves:
        expected = _gap_by_definition(pts, s, 1.7, 3.4)
        gap = contact_gap(pts, s, 1.7)
        assert (math.isnan(gap) and math.isnan(expected)) or abs(gap - expected) <= 1e-12
    assert math.isnan(contact_gap(np.zeros((0, 3)), np.zeros(0), 1.7))
