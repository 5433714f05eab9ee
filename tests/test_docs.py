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
