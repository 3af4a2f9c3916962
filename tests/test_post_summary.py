"""Comparison quantities (postprocess/summary.py) on tables whose answers are known."""

import math

import numpy as np
import pytest

from casemodel.case import default_case
from postprocess.summary import (
    case_summary,
    energy_balance,
    eq6_plateau_torque,
    model_summary,
    traction_check,
)


def _unwinding_table(with_jumps: bool):
    """n from 9.5 to −9.5 at z = 100; M = 0.1 n outside the mixed state, a flat −0.05 on
    it (n in [5, −6]); snaps at n = 5 (injection) and −6 (absorption)."""
    n = np.linspace(9.5, -9.5, 191)
    mixed = (n <= 5.0 + 1e-9) & (n >= -6.0 - 1e-9)
    torque = np.where(mixed, -0.05, 0.1 * n)
    if not with_jumps:
        torque = np.where(mixed, -0.05, torque)
    event = np.array([""] * n.size, dtype=object)
    i_inj = int(np.argmin(np.abs(n - 5.0)))
    i_abs = int(np.flatnonzero(n < -6.0 - 1e-9)[0])  # first row after the mixed state
    event[i_inj], event[i_abs] = "injection", "absorption"
    return {
        "n": n, "z": np.full(n.size, 100.0), "torque": torque, "tension": 0.2 + 0.01 * n,
        "state": np.where(mixed, "mixed", "+"), "event": event,
    }, i_inj, i_abs


def test_model_summary_recovers_plateau_snaps_and_n0_values():
    t, i_inj, i_abs = _unwinding_table(True)
    s = model_summary(t, 100.0, 9.5)
    assert s["plateau_torque_mean"] == pytest.approx(-0.05, abs=1e-15)
    assert s["torque_at_n0"] == pytest.approx(-0.05, abs=1e-15)
    assert s["tension_at_n0"] == pytest.approx(0.2, abs=1e-12)
    assert s["injection"]["n"] == pytest.approx(t["n"][i_inj])
    assert s["injection"]["n_over_n0"] == pytest.approx(t["n"][i_inj] / 9.5)
    # jump = M after − M before, the row before being outside the mixed state
    assert s["injection"]["torque_jump"] == pytest.approx(-0.05 - 0.1 * t["n"][i_inj - 1])
    assert s["absorption"]["torque_jump"] == pytest.approx(0.1 * t["n"][i_abs] + 0.05)
    # the biphasic convention: loads continuous at the boundaries, the jump is 0
    c = model_summary(t, 100.0, 9.5, continuous=True)
    assert c["injection"]["torque_jump"] == 0.0


def test_rows_of_other_heights_and_missing_models_are_left_out():
    t, _, _ = _unwinding_table(True)
    stretch = {k: np.concatenate([v[:1], v]) for k, v in t.items()}
    stretch["z"][0] = 20.0  # a stretch-stage row: not part of the unwinding
    stretch["torque"][0] = 1e6
    assert model_summary(stretch, 100.0, 9.5)["rows"] == t["n"].size
    assert model_summary(None, 100.0, 9.5) is None
    assert model_summary(t, 50.0, 9.5) is None


def test_fe_mixed_state_is_the_rows_with_a_perversion():
    t, _, _ = _unwinding_table(True)
    fe = {k: v for k, v in t.items() if k != "state"}
    fe["perversions"] = (t["state"] == "mixed").astype(float)
    assert model_summary(fe, 100.0, 9.5)["plateau_torque_mean"] == pytest.approx(-0.05)


def test_eq6_matches_the_biphasic_module():
    # two independent codings of the paper's eq. (6)
    from kirchhoff.biphasic import BiphasicRod, plateau_torque_eq6

    case = default_case()
    z = 0.82 * case.geometry.length
    ours = eq6_plateau_torque(case.geometry, case.material, z)
    theirs = float(plateau_torque_eq6(BiphasicRod.from_case(case), z))
    assert ours == pytest.approx(theirs, rel=1e-12)
    assert ours < 0  # the paper: the plateau torque is negative for n0 > 0
    summary = case_summary(case, {})
    assert summary["models"]["eq6"]["plateau_torque_mean"] == pytest.approx(ours)
    assert summary["models"]["fe"] is None


def test_traction_check_is_relative_to_the_largest_load():
    h = {"n": np.arange(4.0), "z": np.ones(4), "torque": np.array([0.0, 1.0, -2.0, 0.5]),
         "torque_traction": np.array([0.01, 1.0, -2.04, 0.5]),
         "tension": np.ones(4), "tension_traction": np.ones(4) * 1.001}
    c = traction_check(h)
    assert c["torque"]["max_relative_difference"] == pytest.approx(0.02)
    assert c["tension"]["max_relative_difference"] == pytest.approx(0.001)
    assert traction_check({"n": np.arange(2.0), "torque": np.ones(2)}) is None
    assert math.isfinite(c["torque"]["median_relative_difference"])


def test_an_empty_event_column_reads_as_text_not_nan(tmp_path):
    """A run without snaps leaves the event column empty: it must read as '' (no event),
    not as NaN, which is truthy and made every state a snap in the plots."""
    from postprocess.tables import read_table

    f = tmp_path / "history.csv"
    f.write_text("step,n,torque,event\n0,9.5,0.0,\n1,9.4,0.01,\n")
    table = read_table(f)
    assert [bool(e) for e in table["event"]] == [False, False]
    assert table["torque"].dtype == float


def test_torque_oscillation_recovers_period_and_amplitude_from_unequal_steps():
    """M = trend + 0.003 sin(2π n / 1.0 + 0.4) + noise on unequal, shuffled-spacing n:
    the fit must find the period to 0.5 % and the amplitude to 3 % (the noise, 2e-4
    N·mm rms against 3e-3, bounds what any estimator can do with 150 rows)."""
    from postprocess.summary import torque_oscillation

    rng = np.random.default_rng(3)
    n = np.sort(rng.uniform(-4.0, 4.0, 150))[::-1]
    m = -0.05 + 0.001 * n + 0.003 * np.sin(2 * np.pi * n + 0.4) + 2e-4 * rng.standard_normal(n.size)
    osc = torque_oscillation(n, m)
    assert osc["period"] == pytest.approx(1.0, rel=5e-3)
    assert osc["amplitude"] == pytest.approx(0.003, rel=3e-2)
    assert osc["explained"] > 0.9
    # a pure trend has no oscillation to speak of; too short a span gives None
    flat = torque_oscillation(n, -0.05 + 0.001 * n + 2e-4 * rng.standard_normal(n.size))
    assert flat["amplitude"] < 1e-4 and flat["explained"] < 0.2
    assert torque_oscillation(n[:5], m[:5]) is None
    assert torque_oscillation(np.linspace(0, 0.4, 20), np.zeros(20)) is None


def test_perversion_travel_measures_backtracking():
    from postprocess.summary import perversion_travel

    forward = perversion_travel(np.array([np.nan, 0.95, 0.8, 0.6, 0.3, 0.05]))
    assert forward == {"start": 0.95, "end": 0.05, "backtrack": 0.0, "rows": 5}
    back = perversion_travel(np.array([0.1, 0.3, 0.25, 0.5, 0.9]))
    assert back["backtrack"] == pytest.approx(0.05)
    assert perversion_travel(np.array([np.nan, 0.4])) is None


def test_model_summary_counts_events_and_measures_the_plateau():
    t, i_inj, i_abs = _unwinding_table(True)
    mixed = t["state"] == "mixed"
    t["torque"] = np.where(mixed, -0.05 + 0.002 * np.cos(2 * np.pi * t["n"]), t["torque"])
    t["perversion"] = np.where(mixed, (t["n"] + 6.0) / 11.0, np.nan)  # 1 → 0 as n falls
    s = model_summary(t, 100.0, 9.5)
    assert s["events"] == {"absorption": 1, "injection": 1}
    assert s["oscillation"]["period"] == pytest.approx(1.0, rel=1e-3)
    assert s["oscillation"]["amplitude"] == pytest.approx(0.002, rel=1e-2)
    assert s["perversion_travel"]["backtrack"] == 0.0
    assert s["perversion_travel"]["start"] == pytest.approx(1.0, abs=1e-9)


def _path_table(torque_factor: float = 1.0):
    """A stretch at n = 3 then an unwinding to −3, of E(n, z) = a(n − 1)² + b z² + c n z
    with M = (1/2π) ∂E/∂n, T = ∂E/∂z exactly (times ``torque_factor``), and one snap at
    n = 0 that drops E by 0.5 N·mm (the row there is the state after it)."""
    a, b, c = 0.3, 1e-3, 2e-3
    z = np.concatenate([np.linspace(100.0, 150.0, 21), np.full(60, 150.0)])
    n = np.concatenate([np.full(21, 3.0), np.linspace(3.0, -3.0, 61)[1:]])
    e = a * (n - 1) ** 2 + b * z**2 + c * n * z
    torque = torque_factor * (2 * a * (n - 1) + c * z) / (2 * np.pi)
    tension = 2 * b * z + c * n
    snap = int(np.argmin(np.abs(n)))
    e[snap:] -= 0.5
    event = np.array([""] * n.size, dtype=object)
    kind = np.array([""] * n.size, dtype=object)
    event[snap], kind[snap] = "injection", "fold"
    event[snap + 10], kind[snap + 10] = "absorption", "continuous"  # no snap: no cut
    return {"n": n, "z": z, "torque": torque, "tension": tension, "energy": e,
            "event": event, "event_kind": kind}


def test_energy_balance_between_snaps_is_the_trapezoidal_rules_error():
    """E is quadratic in (n, z) and M, T linear along each straight segment, so the
    trapezoidal work is exact: the balance closes to round-off (1e-12 of the work) in
    the two stretches the snap separates, the continuous event cuts nothing, and the
    0.5 N·mm the snap releases is not counted. A torque 1 % too large (loads that are
    not the energy's derivatives) shows up as ~1 % of the work."""
    exact = energy_balance(_path_table())
    assert exact["stretches"] == 2
    assert exact["max_error"] <= 1e-12 * exact["total_work"]
    wrong = energy_balance(_path_table(torque_factor=1.01))
    assert 2e-3 < wrong["relative"] < 1e-2 + 1e-3


def test_a_perversion_flickering_at_the_counts_threshold_is_one_absorption():
    """fig2-z093's rows on the default mesh: a continuous absorption, injection and
    absorption within 0.016 turn (the perversion one coil from the clamp, counted or
    not). The summary settles on one absorption, at the last of them, and says one pair
    was dropped; the same three events 0.1 turn apart (twice the window) are three."""
    t, i_inj, i_abs = _unwinding_table(True)
    t["event_kind"] = np.array(["bifurcation" if i == i_inj else
                                ("continuous" if e else "") for i, e in enumerate(t["event"])],
                               dtype=object)
    for flicker in (True, False):
        u = {k: v.copy() for k, v in t.items()}
        rows = [i_abs, i_abs + 1, i_abs + 2]
        if flicker:  # the three states 0.008 turn apart, as in the run
            u["n"][rows] = u["n"][i_abs] - np.array([0.0, 0.008, 0.016])
        u["event"][rows[1]], u["event_kind"][rows[1]] = "injection", "continuous"
        u["event"][rows[2]], u["event_kind"][rows[2]] = "absorption", "continuous"
        s = model_summary(u, 100.0, 9.5)
        if flicker:
            assert s["events"] == {"absorption": 1, "injection": 1}
            assert s["flickers"] == 1
            assert s["absorption"]["n"] == pytest.approx(u["n"][rows[2]])
        else:
            assert s["events"] == {"absorption": 2, "injection": 2}
            assert s["flickers"] == 0
            assert s["absorption"]["n"] == pytest.approx(u["n"][rows[0]])
        assert s["injection"]["n"] == pytest.approx(u["n"][i_inj])
