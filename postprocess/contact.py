"""Self-contact in the report: the contact regions of the FE frames, as rows and sentences.

The geometric test (which pairs of centerline points are in contact, and the gap) is
``mesh.contact``, where the solver also uses it to write history.csv's ``contact_gap``;
this module gathers its findings over the states of a run for results/contact.csv and
the report's warnings. ``ContactPair`` and ``self_contact`` are re-exported from there.
"""

from __future__ import annotations

from mesh.contact import ContactPair, self_contact

__all__ = ["ContactPair", "contact_warnings", "format_contact", "self_contact"]


def contact_warnings(states, thickness: float, exclude: float | None = None) -> list[dict]:
    """Self-contact of each state in ``states``: an iterable of dicts with keys ``step``,
    ``n``, ``z``, ``s`` (m,) mm and ``centerline`` (m, 3) mm. Returns one dict per contact
    region found: step, n, z, s_over_L_a, s_over_L_b, distance, penetration (mm)."""
    out = []
    for st in states:
        for p in self_contact(st["centerline"], st["s"], thickness, exclude):
            out.append({"step": int(st["step"]), "n": float(st["n"]), "z": float(st["z"]),
                        "s_over_L_a": p.s_over_L[0], "s_over_L_b": p.s_over_L[1],
                        "distance": p.distance, "penetration": p.penetration})
    return out


def format_contact(warnings: list[dict], thickness: float) -> list[str]:
    """Sentences for the report: the states in contact, grouped into runs of steps."""
    if not warnings:
        return []
    steps = sorted({w["step"] for w in warnings})
    worst = max(warnings, key=lambda w: w["penetration"])
    runs, start, prev = [], steps[0], steps[0]
    for s in steps[1:]:
        if s != prev + 1:
            runs.append((start, prev))
            start = s
        prev = s
    runs.append((start, prev))
    text = ", ".join(f"{a}" if a == b else f"{a}–{b}" for a, b in runs)
    return [
        f"Self-contact (the solver has no contact): non-neighbouring centerline points closer "
        f"than d = {thickness:g} mm in {len(steps)} state{'s' if len(steps) > 1 else ''} "
        f"(step{'s' if len(steps) > 1 else ''} {text}). Deepest overlap "
        f"{worst['penetration']:.3g} mm at step {worst['step']} (n = {worst['n']:.4g}), "
        f"between s/L = {worst['s_over_L_a']:.3f} and {worst['s_over_L_b']:.3f}: "
        "those states are not physical."
    ]
