"""Stability of equilibria and the snap off an unstable one.

- :func:`linearise` — the tangent of a converged state, split and factorised once, with
  the lowest eigenpairs of H_ff. The same factor serves the stability test (shift-invert
  Lanczos at σ = 0) and the predictor of the next load step (solver/predictor.py).
- :func:`snap_to_stable` — leave an unstable state along its critical mode (following
  the constrained minima at growing mode amplitude) and descend the energy
  (solver.descent.minimize_energy) to a stable equilibrium at the same (n, z).
- :func:`classify_event` — 'injection', 'absorption' or 'snap' from the perversion counts.

A state is stable when the lowest eigenvalue of the free-free tangent H_ff is positive
(strictly: a zero eigenvalue is the critical point itself and is not reported as stable).
"""

from __future__ import annotations

import math
from contextlib import nullcontext
from dataclasses import dataclass, replace

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from solver.constrained import constrained_minimum
from solver.descent import minimize_energy
from solver.linear import Factor, factorize
from solver.nonlinear import FreeBlocks, NewtonControls, NewtonResult, residual_resolution
from solver.sparse_pattern import diagonal

__all__ = [
    "Linearisation",
    "SnapOutcome",
    "classify_event",
    "linearise",
    "lowest_eigenpairs",
    "normalise_mode",
    "snap_to_stable",
]

#: below this many free dofs the eigenvalues are computed densely (exact and fast).
DENSE_LIMIT = 200


def lowest_eigenpairs(
    h_ff: sp.spmatrix,
    factor: Factor | None = None,
    k: int = 3,
    linear_solver: str = "auto",
    sigma: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues (ascending, N/mm) and eigenvectors (columns) of H_ff nearest zero.

    Large systems: ARPACK in shift-invert mode at σ = 0 with OPinv = ``factor`` (the
    factorisation of H_ff itself, reused), which converges in a few Lanczos steps on
    the eigenvalues nearest zero. These contain the lowest eigenvalue unless an
    eigenvalue lies below −|λ_k|; along a path followed in small steps from a stable
    state, eigenvalues cross zero one at a time, so a negative one is near zero when it
    appears. The start vector is fixed (seeded), so the result is deterministic.
    Small systems (≤ DENSE_LIMIT dofs): dense symmetric eigensolver, all eigenvalues.
    ``factor`` must factorise H_ff − σI; with ``factor=None`` it is computed here.
    """
    n = h_ff.shape[0]
    profile = getattr(linear_solver, "profile", None)
    timed = nullcontext if profile is None else (lambda: profile.timed("eigenvalues"))
    if n <= DENSE_LIMIT or k >= n - 1:
        dense = h_ff.toarray() if sp.issparse(h_ff) else np.asarray(h_ff)
        # only the k lowest pairs (LAPACK dsyevr): 18× faster than the full numpy eigh on
        # a 137-dof rod tangent on the loaded 2-core machine (0.03 s against 0.59 s)
        m = min(max(k, 1), n)
        with timed():
            w, v = sla.eigh(0.5 * (dense + dense.T), subset_by_index=[0, m - 1],
                            driver="evr")
        return w, v
    if factor is None:
        shifted = h_ff - sigma * sp.identity(n, format="csr") if sigma else h_ff
        factor = factorize(shifted, linear_solver)
    op = spla.LinearOperator((n, n), matvec=factor.solve, dtype=float)
    v0 = np.random.default_rng(20231017).standard_normal(n)
    with timed():
        w, v = spla.eigsh(h_ff, k=k, sigma=sigma, which="LM", OPinv=op, v0=v0, tol=1e-10)
    order = np.argsort(w)
    return w[order], v[:, order]


def normalise_mode(mode: np.ndarray) -> np.ndarray:
    """The mode scaled to max-norm 1 with its largest-magnitude entry positive, so that
    '+mode' means the same direction however the eigensolver signed it."""
    i = int(np.argmax(np.abs(mode)))
    return mode / mode[i]


@dataclass
class Linearisation:
    """The tangent of the state x, ready for predictors and stability tests.

    h_ff, h_fc        blocks of d²E/dx² (free-free, free-clamped), N/mm.
    factor            factorisation of h_ff (None when singular).
    eigenvalues       lowest eigenvalues of h_ff found (ascending), N/mm; empty if not
                      computed.
    mode              eigenvector of the lowest one (normalise_mode), over free dofs.
    """

    x: np.ndarray
    h_ff: sp.csr_matrix
    h_fc: sp.csr_matrix
    factor: Factor | None
    eigenvalues: np.ndarray
    mode: np.ndarray | None
    # the lowest eigenvectors (columns, orthonormal) that the next state's
    # eigenvalues start from (ritz_eigenpairs), and how many states in a row have had
    # them from that start since the last Lanczos solve
    vectors: np.ndarray | None = None
    ritz_age: int = 0

    @property
    def min_eigenvalue(self) -> float:
        return float(self.eigenvalues[0]) if self.eigenvalues.size else math.nan

    @property
    def stable(self) -> bool:
        """Lowest eigenvalue > 0 (and a regular tangent). NaN (not computed) is stable."""
        if self.factor is None:
            return False
        lam = self.min_eigenvalue
        return not (lam <= 0.0)


#: eigenvectors carried from one state to the next for :func:`ritz_eigenpairs`
RITZ_BLOCK = 6
#: block inverse iterations :func:`ritz_eigenpairs` may take
RITZ_ITERATIONS = 3
#: a Ritz pair (μ, u) of H⁻¹ is converged when ‖H⁻¹u − μu‖ ≤ RITZ_TOLERANCE·μ: then an
#: eigenvalue of H lies within RITZ_TOLERANCE/(1 − RITZ_TOLERANCE) of 1/μ (relative)
RITZ_TOLERANCE = 3e-3
#: after this many states in a row from the last state's vectors, Lanczos again
RITZ_REFRESH = 10


def ritz_eigenpairs(factor: Factor, start: np.ndarray, k: int,
                    profile=None) -> tuple[np.ndarray, np.ndarray] | None:
    """The ``k`` eigenvalues of H nearest zero (ascending, N/mm) and the block's
    eigenvectors (columns), from the block ``start`` (n × m, m ≥ k: the last state's
    eigenvectors) by block inverse iteration with H's ``factor`` and Rayleigh–Ritz for
    H⁻¹, whose residuals are exact (H⁻¹ applied to each Ritz vector is known); None when
    the two lowest pairs have not converged (RITZ_TOLERANCE) in RITZ_ITERATIONS block
    solves, or a Ritz value of H⁻¹ is not positive.

    Only for a positive definite H (the caller checks the factor's inertia): the pairs
    found are eigenpairs of H, but that they are the lowest rests on the path: along
    it the eigenvalues move continuously, and the block of the last state holds the
    RITZ_BLOCK lowest. Why: ARPACK's shift-invert Lanczos takes 21 single solves a state
    whatever its start; on the default case's states two block solves of 6 columns
    gave the three lowest eigenvalues to 1e-7–5e-5 (relative) in a quarter of its
    time, and on the default-mesh fig3 rod in a sixth."""
    timed = nullcontext if profile is None else (lambda: profile.timed("eigenvalues"))
    with timed():
        q, _ = np.linalg.qr(np.asarray(start, dtype=float))
        need = min(2, k)
        for _ in range(RITZ_ITERATIONS):
            w = np.asarray(factor.solve(q), dtype=float).reshape(q.shape)  # H⁻¹ Q
            t = q.T @ w
            mu, y = np.linalg.eigh(0.5 * (t + t.T))
            order = np.argsort(-mu)  # the largest μ of H⁻¹ are the lowest λ of H
            mu, y = mu[order], y[:, order]
            image = w @ y  # H⁻¹ applied to the Ritz vectors q·y
            residual = np.linalg.norm(image - (q @ y) * mu, axis=0)
            if not np.all(mu[:k] > 0):
                return None
            converged = np.all(residual[:need] <= RITZ_TOLERANCE * mu[:need])
            q, _ = np.linalg.qr(image)  # one more inverse iteration, for free
            if converged:
                return 1.0 / mu[:k], q
    return None


def linearise(
    model,
    x: np.ndarray,
    blocks: FreeBlocks,
    linear_solver: str = "auto",
    eigen: bool = True,
    k: int = 3,
    previous: Linearisation | None = None,
) -> Linearisation:
    """Hessian of ``model`` at ``x``, its blocks, one factorisation and (if ``eigen``) the
    lowest eigenpairs of H_ff. With ``previous`` (the last state's, on the path), the
    eigenpairs start from its eigenvectors (:func:`ritz_eigenpairs`) where the factor's
    inertia shows H_ff positive definite, up to RITZ_REFRESH states in a row; else, and
    where they do not converge, ARPACK's Lanczos (:func:`lowest_eigenpairs`)."""
    h_ff, h_fc = blocks.tangent(model, x)
    try:
        factor = factorize(h_ff, linear_solver)
    except (RuntimeError, ValueError, np.linalg.LinAlgError):
        factor = None
    values = np.empty(0)
    mode = vectors = None
    age = 0
    if eigen:
        ritz = None
        if (previous is not None and previous.vectors is not None and factor is not None
                and factor.negative_pivots == 0 and previous.ritz_age < RITZ_REFRESH
                and previous.vectors.shape[0] == h_ff.shape[0]):
            ritz = ritz_eigenpairs(factor, previous.vectors, k,
                                   getattr(linear_solver, "profile", None))
        if ritz is not None:
            values, vectors = ritz
            age = previous.ritz_age + 1
        elif factor is None:
            # exactly singular H_ff (the critical point itself): shift slightly below zero
            # so that the shifted matrix factorises; the eigenvalues are H_ff's own.
            diag = np.abs(diagonal(h_ff))
            sigma = -1e-8 * (float(diag.mean()) if diag.size else 1.0)
            values, vectors = lowest_eigenpairs(h_ff, None, k, linear_solver, sigma=sigma)
        else:
            # the block for the next state, where its factor will tell its inertia
            carried = max(k, RITZ_BLOCK) if factor.negative_pivots is not None else k
            values, vectors = lowest_eigenpairs(h_ff, factor, carried, linear_solver)
            values = values[:k]
        mode = normalise_mode(vectors[:, 0])
    return Linearisation(np.array(x, copy=True), h_ff, h_fc, factor, values, mode,
                         vectors, age)


def classify_event(perversions_before: int, perversions_after: int) -> str:
    """'injection' (0 → 1 perversion), 'absorption' (1 → 0), otherwise 'snap'."""
    if (perversions_before, perversions_after) == (0, 1):
        return "injection"
    if (perversions_before, perversions_after) == (1, 0):
        return "absorption"
    return "snap"


@dataclass
class StageIterate:
    """An accepted iterate of a softer stage's descent (:func:`_descend`), enough to
    resume the chain there: ``first`` the chain's softest stage and ``stage`` this
    iterate's (indices into the model's ``volumetric_continuation()``), ``x`` its dofs,
    ``y`` the chain's start (the true energy the chain must end below is E(y), and the
    retries without the softest stage start from it); ``labels`` the chain's stage
    labels when it was saved (e.g. "K/μ=20"), so that a chain that changed since
    ([solver] snap_softest_bulk_ratio) is not resumed at the wrong stage."""

    first: int
    stage: int
    x: np.ndarray
    y: np.ndarray
    labels: tuple[str, ...] = ()


@dataclass
class SnapOutcome:
    """A stable equilibrium reached by descent from an unstable (or vanished) state.

    x, result        the equilibrium and the last descent's solver result.
    linearisation    its tangent (stable).
    iterations       descent iterations in total (all signs and rounds tried).
    sign             +1/−1: the side of the critical mode taken in the first round.
    rounds           descents performed along successive critical modes (1 normally).
    """

    x: np.ndarray
    result: NewtonResult
    linearisation: Linearisation
    iterations: int
    sign: int
    rounds: int


#: the relaxation along the critical mode hands over to the descent once the constrained
#: minimum is this many times further from equilibrium (‖g_f‖ = |μ|·|mode|) than the
#: solvers resolve (solver.nonlinear.residual_resolution). Why a force and not an energy
#: drop: next to a bifurcation of the 3D ci rod the critical eigenvalue is ~1e-9 N/mm,
#: and at a mode amplitude of 0.5 mm (energy drop 1e-8·E) the restoring force was still
#: below the round-off level of the forces (~1.5e-8 N): the descent accepted that state
#: as an equilibrium at once, on the branch it was meant to leave.
HANDOVER = 1e3


def _relax_along_mode(model, x0, mode, sign, blocks, controls, linear_solver, amplitude,
                      max_amplitude, steps=None, on_minimum=None):
    """Follow the constrained minima x(ε) of E on mode·(x_f − x0_f) = sign·ε·|mode|², ε
    doubling from ``amplitude``, while the energy falls, until the state is clearly out
    of equilibrium (HANDOVER) or after ``steps`` minima; returns (ε, E, x) of the last
    one, or None when the first already fails to lower E(x0).

    Along the family dE/dε = −μ|mode|² (μ the constraint's multiplier): the energy falls
    while μ > 0, which decides where E changes by less than its round-off; the family
    is left as soon as μ ≤ 0 (E rises beyond). Each constrained solve starts from the
    secant extrapolation of the last two minima (exact on the constraint), which follows
    the curved family; a failed solve is retried with half the increment (4 times).
    ``on_minimum(x, E)`` receives each minimum that lowered E (to save progress)."""
    f = blocks.free
    d = sign * mode
    d_norm = float(np.linalg.norm(d))
    e_best = float(model.energy(x0))
    noise = 100.0 * np.finfo(float).eps * abs(e_best)
    handover = HANDOVER * residual_resolution(model, x0, blocks, controls)
    best = None
    x_prev, x, eps_prev, eps_cur = None, x0, 0.0, 0.0
    eps = amplitude
    halvings = 0
    while eps <= max_amplitude:
        y = x.copy()
        if x_prev is None:
            y[f] += (eps - eps_cur) * d
        else:
            y[f] += (eps - eps_cur) / (eps_cur - eps_prev) * (x[f] - x_prev[f])
        res = constrained_minimum(model, y, x0, d, eps, controls, linear_solver, blocks)
        if not res.converged:
            if halvings >= 4:
                break
            halvings += 1
            eps = 0.5 * (eps_cur + eps)
            continue
        falling = res.energy < e_best - noise or (res.energy <= e_best + noise
                                                  and res.multiplier > 0)
        if not falling:
            break
        best, e_best = res.x, min(res.energy, e_best)
        if on_minimum is not None:
            on_minimum(res.x, res.energy)
        x_prev, x, eps_prev, eps_cur = x, res.x, eps_cur, eps
        if (res.multiplier <= 0 or abs(res.multiplier) * d_norm >= handover
                or (steps is not None and eps_cur >= amplitude * 2 ** (steps - 1))):
            # E rises beyond (the minimum along the mode is passed), or the state is
            # clearly out of equilibrium: the descent takes over
            break
        eps = eps_cur + 2.0 * (eps_cur - eps_prev) if halvings else 2.0 * eps_cur
    return None if best is None else (eps_cur, e_best, best)


def _descend(model, y, controls, linear_solver, blocks, shift, on_accept,
             on_progress=None, on_stage=None,
             resume: StageIterate | None = None) -> NewtonResult:
    """minimize_energy from y, first through the model's softer stages when it has them
    (the optional ``volumetric_continuation()``, e.g. FERod's): a chain of descents, each
    from the minimum of the one before, ending on the model itself; the iterations of
    every descent are counted.

    A chain is kept only if its last descent ends below E(y). A softer stage's minimum
    lies above E(y) on the true rod (its volumes are those of a compressible rod), so
    that is the test that the chain went on from y rather than back: a softer rod
    bifurcates elsewhere, at the clamps' (n, z) its symmetric state can be stable, and
    its descent then goes back there (measured on the ci rod's injection: from a
    relaxation of 1 mm the stage K/μ = 20 went back to its symmetric state; from 3 mm
    it went on). A chain that fails is tried again without its softest stage, and
    after the last the descent runs from y on the model alone (it only lowers E, so it
    cannot return to the saddle that y has left). ``on_accept`` receives the iterates
    of the model's own descents that lie below E(y) (a resumed snap starts from them);
    ``on_progress(label, E)`` hears of every other accepted iterate, a stage's (label:
    the stage's ``label``, else "stage i/k") or the model's above E(y) (label ""), for
    a progress display only: a stage of fig3's injection ran ~45 min. ``on_stage``
    receives each of a stage's accepted iterates as a :class:`StageIterate`, and
    ``resume`` (one of those) continues the chain from it: its stage from its x, then
    the rest of the chain, the same tests and retries from its y (a stage of
    fig2-z088's injection on the default mesh ran past 460 iterates, longer than a
    session could keep)."""
    stages = getattr(model, "volumetric_continuation", None)
    stages = stages() if stages is not None else []
    labels = tuple(str(getattr(st, "label", "")) for st in stages)
    if resume is not None:
        y = resume.y
        if resume.labels and resume.labels != labels:
            # the chain changed since the save: its stage indices mean other rods, so the
            # whole chain runs again from the saved start y (the snap's relaxed state)
            resume = None
    e_y = float(model.energy(y))
    noise = 1e-10 * abs(e_y)

    def keep(x, e):
        if on_accept is not None and e < e_y - noise:
            on_accept(x, e)
        elif on_progress is not None:
            on_progress("", e)

    def shown(first, i):
        label = getattr(stages[i], "label", None) or f"stage {i + 1}/{len(stages)}"

        def accepted(x, e):
            if on_progress is not None:
                on_progress(label, e)
            if on_stage is not None:
                on_stage(StageIterate(first, i, x, y, labels))

        return accepted

    spent = 0
    resumed = resume is not None and resume.first < len(stages)
    for first in range(resume.first if resumed else 0, len(stages)):
        x, stage_shift, start = y, shift, first
        if resumed and first == resume.first:
            # an accepted iterate of that stage, past the saddle: no shift
            x, stage_shift, start = resume.x, 0.0, min(resume.stage, len(stages) - 1)
        for i in range(start, len(stages)):
            soft = minimize_energy(stages[i], x, controls, linear_solver, blocks,
                                   shift=stage_shift, on_accept=shown(first, i))
            spent += soft.iterations
            if not soft.converged:
                break
            x, stage_shift = soft.x, 0.0
        if x is y:
            continue
        res = minimize_energy(model, x, controls, linear_solver, blocks, on_accept=keep)
        spent += res.iterations
        if res.converged and res.energy < e_y - noise:
            res.iterations = spent
            return res
    res = minimize_energy(model, y, controls, linear_solver, blocks, shift=shift,
                          on_accept=keep)
    res.iterations += spent
    return res


#: descent iterations a seed of a snap may take before it is given up for the descent from
#: the critical state: a seed in the basin sought converges in tens (see descend_from_seed)
SEED_ITERATIONS = 200


def descend_from_seed(model, seed: np.ndarray, energy_start: float, perversions_before: int,
                      blocks: FreeBlocks, controls: NewtonControls,
                      linear_solver: str = "auto", budget: int = SEED_ITERATIONS,
                      on_progress=None) -> tuple[SnapOutcome | None, int]:
    """(outcome, iterations) of the energy descent from ``seed``, a start of a snap's
    descent at the snap's clamps other than the critical state, e.g. the Kirchhoff rod's
    state beyond the same event carried onto the mesh (kirchhoff.seed). The descent goes
    through the model's softer stages first, as a snap's does (:func:`_descend`, each
    with ``budget`` iterations): from the ci rod's seed of its injection 68 iterations in
    all against 112 on the rod alone, to the same minimum (E = 2.696491576 N·mm; the
    seed's first iteration already takes E from 29.4 to 2.713, the rest is the crawl
    along the soft valley where the rod's perversion and the solid's differ).

    The outcome is kept (else None) only if the descent converged within ``budget``
    iterations to a stable state whose energy is below ``energy_start`` (the energy of
    the snap's own start at the same clamps: a snap releases energy) and whose number of
    perversions differs from ``perversions_before``: the seed is meant for the state
    beyond an event, and a seed that relaxed back to the count before has found the
    branch the snap leaves. The descent only lowers E from the seed, so what it finds is
    a minimum of the true rod whatever the seed's own errors."""
    res = _descend(model, seed, replace(controls, descent_iterations=budget), linear_solver,
                   blocks, 0.0, None, on_progress)
    noise = 1e-10 * abs(energy_start)
    if not (res.converged and res.energy < energy_start - noise):
        return None, res.iterations
    if len(model.chirality(res.x).perversions) == perversions_before:
        return None, res.iterations
    lin = linearise(model, res.x, blocks, linear_solver, eigen=True)
    if not lin.stable:
        return None, res.iterations
    return SnapOutcome(res.x, res, lin, res.iterations, 0, 1), res.iterations


def snap_to_stable(
    model,
    x: np.ndarray,
    mode: np.ndarray | None,
    min_eigenvalue: float,
    blocks: FreeBlocks,
    controls: NewtonControls,
    amplitude: float,
    linear_solver: str = "auto",
    max_rounds: int = 3,
    max_amplitude: float | None = None,
    start: np.ndarray | None = None,
    on_accept=None,
    on_progress=None,
    on_stage=None,
    resume_stage: StageIterate | None = None,
    failures: list | None = None,
) -> SnapOutcome | None:
    """Descend from the unstable or critical state ``x`` to a stable equilibrium.

    1. Along the critical ``mode`` (max-norm 1): follow the minima of E constrained to a
       growing mode amplitude ε = amplitude, 2·amplitude, … ≤ max_amplitude (default
       1000·amplitude) while the energy falls, until the state is clearly out of
       equilibrium (HANDOVER; solver.constrained.constrained_minimum), on the side whose
       first constrained minimum is the lower ('+' on a tie: a symmetric bifurcation).
       Why constrained and not a straight move
       x + ε·mode: on the clamped helix the critical mode is soft (λ ~ 1e-8 N/mm against
       1e-4 for the next, measured on the 3-coil Kirchhoff rod) and a straight move meets
       the stiff stretching modes at second order — the energy rises as ε⁴ beyond
       ε ~ 1e-5 mm, so no finite perturbation along the straight line lowers it, and a
       small one leaves the state inside the residual tolerance.
    2. From there, the Levenberg–Marquardt descent (solver.descent.minimize_energy) to an
       unconstrained minimum; it only lowers E, so it cannot return to the saddle. A
       model with softer stages (``volumetric_continuation``, FERod's) descends through
       them first (:func:`_descend`), kept only where they end below that start.
    3. If that minimum is unstable (a degenerate saddle), repeat from it along its own
       critical mode, up to ``max_rounds``.
    ``start``: an iterate of an interrupted snap (a descent iterate or a relaxation
    minimum, the clamps of x set);
    when its energy is below that of x, the first round descends from it instead of
    from 1. (the descent only lowers E, so every iterate lies on its way to the minimum).
    ``on_accept(x, E)`` receives each accepted descent iterate and each constrained
    minimum of the relaxation that lowered E (to save progress: on the coarse fig3 rod's
    injection the relaxation took ~65 min over two rounds before the descent began).
    The probes of the two sides are not reported: a resumed snap must not start on the
    side that was not taken. ``on_progress(label, E)`` hears of the descents' other
    iterates (the softer stages', see :func:`_descend`), for a progress display only;
    ``on_stage`` receives the softer stages' iterates as StageIterates (to save progress
    inside a chain), and ``resume_stage`` (one of them, the clamps of x set) makes the
    first round continue that chain instead of starting from 1.
    Returns None when no stable equilibrium was found; ``failures``, if a list, then
    receives the last round's descents (NewtonResults: why each stopped, and where).
    """
    total = 0
    first_sign = 0
    x_cur = np.array(x, dtype=float, copy=True)
    lam = min_eigenvalue
    top = max_amplitude or 1000.0 * amplitude
    for rounds in range(1, max_rounds + 1):
        e0 = float(model.energy(x_cur))
        starts = []
        noise = 1e-10 * abs(e0)
        resume = resume_stage if rounds == 1 else None
        if resume is not None:
            starts.append((math.nan, 1, resume.y))
        elif rounds == 1 and start is not None:
            e_start = float(model.energy(start))
            if e_start < e0 - noise:
                starts.append((e_start, 1, np.array(start, dtype=float, copy=True)))
        if mode is not None and not starts:
            # probe both sides with the first constrained minimum, then follow only the
            # lower (the side the rod takes; '+' on a tie: a symmetric bifurcation, whose
            # sides are mirror images). Following both cost twice (measured on the ci
            # rod's injection: 291 s and 387 s to the same amplitude and energy).
            probes = []
            for sign in (1, -1):
                probe = _relax_along_mode(model, x_cur, mode, sign, blocks, controls,
                                          linear_solver, amplitude, top, steps=1)
                if probe is not None:
                    probes.append((round(probe[1] / noise) if noise > 0 else probe[1],
                                   -sign))
            if probes:
                sign = -min(probes)[1]
                relaxed = _relax_along_mode(model, x_cur, mode, sign, blocks, controls,
                                            linear_solver, amplitude, top,
                                            on_minimum=on_accept)
                if relaxed is not None:
                    starts.append((relaxed[1], sign, relaxed[2]))
        if not starts:
            starts = [(e0, 1, x_cur)]
        shift = 2.0 * max(-lam, 0.0) if math.isfinite(lam) else 0.0
        best = None
        descents = []
        for _e, sign, y in starts:
            res = _descend(model, y, controls, linear_solver, blocks, shift, on_accept,
                           on_progress, on_stage, resume)
            total += res.iterations
            descents.append(res)
            if res.converged and (best is None or res.energy < best[1].energy - noise):
                best = (sign, res)
        if best is None:
            if failures is not None:
                failures.extend(descents)
            return None
        sign, res = best
        if first_sign == 0:
            first_sign = sign
        lin = linearise(model, res.x, blocks, linear_solver, eigen=True)
        if lin.stable:
            return SnapOutcome(res.x, res, lin, total, first_sign, rounds)
        x_cur, mode, lam = res.x, lin.mode, lin.min_eigenvalue
    if failures is not None:
        failures.append(res)
    return None
