"""What changed between the case a run's results were made from and a case now: each
changed key with its old and new value, and whether it changes the equilibria (a
physics key) or only how the run proceeds (casemodel.case.resume_rows).

The recorded case is plain data as run.json and the checkpoint keep it
(casemodel.case.case_to_dict, through JSON).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass

from casemodel.case import _TABLE_CLASSES, Case, case_to_dict, is_run_only

__all__ = ["KeyChange", "case_changes", "format_changes"]


@dataclass(frozen=True)
class KeyChange:
    """One key whose value differs: ``table``, ``key``, the ``old`` and ``new`` values
    (plain data) and ``physics`` (True: it changes the equilibria)."""

    table: str
    key: str
    old: object
    new: object
    physics: bool

    @property
    def name(self) -> str:
        return f"{self.table}.{self.key}"

    def __str__(self) -> str:
        return f"[{self.table}] {self.key} {_text(self.old)} → {_text(self.new)}"


def _text(value) -> str:
    return json.dumps(value) if isinstance(value, str) else repr(value)


def _plain(data):
    # the same JSON round trip as the record went through: tuples become lists
    return json.loads(json.dumps(data))


def case_changes(recorded: dict, case: Case) -> list[KeyChange]:
    """The keys of ``case`` whose value differs from the ``recorded`` case, in schema
    order.

    A key the record lacks (added to the schema since it was written) is compared with
    its default, the behaviour the older version had built in; a recorded key this
    version does not know is left out (it no longer exists).
    """
    now = _plain(case_to_dict(case))
    out = []
    for table, cls in _TABLE_CLASSES.items():
        old_table = recorded.get(table) if isinstance(recorded.get(table), dict) else {}
        defaults = _plain(case_to_dict(Case()))[table]
        for f in dataclasses.fields(cls):
            new = now[table][f.name]
            old = old_table.get(f.name, defaults[f.name])
            if old != new:
                out.append(KeyChange(table, f.name, old, new,
                                     not is_run_only(table, f.name)))
    return out


def format_changes(changes: list[KeyChange]) -> str:
    """The changes on one line, separated by semicolons."""
    return "; ".join(str(c) for c in changes)
