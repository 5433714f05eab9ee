"""Shared pytest fixtures.

``builtin_fmus``: the six built-in FMUs, built once per test session into a
temporary folder (never the user's cache), as ``{name: pathlib.Path}``.
"""

from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def builtin_fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Build all built-in FMUs once per session; return ``{name: path}``."""
    from cosim.teleop.builtin import build_all

    return build_all(tmp_path_factory.mktemp("fmus"))
