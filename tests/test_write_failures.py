"""solver.output on a write that fails: the file size limit of this process
(RLIMIT_FSIZE, with SIGXFSZ ignored) makes a write past it fail with EFBIG, as a full
disk makes it fail with ENOSPC, without root. Every file must be left as it was before
the write, with no temporary file and no part of a history row, and the error must
name the file. tests/test_case_dir_faults.py fills a real (tmpfs) disk under a solve.
"""

import contextlib
import errno
import resource
import signal

import numpy as np
import pytest

from solver.output import (
    HistoryFile,
    atomic_write_bytes,
    previous_checkpoint,
    read_checkpoint,
    read_history,
    write_checkpoint,
)


@contextlib.contextmanager
def file_size_limit(nbytes):
    """Writes past ``nbytes`` in any file fail with OSError(EFBIG) inside the block."""
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    old_handler = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (nbytes, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
        signal.signal(signal.SIGXFSZ, old_handler)


def leftovers(folder):
    return sorted(p.name for p in folder.iterdir() if ".tmp" in p.name)


def test_a_failed_atomic_write_keeps_the_old_file_and_no_temporary(tmp_path):
    path = tmp_path / "solve.json"
    atomic_write_bytes(path, b"old\n")
    with file_size_limit(4096), pytest.raises(OSError) as info:
        atomic_write_bytes(path, b"x" * 10_000)
    assert info.value.errno == errno.EFBIG and info.value.filename == str(path)
    assert path.read_bytes() == b"old\n"
    assert leftovers(tmp_path) == []


def test_a_failed_checkpoint_keeps_the_last_one_and_the_one_before(tmp_path):
    path = tmp_path / "checkpoint.npz"
    write_checkpoint(path, {"x": np.zeros(10), "step": 1}, keep_previous=True)
    write_checkpoint(path, {"x": np.ones(10), "step": 2}, keep_previous=True)
    assert read_checkpoint(previous_checkpoint(path))["step"] == 1
    with file_size_limit(8192), pytest.raises(OSError) as info:
        write_checkpoint(path, {"x": np.arange(5000.0), "step": 3}, keep_previous=True)
    assert info.value.filename == str(path)
    assert read_checkpoint(path)["step"] == 2
    assert read_checkpoint(previous_checkpoint(path))["step"] == 1
    assert leftovers(tmp_path) == []


def test_a_failed_history_row_is_cut_back(tmp_path):
    path = tmp_path / "history.csv"
    hist = HistoryFile(path, columns=("step", "torque"))
    hist.append({"step": 0, "torque": 0.5})
    before = path.read_bytes()
    # room for a part of the next row: the write stops inside it
    with file_size_limit(len(before) + 8), pytest.raises(OSError) as info:
        hist.append({"step": 1, "torque": 0.1234567890123456789})
    assert info.value.filename == str(path)
    assert path.read_bytes() == before
    hist.append({"step": 1, "torque": 0.25})  # and the file goes on as if nothing were
    assert [r["step"] for r in read_history(path)] == ["0", "1"]
