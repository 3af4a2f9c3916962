"""A case directory no one can corrupt, tried as a user would on real runs of the ci rod:
two processes on one directory, a lock left by a SIGKILL, a resume after case.toml was
edited, damaged files, a full disk. Every fault must end in one clear line (exit status
2 for input and damaged files, 74 for a failed write), never a traceback, and leave
the files as they were, so that the run continues exactly once the fault is gone.

The runs are short: the ci rod (3 coils, 5 elements per section) stretched at n = n0
from its natural height to z/L = 0.3, 8-11 steps and no snap, with the SuperLU solver,
whose results repeat bit for bit from run to run (tests/test_resume.py). One
uninterrupted solve (``reference``) serves every test; the tests that continue a run
start from a copy of it rewound by one state (its previous checkpoint), as a run killed
after the last history row and before its checkpoint.

A resumed history must hold the uninterrupted one's states: the same steps (step, stage,
n, z to 1e-12 relative: the step control takes the same decisions) and the same
equilibria, the loads, energy and handedness within ten times the Newton tolerance
([solver] tolerance, 1e-8, of each column's largest magnitude): two processes whose
round-off differs stop Newton at different iterates inside that tolerance. Measured
with the fused numba kernel: two fresh solves of this case differed by 6.7e-9 of
max |M|, a resumed step by 7e-10 of it; the rows kept from before a fault are compared
as they are, bit for bit (files_of).
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from casemodel.case import load_case
from casemodel.case_toml import case_toml_text
from postprocess.tables import read_table
from solver.output import read_checkpoint, read_pvd

ROOT = Path(__file__).resolve().parents[1]
CI = (ROOT / "cases" / "ci" / "case.toml").read_text(encoding="utf-8")
SHORT = (CI.replace("z_over_L = 0.82", "path = [[3.0, 0.3]]")
         .replace("[solver]\n", '[solver]\nlinear_solver = "superlu"\n'))
assert "path = [[3.0, 0.3]]" in SHORT and 'linear_solver = "superlu"' in SHORT
LOCK = ".helixfem.lock"
TIMEOUT = 900  # s: a solve of the short case takes 15-70 s on the loaded CI machine


def helixfem(*args, timeout=TIMEOUT):
    return subprocess.run([sys.executable, "-m", "helixfem", *map(str, args)],
                          capture_output=True, text=True, timeout=timeout)


def start(*args):
    return subprocess.Popen([sys.executable, "-m", "helixfem", *map(str, args)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def rows(case: Path) -> int:
    f = case / "results" / "history.csv"
    return max(f.read_text().count("\n") - 1, 0) if f.exists() else 0


def lock_holder(case: Path) -> dict:
    """The record in the case's lock file ({} when there is none or it is empty)."""
    f = case / LOCK
    text = f.read_text().strip() if f.exists() else ""
    return json.loads(text) if text else {}


def wait_for(condition, proc, timeout=TIMEOUT) -> bool:
    """Poll ``condition()`` until it holds, ``proc`` ends or ``timeout`` s pass."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        if condition():
            return True
        time.sleep(0.02)
    return condition()


def files_of(case: Path) -> dict[str, bytes]:
    """Every file of a case directory but its lock, by relative path: to show that a
    refused command changed nothing."""
    return {str(p.relative_to(case)): p.read_bytes() for p in sorted(case.rglob("*"))
            if p.is_file() and p.name != LOCK}


def assert_refused(proc, *words):
    """Exit status 2, one line on stderr holding ``words``, no traceback."""
    assert proc.returncode == 2, (proc.returncode, proc.stdout[-2000:], proc.stderr[-2000:])
    assert "Traceback" not in proc.stdout + proc.stderr, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("helixfem: error: "), proc.stderr
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


def assert_same_history(case: Path, ref: dict):
    """The history of ``case`` holds the states of ``ref`` (see the module's docstring
    for the tolerances)."""
    got = read_table(case / "results" / "history.csv")
    assert len(got["step"]) == len(ref["step"])
    for col in ("step", "stage", "n", "z"):
        np.testing.assert_allclose(got[col], ref[col], rtol=1e-12, err_msg=col)
    newton = 10 * load_case(case).solver.tolerance
    for col in ("torque", "tension", "energy", "alpha"):
        np.testing.assert_allclose(got[col], ref[col], rtol=0,
                                   atol=newton * np.nanmax(np.abs(ref[col])), err_msg=col)


def copy_of(reference, tmp_path: Path, rewind: bool = False) -> Path:
    """A copy of the reference run; ``rewind``: its checkpoint replaced by the one before
    (the run as killed after its last history row and frame, before their checkpoint),
    so that a resume has a step to make. (A version that keeps no previous checkpoint
    resumes the finished run: the faults are the same, the resume makes no step;
    test_a_cut_checkpoint_falls_back_to_the_previous needs the previous one.)"""
    case = tmp_path / "case"
    shutil.copytree(reference.case, case)
    previous = case / "results" / "checkpoint.previous.npz"
    if rewind and previous.exists():
        shutil.copy(previous, case / "results" / "checkpoint.npz")
    return case


def edit_case(case: Path, table: str, **values) -> None:
    """case.toml with [table] keys set to ``values``, as a user edits it."""
    c = load_case(case)
    c = dataclasses.replace(c, **{table: dataclasses.replace(getattr(c, table), **values)})
    (case / "case.toml").write_text(case_toml_text(c), encoding="utf-8")


def cut(path: Path) -> None:
    """Cut a file to half its size, as a copy that stopped half way."""
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


# ---------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def meshed(tmp_path_factory):
    case = tmp_path_factory.mktemp("meshed") / "case"
    case.mkdir()
    (case / "case.toml").write_text(SHORT, encoding="utf-8")
    proc = helixfem("mesh", case)
    assert proc.returncode == 0, proc.stderr
    return case


@pytest.fixture(scope="module")
def reference(meshed, tmp_path_factory):
    """The short case solved from scratch, uninterrupted. While it runs, a second solve,
    a post and a run are started on its directory, all at once, as soon as the solve
    holds the directory and has written a state; their outcomes are kept for
    test_a_second_process_is_refused."""
    case = tmp_path_factory.mktemp("reference") / "case"
    shutil.copytree(meshed, case)
    solve = start("solve", case)
    held = wait_for(lambda: lock_holder(case).get("pid") == solve.pid and rows(case) >= 1,
                    solve)
    others = {name: start(*args) for name, args in (
        ("solve --resume", ("solve", case, "--resume")),
        ("post", ("post", case)),
        ("run --resume", ("run", case, "--resume")))}
    for proc in others.values():
        proc.out, proc.err = proc.communicate(timeout=TIMEOUT)
    running = solve.poll() is None
    out, err = solve.communicate(timeout=TIMEOUT)
    assert solve.returncode == 0, err[-3000:]
    return SimpleNamespace(
        case=case, pid=solve.pid, held=held, running=running,
        others={k: SimpleNamespace(returncode=p.returncode, stdout=p.out, stderr=p.err)
                for k, p in others.items()},
        history=read_table(case / "results" / "history.csv"))


# ---------------------------------------------------------------------------- the lock


def test_a_second_process_is_refused_naming_the_holder(reference):
    """A solve, a post and a run started on a directory a solve is writing: each exits
    with status 2 and one line naming the solve (pid, host, start) and what to do; the
    solve goes on alone and writes every state once."""
    assert reference.held, "the solve never recorded itself in the lock file"
    assert reference.running, "the solve ended before the others were refused"
    for name, proc in reference.others.items():
        line = assert_refused(proc, f"pid {reference.pid}", f"host {socket.gethostname()}",
                              "since", f"kill {reference.pid}")
        assert "in use by" in line, name
    steps = reference.history["step"]
    assert list(steps) == list(range(len(steps)))  # every state once, in order
    assert lock_holder(reference.case) == {}  # released when the solve ended


def test_a_lock_left_by_a_killed_solve_is_taken_over(reference, tmp_path):
    """SIGKILL a resumed solve while it holds the directory: its record stays in the
    lock file but the lock is gone with the process; the next --resume takes it over,
    says so, and finishes the run as if nothing had happened."""
    case = copy_of(reference, tmp_path, rewind=True)
    proc = start("solve", case, "--resume")
    assert wait_for(lambda: lock_holder(case).get("pid") == proc.pid, proc)
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=TIMEOUT)
    assert lock_holder(case)["pid"] == proc.pid  # what a killed holder leaves behind
    done = helixfem("solve", case, "--resume")
    assert done.returncode == 0, done.stderr[-3000:]
    assert "taking over the lock" in done.stdout and f"pid {proc.pid}" in done.stdout
    assert_same_history(case, reference.history)
    assert lock_holder(case) == {}


def test_a_sweep_on_an_output_in_use_is_refused(tmp_path):
    """Two sweeps sharing an output: the second stops before it starts a cluster."""
    shutil.copytree(ROOT / "cases" / "ci", tmp_path / "ci")
    (tmp_path / "s.toml").write_text('base = "ci"\noutput = "out"\nstages = ["kirchhoff"]\n'
                                     '[vary]\n"rod.elements_per_coil" = [24, 36]\n')
    (tmp_path / "out").mkdir()
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time\nfrom helixfem.lock import case_lock\n"
         "with case_lock(sys.argv[1], 'sweep'):\n    print('held', flush=True)\n"
         "    time.sleep(600)\n", str(tmp_path / "out")],
        stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        proc = helixfem("sweep", tmp_path / "s.toml")
        assert_refused(proc, "out", f"pid {holder.pid}")
        assert not (tmp_path / "out" / "sweep.csv").exists()
    finally:
        holder.kill()
        holder.wait()


# ---------------------------------------------------------------------------- same physics

PHYSICS_EDITS = [
    ("material", {"youngs_modulus": 4.0}, "[material] youngs_modulus 5.0 → 4.0"),
    ("protocol", {"path": ((3.0, 0.32),)}, "[protocol] path [[3.0, 0.3]] → [[3.0, 0.32]]"),
    ("solver", {"tolerance": 1e-6}, "[solver] tolerance 1e-08 → 1e-06"),
    ("solver", {"snap_seed": "none"}, '[solver] snap_seed "rod" → "none"'),
    ("rod", {"elements_per_coil": 48}, "[rod] elements_per_coil 72 → 48"),
]


@pytest.mark.parametrize("table,values,words", PHYSICS_EDITS,
                         ids=[f"{t}.{next(iter(v))}" for t, v, _ in PHYSICS_EDITS])
def test_resume_refuses_a_changed_physics_key(reference, tmp_path, table, values, words):
    case = copy_of(reference, tmp_path, rewind=True)
    edit_case(case, table, **values)
    before = files_of(case)
    proc = helixfem("solve", case, "--resume")
    assert_refused(proc, words, "change the equilibria", "--overwrite")
    assert files_of(case) == before


def test_a_resumed_run_refuses_a_mesh_change_before_it_remeshes(reference, tmp_path):
    """`helixfem run --resume` re-meshes when the mesh does not match: with a changed
    [mesh] key it must refuse first, leaving the mesh the states were computed on."""
    case = copy_of(reference, tmp_path, rewind=True)
    edit_case(case, "mesh", elements_per_coil=10)
    before = files_of(case)
    proc = helixfem("run", case, "--resume")
    assert_refused(proc, "[mesh] elements_per_coil 12 → 10")
    assert files_of(case) == before


def test_resume_takes_run_only_keys_and_records_them(reference, tmp_path):
    """Keys that only change how the run proceeds may change on a resume: the run
    continues to the same states and solve.json's new session lists each change."""
    case = copy_of(reference, tmp_path, rewind=True)
    edit_case(case, "output", vtu_every=2)
    edit_case(case, "solver", threads=1, max_iterations=25)
    edit_case(case, "protocol", min_step=2e-5)
    proc = helixfem("solve", case, "--resume")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "run-only keys changed" in proc.stdout
    sessions = json.loads((case / "results" / "solve.json").read_text())["sessions"]
    assert sessions[-1]["case_changes"] == {
        "solver.max_iterations": [20, 25], "solver.threads": [0, 1],
        "protocol.min_step": [1e-05, 2e-05], "output.vtu_every": [1, 2]}
    assert_same_history(case, reference.history)


def test_kirchhoff_and_post_refuse_results_of_another_case(reference, tmp_path):
    case = copy_of(reference, tmp_path)
    edit_case(case, "material", youngs_modulus=4.0)
    before = files_of(case)
    for stage in ("kirchhoff", "post"):
        proc = helixfem(stage, case)
        assert_refused(proc, "history.csv", "another case.toml",
                       "[material] youngs_modulus 5.0 → 4.0", "--overwrite")
    assert files_of(case) == before


# ---------------------------------------------------------------------------- damaged files


def test_a_cut_checkpoint_falls_back_to_the_previous(reference, tmp_path):
    case = copy_of(reference, tmp_path)
    res = case / "results"
    cut(res / "checkpoint.npz")
    proc = helixfem("solve", case, "--resume")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "previous checkpoint" in proc.stdout and "checkpoint.npz" in proc.stdout
    assert_same_history(case, reference.history)
    # both cut: nothing to resume from, and nothing is touched
    cut(res / "checkpoint.npz")
    cut(res / "checkpoint.previous.npz")
    before = files_of(case)
    proc = helixfem("solve", case, "--resume")
    assert_refused(proc, "checkpoint.npz' cannot be read",
                   "checkpoint.previous.npz' cannot be read", "--overwrite")
    assert files_of(case) == before


def test_a_cut_history_is_refused(reference, tmp_path):
    case = copy_of(reference, tmp_path)
    cut(case / "results" / "history.csv")
    before = files_of(case)
    proc = helixfem("solve", case, "--resume")
    assert_refused(proc, "history.csv", "--overwrite")
    assert files_of(case) == before  # not trimmed, not appended to


def test_a_cut_descent_file_is_refused(reference, tmp_path):
    """A snap's saved descent (written here by the solve's own DescentFile from the
    checkpoint's state, as a snap would) cut short: --resume stops and says to remove
    it; removed, the run resumes."""
    from helixfem.descent_file import DescentFile

    case = copy_of(reference, tmp_path, rewind=True)
    res = case / "results"
    ck = read_checkpoint(res / "checkpoint.npz")
    DescentFile(res / "descent.npz", interval=0.0).save(ck["step"], ck["n"], ck["z"],
                                                       ck["x"], 1.0)
    cut(res / "descent.npz")
    before = files_of(case)
    proc = helixfem("solve", case, "--resume")
    assert_refused(proc, "descent.npz", "remove it")
    assert files_of(case) == before
    (res / "descent.npz").unlink()
    proc = helixfem("solve", case, "--resume")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert_same_history(case, reference.history)


def test_damaged_frame_list_record_and_mesh_are_named(reference, tmp_path):
    """solution.pvd, a VTU frame, run.json and the mesh, each damaged in its own copy:
    the command that reads it stops naming it."""
    damaged = {
        "results/solution.pvd": [("solve", "--resume"), ("post",)],
        "results/solution_00003.vtu": [("post",)],
        "run.json": [("kirchhoff",), ("post",)],
        "mesh/helix.vtu": [("solve", "--resume")],
    }
    for k, (name, commands) in enumerate(damaged.items()):
        case = copy_of(reference, tmp_path / str(k))
        cut(case / name)
        before = files_of(case)
        for command in commands:
            proc = helixfem(command[0], case, *command[1:])
            assert_refused(proc, Path(name).name)
        assert files_of(case) == before


# ---------------------------------------------------------------------------- a full disk


@pytest.fixture
def small_disk(tmp_path):
    """A tmpfs mounted at tmp_path/disk and a function that resizes it (KiB)."""
    if os.geteuid() != 0:
        pytest.skip("mounting a small tmpfs needs root")
    if not shutil.which("mount"):
        pytest.skip("no mount command")
    disk = tmp_path / "disk"
    disk.mkdir()

    def mount(kib, *options):
        return subprocess.run(["mount", "-t", "tmpfs", "-o", ",".join([*options, f"size={kib}k"]),
                               "tmpfs", str(disk)], capture_output=True, text=True)

    proc = mount(64)
    if proc.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {proc.stderr.strip()}")
    try:
        yield disk, lambda kib: mount(kib, "remount")
    finally:
        subprocess.run(["umount", "-l", str(disk)], capture_output=True)


def test_a_full_disk_stops_the_solve_cleanly_and_resume_continues(reference, meshed,
                                                                   small_disk):
    """The run's folder on a tmpfs with room for its mesh and half its results: the
    solve stops with exit status 74 and one line naming the file and the last saved
    step, leaving no temporary file and no torn row; with the tmpfs made larger,
    --resume ends with the uninterrupted history."""
    disk, resize = small_disk

    def size(folder):
        return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())

    pages = 4096  # tmpfs counts whole pages; each file takes at least one
    room = size(meshed) + size(reference.case / "results") // 2 + 16 * pages
    assert resize(room // 1024).returncode == 0
    case = disk / "case"
    shutil.copytree(meshed, case)
    proc = helixfem("solve", case)
    assert proc.returncode == 74, (proc.returncode, proc.stderr[-3000:])
    assert "Traceback" not in proc.stderr + proc.stdout
    errors = [line for line in proc.stderr.splitlines() if line.startswith("helixfem:")]
    assert len(errors) == 1, proc.stderr[-3000:]
    line = errors[0]
    assert "No space left on device" in line and f"'{case}" in line, line
    ck = read_checkpoint(case / "results" / "checkpoint.npz")
    assert f"the last saved step is {ck['step']} " in line and "--resume" in line, line
    assert [p for p in disk.rglob("*") if ".tmp" in p.name] == []
    history = (case / "results" / "history.csv").read_text()
    assert history.endswith("\n") and history.count("\n") - 1 >= ck["history_rows"]
    assert ck["step"] + 1 < len(reference.history["step"]), "the disk did not fill up"

    assert resize(4 * room // 1024).returncode == 0  # space freed
    proc = helixfem("solve", case, "--resume")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert_same_history(case, reference.history)
    assert [p for p in disk.rglob("*") if ".tmp" in p.name] == []
    for _, name in read_pvd(case / "results" / "solution.pvd"):
        assert (case / "results" / name).read_bytes().rstrip().endswith(b"</VTKFile>")
