"""Shared pytest fixtures.

``builtin_fmus``: the built-in FMUs, built once per test run into a
temporary folder (never the user's cache), as ``{name: pathlib.Path}``.
``builtin_dir``: ``COSIM_FMU_DIR`` pointed at that folder for one test.
"""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def builtin_fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Build all built-in FMUs once per test run; return ``{name: path}``.

    The pytest-xdist workers share one folder (the run's base temporary folder's parent, which
    every worker's lies in): the first worker builds under the build folder's lock, the others
    find the FMUs current (:func:`cosim.teleop.builtin.fmu_path`).
    """
    from cosim.teleop.builtin import build_all

    if os.environ.get("PYTEST_XDIST_WORKER"):
        folder = tmp_path_factory.getbasetemp().parent / "fmus"
        folder.mkdir(exist_ok=True)
    else:
        folder = tmp_path_factory.mktemp("fmus")
    return build_all(folder)


@pytest.fixture()
def builtin_dir(builtin_fmus, monkeypatch) -> Path:
    """Point cosim.teleop.builtin's cache at the session's FMUs (inherited by Dask worker processes)."""
    folder = next(iter(builtin_fmus.values())).parent
    monkeypatch.setenv("COSIM_FMU_DIR", str(folder))
    return folder


@pytest.fixture(scope="session")
def failing_fmu(tmp_path_factory) -> Path:
    """An FMU whose step fails (fmi2Error) after ``t_fail`` = 0.05 s (:data:`helpers.FAILING`)."""
    from helpers import FAILING, build_script_fmu

    return build_script_fmu(tmp_path_factory.mktemp("failing"), "Failing", FAILING)


class FormatterChildren:
    """This process's CSV formatter children, seen and ended through the OS (Linux's /proc)."""

    @staticmethod
    def pids(timeout: float = 10.0) -> list[int]:
        """Process ids of the live formatter children, waiting up to ``timeout`` s for one to
        appear (a child just forked shows this process's command line until it has started)."""
        deadline = time.monotonic() + timeout
        while True:
            kids = []
            for task in Path("/proc/self/task").iterdir():
                kids += [int(pid) for pid in (task / "children").read_text().split()]
            found = [pid for pid in kids if FormatterChildren._live_formatter(pid)]
            if found or time.monotonic() > deadline:
                return found
            time.sleep(0.01)

    @staticmethod
    def _live_formatter(pid: int) -> bool:
        try:
            return (b"_csvformat" in Path(f"/proc/{pid}/cmdline").read_bytes()
                    and "\nState:\tZ" not in Path(f"/proc/{pid}/status").read_text())
        except FileNotFoundError:       # ended meanwhile
            return False

    @staticmethod
    def kill(pid: int) -> None:
        """SIGKILL ``pid`` and wait until it is dead (a zombie: its parent still reads the exit)."""
        os.kill(pid, signal.SIGKILL)
        deadline = time.monotonic() + 10.0
        while FormatterChildren._live_formatter(pid) and time.monotonic() < deadline:
            time.sleep(0.01)


@pytest.fixture()
def formatter_children() -> FormatterChildren:
    """The CSV formatter children of this process (:class:`FormatterChildren`)."""
    return FormatterChildren()
