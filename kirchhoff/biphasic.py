"""The biphasic model of Dilly et al. (PRL 2023, eqs. (1)–(6)): equilibrium, profiles,
phase diagram.

A clamped helical rod at winding n (turns) and height z (mm) is, in this model, a
fraction α of a uniform helix of the natural handedness (+) and 1 − α of a uniform helix
of the inverted one (−); the perversion between them and the boundary layers at the
clamps are neglected. The physical state is the least energy one among

- the pure (+) state (α = 1), fixed by the two constraints (3) alone, for n ≥ 0;
- the pure (−) state (α = 0), likewise, for n ≤ 0;
- the mixed state (0 < α < 1), a point on a tie line (kirchhoff/tie_lines.py): the seven
  equations (3), (4), (5) reduce to the three common-tangent equations, which do not
  involve (n, z), plus the two constraints that put (n, z) on the tie line.

The tie lines are traced once per rod by continuation from the natural one; every
equilibrium is then a bracket on that family and a Newton refinement inside the
bracket, so no random restarts are needed and all mixed solutions through a state are
found (the least energy one is kept; for every rod tried there is exactly one).

Sign conventions (docs/outputs.md): dE = 2π M dn + T dz; M on the plateau is negative
for n0 > 0. A left-handed rod (n0 < 0) is the mirror image: M(n; −n0) = −M(−n; n0), T,
α and E unchanged (α is the fraction with the natural handedness). Internally every
state is reduced to the dimensionless plane (ω/k0, z/L) = (n/n0, z/L), which is the same
for both chiralities.

Units: n turns, z and L mm, κ, τ 1/mm, M N·mm, T N, E N·mm, B N·mm².
"""

from __future__ import annotations

import csv
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from casemodel.case import Case, Geometry, Material, case_from_dict
from kirchhoff import helix_energy as he
from kirchhoff import tie_lines as tl

__all__ = [
    "BiphasicRod",
    "BiphasicState",
    "BiphasicRangeError",
    "equilibrium",
    "profile",
    "phase_diagram",
    "contact_line",
    "paper_rod",
    "plateau_torque_eq6",
    "delta_torque_formula",
    "write_biphasic_results",
    "PROFILE_COLUMNS",
    "PHASE_DIAGRAM_COLUMNS",
    "PAPER_Z_OVER_L",
    "default_z_over_L_grid",
]

PAPER_Z_OVER_L = (0.93, 0.88, 0.82)  # the three heights of the paper's Fig. 2

PROFILE_COLUMNS = (
    "stage", "n", "z", "n_over_n0", "z_over_L", "torque", "tension", "energy", "alpha",
    "state", "kappa_plus", "tau_plus", "kappa_minus", "tau_minus",
    "energy_plus", "energy_minus", "energy_mixed", "torque_plateau_eq6", "event",
)
PHASE_DIAGRAM_COLUMNS = (
    "z_over_L", "n_over_n0_upper", "n_over_n0_lower", "n_over_n0_contact",
    "torque_upper", "tension_upper", "torque_lower", "tension_lower",
)


class BiphasicRangeError(ValueError):
    """A state outside the reach of the two-helix model (|z| ≥ L, or past the terminal
    tie lines of the (+)/(−) family, see tie_lines.beyond_family)."""


@dataclass(frozen=True)
class BiphasicRod:
    """The rod parameters of the biphasic model.

    length     L, arclength, mm
    z0         natural height |n0| P0, mm
    kappa0     natural curvature κ0, 1/mm
    tau0       natural torsion τ0 (> 0 for both chiralities), 1/mm
    bending    B = E π d⁴ / 64, N·mm²
    gamma      Γ = C / B = 1 / (1 + ν)
    chirality  +1 (right-handed natural helix, n0 > 0) or −1
    """

    length: float
    z0: float
    kappa0: float
    tau0: float
    bending: float
    gamma: float
    chirality: int

    @classmethod
    def from_geometry(cls, geometry: Geometry, material: Material) -> BiphasicRod:
        if geometry.straight:
            raise ValueError("the biphasic model needs a helix: [geometry] radius = 0 is a "
                             "straight rod, which has no (+)/(−) states")
        bending = material.youngs_modulus * geometry.second_moment
        return cls(length=geometry.length, z0=geometry.z0, kappa0=geometry.kappa0,
                   tau0=geometry.tau0, bending=bending,
                   gamma=1.0 / (1.0 + material.poisson_ratio),
                   chirality=geometry.chirality)

    @classmethod
    def from_case(cls, case: Case) -> BiphasicRod:
        return cls.from_geometry(case.geometry, case.material)

    @property
    def k0(self) -> float:
        """sqrt(κ0² + τ0²) = 2π|n0|/L, 1/mm."""
        return math.hypot(self.kappa0, self.tau0)

    @property
    def u0(self) -> float:
        """z0/L = τ0/k0."""
        return self.tau0 / self.k0

    @property
    def n0(self) -> float:
        """Natural winding number, signed by the chirality, turns."""
        return self.chirality * self.length * self.k0 / (2 * math.pi)

    @property
    def radius(self) -> float:
        """Natural helix radius R0 = κ0 / k0², mm."""
        return self.kappa0 / self.k0**2

    @property
    def twisting(self) -> float:
        """C = Γ B, N·mm²."""
        return self.gamma * self.bending

    # scales of the dimensionless model (helix_energy.py)
    @property
    def torque_scale(self) -> float:
        return self.bending * self.k0

    @property
    def tension_scale(self) -> float:
        return self.bending * self.k0**2

    @property
    def energy_scale(self) -> float:
        return self.length * self.bending * self.k0**2


def paper_rod() -> BiphasicRod:
    """The rod of the paper (docs/outputs.md): R0 3.9, P0 4.7, d 1.7 mm, n0 9.5, E 5 MPa,
    ν 0.5 — spelled out so that it does not follow changes of the default case."""
    case = case_from_dict({
        "geometry": {"radius": 3.9, "pitch": 4.7, "thickness": 1.7, "coils": 9.5},
        "material": {"youngs_modulus": 5.0, "poisson_ratio": 0.5},
    }, "<paper's rod>")
    return BiphasicRod.from_case(case)


@dataclass(frozen=True)
class BiphasicState:
    """Equilibrium of the biphasic model at (n, z).

    state        '+', '-' or 'mixed' (the least energy of the three)
    alpha        fraction of the arclength with the natural handedness
    torque       M, N·mm; tension T, N; energy E, N·mm (eq. (1))
    kappa_plus, tau_plus, kappa_minus, tau_minus
                 curvature and torsion of the two helices, 1/mm, in the paper's
                 convention (τ− > 0 for an upright (−) helix; τ− < 0 below the
                 self-contact line); NaN for a helix that is absent
    energy_plus, energy_minus, energy_mixed
                 energies of the three branches at (n, z), NaN where a branch does not
                 exist (pure (+) needs n ≥ 0, pure (−) n ≤ 0, mixed 0 < α < 1)
    """

    n: float
    z: float
    state: str
    alpha: float
    torque: float
    tension: float
    energy: float
    kappa_plus: float
    tau_plus: float
    kappa_minus: float
    tau_minus: float
    energy_plus: float
    energy_minus: float
    energy_mixed: float


def _family(rod: BiphasicRod) -> tl.TieLineFamily:
    return tl.family(float(rod.gamma), float(rod.u0))


def _helix_shape(rod, w, u):
    """(κ, τ) of a uniform helix (ω/k0 = w, u), paper's convention τ = |ω| u, 1/mm."""
    k = rod.k0 * abs(float(w))
    u = float(u)
    return k * math.sqrt(1 - u * u), k * u


def _to_plane(rod: BiphasicRod, n: float, z: float):
    if not (math.isfinite(n) and math.isfinite(z)):
        raise ValueError(f"state (n, z) = ({n}, {z}) must be finite")
    w = n / rod.n0  # = ω/k0 of the uniform state, the same for both chiralities
    u = z / rod.length
    if not (-1 < u < 1):
        raise BiphasicRangeError(f"z/L = {u} is outside (-1, 1): the rod is inextensible")
    return w, u


def _state_from(rod, n, z, label, alpha, loads, energy_nd, plus, minus, branches):
    kp, tp = _helix_shape(rod, *plus) if plus is not None else (math.nan, math.nan)
    km, tm = _helix_shape(rod, *minus) if minus is not None else (math.nan, math.nan)
    e = rod.energy_scale
    return BiphasicState(
        n=float(n), z=float(z), state=label, alpha=float(alpha),
        torque=float(rod.chirality * rod.torque_scale * loads[0]),
        tension=float(rod.tension_scale * loads[1]),
        energy=float(e * energy_nd),
        kappa_plus=kp, tau_plus=tp, kappa_minus=km, tau_minus=tm,
        energy_plus=float(e * branches[0]), energy_minus=float(e * branches[1]),
        energy_mixed=float(e * branches[2]),
    )


def _pure_branches(rod, w, u):
    """Dimensionless energies of the pure (+) and (−) states at (w, u), NaN if absent."""
    g, u0 = rod.gamma, rod.u0
    e_plus = float(he.energy(w, u, 1.0, g, u0)) if w >= 0 else math.nan
    e_minus = float(he.energy(w, u, -1.0, g, u0)) if w <= 0 else math.nan
    return e_plus, e_minus


def _pure_state(rod, n, z, w, u, label):
    branch = 1.0 if label == "+" else -1.0
    loads = he.gradient(w, u, branch, rod.gamma, rod.u0)
    e_plus, e_minus = _pure_branches(rod, w, u)
    e_nd = e_plus if label == "+" else e_minus
    return _state_from(rod, n, z, label, 1.0 if label == "+" else 0.0, loads, e_nd,
                       (w, u) if label == "+" else None, (w, u) if label == "-" else None,
                       (e_plus, e_minus, math.nan))


def equilibrium(rod: BiphasicRod, n: float, z: float) -> BiphasicState:
    """The least energy state of the biphasic model at winding n (turns), height z (mm).

    Raises BiphasicRangeError for |z| ≥ L or past the terminal tie lines (see
    tie_lines.beyond_family: for the paper's rod only z/L > 0.9960 on the (−) side).
    """
    w, u = _to_plane(rod, n, z)
    fam = _family(rod)
    if tl.beyond_family(fam, (w, u)):
        raise BiphasicRangeError(
            f"(n/n0, z/L) = ({w:.6g}, {u:.6g}) is past the last two-helix tie line of this "
            f"rod (its (−) end is at z/L = {fam.points[-1, tl.U_MINUS]:.6g}): the least "
            "energy state there is not a (+)/(−) pair, outside the biphasic model")
    e_plus, e_minus = _pure_branches(rod, w, u)
    best = None
    for x, alpha in tl.tie_through(fam, (w, u)):
        e = tl.mixed_energy(x, alpha, rod.gamma, rod.u0)
        if best is None or e < best[2]:
            best = (x, alpha, e)
    if best is not None:
        x, alpha, e = best
        loads = he.gradient(x[0], x[1], 1.0, rod.gamma, rod.u0)
        return _state_from(rod, n, z, "mixed", alpha, loads, e, (x[0], x[1]), (x[2], x[3]),
                           (e_plus, e_minus, e))
    # No mixed state: the pure state that exists at this winding (n = 0 always has a
    # mixed state for |z| < L, so the sign of w decides).
    return _pure_state(rod, n, z, w, u, "+" if w >= 0 else "-")


def _boundary_state(rod, n, z, end):
    """The state exactly on a phase boundary (α = 1 for end 'plus', 0 for 'minus'):
    the pure state, which is the mixed one's limit there (its tie line ends at q)."""
    w, u = _to_plane(rod, n, z)
    label = "+" if end == "plus" else "-"
    st = _pure_state(rod, n, z, w, u, label)
    e_pure = st.energy_plus if label == "+" else st.energy_minus
    return BiphasicState(**{**asdict(st), "energy_mixed": e_pure})


def plateau_torque_eq6(rod: BiphasicRod, z):
    """The paper's eq. (6): M_plateau ≈ −B Γ z z0 sqrt(1 − (z0/L)²) / (R0 L²), N·mm,
    signed by the chirality (negative for n0 > 0)."""
    z = np.asarray(z, dtype=float)
    u0 = rod.u0
    return (-rod.chirality * rod.twisting * z * rod.z0 * math.sqrt(1 - u0 * u0)
            / (rod.radius * rod.length**2))


def delta_torque_formula(rod: BiphasicRod, z):
    """The paper's ΔM ≈ 2.5 B Γ (1 − z/L) z0² / (R0 L²), N·mm (signed as M(α=1⁻) −
    M(α=0⁺), i.e. by the chirality)."""
    z = np.asarray(z, dtype=float)
    return (rod.chirality * 2.5 * rod.twisting * (1 - z / rod.length) * rod.z0**2
            / (rod.radius * rod.length**2))


# ------------------------------------------------------------------ profiles


def _segment_parameters(rod, fam, qa, qb, step):
    """Sample parameters t on the segment qa → qb (in the (n/n0, z/L) plane), plus the
    bracketed crossings of the two phase boundaries as (t, end)."""
    span = math.hypot(qb[0] - qa[0], qb[1] - qa[1])
    k = max(1, math.ceil(span / step - 1e-9))
    samples = [(float(t), None) for t in np.linspace(0.0, 1.0, k + 1)]
    crossings = [(t, end) for end in ("plus", "minus")
                 for t in tl.boundary_crossings(fam, end, qa, qb)]
    # A crossing replaces a sample that it (nearly) coincides with: the exact boundary
    # state is the more useful row.
    tol = 1e-9
    kept = [s for s in samples if all(abs(s[0] - c[0]) > tol for c in crossings)]
    return sorted(kept + crossings, key=lambda p: p[0])


def _out_of_range_state(n, z) -> BiphasicState:
    nan = math.nan
    return BiphasicState(n=float(n), z=float(z), state="", alpha=nan, torque=nan,
                         tension=nan, energy=nan, kappa_plus=nan, tau_plus=nan,
                         kappa_minus=nan, tau_minus=nan, energy_plus=nan, energy_minus=nan,
                         energy_mixed=nan)


def profile(rod: BiphasicRod, waypoints_n_z, step: float = 0.005) -> dict[str, np.ndarray]:
    """The biphasic equilibria along a polyline of states.

    waypoints_n_z: sequence of (n, z) in turns and mm (the first one is the start).
    step: largest distance between rows in the (n/|n0|, z/L) plane (the units of the
    case's protocol steps); each segment is cut into equal parts no longer than that.
    The points where a segment crosses a phase boundary are found by bracketing on the
    traced tie lines and inserted as rows of their own, with ``event`` 'injection' (into
    the mixed state) or 'absorption' (out of it) and α exactly 1 or 0.

    Returns columns PROFILE_COLUMNS as numpy arrays (``state`` and ``event`` as str);
    ``stage`` is the index of the segment (0 for waypoint 0 → 1). A state outside the
    model's range (BiphasicRangeError) gives a row of NaN with an empty ``state`` and
    ``event`` 'out_of_range' instead of stopping the profile.
    """
    pts = [(float(n), float(z)) for n, z in waypoints_n_z]
    if len(pts) < 2:
        raise ValueError("a profile needs at least two waypoints")
    fam = _family(rod)
    rows = []
    for stage, (a, b) in enumerate(zip(pts[:-1], pts[1:], strict=True)):
        qa, qb = _to_plane(rod, *a), _to_plane(rod, *b)
        for t, end in _segment_parameters(rod, fam, qa, qb, step):
            if rows and t == 0.0 and stage > 0:
                continue  # the previous segment's last row
            n = a[0] + t * (b[0] - a[0])
            z = a[1] + t * (b[1] - a[1])
            try:
                st = (equilibrium(rod, n, z) if end is None
                      else _boundary_state(rod, n, z, end))
            except BiphasicRangeError:
                st = _out_of_range_state(n, z)
            rows.append((stage, st, end is not None))
    events = []
    for i, (_, st_i, on_boundary) in enumerate(rows):
        ev = "out_of_range" if st_i.state == "" else ""
        if on_boundary:
            before = rows[i - 1][1].state == "mixed" if i > 0 else False
            after = rows[i + 1][1].state == "mixed" if i + 1 < len(rows) else False
            ev = "injection" if after and not before else ("absorption" if before and not after
                                                           else "")
        events.append(ev)
    states = [r[1] for r in rows]
    out = {
        "stage": np.array([r[0] for r in rows], dtype=int),
        "n": np.array([s.n for s in states]),
        "z": np.array([s.z for s in states]),
    }
    out["n_over_n0"] = out["n"] / rod.n0
    out["z_over_L"] = out["z"] / rod.length
    for key in ("torque", "tension", "energy", "alpha"):
        out[key] = np.array([getattr(s, key) for s in states])
    out["state"] = np.array([s.state for s in states], dtype=str)
    for key in ("kappa_plus", "tau_plus", "kappa_minus", "tau_minus",
                "energy_plus", "energy_minus", "energy_mixed"):
        out[key] = np.array([getattr(s, key) for s in states])
    out["torque_plateau_eq6"] = plateau_torque_eq6(rod, out["z"])
    out["event"] = np.array(events, dtype=str)
    return {k: out[k] for k in PROFILE_COLUMNS}


# ------------------------------------------------------------------ phase diagram


def contact_line(rod: BiphasicRod):
    """The tie line on which τ− = 0, as its two ends ((n/n0, z/L) of the (−) end, which is
    at z = 0, and of the (+) end). Below it the (−) helix would have a negative
    extension: the self-contact limit of the paper's Fig. 1(b)."""
    x = tl.tie_at_height(_family(rod), "minus", 0.0)
    return (float(x[tl.W_MINUS]), 0.0), (float(x[tl.W_PLUS]), float(x[tl.U_PLUS]))


def phase_diagram(rod: BiphasicRod, z_over_L_values) -> dict[str, np.ndarray]:
    """The mixed region's boundaries and the self-contact line at each height z/L.

    n_over_n0_upper: the α → 1⁻ boundary (the (+) end of the tie line whose (+) helix has
    extension z/L), n_over_n0_lower: the α → 0⁺ boundary, n_over_n0_contact: the τ− = 0
    line inside the mixed region (NaN above its top). torque_/tension_upper/lower: the
    loads on the boundaries, N·mm and N. NaN where the two-helix family does not reach.
    n/n0 is chirality independent.
    """
    zl = np.asarray(z_over_L_values, dtype=float).ravel()
    fam = _family(rod)
    (cw0, _), (cw1, cu1) = contact_line(rod)
    out = {k: np.full(zl.shape, np.nan) for k in PHASE_DIAGRAM_COLUMNS}
    out["z_over_L"] = zl.copy()
    for i, u in enumerate(zl):
        for end, col_n, col_m, col_t, wcol in (
            ("plus", "n_over_n0_upper", "torque_upper", "tension_upper", tl.W_PLUS),
            ("minus", "n_over_n0_lower", "torque_lower", "tension_lower", tl.W_MINUS),
        ):
            x = tl.tie_at_height(fam, end, float(u))
            if x is None:
                continue
            m, t = he.gradient(x[0], x[1], 1.0, rod.gamma, rod.u0)
            out[col_n][i] = x[wcol]
            out[col_m][i] = rod.chirality * rod.torque_scale * m
            out[col_t][i] = rod.tension_scale * t
        if 0.0 <= u <= cu1:
            out["n_over_n0_contact"][i] = cw0 + (cw1 - cw0) * u / cu1
    return out


# ------------------------------------------------------------------ result files


def _format(v) -> str:
    if isinstance(v, str):
        return v
    if isinstance(v, int | np.integer):
        return str(int(v))
    v = float(v)
    return "" if math.isnan(v) else repr(v)


def _write_csv(path: Path, table: dict[str, np.ndarray]) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    cols = list(table)
    tmp = path.with_suffix(path.suffix + ".tmp")
    with open(tmp, "w", newline="", encoding="utf-8") as fh:
        wr = csv.writer(fh)
        wr.writerow(cols)
        for i in range(len(table[cols[0]])):
            wr.writerow([_format(table[c][i]) for c in cols])
    tmp.replace(path)  # atomic: a reader never sees half a file
    return path


def default_z_over_L_grid(rod: BiphasicRod) -> np.ndarray:
    """The heights of results/phase_diagram.csv: 100 values across (0, 1), 99 equally
    spaced plus the top of the τ− = 0 line (where it meets the α → 1⁻ boundary)."""
    top = contact_line(rod)[1][1]
    return np.union1d(np.linspace(0.005, 0.995, 99), [top])


def write_biphasic_results(case: Case, results_dir, *, step: float = 0.005,
                           z_over_L_values=None) -> list[Path]:
    """Compute the biphasic model for the case and write, in ``results_dir``:

    biphasic.csv                 along the case's protocol (PROFILE_COLUMNS)
    phase_diagram.csv            the case's rod at ``z_over_L_values`` (default 100
                                 heights in (0, 1), see default_z_over_L_grid, and
                                 the heights z/L of the protocol's waypoints),
                                 PHASE_DIAGRAM_COLUMNS
    biphasic_paper_profiles.csv  the paper's rod unwound from n0 to −n0 at the z/L of
                                 its Fig. 2 (0.93, 0.88, 0.82), PROFILE_COLUMNS
    Returns the paths written; nothing is written for a straight rod (radius = 0), which
    has no (+)/(−) states.
    """
    results_dir = Path(results_dir)
    if case.geometry.straight:
        return []
    rod = BiphasicRod.from_case(case)
    L = rod.length
    waypoints = [(n, zl * L) for n, zl in case.protocol.waypoints(case.geometry)]
    written = [_write_csv(results_dir / "biphasic.csv", profile(rod, waypoints, step))]
    if z_over_L_values is None:
        # the protocol's own heights too, so that a horizontal trajectory's boundary
        # points are rows of the table, not interpolated between them
        own = [zl for _, zl in case.protocol.waypoints(case.geometry) if 0.0 < zl < 1.0]
        zl = np.union1d(default_z_over_L_grid(rod), own)
    else:
        zl = z_over_L_values
    written.append(_write_csv(results_dir / "phase_diagram.csv", phase_diagram(rod, zl)))
    paper = paper_rod()
    parts = [profile(paper, [(paper.n0, z * paper.length), (-paper.n0, z * paper.length)],
                     step) for z in PAPER_Z_OVER_L]
    merged = {k: np.concatenate([p[k] for p in parts]) for k in PROFILE_COLUMNS}
    written.append(_write_csv(results_dir / "biphasic_paper_profiles.csv", merged))
    return written
