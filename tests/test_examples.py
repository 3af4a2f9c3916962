"""The gallery's examples (examples/) run, each as its own process the way sphinx-gallery
runs it (from examples/, with a non-interactive matplotlib and an off-screen pyvista),
and each asserts its numbers against independent values: a failing check fails here.

The ci example (a 3D run of the whole protocol, minutes) and the example that reads its
solution.pvd are run by tests/test_unwind_ci.py, whose end-to-end run it is.
"""

import ast
import os
import runpy
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
SCRIPTS = sorted(EXAMPLES.glob("*.py"))
# examples run by another test, and that test's file
RUN_ELSEWHERE = {
    "plot_4_ci_unwinding.py": "conftest.py",  # the suite's ci run, a session fixture
    "plot_5_solution_pvd.py": "test_unwind_ci.py",
}


def run_example(script: Path, examples_dir: Path, timeout: float = 1800):
    """Run one example script as sphinx-gallery would; returns the CompletedProcess."""
    env = dict(os.environ, MPLBACKEND="Agg", PYVISTA_OFF_SCREEN="true",
               HELIXFEM_EXAMPLES_DIR=str(examples_dir))
    return subprocess.run([sys.executable, script.name], cwd=EXAMPLES, env=env,
                          capture_output=True, text=True, timeout=timeout)


def run_example_in_process(script: Path, examples_dir: Path) -> dict:
    """Run one example in this process, as sphinx-gallery does; returns its globals
    (what the example computed, e.g. the Result of ``helixfem.run``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("HELIXFEM_EXAMPLES_DIR", str(examples_dir))
        mp.setenv("PYVISTA_OFF_SCREEN", "true")
        mp.chdir(EXAMPLES)
        try:
            return runpy.run_path(str(script), run_name="__main__")
        finally:
            plt.close("all")


def test_there_are_examples_and_each_is_run_by_a_test():
    assert len(SCRIPTS) >= 4
    for name, test in RUN_ELSEWHERE.items():
        assert (EXAMPLES / name).exists(), name
        assert name in (ROOT / "tests" / test).read_text(encoding="utf-8"), (name, test)


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.name)
def test_example_is_in_the_gallerys_format(script):
    """A docstring that opens with a title underlined by '=', text cells marked '# %%',
    and at least one assert: every example checks something."""
    source = script.read_text(encoding="utf-8")
    tree = ast.parse(source)
    doc = ast.get_docstring(tree, clean=False)
    assert doc, script.name
    title, underline = doc.strip().splitlines()[:2]
    assert title and set(underline) == {"="} and len(underline) >= len(title), script.name
    assert "\n# %%\n" in source
    assert any(isinstance(node, ast.Assert) for node in ast.walk(tree)), script.name


@pytest.mark.parametrize(
    "script", [s for s in SCRIPTS if s.name not in RUN_ELSEWHERE], ids=lambda p: p.name)
def test_example_runs_and_its_checks_pass(script, tmp_path):
    proc = run_example(script, tmp_path)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-4000:]
