"""The layers are one-way: `lint-imports` checks pyproject.toml's [tool.importlinter]
contract (casemodel → mesh → solver → kirchhoff → postprocess → helixfem, each package
importing only those before it), function-level imports included."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def lint_imports(root: Path) -> subprocess.CompletedProcess:
    exe = shutil.which("lint-imports") or str(Path(sys.executable).parent / "lint-imports")
    return subprocess.run([exe, "--no-cache"], cwd=root, capture_output=True, text=True,
                          timeout=300)


def test_no_package_imports_a_layer_above_it():
    proc = lint_imports(ROOT)
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-2000:]
    assert "1 kept, 0 broken" in proc.stdout


@pytest.fixture
def tree_with_an_upward_import(tmp_path):
    """A copy of the packages in which mesh/ imports the app, as a slip would."""
    for name in ("casemodel", "mesh", "solver", "kirchhoff", "postprocess", "helixfem"):
        shutil.copytree(ROOT / name, tmp_path / name,
                        ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    tube = tmp_path / "mesh" / "tube.py"
    tube.write_text(tube.read_text(encoding="utf-8") + "\n\ndef _slip():\n"
                    "    from helixfem.stages import mesh_stage\n\n    return mesh_stage\n",
                    encoding="utf-8")
    return tmp_path


def test_an_import_of_the_app_from_mesh_breaks_the_contract(tree_with_an_upward_import):
    proc = lint_imports(tree_with_an_upward_import)
    assert proc.returncode != 0
    assert "mesh.tube -> helixfem.stages" in proc.stdout, proc.stdout[-4000:]
