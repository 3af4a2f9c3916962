"""The path follower's snaps: past a critical point, the descent to a stable state at the
step's end (:func:`_snap`; from a seed, :func:`_from_seed`), whether it released energy
at all (:func:`_no_jump`), and where a long descent keeps its progress
(:class:`DescentStore`)."""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np

from solver.nonlinear import NewtonResult, set_clamps
from solver.path_controls import PathControls
from solver.stability import descend_from_seed, snap_to_stable
from solver.step_control import _State

__all__ = ["DescentStore"]


class DescentStore:
    """Where a snap's energy descent keeps its progress (the interface; helixfem.descent_file has
    the file-backed one). ``save(step, n, z, x, energy)`` receives every accepted iterate
    of the descent that leaves the stable state number ``step`` at (n, z), and its energy
    (N·mm) — an implementation decides how often to write; ``load(step, n, z, n_dofs)``
    returns the iterate saved for that snap or None; ``clear()`` forgets it once the snap
    is over; ``note(label, energy)`` hears of a descent iterate that is not saved (a
    softer stage's, labelled by it: solver.stability._descend), for progress only;
    ``save_stage(step, n, z, it)`` / ``load_stage(...)`` keep a softer stage's iterate
    (solver.stability.StageIterate) so that a chain resumes inside its stage. The
    latest of the two kinds is the snap's progress. The in-memory default below serves
    the tests."""

    def __init__(self) -> None:
        self._saved: tuple[int, float, float, np.ndarray] | None = None
        self._stage = None

    def save(self, step: int, n: float, z: float, x: np.ndarray,
             energy: float = math.nan) -> None:
        self._saved = (int(step), float(n), float(z), np.array(x, dtype=float, copy=True))
        self._stage = None

    def load(self, step: int, n: float, z: float, n_dofs: int) -> np.ndarray | None:
        if self._saved is None:
            return None
        s, n_s, z_s, x = self._saved
        return x.copy() if _same_snap(s, n_s, z_s, step, n, z) and x.shape == (n_dofs,) \
            else None

    def clear(self) -> None:
        self._saved = None
        self._stage = None

    def note(self, label: str, energy: float = math.nan) -> None:
        pass

    # a softer stage's iterate (solver.stability.StageIterate): the latest progress of
    # a snap is either it or a saved iterate, whichever came last
    def save_stage(self, step: int, n: float, z: float, it) -> None:
        self._saved = None
        self._stage = (int(step), float(n), float(z),
                       replace(it, x=np.array(it.x, dtype=float), y=np.array(it.y, dtype=float)))

    def load_stage(self, step: int, n: float, z: float, n_dofs: int):
        if self._stage is None or self._saved is not None:
            return None
        s, n_s, z_s, it = self._stage
        return it if _same_snap(s, n_s, z_s, step, n, z) and it.x.shape == (n_dofs,) \
            else None


def _same_snap(step_saved, n_saved, z_saved, step, n, z) -> bool:
    """Does progress saved for the snap after state ``step_saved`` at (n, z) belong to
    this one? The resumed follower re-locates the critical point from the same stable
    state: the same bracket to round-off, but any (n, z) within it is accepted (1e-3
    turn/mm)."""
    return step_saved == step and abs(n_saved - n) <= 1e-3 and abs(z_saved - z) <= 1e-3


def _no_jump(info: dict, controls: PathControls) -> bool:
    """A descent that kept the number of perversions and released no more energy than
    can be told from zero did not snap. That is release_tolerance of the energy (1e-9
    by default: round-off of the energies and of the work is ~1e-12 of them) plus the
    uncertainty of the trapezoidal work over the bracket, half the difference of its
    left and right rules, ½|Δg_c·Δx_c| (``work_uncertainty``). Why the second term:
    approaching a fold M(n) bends like √(n_f − n), the trapezoid's error grows, and on
    the 3D fig3 rod past the absorption (E = 10.66 N·mm, steps of 6e-4 turn) every
    descent that found the same branch again 'released' 1.1–1.3e-8 N·mm, just above
    1e-9·E, against an uncertainty of ~7e-8: eight such 'snaps' were recorded. A real
    snap releases a finite energy while the uncertainty vanishes with the located
    bracket (the truss's fold of tests/test_path.py: below 1 % of its release)."""
    scale = max(abs(info["energy_before"]), abs(info["energy_after"]), abs(info["work"]))
    limit = controls.release_tolerance * scale + info.get("work_uncertainty", 0.0)
    return (info["perversions_before"] == info["perversions_after"]
            and info["energy_released"] <= limit)


def _snap(model, state, res: NewtonResult, lin_new, failure, n_new, z_new, arc, arc_new,
          stage, segments, controls, blocks, linear_solver, amplitude, store=None,
          snap_seed=None, failures: list | None = None):
    """Descend to a stable state at (n_new, z_new) past a critical point; None if none
    (then ``failures``, if a list, receives one sentence on why: :func:`snap_failure`).
    The event's info has its wall time (s, the descent's; a resumed snap's counts from
    its resumption)."""
    t0 = time.perf_counter()
    if failure == "unstable":
        kind = "bifurcation"
        x_from, lin_from, e_from = res.x, lin_new, res.energy
        n_from, z_from = n_new, z_new
        g_from = res.gradient
    else:
        kind = "fold"
        x_from = set_clamps(model, state.x, n_new, z_new)
        lin_from, e_from = state.lin, state.energy
        n_from, z_from = state.n, state.z
        g_from = state.gradient
    # past a fold the last stable state, with the clamps moved on, is out of equilibrium
    # by a resolvable force and the descent starts from it; only an unstable start (a
    # bifurcation) needs the relaxation along its critical mode, which at a fold of the
    # ci rod's plateau cost ~85 s (3 constrained families) to find the same branch again
    mode = lin_from.mode if kind == "bifurcation" or not lin_from.stable else None
    saved = None if store is None else store.load(state.step, n_new, z_new, model.n_dofs)
    if saved is not None:
        saved = set_clamps(model, saved, n_new, z_new)
    in_stage = None if store is None or saved is not None else store.load_stage(
        state.step, n_new, z_new, model.n_dofs)
    if in_stage is not None:
        in_stage = replace(in_stage, x=set_clamps(model, in_stage.x, n_new, z_new),
                           y=set_clamps(model, in_stage.y, n_new, z_new))
    outcome, seeded, seed_iterations = None, "", 0
    if snap_seed is not None and saved is None and in_stage is None:
        outcome, seeded, seed_iterations = _from_seed(model, snap_seed, stage, n_new, z_new,
                                                      x_from, controls, blocks,
                                                      linear_solver, store)
    descents: list = []
    outcome = outcome or snap_to_stable(
        model, x_from, mode, lin_from.min_eigenvalue, blocks,
        replace(controls.newton, extrapolate=controls.snap_extrapolate), amplitude,
        linear_solver, start=saved,
        on_accept=None if store is None else (
            lambda x, e: store.save(state.step, n_new, z_new, x, e)),
        on_progress=None if store is None else store.note,
        on_stage=None if store is None else (
            lambda it: store.save_stage(state.step, n_new, z_new, it)),
        resume_stage=in_stage, failures=descents)
    if outcome is None:
        if failures is not None:
            failures.append(f"{SNAP_FAILED} (at n = {n_new:.8g}) found no stable state: "
                            f"{snap_failure(model, descents, blocks)}")
        # the store keeps the descent's last iterate: a run stopped here (the descent's
        # budget spent) resumes it with a new budget
        return None
    if store is not None:
        store.clear()
    x_before = res.x if kind == "bifurcation" else state.x
    loads_before = model.loads(x_before, g_from)
    g_after = outcome.result.gradient
    loads_after = model.loads(outcome.x, g_after)
    c = blocks.clamped
    # trapezoidal along the clamped dofs' chords (over a located bracket the chords'
    # error against step_control._clamp_work's arcs is ~(Δφ)² ~ 1e-7 of it): its error
    # is O(Δ³) where the descent found the same branch again, so such a non-snap
    # releases ~nothing; the first-order g_A·Δx_c left O(Δ²) ~ 1e-9·E there (measured
    # on the ci rod's mixed state, Δn ~ 1e-4), above release_tolerance, and each was
    # reported as a 'snap'. For a real snap Δx_c is the located bracket, and the jump
    # of g_c across it changes the work negligibly.
    dx_c = outcome.x[c] - x_before[c]
    work = 0.5 * float((g_from[c] + g_after[c]) @ dx_c) if kind == "fold" else 0.0
    # half the difference of the left and right rules (_no_jump)
    uncertainty = 0.5 * abs(float((g_after[c] - g_from[c]) @ dx_c)) if kind == "fold" else 0.0
    chi_b, chi_a = model.chirality(x_before), model.chirality(outcome.x)
    n_lo, z_lo = segments.point(stage, arc)
    info = dict(
        kind=kind,
        n_before=n_from, z_before=z_from, energy_before=e_from,
        torque_before=loads_before.torque, tension_before=loads_before.tension,
        alpha_before=chi_b.alpha, perversions_before=len(chi_b.perversions),
        min_eigenvalue_before=lin_from.min_eigenvalue,
        energy_after=outcome.result.energy,
        torque_after=loads_after.torque, tension_after=loads_after.tension,
        alpha_after=chi_a.alpha, perversions_after=len(chi_a.perversions),
        work=work, work_uncertainty=uncertainty,
        energy_released=e_from + work - outcome.result.energy,
        n_lo=n_lo, z_lo=z_lo, n_hi=n_new, z_hi=z_new,
        descent_iterations=outcome.iterations + (0 if seeded == "kept" else seed_iterations),
        descent_rounds=outcome.rounds,
        mode_sign=outcome.sign, seed=seeded,
        wall_time=time.perf_counter() - t0,
    )
    new = _State(outcome.x, g_after, outcome.result.energy, outcome.linearisation, stage,
                 arc_new, n_new, z_new, controls.initial_step, state.step + 1)
    return new, info


#: how a follower's message that stopped after a failed snap names it (what follows is
#: :func:`snap_failure`'s reason; postprocess.phase_table lists stopped runs by it)
SNAP_FAILED = "the last snap tried"


def snap_failure(model, descents: list, blocks) -> str:
    """Why a snap found no stable state, from its last descents (NewtonResults), with
    the model's own account of the last iterate (its optional ``diagnose(x)``)."""
    if not descents:
        return "no descent was started"
    res = min(descents, key=lambda r: r.energy if np.isfinite(r.energy) else np.inf)
    if res.converged:
        text = (f"its descents ended on unstable equilibria (the lowest at E = "
                f"{res.energy:.6g} N·mm)")
    else:
        r = float(np.linalg.norm(res.gradient[blocks.free])) if res.gradient is not None \
            else float("nan")
        text = (f"its descent stopped unconverged ({res.reason}, {res.iterations} "
                f"iterations) at E = {res.energy:.6g} N·mm, residual {r:.3g} N")
    note = model.diagnose(res.x) if hasattr(model, "diagnose") else ""
    return f"{text}{': ' + note if note else ''}"


def _from_seed(model, snap_seed, stage, n, z, x_from, controls, blocks, linear_solver,
               store=None):
    """(outcome, label, iterations) of the snap from the seed that ``snap_seed`` gives at
    (n, z): label '' (no seed offered), 'kept', or 'rejected' (its descent was not kept,
    solver.stability.descend_from_seed; outcome None), and the seed descent's
    iterations."""
    before = len(model.chirality(x_from).perversions)
    seed = snap_seed(stage, n, z, before)
    if seed is None:
        return None, "", 0
    if store is not None:
        store.note("seed")
    outcome, iterations = descend_from_seed(
        model, set_clamps(model, seed, n, z), float(model.energy(x_from)), before, blocks,
        controls.newton, linear_solver,
        on_progress=None if store is None else (lambda label, e: store.note(
            f"seed {label}".strip(), e)))
    return outcome, ("kept" if outcome is not None else "rejected"), iterations
