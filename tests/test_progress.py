"""The solve's progress bar (helixfem.progress, tqdm) on a stream that is not a terminal:
whole lines, never a carriage return, at most one per interval, and the last state at
close."""

import io

from helixfem.progress import ProgressBar


def test_a_log_gets_whole_lines_with_the_values_rate_and_time_left():
    log = io.StringIO()
    bar = ProgressBar("solve", stream=log, every=0.0)
    bar.update(0.25, step=3, n=9.25, z=30.0, M=-0.0521, T=0.1106)
    bar.update(0.5, step=7, snap="descent iterate 12", E=1.5)
    bar.close()
    text = log.getvalue()
    assert "\r" not in text and text.endswith("\n")
    lines = text.splitlines()
    assert lines[0].startswith("solve   0.0%")  # drawn as it starts
    assert "25.0%" in lines[1] and "step=3  n=9.25  z=30  M=-0.0521  T=0.1106" in lines[1]
    assert "<" in lines[1] and ("%/s" in lines[1] or "s/%" in lines[1])  # time left, rate
    assert "50.0%" in lines[2] and "snap=descent iterate 12  E=1.5" in lines[2]
    assert len(lines) == 3  # close adds nothing already shown


def test_a_log_between_two_intervals_gets_the_last_state_at_close():
    log = io.StringIO()
    bar = ProgressBar("solve", stream=log, every=3600.0, initial=0.2)
    for k in range(1, 6):
        bar.update(0.2 + 0.1 * k, step=k, n=1.0 - 0.1 * k)
    bar.close()
    lines = log.getvalue().splitlines()
    assert len(lines) == 2, lines
    assert lines[0].startswith("solve  20.0%")  # a resumed run starts where it stopped
    assert "70.0%" in lines[1] and "step=5  n=0.5" in lines[1]


def test_a_disabled_bar_writes_nothing():
    log = io.StringIO()
    bar = ProgressBar("solve", stream=log, enabled=False)
    bar.update(0.5, step=1)
    bar.close()
    assert log.getvalue() == ""


class _Clock:
    """A settable clock for tqdm's timing (its ``_time``), seconds."""

    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def test_the_time_left_is_the_average_rate_not_the_last_minutes():
    """Half the path evenly in 100 s, then 0.1 % of it in 1 000 s (a bisection towards a
    critical point): the time left is the whole run's pace, 1 100 s / 50.1 % × 49.9 %
    ≈ 18 min, not the last interval's (0.1 % a 1 000 s: ~5 days)."""
    log = io.StringIO()
    bar = ProgressBar("solve", stream=log, every=0.0)
    clock = _Clock()
    tq = bar._bar
    tq._time = clock
    tq.start_t = tq.last_print_t = 0.0
    for k in range(1, 6):
        clock.t = 20.0 * k
        bar.update(0.1 * k, step=k)
    for k in range(1, 11):
        clock.t = 100.0 + 100.0 * k
        bar.update(0.5 + 1e-4 * k, step=5 + k)
    last = log.getvalue().splitlines()[-1]
    assert "50.1%" in last and "18:20<18:15" in last, last
