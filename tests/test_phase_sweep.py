"""The phase diagram (Fig. 1(b)) from sweeps: the points of a horizontal trajectory, the
table, self-contact, and a real small sweep of the ci rod on a LocalCluster of 2 workers
through ``helixfem phase-diagram``."""

from __future__ import annotations

import csv
import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from casemodel.case import case_from_dict
from postprocess import phase_points as pp
from postprocess.phase_table import CONTACT_MARK, contact_lines, phase_table, table_markdown

ROOT = Path(__file__).resolve().parents[1]
CASES = ROOT / "cases"
CI = {"geometry": {"coils": 3.0}}


def write(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    return path


# ---------------------------------------------------------------------------- points


def test_which_protocols_are_horizontal():
    assert pp.horizontal_height(case_from_dict({**CI, "protocol": {"z_over_L": 0.7}})) == 0.7
    vertical = {"path": [[3.0, 0.82], [-1.35, 0.82], [-1.35, 0.99]]}
    assert pp.horizontal_height(case_from_dict({**CI, "protocol": vertical})) is None
    stretch = {"path": [[3.0, 0.82]]}
    assert pp.horizontal_height(case_from_dict({**CI, "protocol": stretch})) is None


def test_the_repositorys_horizontal_sweeps_load():
    from helixfem.sweep_spec import load_sweep

    fe = load_sweep(CASES / "sweeps" / "phase-horizontal-fe.toml")
    assert fe.stages == ("mesh", "solve", "kirchhoff", "post")
    # the heights the Fig. 2 cases do not cover first, 0.55 (below a passage) last
    assert [pp.horizontal_height(v.case) for v in fe.variants] == [0.75, 0.65, 0.82, 0.88,
                                                                   0.93, 0.55]
    assert {v.case.mesh.elements_per_coil for v in fe.variants} == {24}  # the default mesh
    assert {v.case.solver.threads for v in fe.variants} == {1}  # one core per dask worker
    rod = load_sweep(CASES / "sweeps" / "phase-horizontal-rod.toml")
    heights = sorted(pp.horizontal_height(v.case) for v in rod.variants)
    assert heights == pytest.approx(np.arange(0.40, 0.951, 0.05), abs=1e-12)
    assert rod.stages == ("kirchhoff",)


def test_the_fe_verticals_start_from_the_horizontal_fe_run():
    # each vertical FE variant shares the 0.82 horizontal variant's path down to its n,
    # so its solve takes that run's states (helixfem.branch)
    from helixfem.branch import shared_path
    from helixfem.sweep_spec import load_sweep
    from solver.path_controls import waypoints_from_case

    sweep = load_sweep(CASES / "sweeps" / "phase-horizontal-fe.toml")
    horizontal = {pp.horizontal_height(v.case): v for v in sweep.variants}[0.82]
    vertical = load_sweep(CASES / "sweeps" / "phase-vertical-fe.toml")
    assert len(vertical.variants) == 4
    for v in vertical.variants:
        source = (vertical.output / v.name / v.case.protocol.start_from).resolve()
        assert source == (sweep.output / horizontal.name).resolve()
        n0, length = v.case.geometry.coils, v.case.geometry.length
        scale = np.array([n0, length])
        leg, shared = shared_path(np.asarray(waypoints_from_case(v.case)) / scale,
                                  np.asarray(waypoints_from_case(horizontal.case)) / scale)
        n_t = v.trajectory["n_over_n0"]
        assert leg == 1 and shared == pytest.approx(1.0 - n_t, abs=1e-12)


def rod_table(case, gaps=None):
    """A rod.csv-like table: the stretch at n0, then the unwinding at z with (+) rows, a
    bifurcation into the mixed state at n = 1.3 (M −0.12 → −0.05, 0.015 N·mm released),
    mixed rows, a continuous absorption at n = 0.1 and (−) rows."""
    g = case.geometry
    z = 0.82 * g.length
    n = np.array([3.0, 3.0, 3.0, 2.0, 1.35, 1.3, 1.0, 0.5, 0.2, 0.1, -1.0, -3.0])
    zz = np.array([g.z0, 0.5 * (g.z0 + z), z, *[z] * 9])
    state = np.array(["+"] * 5 + ["mixed"] * 4 + ["-"] * 3, dtype=object)
    torque = np.array([0, -0.05, -0.08, -0.10, -0.12, -0.05, -0.051, -0.052, -0.053, -0.06,
                       -0.1, -0.2])
    event = np.array([""] * 12, dtype=object)
    kind = np.array([""] * 12, dtype=object)
    released = np.full(12, np.nan)
    event[5], kind[5], released[5] = "injection", "bifurcation", 0.015
    event[9], kind[9] = "absorption", "continuous"
    gap = np.full(12, 0.5) if gaps is None else np.asarray(gaps, float)
    return {"n": n, "z": zz, "torque": torque, "tension": np.linspace(0, 0.1, 12),
            "energy": np.linspace(0, 1, 12), "alpha": np.where(state == "+", 1.0, 0.5),
            "state": state, "event": event, "event_kind": kind, "energy_released": released,
            "contact_gap": gap}


def test_injection_and_absorption_of_a_rod_table():
    case = case_from_dict({**CI, "protocol": {"z_over_L": 0.82}})
    gaps = np.full(12, 0.5)
    gaps[[5, 6]] = [-0.1, -0.02]  # the state after the injection and the next: in contact
    got = pp.model_points(rod_table(case, gaps), None, 0.82 * case.geometry.length, 3.0)
    assert got["injection_n"] == 1.3 and got["injection_n_over_n0"] == pytest.approx(1.3 / 3)
    assert got["injection_kind"] == "bifurcation"
    assert got["injection_torque_jump"] == pytest.approx(-0.05 - -0.12)
    assert got["injection_energy_released"] == 0.015
    assert got["injection_contact"] is True and got["absorption_contact"] is False
    assert got["absorption_n_over_n0"] == pytest.approx(0.1 / 3)
    assert got["absorption_kind"] == "continuous"
    assert got["events"] == "absorption=1 injection=1"
    assert got["contact_states"] == 2 and got["contact_gap_min"] == -0.1
    assert got["contact_n_over_n0_min"] == pytest.approx(1.0 / 3)
    assert got["contact_n_over_n0_max"] == pytest.approx(1.3 / 3)
    assert got["plateau_torque_mean"] == pytest.approx(np.mean([-0.05, -0.051, -0.052, -0.053]))


def test_an_unlabelled_absorption_is_the_change_of_state():
    # a perversion count 2 -> 0 (the rod at z/L = 0.95) labels no absorption
    case = case_from_dict({**CI, "protocol": {"z_over_L": 0.82}})
    t = rod_table(case)
    t["event"][9], t["event_kind"][9] = "", ""
    got = pp.model_points(t, None, 0.82 * case.geometry.length, 3.0)
    assert got["absorption_n"] == 0.1 and got["absorption_kind"] == "state change"
    assert got["absorption_torque_jump"] == pytest.approx(-0.06 - -0.053)
    assert got["injection_n"] == 1.3 and got["events"] == "injection=1"


def test_biphasic_contact_is_a_mixed_state_with_negative_tau_minus():
    t = {"n": np.arange(4.0), "state": np.array(["+", "mixed", "mixed", "-"], dtype=object),
         "tau_minus": np.array([np.nan, -0.01, 0.02, -0.03])}
    assert pp.contact_mask(t).tolist() == [False, True, False, False]


def test_horizontal_points_carry_eq6_and_the_biphasic_at_the_same_n():
    case = case_from_dict({**CI, "protocol": {"z_over_L": 0.82}})
    rod = rod_table(case)
    biphasic = {k: rod[k] for k in ("n", "z", "state", "alpha")}
    biphasic["torque"] = np.full(12, -0.04)
    biphasic["event"] = np.array([""] * 12, dtype=object)
    out = pp.horizontal_points(case, {"rod": rod, "biphasic": biphasic, "fe": None})
    assert out["unwind_z_over_L"] == 0.82
    assert out["eq6_plateau_torque"] < 0
    assert out["rod_plateau_biphasic_same_n"] == pytest.approx(-0.04)
    assert "fe_injection_n" not in out


# ---------------------------------------------------------------------------- table


def test_the_table_merges_sweeps_by_height_and_marks_contact():
    rows = [  # as csv.DictReader gives them: strings
        {"unwind_z_over_L": "0.82", "rod_rows": "40", "rod_injection_n_over_n0": "0.45",
         "rod_absorption_n_over_n0": "0.03", "biphasic_rows": "90",
         "biphasic_injection_n_over_n0": "0.73", "biphasic_absorption_n_over_n0": "-0.73",
         "rod_contact_states": "2", "rod_injection_contact": "True"},
        {"unwind_z_over_L": "0.9", "rod_rows": "30", "rod_injection_n_over_n0": "0.3",
         "biphasic_rows": "80", "biphasic_injection_n_over_n0": "0.6",
         "rod_contact_states": "0", "rod_injection_contact": "False"},
        {"unwind_z_over_L": "0.820000000001", "fe_rows": "50",
         "fe_injection_n_over_n0": "0.46", "fe_contact_states": "0"},
        {"trajectory.n_over_n0": "-0.45"},  # a vertical trajectory: not in the table
        {"unwind_z_over_L": "0.5", "variant": "z_over_L=0.5", "status": "failed",
         "error": "PathError: stopped", "rod_rows": "88", "rod_n_end_over_n0": "0.573",
         "rod_injection_n_over_n0": ""},
    ]
    table = phase_table(rows)
    assert [r["z_over_L"] for r in table] == [0.5, 0.82, 0.9]
    failed, low = table[0], table[1]
    assert failed["stopped_at_rod"] == 0.573 and "PathError" in failed["stopped"]
    assert math.isnan(failed["injection_rod"]) and math.isnan(low["stopped_at_rod"])
    assert "Stopped before the end of the path" in table_markdown(table)
    table = table[1:]
    assert low["injection_fe"] == 0.46 and low["injection_rod"] == 0.45
    assert low["injection_offset_rod"] == pytest.approx(0.45 - 0.73)
    assert low["injection_offset_fe"] == pytest.approx(0.46 - 0.73)
    assert low["injection_contact_rod"] and not low["injection_contact_fe"]
    assert low["contact_states_rod"] == 2 and low["contact_states_fe"] == 0
    assert math.isnan(table[1]["absorption_rod"]) and math.isnan(table[1]["injection_fe"])
    md = table_markdown(table)
    assert f"0.45{CONTACT_MARK}" in md and f"0.3{CONTACT_MARK}" not in md
    warnings = contact_lines(table)
    assert len(warnings) == 1 and "z/L = 0.82" in warnings[0] and "injection" in warnings[0]


def test_a_stop_is_listed_by_its_reason():
    """A follower that stopped after a snap found nothing has a long message whose reason
    comes last (solver.snaps.snap_failure): the table lists that part, not the start."""
    from postprocess.phase_table import stop_reason

    message = ("PathError: path following stopped on stage 1 going from n = 4.928711, z = "
               "154.07296 mm to n = 4.9285346, z = 154.07296 mm: unstable state after 1 "
               "iterations, and the step 9.29e-06 would be below min_step = 1e-05; the last "
               "converged state (step 111) is n = 4.928711, z = 154.07296 mm; the last snap "
               "tried (at n = 4.9285346) found no stable state: its descent stopped "
               "unconverged (stalled, 241 iterations) at E = 4.39548 N·mm, residual 0.0575 N"
               ": edge 601 of 685 points straight down (t_z = -0.999999), at the rod "
               "frame's singularity t = −e_z")
    reason = stop_reason(message)
    assert reason.startswith("the last snap tried (at n = 4.9285346)")
    assert reason.endswith("singularity t = −e_z")
    assert stop_reason("PathError: stopped") == "PathError: stopped"


def test_phase_diagram_of_a_sweep_not_run_is_exit_2(tmp_path):
    shutil.copy(CASES / "ci" / "case.toml", write(tmp_path / "ci" / "case.toml", ""))
    f = write(tmp_path / "sweeps" / "h.toml", 'base = "../ci"\noutput = "out"\n'
              '[vary]\n"protocol.z_over_L" = [0.8, 0.9]\n')
    r = subprocess.run([sys.executable, "-m", "helixfem", "phase-diagram", str(f)],
                       capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert r.returncode == 2, r.stderr
    assert "no sweep.csv" in r.stderr and "helixfem sweep" in r.stderr
    assert "Traceback" not in r.stderr


# ---------------------------------------------------------------------------- a real sweep

# The ci rod at 12 elements per coil (as cases/sweeps/ci.toml): the test checks the sweep
# machinery and where the points land, not the rod's accuracy.
ROD = '"rod.elements_per_coil" = 12\n'
SWEEPS = {
    # two horizontal trajectories, the rod model (and the biphasic model) only
    "h.toml": 'stages = ["kirchhoff"]\n[set]\n' + ROD
              + '[vary]\n"protocol.z_over_L" = [0.82, 0.9]\n',
    # one vertical trajectory through the mixed state: at z/L = 0.82 this rod is mixed
    # from n/n0 = 0.44 to 0.06, so it is mixed at 0.3 when z starts to rise
    "v.toml": 'stages = ["kirchhoff"]\n[set]\n' + ROD + '"trajectory.z_start" = 0.82\n'
              '"trajectory.z_end" = 0.99\n[vary]\n"trajectory.n_over_n0" = [0.3]\n',
    # the same two horizontal trajectories in 3D FE, each starting from the suite's ci
    # run (conftest.py's, at z/L = 0.82; [protocol] start_from, as the FE vertical sweep
    # does): at 0.82 the variant takes all of that run's states, at 0.9 the stretch to
    # 0.82, and solves the rest of its path, where its injection and its absorption are
    # continuous (this fixture took 126 s and 295 s in two clean-clone runs of .ci/run)
    "fe.toml": 'stages = ["mesh", "solve", "kirchhoff"]\n[set]\n' + ROD
               + '"protocol.start_from" = "{ci_run}"\n'
               + '[vary]\n"protocol.z_over_L" = [0.82, 0.9]\n',
}
# Biphasic points against phase_diagram.csv: the table's row at the trajectory's own
# height (kirchhoff.biphasic adds the protocol's heights to its grid) is the tie line
# ending at that height, and biphasic.csv's boundary state is the same tie line found by
# bracketing along the unwinding; the two agree to the tie-line solver's tolerance
# (measured: 4e-9 at both heights, phase_table.csv's 8 digits included), far below 1e-4
# (the figure), while a wrong branch, row or sign is off by > 0.1.
BIPHASIC_TOL = 1e-4


@pytest.fixture(scope="module")
def phase_run(tmp_path_factory, ci_run):
    from helixfem.sweep import run_sweep

    root = tmp_path_factory.mktemp("cases")
    shutil.copy(CASES / "ci" / "case.toml", write(root / "ci" / "case.toml", ""))
    files, said = [], []
    for name, body in SWEEPS.items():
        body = body.replace("{ci_run}", ci_run[0].resolve().as_posix())
        f = write(root / "sweeps" / name, f'base = "../ci"\noutput = "runs/{name[:-5]}"\n'
                  + body)
        assert run_sweep(f, workers=2, say=said.append) == 0, said
        files.append(f)
    out = root / "phase"
    r = subprocess.run([sys.executable, "-m", "helixfem", "phase-diagram", *map(str, files),
                        "--output", str(out)], capture_output=True, text=True,
                       timeout=120, cwd=ROOT)
    return root, out, r, said


def read_csv(path: Path) -> list[dict]:
    with open(path, encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def test_the_sweeps_ran_on_a_local_cluster(phase_run):
    root, out, r, said = phase_run
    assert sum("LocalCluster with 2 worker" in s for s in said) == 3
    assert r.returncode == 0, r.stderr
    assert (out / "phase_diagram.png").stat().st_size > 10_000
    # each horizontal sweep draws its own table and figure too
    assert (root / "sweeps" / "runs" / "h" / "phase_table.md").exists()
    assert (root / "sweeps" / "runs" / "h" / "plots" / "phase_diagram_horizontal.png").exists()


def test_the_points_land_in_the_figures_table(phase_run, ci_run):
    root, out, _, _ = phase_run
    table = {round(float(r["z_over_L"]), 6): r for r in read_csv(out / "phase_table.csv")}
    assert sorted(table) == [0.82, 0.9]
    runs = root / "sweeps" / "runs"
    for z, r in table.items():
        for ev in ("injection", "absorption"):
            rod = float(r[f"{ev}_rod"])
            # the finite rod injects later (smaller n) and absorbs earlier (larger n) than
            # the infinite one
            assert math.isfinite(rod)
            assert (rod < float(r[f"{ev}_biphasic"])) == (ev == "injection")
            assert float(r[f"{ev}_offset_rod"]) == pytest.approx(
                rod - float(r[f"{ev}_biphasic"]), abs=1e-7)
        # the table's rod points are the sweep's own summary of that variant
        h = {round(float(x["protocol.z_over_L"]), 6): x for x in read_csv(runs / "h" /
                                                                          "sweep.csv")}
        assert float(r["injection_rod"]) == pytest.approx(
            float(h[z]["rod_injection_n_over_n0"]), rel=1e-7)
        # the biphasic points are phase_diagram.csv's boundaries at that height
        pd = read_csv(runs / "h" / f"z_over_L={z:g}" / "results" / "phase_diagram.csv")
        row = next(p for p in pd if abs(float(p["z_over_L"]) - z) < 1e-12)
        assert float(r["injection_biphasic"]) == pytest.approx(
            float(row["n_over_n0_upper"]), abs=BIPHASIC_TOL)
        assert float(r["absorption_biphasic"]) == pytest.approx(
            float(row["n_over_n0_lower"]), abs=BIPHASIC_TOL)
    fe_rows = {round(float(x["protocol.z_over_L"]), 6): x
               for x in read_csv(runs / "fe" / "sweep.csv")}
    # the FE variants started on the ci run's path: at 0.82 all of its states, at 0.9
    # its stretch (the run's first stage), and solved the rest of their own
    _, _, ci_history = ci_run
    for z, whole in ((0.82, True), (0.9, False)):
        solve = json.loads((runs / "fe" / f"z_over_L={z:g}" / "results" /
                            "solve.json").read_text())
        rows = solve["started_from"]["rows"]
        assert (rows == len(ci_history["n"])) == whole
        assert whole or (rows > 1 and set(ci_history["stage"][:rows]) == {0})
        assert (solve["iterations"] == 0) == whole
    for z, r in table.items():
        # the FE points at both heights: the sweep's own summary of each FE variant, the
        # finite rod's order against the infinite one, as for the rod model
        assert fe_rows[z]["status"] == "ok"
        for ev in ("injection", "absorption"):
            fe = float(r[f"{ev}_fe"])
            assert fe == pytest.approx(float(fe_rows[z][f"fe_{ev}_n_over_n0"]), rel=1e-7)
            assert (fe < float(r[f"{ev}_biphasic"])) == (ev == "injection")
        assert int(r["contact_states_fe"]) >= 0 and int(r["contact_states_rod"]) >= 0


def test_the_vertical_end_point_is_in_the_sweep_rows(phase_run):
    root, _, _, _ = phase_run
    (v,) = read_csv(root / "sweeps" / "runs" / "v" / "sweep.csv")
    assert float(v["trajectory.n_over_n0"]) == 0.3
    assert v["status"] == "ok" and v["rod_vanish_to"] in ("+", "-")
    assert 0.82 < float(v["rod_z_vanish_over_L"]) <= 0.99
    # within test_sweep.py's BOUNDARY_TOL (its comment says why)
    assert float(v["biphasic_z_vanish_over_L"]) == pytest.approx(
        float(v["boundary_z_over_L"]), abs=1e-3)
