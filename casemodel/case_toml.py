"""A case written back as ``case.toml`` text: every key of every table, so that the file
alone reproduces the case whatever the defaults become (the inverse of ``load_case``)."""

from __future__ import annotations

import json
import math

from casemodel.case import Case, case_to_dict

__all__ = ["case_toml_text"]


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"cannot write {v!r} to TOML")
        return repr(v)  # shortest repr that reads back to the same float
    if isinstance(v, str):
        return json.dumps(v)  # a JSON string is a TOML basic string
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"no TOML form for {type(v).__name__}")


def case_toml_text(case: Case, header: str = "") -> str:
    """The full case as TOML text.

    Parameters
    ----------
    case : Case
        The case to write.
    header : str
        Comment lines put first (each line prefixed with ``#``).

    Returns
    -------
    str
        TOML that ``load_case`` reads back to ``case``, every key written.
    """
    lines = [f"# {h}" if h else "#" for h in header.splitlines()]
    for table, keys in case_to_dict(case).items():
        lines += ["", f"[{table}]"]
        lines += [f"{k} = {_toml_value(v)}" for k, v in keys.items()]
    return "\n".join(lines).lstrip("\n") + "\n"
