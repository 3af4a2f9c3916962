"""The public Python API (helixfem.api): load_case's errors name the key, open_results
reads a case directory as it stands, and a stage prepares its directory without
replacing another case. The end-to-end ``helixfem.run`` is the fixture of
tests/test_unwind_ci.py (the suite's one 3D solve of the whole protocol)."""

import dataclasses

import numpy as np
import pytest
from test_post_report import build_case_dir

import helixfem
from casemodel.case import case_hash
from postprocess.tables import read_table

BAD = [
    # (case.toml, CaseError.key, words of the message)
    ("[geometry]\nradious = 3.9\n", "geometry.radious", "did you mean 'radius'"),
    ("[material]\nyoungs_modulus = 'five'\n", "material.youngs_modulus", "expected a number"),
    ("[material]\npoisson_ratio = 0.7\n", "material.poisson_ratio", "(-1, 0.5]"),
    ("[mesh]\norder = 3\n", "mesh.order", "1 or 2"),
    ("[geometry]\nthickness = 9\n", "geometry.thickness", "intersect itself"),
    ("[geometry]\nthickness = 3.0\npitch = 2.9\n", "geometry.pitch", "adjacent coils"),
    ("[protocol]\npath = [[9.5, 1.5]]\n", "protocol.path[0]", "0 < z/L < 1"),
    ("[protocol]\npath = [[9.5, 0.5], [9.5]]\n", "protocol.path[1]", "two numbers"),
    ("[protocol]\nz_over_L = 1.0\n", "protocol.z_over_L", "0 < z/L < 1"),
    ("[protocol]\nmin_step = 0.1\n", "protocol.min_step", "min_step <= initial_step"),
    ("[protocol]\nstretch_max_step = 1e-7\n", "protocol.stretch_max_step", "or >= min_step"),
    ("[geometri]\n", "geometri", "did you mean 'geometry'"),
]


@pytest.mark.parametrize("text,key,words", BAD, ids=[b[1] for b in BAD])
def test_load_case_raises_case_error_naming_the_key(tmp_path, text, key, words):
    (tmp_path / "case.toml").write_text(text)
    for where in (tmp_path, tmp_path / "case.toml"):  # a directory or the file itself
        with pytest.raises(helixfem.CaseError) as info:
            helixfem.load_case(where)
        assert info.value.key == key
        msg = str(info.value)
        assert words in msg and "\n" not in msg
        table, _, name = key.partition(".")
        assert f"[{table}]" in msg and name in msg, msg


def test_load_case_of_a_missing_or_broken_file_has_no_key(tmp_path):
    with pytest.raises(helixfem.CaseError, match="no case.toml") as info:
        helixfem.load_case(tmp_path)
    assert info.value.key is None
    (tmp_path / "case.toml").write_text("[geometry\n")
    with pytest.raises(helixfem.CaseError, match="not valid TOML") as info:
        helixfem.load_case(tmp_path)
    assert info.value.key is None


def test_open_results_reads_what_a_run_left(tmp_path):
    """A case directory written by the real HistoryFile and FrameWriter with a rod and
    a biphasic table (test_post_report.build_case_dir), before the post stage."""
    cdir, case, truth = build_case_dir(tmp_path / "case")
    result = helixfem.open_results(tmp_path / "case")
    assert result.directory == cdir.root and result.case == case
    # the history as written (17 significant digits: read back exactly)
    np.testing.assert_array_equal(result.history["torque"], truth["torque"])
    np.testing.assert_array_equal(result.history["n"], truth["n"])
    assert set(read_table(cdir.history)) == set(result.history)
    assert [e["event"] for e in result.events] == ["injection", "absorption"]
    assert [e["step"] for e in result.events] == [truth["i_inj"], truth["i_abs"]]
    assert result.events[0]["n"] == truth["n"][truth["i_inj"]]
    assert isinstance(result.events[0]["n"], float)
    np.testing.assert_array_equal(result.rod["torque"], read_table(cdir.results / "rod.csv")
                                  ["torque"])
    assert result.biphasic["state"][0] == "+"
    assert result.solve["completed"] is True
    assert result.solution_pvd == cdir.results / "solution.pvd"
    assert result.summary is None  # no post stage yet
    assert "23 FE states, 2 events" in repr(result)


def test_open_results_of_a_directory_with_only_its_case(tmp_path):
    (tmp_path / "case.toml").write_text("[geometry]\ncoils = 2.0\n")
    result = helixfem.open_results(tmp_path)
    assert result.case.geometry.coils == 2.0
    assert result.history is None and result.events == []
    assert result.rod is None and result.biphasic is None and result.summary is None
    assert result.solve is None and result.solution_pvd is None
    with pytest.raises(helixfem.CaseError, match="does not exist"):
        helixfem.open_results(tmp_path / "nowhere")


SMALL = ("[geometry]\ncoils = 1.5\n# a comment the API keeps\n[mesh]\norder = 1\n"
         "core_divisions = 1\nelements_per_coil = 6\n")


def test_a_stage_writes_the_case_into_a_new_directory_and_keeps_an_equal_one(tmp_path):
    (tmp_path / "src").mkdir()
    (tmp_path / "src" / "case.toml").write_text(SMALL)
    case = helixfem.load_case(tmp_path / "src")
    out = tmp_path / "out" / "small"  # its parent does not exist either
    result = helixfem.mesh(case, out)
    assert (out / "mesh" / "helix.vtu").stat().st_size > 0
    assert case_hash(helixfem.load_case(out)) == case_hash(case)
    assert result.history is None and result.case == case
    # a directory holding the same case (a case directory run in place) keeps its file
    helixfem.mesh(tmp_path / "src", tmp_path / "src")
    assert (tmp_path / "src" / "case.toml").read_text() == SMALL


def test_a_stage_refuses_a_directory_of_another_case(tmp_path):
    (tmp_path / "case.toml").write_text(SMALL)
    case = helixfem.load_case(tmp_path)
    other = dataclasses.replace(case, geometry=dataclasses.replace(case.geometry, coils=2.5))
    with pytest.raises(helixfem.CaseError, match="holds another case"):
        helixfem.mesh(other, tmp_path)
    assert (tmp_path / "case.toml").read_text() == SMALL
    assert not (tmp_path / "mesh").exists()


def test_run_names_the_stages_it_knows(tmp_path):
    with pytest.raises(ValueError, match="allowed mesh, solve, kirchhoff, post"):
        helixfem.run(helixfem.Case(), tmp_path, stages=("mesh", "plot"))
    assert not (tmp_path / "case.toml").exists()


# a step that Newton cannot converge in one iteration, and no room to cut it: the
# follower stops after the first states of the stretch (3 states, seconds on hex8)
STOPS = """
[geometry]
coils = 1.5
[mesh]
order = 1
core_divisions = 1
ring_divisions = 1
elements_per_coil = 8
[protocol]
path = [[1.5, 0.35]]
initial_step = 0.05
min_step = 0.05
max_step = 0.05
[solver]
linear_solver = "superlu"
max_iterations = 1
soft_mode_split = false
"""


def test_a_solve_that_stops_raises_solve_error_and_the_command_exits_1(tmp_path):
    import subprocess
    import sys

    (tmp_path / "case.toml").write_text(STOPS)
    with pytest.raises(helixfem.SolveError, match="min_step") as info:
        helixfem.solve(tmp_path, tmp_path, progress=False)
    assert info.value.directory == tmp_path
    result = helixfem.open_results(tmp_path)
    assert len(result.history["n"]) >= 2  # the converged states are kept
    assert result.solve["completed"] is False and "min_step" in result.solve["stopped"]
    proc = subprocess.run([sys.executable, "-m", "helixfem", "solve", str(tmp_path),
                           "--overwrite"], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 1, proc.stderr
    assert "solve: stopped:" in proc.stdout and "Traceback" not in proc.stderr
    again = helixfem.open_results(tmp_path)
    np.testing.assert_array_equal(again.history["torque"], result.history["torque"])
