"""A sweep file: a base case, the keys to vary, and the variants they make.

A sweep file is TOML, paths relative to the file::

    base = "../fig3"          # a case directory or a case.toml file
    output = "phase-sweep"    # folder holding one case directory per variant
    stages = ["kirchhoff"]    # which of mesh, solve, kirchhoff, post each variant runs
    mode = "grid"             # full grid of the varied values, or "zip" (same lengths)

    [set]                     # keys given the same value in every variant (optional)
    "rod.elements_per_coil" = 24

    [vary]                    # a list, or a range: {start, stop, num} or {start, stop, step}
    "protocol.z_over_L" = [0.8, 0.85, 0.9]
    "geometry.coils" = { start = 4, stop = 10, num = 4 }

Keys are ``table.key`` of case.toml, plus the pseudo table ``trajectory`` of the paper's
vertical trajectories in the (n, z) plane (Fig. 1(b)): ``trajectory.n_over_n0``,
``trajectory.z_start`` and ``trajectory.z_end`` (heights as z/L). When they are given, the
variant's path is [[n0, z_start], [n, z_start], [n, z_end]] with n = n_over_n0·n0: stretch
at n0, unwind at z_start into the mixed state, then raise z at fixed n until the
perversion has gone. With ``trajectory.n_via_over_n0`` the unwinding first goes on to
n_via = n_via_over_n0·n0 and winds back to n: a rod with a nucleation barrier (the
Kirchhoff rod, the FE rod) may still be a metastable (+) helix at n, not yet mixed.

Everything here is checked before anything runs: bad input raises CaseError naming the
sweep file, the key and what is allowed.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

from casemodel.case import _TABLE_CLASSES, Case, CaseError, case_from_dict, physics_hash

__all__ = [
    "STAGES",
    "TRAJECTORY_KEYS",
    "Sweep",
    "Variant",
    "expand_values",
    "load_sweep",
    "sweep_from_dict",
    "trajectory_path",
    "variant_name",
]

STAGES = ("mesh", "solve", "kirchhoff", "post")
MODES = ("grid", "zip")
TOP_KEYS = ("base", "output", "stages", "mode", "set", "vary", "description")
TRAJECTORY_KEYS = {
    "n_over_n0": "winding n/n0 of the vertical segment",
    "z_start": "z/L at which the rod is unwound from n0 to n",
    "z_end": "z/L at the top of the vertical segment",
    "n_via_over_n0": "optional: unwind first to this n/n0, then wind back to n (to be sure "
                     "the perversion was injected, past the nucleation barrier)",
}
REQUIRED_TRAJECTORY_KEYS = ("n_over_n0", "z_start", "z_end")
RANGE_KEYS = ("start", "stop", "num", "step")


@dataclass(frozen=True)
class Variant:
    """One point of the sweep: its directory name, the varied values, the full case."""

    name: str
    values: dict  # varied dotted key -> value, in the order of the sweep file
    case: Case
    hash: str
    trajectory: dict | None  # {n_over_n0, z_start, z_end} or None


@dataclass(frozen=True)
class Sweep:
    file: Path
    base: Path  # the base case.toml
    output: Path  # the folder of the variants' case directories
    stages: tuple[str, ...]
    mode: str
    keys: tuple[str, ...]  # the varied keys
    fixed: dict  # the [set] keys
    variants: tuple[Variant, ...]
    description: str = ""


# ---------------------------------------------------------------------------- values


def _flatten(raw: dict, where: str, prefix: str = "", ranges: bool = False) -> dict:
    """``{"a": {"b": 1}}`` and ``{"a.b": 1}`` both give ``{"a.b": 1}``; a table whose keys
    are range keys (start, stop, ...) is a value when ``ranges``."""
    out = {}
    for key, value in raw.items():
        full = f"{prefix}{key}"
        is_range = ranges and isinstance(value, dict) and "start" in value
        if isinstance(value, dict) and not is_range:
            out.update(_flatten(value, where, f"{full}.", ranges))
        else:
            if full in out:
                raise CaseError(f"{where}: key '{full}' is given twice")
            out[full] = value
    return out


def _tidy(x: float) -> float:
    """Round a float made by linspace/arange to 12 significant digits (0.85, not
    0.8500000000000001), so that names, case files and hashes are the values a person wrote."""
    return float(f"{x:.12g}")


def expand_values(spec, where: str) -> list:
    """The list of values of one [vary] entry: a non-empty list, or a range table
    {start, stop, num} (num points, both ends included) or {start, stop, step}
    (start, start + step, ... up to stop included within 1e-9 of a step)."""
    if isinstance(spec, list):
        if not spec:
            raise CaseError(f"{where}: the list of values is empty")
        return list(spec)
    if not isinstance(spec, dict):
        raise CaseError(
            f"{where}: expected a list of values or a range {{start, stop, num}} or "
            f"{{start, stop, step}}, got {spec!r}"
        )
    unknown = [k for k in spec if k not in RANGE_KEYS]
    if unknown:
        raise CaseError(f"{where}: unknown range key '{unknown[0]}'; allowed: start, stop, "
                        "and one of num or step")
    for k in ("start", "stop"):
        v = spec.get(k)
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise CaseError(f"{where}: range '{k}' must be a finite number, got {v!r}")
    start, stop = spec["start"], spec["stop"]
    if ("num" in spec) == ("step" in spec):
        raise CaseError(f"{where}: a range takes exactly one of 'num' or 'step'")
    integral = isinstance(start, int) and isinstance(stop, int)
    if "num" in spec:
        num = spec["num"]
        if isinstance(num, bool) or not isinstance(num, int) or num < 1:
            raise CaseError(f"{where}: range 'num' must be an integer >= 1, got {num!r}")
        if num == 1:
            vals = [float(start)]
        else:
            vals = [start + (stop - start) * i / (num - 1) for i in range(num)]
    else:
        step = spec["step"]
        if isinstance(step, bool) or not isinstance(step, int | float) or step == 0 \
                or not math.isfinite(step) or (stop - start) * step < 0:
            raise CaseError(
                f"{where}: range 'step' must be a non-zero number going from start to stop, "
                f"got {step!r}"
            )
        count = math.floor((stop - start) / step + 1e-9) + 1
        if count > 100_000:
            raise CaseError(f"{where}: the range has {count} values, more than 100000")
        vals = [start + i * step for i in range(count)]
        integral = integral and isinstance(step, int)
    if integral and all(float(v).is_integer() for v in vals):
        return [int(round(v)) for v in vals]
    return [_tidy(float(v)) for v in vals]


def _check_key(key: str, where: str) -> tuple[str, str]:
    """Split 'table.key' and check that it names a case key (or a trajectory key)."""
    if key.count(".") != 1:
        raise CaseError(f"{where}: key '{key}' must be 'table.key', e.g. 'protocol.z_over_L'")
    table, name = key.split(".")
    if table == "trajectory":
        if name not in TRAJECTORY_KEYS:
            raise CaseError(f"{where}: unknown key '{key}'; trajectory keys: "
                            + ", ".join(f"trajectory.{k}" for k in TRAJECTORY_KEYS))
        return table, name
    if table not in _TABLE_CLASSES:
        raise CaseError(f"{where}: key '{key}': unknown table '{table}'; tables: "
                        + ", ".join([*_TABLE_CLASSES, "trajectory"]))
    names = [f.name for f in dataclasses.fields(_TABLE_CLASSES[table])]
    if name not in names:
        import difflib

        close = difflib.get_close_matches(name, names, n=1, cutoff=0.5)
        hint = f" (did you mean '{table}.{close[0]}'?)" if close else ""
        raise CaseError(f"{where}: unknown key '{key}'{hint}; keys of [{table}]: "
                        + ", ".join(names))
    return table, name


def _int_key(table: str, name: str) -> bool:
    if table == "trajectory":
        return False
    f = {f.name: f for f in dataclasses.fields(_TABLE_CLASSES[table])}[name]
    return isinstance(f.default, int) and not isinstance(f.default, bool)


# ---------------------------------------------------------------------------- names


def _format_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, str):
        return re.sub(r"[^A-Za-z0-9.+-]+", "-", v)
    return re.sub(r"[^A-Za-z0-9.+-]+", "-", repr(v))


def variant_name(values: dict) -> str:
    """Directory name of a variant from its varied values, e.g. ``coils=6__z_over_L=0.85``:
    each key by its last part (the full dotted key when two varied keys share a last part),
    values to 6 significant digits, keys in the order of the sweep file."""
    last = [k.split(".")[-1] for k in values]
    parts = []
    for key, short in zip(values, last, strict=True):
        label = short if last.count(short) == 1 else key
        parts.append(f"{label}={_format_value(values[key])}")
    return "__".join(parts) if parts else "base"


# ---------------------------------------------------------------------------- trajectory


def trajectory_path(coils: float, n_over_n0: float, z_start: float, z_end: float,
                    n_via_over_n0: float | None = None) -> list:
    """Waypoints [n, z/L] of a vertical trajectory: stretch to z_start at n0, unwind to
    n = n_over_n0·n0 at z_start (by way of n_via_over_n0·n0 when given), then raise z to
    z_end at that fixed n."""
    n = _tidy(n_over_n0 * coils)
    path = [[float(coils), float(z_start)]]
    if n_via_over_n0 is not None:
        path.append([_tidy(n_via_over_n0 * coils), float(z_start)])
    return [*path, [n, float(z_start)], [n, float(z_end)]]


# ---------------------------------------------------------------------------- loading


def _read_toml(path: Path, what: str) -> dict:
    if not path.exists():
        raise CaseError(f"{what} '{path}' does not exist")
    if path.is_dir():
        raise CaseError(f"{what} '{path}' is a directory, not a TOML file")
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise CaseError(f"{path}: cannot be read: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise CaseError(f"{path}: not valid TOML: {exc}") from None


def load_sweep(path: str | Path) -> Sweep:
    """Read and check a sweep file and build all its variants (nothing is run)."""
    path = Path(path)
    return sweep_from_dict(_read_toml(path, "sweep file"), path)


def _base_file(raw: dict, file: Path) -> Path:
    base = raw.get("base")
    if not isinstance(base, str) or not base:
        raise CaseError(f"{file}: 'base' must name a case directory or a case.toml file "
                        f"(relative to the sweep file), got {base!r}")
    p = (file.parent / base).resolve() if not Path(base).is_absolute() else Path(base)
    if p.is_dir():
        p = p / "case.toml"
    if not p.exists():
        raise CaseError(f"{file}: base = {base!r}: no case.toml at '{p}'")
    return p


def sweep_from_dict(raw: dict, file: Path) -> Sweep:
    """Build the sweep of ``raw`` (a parsed sweep file located at ``file``)."""
    file = Path(file)
    src = str(file)
    unknown = [k for k in raw if k not in TOP_KEYS]
    if unknown:
        raise CaseError(f"{src}: unknown key '{unknown[0]}'; allowed: {', '.join(TOP_KEYS)}")
    base = _base_file(raw, file)
    base_raw = _read_toml(base, "base case")

    output = raw.get("output")
    if not isinstance(output, str) or not output:
        raise CaseError(f"{src}: 'output' must name the folder of the variants, got {output!r}")
    out_dir = Path(output) if Path(output).is_absolute() else file.parent / output

    stages = raw.get("stages", ["kirchhoff"])
    if not isinstance(stages, list) or not stages or not all(isinstance(s, str) for s in stages):
        raise CaseError(f"{src}: 'stages' must be a non-empty list of {', '.join(STAGES)}")
    for s in stages:
        if s not in STAGES:
            raise CaseError(f"{src}: stages: unknown stage '{s}'; allowed: {', '.join(STAGES)}")
    if len(set(stages)) != len(stages):
        raise CaseError(f"{src}: stages: a stage is listed twice: {stages}")
    stages = tuple(s for s in STAGES if s in stages)  # always in the order of the data flow

    mode = raw.get("mode", "grid")
    if mode not in MODES:
        raise CaseError(f"{src}: mode = {mode!r}: allowed 'grid' or 'zip'")
    description = raw.get("description", "")
    if not isinstance(description, str):
        raise CaseError(f"{src}: 'description' must be a string")

    fixed_raw = raw.get("set", {})
    vary_raw = raw.get("vary", {})
    for name, t in (("set", fixed_raw), ("vary", vary_raw)):
        if not isinstance(t, dict):
            raise CaseError(f"{src}: '{name}' must be a table [{name}]")
    fixed = _flatten(fixed_raw, f"{src}: [set]")
    vary = _flatten(vary_raw, f"{src}: [vary]", ranges=True)
    if not vary:
        raise CaseError(f"{src}: [vary] is empty: name at least one key to vary")
    for key in fixed:
        _check_key(key, f"{src}: [set]")
    values: dict[str, list] = {}
    for key, spec in vary.items():
        where = f"{src}: [vary] '{key}'"
        table, name = _check_key(key, f"{src}: [vary]")
        if key in fixed:
            raise CaseError(f"{where} is also in [set]: give it in one place")
        vals = expand_values(spec, where)
        if _int_key(table, name):
            for v in vals:
                if isinstance(v, bool) or not isinstance(v, int):
                    raise CaseError(f"{where}: [{table}] {name} takes integers, got {v!r}")
        values[key] = vals
    keys = tuple(values)

    if mode == "zip":
        lengths = {k: len(v) for k, v in values.items()}
        if len(set(lengths.values())) != 1:
            raise CaseError(f"{src}: mode = 'zip' needs lists of one length, got "
                            + ", ".join(f"{k}: {n}" for k, n in lengths.items()))
        combos = [dict(zip(keys, c, strict=True)) for c in zip(*values.values(), strict=True)]
    else:
        combos = [{}]
        for k in keys:
            combos = [{**c, k: v} for c in combos for v in values[k]]
    if len(combos) > 10_000:
        raise CaseError(f"{src}: the sweep has {len(combos)} variants, more than 10000")

    variants = []
    names: dict[str, dict] = {}
    for combo in combos:
        name = variant_name(combo)
        if name in names:
            raise CaseError(
                f"{src}: variants {names[name]} and {combo} get the same name '{name}': "
                "values must differ in their first 6 significant digits"
            )
        names[name] = combo
        variants.append(_build_variant(base_raw, fixed, combo, name, src))
    return Sweep(file=file, base=base, output=out_dir, stages=stages, mode=mode, keys=keys,
                 fixed=fixed, variants=tuple(variants), description=description)


def _build_variant(base_raw: dict, fixed: dict, combo: dict, name: str, src: str) -> Variant:
    raw = copy.deepcopy(base_raw)
    traj: dict = {}
    for key, value in [*fixed.items(), *combo.items()]:
        table, k = key.split(".")
        if table == "trajectory":
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise CaseError(f"{src}: '{key}' must be a number, got {value!r}")
            traj[k] = float(value)
            continue
        section = raw.setdefault(table, {})
        if not isinstance(section, dict):
            raise CaseError(f"{src}: base case: '{table}' is not a table")
        section[k] = value
    where = f"{src}: variant '{name}'"
    if traj:
        missing = [k for k in REQUIRED_TRAJECTORY_KEYS if k not in traj]
        if missing:
            raise CaseError(f"{src}: a vertical trajectory needs trajectory.{missing[0]} "
                            "(in [set] or [vary]); trajectory keys: "
                            + ", ".join(f"{k} ({d})" for k, d in TRAJECTORY_KEYS.items()))
        if raw.get("protocol", {}).get("path"):
            raise CaseError(f"{where}: protocol.path and trajectory.* exclude each other: "
                            "the trajectory makes the path")
        if not traj["z_end"] > traj["z_start"]:
            raise CaseError(f"{where}: trajectory.z_end = {traj['z_end']} must be above "
                            f"trajectory.z_start = {traj['z_start']} (z is raised)")
        coils = case_from_dict(raw, where).geometry.coils
        raw.setdefault("protocol", {})["path"] = trajectory_path(
            coils, traj["n_over_n0"], traj["z_start"], traj["z_end"],
            traj.get("n_via_over_n0"))
    case = case_from_dict(raw, where)
    return Variant(name=name, values=dict(combo), case=case, hash=physics_hash(case),
                   trajectory=traj or None)
