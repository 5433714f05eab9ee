"""Dask workers that share nothing with the client but the scheduler: FMUs by content, one cosim version.

FMUs travel as bytes in a worker plugin (:class:`FmuCache`), one per FMU
content, named ``cosim-fmu-SHA256`` and registered as *idempotent*. The
scheduler keeps registered plugins and runs them on every worker that joins
or restarts later, and it ignores a second registration of a name it holds.
Before sending, :func:`ship_fmus` asks every worker which contents it already
has, so a warm cluster receives nothing: each FMU content goes to each
worker once. A worker writes the bytes to its own scratch folder
(``LOCAL_DIRECTORY/cosim-fmus/SHA256/NAME.fmu``), checks their sha256 and
records the file in this process (:func:`local_fmus`), where a point finds it.

:func:`check_versions` refuses workers whose ``cosim.__version__`` differs
from this process's (results of two versions are not one sweep).
"""

from __future__ import annotations

import hashlib
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

from distributed.diagnostics.plugin import WorkerPlugin

from cosim.engine.structure.topology import Problem, TopologyError

__all__ = ["FmuCache", "ShipReport", "ship_fmus", "check_versions", "local_fmus", "PLUGIN_PREFIX",
           "cosim_version"]

PLUGIN_PREFIX = "cosim-fmu-"
_FOLDER = "cosim-fmus"
_LOCAL: dict[str, Path] = {}      # sha256 -> this process's copy (filled by FmuCache.setup)


def cosim_version() -> str:
    """``cosim.__version__`` of this process."""
    import cosim
    return cosim.__version__


def local_fmus() -> dict[str, Path]:
    """The FMUs shipped to this process: sha256 -> file (empty outside a worker)."""
    return _LOCAL


class FmuCache(WorkerPlugin):
    """One FMU's bytes; on each worker, written once to its scratch folder and recorded.

    Parameters
    ----------
    filename : str
        The FMU's file name on the client (``Mass.fmu``): kept, since messages name it.
    data : bytes
        Its content.
    sha256 : str
        ``hashlib.sha256(data).hexdigest()``, computed by the client.
    """

    idempotent = True

    def __init__(self, filename: str, data: bytes, sha256: str):
        self.filename = filename
        self.data = data
        self.sha256 = sha256
        self.name = PLUGIN_PREFIX + sha256

    def setup(self, worker) -> None:
        """Write the FMU under the worker's local directory (once) and record it."""
        target = Path(worker.local_directory) / _FOLDER / self.sha256 / self.filename
        if not target.is_file():
            digest = hashlib.sha256(self.data).hexdigest()
            if digest != self.sha256:
                raise ValueError(f"{self.filename}: received bytes of sha256 {digest}, "
                                 f"expected {self.sha256}")
            target.parent.mkdir(parents=True, exist_ok=True)
            tmp = target.with_suffix(".part")
            tmp.write_bytes(self.data)
            os.replace(tmp, target)
        _LOCAL[self.sha256] = target


def _worker_state() -> dict:
    """What a worker reports before a sweep: its cosim version and the FMU contents it holds."""
    return {"version": cosim_version(), "fmus": sorted(_LOCAL)}


def _where(address: str | None) -> str:
    return f"--scheduler {address}" if address else "Dask workers"


def check_versions(client, address: str | None = None) -> dict[str, dict]:
    """Every current worker's state; refuse workers of another cosim version.

    Parameters
    ----------
    client : dask.distributed.Client
    address : str, optional
        The scheduler address, for messages (``--scheduler ADDRESS``).

    Returns
    -------
    dict
        Worker address -> ``{"version": str, "fmus": [sha256, ...]}``.

    Raises
    ------
    TopologyError
        A worker that cannot run cosim, or runs another version: each named
        with both versions (bad input, nothing run).
    """
    mine = cosim_version()
    states = client.run(_worker_state, on_error="return")
    problems = []
    for worker, state in sorted(states.items()):
        if isinstance(state, BaseException):
            problems.append(Problem(_where(address), f"worker {worker} cannot run cosim: "
                                    f"{type(state).__name__}: {state}", None,
                                    f"install cosim {mine} on every worker"))
        elif state["version"] != mine:
            problems.append(Problem(_where(address), f"worker {worker} runs cosim {state['version']}, "
                                    f"this client cosim {mine}", None,
                                    f"install cosim {mine} on every worker, or run this client "
                                    f"with the workers' version"))
    if problems:
        raise TopologyError(problems)
    return states


@dataclass(frozen=True)
class ShipReport:
    """What :func:`ship_fmus` sent.

    Attributes
    ----------
    fmus : int
        FMU contents sent now (those some worker lacked).
    bytes : int
        Their total size (B); each worker that lacked them received this.
    seconds : float
        Wall time from the first send to every current worker having written
        them (s).
    workers : int
        Workers connected when it ran.
    """

    fmus: int
    bytes: int
    seconds: float
    workers: int


def ship_fmus(client, files: Mapping[str, Path], states: Mapping[str, dict] | None = None) -> ShipReport:
    """Send each FMU content that a current worker lacks, as an idempotent :class:`FmuCache`.

    Parameters
    ----------
    client : dask.distributed.Client
    files : mapping of str to Path
        sha256 -> the FMU file on this machine.
    states : mapping, optional
        :func:`check_versions`' result (asked again when not given).

    Returns
    -------
    ShipReport
    """
    states = states if states is not None else client.run(_worker_state)
    held = [set(s["fmus"]) for s in states.values()]
    missing = [sha for sha in files if not held or any(sha not in h for h in held)]
    t0 = time.perf_counter()
    size = 0
    for sha in missing:
        data = Path(files[sha]).read_bytes()
        size += len(data)
        client.register_plugin(FmuCache(Path(files[sha]).name, data, sha))
    return ShipReport(len(missing), size, time.perf_counter() - t0 if missing else 0.0, len(states))
