"""Dask workers that share nothing with the client but the scheduler: FMUs by content, one cosim version.

FMUs travel as bytes in a worker plugin (:class:`FmuCache`), one per FMU
content, named ``cosim-fmu-SHA256`` and registered as *idempotent*. The
scheduler keeps registered plugins and runs them on every worker that joins
or restarts later, and it ignores a second registration of a name it holds.
Before sending, :func:`ship_fmus` asks every worker which contents it already
has, so a warm cluster receives nothing: each FMU content goes to each
worker once. A worker writes the bytes to its own scratch folder
(``LOCAL_DIRECTORY/cosim-fmus/SHA256/NAME.fmu``), checks their sha256 and
records the file in this process (:func:`cosim.engine.packing.local_fmus`),
where a point finds it.

:func:`check_versions` refuses a scheduler or workers whose
``cosim.__version__`` differs from this process's (results of two versions
are not one sweep). The scheduler needs cosim too: Dask unpickles the task
graph there.
"""

from __future__ import annotations

import hashlib
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

from distributed.diagnostics.plugin import WorkerPlugin

from cosim.engine.packing import cosim_version, local_fmus
from cosim.engine.structure.topology import Problem, TopologyError

__all__ = ["FmuCache", "ShipReport", "ship_fmus", "check_versions", "PLUGIN_PREFIX"]

PLUGIN_PREFIX = "cosim-fmu-"
_FOLDER = "cosim-fmus"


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
        local_fmus()[self.sha256] = target
        self.data = b""      # this worker's copy is on disk; the scheduler keeps the bytes for others


def _worker_state() -> dict:
    """What a worker reports before a sweep: its cosim version and the FMU contents it holds."""
    return {"version": cosim_version(), "fmus": sorted(local_fmus())}


def _where(address: str | None) -> str:
    return f"--scheduler {address}" if address else "Dask workers"


def check_versions(client, address: str | None = None) -> dict[str, dict]:
    """Every current worker's state; refuse a scheduler or workers of another cosim version.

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
        The scheduler or a worker cannot run cosim, or runs another version:
        each named, with both versions (bad input, nothing run). Workers
        that join later are checked by each point they run.
    """
    mine = cosim_version()
    problems = []
    try:   # the scheduler unpickles the task graph, so it runs cosim too
        theirs = client.run_on_scheduler(cosim_version)
    except Exception as exc:  # noqa: BLE001 - any failure to run cosim there is the message
        problems.append(Problem(_where(address), f"the scheduler cannot run cosim: "
                                f"{type(exc).__name__}: {exc}", None,
                                f"install cosim {mine} where the scheduler runs (Dask unpickles "
                                "the tasks there)"))
    else:
        if theirs != mine:
            problems.append(Problem(_where(address), f"the scheduler runs cosim {theirs}, this client "
                                    f"cosim {mine}", None, f"install cosim {mine} where the scheduler runs"))
    states = client.run(_worker_state, on_error="return")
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
