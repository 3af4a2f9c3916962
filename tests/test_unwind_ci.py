"""The whole paper's protocol on the 3D FE rod of cases/ci, end to end.

``helixfem.run`` (the public API) of cases/ci into a new directory, by the gallery's
example of it (3 coils of the paper's section and pitch, hex27, 180 elements,
5 475 dofs): mesh, stretch to z/L = 0.82, unwinding from n0 = 3 to −3 with the
stability-aware path follower, the Kirchhoff models, post-processing; the command line
is checked on the finished run.
The run is checked against what issue 5 asks of the fig3 run, on this coarse rod:
(+) → (+/−) → (−) with exactly one injection and one absorption, the perversion
travelling monotonically from the turned clamp to the other, the plateau torque against
the biphasic model, the snaps against the finite Kirchhoff rod of the same case, energy
balance between snaps, every reported state stable.

This is the suite's one long test (~1 500 Newton iterations on 5 475 dofs; see
docs/verification.md): the snaps and the soft stretch past the absorption are what a
shorter protocol would not have.

Measured (2026-12-13, `helixfem run` on a copy of cases/ci: 187 states, 1 491 Newton
iterations, the solve 144 s and the whole test 163 s alone on 2 cores; before the snap's
softer stages 2 060 iterations, 186 s and 204 s), FE against the rod model and the
biphasic model:
- injection by bifurcation at n = 1.3571 (rod 1.3370; biphasic boundary 2.194): M jumps
  +0.0730 N·mm (rod +0.0712), 0.01713 N·mm released (rod 0.01546);
- continuous absorption at n = 0.1234 (rod 0.1012; biphasic −2.191);
- plateau mean −0.05210 N·mm (rod −0.05241, biphasic −0.05316: 2.0 %);
- T(0) 0.1106 N (rod 0.1156, biphasic 0.1154: 4.2 %);
- perversion from s/L = 0.594 to 0.339, never back; energy balance over the unwinding
  4.7e-4 of the work.
"""

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from test_examples import run_example

import helixfem
from postprocess.summary import unwinding_rows
from postprocess.tables import read_table

CASE = Path(__file__).resolve().parents[1] / "cases" / "ci"
EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _unwinding(summary, history):
    return unwinding_rows(history, summary["z"])


def test_ci_goes_plus_mixed_minus_with_one_injection_and_one_absorption(ci_run):
    _, summary, h = ci_run
    rows = _unwinding(summary, h)
    count = np.asarray(h["perversions"], dtype=float)[rows]
    # one run of mixed states with none before or after it: (+) → (+/−) → (−)
    mixed = count > 0
    assert not mixed[0] and not mixed[-1]
    assert np.count_nonzero(np.diff(mixed.astype(int))) == 2
    assert count.max() == 1  # one perversion, never two
    fe = summary["models"]["fe"]
    assert fe["events"] == {"absorption": 1, "injection": 1}
    assert h["n"][rows][0] == pytest.approx(3.0) and h["n"][rows][-1] == pytest.approx(-3.0)
    # the handedness flips: α, the natural handedness's share of the rod, goes from 1 to
    # 0.13 (measured): the clamped ends keep theirs over ~0.2 coil each
    assert h["alpha"][rows][0] > 0.95 and h["alpha"][rows][-1] < 0.25


def test_ci_reports_only_stable_states(ci_run):
    _, _, h = ci_run
    assert np.all(np.asarray(h["min_eigenvalue"], dtype=float) > 0)


def test_ci_injection_and_absorption_do_not_pass_the_rod_through_itself(ci_run):
    """The linking number of the rod's ribbon (postprocess.passages) at the first and
    last frames and around both events: one value, no passage. (The same check finds
    the passages of the paper's rod's snaps at z/L = 0.65, docs/results.md.)"""
    _, summary, _ = ci_run
    checked = summary["self_passages"]
    assert len(checked["frames_checked"]) >= 5  # first, last, two events and their eves
    assert len(set(checked["linking"])) == 1 and checked["passages"] == []


def test_ci_perversion_travels_monotonically_from_the_turned_clamp(ci_run):
    """The top clamp turns: the perversion enters there (s/L near 1 is the top) and
    moves down without a step back larger than one element (1/36 of L)."""
    _, summary, _ = ci_run
    travel = summary["models"]["fe"]["perversion_travel"]
    assert travel["start"] > 0.5 and travel["end"] < travel["start"] - 0.15
    assert travel["backtrack"] <= 1.0 / 36


def test_ci_injection_snap_matches_the_rod_model(ci_run):
    """The FE rod and the Kirchhoff rod of the same case inject at nearly the same
    winding, by a snap of nearly the same size. The tolerances are ~3× the measured
    differences (0.020 turn, 2.5 % of the jump, 11 % of the release), which come from
    what the rod model leaves out (the section's deformation, the 3D clamp layers) and
    from the coarse mesh; the biphasic boundary (n = 2.19) is ~0.8 turn away, so they
    tell the finite rod's delayed injection apart from the infinite rod's."""
    _, summary, _ = ci_run
    fe, rod = summary["models"]["fe"]["injection"], summary["models"]["rod"]["injection"]
    assert fe["kind"] in ("fold", "bifurcation")
    assert fe["n"] == pytest.approx(rod["n"], abs=0.06)
    assert fe["torque_jump"] == pytest.approx(rod["torque_jump"], rel=0.08)
    assert fe["energy_released"] > 0
    assert fe["energy_released"] == pytest.approx(rod["energy_released"], rel=0.3)
    biphasic = summary["models"]["biphasic"]["injection"]["n"]
    assert fe["n"] < biphasic - 0.5


def test_ci_injection_descends_from_the_kirchhoff_rods_seed(ci_run):
    """The injection's descent starts from the Kirchhoff rod's state beyond its own
    injection carried onto the mesh ([solver] snap_seed = 'rod', kirchhoff.seed), and
    that start is kept: the descent from it ends stable with one perversion and below
    the critical state's energy (solver.stability.descend_from_seed; the physics of the
    state reached is the test above). It takes far fewer iterations than the descent
    from the critical state: 68 against 162 on this rod (benchmarks/snap_descent.py
    seed); the bound 120 fails without the seed."""
    import json

    run, _, _ = ci_run
    solve = json.loads((run / "results" / "solve.json").read_text(encoding="utf-8"))
    (injection,) = [e for e in solve["events"] if e["event"] == "injection"]
    assert injection["seed"] == "kept"
    assert injection["perversions_before"] == 0 and injection["perversions_after"] == 1
    assert injection["energy_released"] > 0
    assert injection["descent_iterations"] < 120


def test_ci_absorption_matches_the_rod_model(ci_run):
    """The absorption at the bottom clamp: continuous or a small snap on both models
    (M jumps < 5 % of the injection's jump), at windings 0.022 turn apart (asserted
    0.07)."""
    _, summary, _ = ci_run
    fe, rod = summary["models"]["fe"], summary["models"]["rod"]
    assert fe["absorption"]["n"] == pytest.approx(rod["absorption"]["n"], abs=0.07)
    assert abs(fe["absorption"]["torque_jump"]) < 0.05 * fe["injection"]["torque_jump"]


def test_ci_plateau_torque_and_tension_against_the_models(ci_run):
    """The plateau torque within 5 % of the biphasic model's (issue 5's bound; measured
    2.5 %) and within 5 % of the rod model's. The means are over each model's mixed
    states, and on this 3-coil rod the plateau spans ~1.2 turns with a once-per-turn
    oscillation of ±0.004 N·mm (8 % of M), so a mean over a part of a period moves with
    where the states lie: FE against rod 0.6 % with the rod's steps before its retract
    and located events, 2.5 % after (the rod's own mean moved by −0.46 % on fig3 while
    its mean over n moved by 2e-5), 4.2 % between the two at the FE's own n. 5 % is the
    oscillation's half-amplitude, not a model error. The tension at n = 0 within 8 % of
    both (measured 4.2 %: the 3-coil rod's clamp layers and the section's deformation,
    which the Kirchhoff models do not have, stiffen the tension least)."""
    _, summary, _ = ci_run
    m = summary["models"]
    fe = m["fe"]
    assert fe["plateau_torque_mean"] == pytest.approx(m["biphasic"]["plateau_torque_mean"],
                                                      rel=0.05)
    assert fe["plateau_torque_mean"] == pytest.approx(m["rod"]["plateau_torque_mean"],
                                                      rel=0.05)
    for model in ("rod", "biphasic"):
        assert fe["tension_at_n0"] == pytest.approx(m[model]["tension_at_n0"], rel=0.08)


def test_ci_energy_balance_between_snaps(ci_run):
    """dE = 2πM dn + T dz along every snap-free stretch of the unwinding, to 2e-3 of the
    work (measured 4.7e-4: the trapezoidal rule over steps of ~0.05 turn)."""
    _, summary, _ = ci_run
    balance = summary["models"]["fe"]["energy_balance_unwinding"]
    assert balance["stretches"] >= 2  # the injection snap splits the unwinding
    assert balance["relative"] < 2e-3


def test_ci_run_leaves_the_report_and_the_paraview_series(ci_run):
    case_dir, _, h = ci_run
    assert (case_dir / "report.html").stat().st_size > 0
    for name in ("loads.png", "chirality.png", "energy.png", "unwinding.gif"):
        assert (case_dir / "plots" / name).stat().st_size > 0
    pvd = (case_dir / "results" / "solution.pvd").read_text()
    assert pvd.count("<DataSet") >= 10
    assert np.isfinite(np.asarray(h["torque_traction"], dtype=float)).all()


def test_compare_of_the_ci_run_reads_what_its_summary_says(ci_run, tmp_path):
    """`helixfem compare` on the real run (its history, rod and biphasic tables): the
    events, plateau and oscillation it reports are summary.json's, and its end loads are
    the last history row's, at n = −n0."""
    case_dir, summary, h = ci_run
    proc = subprocess.run([sys.executable, "-m", "helixfem", "compare", str(case_dir),
                           "--output", str(tmp_path / "cmp")],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    with (tmp_path / "cmp" / "compare.csv").open() as f:
        (row,) = list(csv.DictReader(f))
    fe, rod = summary["models"]["fe"], summary["models"]["rod"]
    assert float(row["injection_n_fe"]) == pytest.approx(fe["injection"]["n"], rel=1e-7)
    assert float(row["absorption_n_fe"]) == pytest.approx(fe["absorption"]["n"], rel=1e-7)
    assert float(row["injection_n_rod"]) == pytest.approx(rod["injection"]["n"], rel=1e-7)
    assert float(row["plateau_torque_fe"]) == pytest.approx(fe["plateau_torque_mean"],
                                                            rel=1e-7)
    assert float(row["oscillation_period_fe"]) == pytest.approx(fe["oscillation"]["period"],
                                                                rel=1e-7)
    assert float(row["fe_n_end"]) == pytest.approx(-summary["n0"])
    assert float(row["torque_end_fe"]) == pytest.approx(h["torque"][-1], rel=1e-7)
    # the plateau against the biphasic model on the FE's own stretch of n: within the 5 %
    # of the check, as the plateau mean is
    assert abs(float(row["plateau_fe_vs_biphasic_same_n"])) < 0.05


def test_the_api_result_holds_what_the_run_wrote(ci_result, ci_run):
    """helixfem.run's Result is the directory's files read back: the history column by
    column, its event rows, summary.json, the Kirchhoff tables; open_results reads the
    same from the directory alone."""
    case_dir, summary, h = ci_run
    again = helixfem.open_results(case_dir)
    for result in (ci_result, again):
        assert result.directory == case_dir
        assert result.case == helixfem.load_case(CASE)
        assert set(result.history) == set(h)
        for name, column in h.items():
            np.testing.assert_array_equal(result.history[name], column, err_msg=name)
        assert result.summary == summary
        # the event rows as written (summary.json counts the settled events of those)
        rows = np.flatnonzero(np.asarray(h["event"], dtype=str) != "")
        assert [e["step"] for e in result.events] == list(h["step"][rows])
        assert [e["event"] for e in result.events] == list(h["event"][rows])
        fe = summary["models"]["fe"]
        for kind in ("injection", "absorption"):
            assert fe[kind]["n"] in [e["n"] for e in result.events if e["event"] == kind]
        for model in ("rod", "biphasic"):
            table = read_table(case_dir / "results" / f"{model}.csv")
            np.testing.assert_array_equal(getattr(result, model)["torque"], table["torque"])
        assert result.solution_pvd == case_dir / "results" / "solution.pvd"
        assert result.solve["completed"] is True


def test_the_command_refuses_to_replace_the_finished_run(ci_run):
    """`helixfem solve` on the API's finished run: exit status 2 with one line naming
    --resume and --overwrite, and the history untouched."""
    case_dir, _, _ = ci_run
    before = (case_dir / "results" / "history.csv").read_bytes()
    proc = subprocess.run([sys.executable, "-m", "helixfem", "solve", str(case_dir)],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 2, proc.stderr
    assert "--resume" in proc.stderr and "--overwrite" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr
    assert (case_dir / "results" / "history.csv").read_bytes() == before


def test_the_solution_pvd_example_reads_the_run(ci_run, tmp_path):
    """The gallery's example that opens results/solution.pvd with pyvista, on this run:
    its checks (the frame's field data against the history row, the clamps' kinematics,
    the handedness along the rod against α and the perversion) pass."""
    case_dir, _, _ = ci_run
    examples_dir = case_dir.parent
    if case_dir.name != "ci":  # a run named otherwise (HELIXFEM_CI_RUN): link it as ci
        examples_dir = tmp_path
        (tmp_path / "ci").symlink_to(case_dir, target_is_directory=True)
    proc = run_example(EXAMPLES / "plot_5_solution_pvd.py", examples_dir)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-4000:]
