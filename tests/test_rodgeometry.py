"""Centerline, material frames and handedness of deformed rods (mesh/rodgeometry.py).

Synthetic shapes with known answers: right- and left-handed helices, a perverted helix
(two helices of opposite handedness joined smoothly at a known arclength s_p), helices
with straight clamp-like ends, noisy centerlines, and the FE mesh of the natural rod
under rigid motions, mirroring and twisting of its sections.
"""

import math

import numpy as np
import pytest

from casemodel.case import Geometry, MeshSpec
from mesh.helix import build_rod_mesh
from mesh.rodgeometry import (
    DEFAULT_MIN_LENGTH,
    Chirality,
    chirality_of_centerline,
    clamped_rod_axis,
    clamped_rod_chirality,
    local_axis,
    node_handedness,
    polyline_arclength,
    rod_chirality,
    section_centerline,
    section_frames,
    section_stations,
    winding_rate,
)
from mesh.tube import frame, parameter_of_arclength

R, C = 3.9, 4.7 / (2 * math.pi)
ELL = math.hypot(R, C)


def perverted_helix(length, s_p, width, chirality=1, n=2001, noise=0.0, seed=0):
    """Unit-speed curve winding at rate φ' = χ Ω tanh((s − s_p)/width) about the z axis at
    radius R, Ω = 1/ℓ (the natural helix's rate): inverted handedness below s_p,
    natural above, a smooth perversion of the given width at s_p; z' = sqrt(1 − R²φ'²)."""
    s = np.linspace(0.0, length, n)
    omega = 1 / ELL
    x = (s - s_p) / width
    # φ = χ Ω width (log cosh x − log cosh x0), written stably for large |x|
    lc = np.logaddexp(x, -x) - math.log(2)
    phi = chirality * omega * width * (lc - lc[0])
    rate = omega * np.tanh(x)
    dz = np.sqrt(1 - (R * rate) ** 2)
    z = np.concatenate([[0.0], np.cumsum(0.5 * (dz[1:] + dz[:-1]) * np.diff(s))])
    pts = np.stack([R * np.cos(phi), R * np.sin(phi), z], axis=1)
    if noise:
        pts = pts + np.random.default_rng(seed).normal(scale=noise, size=pts.shape)
    return pts


def helix(length, chirality=1, n=1001):
    th = np.linspace(0.0, length / ELL, n)
    return np.stack([R * np.cos(th), chirality * R * np.sin(th), C * th], axis=1)


LENGTH = 2 * math.pi * ELL * 6  # six coils


# ---------------------------------------------------------------------------- helices

@pytest.mark.parametrize("chi", [1, -1])
def test_helices_of_either_hand(chi):
    """A helix of the natural hand has α = 1; the same helix judged against the other
    natural hand has α = 0; no perversion either way."""
    pts = helix(LENGTH, chi)
    s = polyline_arclength(pts)
    same = chirality_of_centerline(s, pts, chi, s[-1])
    other = chirality_of_centerline(s, pts, -chi, s[-1])
    assert same.alpha == pytest.approx(1.0, abs=1e-12) and same.perversions == ()
    assert other.alpha == pytest.approx(0.0, abs=1e-12) and other.perversions == ()
    assert np.all(same.handedness == 1) and np.all(other.handedness == -1)
    # w = ρ² φ' = χ R²/ℓ for the helix (second-order differences are exact to O(h²))
    w = winding_rate(s, pts)
    assert np.allclose(w, chi * R * R / ELL, rtol=1e-3)


@pytest.mark.parametrize("chi", [1, -1])
@pytest.mark.parametrize("frac", [0.15, 0.5, 0.8])
def test_perverted_helix(chi, frac):
    """The perversion is found at s_p and α = (L − s_p)/L. The zero of w is linearly
    interpolated between the two stations around it, so the error is far below one
    station spacing h = L/2000; asserted: 0.1 h."""
    s_p = frac * LENGTH
    pts = perverted_helix(LENGTH, s_p, width=2.0, chirality=chi)
    s = polyline_arclength(pts)
    L = s[-1]
    ch = chirality_of_centerline(s, pts, chi, L)
    h = LENGTH / 2000
    assert len(ch.perversions) == 1
    assert ch.perversions[0] * L == pytest.approx(s_p, abs=0.1 * h)
    assert ch.alpha == pytest.approx((L - s_p) / L, abs=0.1 * h / L)
    assert np.all(ch.handedness[s < s_p - h] == -1) and np.all(ch.handedness[s > s_p + h] == 1)
    assert isinstance(ch, Chirality)


def test_noise_does_not_create_perversions_but_torsion_would():
    """With noise of 0.01 mm (0.6 % of d) on every centerline point, the winding gives
    one perversion within 0.01 L of the true one and α within 0.01. The sign of the
    discrete geometric torsion (third differences) of the same points flips hundreds of
    times: the reason the winding is the criterion (module docstring)."""
    s_p = 0.4 * LENGTH
    pts = perverted_helix(LENGTH, s_p, width=2.0, noise=0.01, seed=3)
    # the rod's own arclength (the noisy polyline's would be ~1 % longer)
    s = np.linspace(0.0, LENGTH, len(pts))
    L = LENGTH
    ch = chirality_of_centerline(s, pts, 1, L)
    assert len(ch.perversions) == 1
    assert ch.perversions[0] == pytest.approx(s_p / L, abs=0.01)
    assert ch.alpha == pytest.approx(1 - s_p / L, abs=0.01)
    d1 = np.gradient(pts, s, axis=0)
    d2 = np.gradient(d1, s, axis=0)
    d3 = np.gradient(d2, s, axis=0)
    torsion_sign = np.sign(np.einsum("ij,ij->i", np.cross(d1, d2), d3))
    assert np.count_nonzero(np.diff(torsion_sign)) > 100


def test_short_flip_is_filtered_and_a_long_one_is_not():
    """An inverted stretch shorter than min_length is absorbed (α = 1, no perversion); a
    longer one gives two perversions at its ends and α = 1 − its length/L."""
    n = 4001
    s = np.linspace(0, LENGTH, n)
    width = 0.5
    a, b = 0.5 * LENGTH, 0.5 * LENGTH + 0.01 * LENGTH  # 0.01 L < DEFAULT_MIN_LENGTH L
    rate = (1 / ELL) * (1 - np.tanh((s - a) / width) + np.tanh((s - b) / width))
    phi = np.concatenate([[0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * np.diff(s))])
    pts = np.stack([R * np.cos(phi), R * np.sin(phi), C / ELL * s], axis=1)
    ch = chirality_of_centerline(s, pts, 1, LENGTH)
    assert ch.perversions == () and ch.alpha == 1.0
    assert np.all(ch.handedness == 1)
    fine = chirality_of_centerline(s, pts, 1, LENGTH, min_length=0.005 * LENGTH)
    assert len(fine.perversions) == 2
    assert fine.perversions[0] == pytest.approx(a / LENGTH, abs=1e-3)
    assert fine.perversions[1] == pytest.approx(b / LENGTH, abs=1e-3)
    assert fine.alpha == pytest.approx(1 - (b - a) / LENGTH, abs=1e-3)
    assert DEFAULT_MIN_LENGTH > 0.01


def test_straight_ends_are_undecided_and_a_straight_rod_has_no_hand():
    """Vertical straight segments (like clamp boundary layers straightened by tension)
    do not wind: handedness 0 there, α = the helical fraction; a perversion hidden in a
    straight segment between opposite helices is put at its middle; a rod on the axis
    is undecided throughout, α = 0."""
    seg = 0.1 * LENGTH
    h = helix(LENGTH - 2 * seg)
    bottom = np.stack([np.full(200, R), np.zeros(200), np.linspace(-seg, 0, 200)], 1)[:-1]
    top_z = h[-1, 2] + np.linspace(0, seg, 200)
    top = np.stack([np.full(200, h[-1, 0]), np.full(200, h[-1, 1]), top_z], 1)[1:]
    pts = np.concatenate([bottom, h, top])
    s = polyline_arclength(pts)
    ch = chirality_of_centerline(s, pts, 1, s[-1])
    assert ch.alpha == pytest.approx(0.8, abs=2e-3) and ch.perversions == ()
    assert set(np.unique(ch.handedness)) == {0, 1}

    left = helix(0.45 * LENGTH)
    mid_z = left[-1, 2] + np.linspace(0, seg, 200)
    mid = np.stack([np.full(200, left[-1, 0]), np.full(200, left[-1, 1]), mid_z], 1)[1:]
    right = helix(0.45 * LENGTH, chirality=-1)
    # the inverted helix continues from the end of the straight part
    ang = math.atan2(mid[-1, 1], mid[-1, 0])
    rot = np.array([[math.cos(ang), -math.sin(ang), 0], [math.sin(ang), math.cos(ang), 0],
                    [0, 0, 1]])
    right = right @ rot.T + [0, 0, mid[-1, 2]]
    pts = np.concatenate([left, mid, right[1:]])
    s = polyline_arclength(pts)
    ch = chirality_of_centerline(s, pts, 1, s[-1])
    assert len(ch.perversions) == 1 and ch.perversions[0] == pytest.approx(0.5, abs=2e-3)
    assert ch.alpha == pytest.approx(0.45, abs=2e-3)

    axis = np.stack([np.zeros(100), np.zeros(100), np.linspace(0, 10, 100)], 1)
    ch = chirality_of_centerline(axis[:, 2], axis, 1, 10.0)
    assert ch.alpha == 0.0 and ch.perversions == () and np.all(ch.handedness == 0)


# ---------------------------------------------------------------------------- off-axis

COIL = 2 * math.pi * ELL  # arclength of one turn of the test helix


@pytest.mark.parametrize("offset", [5.0, 8.0])
def test_helix_off_the_z_axis_keeps_its_hand_about_its_own_axis(offset):
    """A helix whose axis is offset from z by more than its radius R = 3.9 mm (as the
    inverted helix of the clamped paper's rod is, by 2.9 mm at a radius of 2.3 mm): the
    winding about z changes sign twice per turn, so α < 0.9 and a dozen 'perversions';
    about the local axis (the mean over one turn) it is natural everywhere."""
    pts = helix(LENGTH) + [offset, 0.0, 0.0]
    s = polyline_arclength(pts)
    about_z = chirality_of_centerline(s, pts, 1, s[-1])
    assert about_z.alpha < 0.9 and len(about_z.perversions) >= 10
    local = chirality_of_centerline(s, pts, 1, s[-1], axis=local_axis(s, pts, COIL))
    assert local.alpha == 1.0 and local.perversions == ()
    assert np.all(local.handedness == 1)


@pytest.mark.parametrize("turns", [0.5, 1.0, 1.4])
def test_local_axis_error_is_the_window_sinc(turns):
    """The mean of a helix over a window of W = f turns lies at ρ|sin(πf)/(πf)| from its
    axis (2/π ρ for half a turn, 0 for one, 0.22 ρ for 1.4): inside the coil for every
    f ≥ 1/2, which is what keeps the winding's sign. Asserted to 1e-3 ρ, the
    trapezoidal primitive's error at 1000 stations per six turns being ~1e-4 ρ."""
    pts = helix(LENGTH) + [5.0, -2.0, 0.0]
    s = polyline_arclength(pts)
    a = local_axis(s, pts, turns * COIL)
    dist = np.hypot(a[:, 0] - 5.0, a[:, 1] + 2.0)
    expected = abs(math.sin(math.pi * turns) / (math.pi * turns))
    assert np.max(dist) / R == pytest.approx(expected, abs=1e-3)


def test_clamped_rod_axis_is_z_at_the_clamps_and_the_local_axis_inside():
    """The clamped rods' axis: z at both ends, the one-coil mean from half a coil in,
    linear between; for a helix about z the same as z everywhere (so the clamped
    chirality of a natural helix is natural throughout)."""
    pts = helix(LENGTH) + [1.5, 0.0, 0.0]
    s = polyline_arclength(pts)
    a = clamped_rod_axis(s, pts, COIL)
    mean = local_axis(s, pts, COIL)
    assert np.allclose(a[[0, -1]], 0.0)
    inner = (s >= 0.5 * COIL) & (s <= s[-1] - 0.5 * COIL)
    assert np.allclose(a[inner], mean[inner])
    quarter = np.argmin(np.abs(s - 0.25 * COIL))
    assert np.allclose(a[quarter], mean[quarter] * s[quarter] / (0.5 * COIL))
    on_z = helix(LENGTH)
    assert np.allclose(clamped_rod_axis(s, on_z, COIL), 0.0, atol=1e-3 * R)
    ch = clamped_rod_chirality(s, on_z, 1, s[-1], COIL)
    assert ch.alpha == 1.0 and ch.perversions == ()


@pytest.mark.parametrize("frac", [0.15, 0.5, 0.8])
def test_perverted_helix_off_the_z_axis(frac):
    """The perverted helix moved 5 mm off z: about z its α is wrong (0.27 instead of
    0.20 at s_p = 0.8 L); about the local axis the perversion is at s_p and α is
    (L − s_p)/L, to the same 0.1 h as on the axis (test_perverted_helix)."""
    s_p = frac * LENGTH
    pts = perverted_helix(LENGTH, s_p, width=2.0) + [5.0, 0.0, 0.0]
    s = polyline_arclength(pts)
    L = s[-1]
    h = LENGTH / 2000
    ch = chirality_of_centerline(s, pts, 1, L, axis=local_axis(s, pts, COIL))
    assert len(ch.perversions) == 1
    assert ch.perversions[0] * L == pytest.approx(s_p, abs=0.1 * h)
    assert ch.alpha == pytest.approx((L - s_p) / L, abs=0.1 * h / L)
    if frac == 0.8:
        assert abs(chirality_of_centerline(s, pts, 1, L).alpha - (L - s_p) / L) > 0.05


# ---------------------------------------------------------------------------- FE mesh

G = Geometry(radius=3.9, pitch=4.7, thickness=1.7, coils=3.0)
GL = Geometry(radius=3.9, pitch=4.7, thickness=1.7, coils=-3.0)
SPEC = MeshSpec(elements_per_coil=12)
_meshes = {}


def mesh_of(g, spec=SPEC):
    if (g, spec) not in _meshes:
        _meshes[g, spec] = build_rod_mesh(g, spec)
    return _meshes[g, spec]


@pytest.mark.parametrize("g", [G, GL], ids=["right", "left"])
@pytest.mark.parametrize("order", [1, 2])
def test_natural_mesh_is_natural_handed_everywhere(g, order):
    m = mesh_of(g, MeshSpec(order=order, elements_per_coil=12))
    ch = rod_chirality(m, m.points, g.chirality)
    assert ch.alpha == 1.0 and ch.perversions == ()
    assert np.all(node_handedness(m, ch) == 1)


@pytest.mark.parametrize("g", [G, GL], ids=["right", "left"])
def test_natural_frames_are_the_frenet_frame(g):
    """In the natural state the fitted material frame is (N, B, T) of the helix (1e-12:
    the section is an exact affine image of (u, v), so the fit is exact)."""
    m = mesh_of(g)
    s, d1, d2, d3 = section_frames(m, m.points)
    _, t, n, b = frame(parameter_of_arclength(s, g), g)
    for got, want in ((d1, n), (d2, b), (d3, t)):
        assert np.abs(got - want).max() < 1e-12


def test_frames_follow_rigid_motions_and_section_twist():
    """A rigid motion x → Q x + a turns the frames by Q and moves the centroids by it; a
    twist of each section by ψ(s) about its tangent turns (d1, d2) by ψ: d1 = cos ψ N +
    sin ψ B (1e-12, exact affine maps of each section)."""
    m = mesh_of(G)
    st = section_stations(m)
    ang = 0.7
    q = np.array([[math.cos(ang), 0, math.sin(ang)], [0, 1, 0],
                  [-math.sin(ang), 0, math.cos(ang)]])
    a = np.array([1.0, -2.0, 3.0])
    s, c0 = section_centerline(m, m.points, st)
    _, c1 = section_centerline(m, m.points @ q.T + a, st)
    assert np.abs(c1 - (c0 @ q.T + a)).max() < 1e-12 * G.length
    _, d1, d2, d3 = section_frames(m, m.points @ q.T + a, st)
    _, t, n, b = frame(parameter_of_arclength(s, G), G)
    assert np.abs(d1 - n @ q.T).max() < 1e-12 and np.abs(d3 - t @ q.T).max() < 1e-12

    psi = 2.0 * m.arclength / G.length  # twist angle of each node's section, rad
    r, tt, nn, bb = frame(parameter_of_arclength(m.arclength, G), G)
    u, v = m.section[:, 0], m.section[:, 1]
    cu, su = np.cos(psi), np.sin(psi)
    x = r + (cu * u - su * v)[:, None] * nn + (su * u + cu * v)[:, None] * bb
    _, d1, d2, d3 = section_frames(m, x, st)
    psi_s = 2.0 * s / G.length
    want = np.cos(psi_s)[:, None] * n + np.sin(psi_s)[:, None] * b
    assert np.abs(d1 - want).max() < 1e-12
    assert np.abs(d3 - t).max() < 1e-12


def test_rigid_turn_and_lift_keep_the_hand():
    """The clamp motions (turn about z, lift along z) do not change handedness."""
    m = mesh_of(G)
    ang = 1.3
    rz = np.array([[math.cos(ang), -math.sin(ang), 0], [math.sin(ang), math.cos(ang), 0],
                   [0, 0, 1]])
    ch = rod_chirality(m, m.points @ rz.T + [0, 0, 5.0], 1)
    assert ch.alpha == 1.0 and ch.perversions == ()


def test_mirrored_upper_part_of_the_mesh_is_a_perversion():
    """Mirroring y → −y the part of the natural mesh above a station where the
    centerline crosses y = 0 (θ = 4π, s_p = 2/3 L) keeps the rod connected and inverts
    the upper part's hand: one perversion at s_p within one station spacing, α = 2/3."""
    m = mesh_of(G)
    s_p = G.length * 2 / 3
    x = m.points.copy()
    upper = m.arclength > s_p
    x[upper, 1] *= -1
    st = section_stations(m)
    ch = rod_chirality(m, x, 1, st)
    spacing = np.diff(st.s).max()
    assert len(ch.perversions) == 1
    assert ch.perversions[0] * G.length == pytest.approx(s_p, abs=spacing)
    assert ch.alpha == pytest.approx(2 / 3, abs=spacing / G.length)
    field = node_handedness(m, ch)
    assert field.shape == (m.n_nodes,)
    assert np.all(field[m.arclength > s_p + spacing] == -1)
    assert np.all(field[m.arclength < s_p - spacing] == 1)


def test_chirality_is_re_exported_by_the_solver_interface():
    from solver.model import Chirality as SolverChirality

    assert SolverChirality is Chirality
