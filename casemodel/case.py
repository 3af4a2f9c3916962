"""The case model: ``case.toml`` loaded, completed with defaults and validated.

A case is a tree of frozen dataclasses, one per TOML table. Every key has a default
(the paper's rod, unwound at z/L = 0.82), so an empty ``case.toml`` is a valid case.
Each field carries its documentation and its admissible range in its metadata; the
loader checks types and ranges from there, so adding a key is adding a field.

This package is the lowest layer of the project: it imports no other package of it.
Errors in the input raise :class:`CaseError`, whose message names the key and what
is allowed (and whose ``key`` attribute holds it); the command line turns it into exit
status 2.
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = [
    "Case",
    "CaseError",
    "Geometry",
    "Material",
    "MeshSpec",
    "OutputSpec",
    "Protocol",
    "RodSpec",
    "SolverSpec",
    "case_hash",
    "physics_hash",
    "load_case",
    "case_from_dict",
    "case_to_dict",
    "default_case",
]


class CaseError(ValueError):
    """Bad input in a case: the message names the key or file and what is allowed.

    Parameters
    ----------
    message : str
        One line: where (file, table and key) and what is allowed.
    key : str or None
        The offending key as ``"table.key"`` (``"geometry.radius"``,
        ``"protocol.path[0]"``), the table's name for an unknown or malformed table, or
        None when the error is about a file or directory rather than a key.
    """

    def __init__(self, message: str, key: str | None = None):
        super().__init__(message)
        self.key = key


def _key(default, doc, *, check=None, allowed=None, kind=None, run_only="", physics=""):
    """A case key: default value, documentation, a range check ``check(value) -> bool``
    described by the string ``allowed``, and the accepted Python type(s) ``kind``.

    Every key is a physics key (one that changes the equilibria a run finds, so that
    ``--resume`` refuses a change of it) unless ``run_only`` says why it only changes
    how the run proceeds; ``physics`` may say why a key that looks run-only is not. A
    key added without either is a physics key: the safe side."""
    return field(
        default=default,
        metadata={"doc": doc, "check": check, "allowed": allowed, "kind": kind,
                  "run_only": run_only, "physics": physics},
    )


# why the step sizes are run-only keys: each state is an equilibrium of the same rod on
# the same path, whatever the step that reached it
_SAMPLED = "where the states are sampled along the same path, not what they are"

#: why the keys of a table change the equilibria, for the physics keys that say nothing
PHYSICS_TABLES = {
    "geometry": "the rod's natural shape",
    "material": "the rod's material law",
    "mesh": "the discretisation of the rod",
    "protocol": "the loading path",
    "solver": "the converged states",
    "output": "what is kept",
    "rod": "the Kirchhoff rod model (its discretisation and stretching stiffness)",
}

# the solver keys that change only the way Newton reaches a state: the converged states
# differ within the tolerance, and near a bifurcation Newton may reach another branch
_NEWTON_PATH = ("where Newton starts or how it moves: the converged states differ within "
                "the tolerance, and near a bifurcation it may reach another branch")
# the snap's descent keys: they only change which minimum a snap's descent may find, but
# that minimum is the state after the snap
_SNAP_MINIMUM = ("which minimum a snap's descent may find, the state after the snap: a "
                 "physics key to be safe")
# threads and the linear solver: the same equations, another order of the sums. Round-off
# may still change which steps the step control takes (two PARDISO runs of one case took
# 8 and 11 steps to the same end), but every state is an equilibrium of the same rod.
_ROUND_OFF = ("round-off only, far below the Newton tolerance (the steps taken may differ, "
              "each state is an equilibrium of the same rod): the same equations solved")


def _positive(x):
    return x > 0


def _nonneg(x):
    return x >= 0


# ---------------------------------------------------------------------------- tables


@dataclass(frozen=True)
class Geometry:
    """The natural (stress-free) helix. Lengths in mm."""

    radius: float = _key(3.9, "helix radius R0, mm (0: straight cylinder)",
                         check=_nonneg, allowed=">= 0")
    pitch: float = _key(4.7, "axial rise per coil P0, mm", check=_positive, allowed="> 0")
    thickness: float = _key(1.7, "diameter d of the circular cross-section, mm",
                            check=_positive, allowed="> 0")
    coils: float = _key(9.5, "natural winding number n0, turns; its sign is the chirality",
                        check=lambda x: x != 0, allowed="a non-zero number of turns")

    # -- derived quantities (docs/outputs.md) --
    @property
    def chirality(self) -> int:
        """+1 for a right-handed natural helix (n0 > 0), -1 for a left-handed one."""
        return 1 if self.coils > 0 else -1

    @property
    def c(self) -> float:
        """Axial rise per radian, P0/(2π), mm."""
        return self.pitch / (2 * math.pi)

    @property
    def straight(self) -> bool:
        return self.radius == 0

    @property
    def length(self) -> float:
        """Arclength L of the centerline, mm."""
        return 2 * math.pi * abs(self.coils) * math.hypot(self.radius, self.c)

    @property
    def z0(self) -> float:
        """Natural end-to-end height |n0| P0, mm."""
        return abs(self.coils) * self.pitch

    @property
    def kappa0(self) -> float:
        """Natural curvature R0/(R0² + c²), 1/mm."""
        return self.radius / (self.radius**2 + self.c**2)

    @property
    def tau0(self) -> float:
        """Natural torsion c/(R0² + c²), 1/mm (positive for both chiralities)."""
        return self.c / (self.radius**2 + self.c**2)

    @property
    def theta_max(self) -> float:
        """Helix parameter at the top end, 2π|n0|, rad."""
        return 2 * math.pi * abs(self.coils)

    @property
    def area(self) -> float:
        """Cross-section area π d²/4, mm²."""
        return math.pi * self.thickness**2 / 4

    @property
    def second_moment(self) -> float:
        """Second moment of area I = π d⁴/64, mm⁴."""
        return math.pi * self.thickness**4 / 64

    def min_coil_gap(self) -> float:
        """Smallest distance, mm, from a centerline point to the centerline one coil
        away (parameter offset in [π, 2π|n0|]); inf when there is no adjacent coil."""
        t_hi = min(3 * math.pi, self.theta_max)
        if self.straight or t_hi < math.pi:
            return math.inf
        n = 2001
        best = math.inf
        for i in range(n):
            t = math.pi + (t_hi - math.pi) * i / (n - 1)
            d2 = 2 * self.radius**2 * (1 - math.cos(t)) + (self.c * t) ** 2
            best = min(best, d2)
        return math.sqrt(best)


@dataclass(frozen=True)
class Material:
    """Neo-Hookean elastomer. Moduli in MPa."""

    youngs_modulus: float = _key(5.0, "Young's modulus E, MPa", check=_positive, allowed="> 0")
    poisson_ratio: float = _key(0.5, "Poisson ratio ν (0.5: incompressible)",
                                check=lambda x: -1 < x <= 0.5, allowed="in (-1, 0.5]")
    bulk_ratio: float = _key(
        2000.0,
        "bulk-to-shear modulus ratio K/μ used in place of infinity when ν = 0.5",
        check=lambda x: x >= 10, allowed=">= 10",
    )

    @property
    def shear_modulus(self) -> float:
        """μ = E / (2(1 + ν)), MPa."""
        return self.youngs_modulus / (2 * (1 + self.poisson_ratio))

    @property
    def bulk_modulus(self) -> float:
        """K = E / (3(1 − 2ν)), MPa; bulk_ratio·μ for ν = 0.5."""
        if self.poisson_ratio >= 0.5:
            return self.bulk_ratio * self.shear_modulus
        return self.youngs_modulus / (3 * (1 - 2 * self.poisson_ratio))


@dataclass(frozen=True)
class MeshSpec:
    """Resolution of the structured O-grid hexahedral mesh of the solid rod."""

    order: int = _key(2, "element order: 2 (27-node hexahedra) or 1 (8-node)",
                      check=lambda x: x in (1, 2), allowed="1 or 2")
    core_divisions: int = _key(2, "divisions of each side of the square core block",
                               check=lambda x: 1 <= x <= 32, allowed="an integer in [1, 32]")
    ring_divisions: int = _key(1, "radial divisions of the ring around the core",
                               check=lambda x: 1 <= x <= 32, allowed="an integer in [1, 32]")
    elements_per_coil: int = _key(
        24, "elements along the centerline per coil (per pitch length when straight)",
        check=lambda x: 1 <= x <= 1000, allowed="an integer in [1, 1000]")
    core_fraction: float = _key(0.5, "half-width of the core block over the section radius",
                                check=lambda x: 0.1 <= x <= 0.8, allowed="in [0.1, 0.8]")


@dataclass(frozen=True)
class Protocol:
    """Loading path in the (n, z/L) plane, and the step control along it.

    The path starts at the natural state (n0, z0/L); ``path`` lists the waypoints that
    follow. When ``path`` is empty the paper's protocol is used: stretch at n = n0 to
    ``z_over_L``, then unwind at that height to n = -n0.

    Step sizes are distances in the plane of the phase diagram, (n/|n0|, z/L).
    """

    z_over_L: float = _key(0.82, "height z/L of the paper's protocol (used when path is empty)",
                           check=_positive, allowed="> 0")
    path: tuple = _key((), "waypoints [[n, z_over_L], ...] after the natural state",
                       kind=(list, tuple))
    initial_step: float = _key(0.004, "first step, in (n/|n0|, z/L) units",
                               check=_positive, allowed="> 0",
                               run_only="the first step and the first after a snap, "
                               f"which also set how finely a snap is located: {_SAMPLED}")
    min_step: float = _key(1e-5, "smallest step before the run stops",
                           check=_positive, allowed="> 0",
                           run_only="when the follower gives up (and how finely a snap is "
                           "located): a run that stopped may continue with a smaller one")
    max_step: float = _key(0.02, "largest step", check=_positive, allowed="> 0",
                           run_only=f"how far apart the states may be: {_SAMPLED}")
    stretch_max_step: float = _key(
        0.0, "largest step on the segments at constant n (the stretch); 0: max_step",
        check=_nonneg, allowed=">= 0 (0: max_step)",
        run_only=f"max_step on the stretch: {_SAMPLED}")
    start_from: str = _key(
        "", "a case directory whose FE run of the same physics shares the start of this "
        "path (relative to this case's directory): the solve takes that run's states up "
        "to the last one with a frame on the shared path instead of solving them again "
        "(helixfem.branch); '': none",
        run_only="where the states on the shared path come from: they are the "
        "same equilibria, solved by the same solver")

    def waypoints(self, geometry: Geometry) -> list[tuple[float, float]]:
        """All vertices of the path as (n, z/L), starting with the natural state."""
        natural = (float(geometry.coils), geometry.z0 / geometry.length)
        if self.path:
            pts = [tuple(map(float, p)) for p in self.path]
        elif geometry.straight:
            pts = [(-float(geometry.coils), self.z_over_L)]
        else:
            pts = [(float(geometry.coils), self.z_over_L), (-float(geometry.coils), self.z_over_L)]
        out = [natural]
        for p in pts:
            if math.dist(p, out[-1]) > 1e-12:
                out.append(p)
        return out


@dataclass(frozen=True)
class SolverSpec:
    """Nonlinear and linear solver settings of the FE solver."""

    tolerance: float = _key(1e-8, "Newton tolerance on |residual| / reaction scale",
                            check=lambda x: 0 < x < 1, allowed="in (0, 1)",
                            physics="the converged states differ by up to the tolerance")
    max_iterations: int = _key(20, "Newton iterations before the step is cut",
                               check=lambda x: 1 <= x <= 200, allowed="an integer in [1, 200]",
                               run_only="Newton's budget per step: a step that needs more "
                               f"is cut, which changes {_SAMPLED}")
    linear_solver: str = _key("auto", "sparse direct solver: 'auto' is PARDISO's LDLᵀ "
                              "with its analysis kept when pypardiso is installed (else "
                              "SuperLU; the banded LU on the rod model's tangent)",
                              check=lambda x: x in ("auto", "superlu", "pardiso"),
                              allowed="'auto', 'superlu' or 'pardiso'",
                              run_only=f"{_ROUND_OFF} by another direct method")
    stability: bool = _key(True, "check the lowest eigenvalues of every reported state",
                           physics="without it unstable states are followed and reported, "
                           "and no snap is made")
    quadrature_order: int = _key(0, "Gauss order (0: the element's default)",
                                 check=lambda x: 0 <= x <= 10, allowed="an integer in [0, 10]",
                                 physics="another discrete model")
    predictor: str = _key(
        "quadratic",
        "load-step predictor: linear (linearised response to the clamp increment) or "
        "quadratic (plus the curvature fitted to the previous state; a resumed run is "
        "bit-for-bit only if the checkpoint keeps that state)",
        check=lambda x: x in ("linear", "quadratic"), allowed="'linear' or 'quadratic'",
        physics=_NEWTON_PATH)
    section_rotations: bool = _key(
        True, "the FE solvers move each cross-section by its exact rigid rotation and "
        "turn the centre line's chords as a rod's (solver.chart.rod_rotation_move) "
        "instead of by the linearised step",
        physics=_NEWTON_PATH)
    soft_mode_split: bool = _key(
        True, "from a state with one soft mode, correct a step first with that mode's "
        "amplitude split off as a scalar unknown (solver.newton.soft_mode_solve), then "
        "by the energy descent, then Newton", physics=_NEWTON_PATH)
    threads: int = _key(
        0, "threads evaluating the FE element kernels (0: the cores this process may use; "
        "PARDISO's threads are MKL_NUM_THREADS's)",
        check=lambda x: 0 <= x <= 256, allowed="an integer in [0, 256]",
        run_only=f"{_ROUND_OFF} by more or fewer threads")
    snap_iterations: int = _key(
        20000,
        "iteration budget of a snap's energy descent (the coarse fig3 rod's injection took "
        "more than 6 000; a descent stopped by the budget or interrupted resumes from its "
        "last saved iterate with --resume, with a new budget)",
        check=lambda x: 1 <= x <= 10**7, allowed="an integer in [1, 10000000]",
        run_only="the iteration budget of a snap's descent, which resumes from its saved "
        "iterate with a new budget")
    snap_softest_bulk_ratio: float = _key(
        200.0,
        "K/μ of the softest rod a snap's descent goes through first (then ×10 up to the "
        "rod's own; at or above half of it, the rod alone). On the default-mesh paper's rod "
        "the K/μ = 20 stage went back to the symmetric state on all three fig2 injections "
        "and K/μ = 200 alone carried each (fig2-z082's in its second round); on the ci rod "
        "20 is the faster start (166 against 237 iterations, the same minimum)",
        check=lambda x: 1 <= x <= 1e6, allowed="a number in [1, 1e6]",
        physics=_SNAP_MINIMUM)
    snap_seed: str = _key(
        "rod",
        "start of a snap's descent: 'rod', the Kirchhoff rod's state beyond the same event "
        "carried onto the mesh (kirchhoff.seed), kept where its descent ends stable, below "
        "the snap's start and with another perversion count, else the descent from the "
        "critical state; 'none', that descent alone",
        check=lambda x: x in ("rod", "none"), allowed="'rod' or 'none'",
        physics=_SNAP_MINIMUM)


@dataclass(frozen=True)
class OutputSpec:
    """What the solver writes."""

    vtu_every: int = _key(1, "write a VTU frame every k-th converged step (0: none)",
                          check=_nonneg, allowed=">= 0", run_only="which states get a frame")
    checkpoint_every: int = _key(1, "replace the checkpoint every k-th converged step",
                                 check=lambda x: x >= 1, allowed=">= 1",
                                 run_only="how often the checkpoint is replaced")


@dataclass(frozen=True)
class RodSpec:
    """Resolution of the Kirchhoff clamped-rod model."""

    # 72: M and T within 0.2% of 96 el./coil on the paper's protocol (second order,
    # benchmarks/rod_bench.py convergence); 24 is 3% off, 48 0.6%
    elements_per_coil: int = _key(72, "rod elements per coil",
                                  check=lambda x: 2 <= x <= 2000,
                                  allowed="an integer in [2, 2000]")
    stretch_factor: float = _key(
        100.0, "stretching stiffness of the rod over E·A (inextensible in the limit ∞)",
        check=lambda x: 1 <= x <= 1e8, allowed="in [1, 1e8]")


@dataclass(frozen=True)
class Case:
    geometry: Geometry = field(default_factory=Geometry)
    material: Material = field(default_factory=Material)
    mesh: MeshSpec = field(default_factory=MeshSpec)
    protocol: Protocol = field(default_factory=Protocol)
    solver: SolverSpec = field(default_factory=SolverSpec)
    output: OutputSpec = field(default_factory=OutputSpec)
    rod: RodSpec = field(default_factory=RodSpec)


_TABLE_CLASSES = {
    "geometry": Geometry,
    "material": Material,
    "mesh": MeshSpec,
    "protocol": Protocol,
    "solver": SolverSpec,
    "output": OutputSpec,
    "rod": RodSpec,
}


# ---------------------------------------------------------------------------- loading


def _suggest(name: str, valid) -> str:
    close = difflib.get_close_matches(name, list(valid), n=1, cutoff=0.5)
    return f" (did you mean '{close[0]}'?)" if close else ""


def _coerce(where: str, key: str, value: Any, default: Any, kind) -> Any:
    """Check the TOML type of ``value`` against the default's type; ints pass for floats.
    ``where`` starts the message, ``key`` ("table.key") is the error's key."""
    if kind is not None:
        if not isinstance(value, kind):
            raise CaseError(f"{where}: expected a list, got {type(value).__name__} {value!r}",
                            key)
        return value
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise CaseError(f"{where}: expected true or false, got {value!r}", key)
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise CaseError(f"{where}: expected an integer, got {value!r}", key)
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise CaseError(f"{where}: expected a number, got {value!r}", key)
        if not math.isfinite(value):
            raise CaseError(f"{where}: expected a finite number, got {value!r}", key)
        return float(value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise CaseError(f"{where}: expected a string, got {value!r}", key)
        return value
    raise AssertionError(f"no coercion for {where}")  # a schema bug, not bad input


def _build_table(table: str, raw: dict, source: str):
    cls = _TABLE_CLASSES[table]
    fields = {f.name: f for f in dataclasses.fields(cls)}
    values = {}
    for key, value in raw.items():
        where = f"{source}: [{table}] {key}"
        if key not in fields:
            raise CaseError(
                f"{source}: unknown key '{key}' in [{table}]{_suggest(key, fields)}; "
                f"valid keys: {', '.join(fields)}", f"{table}.{key}"
            )
        f = fields[key]
        value = _coerce(where, f"{table}.{key}", value, f.default, f.metadata["kind"])
        check = f.metadata["check"]
        if check is not None and not check(value):
            raise CaseError(f"{where} = {value!r} is out of range: allowed {f.metadata['allowed']}",
                            f"{table}.{key}")
        values[key] = value
    if "path" in values:
        values["path"] = _check_path(values["path"], f"{source}: [protocol] path")
    return cls(**values)


def _check_path(path, where: str) -> tuple:
    out = []
    for i, p in enumerate(path):
        ok = (
            isinstance(p, list | tuple)
            and len(p) == 2
            and all(isinstance(v, int | float) and not isinstance(v, bool) for v in p)
            and all(math.isfinite(v) for v in p)
        )
        if not ok:
            raise CaseError(
                f"{where}[{i}] = {p!r}: each waypoint must be [n, z_over_L], two numbers",
                f"protocol.path[{i}]"
            )
        out.append((float(p[0]), float(p[1])))
    return tuple(out)


def _validate(case: Case, source: str) -> None:
    g = case.geometry
    if not g.straight:
        if g.thickness >= 2 * g.radius:
            raise CaseError(
                f"{source}: [geometry] thickness = {g.thickness} must be below 2·radius = "
                f"{2 * g.radius}: the tube would intersect itself at the helix axis",
                "geometry.thickness"
            )
        gap = g.min_coil_gap()
        if gap <= g.thickness:
            raise CaseError(
                f"{source}: [geometry] adjacent coils are {gap:.4g} mm apart, not more than the "
                f"thickness {g.thickness}: increase pitch or decrease thickness",
                "geometry.pitch"
            )
    p = case.protocol
    if 0 < p.stretch_max_step < p.min_step:
        raise CaseError(
            f"{source}: [protocol] stretch_max_step must be 0 or >= min_step = "
            f"{p.min_step}, got {p.stretch_max_step}", "protocol.stretch_max_step")
    if p.min_step > p.initial_step or p.initial_step > p.max_step:
        raise CaseError(
            f"{source}: [protocol] steps must satisfy min_step <= initial_step <= max_step, "
            f"got {p.min_step}, {p.initial_step}, {p.max_step}",
            "protocol.min_step" if p.min_step > p.initial_step else "protocol.initial_step"
        )
    for i, (_n, zl) in enumerate(p.waypoints(g)[1:]):
        key = f"path[{i}]" if p.path else "z_over_L"
        if zl <= 0 or (not g.straight and zl >= 1):
            allowed = "0 < z/L < 1 on a helix" if not g.straight else "z/L > 0"
            raise CaseError(f"{source}: [protocol] {key} has z/L = {zl}: allowed {allowed}",
                            f"protocol.{key}")


def case_from_dict(raw: dict, source: str = "case.toml") -> Case:
    """Build and validate a case from a dict shaped like case.toml."""
    if not isinstance(raw, dict):
        raise CaseError(f"{source}: expected tables of keys")
    tables = {}
    for table, content in raw.items():
        if table not in _TABLE_CLASSES:
            raise CaseError(
                f"{source}: unknown table [{table}]{_suggest(table, _TABLE_CLASSES)}; "
                f"valid tables: {', '.join(_TABLE_CLASSES)}", table
            )
        if not isinstance(content, dict):
            raise CaseError(f"{source}: '{table}' must be a table [{table}], got {content!r}",
                            table)
        tables[table] = _build_table(table, content, source)
    case = Case(**tables)
    _validate(case, source)
    return case


def load_case(path: str | Path) -> Case:
    """Load a case: ``CASE/case.toml`` of a case directory, or a ``.toml`` file.

    Every key not given takes its default (the paper's rod), so an empty file is a
    valid case.

    Parameters
    ----------
    path : str or pathlib.Path
        A case directory holding ``case.toml``, or the path of a TOML file.

    Returns
    -------
    Case
        The validated case, completed with defaults.

    Raises
    ------
    CaseError
        The file is missing, unreadable or not TOML, or a key is unknown, of the wrong
        type or out of range; the message names the key and what is allowed, and
        ``CaseError.key`` holds it as ``"table.key"``.
    """
    path = Path(path)
    file = path / "case.toml" if path.is_dir() else path
    if not file.exists():
        where = f"case directory '{path}'" if file is not path else f"case file '{path}'"
        raise CaseError(f"{where}: no case.toml found (a case directory holds a case.toml)")
    try:
        text = file.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise CaseError(f"{file}: cannot be read: {exc}") from None
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CaseError(f"{file}: not valid TOML: {exc}") from None
    return case_from_dict(raw, str(file))


def default_case() -> Case:
    return case_from_dict({}, "<default case>")


def case_to_dict(case: Case) -> dict:
    """The full case, every key with its value, as plain data (TOML/JSON-able)."""
    out = {}
    for table in _TABLE_CLASSES:
        d = dataclasses.asdict(getattr(case, table))
        if "path" in d:
            d["path"] = [list(p) for p in d["path"]]
        out[table] = d
    return out


def case_hash(case: Case) -> str:
    """SHA-256 of the completed case (defaults filled), stable across key order."""
    import json

    blob = json.dumps(case_to_dict(case), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()


def physics_hash(case: Case) -> str:
    """SHA-256 of the case's physics keys (defaults filled; the keys ``resume_rows``
    calls "physics"), stable across key order: what a sweep knows a variant by. A change
    of a run-only key (threads, output, step control) leaves it, so that a sweep file
    given another run setting, or a newer helixfem with a new run-only key, continues
    its variants instead of removing their results and running them again."""
    import json

    data = case_to_dict(case)
    for table, cls in _TABLE_CLASSES.items():
        for f in dataclasses.fields(cls):
            if f.metadata["run_only"]:
                data[table].pop(f.name, None)
    blob = json.dumps(data, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()


def schema_rows():
    """(table, key, default, allowed, doc) for every key: the README's case table."""
    for table, cls in _TABLE_CLASSES.items():
        for f in dataclasses.fields(cls):
            yield table, f.name, f.default, f.metadata["allowed"] or "", f.metadata["doc"]


def resume_rows():
    """(table, key, kind, why) for every key: kind is "physics" (it changes the
    equilibria a run finds: ``--resume``, ``kirchhoff`` and ``post`` refuse results made
    with another value) or "run" (it only changes how the run proceeds: it may change
    on a resume, which records the change); why says so. The docs' table of what a
    resume accepts."""
    for table, cls in _TABLE_CLASSES.items():
        for f in dataclasses.fields(cls):
            run_only = f.metadata["run_only"]
            if run_only:
                yield table, f.name, "run", run_only
            else:
                yield table, f.name, "physics", f.metadata["physics"] or PHYSICS_TABLES[table]


def is_run_only(table: str, key: str) -> bool:
    """True when ``[table] key`` only changes how a run proceeds (see :func:`resume_rows`);
    False for a physics key, and for a key this version does not know (the safe side)."""
    cls = _TABLE_CLASSES.get(table)
    fields = {f.name: f for f in dataclasses.fields(cls)} if cls is not None else {}
    return key in fields and bool(fields[key].metadata["run_only"])
