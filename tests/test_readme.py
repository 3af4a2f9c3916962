"""The README is the front page: CI's test command as it runs, short, its links alive.

What the README used to carry in full — every case key, every subcommand — is checked
where it now lives, in the documentation (tests/test_docs.py)."""

from pathlib import Path

from helixfem.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")


def test_ci_runs_the_readme_test_command():
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    command = [line for line in ci.splitlines() if "pytest" in line]
    assert len(command) == 1
    assert command[0].strip() in README


def test_readme_is_a_front_page():
    """At most ~200 lines (the reference lives in docs/), with its two pictures and
    a link to each documentation page."""
    assert len(README.splitlines()) <= 200
    for picture in ("docs/_static/ci-loads.png", "docs/_static/ci-rod.png"):
        assert f"({picture})" in README
    for page in sorted((ROOT / "docs").glob("*.md")):
        if page.stem not in ("index", "changelog"):
            assert f"(docs/{page.name}" in README, page.name


def test_every_subcommand_is_named():
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    for name in sub.choices:
        assert f"`helixfem {name}" in README, name
