"""Shared pytest fixtures.

``builtin_fmus``: the built-in FMUs, built once per test session into a
temporary folder (never the user's cache), as ``{name: pathlib.Path}``.
``builtin_dir``: ``COSIM_FMU_DIR`` pointed at that folder for one test.
"""

from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def builtin_fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Build all built-in FMUs once per session; return ``{name: path}``."""
    from cosim.teleop.builtin import build_all

    return build_all(tmp_path_factory.mktemp("fmus"))


@pytest.fixture()
def builtin_dir(builtin_fmus, monkeypatch) -> Path:
    """Point cosim.teleop.builtin's cache at the session's FMUs (inherited by Dask worker processes)."""
    folder = next(iter(builtin_fmus.values())).parent
    monkeypatch.setenv("COSIM_FMU_DIR", str(folder))
    return folder
