"""The predictor's cylindrical chart (solver/chart.py) and its use by the FE rod."""

import math

import numpy as np
import pytest

from solver.chart import (
    cylindrical_difference,
    cylindrical_increment,
    cylindrical_move,
    rod_rotation_move,
    section_rotation_move,
)

RNG = np.random.default_rng(7)


def _points(n=40):
    p = RNG.normal(size=(n, 3)) * [4.0, 4.0, 10.0]
    p[0] = [1e-4, 0.0, 2.0]  # one on the axis side of r_min: Cartesian there
    return p


def test_move_inverts_difference_and_wraps_the_angle():
    p = _points()
    q = p + RNG.normal(size=p.shape) * 2.0
    d = cylindrical_difference(p, q, r_min=0.1)
    assert np.all(np.abs(d[1:, 1]) <= math.pi)
    # round-off of atan2/cos/sin on coordinates of size ~10 mm
    assert np.abs(cylindrical_move(p, d, r_min=0.1) - q).max() < 1e-12


def test_increment_is_the_derivative_of_the_difference():
    p, dp = _points(), RNG.normal(size=(40, 3))
    eps = 1e-7
    fd = cylindrical_difference(p, p + eps * dp, r_min=0.1) / eps
    # forward difference: O(eps·|dp|²/r) with r ≥ 0.1 mm → ≤ ~1e-5
    assert np.abs(fd - cylindrical_increment(p, dp, r_min=0.1)).max() < 1e-4


@pytest.mark.parametrize("angle", [0.3, 2.0, -3.0])
def test_a_rotation_about_the_axis_is_exact_at_any_angle(angle):
    """What the chart is for: the linearised increment of a rigid rotation by θ about z,
    applied in the chart, is the rotation itself (a Cartesian extrapolation is off by
    O(θ²) r)."""
    p = _points()[1:]
    c, s = math.cos(angle), math.sin(angle)
    rotated = p @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]).T
    velocity = np.column_stack([-p[:, 1], p[:, 0], np.zeros(len(p))])  # dp/dθ
    dq = cylindrical_increment(p, angle * velocity, r_min=0.1)
    assert np.abs(cylindrical_move(p, dq, r_min=0.1) - rotated).max() < 1e-12
    cartesian = p + angle * velocity
    assert np.abs(cartesian - rotated).max() > 0.01 * angle**2


def test_fe_rod_chart_moves_its_nodes_about_the_helix_axis():
    from casemodel.case import case_from_dict
    from mesh.helix import build_rod_mesh
    from solver.hyperelastic import FERod

    case = case_from_dict({"geometry": {"coils": 1.0},
                           "mesh": {"order": 1, "core_divisions": 1, "ring_divisions": 1,
                                    "elements_per_coil": 6}})
    rod = FERod(build_rod_mesh(case.geometry, case.mesh), case.geometry, case.material)
    x = np.zeros(rod.n_dofs)
    dq = np.zeros((rod.n_dofs // 3, 3))
    dq[:, 1] = 0.7
    moved = rod.positions(rod.chart_move(x, dq.ravel()))
    c, s = math.cos(0.7), math.sin(0.7)
    expected = rod.reference @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]).T
    assert np.abs(moved - expected).max() < 1e-12
    back = rod.chart_difference(x, rod.chart_move(x, dq.ravel())).reshape(-1, 3)
    assert np.abs(back - dq).max() < 1e-12


# ------------------------------------------------------------ section rotations


def _sections(m=6, k=9):
    """m planar sections of k nodes (random shapes, tilted planes), positive weights."""
    centres = RNG.normal(size=(m, 3)) * 5.0
    e1 = RNG.normal(size=(m, 3))
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(e1, RNG.normal(size=(m, 3)))
    e2 /= np.linalg.norm(e2, axis=1, keepdims=True)
    uv = RNG.normal(size=(m, k, 2))
    p = centres[:, None] + uv[..., :1] * e1[:, None] + uv[..., 1:] * e2[:, None]
    w = RNG.uniform(0.5, 1.5, size=(m, k))
    nodes = RNG.permutation(m * k).reshape(m, k)  # sections need not be contiguous
    out = np.empty((m * k, 3))
    out[nodes] = p
    return out, nodes, w / w.sum(axis=1, keepdims=True)


def _rodrigues(omega):
    theta = np.linalg.norm(omega)
    k = np.array([[0.0, -omega[2], omega[1]], [omega[2], 0.0, -omega[0]],
                  [-omega[1], omega[0], 0.0]]) / theta
    return np.eye(3) + math.sin(theta) * k + (1 - math.cos(theta)) * k @ k


@pytest.mark.parametrize("angle", [1e-9, 0.4, 2.5])
def test_a_linearised_section_rotation_is_taken_exactly(angle):
    """dp = dc + ω × r on each section (the linearisation of a rigid motion) moves the
    section rigidly: c + dc + R(ω) r, at any angle; x + dx would stretch it by
    ~θ²/2. 1e-12 mm: round-off on coordinates of ~10 mm."""
    p, nodes, w = _sections()
    dp = np.empty_like(p)
    expected = np.empty_like(p)
    for nd, wt in zip(nodes, w, strict=True):
        c = wt @ p[nd]
        omega = RNG.normal(size=3)
        omega *= angle / np.linalg.norm(omega)
        dc = RNG.normal(size=3)
        dp[nd] = dc + np.cross(omega, p[nd] - c)
        expected[nd] = c + dc + (p[nd] - c) @ _rodrigues(omega).T
    moved = section_rotation_move(p, dp, nodes, w)
    assert np.abs(moved - expected).max() < 1e-12
    if angle > 0.1:  # the plain increment does change the section's shape
        assert np.abs(p + dp - expected).max() > 0.01


def test_section_rotation_move_is_x_plus_dx_to_first_order():
    """The solvers' steps stay Newton steps: |move(p, ε dp) − (p + ε dp)| = O(ε²)."""
    p, nodes, w = _sections()
    dp = RNG.normal(size=p.shape)
    err = [np.abs(section_rotation_move(p, eps * dp, nodes, w) - (p + eps * dp)).max()
           for eps in (1e-2, 1e-3)]
    assert 50 < err[0] / err[1] < 200  # second order: ×100 per decade


def test_section_rotation_move_keeps_nodes_outside_sections_and_zero_steps():
    p, nodes, w = _sections(m=3, k=5)
    extra = RNG.normal(size=(4, 3))
    q = np.vstack([p, extra])
    dq = RNG.normal(size=q.shape)
    moved = section_rotation_move(q, dq, nodes, w)
    assert np.array_equal(moved[-4:], extra + dq[-4:])
    # c + R(0)(p − c): p to round-off (the FE rod's clamps are copied exactly, retract)
    assert np.abs(section_rotation_move(q, np.zeros_like(q), nodes, w) - q).max() < 1e-13


# ------------------------------------------------------------ the rod's centre line


@pytest.mark.parametrize("angle", [0.4, 2.5])
def test_a_rigid_rotation_about_the_ends_axis_is_taken_exactly_as_a_rod(angle):
    """The linearised rotation about the line through the two end centroids (which keeps
    both ends' centroids where they are, as a clamped rod's steps do) moves the whole rod
    rigidly with rod_rotation_move, at any angle: every chord turns by the sections'
    rotation and the mismatch at the far end is zero. section_rotation_move keeps the
    sections' shapes but moves the centroids by c + dc, which lengthens each chord by
    ~θ²/2. 1e-12 mm: round-off on coordinates of ~10 mm."""
    p, nodes, w = _sections(m=8, k=7)
    c = np.einsum("mk,mki->mi", w, p[nodes])
    axis = (c[-1] - c[0]) / np.linalg.norm(c[-1] - c[0])
    omega = angle * axis
    dp = np.cross(omega, p - c[0])
    expected = c[0] + (p - c[0]) @ _rodrigues(omega).T
    assert np.abs(rod_rotation_move(p, dp, nodes, w) - expected).max() < 1e-12
    assert np.abs(section_rotation_move(p, dp, nodes, w) - expected).max() > 0.01


def test_rod_rotation_move_is_x_plus_dx_to_first_order_and_keeps_fixed_ends():
    """Newton's steps stay Newton steps (|move(p, ε dp) − (p + ε dp)| = O(ε²)), and a step
    that leaves the first and last sections where they are (a clamped rod's) leaves them
    there to round-off, whatever it does in between."""
    p, nodes, w = _sections(m=7, k=5)
    dp = RNG.normal(size=p.shape)
    err = [np.abs(rod_rotation_move(p, eps * dp, nodes, w) - (p + eps * dp)).max()
           for eps in (1e-2, 1e-3)]
    assert 50 < err[0] / err[1] < 200  # second order: ×100 per decade
    dp[nodes[0]] = 0.0
    dp[nodes[-1]] = 0.0
    moved = rod_rotation_move(p, dp, nodes, w)
    ends = np.concatenate([nodes[0], nodes[-1]])
    assert np.abs(moved[ends] - p[ends]).max() < 1e-12
    assert np.abs(moved[nodes[3]] - (p + dp)[nodes[3]]).max() > 0.1  # the step moved it
