"""The solve's progress bar (helixfem.progress, tqdm) on a stream that is not a terminal:
whole lines, never a carriage return, at most one per interval, and the last state at
close."""

import io

import pytest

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


# ---------------------------------------------------------------------------- the sweep's


def test_the_path_fraction_counts_the_legs_in_the_step_plane():
    from helixfem.progress import path_fraction

    points = [(1.0, 0.2), (1.0, 0.8), (-1.0, 0.8)]  # stretch 0.6, then unwind 2.0
    assert path_fraction(points, 0, 0.0) == 0.0
    assert path_fraction(points, 0, 0.3) == 0.3 / 2.6
    assert path_fraction(points, 1, 1.0) == 1.6 / 2.6
    assert path_fraction(points, 1, 2.0) == 1.0
    assert path_fraction(points, 5, 1.0) == 1.6 / 2.6  # past the last leg: on it
    assert path_fraction([(1.0, 0.8)], 0, 0.0) == 1.0  # no leg: nothing to do


def _ci_case(**protocol):
    from casemodel.case import case_from_dict

    return case_from_dict({"geometry": {"coils": 3.0}, "protocol": protocol})


def _history(path, rows, torn=""):
    path.parent.mkdir(parents=True, exist_ok=True)
    body = "".join(f"{k},{stage},{n!r},{z!r}\n" for k, (stage, n, z) in enumerate(rows))
    path.write_text("step,stage,n,z\n" + body + torn, encoding="utf-8")


def test_a_variants_fraction_is_its_solves_last_state_on_its_path(tmp_path):
    from helixfem.sweep_progress import history_fraction

    case = _ci_case(z_over_L=0.82)
    g = case.geometry
    z = 0.82 * g.length
    stretch = (z - g.z0) / g.length  # the first leg, normalised; the unwinding is 2
    csv = tmp_path / "results" / "history.csv"
    assert history_fraction(case, csv) == 0.0  # not started
    _history(csv, [(0, 3.0, g.z0), (0, 3.0, 0.5 * (g.z0 + z)), (1, 1.5, z)],
             torn="3,1,0.")  # the line being written when the file was read
    assert history_fraction(case, csv) == pytest.approx((stretch + 0.5) / (stretch + 2))
    _history(csv, [(1, -3.0, z)])
    assert history_fraction(case, csv) == pytest.approx(1.0)


def test_the_sweeps_bar_shows_the_share_done_and_each_running_variant(tmp_path):
    from helixfem.sweep_progress import SweepProgress

    case = _ci_case(z_over_L=0.82)
    z = 0.82 * case.geometry.length
    tasks = [{"name": name, "case_dir": str(tmp_path / name), "stages": stages}
             for name, stages in (("a", ["mesh", "solve"]), ("b", ["solve", "post"]),
                                  ("rod", ["kirchhoff"]))]
    _history(tmp_path / "a" / "results" / "history.csv", [(1, 3.0, z)])  # a resumed one
    log, clock = io.StringIO(), _Clock()
    bar = SweepProgress(tasks, dict.fromkeys(("a", "b", "rod"), case), stream=log,
                        every=0.0, clock=clock)
    stretch = (z - case.geometry.z0) / case.geometry.length
    a0 = stretch / (stretch + 2.0)
    _history(tmp_path / "b" / "results" / "history.csv", [(1, 0.0, z)])
    bar.update(set())  # read at once
    b = (stretch + 1.0) / (stretch + 2.0)
    _history(tmp_path / "a" / "results" / "history.csv", [(1, -3.0, z)])
    clock.t = 1.0
    bar.update({"rod"})  # the files are not read again within READ_EVERY
    clock.t = 10.0
    bar.update({"rod", "a"})
    bar.close()
    lines = log.getvalue().splitlines()
    assert lines[0].startswith(f"sweep {100 * a0 / 3:5.1f}%")  # where the sweep started
    assert f"{100 * (a0 + b) / 3:5.1f}%" in lines[1]
    assert lines[1].endswith(f"0/3 done  a {100 * a0:.1f}%  b {100 * b:.1f}%")
    assert f"{100 * (a0 + b + 1) / 3:5.1f}%" in lines[2] and "1/3 done" in lines[2]
    assert f"{100 * (2 + b) / 3:5.1f}%" in lines[3]
    assert lines[3].endswith(f"2/3 done  b {100 * b:.1f}%")


def test_the_last_row_is_read_from_the_files_tail(tmp_path):
    from helixfem.sweep_progress import last_row

    path = tmp_path / "history.csv"
    assert last_row(path) is None
    path.write_text("step,n\n", encoding="utf-8")
    assert last_row(path) is None  # a header alone
    path.write_text("step,n\n" + "".join(f"{k},{k / 7!r}\n" for k in range(2000)) + "2000,1",
                    encoding="utf-8")
    assert last_row(path) == {"step": "1999", "n": repr(1999 / 7)}  # the torn line skipped
    # a tail that begins inside a row, of which only one complete row is left: nothing
    # partial is read as a row
    assert last_row(path, tail=40) == {"step": "1999", "n": repr(1999 / 7)}
    assert last_row(path, tail=12) is None
