"""A snap's energy descent saved as it goes: results/descent.npz, so that a solve
interrupted in a snap (minutes to an hour on the paper's rod) resumes the descent at its
latest saved iterate instead of from the start; the file is removed once the snap is
over."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from solver.output import read_checkpoint, write_checkpoint
from solver.path import DescentStore

__all__ = ["DescentFile"]


class DescentFile(DescentStore):
    """The descent store of a solve: results/descent.npz (x, the stable state's step, n,
    z; for a softer stage's iterate also y, first and stage), replaced atomically at
    most every ``interval`` seconds (a save costs one npz
    write of the dof vector; the descent's iterations take 0.3–8 s each).
    ``on_iterate(k, energy, label)``, if given, hears of every accepted iterate or
    relaxation minimum (the k-th of this snap, label "descent") and of every noted one
    (a softer stage's: the k-th of that stage, its label): the progress bar shows it,
    since a snap can run for many minutes. ``on_write()``, if given, is called after
    each write of the file (the solve records its session in solve.json there, so that
    a process killed in a snap leaves its time: one snap of fig2-z088 ran ~2 h)."""

    def __init__(self, path: str | Path, interval: float = 60.0,
                 on_iterate: Callable[[int, float, str], None] | None = None,
                 on_write: Callable[[], None] | None = None):
        super().__init__()
        self.path, self.interval = Path(path), float(interval)
        self.on_iterate, self.on_write = on_iterate, on_write
        self.iterates = 0
        self._noted = ("", 0)
        self._last = time.monotonic()

    def save(self, step, n, z, x, energy=float("nan")):
        self.iterates += 1
        if self.on_iterate is not None:
            self.on_iterate(self.iterates, float(energy), "descent")
        self._write({"x": x, "step": int(step), "n": float(n), "z": float(z)})

    def save_stage(self, step, n, z, it):
        # a softer stage's iterate, with its chain's start: two dof vectors
        self._write({"x": it.x, "y": it.y, "first": int(it.first), "stage": int(it.stage),
                     "labels": np.array(it.labels, dtype=str),
                     "step": int(step), "n": float(n), "z": float(z)})

    def _write(self, arrays):
        now = time.monotonic()
        if now - self._last < self.interval:
            return
        self._last = now
        write_checkpoint(self.path, arrays)
        if self.on_write is not None:
            self.on_write()

    def _read(self):
        self._last = time.monotonic()  # the interval counts from the descent's start
        if not self.path.exists():
            return None
        return read_checkpoint(self.path)

    def load(self, step, n, z, n_dofs):
        d = self._read()
        if d is None or "stage" in d:
            return None
        self._saved = (int(d["step"]), float(d["n"]), float(d["z"]),
                       np.asarray(d["x"], dtype=float))
        return super().load(step, n, z, n_dofs)

    def load_stage(self, step, n, z, n_dofs):
        from solver.stability import StageIterate

        d = self._read()
        if d is None or "stage" not in d:
            return None
        # files written before 2026-12-14 have no labels: their chain is taken as it is
        labels = tuple(str(v) for v in d["labels"]) if "labels" in d else ()
        it = StageIterate(int(d["first"]), int(d["stage"]), np.asarray(d["x"], dtype=float),
                          np.asarray(d["y"], dtype=float), labels)
        super().save_stage(int(d["step"]), float(d["n"]), float(d["z"]), it)
        return super().load_stage(step, n, z, n_dofs)

    def note(self, label, energy=float("nan")):
        label = label or "descent"
        k = self._noted[1] + 1 if self._noted[0] == label else 1
        self._noted = (label, k)
        if self.on_iterate is not None:
            self.on_iterate(k, float(energy), label)

    def clear(self):
        super().clear()
        self.iterates = 0
        self._noted = ("", 0)
        self.path.unlink(missing_ok=True)
