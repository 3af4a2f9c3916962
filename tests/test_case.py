"""The case model: defaults, derived quantities, and one clear error per bad input."""

import math

import pytest

from casemodel.case import (
    CaseError,
    case_from_dict,
    case_hash,
    case_to_dict,
    default_case,
    load_case,
)


def test_defaults_are_the_papers_rod():
    g = default_case().geometry
    assert (g.radius, g.pitch, g.thickness, g.coils) == (3.9, 4.7, 1.7, 9.5)
    # docs/outputs.md: z0/L ≈ 0.19 for the paper's rod (the paper rounds to 0.2)
    assert g.z0 / g.length == pytest.approx(0.1884, abs=1e-4)
    # z0/L = τ0 / sqrt(κ0² + τ0²) (paper, after eq. 6)
    assert g.z0 / g.length == pytest.approx(g.tau0 / math.hypot(g.kappa0, g.tau0), rel=1e-14)
    m = default_case().material
    assert m.shear_modulus == pytest.approx(5.0 / 3.0)


def test_default_protocol_is_stretch_then_unwind():
    case = default_case()
    pts = case.protocol.waypoints(case.geometry)
    assert pts[0] == (9.5, pytest.approx(case.geometry.z0 / case.geometry.length))
    assert pts[1:] == [(9.5, 0.82), (-9.5, 0.82)]


def test_explicit_path_and_round_trip():
    raw = {"protocol": {"path": [[9.5, 0.5], [0, 0.5]]}, "geometry": {"coils": 9.5}}
    case = case_from_dict(raw)
    assert case.protocol.waypoints(case.geometry)[1:] == [(9.5, 0.5), (0.0, 0.5)]
    again = case_from_dict(case_to_dict(case))
    assert again == case and case_hash(again) == case_hash(case)
    assert case_hash(case) != case_hash(default_case())


def test_left_handed_and_straight():
    left = case_from_dict({"geometry": {"coils": -9.5}})
    assert left.geometry.chirality == -1 and left.geometry.length > 0
    straight = case_from_dict({"geometry": {"radius": 0.0}, "protocol": {"z_over_L": 1.1}})
    assert straight.geometry.length == pytest.approx(9.5 * 4.7)
    assert straight.geometry.kappa0 == 0


BAD = [
    # (raw case, words the message must contain)
    ({"geometry": {"radiuss": 3}}, ["radiuss", "did you mean 'radius'"]),
    ({"geometri": {}}, ["[geometri]", "did you mean 'geometry'"]),
    ({"geometry": 3}, ["geometry", "table"]),
    ({"geometry": {"radius": "3.9"}}, ["[geometry] radius", "expected a number"]),
    ({"mesh": {"order": 2.0}}, ["[mesh] order", "expected an integer"]),
    ({"mesh": {"order": 3}}, ["[mesh] order", "1 or 2"]),
    ({"solver": {"stability": 1}}, ["[solver] stability", "true or false"]),
    ({"solver": {"linear_solver": "mumps"}}, ["[solver] linear_solver", "superlu"]),
    ({"material": {"youngs_modulus": 0}}, ["youngs_modulus", "> 0"]),
    ({"material": {"youngs_modulus": -5}}, ["youngs_modulus", "> 0"]),
    ({"material": {"poisson_ratio": 0.6}}, ["poisson_ratio", "(-1, 0.5]"]),
    ({"material": {"poisson_ratio": -1}}, ["poisson_ratio", "(-1, 0.5]"]),
    ({"geometry": {"thickness": 0}}, ["thickness", "> 0"]),
    ({"geometry": {"coils": 0}}, ["coils", "non-zero"]),
    ({"geometry": {"radius": -1}}, ["radius", ">= 0"]),
    ({"geometry": {"thickness": 7.8}}, ["thickness", "2·radius"]),
    ({"geometry": {"thickness": 3.0, "pitch": 2.9}}, ["adjacent coils", "thickness"]),
    ({"protocol": {"z_over_L": 1.0}}, ["z_over_L", "0 < z/L < 1"]),
    ({"protocol": {"z_over_L": -0.2}}, ["z_over_L", "> 0"]),
    ({"protocol": {"path": [[9.5, 0.0]]}}, ["path[0]", "0 < z/L < 1"]),
    ({"protocol": {"path": [[9.5, 0.5], [0, 1.2]]}}, ["path[1]", "0 < z/L < 1"]),
    ({"protocol": {"path": [[9.5]]}}, ["path[0]", "[n, z_over_L]"]),
    ({"protocol": {"path": [["a", 0.5]]}}, ["path[0]", "two numbers"]),
    ({"protocol": {"path": 0.5}}, ["[protocol] path", "list"]),
    ({"protocol": {"min_step": 0.1}}, ["min_step <= initial_step"]),
    ({"protocol": {"stretch_max_step": 1e-7}}, ["stretch_max_step must be 0 or >= min_step"]),
    ({"geometry": {"radius": float("nan")}}, ["radius", "finite"]),
]


@pytest.mark.parametrize("raw,words", BAD, ids=[str(b[0]) for b in BAD])
def test_bad_input_names_key_and_allowed(raw, words):
    with pytest.raises(CaseError) as info:
        case_from_dict(raw)
    msg = str(info.value)
    assert "\n" not in msg
    for w in words:
        assert w in msg, msg


def test_broken_toml_and_missing_file(tmp_path):
    (tmp_path / "case.toml").write_text("[geometry\nradius = 3\n")
    with pytest.raises(CaseError, match="not valid TOML"):
        load_case(tmp_path)
    with pytest.raises(CaseError, match="no case.toml"):
        load_case(tmp_path / "nowhere")


def test_paper_cases_load():
    from pathlib import Path

    root = Path(__file__).resolve().parents[1] / "cases"
    heights = {"fig2-z093": 0.93, "fig2-z088": 0.88, "fig2-z082": 0.82, "fig3": 0.82}
    for name, zl in heights.items():
        case = load_case(root / name)
        assert case.geometry == default_case().geometry
        assert case.protocol.waypoints(case.geometry)[-1] == (-9.5, zl)
    ci = load_case(root / "ci")
    assert 2 <= ci.geometry.coils <= 3
