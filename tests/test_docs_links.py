"""Every ``docs/NAME.md`` (and ``#anchor``) the package's messages and docstrings name exists."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LINK = re.compile(r"docs/([A-Za-z0-9_.-]+\.md)(#[a-z0-9-]+)?")


def slug(heading: str) -> str:
    """GitHub's anchor of a Markdown heading: lower case, punctuation dropped, spaces as ``-``."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def anchors(page: Path) -> set[str]:
    return {"#" + slug(m.group(1)) for m in re.finditer(r"^#+\s+(.*)$", page.read_text(), re.M)}


def test_every_docs_link_in_the_package_exists():
    found = []
    for src in (ROOT / "orchestration" / "cosim").rglob("*.py"):
        for m in LINK.finditer(src.read_text(encoding="utf-8")):
            found.append((src.relative_to(ROOT), m.group(1), m.group(2)))
    assert any(anchor for _, _, anchor in found)          # the check of anchors is not empty
    for src, page, anchor in found:
        path = ROOT / "docs" / page
        assert path.is_file(), f"{src} names docs/{page}, which does not exist"
        if anchor:
            assert anchor in anchors(path), f"{src} names docs/{page}{anchor}: no such heading"


def test_slug_is_githubs():
    assert slug("Value types") == "value-types"
    assert slug("One FMU alone: `cosim run X.fmu`") == "one-fmu-alone-cosim-run-xfmu"
    assert slug("FMI 3.0 FMUs") == "fmi-30-fmus"
