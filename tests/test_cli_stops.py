"""The command line when a model's path follower has to stop: exit status 1, one message
naming the state, no traceback (README.md, exit status)."""

import pytest

import kirchhoff.rod
from helixfem.cli import main
from solver.path import PathError, PathResult


def test_a_kirchhoff_rod_that_stops_is_exit_1_with_one_message(tmp_path, monkeypatch,
                                                              capsys):
    # the Kirchhoff rod of the paper's rod at z/L <= 0.65 stops at its injection's
    # critical point (docs/results.md, the phase diagram): that stop, without its 2 min
    case = tmp_path / "case"
    case.mkdir()
    (case / "case.toml").write_text("[geometry]\ncoils = 3.0\n[rod]\nelements_per_coil = 12\n")

    def stops(case_, results_dir, *args, **kwargs):
        raise PathError("path following stopped on stage 1 going from n = 4.9286769 ...: "
                        "unstable state after 1 iterations", 4.93, 154.1, 1,
                        PathResult([], [], None, False))

    monkeypatch.setattr(kirchhoff.rod, "write_rod_results", stops)
    assert main(["kirchhoff", str(case)]) == 1
    out, err = capsys.readouterr()  # the command's messages are its lines on stdout
    assert out.count("the Kirchhoff rod stopped: path following stopped on stage 1") == 1
    assert "Traceback" not in out + err


def short_stretch(tmp_path):
    """A case directory of the ci rod's section, 12 elements a coil, stretched to
    z/L = 0.3 at n0 (a few states), no stability check."""
    case = tmp_path / "case"
    case.mkdir()
    (case / "case.toml").write_text(
        "[geometry]\ncoils = 3.0\n[mesh]\ncore_divisions = 1\nring_divisions = 1\n"
        "elements_per_coil = 12\n[protocol]\npath = [[3.0, 0.3]]\n"
        "[solver]\nstability = false\n")
    return case


def test_a_passage_of_the_rod_through_itself_stops_the_solve(tmp_path, monkeypatch, capsys):
    """The solve stage checks the linking number of the rod's ribbon (mesh/linking.py)
    at its first state and at every event; where it is not the natural state's, the
    rod passed through itself (which a solver without contact allows), and the run stops
    there: exit status 1, one message, the state kept. Here the check is made to see a
    passage at the first state of a short stretch of the ci rod (the geometry itself is
    tested in tests/test_linking.py)."""
    import helixfem.solve_stage as stage

    case = short_stretch(tmp_path)
    natural = stage.StateWriter.linking

    def linking(self, x, n):
        return natural(self, x, n) + 2

    monkeypatch.setattr(stage.StateWriter, "linking", linking)
    assert main(["solve", str(case)]) == 1
    out, err = capsys.readouterr()
    assert out.count("the rod passed through itself") == 1
    assert "Traceback" not in out + err
    rows = (case / "results" / "history.csv").read_text().strip().splitlines()
    assert len(rows) == 2  # the header and the state the check was made at


def test_a_resume_past_a_passage_stops_before_it_steps(tmp_path, monkeypatch, capsys):
    """A run whose checkpoint is beyond a passage (a run of a helixfem before the check,
    or one stopped inside the snap after it) stops at the resume's start, before the
    path follower takes a step or a snap's descent: exit 1, one message, nothing added."""
    import helixfem.solve_stage as stage

    case = short_stretch(tmp_path)
    step = stage.StateWriter.__call__
    calls = []

    def interrupted(self, record):  # Ctrl-C after the third converged state
        step(self, record)
        calls.append(record.step)
        if len(calls) == 3:
            raise KeyboardInterrupt

    monkeypatch.setattr(stage.StateWriter, "__call__", interrupted)
    assert main(["solve", str(case)]) == 130
    history = case / "results" / "history.csv"
    before = history.read_text()
    monkeypatch.setattr(stage.StateWriter, "__call__", step)
    natural = stage.StateWriter.linking
    monkeypatch.setattr(stage.StateWriter, "linking",
                        lambda self, x, n: natural(self, x, n) + 2)
    capsys.readouterr()
    assert main(["solve", str(case), "--resume"]) == 1
    out, err = capsys.readouterr()
    assert out.count("the rod passed through itself before the checkpoint's state") == 1
    assert "nothing was added" in out and "Traceback" not in out + err
    assert history.read_text() == before  # no state added


@pytest.mark.parametrize("source, says", [
    ("nowhere", "no case.toml"),
    ("other", "other physics"),
    ("unsolved", "no history.csv and solution.pvd"),
])
def test_a_start_from_that_cannot_be_used_is_exit_2(tmp_path, capsys, source, says):
    """[protocol] start_from names a case directory whose FE run shares this path: a
    folder without a case, a case of other physics, or one not solved yet is bad input,
    one message naming the key, exit 2, before anything is solved."""
    body = ("[geometry]\ncoils = 3.0\n[mesh]\ncore_divisions = 1\nring_divisions = 1\n"
            "elements_per_coil = 12\n")
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "case.toml").write_text(body + "[material]\nbulk_ratio = 500.0\n")
    (tmp_path / "unsolved").mkdir()
    (tmp_path / "unsolved" / "case.toml").write_text(body)
    case = tmp_path / "case"
    case.mkdir()
    (case / "case.toml").write_text(
        body + f'[protocol]\npath = [[3.0, 0.82], [0.9, 0.82], [0.9, 0.99]]\n'
        f'start_from = "../{source}"\n')
    assert main(["solve", str(case)]) == 2
    out, err = capsys.readouterr()
    assert "[protocol] start_from" in err and says in err, err
    assert "Traceback" not in out + err
    assert not (case / "results" / "history.csv").exists()


@pytest.mark.parametrize("command, says", [
    (["sweep", "any.toml"], "run the same sweep again: finished variants are skipped, "
                            "interrupted ones resume"),
    (["kirchhoff", "any"], "continue with --resume"),
])
def test_an_interrupt_says_how_to_continue(monkeypatch, capsys, command, says):
    """Ctrl-C (or kill) is exit status 130 with one line; a sweep has no --resume flag
    (running it again resumes), a stage has."""
    import helixfem.cli as cli

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "cmd_sweep", interrupted)
    monkeypatch.setattr(cli, "cmd_kirchhoff", interrupted)
    assert main(command) == 130
    err = capsys.readouterr().err
    assert f"helixfem: interrupted; converged steps are saved ({says})" in err
