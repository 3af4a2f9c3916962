"""One process at a time writes a case directory: an advisory lock on CASE/.helixfem.lock.

Every stage that writes to a directory (mesh, solve, kirchhoff, post, run; a sweep's
output folder and each of its variants) holds the lock while it runs. The lock is the
operating system's (``fcntl.flock`` on the open lock file), so it is released the moment
its process ends, however it ends: a SIGKILL leaves no lock behind, only the holder's
record in the file. On NFS, Linux maps flock onto the server's byte-range locks, which
the server drops when the lease of a lost machine expires.

The file holds one line of JSON naming the holder (pid, host, start time, stage, command
line), written once the lock is taken and emptied before it is released. So:

- a second process finds the lock taken and stops with :class:`LockError` (exit status
  2), naming the holder from the file and what to do;
- a process that takes a free lock whose file still names a holder knows that the holder
  ended without releasing it (killed, its machine lost) and says that it takes over.

The file itself is never removed: removing a locked file would let a third process lock
a new file of the same name while the second still holds the old one.

Within one process the lock is re-entrant (``helixfem.run`` holds it across the stages,
each of which takes it again).
"""

from __future__ import annotations

import datetime as _dt
import errno
import fcntl
import json
import logging
import os
import shlex
import socket
import sys
import threading
from contextlib import contextmanager
from pathlib import Path

from casemodel.case import CaseError

__all__ = ["LOCK_FILE", "LockError", "case_lock", "holder_text"]

LOCK_FILE = ".helixfem.lock"

_log = logging.getLogger("helixfem")
_guard = threading.Lock()
_held: dict[str, list] = {}  # real path of the directory → [fd, depth]


class LockError(CaseError):
    """The directory is in use by another process (its record: ``holder``, a dict)."""

    def __init__(self, message: str, holder: dict):
        super().__init__(message)
        self.holder = holder


def holder_text(holder: dict) -> str:
    """'pid 123 on host h since 2026-12-20 16:01:02 (solve: helixfem solve cases/ci)'."""
    if not holder:
        return "another process (it left no record)"
    text = (f"pid {holder.get('pid', '?')} on host {holder.get('host', '?')} since "
            f"{holder.get('started', '?')}")
    what = ": ".join(str(holder[k]) for k in ("stage", "command") if holder.get(k))
    return f"{text} ({what})" if what else text


def _read_holder(fd: int) -> dict:
    try:
        os.lseek(fd, 0, os.SEEK_SET)
        text = os.read(fd, 65536).decode("utf-8", errors="replace").strip()
    except OSError:
        return {}
    if not text:
        return {}
    try:
        data = json.loads(text)
    except ValueError:
        return {"command": text[:200]}
    return data if isinstance(data, dict) else {}


def _write_holder(fd: int, holder: dict) -> None:
    # the record is informative; the lock holds without it (a full disk may refuse it)
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, (json.dumps(holder) + "\n").encode("utf-8"), 0)
        os.fsync(fd)
    except OSError:
        pass


def _command_line() -> str:
    if not sys.argv or not sys.argv[0]:
        return ""
    program = Path(sys.argv[0])
    # `python -m helixfem` runs helixfem/__main__.py: name the package
    name = program.parent.name if program.name == "__main__.py" else program.name
    return shlex.join([name, *sys.argv[1:]])


def _this_holder(stage: str) -> dict:
    now = _dt.datetime.now().astimezone()
    return {"pid": os.getpid(), "host": socket.gethostname(),
            "started": now.isoformat(sep=" ", timespec="seconds"), "stage": stage,
            "command": _command_line()}


def _acquire(directory: Path, stage: str) -> int:
    path = directory / LOCK_FILE
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as exc:
        raise CaseError(f"cannot open the lock file '{path}': {exc.strerror}") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as exc:
        holder = _read_holder(fd)
        os.close(fd)
        if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
            raise CaseError(f"cannot lock '{path}': {exc.strerror}") from None
        raise LockError(
            f"'{directory}' is in use by {holder_text(holder)}: wait until it ends, or stop "
            f"it (kill {holder.get('pid', 'PID')} on {holder.get('host', 'its host')}) "
            "and run again", holder) from None
    stale = _read_holder(fd)
    if stale:
        _log.warning(f"{stage}: taking over the lock of '{directory}' from "
                     f"{holder_text(stale)}: that process ended without releasing it")
    _write_holder(fd, _this_holder(stage))
    return fd


def _release(fd: int) -> None:
    try:
        os.ftruncate(fd, 0)  # an empty record: released cleanly, nothing to take over
    except OSError:
        pass
    finally:
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)


@contextmanager
def case_lock(directory: str | Path, stage: str):
    """Hold the lock of ``directory`` (an existing directory) for the ``with`` block.

    Parameters
    ----------
    directory : str or pathlib.Path
        The case directory (or a sweep's output folder).
    stage : str
        What the holder does ("solve", "sweep variant"...), for the record.

    Raises
    ------
    LockError
        Another process holds it; the message names it and what to do.
    """
    key = os.path.realpath(directory)
    with _guard:
        held = _held.get(key)
        if held is not None:
            held[1] += 1
        else:
            _held[key] = held = [_acquire(Path(directory), stage), 1]
    try:
        yield
    finally:
        with _guard:
            held[1] -= 1
            if held[1] == 0:
                del _held[key]
                _release(held[0])
