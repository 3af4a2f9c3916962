"""Which keys a resume may change (casemodel.case.resume_rows) and what changed between a
recorded case and a case now (casemodel.case_diff)."""

import dataclasses
import json

from casemodel.case import (
    Case,
    case_from_dict,
    case_to_dict,
    is_run_only,
    resume_rows,
    schema_rows,
)
from casemodel.case_diff import case_changes, format_changes

#: the keys that only change how a run proceeds; every other key changes the equilibria.
#: A change here is a decision about what --resume accepts (docs: the case file page).
RUN_ONLY = {
    "protocol.initial_step", "protocol.min_step", "protocol.max_step",
    "protocol.stretch_max_step", "protocol.start_from", "solver.max_iterations",
    "solver.linear_solver",
    "solver.threads", "solver.snap_iterations", "output.vtu_every",
    "output.checkpoint_every",
}


def recorded(case: Case) -> dict:
    """A case as run.json and the checkpoint keep it (through JSON)."""
    return json.loads(json.dumps(case_to_dict(case)))


def test_every_key_is_classified_with_a_reason():
    rows = list(resume_rows())
    assert [(t, k) for t, k, *_ in rows] == [(t, k) for t, k, *_ in schema_rows()]
    assert all(kind in ("physics", "run") and why for _, _, kind, why in rows)
    assert {f"{t}.{k}" for t, k, kind, _ in rows if kind == "run"} == RUN_ONLY
    # the snap's descent keys are physics keys, to be safe, and say so
    why = {f"{t}.{k}": w for t, k, _, w in rows}
    assert "to be safe" in why["solver.snap_seed"]
    assert "to be safe" in why["solver.snap_softest_bulk_ratio"]


def test_an_unknown_key_counts_as_physics():
    assert not is_run_only("solver", "no_such_key") and not is_run_only("nope", "threads")
    assert is_run_only("solver", "threads") and not is_run_only("material", "bulk_ratio")


def test_changes_name_each_key_with_old_and_new_value():
    old = case_from_dict({"material": {"youngs_modulus": 5}, "protocol": {"path": [[9.5, 0.5]]}})
    new = case_from_dict({"material": {"youngs_modulus": 4.0}, "solver": {"threads": 2},
                          "protocol": {"path": [[9.5, 0.6]]}})
    changes = case_changes(recorded(old), new)
    assert [(c.name, c.old, c.new, c.physics) for c in changes] == [
        ("material.youngs_modulus", 5.0, 4.0, True),
        ("protocol.path", [[9.5, 0.5]], [[9.5, 0.6]], True),
        ("solver.threads", 0, 2, False),
    ]
    assert format_changes(changes) == ("[material] youngs_modulus 5.0 → 4.0; [protocol] path "
                                       "[[9.5, 0.5]] → [[9.5, 0.6]]; [solver] threads 0 → 2")
    assert case_changes(recorded(new), new) == []  # the JSON round trip changes nothing


def test_a_record_of_an_older_or_newer_version():
    """A key the record lacks (added since) is compared with its default; a key the
    schema lacks (removed since) is left out."""
    rec = recorded(Case())
    del rec["solver"]["snap_seed"]
    rec["solver"]["gone_key"] = 1
    assert case_changes(rec, Case()) == []
    seeded = dataclasses.replace(Case(), solver=dataclasses.replace(Case().solver,
                                                                    snap_seed="none"))
    assert [c.name for c in case_changes(rec, seeded)] == ["solver.snap_seed"]
