"""Where a solve's time goes: wall seconds and calls per bucket.

Buckets (wall seconds, inclusive of what they call):
    energy, gradient, tangent   FERod evaluations at levels 0/1/2 (cache hits excluded;
                                a tangent's own energy pass counts under energy too)
    factorise, back-substitute  solver.linear.DirectSolver's factorisations and solves
    eigenvalues                 shift-invert Lanczos (its solves also count as
                                back-substitutions)

A ``helixfem solve`` records its profile in results/solve.json, one per solve session
(a resumed run adds one), so that a run interrupted and resumed over several sessions
still tells where its whole time went (benchmarks/run_profile.py prints it). The cost
of the bookkeeping is two perf_counter calls per evaluation or factorisation, against
≥ 5 ms for the cheapest of them on the ci rod.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from contextlib import contextmanager

BUCKETS = ("energy", "gradient", "tangent", "factorise", "back-substitute", "eigenvalues")
_LEVELS = {0: "energy", 1: "gradient", 2: "tangent"}


class Profile:
    """Seconds and calls per bucket name."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}
        self.calls: dict[str, int] = {}

    def add(self, name: str, seconds: float, calls: int = 1) -> None:
        self.seconds[name] = self.seconds.get(name, 0.0) + float(seconds)
        self.calls[name] = self.calls.get(name, 0) + int(calls)

    @contextmanager
    def timed(self, name: str):
        t = time.perf_counter()
        try:
            yield
        finally:
            self.add(name, time.perf_counter() - t)

    def wrap(self, name: str, fn: Callable) -> Callable:
        """``fn`` timed under ``name``."""

        def timed_fn(*args, **kwargs):
            with self.timed(name):
                return fn(*args, **kwargs)

        return timed_fn

    def as_dict(self) -> dict[str, dict[str, float]]:
        """{bucket: {"seconds": s, "calls": k}}, the buckets of BUCKETS first."""
        names = [b for b in BUCKETS if b in self.seconds]
        names += sorted(set(self.seconds) - set(names))
        return {b: {"seconds": self.seconds[b], "calls": self.calls[b]} for b in names}


def merged(profiles: Iterable[dict]) -> dict[str, dict[str, float]]:
    """The sum of several :meth:`Profile.as_dict` (the sessions of one run)."""
    total = Profile()
    for p in profiles:
        for name, v in (p or {}).items():
            total.add(name, v.get("seconds", 0.0), v.get("calls", 0))
    return total.as_dict()


def profile_evaluations(model, profile: Profile) -> None:
    """Time the evaluations of ``model`` (an FERod: ``_evaluate(x, level[, blocks])``
    cached on the last x) and of the softer copies it hands to a snap (``with_bulk_modulus``)
    under energy/gradient/tangent; cache hits are not counted."""
    evaluate = model._evaluate

    def timed_evaluate(x, level, blocks=None):
        cached = model._cache_x
        hit = (cached is not None and model._cache.get("level", -1) >= level
               and (level < 2 or model._cache.get("blocks") is blocks)
               and cached.shape == x.shape and (cached == x).all())
        args = (x, level) if blocks is None else (x, level, blocks)
        if hit:
            return evaluate(*args)
        with profile.timed(_LEVELS[level]):
            return evaluate(*args)

    model._evaluate = timed_evaluate
    with_bulk_modulus = getattr(model, "with_bulk_modulus", None)
    if with_bulk_modulus is None:
        return

    def profiled_with_bulk_modulus(bulk_modulus):
        other = with_bulk_modulus(bulk_modulus)
        # a copy.copy of the model has the model's wrapper: back to its own method
        vars(other).pop("_evaluate", None)
        profile_evaluations(other, profile)
        return other

    model.with_bulk_modulus = profiled_with_bulk_modulus
