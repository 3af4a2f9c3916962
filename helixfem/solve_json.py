"""results/solve.json: what a solve did, session by session (a resumed run adds one).

A session still marked 'running' is written at every checkpoint and snap save, so that
a process killed without a word (SIGKILL, a lost machine) leaves its figures up to
there; the next resume labels it 'killed' and recounts it from the kept history.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

from solver.output import atomic_write_text
from solver.profile import Profile, merged

__all__ = ["SolveReport", "close_killed_session", "solve_sessions", "write_solve_json"]


@dataclass
class SolveReport:
    """What a solve did, for run.json and the closing message."""

    steps: int = 0
    iterations: int = 0
    events: list = field(default_factory=list)
    completed: bool = False
    stopped: str = ""  # '', 'interrupted', the PathError; 'running' in solve.json mid-run
    wall_time: float = 0.0
    resumed_from: int | None = None
    time: dict = field(default_factory=dict)  # solver.profile buckets
    # the run-only keys changed since the session before: {"table.key": [old, new]}
    case_changes: dict = field(default_factory=dict)
    # the states taken from another run ([protocol] start_from, helixfem.branch):
    # {"case": its directory, "step", "rows", "frames"}; empty when none were
    started_from: dict = field(default_factory=dict)


def solve_sessions(path: Path) -> list[dict]:
    """The solve sessions recorded in an earlier solve.json (one written before sessions
    were kept is one session); none when there is no readable file."""
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return []
    return list(data["sessions"]) if "sessions" in data else [data]


def close_killed_session(sessions: list[dict], kept: list[dict]) -> list[dict]:
    """The earlier sessions with a killed one closed: a session still 'running' in
    solve.json ended without a word (SIGKILL, a lost machine). It is labelled 'killed';
    its steps and iterations are recounted from the history rows the resume keeps (those
    after the step it started from, up to the checkpoint), so that the run's totals
    count every kept state once. Its wall time and profile are those of its last
    checkpoint."""
    if not sessions or sessions[-1].get("stopped") != "running":
        return sessions
    last = dict(sessions[-1])
    after = last.get("resumed_from")
    after = -1 if after is None else int(after)
    mine = [r for r in kept if int(r["step"]) > after]
    last_step = int(mine[-1]["step"]) if mine else after
    last.update(stopped="killed", steps=len(mine),
                iterations=sum(int(r["iterations"] or 0) for r in mine),
                events=[e for e in last.get("events", []) if int(e["step"]) <= last_step])
    return [*sessions[:-1], last]


def write_solve_json(results: Path, report: SolveReport, profile: Profile,
                     earlier: list[dict]) -> Path:
    """``results``/solve.json: the whole run's statistics and events — the sums over its
    solve sessions (a resumed run adds one; none is overwritten) — and each session's
    own under "sessions", with its profile (solver.profile). run.json gathers them.
    ``steps`` counts each converged state once while checkpoint_every = 1 (a resume
    restarts after the last checkpoint)."""
    report.time = profile.as_dict()
    sessions = [*earlier, dict(report.__dict__)]
    total = dict(report.__dict__)
    total.update(
        steps=sum(int(s.get("steps", 0)) for s in sessions),
        iterations=sum(int(s.get("iterations", 0)) for s in sessions),
        events=[e for s in sessions for e in s.get("events", [])],
        wall_time=sum(float(s.get("wall_time", 0.0)) for s in sessions),
        resumed_from=sessions[0].get("resumed_from"),
        started_from=sessions[0].get("started_from", {}),
        time=merged(s.get("time") for s in sessions),
        sessions=sessions,
    )
    total.pop("case_changes")  # each session's own
    path = Path(results) / "solve.json"
    atomic_write_text(path, json.dumps(total, indent=1, default=float) + "\n")
    return path
