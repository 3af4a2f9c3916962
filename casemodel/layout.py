"""The layout of a case directory (docs/outputs.md): where each stage reads and writes.

Only paths: nothing here touches the disk. The app (helixfem.casedir) checks and
creates the directories before a stage runs.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

__all__ = ["CaseDir"]


@dataclass(frozen=True)
class CaseDir:
    """Paths of one case directory.

    Parameters
    ----------
    root : pathlib.Path
        The case directory, holding ``case.toml``.
    """

    root: Path

    @property
    def case_file(self) -> Path:
        return self.root / "case.toml"

    @property
    def mesh(self) -> Path:
        return self.root / "mesh"

    @property
    def results(self) -> Path:
        return self.root / "results"

    @property
    def plots(self) -> Path:
        return self.root / "plots"

    @property
    def report(self) -> Path:
        return self.root / "report.html"

    @property
    def run_json(self) -> Path:
        return self.root / "run.json"

    @property
    def history(self) -> Path:
        return self.results / "history.csv"

    @property
    def checkpoint(self) -> Path:
        return self.results / "checkpoint.npz"
