"""Fixtures shared by test modules: the suite's one end-to-end 3D run of cases/ci.

The run is made once per test session (tests/test_unwind_ci.py checks it end to end;
tests/test_branch.py starts a vertical trajectory from its states).
"""

import os
import shutil
from pathlib import Path

import pytest
from test_examples import run_example_in_process

import helixfem
from postprocess.tables import read_table

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


@pytest.fixture(scope="session")
def ci_result(tmp_path_factory):
    """The finished run as ``helixfem.run`` returns it. The run is the gallery's ci
    example (examples/plot_4_ci_unwinding.py: ``helixfem.run`` of cases/ci, with a few
    checks of its own), run in this process into a fresh HELIXFEM_EXAMPLES_DIR/ci —
    where .ci/run leaves it for the documentation's gallery, which reads it back — or
    into a temporary folder. HELIXFEM_CI_RUN names the directory of an earlier run of
    cases/ci to check instead of running it again (when working on these checks)."""
    reuse = os.environ.get("HELIXFEM_CI_RUN")
    if reuse:
        return helixfem.open_results(reuse)
    examples_dir = Path(os.environ.get("HELIXFEM_EXAMPLES_DIR")
                        or tmp_path_factory.mktemp("examples"))
    shutil.rmtree(examples_dir / "ci", ignore_errors=True)  # it would read that one back
    example = run_example_in_process(EXAMPLES / "plot_4_ci_unwinding.py", examples_dir)
    return example["result"]


@pytest.fixture(scope="session")
def ci_run(ci_result):
    """The finished run's directory, summary.json and history, read from the files."""
    import json

    case_dir = ci_result.directory
    summary = json.loads((case_dir / "results" / "summary.json").read_text())
    history = read_table(case_dir / "results" / "history.csv")
    return case_dir, summary, history
