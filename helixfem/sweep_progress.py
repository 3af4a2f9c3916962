"""The sweep's progress bar on its own console.

A sweep of 3D variants runs for hours, and each variant's solve reports only to the
variant's sweep.log. The sweep's bar shows the whole: the share of its work done, the
time left at the average rate since the sweep started, the variants finished, and how
far along its path each running solve is. That last figure is read from the variant's
results/history.csv, which its solve writes state by state (a torn last line is
skipped), so nothing has to pass from the workers to the client but their files. (On a
cluster whose workers write where the client cannot read, the bar counts the finished
variants only.)

The work of a variant counts 1: the fraction of its protocol's path its solve has
reached (the solve's own bar's measure, :func:`helixfem.progress.path_fraction`), and 1
once the variant has finished. A variant without a solve stage (the Kirchhoff rod alone)
counts 0 until it has finished.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from helixfem.progress import ProgressBar, path_fraction

__all__ = ["SweepProgress", "history_fraction", "last_row"]

#: seconds between two reads of the running variants' history.csv files
READ_EVERY = 5.0


def last_row(history_csv: Path, tail: int = 16384) -> dict | None:
    """The last complete row of a CSV file, {column: text}, read from its first line and
    its last ``tail`` bytes (a history.csv grows to hundreds of rows, and the bar reads
    it every few seconds); None when there is no such file or no complete row."""
    import csv
    import io

    try:
        with open(history_csv, "rb") as fh:
            header = fh.readline()
            size = fh.seek(0, io.SEEK_END)
            start = fh.seek(max(len(header), size - tail))
            end = fh.read()
    except OSError:
        return None
    lines = end.decode("utf-8", errors="replace").split("\n")[:-1]  # the last is torn or ""
    if start > len(header):
        lines = lines[1:]  # the tail may begin inside a row
    names = next(csv.reader([header.decode("utf-8", errors="replace")]), [])
    for line in reversed(lines):
        cells = next(csv.reader([line]), [])
        if names and len(cells) == len(names):
            return dict(zip(names, cells, strict=True))
    return None


def history_fraction(case, history_csv: Path) -> float:
    """The fraction of ``case``'s protocol path (0 … 1) that the last state of its solve's
    ``history_csv`` has reached; 0 when there is no such file or no state in it."""
    from solver.path_controls import waypoints_from_case

    row = last_row(history_csv)
    try:
        stage, n, z = int(float(row["stage"])), float(row["n"]), float(row["z"])
    except (TypeError, KeyError, ValueError):
        return 0.0
    scale = np.array([abs(case.geometry.coils), case.geometry.length])
    points = np.asarray(waypoints_from_case(case), dtype=float) / scale
    leg_start = points[min(max(stage, 0), len(points) - 1)]
    return path_fraction(points, stage, float(np.linalg.norm(np.array([n, z]) / scale
                                                              - leg_start)))


class SweepProgress:
    """The bar of a sweep's tasks (``helixfem.sweep.plan_sweep``'s dicts, with the
    variants' cases by name in ``cases``). :meth:`update` with the names of the tasks
    finished so far; it reads the others' history.csv at most every READ_EVERY
    seconds. On a stream that is not a terminal a line is printed at most every
    ``every`` seconds."""

    def __init__(self, tasks: list[dict], cases: dict, stream=None, every: float = 60.0,
                 enabled: bool = True, clock=time.monotonic):
        self._tasks = list(tasks)
        self._cases = cases
        self._clock = clock
        self._read_at = -math.inf
        self._fractions = {t["name"]: self._fraction(t) for t in self._tasks}
        self._bar = ProgressBar("sweep", stream=stream, every=every,
                                initial=self._share(set()), enabled=enabled)

    def _fraction(self, task: dict) -> float:
        if "solve" not in task["stages"]:
            return 0.0
        return history_fraction(self._cases[task["name"]],
                                Path(task["case_dir"]) / "results" / "history.csv")

    def _share(self, finished: set) -> float:
        if not self._tasks:
            return 1.0
        done = sum(1.0 if t["name"] in finished else self._fractions[t["name"]]
                   for t in self._tasks)
        return done / len(self._tasks)

    def update(self, finished: set) -> None:
        """Redraw with the tasks named in ``finished`` done."""
        now = self._clock()
        if now - self._read_at >= READ_EVERY:
            self._read_at = now
            for t in self._tasks:
                if t["name"] not in finished:
                    self._fractions[t["name"]] = self._fraction(t)
        running = [f"{t['name']} {100.0 * self._fractions[t['name']]:.1f}%"
                   for t in self._tasks
                   if t["name"] not in finished and self._fractions[t["name"]] > 0.0]
        done = sum(t["name"] in finished for t in self._tasks)
        text = f"{done}/{len(self._tasks)} done" + "".join(f"  {r}" for r in running)
        self._bar.update(self._share(finished), text=text)

    def close(self) -> None:
        self._bar.close()
