"""Sphinx extension of the helixfem documentation: reference pages generated from the code.

At ``builder-inited`` it writes, under ``docs/_generated/`` (not in git):

- ``case-keys.md``: one table per ``case.toml`` table, every key with its default, what
  is allowed and what it means, straight from the case schema (``schema_rows()``), so
  the case-file page cannot drift from the loader that validates the keys;
- ``cli.md``: the ``--help`` of ``helixfem`` and of each of its subcommands, from the
  same argparse parser the command uses.

The pages include them with MyST's ``{include}`` directive. tests/test_docs.py checks the
generated text against the schema and the parser.
"""

from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["case_key_tables", "cli_reference", "schema_rows", "write_generated", "setup"]

GENERATED = "_generated"


def schema_rows():
    """(table, key, default, allowed, doc) of every case key, from the case model."""
    from casemodel.case import schema_rows as rows

    return list(rows())


def format_default(value) -> str:
    """A default as it is written in case.toml (TOML literals: true, "auto", [])."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, list | tuple):
        return "[]" if not value else repr(list(value))
    return repr(value)


def format_allowed(allowed: str, default) -> str:
    """What a key accepts; keys without a range check are described by their type."""
    if allowed:
        return allowed
    if isinstance(default, bool):
        return "true or false"
    if isinstance(default, list | tuple):
        return "a list"
    return "any value of the default's type"


def _cell(text: str) -> str:
    # a literal '|' would end the Markdown table cell
    return str(text).replace("|", "\\|").replace("\n", " ")


def case_key_tables(rows=None) -> str:
    """Markdown: a heading and a table of keys for every case.toml table."""
    rows = schema_rows() if rows is None else rows
    out: list[str] = []
    table = None
    for name, key, default, allowed, doc in rows:
        if name != table:
            table = name
            out += ["", f"### `[{name}]`", "", "| key | default | allowed | meaning |",
                    "|---|---|---|---|"]
        out.append(f"| `{key}` | `{_cell(format_default(default))}` | "
                   f"{_cell(format_allowed(allowed, default))} | {_cell(doc)} |")
    return "\n".join(out).lstrip("\n") + "\n"


def _subcommands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def _help(parser: argparse.ArgumentParser, width: int = 88) -> str:
    # a fixed width: the page must not depend on the terminal that built it
    parser.formatter_class = lambda prog: argparse.HelpFormatter(prog, width=width)
    return parser.format_help().rstrip()


def cli_reference(parser: argparse.ArgumentParser | None = None) -> str:
    """Markdown: ``helixfem --help`` and each subcommand's ``--help`` as text blocks."""
    if parser is None:
        from helixfem.cli import build_parser

        parser = build_parser()
    out = ["### `helixfem`", "", "```text", _help(parser), "```"]
    for name, sub in _subcommands(parser).items():
        out += ["", f"### `helixfem {name}`", "", "```text", _help(sub), "```"]
    return "\n".join(out) + "\n"


def _write_if_changed(path: Path, text: str) -> None:
    # rewriting an unchanged file would make Sphinx re-read every page that includes it
    if not path.exists() or path.read_text(encoding="utf-8") != text:
        path.write_text(text, encoding="utf-8")


def write_generated(srcdir: str | Path) -> list[Path]:
    """Write the generated pages under ``srcdir/_generated``; returns their paths."""
    out = Path(srcdir) / GENERATED
    out.mkdir(exist_ok=True)
    pages = {"case-keys.md": case_key_tables(), "cli.md": cli_reference()}
    for name, text in pages.items():
        _write_if_changed(out / name, text)
    return [out / name for name in pages]


def setup(app):
    app.connect("builder-inited", lambda app: write_generated(app.srcdir))
    return {"parallel_read_safe": True, "parallel_write_safe": True}
