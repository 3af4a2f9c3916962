"""Rod geometry of a deformed configuration: centerline, material frames, handedness.

From the node positions x (N, 3), mm, of a RodMesh in any configuration:
- the centerline is the area centroid of each cross-section (each distinct arclength
  station s of the mesh), with the section's own quadrature weights;
- the material frame (d1, d2, d3) of a section is the rotation part of the
  least-squares affine fit x ≈ c + D (u, v) of its nodes (D = [∂x/∂u, ∂x/∂v], polar
  decomposition D = Q S, d1, d2 = columns of Q, d3 = d1 × d2); in the natural state it
  is the Frenet frame (N, B, T) of the helix;
- the local handedness is the sign of the winding of the centerline about the helix
  axis, relative to the natural chirality: about the z axis (which the clamps fix), or,
  for the clamped rods, about the local helix axis (:func:`clamped_rod_axis`), which in
  the inverted state can lie off z.

Why the winding and not the torsion. The winding rate w(s) = x y' − y x' = ρ² dφ/ds
(the axial component of r × dr/ds, mm) needs only first derivatives of the centerline,
never divides by anything, and is what the experiment counts (turns about the mandrel
axis). The geometric torsion det(r', r'', r''')/|r' × r''|² needs third derivatives
(noise amplified by 1/h³ on a discrete centerline) and is singular where the curvature
vanishes: on straight parts, in the clamp boundary layers and at the perversion itself,
which is an inflection point of the centerline — exactly where a decision is needed.
The twist of the material frame is a different quantity (a helix of either handedness
can carry either sign of twist). The winding is undefined only where the centerline
lies on the axis (ρ = 0, the fully straightened rod), where handedness has no meaning;
such stations are marked 0.

Assumption of the winding criterion: the rod progresses upwards along the axis
(dz/ds ≥ 0 on average), which the clamps impose for z > 0; it does not need dz/ds > 0
locally, so coils collapsed to zero pitch are still classified.

``Chirality`` (the return type) lives here, the lowest stage that computes it;
solver/model.py re-exports it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import skfem

from .rodmesh import RodMesh

__all__ = [
    "Chirality",
    "SectionStations",
    "section_stations",
    "section_centerline",
    "section_frames",
    "frame_centerline",
    "frame_sections",
    "winding_rate",
    "local_axis",
    "clamped_rod_axis",
    "polyline_arclength",
    "chirality_of_centerline",
    "rod_chirality",
    "node_handedness",
    "DEFAULT_MIN_LENGTH",
]

DEFAULT_MIN_LENGTH = 0.02
"""Default shortest run of one handedness kept, as a fraction of the rod length L.

Shorter runs are spurious flips (noise where w ≈ 0, a clamp boundary layer) and are
absorbed by their neighbours. 0.02 L is a fifth of a natural coil of the paper's rod
(9.5 coils), well below the length of the (−) domain at injection (about a coil)."""


@dataclass(frozen=True)
class Chirality:
    """Handedness along the rod, for α, perversions and the classification of snaps.

    alpha        fraction of the arclength whose handedness is the natural one.
    perversions  arclength positions s/L of the handedness changes, ascending.
    s_over_L     (m,) stations along the rod at which ``handedness`` is given.
    handedness   (m,) +1 natural, −1 inverted, 0 undecided (straight or on the axis).
    """

    alpha: float
    perversions: tuple[float, ...]
    s_over_L: np.ndarray
    handedness: np.ndarray


# ---------------------------------------------------------------------------- sections


@dataclass(frozen=True)
class SectionStations:
    """The cross-sections of a RodMesh, computed once per mesh.

    s        (m,) arclength stations, mm, ascending (0 … L).
    nodes    (m, p) node indices of each station; column j is the same section point
             (u, v) = uv[j] at every station.
    uv       (p, 2) section coordinates of the columns, mm.
    weights  (m, p) area weights of each station's nodes (∫ φ_j dA over the discrete
             section), normalised to sum 1: the centroid is weights @ x.
    length   L, mm.
    """

    s: np.ndarray
    nodes: np.ndarray
    uv: np.ndarray
    weights: np.ndarray
    length: float


def section_stations(rod_mesh: RodMesh) -> SectionStations:
    """Group the nodes of a swept rod mesh by section and weigh them.

    The weights are the lumped integrals ∫ φ_i dV of the shape functions over the
    "straightened" mesh with coordinates (u, v, s): there the element maps are products
    of a section map and an axial map, so at each station ∫ φ_i dV is the section weight
    ∫ φ_i dA times a factor common to the station, which the normalisation removes. The
    weights are those of the section of the discrete (isoparametric) mesh, so that the
    centroid of the natural configuration is the helix point to rounding.
    """
    s = rod_mesh.arclength
    length = float(s.max())
    key = np.round(s / length, 10)
    _, station, counts = np.unique(key, return_inverse=True, return_counts=True)
    if np.any(counts != counts[0]):
        raise ValueError("rod mesh: its sections do not all have the same nodes (not swept)")
    m, p = counts.size, int(counts[0])
    scale = float(np.abs(rod_mesh.section).max())
    su = np.round(rod_mesh.section / scale, 9)
    order = np.lexsort((su[:, 1], su[:, 0], station))
    nodes = order.reshape(m, p)
    uv = rod_mesh.section[nodes[0]]
    if np.abs(rod_mesh.section[nodes] - uv[None]).max() > 1e-9 * scale:
        raise ValueError("rod mesh: the sections do not share one layout of (u, v)")

    straight = np.column_stack([rod_mesh.section, s])
    mesh_cls, elem = ((skfem.MeshHex2, skfem.ElementHex2()) if rod_mesh.order == 2
                      else (skfem.MeshHex, skfem.ElementHex1()))
    mesh = mesh_cls(np.ascontiguousarray(straight.T), np.ascontiguousarray(rod_mesh.cells.T))
    basis = skfem.CellBasis(mesh, elem, intorder=5 if rod_mesh.order == 2 else 3)
    lumped = skfem.asm(skfem.LinearForm(lambda v, w: v), basis)
    w = lumped[nodes]
    w = w / w.sum(axis=1, keepdims=True)
    return SectionStations(s=s[nodes[:, 0]].copy(), nodes=nodes, uv=uv, weights=w,
                           length=length)


def section_centerline(rod_mesh: RodMesh, x: np.ndarray,
                       stations: SectionStations | None = None):
    """(s, centroids): the area centroid (m, 3) of each section in configuration x."""
    st = stations or section_stations(rod_mesh)
    xs = np.asarray(x, dtype=float)[st.nodes]  # (m, p, 3)
    return st.s, np.einsum("mp,mpi->mi", st.weights, xs)


def section_frames(rod_mesh: RodMesh, x: np.ndarray, stations: SectionStations | None = None):
    """(s, d1, d2, d3): the material frame of each section, each (m, 3), orthonormal and
    right-handed; d1, d2 the deformed images of the section's u and v directions."""
    st = stations or section_stations(rod_mesh)
    xs = np.asarray(x, dtype=float)[st.nodes]  # (m, p, 3)
    w = st.weights
    centroid = np.einsum("mp,mpi->mi", w, xs)
    q = st.uv[None, :, :] - np.einsum("mp,pa->ma", w, st.uv)[:, None, :]  # (m, p, 2)
    # D = (Σ w (x − c) ⊗ q)(Σ w q ⊗ q)⁻¹, per station
    xq = np.einsum("mp,mpi,mpa->mia", w, xs - centroid[:, None, :], q)
    qq = np.einsum("mp,mpa,mpb->mab", w, q, q)
    d = np.einsum("mia,mab->mib", xq, np.linalg.inv(qq))
    u_, _, vt = np.linalg.svd(d, full_matrices=False)  # d = U S Vᵀ, U (m, 3, 2)
    rot = np.einsum("mia,mab->mib", u_, vt)
    d1, d2 = rot[:, :, 0], rot[:, :, 1]
    return st.s, d1, d2, np.cross(d1, d2)


# ---------------------------------------------------------------------------- handedness


def frame_sections(arclength: np.ndarray) -> np.ndarray:
    """The cross-section of each node (N,): 0, 1, … in ascending reference arclength
    (mm, (N,)), the nodes of equal arclength (to 1e-9 of L) in one section."""
    key = np.round(np.asarray(arclength, dtype=float) / max(float(np.max(arclength)), 1e-300),
                   9)
    return np.unique(key, return_inverse=True)[1]


def frame_centerline(points: np.ndarray, arclength: np.ndarray):
    """(s, centres): the mean of the current node positions of each cross-section
    (nodes of equal reference arclength), s ascending, mm. The O-grid section is symmetric
    under quarter turns, so the mean of its nodes is the section centre exactly in the
    reference state; deformed, it differs from the area centroid by the strain times the
    section size (≪ d), which is below what the contact test resolves. Needs only the
    frame, not the mesh files (reading those imports all of VTK: 20 s here)."""
    station = frame_sections(arclength)
    count = np.bincount(station).astype(float)
    centres = np.stack([np.bincount(station, weights=points[:, i]) / count for i in range(3)],
                       axis=1)
    s = np.bincount(station, weights=np.asarray(arclength, dtype=float)) / count
    return s, centres


def polyline_arclength(points: np.ndarray) -> np.ndarray:
    """Cumulative arclength (m,) of a polyline (m, 3), starting at 0."""
    seg = np.linalg.norm(np.diff(np.asarray(points, dtype=float), axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(seg)])


def winding_rate(s: np.ndarray, centerline: np.ndarray,
                 axis: np.ndarray | None = None) -> np.ndarray:
    """w(s) = (x − a_x) dy/ds − (y − a_y) dx/ds = ρ² dφ/ds, mm, at each station: the
    winding about the vertical line through the axis point a(s) (m, 2) mm, the z axis
    when ``axis`` is None (second-order differences)."""
    c = np.asarray(centerline, dtype=float)
    dc = np.gradient(c, np.asarray(s, dtype=float), axis=0)
    a = np.zeros((c.shape[0], 2)) if axis is None else np.asarray(axis, dtype=float)
    return (c[:, 0] - a[:, 0]) * dc[:, 1] - (c[:, 1] - a[:, 1]) * dc[:, 0]


def local_axis(s: np.ndarray, centerline: np.ndarray, window: float) -> np.ndarray:
    """The helix axis's (x, y) near each station (m, 2), mm: the mean of the centerline
    over the arclength window [a, a + window] centred on the station and shifted to lie
    inside the rod (the whole rod if it is shorter).

    Why: the clamps hold the rod's ends on a circle about the z axis, but a helix whose
    radius differs from the clamps' can have its axis off z. On the Kirchhoff rod of the
    paper's rod at n = −8.5 (z/L = 0.82) the inverted helix lay entirely on one side of
    z (y from 0 to 5.1 mm, the clamps at x = ±3.9): z passed outside the coils, the
    winding about it changed sign twice per turn and α flickered between 0.06 and 0.32
    from one state to the next. The mean over a window of length W of a helix of turn
    length P is its axis offset by ρ|sin(πW/P)/(πW/P)|, less than ρ whenever
    W ≥ P/2: the point stays inside the coil and the sign of the winding about it is
    the handedness. A natural coil's length is such a window for every state of the
    unwinding (a turn of either phase is 1–1.4 natural coils)."""
    s = np.asarray(s, dtype=float)
    c = np.asarray(centerline, dtype=float)[:, :2]
    span = s[-1] - s[0]
    width = min(float(window), span)
    if width <= 0:
        return c.copy()
    # ∫ c ds, trapezoidal: the window mean is a difference of this primitive
    prim = np.concatenate([np.zeros((1, 2)),
                           np.cumsum(0.5 * (c[1:] + c[:-1]) * np.diff(s)[:, None], axis=0)])
    lo = np.clip(s - 0.5 * width, s[0], s[-1] - width)
    hi = lo + width
    mean = [(np.interp(hi, s, prim[:, k]) - np.interp(lo, s, prim[:, k])) / width
            for k in range(2)]
    return np.stack(mean, axis=1)


def clamped_rod_axis(s: np.ndarray, centerline: np.ndarray, window: float) -> np.ndarray:
    """The axis (m, 2), mm, about which a rod clamped on the z axis winds: the local axis
    (:func:`local_axis`) in the interior, tapered linearly to the z axis over the half
    window next to each end.

    Why the taper: the clamps hold the ends on a circle about z and the rod leaves them
    winding about z, while the one-coil mean next to a clamp is biased by the boundary
    layer, which is not a turn of one helix (4.5 mm off z at the ends of the inverted
    paper's rod, 2.9 mm in its interior). Without the taper the boundary layers'
    natural-handed runs came and went between neighbouring states (α jumped by up to
    0.06 on the Kirchhoff rod of fig3, 72 elements per coil); with it the largest jump
    between neighbouring states is 0.005 in the mixed and 0.004 in the inverted state,
    as smooth as the winding about z was where z lies inside the coils."""
    a = local_axis(s, centerline, window)
    s = np.asarray(s, dtype=float)
    half = 0.5 * min(float(window), s[-1] - s[0])
    if half <= 0:
        return a
    weight = np.clip(np.minimum(s - s[0], s[-1] - s) / half, 0.0, 1.0)
    return a * weight[:, None]


def _runs(s: np.ndarray, w: np.ndarray, h: np.ndarray):
    """Maximal runs of equal handedness: list of [sign, start, end] (mm). A boundary
    between opposite signs is the zero of w interpolated linearly between the two
    stations; a boundary with an undecided station is the midpoint."""
    runs = [[int(h[0]), float(s[0]), None]]
    for i in np.flatnonzero(h[1:] != h[:-1]):
        if h[i] * h[i + 1] < 0:
            b = s[i] + (s[i + 1] - s[i]) * w[i] / (w[i] - w[i + 1])
        else:
            b = 0.5 * (s[i] + s[i + 1])
        runs[-1][2] = float(b)
        runs.append([int(h[i + 1]), float(b), None])
    runs[-1][2] = float(s[-1])
    return runs


def _merge_equal(runs):
    out = [list(runs[0])]
    for r in runs[1:]:
        if r[0] == out[-1][0]:
            out[-1][2] = r[2]
        else:
            out.append(list(r))
    return out


def _filter_short(runs, min_length: float):
    """Absorb runs shorter than min_length, shortest first: at an end of the rod into its
    neighbour; between two runs of one sign into them; between opposite signs split at
    its midpoint (the handedness change is put there)."""
    runs = _merge_equal(runs)
    while len(runs) > 1:
        lengths = [r[2] - r[1] for r in runs]
        i = int(np.argmin(lengths))
        if lengths[i] >= min_length:
            break
        if i == 0:
            runs[1][1] = runs[0][1]
            del runs[0]
        elif i == len(runs) - 1:
            runs[-2][2] = runs[-1][2]
            del runs[-1]
        elif runs[i - 1][0] == runs[i + 1][0]:
            runs[i - 1][2] = runs[i + 1][2]
            del runs[i:i + 2]
        else:
            mid = 0.5 * (runs[i][1] + runs[i][2])
            runs[i - 1][2] = mid
            runs[i + 1][1] = mid
            del runs[i]
        runs = _merge_equal(runs)
    return runs


def chirality_of_centerline(s: np.ndarray, centerline: np.ndarray, natural_chirality: int,
                            length: float, *, min_length: float | None = None,
                            tolerance: float | None = None,
                            axis: np.ndarray | None = None) -> Chirality:
    """Handedness along a centerline given at stations s (m,), mm, ascending.

    The Kirchhoff rod calls this with its node positions (s from
    :func:`polyline_arclength`), the FE rod through :func:`rod_chirality`.

    natural_chirality  +1 (right-handed natural helix, n0 > 0) or −1.
    length             rod length L, mm (alpha and the perversions are fractions of it).
    min_length         shortest run of one handedness kept, mm (default
                       DEFAULT_MIN_LENGTH·L); shorter runs are spurious and absorbed.
    tolerance          |w| at or below which a station is undecided (0), mm (default
                       1e-9·L: only a centerline on the axis, to rounding).
    axis               (m, 2) mm: the (x, y) of the vertical axis to wind about at each
                       station (:func:`local_axis`, :func:`clamped_rod_axis`); None:
                       the z axis.

    alpha is the natural-handed length over L (undecided parts count as not natural);
    a perversion is each change between +1 and −1 runs, and the middle of an undecided
    run longer than min_length that separates opposite handedness.
    """
    s = np.asarray(s, dtype=float)
    w = winding_rate(s, centerline, axis) * float(natural_chirality)
    tol = 1e-9 * length if tolerance is None else tolerance
    h = np.where(w > tol, 1, np.where(w < -tol, -1, 0))
    min_len = DEFAULT_MIN_LENGTH * length if min_length is None else min_length
    runs = _filter_short(_runs(s, w, h), min_len)

    alpha = sum(r[2] - r[1] for r in runs if r[0] == 1) / length
    perversions = []
    for i in range(len(runs) - 1):
        a, b = runs[i], runs[i + 1]
        if a[0] * b[0] < 0:
            perversions.append(a[2] / length)
        elif b[0] == 0 and i + 2 < len(runs) and a[0] * runs[i + 2][0] < 0:
            perversions.append(0.5 * (b[1] + b[2]) / length)
    ends = np.array([r[2] for r in runs])
    signs = np.array([r[0] for r in runs])
    # each station takes the sign of the run it lies in (ends are inclusive on the left)
    hs = signs[np.minimum(np.searchsorted(ends, s, side="left"), len(runs) - 1)]
    return Chirality(alpha=float(alpha), perversions=tuple(perversions),
                     s_over_L=s / length, handedness=hs.astype(np.int8))


def rod_chirality(rod_mesh: RodMesh, x: np.ndarray, natural_chirality: int,
                  stations: SectionStations | None = None, *,
                  min_length: float | None = None) -> Chirality:
    """Handedness of the FE rod in configuration x, from its section centroids."""
    st = stations or section_stations(rod_mesh)
    s, c = section_centerline(rod_mesh, x, st)
    return chirality_of_centerline(s, c, natural_chirality, st.length, min_length=min_length)


def node_handedness(rod_mesh: RodMesh, chirality: Chirality) -> np.ndarray:
    """Per-node handedness (N,) int8 for VTU output: that of the nearest station."""
    s_over_l = rod_mesh.arclength / float(rod_mesh.arclength.max())
    st = chirality.s_over_L
    i = np.clip(np.searchsorted(st, s_over_l), 1, st.size - 1)
    i = np.where(np.abs(s_over_l - st[i - 1]) <= np.abs(s_over_l - st[i]), i - 1, i)
    return chirality.handedness[i]


def clamped_rod_chirality(s: np.ndarray, centerline: np.ndarray, natural_chirality: int,
                          length: float, coil_length: float) -> Chirality:
    """Handedness of a rod clamped at both ends, as both rod models report it.

    alpha and the handedness along s use the default filter; the perversions are
    counted ignoring runs of one handedness shorter than one coil (``coil_length``, mm).
    The clamps impose the natural helix's end frame, so 0.3–0.5 coil next to each
    clamp keeps the natural winding sense in every state (measured on the Kirchhoff
    rod of the paper's rod); with the default filter those boundary layers would count
    as two extra perversions and an injection would read 0 → 2. They do belong to α
    (the natural-handed length). The winding is taken about the local helix axis
    (:func:`clamped_rod_axis`: the centerline's mean over one coil, tapered to z at the
    clamps), not about z: an inverted helix's axis can leave z (:func:`local_axis`)."""
    axis = clamped_rod_axis(s, centerline, coil_length)
    local = chirality_of_centerline(s, centerline, natural_chirality, length, axis=axis)
    turns = chirality_of_centerline(s, centerline, natural_chirality, length,
                                    min_length=coil_length, axis=axis)
    return Chirality(alpha=local.alpha, perversions=turns.perversions,
                     s_over_L=local.s_over_L, handedness=local.handedness)
