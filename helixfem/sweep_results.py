"""What a sweep's output folder holds, read back: :class:`SweepResult`.

Nothing is computed here: the table is the sweep.csv that ``helixfem sweep`` wrote
(one row per variant: its varied keys, its status and each model's summary;
docs/outputs.md), and each variant is a case directory that
:func:`helixfem.open_results` reads.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from helixfem.results import Result, open_results, read_result_table

__all__ = ["SweepResult", "open_sweep"]


@dataclass(frozen=True, repr=False)
class SweepResult:
    """The outputs of one sweep.

    Attributes
    ----------
    file : pathlib.Path
        The sweep file.
    directory : pathlib.Path
        Its output folder, which holds a case directory per variant.
    variants : tuple of str
        The variants' names, in the sweep's order (``z_over_L=0.82``, …).
    table : dict of str to numpy.ndarray, or None
        sweep.csv's columns, one entry per variant in that order: ``variant``, the varied
        keys, ``status`` ('ok', 'failed', 'interrupted', 'not run'), ``error``,
        ``seconds``, and each model's summary (``fe_injection_n_over_n0``,
        ``rod_torque_plateau``, …). Numeric columns are float arrays (NaN for empty
        cells). None before the sweep has run.
    """

    file: Path
    directory: Path
    variants: tuple[str, ...]
    table: dict[str, np.ndarray] | None

    def variant(self, name: str) -> Result:
        """The results of variant ``name`` (:func:`helixfem.open_results` of its case
        directory).

        Raises
        ------
        KeyError
            ``name`` is not a variant of this sweep.
        CaseError
            Its case directory does not exist yet or cannot be read.
        """
        if name not in self.variants:
            raise KeyError(f"{name!r} is not a variant of {self.file.name}: its variants "
                           f"are {', '.join(self.variants)}")
        return open_results(self.directory / name)

    def __repr__(self) -> str:
        if self.table is None:
            state = "not run"
        else:
            status = [str(s) for s in self.table.get("status", [])]
            state = ", ".join(f"{status.count(s)} {s}" for s in dict.fromkeys(status))
        return (f"SweepResult('{self.file}': {len(self.variants)} variants in "
                f"'{self.directory}', {state})")


def open_sweep(sweep_file: str | Path) -> SweepResult:
    """Read the outputs of a sweep that has run, or part-run (no computation).

    Parameters
    ----------
    sweep_file : str or pathlib.Path
        The sweep file (a base case and the keys to vary).

    Returns
    -------
    SweepResult
        sweep.csv's table (None when the sweep has not run) and the variants.

    Raises
    ------
    CaseError
        Bad input in the sweep file (the message names the key), or a sweep.csv that
        cannot be read.
    """
    from helixfem.sweep_spec import load_sweep

    sweep = load_sweep(sweep_file)
    return SweepResult(file=sweep.file, directory=sweep.output,
                       variants=tuple(v.name for v in sweep.variants),
                       table=read_result_table(sweep.output / "sweep.csv"))
