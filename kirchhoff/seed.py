"""Start the 3D FE rod from a state of the Kirchhoff rod: the seed of a snap.

A snap of the FE rod (the injection of a perversion) moves whole coils, and the energy
descent that finds the state beyond it from the unstable one costs hundreds of
factorisations of the 3D tangent. The Kirchhoff rod follows the same protocol with the
same clamps in seconds and meets the same event within a few hundredths of a turn. Its
state beyond the event, carried onto the 3D mesh, starts the FE descent in the basin of
the state sought, a few stiff relaxations away from it.

The map (:func:`solid_positions`): each cross-section of the solid is placed rigidly by
the rod's centerline point and material frame at its arclength, relative to the natural
rod, x = c(s) + R(s)·(X − c̄(s)) with R(s) = D(s)·D̄(s)ᵀ the rotation of the material
frame D = [t, m1, m2] from the natural rod (bars) to the deformed one, and the section
contracted in its plane as Saint-Venant's solution has it for the rod's stretch and change
of curvature.
The natural rod maps onto the reference mesh exactly (R = I, c = c̄, σ = 1), so the map
carries the rod's deformation, not its discretisation error. Frames and centerline are
known at the rod's edge midpoints, s_j = j·h; between them the centerline is interpolated
linearly and the frame by the rotation between its neighbours (scipy's Slerp).

:class:`RodSeeds` follows the rod along the FE's protocol, lazily and only as far as the
FE has asked, and hands the FE the rod's state beyond the rod's own event from the FE's
perversion count, the nearest along the path, continued by the rod's own path follower to
the FE's critical point.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from kirchhoff.rod import KirchhoffRod, _gauge_frame
from solver.newton import NewtonControls
from solver.path import (
    PathControls,
    PathError,
    StepRecord,
    controls_from_case,
    follow_path,
    waypoints_from_case,
)

__all__ = ["RodSeeds", "edge_frames", "rod_seeds", "solid_positions"]


def edge_frames(rod: KirchhoffRod, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per edge j of the rod at state x: the arclength of its midpoint s_j = j·h (N,) mm,
    the midpoint (N, 3) mm and the material frame (N, 3, 3) whose columns are the tangent
    t, m1 and m2 = t × m1 (m1 = cos θ·a + sin θ·b, (a, b) the edge's reference frame)."""
    nodes = rod.nodes(x)
    e = np.diff(nodes, axis=0)
    t = e / np.linalg.norm(e, axis=1)[:, None]
    a, b = (np.column_stack(v) for v in _gauge_frame(tuple(t.T)))
    theta = rod.twist_angles(x)
    m1 = np.cos(theta)[:, None] * a + np.sin(theta)[:, None] * b
    m2 = np.cross(t, m1)
    frames = np.stack([t, m1, m2], axis=2)
    mid = 0.5 * (nodes[:-1] + nodes[1:])
    return np.arange(rod.n_edges) * rod.h, mid, frames


def _interpolated(s_edges, values, s):
    """Piecewise-linear interpolation of (N, k) values at the edges to the arclengths s."""
    return np.column_stack([np.interp(s, s_edges, values[:, k])
                            for k in range(values.shape[1])])


def _curvatures(rod: KirchhoffRod, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(s, k) at the rod's interior nodes: their arclength (N − 1,) mm and the curvature
    vector t′ in the material frame, k = (t′·m1, t′·m2) (N − 1, 2), 1/mm (difference of
    the edge tangents over the edge length, frame averaged over the two edges)."""
    t = frames[:, :, 0]
    dt = np.diff(t, axis=0) / rod.h
    m1 = frames[:-1, :, 1] + frames[1:, :, 1]
    m2 = frames[:-1, :, 2] + frames[1:, :, 2]
    m1 /= np.linalg.norm(m1, axis=1)[:, None]
    m2 /= np.linalg.norm(m2, axis=1)[:, None]
    k = np.column_stack([np.einsum("ni,ni->n", dt, m1), np.einsum("ni,ni->n", dt, m2)])
    return (np.arange(1, rod.n_edges) - 0.5) * rod.h, k


def solid_positions(rod: KirchhoffRod, x_rod: np.ndarray, reference: np.ndarray,
                    arclength: np.ndarray, poisson_ratio: float = 0.5) -> np.ndarray:
    """Node positions (M, 3), mm, of a solid rod carried by the rod state ``x_rod``.

    reference: (M, 3) reference positions X of the solid's nodes (the natural helix,
    whose centerline and frame are the natural rod's); arclength: (M,) the arclength s
    of each node's section, mm; poisson_ratio ν of the section's contraction. Each section
    is placed rigidly by the rod's centerline and material frame (module docstring),
    and deformed in its plane by Saint-Venant's solution for the axial strain the rod
    imposes, e(a, b) = ε + α·a + β·b at the section coordinates (a, b) along the natural
    (m1, m2), with ε the rod's stretch and (α, β) = −(k − k̄) the change of its curvature
    (fibres on the inside of a bend shorten): a ← a − ν(ε a + α(a² − b²)/2 + β a b),
    b ← b − ν(ε b + α a b + β(b² − a²)/2), whose in-plane strains are −ν·e. Why: the
    stretched helix unbends (k falls from 0.25 to ~0.1 /mm on the ci rod), its fibres
    change length by up to 14 %, and without the contraction of an incompressible section
    that is a volume change the bulk modulus (2 000 μ) charges 700 N·mm for, against a
    state energy of 2 N·mm."""
    s_e, c_nat, d_nat = edge_frames(rod, rod.natural_state())
    _, c_def, d_def = edge_frames(rod, x_rod)
    s_k, k_nat = _curvatures(rod, d_nat)
    _, k_def = _curvatures(rod, d_def)
    stretch = np.linalg.norm(np.diff(rod.nodes(x_rod), axis=0), axis=1) / rod.rest_lengths
    s = np.clip(np.asarray(arclength, dtype=float), s_e[0], s_e[-1])
    turn = Rotation.from_matrix(np.einsum("nij,nkj->nik", d_def, d_nat))
    rotation = Slerp(s_e, turn)(s).as_matrix()  # (M, 3, 3)
    offset = np.asarray(reference, dtype=float) - _interpolated(s_e, c_nat, s)
    frame = np.stack([_interpolated(s_e, d_nat[:, :, k], s) for k in range(3)], axis=2)
    local = np.einsum("mji,mj->mi", frame, offset)  # (along t̄, a, b), mm
    eps = np.interp(s, s_e, stretch) - 1.0
    alpha, beta = (-np.interp(s, s_k, k_def[:, j] - k_nat[:, j]) for j in range(2))
    a, b = local[:, 1], local[:, 2]
    nu = float(poisson_ratio)
    local[:, 1] = a - nu * (eps * a + 0.5 * alpha * (a * a - b * b) + beta * a * b)
    local[:, 2] = b - nu * (eps * b + alpha * a * b + 0.5 * beta * (b * b - a * a))
    offset = np.einsum("mij,mj->mi", frame, local)
    return _interpolated(s_e, c_def, s) + np.einsum("mij,mj->mi", rotation, offset)


class RodSeeds:
    """The Kirchhoff rod's states at the FE's (n, z), for the FE's snaps.

    rod, waypoints [(n, z mm), ...] and controls as for the rod's own run of the case's
    protocol (``kirchhoff.rod_output``); reference (M, 3) and arclength (M,) of the
    solid's nodes (``mesh.rodmesh.RodMesh.points`` and ``arclength``); ``window`` in
    turns: how far along n beyond the FE's critical point the rod is followed to find
    its own event (the rod and the FE meet the injection of the paper's rod 0.04 turn
    apart). ``__call__(stage, n, z, perversions)`` returns the solid's node positions
    (M, 3) of the rod's state at (n, z) beyond the rod's event from ``perversions`` to
    another count (:meth:`state`), or None when the rod has none within the window.
    """

    def __init__(self, rod: KirchhoffRod, waypoints: Sequence[tuple[float, float]],
                 controls: PathControls, reference: np.ndarray, arclength: np.ndarray,
                 window: float = 1.0, linear_solver: str = "auto",
                 poisson_ratio: float = 0.5):
        self.rod = rod
        self.waypoints = [tuple(map(float, w)) for w in waypoints]
        self.controls = controls
        self.reference = np.asarray(reference, dtype=float)
        self.arclength = np.asarray(arclength, dtype=float)
        self.window = float(window)
        self.poisson_ratio = float(poisson_ratio)
        self.linear_solver = linear_solver
        self.records: list[StepRecord] = []
        self.counts: list[int] = []
        self.wall_time = 0.0

    # -- the rod's own path, as far as asked
    def _segment_point(self, stage: int, n: float) -> tuple[float, float]:
        """The point of segment ``stage`` at winding n (the segment's end if it does not
        reach n)."""
        (n_a, z_a), (n_b, z_b) = self.waypoints[stage], self.waypoints[stage + 1]
        if n_b == n_a:
            return n_b, z_b
        t = min(max((n - n_a) / (n_b - n_a), 0.0), 1.0)
        return n_a + t * (n_b - n_a), z_a + t * (z_b - z_a)

    def _keep(self, record: StepRecord) -> None:
        self.records.append(record)
        self.counts.append(len(self.rod.chirality(record.x).perversions))

    def _follow_to(self, stage: int, n: float) -> None:
        """Extend the rod's path to the point of segment ``stage`` at winding n."""
        target = self._segment_point(stage, n)
        last = self.records[-1] if self.records else None
        if last is not None and (last.stage > stage or (
                last.stage == stage and _beyond(self.waypoints[stage],
                                                self.waypoints[stage + 1],
                                                (last.n, last.z), target))):
            return
        waypoints = self.waypoints[:stage + 1] + [target]
        t0 = _clock()
        try:
            follow_path(self.rod, waypoints, self.controls, on_step=self._keep,
                        start=last, linear_solver=self.linear_solver)
        except PathError:
            pass  # the states reached are kept; the seed is only a start
        self.wall_time += _clock() - t0

    def __call__(self, stage: int, n: float, z: float, perversions: int) -> np.ndarray | None:
        x = self.state(stage, n, z, perversions)
        if x is None:
            return None
        return solid_positions(self.rod, x, self.reference, self.arclength,
                               self.poisson_ratio)

    def state(self, stage: int, n: float, z: float, perversions: int) -> np.ndarray | None:
        """The rod's dofs at (n, z) of segment ``stage`` beyond the rod's own event from
        ``perversions`` to another count, or None when the rod has no such event on this
        segment within ``window`` turns of n.

        Only an event *from* the FE's count: the seed is the state the same event leads
        to on the rod. A rod state of another count reached the other way (past the
        rod's absorption, say, when the FE folds on its (−) branch) is another branch
        altogether, which the FE's descent is not to be sent to."""
        step = math.copysign(self.window, self.waypoints[stage + 1][0]
                             - self.waypoints[stage][0])
        self._follow_to(stage, n + step)
        events = [i for i in range(1, len(self.records))
                  if self.records[i].stage == stage and self.counts[i - 1] == perversions
                  and self.counts[i] != perversions
                  and abs(self.records[i].n - n) <= self.window]
        if not events:
            return None
        nearest = self.records[min(events, key=lambda i: abs(self.records[i].n - n))]
        return self._continued(nearest, stage, n, z, perversions)

    def _continued(self, record: StepRecord, stage: int, n: float, z: float,
                   perversions: int) -> np.ndarray:
        """The rod's state at (n, z) on the branch of ``record``: its own path follower
        from the record to (n, z), as long as the count stays other than
        ``perversions`` (else the last state that had it)."""
        best = record.x
        if abs(record.n - n) <= 1e-12 and abs(record.z - z) <= 1e-12:
            return best
        found: list[np.ndarray] = []

        def keep(rec: StepRecord) -> None:
            if len(self.rod.chirality(rec.x).perversions) != perversions:
                found.append(rec.x)

        start = replace(record, stage=0, arc=0.0, x_previous=None,
                        arc_previous=math.nan, cuts=1)
        t0 = _clock()
        try:
            follow_path(self.rod, [(record.n, record.z), (n, z)], self.controls,
                        on_step=keep, start=start, linear_solver=self.linear_solver)
        except PathError:
            pass
        self.wall_time += _clock() - t0
        return found[-1] if found else best


def rod_seeds(case, rod_mesh, window: float = 1.0):
    """The FE follower's ``snap_seed`` for a case (solver.path.follow_path): the case's
    Kirchhoff rod ([rod] table) on the case's protocol with the controls of its own run
    (kirchhoff.rod_output), its states carried onto ``rod_mesh`` as FE displacements
    (dofs 3·node + i, mm). Returns (snap_seed, seeds), the RodSeeds for its figures."""
    rod = KirchhoffRod.from_case(case)
    controls = controls_from_case(
        case, predictor=getattr(case.solver, "predictor", "quadratic"),
        newton=NewtonControls(tolerance=case.solver.tolerance,
                              max_iterations=case.solver.max_iterations,
                              descent_iterations=case.solver.snap_iterations))
    seeds = RodSeeds(rod, waypoints_from_case(case), controls, rod_mesh.points,
                     rod_mesh.arclength, window, poisson_ratio=case.material.poisson_ratio)
    reference = np.asarray(rod_mesh.points, dtype=float)

    def snap_seed(stage: int, n: float, z: float, perversions: int) -> np.ndarray | None:
        positions = seeds(stage, n, z, perversions)
        return None if positions is None else (positions - reference).ravel()

    return snap_seed, seeds


def _beyond(a, b, p, q) -> bool:
    """Is p at or beyond q along the segment a → b?"""
    d = np.subtract(b, a)
    return float(np.dot(np.subtract(p, a), d)) >= float(np.dot(np.subtract(q, a), d)) - 1e-12


def _clock() -> float:
    import time

    return time.perf_counter()
