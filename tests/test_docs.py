"""The documentation documents what exists: every case key (through the page generated
from the case schema), every subcommand, every page reachable, every relative link and
picture present, and no page citing files outside the project.

The site itself is built by `.ci/run` after the tests (sphinx-build -W: a broken
reference there is an error too); these checks need no Sphinx and run in seconds.
"""

import re
import sys
from pathlib import Path

import pytest

from helixfem.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
sys.path.insert(0, str(DOCS / "_ext"))

import helixfem_docs  # noqa: E402  (docs/_ext: the generator of the reference pages)

PAGES = sorted(DOCS.glob("*.md"))
LINK = re.compile(r"\]\(([^)\s]+)\)")  # Markdown links and images: [text](target)


def _subcommands():
    return helixfem_docs._subcommands(build_parser())


def test_the_case_file_page_lists_every_key_of_the_schema_under_its_table():
    text = helixfem_docs.case_key_tables()
    sections = dict(re.findall(r"### `\[(\w+)\]`\n(.*?)(?=\n### |\Z)", text, re.S))
    rows = helixfem_docs.schema_rows()
    assert rows, "the schema has no keys"
    for table, key, *_ in rows:
        assert f"| `{key}` |" in sections[table], (table, key)
    assert set(sections) == {table for table, *_ in rows}
    page = (DOCS / "case-file.md").read_text(encoding="utf-8")
    assert "{include} _generated/case-keys.md" in page


def test_the_case_file_page_says_which_keys_a_resume_may_change():
    from casemodel.case import resume_rows

    text = helixfem_docs.resume_key_table()
    for table, key, kind, _ in resume_rows():
        verdict = "may change" if kind == "run" else "refused"
        assert f"| `[{table}] {key}` | {verdict} |" in text, (table, key)
    page = (DOCS / "case-file.md").read_text(encoding="utf-8")
    assert "{include} _generated/resume-keys.md" in page


def test_the_generated_tables_escape_what_would_break_a_markdown_table():
    rows = [("t", "k", "x", "a | b", "|x| / y")]
    line = helixfem_docs.case_key_tables(rows).splitlines()[-1]
    # five cells: the pipes inside the values are escaped
    assert len(re.split(r"(?<!\\)\|", line.strip().strip("|"))) == 4


def test_defaults_are_written_as_in_case_toml():
    assert helixfem_docs.format_default(True) == "true"
    assert helixfem_docs.format_default("auto") == '"auto"'
    assert helixfem_docs.format_default(()) == "[]"
    assert helixfem_docs.format_default(0.004) == "0.004"


def test_every_subcommand_is_documented():
    guide = (DOCS / "getting-started.md").read_text(encoding="utf-8")
    reference = helixfem_docs.cli_reference()
    for name in _subcommands():
        assert f"`helixfem {name}" in guide, name
        assert f"### `helixfem {name}`" in reference, name
    assert "{include} _generated/cli.md" in guide


def test_the_generated_pages_are_written_where_the_pages_include_them(tmp_path):
    written = helixfem_docs.write_generated(tmp_path)
    assert [p.name for p in written] == ["case-keys.md", "resume-keys.md", "cli.md"]
    assert all(p.read_text(encoding="utf-8").strip() for p in written)


def test_every_page_is_in_the_index():
    index = (DOCS / "index.md").read_text(encoding="utf-8")
    toctree = re.search(r"```\{toctree\}(.*?)```", index, re.S).group(1)
    entries = {line.strip() for line in toctree.splitlines()
               if line.strip() and not line.strip().startswith(":")}
    pages = {p.stem for p in PAGES if p.name != "index.md"}
    assert pages <= entries, pages - entries
    assert "gallery/index" in entries


@pytest.mark.parametrize("page", [*PAGES, ROOT / "README.md", ROOT / "CHANGELOG.md"],
                         ids=lambda p: p.name)
def test_relative_links_and_pictures_exist(page):
    text = page.read_text(encoding="utf-8")
    for target in LINK.findall(text):
        if re.match(r"[a-z]+:", target) or target.startswith("#"):
            continue
        path = target.split("#")[0]
        if path.startswith("gallery/"):  # made by sphinx-gallery from examples/
            example = ROOT / "examples" / (Path(path).name + ".py")
            assert Path(path).name == "index" or example.exists(), (page.name, target)
            continue
        assert (page.parent / path).exists(), (page.name, target)


def test_no_page_cites_files_outside_the_project():
    files = [*PAGES, ROOT / "README.md", ROOT / "CHANGELOG.md",
             *(ROOT / "examples").glob("*.py")]
    for f in files:
        text = f.read_text(encoding="utf-8")
        assert "../shared" not in text and "shared/conventions" not in text, f.name


def test_pictures_in_the_docs_are_small():
    """The PNGs committed under docs/_static stay below 300 kB each (the repository
    carries them; the gallery's own figures are made by the build)."""
    pictures = sorted((DOCS / "_static").glob("*.png"))
    assert pictures
    for p in pictures:
        assert p.stat().st_size < 300_000, p.name


def _python_blocks(text: str) -> list[str]:
    return re.findall(r"```python\n(.*?)```", text, re.S)


@pytest.mark.parametrize("page", [ROOT / "README.md", DOCS / "getting-started.md",
                                  DOCS / "api.md"], ids=lambda p: p.name)
def test_the_python_quick_starts_use_the_api_that_exists(page):
    """Every ``helixfem.NAME`` and ``result.NAME`` in a page's Python blocks is part of
    the public API (helixfem.__all__, the fields of helixfem.Result), every keyword of
    helixfem.run is one of its parameters, and each block compiles. (The ci example in
    the gallery runs the same calls; tests/test_unwind_ci.py runs it.)"""
    import dataclasses
    import inspect

    import helixfem

    blocks = _python_blocks(page.read_text(encoding="utf-8"))
    assert blocks, page.name
    fields = {f.name for f in dataclasses.fields(helixfem.Result)}
    run_parameters = set(inspect.signature(helixfem.run).parameters)
    for block in blocks:
        compile(block, page.name, "exec")
        for name in re.findall(r"\bhelixfem\.(\w+)", block):
            assert name in helixfem.__all__, (page.name, name)
        for name in re.findall(r"\bresult\.(\w+)", block):
            assert name in fields, (page.name, name)
        for call in re.findall(r"helixfem\.run\(([^)]*)\)", block):
            for keyword in re.findall(r"(\w+)=", call):
                assert keyword in run_parameters, (page.name, keyword)


def test_every_benchmark_script_is_on_the_benchmarks_page():
    page = (DOCS / "benchmarks.md").read_text(encoding="utf-8")
    for script in sorted((ROOT / "benchmarks").glob("*.py")):
        assert f"`{script.name}`" in page, script.name
