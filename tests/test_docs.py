"""Pages of docs/ that are made from the code stay equal to it."""

from __future__ import annotations

from pathlib import Path

import pytest

from cosim.teleop.builtin import BUILTIN_FMUS
from cosim.teleop.reference import reference_markdown

DOCS = Path(__file__).resolve().parents[1] / "docs"


@pytest.mark.fmu
def test_fmu_reference_equals_the_built_fmus(builtin_fmus):
    page = reference_markdown({name: builtin_fmus[name] for name in BUILTIN_FMUS})
    committed = (DOCS / "fmu-reference.md").read_text(encoding="utf-8")
    assert committed == page, "regenerate: python -m cosim.teleop.reference > docs/fmu-reference.md"
    for name in BUILTIN_FMUS:
        assert f"## {name}\n" in committed


def test_cli_reference_equals_the_parser():
    """docs/cli.md is every command's --help (description, arguments, exit codes)."""
    from cosim.cli.reference import reference_markdown as cli_markdown
    committed = (DOCS / "cli.md").read_text(encoding="utf-8")
    assert committed == cli_markdown(), "regenerate: python -m cosim.cli.reference > docs/cli.md"


def test_every_help_has_a_description_its_exit_codes_and_the_shipped_names(capsys):
    import argparse

    from cosim.cli import main
    from cosim.cli.main import COMMANDS, TOPOLOGY_ARGUMENTS, build_parser
    from cosim.engine.catalog import catalog
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    assert len(sub.choices) == len(COMMANDS)
    for name, parser in sub.choices.items():
        assert main([name, "--help"]) == 0
        text = capsys.readouterr().out
        assert parser.description and "exit codes:\n  0 " in text, name
        takes = any(a.dest in TOPOLOGY_ARGUMENTS and not a.option_strings for a in parser._actions)
        assert takes == ("shipped topologies" in text), name
        if takes:
            assert all(t in text for t in catalog().topologies()), name
        assert all(a.help for a in parser._actions), (name, [a.dest for a in parser._actions if not a.help])
