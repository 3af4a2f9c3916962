"""Interrupted runs: SIGKILL at random moments, resume, and get the uninterrupted history.

A small helix on a linear (hex8) mesh is stretched and turned a little: about 20 steps of
the real solver, so the kills land in every phase of a step (assembly, Newton, the writes
of history, frames and checkpoint). The resumed history must equal the uninterrupted one
to 1e-10 relative: the resumed run repeats the same arithmetic from the checkpoint, so
only the last bits of the direct solver may differ. Both runs are subprocesses of the
test, with its BLAS kernel: a comparison across machines would need Newton's tolerance
(1e-8 of the reactions) instead.
"""

import os
import random
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from postprocess.tables import read_table
from solver.output import read_checkpoint, read_pvd

CASE = """
[geometry]
coils = 1.5
[mesh]
order = 1
core_divisions = 1
ring_divisions = 1
elements_per_coil = 8
[protocol]
path = [[1.5, 0.35], [1.2, 0.35]]
initial_step = 0.01
max_step = 0.015
[solver]
linear_solver = "superlu"
"""


def solve_cmd(case_dir, *flags):
    return [sys.executable, "-m", "helixfem", "solve", str(case_dir), *flags]


def make_case(path):
    path.mkdir()
    (path / "case.toml").write_text(CASE)
    return path


def rows(case_dir):
    f = case_dir / "results" / "history.csv"
    if not f.exists():
        return 0
    return max(f.read_text().count("\n") - 1, 0)


def assert_files_valid(case_dir):
    res = case_dir / "results"
    table = read_table(res / "history.csv")
    assert np.isfinite(table["torque"]).all()
    ck = read_checkpoint(res / "checkpoint.npz")
    assert ck["history_rows"] <= len(table["step"])
    for _, name in read_pvd(res / "solution.pvd"):
        assert (res / name).stat().st_size > 0
    return table


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    case = make_case(tmp_path_factory.mktemp("ref") / "case")
    proc = subprocess.run(solve_cmd(case), capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    return case, read_table(case / "results" / "history.csv")


def test_refuses_to_overwrite_results(reference):
    case, _ = reference
    before = (case / "results" / "history.csv").read_text()
    proc = subprocess.run(solve_cmd(case), capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "--resume" in proc.stderr and "--overwrite" in proc.stderr
    assert (case / "results" / "history.csv").read_text() == before


def test_sigkill_then_resume_equals_uninterrupted(reference, tmp_path):
    _, ref = reference
    n_ref = len(ref["step"])
    assert n_ref >= 12, "the reference run is too short to interrupt meaningfully"
    case = make_case(tmp_path / "case")
    rng = random.Random(20261212)
    kills = 0
    flags: tuple = ()
    for _ in range(4):
        target = rows(case) + rng.randint(2, max(3, n_ref // 5))
        if target >= n_ref - 1:
            break
        proc = subprocess.Popen(solve_cmd(case, *flags), stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + 300
        seen, seen_at, step_time = rows(case), None, 0.0
        while (now_rows := rows(case)) < target and proc.poll() is None \
                and time.monotonic() < deadline:
            if now_rows > seen:  # a step written: the time since the one before is a step's
                now = time.monotonic()
                if seen_at is not None:
                    step_time = (now - seen_at) / (now_rows - seen)
                seen, seen_at = now_rows, now
            time.sleep(0.002)
        # Land anywhere inside the next step: a random fraction of the last step's time.
        # (A fixed delay of up to 0.3 s let a quiet machine finish the run before the kill:
        # a clean-clone .ci/run got 2 kills of the 3 required.)
        time.sleep(rng.uniform(0.0, 0.9) * step_time)
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
            kills += 1
        proc.wait()
        assert_files_valid(case)
        flags = ("--resume",)
    assert kills >= 3
    proc = subprocess.run(solve_cmd(case, "--resume"), capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr
    got = assert_files_valid(case)
    assert len(got["step"]) == n_ref
    for col in ("step", "stage", "n", "z", "torque", "tension", "energy", "alpha"):
        np.testing.assert_allclose(got[col], ref[col], rtol=1e-10, atol=1e-12 * np.nanmax(
            np.abs(ref[col])) + 1e-300, err_msg=col)
    # the killed sessions are in solve.json too (written at each checkpoint, closed by
    # the resume), and the totals count every kept state once. A kill between a
    # checkpoint and its solve.json can leave a session out; its states then count
    # in the session before it, so the totals stay exact.
    import json

    run = json.loads((case / "results" / "solve.json").read_text())
    sessions = run["sessions"]
    status = [sess["stopped"] for sess in sessions]
    assert 2 <= len(sessions) <= kills + 2, status
    # a process the loop meant to kill may have finished first (its last steps are
    # short): that session completed, and the last resume adds one of no steps
    assert "killed" in status[:-1] and set(status[:-1]) <= {"killed", ""}, status
    assert all(sess["completed"] for sess in sessions if sess["stopped"] == ""), status
    assert sessions[-1]["completed"] and status[-1] == ""
    assert run["steps"] == sum(sess["steps"] for sess in sessions) == n_ref
    assert run["iterations"] == sum(sess["iterations"] for sess in sessions) \
        == int(got["iterations"].sum())
    assert all(sess["wall_time"] > 0 and sess["time"]["tangent"]["calls"] > 0
               for sess in sessions)


def test_sigterm_stops_the_solve_like_ctrl_c(tmp_path):
    """``kill PID`` (SIGTERM) on a running solve: exit status 130 with the interrupted
    message, solve.json says 'interrupted', and the files are valid for --resume."""
    import json

    case = make_case(tmp_path / "case")
    proc = subprocess.Popen(solve_cmd(case), stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 300
    while rows(case) < 3 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    assert proc.poll() is None, "the run ended before it could be stopped"
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "interrupted" in err and "--resume" in err
    solve = json.loads((case / "results" / "solve.json").read_text())
    assert solve["stopped"] == "interrupted" and solve["steps"] >= 3
    assert_files_valid(case)
    # the resumed solve adds its session to solve.json and keeps the interrupted one:
    # the totals are the sums, and each session has its own profile
    proc = subprocess.run(solve_cmd(case, "--resume"), capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr
    table = assert_files_valid(case)
    run = json.loads((case / "results" / "solve.json").read_text())
    first, second = run["sessions"]
    assert first["stopped"] == "interrupted" and second["completed"] and run["completed"]
    assert second["resumed_from"] == first["steps"] - 1
    assert run["steps"] == first["steps"] + second["steps"] == len(table["step"])
    assert run["iterations"] == first["iterations"] + second["iterations"]
    assert run["wall_time"] == pytest.approx(first["wall_time"] + second["wall_time"])
    for name in ("tangent", "factorise", "back-substitute", "eigenvalues"):
        calls = [sess["time"][name]["calls"] for sess in (first, second)]
        assert min(calls) > 0 and run["time"][name]["calls"] == sum(calls), name
        assert run["time"][name]["seconds"] <= run["wall_time"]
    # every Newton iteration factorises once; the eigenvalues and the line search add
    assert run["time"]["factorise"]["calls"] >= run["iterations"]


def test_history_has_the_contact_gap(reference):
    # the 1.5-coil helix stretched to z/L = 0.35: its coils stay clear of each other
    _, ref = reference
    assert np.isfinite(ref["contact_gap"]).all() and (ref["contact_gap"] > 0).all()


def test_resume_of_a_history_written_before_the_contact_gap(reference, tmp_path):
    # an older version's history.csv has no contact_gap column: --resume upgrades it.
    # The torques compare exactly: the run had finished, so the resume solves nothing
    # and the rows are the reference's own, read back from their 17 significant digits
    import shutil

    case, ref = reference
    old = tmp_path / "old"
    shutil.copytree(case, old)
    hist = old / "results" / "history.csv"
    lines = hist.read_text().splitlines()
    k = lines[0].split(",").index("contact_gap")
    hist.write_text("\n".join(",".join(c for j, c in enumerate(line.split(",")) if j != k)
                              for line in lines) + "\n")
    proc = subprocess.run(solve_cmd(old, "--resume"), capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr
    got = read_table(hist)
    assert len(got["step"]) == len(ref["step"])
    np.testing.assert_array_equal(got["torque"], ref["torque"])
    assert np.isnan(got["contact_gap"]).all()  # the old rows: no gap was computed


def test_two_runs_give_identical_histories(reference, tmp_path):
    """Determinism: the same case solved twice writes the same bytes. Exact, because both
    solves run here, with one BLAS kernel (the processes inherit this one's environment),
    and repeat the same arithmetic: SuperLU (the case's linear_solver), element sums in
    chunk order, OpenBLAS's work split among its threads alike for the same sizes.
    Another machine's kernel rounds differently; the other tests' tolerances are for
    that."""
    case, _ = reference
    again = make_case(tmp_path / "again")
    proc = subprocess.run(solve_cmd(again), capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    first = (case / "results" / "history.csv").read_text()
    assert (again / "results" / "history.csv").read_text() == first


def test_run_json_records_provenance(reference):
    import json

    from casemodel.case import case_hash, load_case

    case, table = reference
    data = json.loads((case / "run.json").read_text())
    assert data["case_hash"] == case_hash(load_case(case))
    assert data["versions"]["numpy"] == np.__version__
    solve = data["stages"]["solve"]
    assert solve["completed"] is True and solve["steps"] == len(table["step"])
    assert solve["wall_time"] > 0 and "events" in solve


def test_descent_file_saves_at_most_once_per_interval_and_is_removed_after_the_snap(tmp_path):
    """helixfem.descent_file.DescentFile: the file-backed store of a snap's descent progress."""
    import numpy as np

    from helixfem.descent_file import DescentFile

    path = tmp_path / "descent.npz"
    written = []  # on_write hears of each write, after it (solve.json is rewritten there)
    store = DescentFile(path, interval=0.0, on_write=lambda: written.append(path.exists()))
    x = np.arange(6.0)
    store.save(7, 1.25, 30.0, x)
    assert path.exists() and written == [True]
    # a new store (a resumed run) reads it back for the same snap only
    again = DescentFile(path, interval=3600.0, on_write=lambda: written.append("again"))
    assert np.array_equal(again.load(7, 1.25 + 1e-6, 30.0, 6), x)
    assert again.load(8, 1.25, 30.0, 6) is None  # another stable state: another snap
    assert again.load(7, 1.3, 30.0, 6) is None  # another winding
    assert again.load(7, 1.25, 30.0, 5) is None  # another mesh
    # within the interval nothing is written
    again.save(7, 1.25, 30.0, x + 1.0)
    assert np.array_equal(DescentFile(path).load(7, 1.25, 30.0, 6), x)
    assert written == [True]
    again.clear()
    assert not path.exists() and again.load(7, 1.25, 30.0, 6) is None
    # a softer stage's iterate is kept with its chain's start and stage; it and a
    # rod iterate supersede each other, the latest is the snap's progress
    from solver.stability import StageIterate

    staged = DescentFile(path, interval=0.0)
    staged.save(7, 1.25, 30.0, x)
    staged.save_stage(7, 1.25, 30.0, StageIterate(0, 1, x + 2.0, x + 3.0,
                                                  ("K/μ=20", "K/μ=200")))
    back = DescentFile(path)
    assert back.load(7, 1.25, 30.0, 6) is None
    it = back.load_stage(7, 1.25, 30.0, 6)
    assert (it.first, it.stage, it.labels) == (0, 1, ("K/μ=20", "K/μ=200"))
    assert np.array_equal(it.x, x + 2.0) and np.array_equal(it.y, x + 3.0)
    assert back.load_stage(8, 1.25, 30.0, 6) is None
    assert DescentFile(path).load_stage(7, 1.25, 30.0, 5) is None
    staged.save(7, 1.25, 30.0, x + 4.0)
    assert DescentFile(path).load_stage(7, 1.25, 30.0, 6) is None
    assert np.array_equal(DescentFile(path).load(7, 1.25, 30.0, 6), x + 4.0)
    staged.clear()
    assert not path.exists()
    # every iterate reaches on_iterate (the progress bar), numbered within the snap; a
    # noted one (a softer stage's) is numbered within its stage and never written
    heard = []
    shown = DescentFile(path, interval=0.0,
                        on_iterate=lambda k, e, label: heard.append((k, e, label)))
    shown.note("K/μ=20", 3.0)
    shown.note("K/μ=20", 2.9)
    shown.note("K/μ=200", 2.8)
    assert not path.exists()
    shown.save(7, 1.25, 30.0, x, 2.5)
    shown.note("", 2.45)  # the rod's own descent above E(y): shown as the descent's
    shown.save(7, 1.25, 30.0, x, 2.4)
    shown.clear()
    shown.save(9, -1.0, 30.0, x, 2.0)
    assert heard == [(1, 3.0, "K/μ=20"), (2, 2.9, "K/μ=20"), (1, 2.8, "K/μ=200"),
                     (1, 2.5, "descent"), (1, 2.45, "descent"), (2, 2.4, "descent"),
                     (1, 2.0, "descent")]
