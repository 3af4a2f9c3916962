"""`helixfem compare`: several cases side by side (postprocess.compare).

The figures of a comparison row are checked on synthetic tables whose values are known
in closed form (a linear biphasic pseudo-plateau, FE rows on an uneven grid), and the
command on two case directories holding such tables: its CSV must be those rows, its
table must show a run that stopped short as such, and it must not replace an earlier
comparison unasked."""

import csv
import math
import subprocess
import sys

import numpy as np
import pytest

from casemodel.case import load_case
from postprocess.compare import (
    COLUMNS,
    compare_csv,
    compare_markdown,
    comparison_row,
    height_colors,
    plateau_at_same_n,
)
from postprocess.summary import case_summary

CASE_TOML = "[protocol]\nz_over_L = {z}\n"

#: the synthetic biphasic pseudo-plateau M = A + B·n on |n| < 6 (N·mm, N·mm per turn)
A, B = -0.053, 4e-4


def _case(tmp_path, name, z):
    root = tmp_path / name
    root.mkdir()
    (root / "case.toml").write_text(CASE_TOML.format(z=z))
    return root, load_case(root / "case.toml")


def _tables(case, n_end):
    """(fe, biphasic) tables along the unwinding at the case's height: the biphasic one
    mixed on |n| < 6 with M = A + B·n; the FE one on an uneven grid down to ``n_end``,
    mixed from its injection at n = 4 to its absorption at n = −4."""
    g = case.geometry
    z = case.protocol.waypoints(g)[-1][1] * g.length
    n0 = g.coils
    nb = np.linspace(n0, -n0, 381)
    mixed_b = np.abs(nb) < 6
    mb = np.where(mixed_b, A + B * nb, A + B * np.sign(nb) * 6 + 0.03 * (nb - np.sign(nb) * 6))
    events_b = np.array([""] * nb.size, dtype=object)
    events_b[np.argmax(mixed_b)] = "injection"
    events_b[np.argmax(mixed_b) + np.argmin(mixed_b[np.argmax(mixed_b):])] = "absorption"
    biphasic = {"n": nb, "z": np.full(nb.size, z), "torque": mb, "tension": 0.1 + 0 * nb,
                "state": np.array(["mixed" if m else ("+" if v > 0 else "-")
                                   for m, v in zip(mixed_b, nb, strict=True)], dtype=object),
                "event": events_b}
    u = np.linspace(0.0, 1.0, 200) ** 1.7  # denser near n0: the mean is not the midpoint's
    nf = n0 - (n0 - n_end) * u
    per = ((nf < 4) & (nf > -4)).astype(float)
    event = np.array([""] * nf.size, dtype=object)
    kind = np.array([""] * nf.size, dtype=object)
    first = int(np.argmax(per > 0))
    event[first], kind[first] = "injection", "bifurcation"
    if per[-1] == 0 and per.any():
        last = first + int(np.argmax(per[first:] == 0))
        event[last], kind[last] = "absorption", "continuous"
    mf = A + B * nf + 0.002 * np.sin(2 * np.pi * nf)
    fe = {"n": nf, "z": np.full(nf.size, z), "torque": mf, "tension": 0.1 + 0 * nf,
          "energy": np.cumsum(np.r_[0.0, 2 * np.pi * 0.5 * (mf[1:] + mf[:-1]) * np.diff(nf)]),
          "perversions": per, "event": event, "event_kind": kind,
          "energy_released": np.where(event == "injection", 0.5, np.nan)}
    return fe, biphasic


def test_the_plateau_at_the_same_n_is_the_biphasic_line_at_the_fe_rows(tmp_path):
    """On a linear pseudo-plateau, the biphasic torque averaged at the FE's mixed rows is
    A + B·mean(n) over those rows (interpolation of a line is exact, to round-off), which
    on this uneven grid differs from the biphasic model's own mean over |n| < 6 (A)."""
    _, case = _case(tmp_path, "a", 0.82)
    fe, biphasic = _tables(case, -case.geometry.coils)
    z = fe["z"][0]
    mixed = fe["perversions"] > 0
    got = plateau_at_same_n(fe, biphasic, z)
    assert got == pytest.approx(A + B * fe["n"][mixed].mean(), rel=1e-12)
    assert abs(got - A) > 1e-5  # the comparison is not the biphasic model's own mean
    assert math.isnan(plateau_at_same_n(fe, None, z))


def test_a_comparison_row_reads_events_plateau_and_end_loads(tmp_path):
    _, case = _case(tmp_path, "a", 0.82)
    n0 = case.geometry.coils
    fe, biphasic = _tables(case, -n0)
    tables = {"fe": fe, "rod": None, "biphasic": biphasic}
    row = comparison_row("a", case, tables, case_summary(case, tables))
    assert tuple(row) == COLUMNS
    first = int(np.argmax(fe["perversions"] > 0))
    assert row["injection_n_fe"] == pytest.approx(fe["n"][first])
    assert row["injection_kind_fe"] == "bifurcation"
    assert row["injection_released_fe"] == pytest.approx(0.5)
    assert row["absorption_kind_fe"] == "continuous"
    # the biphasic model's boundaries are where its table turns mixed (|n| < 6)
    assert row["injection_n_biphasic"] == pytest.approx(6.0, abs=0.06)
    assert row["injection_extra_unwinding_fe"] == pytest.approx(
        row["injection_n_biphasic"] - row["injection_n_fe"])
    same = A + B * fe["n"][fe["perversions"] > 0].mean()
    assert row["plateau_torque_biphasic_same_n"] == pytest.approx(same, rel=1e-12)
    assert row["plateau_fe_vs_biphasic_same_n"] == pytest.approx(
        row["plateau_torque_fe"] / same - 1, rel=1e-12)
    assert row["torque_end_fe"] == pytest.approx(fe["torque"][-1])
    assert row["torque_end_biphasic"] == pytest.approx(biphasic["torque"][-1])
    assert math.isnan(row["torque_end_rod"])  # no rod table
    assert row["fe_events"] == "absorption 1, injection 1"
    # the energy column integrates 2πM dn by the trapezoidal rule: balanced to round-off
    assert row["energy_balance_unwinding_fe"] < 1e-12


def test_a_run_that_stopped_short_has_no_end_loads(tmp_path):
    _, case = _case(tmp_path, "a", 0.82)
    fe, biphasic = _tables(case, 2.0)
    tables = {"fe": fe, "rod": None, "biphasic": biphasic}
    row = comparison_row("a", case, tables, case_summary(case, tables))
    assert row["fe_n_end"] == pytest.approx(2.0)
    assert math.isnan(row["torque_end_fe"]) and math.isnan(row["absorption_n_fe"])
    text = compare_markdown([row])
    assert f"| injection n: FE | {row['injection_n_fe']:.4f} |" in text
    assert "| absorption n: FE | – |" in text and "| M at −n0: FE / rod / biphasic" in text


def test_colours_follow_the_paper_once_each():
    assert height_colors([0.93, 0.88, 0.82]) == ["tab:blue", "tab:green", "tab:red"]
    c = height_colors([0.82, 0.82, 0.5])
    assert c[0] == "tab:red" and len(set(c)) == 3


def _write(root, name, table):
    cols = list(table)
    with open(root / "results" / name, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for i in range(len(table["n"])):
            w.writerow(["" if isinstance(table[c][i], float) and math.isnan(table[c][i])
                        else table[c][i] for c in cols])


def test_the_command_writes_the_rows_and_keeps_an_earlier_comparison(tmp_path):
    dirs = []
    for name, z, n_end in (("high", 0.93, -9.5), ("low", 0.82, 1.0)):
        root, case = _case(tmp_path, name, z)
        (root / "results").mkdir()
        fe, biphasic = _tables(case, n_end)
        _write(root, "history.csv", fe)
        _write(root, "biphasic.csv", biphasic)
        dirs.append(root)
    out = tmp_path / "cmp"
    cmd = [sys.executable, "-m", "helixfem", "compare", *map(str, dirs), "--output", str(out)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    rows = list(csv.DictReader((out / "compare.csv").open()))
    assert [r["case"] for r in rows] == ["high", "low"]
    assert rows[0]["torque_end_fe"] != "" and rows[1]["torque_end_fe"] == ""
    assert (out / "compare_loads.png").stat().st_size > 10_000
    before = (out / "compare.csv").read_text()
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert again.returncode == 2 and "--overwrite" in again.stderr
    assert "Traceback" not in again.stderr and len(again.stderr.strip().splitlines()) == 1
    assert (out / "compare.csv").read_text() == before
    assert subprocess.run([*cmd, "--overwrite"], capture_output=True,
                          timeout=120).returncode == 0


def test_a_case_without_results_is_bad_input(tmp_path):
    root, _ = _case(tmp_path, "empty", 0.82)
    proc = subprocess.run([sys.executable, "-m", "helixfem", "compare", str(root),
                           "--output", str(tmp_path / "cmp")],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "no results to compare" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "cmp").exists()


def test_the_csv_leaves_missing_figures_empty():
    row = dict.fromkeys(COLUMNS, math.nan)
    row["case"] = "x"
    lines = compare_csv([row]).splitlines()
    assert lines[0].split(",") == list(COLUMNS)
    assert lines[1] == "x" + "," * (len(COLUMNS) - 1)
