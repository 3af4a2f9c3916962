"""The solve's progress bar on stderr (tqdm): the fraction of the path done, its rate and
the time left, and the state's n, z, M, T (or a snap's descent iterate) after them."""

from __future__ import annotations

import sys
from weakref import WeakSet

import numpy as np
from tqdm import tqdm

#: percent done, bar, elapsed<left, rate (tqdm gives s/% when below 1 %/s), the values
BAR_FORMAT = "{desc} {percentage:5.1f}%|{bar:24}| {elapsed}<{remaining}, {rate_fmt}{postfix}"


class _TerminalBar(tqdm):
    # the bar is redrawn on every update: tqdm's monitor thread (which tunes how many
    # updates to skip) has nothing to do
    monitor_interval = 0


class _LineBar(_TerminalBar):
    """tqdm on a stream that is not a terminal (a log file, a pipe, CI): each refresh
    is a whole line, never a carriage return that would pile the states up in one."""

    # kept apart from the terminal bars, so that write_line (tqdm.write) never clears
    # and redraws a line bar: that would add a line to the log at every message
    _instances = WeakSet()

    def display(self, msg=None, pos=None):
        if msg == "":  # tqdm clearing the bar at close: a log keeps its lines
            return False
        self.fp.write((str(self) if msg is None else msg) + "\n")
        self.fp.flush()
        self.printed = (self.n, self.postfix)
        return True


class ProgressBar:
    """A tqdm bar of the fraction of the work done, with the current values after it.

    On a terminal the line is redrawn in place at most every 0.1 s; on any other stream
    a line is printed at most every ``every`` seconds, and the last state once more at
    :meth:`close`.

    The rate, and the time left from it, is the average since the bar started, not
    tqdm's moving average of the last updates: next to a critical point the path
    advances by 1e-4 of itself in minutes (the bisection towards it, then the snap's
    descent), and the moving average of those minutes put the time left of a
    default-mesh solve at 13 h when half of it had taken 55 min.

    Parameters
    ----------
    label : str
        Shown before the bar ("solve").
    stream : file-like, optional
        Where the bar goes; ``sys.stderr`` by default.
    every : float
        Seconds between two lines on a stream that is not a terminal.
    initial : float
        Fraction already done when the bar starts (a resumed run), in [0, 1]: the rate
        and the time left count from there.
    enabled : bool
        False: nothing is shown.
    """

    def __init__(self, label: str, stream=None, every: float = 10.0, initial: float = 0.0,
                 enabled: bool = True):
        stream = stream if stream is not None else sys.stderr
        tty = hasattr(stream, "isatty") and stream.isatty()
        cls = _TerminalBar if tty else _LineBar
        self._bar = cls(total=100.0, initial=100.0 * _clip(initial), desc=label, file=stream,
                        unit="%", bar_format=BAR_FORMAT, mininterval=0.1 if tty else every,
                        miniters=0, dynamic_ncols=tty, leave=tty, disable=not enabled,
                        smoothing=0.0)
        self._tty = tty

    def update(self, fraction: float, text: str = "", **values) -> None:
        """Move to ``fraction`` of the work done, in [0, 1], showing ``text`` and then
        ``values`` as name=value (floats to 4 significant digits)."""
        bar = self._bar
        if bar.disable:
            return
        shown = [text] if text else []
        shown += [f"{k}={_fmt(v)}" for k, v in values.items()]
        bar.set_postfix_str("  ".join(shown), refresh=False)
        bar.update(100.0 * _clip(fraction) - bar.n)

    def close(self) -> None:
        """End the bar: its last state stays on the screen, or is the log's last line."""
        bar = self._bar
        if bar.disable:
            return
        if not self._tty and getattr(bar, "printed", None) != (bar.n, bar.postfix):
            bar.refresh()
        bar.close()


def path_fraction(points, stage: int, arc: float) -> float:
    """The fraction of a protocol's polyline path done at ``arc`` along leg ``stage``
    (a stage past the last leg is on the last leg), in [0, 1]: ``points`` the path's
    waypoints (k, 2) in the plane (n/|n0|, z/L) of the step sizes, ``arc`` the distance
    from the leg's start in that plane."""
    legs = np.hypot(*np.diff(np.asarray(points, dtype=float), axis=0).T)
    total = float(legs.sum())
    if total <= 0:
        return 1.0
    stage = min(max(int(stage), 0), len(legs) - 1)
    return _clip((float(legs[:stage].sum()) + float(arc)) / total)


def write_line(message: str, file=None) -> None:
    """Print one message line (to stdout by default) without breaking a progress bar
    on the terminal: the bar is cleared first and drawn again below the message."""
    file = file if file is not None else sys.stdout
    _TerminalBar.write(message, file=file)
    file.flush()


def _clip(fraction: float) -> float:
    return min(max(float(fraction), 0.0), 1.0)


def _fmt(value) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)
