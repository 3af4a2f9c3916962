"""run.json as the record of the case each stage's results were made from
(helixfem.provenance): each entry keeps its case, an older version's entries get the
case they were made from when a new stage is recorded, and a damaged run.json stops
the stage instead of being replaced."""

import dataclasses
import json

import pytest

from casemodel.case import Case, CaseError, case_to_dict
from helixfem.provenance import read_run_json, record_stage, stage_case


def with_modulus(e: float) -> Case:
    return dataclasses.replace(Case(), material=dataclasses.replace(Case().material,
                                                                    youngs_modulus=e))


def test_each_stage_keeps_the_case_it_ran_with(tmp_path):
    run = tmp_path / "run.json"
    record_stage(run, with_modulus(5.0), "solve", {"steps": 3})
    record_stage(run, with_modulus(4.0), "kirchhoff", {})
    data = read_run_json(run)
    assert stage_case(data, "solve")["material"]["youngs_modulus"] == 5.0
    assert stage_case(data, "kirchhoff")["material"]["youngs_modulus"] == 4.0
    assert stage_case(data, "post") is None  # no record, nothing to compare


def test_an_older_run_json_keeps_its_case_for_its_stages(tmp_path):
    """Entries written before they held their case: the run's case (the top level) is
    theirs, and stays theirs when a new stage records another."""
    run = tmp_path / "run.json"
    run.write_text(json.dumps({"case": case_to_dict(with_modulus(5.0)),
                               "stages": {"solve": {"steps": 3}}}))
    assert stage_case(read_run_json(run), "solve")["material"]["youngs_modulus"] == 5.0
    record_stage(run, with_modulus(4.0), "mesh", {})
    assert stage_case(read_run_json(run), "solve")["material"]["youngs_modulus"] == 5.0


@pytest.mark.parametrize("text", ['{"stages": {"solve"', "[1, 2]", "\udcff"],
                         ids=["cut", "not an object", "not UTF-8"])
def test_a_damaged_run_json_stops_the_stage(tmp_path, text):
    run = tmp_path / "run.json"
    run.write_bytes(text.encode("utf-8", errors="surrogateescape"))
    with pytest.raises(CaseError, match="run.json") as info:
        record_stage(run, Case(), "post", {})
    assert "\n" not in str(info.value) and "restore it" in str(info.value)
    assert run.read_bytes() == text.encode("utf-8", errors="surrogateescape")
