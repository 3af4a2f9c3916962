"""Run files: history rows survive exactly, checkpoints are data only, PVD names real frames."""

import numpy as np
import pytest

from solver.output import (
    EVENT_COLUMNS,
    HISTORY_COLUMNS,
    HistoryFile,
    atomic_write_text,
    event_cells,
    format_value,
    read_checkpoint,
    read_history,
    read_pvd,
    truncate_history,
    write_checkpoint,
    write_pvd,
)


def test_history_round_trip_is_exact(tmp_path):
    path = tmp_path / "history.csv"
    h = HistoryFile(path)
    values = [1 / 3, -2.718281828459045e-7, 123456.789]
    for i, v in enumerate(values):
        h.append({"step": i, "n": v, "torque": v * 2, "event": "injection" if i == 1 else None})
    rows = read_history(path)
    assert [float(r["n"]) for r in rows] == values  # 17 digits: bit-exact floats
    assert rows[1]["event"] == "injection" and rows[0]["event"] == ""
    assert list(rows[0]) == list(HISTORY_COLUMNS)


def test_torn_last_line_is_dropped_and_truncate(tmp_path):
    path = tmp_path / "history.csv"
    h = HistoryFile(path)
    for i in range(3):
        h.append({"step": i})
    with open(path, "a") as fh:
        fh.write("3,0,0.12")  # a write cut by a kill
    assert [r["step"] for r in read_history(path)] == ["0", "1", "2"]
    truncate_history(path, 2)
    assert [r["step"] for r in read_history(path)] == ["0", "1"]
    h2 = HistoryFile(path, append=True)
    h2.append({"step": 2})
    assert len(read_history(path)) == 3


def test_append_refuses_other_header(tmp_path):
    path = tmp_path / "history.csv"
    atomic_write_text(path, "a,b\n")
    with pytest.raises(ValueError, match="header"):
        HistoryFile(path, append=True)


def test_append_to_a_history_without_a_newer_column_upgrades_it(tmp_path):
    # a run started before contact_gap existed resumes: the old rows keep their exact
    # text, the new column is empty for them and filled from then on
    path = tmp_path / "history.csv"
    old = [c for c in HISTORY_COLUMNS if c != "contact_gap"]
    h = HistoryFile(path, columns=old)
    h.append({"step": 0, "n": 1 / 3, "torque": -2.5e-7, "event": "snap"})
    HistoryFile(path, append=True).append({"step": 1, "n": 0.25, "contact_gap": 1.5})
    rows = read_history(path)
    assert list(rows[0]) == list(HISTORY_COLUMNS)
    assert rows[0]["n"] == repr(1 / 3) and rows[0]["event"] == "snap"
    assert rows[0]["contact_gap"] == "" and rows[1]["contact_gap"] == "1.5"
    # a header with an unknown column is still refused
    atomic_write_text(path, "step,unknown\n")
    with pytest.raises(ValueError, match="header"):
        HistoryFile(path, append=True)


def test_checkpoint_round_trip_no_pickle(tmp_path):
    path = tmp_path / "checkpoint.npz"
    x = np.linspace(0, 1, 7)
    write_checkpoint(path, {"x": x, "n": 9.25, "step": 12, "event": "snap"})
    ck = read_checkpoint(path)
    assert np.array_equal(ck["x"], x) and ck["n"] == 9.25 and ck["step"] == 12
    assert ck["event"] == "snap"
    write_checkpoint(path, {"x": x + 1})
    assert np.array_equal(read_checkpoint(path)["x"], x + 1)
    assert not list(tmp_path.glob(".*tmp*"))  # no temporary left behind
    np.save(tmp_path / "obj.npy", np.array([{"a": 1}], dtype=object), allow_pickle=True)
    with pytest.raises(ValueError):
        np.load(tmp_path / "obj.npy", allow_pickle=False)


def test_pvd_round_trip(tmp_path):
    frames = [(0.0, "solution_00000.vtu"), (1.0, "solution_00001.vtu")]
    write_pvd(tmp_path / "solution.pvd", frames)
    assert read_pvd(tmp_path / "solution.pvd") == frames


def test_files_not_durable_skip_the_fsyncs_and_are_whole(tmp_path, monkeypatch):
    """durable=False (the Kirchhoff rod's files): the same contents, replaced or
    appended whole, without an fsync; the default fsyncs every write."""
    import os

    import solver.output as out

    synced = []
    real = os.fsync
    monkeypatch.setattr(out.os, "fsync", lambda fd: (synced.append(fd), real(fd)))
    frames = [(0.0, "rod_00000.vtp"), (1.0, "rod_00001.vtp")]
    h = HistoryFile(tmp_path / "rod.csv", ("step", "n"), durable=False)
    h.append({"step": 0, "n": 1 / 3})
    write_pvd(tmp_path / "rod.pvd", frames, durable=False)
    atomic_write_text(tmp_path / "a.txt", "text\n", durable=False)
    assert synced == []
    assert [float(r["n"]) for r in read_history(tmp_path / "rod.csv")] == [1 / 3]
    assert read_pvd(tmp_path / "rod.pvd") == frames
    assert (tmp_path / "a.txt").read_text() == "text\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "rod.csv", "rod.pvd"]
    HistoryFile(tmp_path / "history.csv", ("step", "n")).append({"step": 0, "n": 0.5})
    write_pvd(tmp_path / "solution.pvd", frames)
    assert len(synced) >= 3  # header, row, pvd (and their folder)


def test_format_value():
    assert format_value(None) == "" and format_value(float("nan")) == ""
    assert format_value(True) == "1" and format_value(np.int64(3)) == "3"
    assert float(format_value(np.float64(0.1))) == 0.1


def test_event_cells_of_a_snap_and_of_a_continuous_passage():
    """A follower's snap keeps its kind, state before and energy released; with no snap
    a perversion count going 0 → 1 or 1 → 0 is an injection or absorption of kind
    'continuous' that released nothing; 1 → 2 or the first row (no count before) is
    no event."""
    info = {"kind": "bifurcation", "n_before": 4.5, "torque_before": -0.14,
            "tension_before": 0.07, "energy_before": 8.1, "energy_released": 0.49,
            "descent_iterations": 12}
    cells = event_cells("injection", info, 0, 1)
    assert cells == {"event": "injection", "event_kind": "bifurcation", "n_before": 4.5,
                     "torque_before": -0.14, "tension_before": 0.07,
                     "energy_before": 8.1, "energy_released": 0.49}
    assert set(cells) == {"event", *EVENT_COLUMNS}
    assert event_cells("", None, 1, 0) == {"event": "absorption",
                                           "event_kind": "continuous",
                                           "energy_released": 0.0}
    assert event_cells("", None, 0, 1)["event"] == "injection"
    assert event_cells("", None, 1, 2)["event"] == ""
    assert event_cells("", None, None, 1)["event"] == ""
