"""The Kirchhoff rod as the start of the FE rod's snaps (kirchhoff.seed) and the path
follower's seeded snap (solver.path ``snap_seed``, solver.stability.descend_from_seed)."""

import numpy as np
import pytest
from test_path import TRUSS_CONTROLS, Truss, _run, truss_exact

from casemodel.case import case_from_dict
from kirchhoff.rod import KirchhoffRod, _rotation_z
from kirchhoff.seed import RodSeeds, solid_positions
from mesh.helix import build_rod_mesh
from solver.hyperelastic import FERod
from solver.model import Chirality
from solver.path import controls_from_case, follow_path, waypoints_from_case

CI = {"geometry": {"radius": 3.9, "pitch": 4.7, "thickness": 1.7, "coils": 1.0},
      "mesh": {"order": 2, "core_divisions": 1, "ring_divisions": 1,
               "elements_per_coil": 12},
      "protocol": {"z_over_L": 0.82, "max_step": 0.04}, "rod": {"elements_per_coil": 48}}


@pytest.fixture(scope="module")
def one_coil():
    case = case_from_dict(CI)
    return case, build_rod_mesh(case.geometry, case.mesh), KirchhoffRod.from_case(case)


def test_the_natural_rod_maps_onto_the_reference_mesh(one_coil):
    # the map carries the rod's deformation relative to the natural rod, so its own
    # discretisation error (the chords of its 48 edges per coil cut the helix by ~1e-2
    # mm) does not appear: only round-off of the frames' products, ~1e-15 mm
    _, mesh, rod = one_coil
    p = solid_positions(rod, rod.natural_state(), mesh.points, mesh.arclength)
    assert np.abs(p - mesh.points).max() < 1e-12


def test_a_rigid_turn_of_the_rod_turns_the_solid_rigidly(one_coil):
    # turning every node about the axis by φ and advancing every twist angle by φ (the
    # frame's equivariance, kirchhoff.rod) is a rigid motion: no stretch, no change of
    # curvature, so the section is not contracted and the solid turns as one body
    _, mesh, rod = one_coil
    phi = 0.7
    x = rod.natural_state()
    pos = x[rod._pos] @ _rotation_z(phi).T + [0.0, 0.0, 1.5]
    x[rod._pos] = pos
    x[rod._theta] += phi
    p = solid_positions(rod, x, mesh.points, mesh.arclength)
    expected = mesh.points @ _rotation_z(phi).T + [0.0, 0.0, 1.5]
    assert np.abs(p - expected).max() < 1e-12


def test_the_section_contracts_so_that_the_stretched_helix_keeps_its_volume(one_coil):
    # the rod stretched to z = 0.82 L unbends (its curvature falls from 0.25 to ~0.1 /mm),
    # so its fibres change length by up to ~15 % across the section. Placed rigidly the
    # solid's volume changes by as much (J − 1 ~ e); with Saint-Venant's contraction for
    # ν = 1/2 by O(e²) only. The bound 0.25 leaves a factor ~2 on the ratio measured
    # (0.12: max |J − 1| 0.017 against 0.14 on this coil).
    case, mesh, rod = one_coil
    records = []
    follow_path(rod, waypoints_from_case(case)[:2], controls_from_case(case),
                on_step=records.append)
    x = records[-1].x
    model = FERod(mesh, case.geometry, case.material)
    deviation = {}
    for nu in (0.0, 0.5):
        p = solid_positions(rod, x, mesh.points, mesh.arclength, poisson_ratio=nu)
        jac = model.fields((p - mesh.points).ravel())["cell"]["J"]
        deviation[nu] = float(np.abs(np.asarray(jac) - 1.0).max())
    assert deviation[0.0] > 0.05  # the test can fail: the unbending is there
    assert deviation[0.5] < 0.25 * deviation[0.0], deviation


class PervertedTruss(Truss):
    """The von Mises truss whose far branch (apex below the supports) counts as one
    perversion: a snap through it changes the count, as an FE injection does."""

    def chirality(self, x):
        below = x[1] < 0
        return Chirality(0.0 if below else 1.0, (0.5,) if below else (),
                         np.array([0.5]), np.array([-1 if below else 1]))


def _truss_snap(seed, model_class=PervertedTruss):
    model = model_class()
    asked = []

    def snap_seed(stage, n, z, perversions):
        asked.append((stage, n, z, perversions))
        return seed(model, z)

    result, _ = _run(model, [(0.0, model.h), (0.0, -1.5 * model.h)], TRUSS_CONTROLS,
                     snap_seed=None if seed is None else snap_seed)
    (event,) = result.events
    return model, event, asked


def test_a_seed_beyond_the_snap_is_kept_and_saves_the_descent():
    # the seed: the far branch's exact state at the snap's clamps, off by 1e-3 in both
    # coordinates (a start, not the answer). The descent from it must end on the same
    # state as the descent from the fold (to the Newton tolerance, 1e-8 of the reaction
    # over the stiffness there: < 1e-6), in fewer iterations.
    _, _, _, far, _ = truss_exact(Truss())

    def near_far(model, z):
        return np.array([1e-3, far(z) - 1e-3, z])

    model, plain, _ = _truss_snap(None)
    _, seeded, asked = _truss_snap(near_far)
    assert asked and asked[0][3] == 0  # asked for a state with another count than 0
    assert seeded.event_info["seed"] == "kept" and plain.event_info["seed"] == ""
    assert seeded.event == plain.event and seeded.z == plain.z
    assert np.abs(seeded.x - plain.x).max() < 1e-6
    assert seeded.event_info["descent_iterations"] < plain.event_info["descent_iterations"]


def test_a_seed_that_keeps_the_count_is_rejected():
    # on the plain truss the far branch has the same count as the upper one (none): a
    # seed is meant for the state beyond an event, so one whose descent keeps the count
    # is not kept, and the snap descends from the fold as without it, to the same state
    _, _, _, far, _ = truss_exact(Truss())

    def near_far(model, z):
        return np.array([1e-3, far(z) - 1e-3, z])

    _, plain, _ = _truss_snap(None, Truss)
    _, seeded, _ = _truss_snap(near_far, Truss)
    assert seeded.event_info["seed"] == "rejected"
    assert np.abs(seeded.x - plain.x).max() < 1e-6


def test_the_rod_seeds_hand_over_the_rods_state_of_another_count():
    # the 3-coil (ci) rod of the paper's section: its own run of the protocol injects a
    # perversion. Asked 0.02 turn before that injection (where the FE's, the earlier one
    # on the paper's rod, would be) for a state of another count than 0, the seeds return
    # the rod's mixed state continued back to that point: one perversion, at (n, z).
    case = case_from_dict({**CI, "geometry": {**CI["geometry"], "coils": 3.0},
                           "rod": {"elements_per_coil": 24}})
    rod = KirchhoffRod.from_case(case)
    mesh = build_rod_mesh(case.geometry, case.mesh)
    seeds = RodSeeds(rod, waypoints_from_case(case), controls_from_case(case), mesh.points,
                     mesh.arclength)
    seeds._follow_to(1, 0.0)  # the rod's own path to n = 0, past its injection (~1.3)
    (injection,) = [r for r in seeds.records if r.event == "injection"]
    n = injection.n + 0.02
    x = seeds.state(injection.stage, n, injection.z, 0)
    assert x is not None and len(rod.chirality(x).perversions) == 1
    # at (n, z): its clamped dofs are the clamps' there, to round-off
    assert np.abs(x[rod.clamped] - rod.clamp_values(n, injection.z)).max() < 1e-9
    # asked from a state of 1 perversion the seeds offer nothing there: the rod's event
    # nearby goes from 0 to 1, and its (+) states of count 0 are another branch (an FE
    # fold on the mixed branch is not to be sent back to the natural helix)
    assert seeds.state(injection.stage, n, injection.z, 1) is None
