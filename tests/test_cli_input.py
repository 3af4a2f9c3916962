"""The command line on bad input: exit status 2, one message, no traceback, nothing touched."""

import os
import subprocess
import sys

import pytest


def run_cli(*args, cwd=None):
    proc = subprocess.run(
        [sys.executable, "-m", "helixfem", *map(str, args)],
        capture_output=True, text=True, cwd=cwd, timeout=120,
    )
    return proc.returncode, proc.stdout, proc.stderr


def make_case(root, text):
    root.mkdir(parents=True, exist_ok=True)
    (root / "case.toml").write_text(text)
    return root


CASES = [
    ("broken toml", "[geometry\nradius = 3\n", "not valid TOML"),
    ("unknown key", "[geometry]\nradious = 3.9\n", "did you mean 'radius'"),
    ("wrong type", "[material]\nyoungs_modulus = 'five'\n", "[material] youngs_modulus"),
    ("out of range", "[material]\npoisson_ratio = 0.7\n", "poisson_ratio"),
    ("geometry", "[geometry]\nthickness = 9\n", "intersect itself"),
    ("path", "[protocol]\npath = [[9.5, 1.5]]\n", "path[0]"),
]


@pytest.mark.parametrize("command", ["mesh", "solve", "kirchhoff", "post", "run", "compare"])
@pytest.mark.parametrize("label,text,words", CASES, ids=[c[0] for c in CASES])
def test_bad_case_exit_2(tmp_path, command, label, text, words):
    root = make_case(tmp_path / "case", text)
    results = root / "results"
    results.mkdir()
    (results / "history.csv").write_text("precious\n")
    code, out, err = run_cli(command, root)
    assert code == 2, (out, err)
    assert words in err
    assert "Traceback" not in err + out
    assert len(err.strip().splitlines()) == 1
    assert (results / "history.csv").read_text() == "precious\n"


def test_missing_case_directory(tmp_path):
    code, out, err = run_cli("mesh", tmp_path / "nope")
    assert code == 2 and "does not exist" in err and "Traceback" not in err


def test_case_directory_without_case_toml(tmp_path):
    code, out, err = run_cli("solve", tmp_path)
    assert code == 2 and "no case.toml" in err


@pytest.mark.skipif(os.geteuid() == 0, reason="root can write anywhere")
def test_unwritable_case_directory(tmp_path):
    root = make_case(tmp_path / "ro", "")
    root.chmod(0o500)
    try:
        code, out, err = run_cli("mesh", root)
    finally:
        root.chmod(0o700)
    assert code == 2 and "not writable" in err


def test_usage_error_is_exit_2():
    code, out, err = run_cli("frobnicate")
    assert code == 2 and "Traceback" not in err


def test_resume_and_overwrite_exclude_each_other(tmp_path):
    root = make_case(tmp_path / "c", "")
    code, out, err = run_cli("solve", root, "--resume", "--overwrite")
    assert code == 2


def test_mesh_that_does_not_match_the_case(tmp_path):
    """A mesh built from another case.toml is refused by solve, naming the mesh folder."""
    root = make_case(tmp_path / "c", "[geometry]\ncoils = 1.5\n[mesh]\norder = 1\n"
                     "core_divisions = 1\nelements_per_coil = 6\n")
    code, out, err = run_cli("mesh", root)
    assert code == 0, err
    (root / "case.toml").write_text("[geometry]\ncoils = 2.0\n[mesh]\norder = 1\n"
                                    "core_divisions = 1\nelements_per_coil = 6\n")
    code, out, err = run_cli("solve", root)
    assert code == 2 and "mesh" in err and "does not match" in err.replace("was not built",
                                                                           "does not match")
    assert "Traceback" not in err and not (root / "results" / "history.csv").exists()


def test_unwritable_results_location(tmp_path):
    """results/ that cannot be created (a file is in the way) is one clear error, even as
    root, for whom permission bits do not stop a write."""
    root = make_case(tmp_path / "c", "[geometry]\ncoils = 1.5\n")
    (root / "results").write_text("not a folder")
    code, out, err = run_cli("kirchhoff", root)
    assert code == 2 and "results" in err and "Traceback" not in err
    assert (root / "results").read_text() == "not a folder"
