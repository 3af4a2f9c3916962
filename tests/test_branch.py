"""A solve that starts on another run's path ([protocol] start_from, helixfem/branch.py),
on the suite's ci run (tests/conftest.py): a vertical trajectory from its states."""

import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

import helixfem
from postprocess.tables import read_table


def test_a_vertical_trajectory_starts_from_the_ci_runs_states(ci_run, tmp_path):
    """[protocol] start_from (helixfem.branch): the vertical trajectory at n = 0.9
    (n/n0 = 0.3) from z/L = 0.82 shares the ci run's path down to n = 0.9, so its solve
    takes those states from the run and solves only the rest. Checked: the shared rows
    are the run's own, and the start state's energy and loads recomputed from its frame
    are the run's to round-off (the frame holds the state in float64); the solve goes on
    along the shared leg to n = 0.9, then up; the perversion vanishes on the way up, as
    in the Kirchhoff rod, within 0.03 of z/L (measured: 0.9192 against the rod's 0.9004
    on this coarse rod; the same trajectory solved from the start: 0.9185, its end state
    at z/L = 0.99 equal to 2e-9 in M, docs/design-notes.md); and it needed a fraction of
    the states and Newton iterations the run spent to reach n = 0.9."""
    source, _, h = ci_run
    case = tmp_path / "vertical"
    horizontal = helixfem.load_case(source)
    assert not horizontal.protocol.path  # the paper's protocol at z/L = 0.82
    vertical = dataclasses.replace(horizontal, protocol=dataclasses.replace(
        horizontal.protocol, path=((3.0, 0.82), (0.9, 0.82), (0.9, 0.99)),
        start_from=str(source)))
    result = helixfem.solve(vertical, case, progress=False)
    v = read_table(case / "results" / "history.csv")
    solve = json.loads((case / "results" / "solve.json").read_text())
    taken = solve["started_from"]
    rows = taken["rows"]
    assert Path(taken["case"]) == source.resolve() and rows > 50
    for key in ("step", "n", "z", "torque", "tension", "energy", "iterations"):
        assert np.array_equal(v[key][:rows], h[key][:rows], equal_nan=True), key
    assert h["n"][rows - 1] >= 0.9 > h["n"][rows]  # the last state before the leg's end
    # the start state as the branch wrote it (into a copy), against the run's row
    from casemodel.layout import CaseDir
    from helixfem.branch import start_from_run
    from helixfem.solve_stage import load_or_build_mesh
    from solver.fe_case import fe_rod
    from solver.output import read_checkpoint

    copy = tmp_path / "copy"
    copy.mkdir()
    shutil.copy(case / "case.toml", copy / "case.toml")
    c = helixfem.load_case(copy)
    assert start_from_run(CaseDir(copy), c, fe_rod(c, load_or_build_mesh(c, case / "mesh",
                                                                        print)), print)
    ck = read_checkpoint(copy / "results" / "checkpoint.npz")
    last = rows - 1
    assert float(ck["loads_torque"]) == pytest.approx(h["torque"][last], rel=1e-9)
    assert float(ck["loads_tension"]) == pytest.approx(h["tension"][last], rel=1e-9)
    assert float(ck["energy"]) == pytest.approx(h["energy"][last], rel=1e-9)
    # the solve continued from the last shared state, along the shared leg
    assert solve["sessions"][0]["resumed_from"] == int(h["step"][rows - 1])
    assert v["n"][rows] < v["n"][rows - 1] and v["z"][rows] == v["z"][rows - 1]
    up = v["z_over_L"] > 0.82 + 1e-9
    assert np.all(v["n"][up] == pytest.approx(0.9, abs=1e-12))
    assert v["z_over_L"][-1] == pytest.approx(0.99, abs=1e-12)
    (gone,) = np.flatnonzero(v["event"] == "absorption")
    assert up[gone] and 0.82 < v["z_over_L"][gone] < 0.99
    helixfem.kirchhoff(helixfem.load_case(case), case)
    r = read_table(case / "results" / "rod.csv")
    (rod_gone,) = np.flatnonzero(r["event"] == "absorption")
    assert v["z_over_L"][gone] == pytest.approx(r["z_over_L"][rod_gone], abs=0.03)
    # what it did not solve again: the run's 70 states and 451 Newton iterations to
    # n = 0.9 (measured), against 25 states and 298 iterations for the rest
    spent = int(np.sum(h["iterations"][:rows]))
    assert solve["steps"] < rows / 2 and solve["iterations"] < spent
    assert result.directory == case
