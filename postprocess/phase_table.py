"""The table of the phase diagram: n/n0 at injection and absorption per height, per model.

From the rows of one or more sweeps' sweep.csv (dicts; values as numbers or as the
strings of the CSV) whose variants are horizontal trajectories (``unwind_z_over_L``, see
postprocess.phase_points), :func:`phase_table` makes one row per height with, for the
3D FE (fe), the Kirchhoff rod (rod) and the biphasic model (biphasic):

    injection_{model}, absorption_{model}     n/n0 of the event (NaN: not reached or not run)
    injection_offset_{fe,rod}, absorption_offset_{fe,rod}
                                              the finite rod's n/n0 minus the biphasic one
    injection_contact_{model}, absorption_contact_{model}
                                              that state is in self-contact (True/False)
    contact_states_{model}                    states of the run in self-contact
    contact_from_{model}, contact_to_{model}  their n/n0 range at that height
    events_{model}                            the events at that height and their counts
    plateau_{fe,rod}, plateau_biphasic_same_n_{fe,rod}, eq6   mean plateau M (N·mm)
    stopped                                   the variants at that height that failed,
                                              with their error (their points are what
                                              they reached before stopping)
    stopped_at_{fe,rod}                       n/n0 of the last state of a failed run

Heights closer than HEIGHT_TOL are one height; a model's value is taken from the first row
that has it (the sweeps in the order given). :func:`table_csv` and :func:`table_markdown`
write it; a state in self-contact is marked with CONTACT_MARK in the markdown.
"""

from __future__ import annotations

import csv
import io
import math

from .tables import cell_float

__all__ = ["CONTACT_MARK", "contact_lines", "phase_table", "table_csv", "table_markdown"]

MODELS = ("fe", "rod", "biphasic")
FINITE = ("fe", "rod")
EVENTS = ("injection", "absorption")
#: heights closer than this (z/L) are one row: sweep values are written to 12 digits
HEIGHT_TOL = 1e-6
CONTACT_MARK = "†"


def _flag(v) -> bool:
    if isinstance(v, str):
        return v.strip().lower() in ("true", "1")
    return bool(v) and not (isinstance(v, float) and math.isnan(v))


def columns() -> list[str]:
    cols = ["z_over_L"]
    for ev in EVENTS:
        cols += [f"{ev}_{m}" for m in MODELS] + [f"{ev}_offset_{m}" for m in FINITE]
    cols += [f"{ev}_contact_{m}" for ev in EVENTS for m in MODELS]
    cols += [f"contact_states_{m}" for m in MODELS]
    cols += [f"contact_{e}_{m}" for m in MODELS for e in ("from", "to")]
    cols += [f"events_{m}" for m in MODELS]
    cols += [f"plateau_{m}" for m in FINITE] + [f"plateau_biphasic_same_n_{m}" for m in FINITE]
    return [*cols, "eq6", "stopped", *[f"stopped_at_{m}" for m in FINITE]]


def phase_table(rows: list[dict]) -> list[dict]:
    """One row per height (ascending z/L) of the horizontal rows among ``rows``."""
    heights: list[float] = []
    groups: list[list[dict]] = []
    for r in rows:
        z = cell_float(r.get("unwind_z_over_L"))
        if not math.isfinite(z):
            continue
        for k, h in enumerate(heights):
            if abs(h - z) <= HEIGHT_TOL:
                groups[k].append(r)
                break
        else:
            heights.append(z)
            groups.append([r])
    out = []
    for z, group in sorted(zip(heights, groups, strict=True), key=lambda t: t[0]):
        def first(key, group=group):
            for r in group:
                v = cell_float(r.get(key))
                if math.isfinite(v):
                    return v
            return math.nan

        def model_rows(model, group=group):
            return [r for r in group if math.isfinite(cell_float(r.get(f"{model}_rows")))]

        row: dict = {"z_over_L": z}
        for ev in EVENTS:
            for m in MODELS:
                row[f"{ev}_{m}"] = first(f"{m}_{ev}_n_over_n0")
            for m in FINITE:
                row[f"{ev}_offset_{m}"] = row[f"{ev}_{m}"] - row[f"{ev}_biphasic"]
        for ev in EVENTS:
            for m in MODELS:
                row[f"{ev}_contact_{m}"] = any(_flag(r.get(f"{m}_{ev}_contact"))
                                               for r in model_rows(m))
        for m in MODELS:
            counts = [cell_float(r.get(f"{m}_contact_states")) for r in model_rows(m)]
            counts = [c for c in counts if math.isfinite(c)]
            row[f"contact_states_{m}"] = int(max(counts)) if counts else math.nan
        for m in MODELS:
            row[f"events_{m}"] = next((str(r[f"{m}_events"]) for r in model_rows(m)
                                       if r.get(f"{m}_events")), "")
            row[f"contact_from_{m}"] = first(f"{m}_contact_n_over_n0_min")
            row[f"contact_to_{m}"] = first(f"{m}_contact_n_over_n0_max")
        for m in FINITE:
            row[f"plateau_{m}"] = first(f"{m}_plateau_torque_mean")
            row[f"plateau_biphasic_same_n_{m}"] = first(f"{m}_plateau_biphasic_same_n")
        row["eq6"] = first("eq6_plateau_torque")
        for m in FINITE:  # where a failed run of that model stopped, n/n0
            ends = [cell_float(r.get(f"{m}_n_end_over_n0")) for r in model_rows(m)
                    if r.get("status") == "failed"]
            row[f"stopped_at_{m}"] = next((e for e in ends if math.isfinite(e)), math.nan)
        row["stopped"] = "; ".join(f"{r.get('variant', '?')}: {stop_reason(r.get('error'))}"
                                   for r in group if r.get("status") == "failed")
        out.append(row)
    return out


def stop_reason(error) -> str:
    """The part of a failed variant's error that says why it stopped: the reason a snap
    found no stable state when the follower gives one (solver.snaps.snap_failure, at the
    end of its long message), else the message's first 160 characters."""
    from solver.snaps import SNAP_FAILED

    text = str(error or "")
    if SNAP_FAILED in text:
        return text[text.index(SNAP_FAILED):]
    return text[:160]


def _text(v, digits: int = 4) -> str:
    if isinstance(v, str):
        return v
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    v = cell_float(v)
    return "" if math.isnan(v) else f"{v:.{digits}g}"


def table_csv(table: list[dict]) -> str:
    """The table as CSV text, every column of the module doc."""
    cols = columns()
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in table:
        w.writerow([_text(r.get(c), 8) for c in cols])
    return buf.getvalue()


def contact_lines(table: list[dict]) -> list[str]:
    """One warning sentence per height and model with states in self-contact."""
    out = []
    names = {"fe": "3D FE", "rod": "Kirchhoff rod", "biphasic": "biphasic model"}
    for r in table:
        for m in MODELS:
            k = cell_float(r.get(f"contact_states_{m}"))
            if math.isfinite(k) and k > 0:
                at = [ev for ev in EVENTS if r.get(f"{ev}_contact_{m}")]
                where = f", including its {' and '.join(at)} state" if at else ""
                out.append(f"z/L = {r['z_over_L']:.4g}: the {names[m]} has {int(k)} "
                           f"state(s) in self-contact{where}; the models have no contact, "
                           "so those states are not physical")
    return out


def table_markdown(table: list[dict], title: str = "") -> str:
    """The table as markdown: n/n0 per height and model, the offsets, the plateaus; a
    state in self-contact marked CONTACT_MARK, with the warnings below."""
    head = ["z/L", "inj. FE", "inj. rod", "inj. biphasic", "offset FE", "offset rod",
            "abs. FE", "abs. rod", "abs. biphasic", "offset FE", "offset rod",
            "plateau FE", "plateau rod", "biphasic at rod's n", "eq. (6)"]
    lines = [f"# {title}", ""] if title else []
    lines += ["n/n0 at injection and absorption; offset = finite rod minus biphasic (n/n0); "
              "plateau M in N·mm (the mean over a model's mixed states; the biphasic model "
              f"at the rod's n; eq. (6)). {CONTACT_MARK}: that state is in self-contact.", "",
              "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in table:
        cells = [f"{r['z_over_L']:.4g}"]
        for ev in EVENTS:
            for m in MODELS:
                mark = CONTACT_MARK if r.get(f"{ev}_contact_{m}") else ""
                cells.append(_text(r.get(f"{ev}_{m}")) + mark)
            cells += [_text(r.get(f"{ev}_offset_{m}"), 3) for m in FINITE]
        cells += [_text(r.get(k)) for k in ("plateau_fe", "plateau_rod",
                                            "plateau_biphasic_same_n_rod", "eq6")]
        lines.append("| " + " | ".join(cells) + " |")
    stopped = [f"z/L = {r['z_over_L']:.4g}: {r['stopped']}" for r in table if r.get("stopped")]
    if stopped:
        lines += ["", "Stopped before the end of the path:", ""] + [f"- {t}" for t in stopped]
    warn = contact_lines(table)
    if warn:
        lines += ["", "Self-contact:", ""] + [f"- {w}" for w in warn]
    return "\n".join(lines) + "\n"
