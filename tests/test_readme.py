"""The README documents what exists: CI's command, every case key, every subcommand."""

from pathlib import Path

from casemodel.case import schema_rows
from helixfem.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")


def test_ci_runs_the_readme_test_command():
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    command = [line for line in ci.splitlines() if "pytest" in line]
    assert len(command) == 1
    assert command[0].strip() in README


def test_every_case_key_is_documented():
    for table, key, *_ in schema_rows():
        assert f"**[{table}]**" in README
        assert f"| `{key}` |" in README, key


def test_every_subcommand_is_documented():
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    for name in sub.choices:
        assert f"`helixfem {name}" in README, name
