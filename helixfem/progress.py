"""A one-line progress bar on stderr: fraction of the path done and the current n, z, M, T."""

from __future__ import annotations

import sys
import time


class ProgressBar:
    """Redraws one terminal line; on a non-terminal stream prints a line every ``every`` s."""

    def __init__(self, label: str, stream=None, width: int = 24, every: float = 10.0):
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.width = width
        self.every = every
        self.start = time.monotonic()
        self._last = -1e9
        self._tty = hasattr(self.stream, "isatty") and self.stream.isatty()

    def update(self, fraction: float, **values) -> None:
        """``fraction`` of the work done in [0, 1]; ``values`` shown as name=value."""
        now = time.monotonic()
        if not self._tty and now - self._last < self.every and fraction < 1:
            return
        self._last = now
        fraction = min(max(fraction, 0.0), 1.0)
        filled = int(round(fraction * self.width))
        bar = "#" * filled + "-" * (self.width - filled)
        shown = "  ".join(f"{k}={_fmt(v)}" for k, v in values.items())
        line = f"{self.label} [{bar}] {100 * fraction:5.1f}%  {shown}  {now - self.start:6.0f}s"
        if self._tty:
            self.stream.write("\r\x1b[2K" + line)
        else:
            self.stream.write(line + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self._tty:
            self.stream.write("\n")
            self.stream.flush()


def _fmt(value) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)
