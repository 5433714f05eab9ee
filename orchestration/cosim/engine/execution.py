"""Run a :class:`~cosim.engine.structure.system.System`: instantiate, initialise, step, observe, report.

:func:`simulate` is the one entry point. It keeps the pieces apart
(libcosim style): the slaves (:mod:`cosim.engine.fmi.slave`) talk FMI, the master
algorithm (:mod:`cosim.engine.algorithm.algorithms`) moves values and steps, the observers
(:mod:`cosim.engine.observer.observers`) watch the signal bus and write files
(or keep the rows in memory, :mod:`cosim.engine.observer.memory`).

Hot path
--------
Per macro step the loop makes three Python calls: the algorithm's
:meth:`~cosim.engine.algorithm.algorithms.MasterAlgorithm.fast_step` (a loop over the
algorithm's actions, each FMI call an untyped ctypes call with its arguments bound once,
:func:`~cosim.engine.algorithm.algorithms.gauss_seidel_steps`
or :func:`~cosim.engine.algorithm.algorithms.jacobi_steps`; a variable macro step calls
:meth:`~cosim.engine.algorithm.algorithms.MasterAlgorithm.fast_step_at`, the same actions
as ``step_at(t, h)``), the bond and passivity books
(:class:`~cosim.engine.observer.books.EnergyBooks`, whose numbers
``summary.json`` reports up to the last finished step, normally or not), and
the recording (:class:`~cosim.engine.observer.observers.BlockRecording`: one raw row copied
as bytes). Each is the one implementation of what it does.

Errors
------
* :class:`~cosim.engine.errors.ConfigurationError` (bad variable, parameter, step,
  an algebraic loop that may not be iterated, a bad ``e0``) is *raised*:
  nothing was simulated (the CLI's exit 2).
* :class:`~cosim.engine.errors.FMUError` / :class:`~cosim.engine.errors.ConvergenceError`
  once the FMUs run end the run with ``RunResult.status == "failed"``;
  ``results.csv`` keeps every step finished before the failure and
  ``summary.json`` names the component, FMI function, status and time (the
  CLI's exit 3).
* :class:`~cosim.engine.errors.StopRequested` (an FMU asked to end the
  simulation: FMI 2.0 ``fmi2Discard`` with ``fmi2Terminated``, FMI 3.0
  ``terminateSimulation``) ends the run normally (``status == "ok"``, the
  CLI's exit 0) at the last communication point all components completed
  (``summary.json``'s ``t_end``): the files hold every recorded row up to it,
  and ``summary.json``'s ``ended_by`` names the component, FMI function and time.
* A file that cannot be written (disk full) ends the run the same way with a
  :class:`~cosim.engine.errors.RecordingError` naming the file; the CSV files
  then end with a whole line, both at the same row
  (:mod:`cosim.engine.observer.csvstream`).

Stop requests
-------------
An FMU may end the run (FMI 2.0 section 4.2.3: ``fmi2DoStep`` returns
``fmi2Discard`` and ``fmi2GetBooleanStatus(fmi2Terminated)`` is true; FMI 3.0:
``fmi3DoStep`` sets ``terminateSimulation``). The run then ends normally
(``status == "ok"``), and ``summary.json``'s ``ended_by`` names the
component, the time, the FMU's last successful time and the reason:

* the FMU made the step (FMI 2.0: ``fmi2LastSuccessfulTime`` is the step's
  end; FMI 3.0: status ``fmi3OK``): every component steps on to the end of
  that step (several base steps for a slower component's), its row is written
  (also off ``outputs.interval``) and the run ends there, as fmpy's ``simulate_fmu`` ends it (the slave notes the request in its
  ``stop_requests``, a list the time loop looks at after every step);
* the step was refused (FMI 2.0 ``fmi2LastSuccessfulTime`` before its end,
  FMI 3.0 ``fmi3Discard``): the run ends at the communication point the step
  started from, where every component is; the files keep every row up to
  and including it (its row is there when it falls on ``outputs.interval``).

Signals
-------
SIGINT and SIGTERM stop the run between two steps (:mod:`cosim.engine.interrupt`):
every row stepped so far goes to both CSV files (the last step is written
even when ``outputs.interval`` would skip it), ``summary.json`` says
``"status": "interrupted"`` with the same ``t_end`` as the files' last row,
and the extracted FMUs are removed.

Output folder
-------------
A run that writes files holds the folder's lock (:mod:`cosim.engine.outlock`)
from before its FMUs load until its files are complete; another live run's
lock is a :class:`~cosim.engine.outlock.FolderBusyError`. The folder's
``results.csv``, ``energy.csv`` and ``summary.json`` (and the plots
``results.png``, ``energy.png``, :mod:`cosim.engine.view.plots`) are this
run's or absent: those of an earlier run are removed when the lock is taken, and
``summary.json`` is written to a temporary file and renamed into place, so it
is complete JSON or not there.

Non-finite values and verdicts
------------------------------
A non-finite value read from an FMU (:class:`~cosim.engine.errors.NonFiniteError`,
:class:`~cosim.engine.observer.finite.FiniteGuard`) ends the run like an FMU
error, at the communication point where it was read; that point is neither
booked nor recorded. Each passivity entry of ``summary.json`` carries its
:class:`~cosim.engine.observer.verdict.Verdict` (``verdict``, ``residual_bound``,
``margin_lower``, ``margin_upper``, ...; ``passed`` is true only for
``passive``), bounded by :class:`~cosim.engine.observer.verdict.CouplingErrorObserver`.
"""

from __future__ import annotations

import json
import logging
import math
import os
import shutil
import tempfile
import time as _time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Mapping

from cosim.engine import archive, interrupt
from cosim.engine.algorithm.algorithms import Bus, MasterAlgorithm, make_algorithm
from cosim.engine.algorithm.coupling import transparency_cost
from cosim.engine.errors import (ConfigurationError, CosimError, FMUError, RecordingError,
                                 StopRequested)
from cosim.engine.observer.finite import FiniteGuard
from cosim.engine.observer.memory import MemoryRecording
from cosim.engine.observer.observers import BlockRecording, EnergyBooks
from cosim.engine.observer.verdict import (CouplingErrorObserver, coverage, decide,
                                           overall_verdict)
from cosim.engine.outlock import FolderLock
from cosim.engine.pacing import Pacer
from cosim.engine.fmi.importer import open_slave
from cosim.engine.structure.system import System, VarRef
from cosim.engine.structure.timegrid import end_time, multiple, step_multiples, time_grid

#: The engine's own messages: INFO one line per run (set-up and stepping times), DEBUG one per FMU.
LOG = logging.getLogger("cosim.engine")

__all__ = ["RunOptions", "RunResult", "simulate", "recorded_variables",
           "evaluate_e0"]


@dataclass
class RunOptions:
    """How to run (not what): output folder, progress, recording.

    Parameters
    ----------
    out_dir : Path or None
        Folder for ``results.csv``, ``energy.csv``, ``summary.json`` (created);
        None: no file is written.
    progress : bool
        Show a tqdm progress bar.
    record : bool
        Record the outputs and energies: ``results.csv`` and ``energy.csv``
        (with an ``out_dir``), the rows in memory (with ``memory``).
    memory : bool
        Keep the recorded rows in memory: ``RunResult.recording``
        (:class:`~cosim.engine.observer.memory.MemoryRecording`), the same numbers as the files.
    flush_interval : float
        Longest wall time (s) a recorded row stays in memory before it goes to
        disk (an FMU failure flushes everything; only a hard crash of this
        process can lose the last ``flush_interval``). 0 writes and flushes
        every row as it is made (crash-proof, slower).
    format_child : bool, optional
        Format the CSV text in a child process on the other core (default: on
        a multi-core machine); see :mod:`cosim.engine.observer.csvstream`.
    passivity_atol : float
        A passivity check passes when ``min_margin >= -passivity_atol`` (J).
    progress_callback : callable, optional
        ``callback(t, stop)`` (s) about 200 times per run.
    logging_on : bool
        ``loggingOn`` of ``fmi2Instantiate`` (default on, so an FMU's warnings and
        errors reach the user: :mod:`cosim.engine.fmi.slave`).
    write_summary : bool
        Write ``summary.json``.
    real_time : bool
        Pace the stepping to the wall clock (:class:`~cosim.engine.pacing.Pacer`:
        macro step ``n`` is not left before ``w0 + n*h``) and report the
        lateness achieved as ``RunResult.real_time`` (``summary.json``'s
        ``"real_time"``). Off: the loop is not touched.
    """
    out_dir: Path | None
    progress: bool = False
    record: bool = True
    memory: bool = False
    flush_interval: float = 0.1
    format_child: bool | None = None
    passivity_atol: float = 1e-9
    progress_callback: Callable[[float, float], None] | None = None
    logging_on: bool = True
    write_summary: bool = True
    real_time: bool = False


@dataclass
class RunResult:
    """What a run did.

    Attributes
    ----------
    status : str
        ``"ok"``, ``"failed"`` or ``"interrupted"`` (a stop signal arrived; the
        files hold every step made).
    error : CosimError or None
        The :class:`FMUError` (or :class:`ConvergenceError`, :class:`RecordingError`)
        that ended a failed run.
    t_end : float
        Last communication point reached (s).
    sim_time : float
        Simulated time ``t_end - start`` (s).
    wall_time : float
        Wall-clock time of the time-stepping loop (s); setup excluded.
    rtf : float
        Real-time factor ``sim_time / wall_time``.
    steps : int
        Base-step communication points stepped (with ``"ecco"``: macro steps made).
    setup_time : float
        Wall-clock time of loading, instantiating and initialising the FMUs (s).
    bonds, passivity : dict
        Per name, as in ``summary.json``.
    algebraic_loops : list
        The algebraic loops the algorithm found and iterates (component names per loop).
    results_csv, energy_csv, summary_json : Path or None
        The files written (``None`` when not recorded).
    algorithm : str
        The master algorithm that ran (``"gauss-seidel"``, ``"jacobi"`` or ``"ecco"``).
    signal : int or None
        The stop signal of an interrupted run.
    recording : MemoryRecording or None
        The rows kept in memory (``RunOptions.memory``).
    real_time : dict or None
        With ``RunOptions.real_time``: the pacing achieved
        (:meth:`cosim.engine.pacing.Pacer.summary`: ``lateness_median``,
        ``lateness_p99``, ``lateness_max`` of each macro step vs its deadline in
        s, ``late_steps``, ``steps``); None otherwise (and absent from
        ``summary.json``).
    ended_by : dict or None
        An FMU's stop request that ended the run normally (``status == "ok"``,
        ``t_end`` the end of the step that asked, or the start of a refused step;
        module docstring):
        ``{"component", "function", "time", "last_successful_time", "reason", "message"}``
        (:class:`~cosim.engine.errors.StopRequested`); None otherwise.
    ecco : dict or None
        With ``"ecco"``: ``macro_steps`` (also ``steps``), ``min_step_taken``,
        ``max_step_taken`` (s) and the settings
        (:meth:`cosim.engine.algorithm.ecco.Ecco.summary`); None otherwise.
    coupling_redos : dict or None
        ``"passive"`` coupling: ``{"steps": macro steps redone, "evaluations": redone step
        evaluations}`` (docs/coupling.md); None otherwise.
    coupling_cost : dict or None
        A coupling other than ``"plain"``: the energy its correction took at the bonds against
        the energy through their ports, flagged above a share
        (:func:`cosim.engine.algorithm.coupling.transparency_cost`); None otherwise.
    """
    status: str
    error: CosimError | None
    t_end: float
    sim_time: float
    wall_time: float
    rtf: float
    steps: int = 0
    setup_time: float = 0.0
    bonds: dict = field(default_factory=dict)
    passivity: dict = field(default_factory=dict)
    algebraic_loops: list = field(default_factory=list)
    results_csv: Path | None = None
    energy_csv: Path | None = None
    summary_json: Path | None = None
    algorithm: str = ""
    signal: int | None = None
    recording: MemoryRecording | None = None
    real_time: dict | None = None
    ended_by: dict | None = None
    ecco: dict | None = None
    coupling_redos: dict | None = None
    coupling_cost: dict | None = None

    @property
    def ok(self) -> bool:
        """``status == "ok"``."""
        return self.status == "ok"

    def summary(self, system: System | None = None) -> dict:
        """The ``summary.json`` content (JSON-safe: inf/nan become null)."""
        data = {
            "name": system.name if system else None,
            "status": self.status,
            "verdict": overall_verdict(p.get("verdict") for p in self.passivity.values()),
            "algorithm": self.algorithm,
            "coupling": system.experiment.coupling if system else None,
            "feedthrough": system.experiment.feedthrough if system else None,
            **({"coupling_redos": self.coupling_redos} if self.coupling_redos else {}),
            **({"coupling_cost": self.coupling_cost} if self.coupling_cost else {}),
            "step": system.experiment.step if system else None,
            "t_end": self.t_end, "steps": self.steps,
            "sim_time": self.sim_time, "wall_time": self.wall_time, "rtf": self.rtf,
            "setup_time": self.setup_time,
            "passivity": self.passivity, "bonds": self.bonds,
            "algebraic_loops": self.algebraic_loops,
            "files": self._files(),
            "error": self.error.to_dict() if self.error is not None else None,
        }
        if self.ended_by is not None:
            data["ended_by"] = self.ended_by
        if self.signal is not None:
            data["signal"] = interrupt.signal_name(self.signal)
        if self.real_time is not None:
            data["real_time"] = self.real_time
        if self.ecco is not None:
            data["ecco"] = self.ecco
        return _json_safe(data)

    def _files(self) -> dict | None:
        """``summary["files"]``: ``{"results": path, "energy": path}`` (None for a file not
        written), or None when neither was written (a run in memory, ``cosim.run`` without ``out``)."""
        files = {k: str(v) if v else None for k, v in
                 (("results", self.results_csv), ("energy", self.energy_csv))}
        return files if any(files.values()) else None


def _json_safe(x):
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_safe(v) for v in x]
    return x


# --------------------------------------------------------------------------- helpers
def recorded_variables(system: System, slaves: Mapping) -> tuple[VarRef, ...]:
    """``outputs.variables``, or every output of every component (Real, Integer,
    Boolean, Enumeration, String)."""
    if system.outputs.variables:
        return tuple(system.outputs.variables)
    refs = []
    for name in system.components:
        for v, info in slaves[name].variables.items():
            if info.causality == "output" and info.type in ("Real", "Integer", "Boolean",
                                                            "Enumeration", "String"):
                refs.append(VarRef(name, v))
    return tuple(refs)


def evaluate_e0(spec, slaves: Mapping, index: int | None = None) -> float:
    """``PassivitySpec.e0`` as a number (J): a float, or an expression over variables.

    Expressions are evaluated safely by :func:`cosim.engine.structure.expr.evaluate`, reading
    each ``component.variable`` from the (initialised) slaves. A result that is
    not a finite number (a variable read as NaN) is a :class:`ConfigurationError`
    naming ``$.passivity[index].e0``.
    """
    path = f"$.passivity[{index}].e0: " if index is not None else ""
    where = f"{path}passivity {spec.name!r}: e0 = {spec.e0!r}"
    if isinstance(spec.e0, (int, float)) and not isinstance(spec.e0, bool):
        if not math.isfinite(spec.e0):
            raise ConfigurationError(f"{where} is not a finite number")
        return float(spec.e0)
    try:
        from cosim.engine.structure.expr import evaluate
    except ImportError:  # pragma: no cover - expr.py is part of the package
        raise ConfigurationError(f"{where}: expressions need cosim.engine.structure.expr; give a number") from None

    def lookup(ref: VarRef) -> float:
        if ref.component not in slaves:
            raise ConfigurationError(f"{where}: unknown component {ref.component!r}")
        value = slaves[ref.component].get_value(ref.variable)
        if isinstance(value, str):
            raise ConfigurationError(f"{where}: {ref} is a String variable")
        return float(value)

    try:
        value = float(evaluate(spec.e0, lookup))
    except CosimError as exc:
        if isinstance(exc, ConfigurationError) and where in str(exc):
            raise
        raise ConfigurationError(f"{where}: {exc}") from exc
    except ValueError as exc:
        raise ConfigurationError(f"{where}: {exc}") from exc
    if not math.isfinite(value):
        raise ConfigurationError(f"{where}: the value {value!r} is not a finite number")
    return value


def _observed(system: System, bonds, recorded) -> list[VarRef]:
    refs = list(recorded)
    for b in bonds:
        refs += [b.effort, b.flow] + [r for r in (b.effort_energy, b.flow_energy) if r]
    for p in system.passivity:
        for port in p.ports:
            refs += [port.effort, port.flow]
    return refs


def _open_slaves(system: System, tmp: Path, factory=None, slaves: dict | None = None) -> dict:
    """Load every component's FMU into ``slaves``, extracting each distinct file once.

    ``factory(name, component) -> SlaveLike`` replaces FMU loading (test doubles).
    ``slaves`` is filled as the FMUs load, so a failure half way leaves the loaded
    ones there to be freed.
    """
    dirs: dict[Path, Path] = {}
    slaves = {} if slaves is None else slaves
    for name, comp in system.components.items():
        interrupt.check()
        if factory is not None:
            slaves[name] = factory(name, comp)
            continue
        if hasattr(comp.fmu, "open_slave"):     # a source that is no FMU (an input table)
            slaves[name] = comp.fmu.open_slave(name)
            continue
        path = Path(comp.fmu)
        if not path.exists():
            raise ConfigurationError(f"components.{name}.fmu: file {str(path)!r} does not exist")
        key = path.resolve()
        if key not in dirs:
            try:
                dirs[key] = archive.extract(path, tmp / f"{len(dirs)}_{path.stem}")
            except archive.ArchiveError as exc:
                raise ConfigurationError(f"components.{name}.fmu: {exc}") from None
        slaves[name] = open_slave(name, path, unzip_dir=dirs[key])
    return slaves


class _Run:
    """State of one :func:`simulate` call (kept small; see :func:`simulate`)."""

    def __init__(self, system: System, options: RunOptions, factory=None):
        self.system, self.options, self.factory = system, options, factory
        self.out = Path(options.out_dir) if options.out_dir is not None else None
        self.slaves: dict = {}
        self.recorders: list = []
        self.files = False         # a BlockRecording writes results.csv / energy.csv
        self.memory: MemoryRecording | None = None
        self.failed: dict[str, int] = {}
        self.n_done = 0
        self.pacer = (Pacer(system.experiment.step, system.experiment.start) if options.real_time
                      else None)
        self.ended_by: StopRequested | None = None   # an FMU's stop request ended the run
        self.stops: list[StopRequested] = []   # stop requests made with a completed step
        self.t_done: float | None = None   # set by a variable-step loop (the last time reached)

    # -- setup
    def setup(self, tmp: Path) -> MasterAlgorithm:
        sy = self.system
        ex = sy.experiment
        self.n_steps = time_grid(ex)
        step_multiples(sy)
        self.every = (1 if sy.outputs.interval is None
                      else multiple(sy.outputs.interval, ex.step, "outputs.interval"))
        self.slaves = {}
        _open_slaves(sy, tmp, self.factory, self.slaves)
        for slave in self.slaves.values():   # one list: the loop ends after the step that fills it
            if hasattr(slave, "stop_requests"):
                slave.stop_requests = self.stops
        self.bonds = sy.bonds   # side energies resolved by the loader (None: that side has none)
        self.recorded = recorded_variables(sy, self.slaves) if self.options.record else ()
        self.bus = Bus(sy, self.slaves, _observed(sy, self.bonds, self.recorded))
        self.bus.bind(self.slaves)
        alg = make_algorithm(sy, self.slaves, self.bus)
        for name, slave in self.slaves.items():
            interrupt.check()
            slave.instantiate(self.options.logging_on)
            slave.setup_experiment(ex.start, ex.stop)
            slave.set_start_values(sy.components[name].parameters)
            LOG.debug("component %r: %s instantiated, %d start values set", name,
                      getattr(getattr(slave, "path", None), "name", type(slave).__name__),
                      len(sy.components[name].parameters))
        return alg

    def initialize(self, alg: MasterAlgorithm) -> None:
        interrupt.check()
        for slave in self.slaves.values():
            slave.enter_initialization()
        alg.initialize()
        for slave in self.slaves.values():
            slave.exit_initialization()
        alg.after_initialization()
        interrupt.check()

    def make_observers(self, alg: MasterAlgorithm) -> None:
        sy, opt = self.system, self.options
        e0 = [evaluate_e0(p, self.slaves, j) for j, p in enumerate(sy.passivity)]
        self.books = EnergyBooks(self.bus, self.bonds, sy.passivity, e0, sy.experiment.step,
                                 opt.passivity_atol,
                                 corrected=tuple(c.seen for c in alg.corrections) or None,
                                 variable_step=getattr(alg, "variable_step", False))
        alg.attach_books(self.books)
        self.guard = FiniteGuard(self.bus)
        self.coupling = CouplingErrorObserver(self.bus, self.bonds, sy.passivity, self.books)
        if opt.record and self.out is not None:
            self.out.mkdir(parents=True, exist_ok=True)
            self.recorders = [BlockRecording(self.out, self.bus, self.recorded, self.books,
                                             self.every, flush_interval=opt.flush_interval,
                                             child=opt.format_child)]
            self.files = True
        if opt.record and opt.memory:
            self.memory = MemoryRecording(self.bus, self.recorded, self.books, self.every,
                                          steps=self.n_steps)
            self.recorders.append(self.memory)

    # -- stepping
    def loop(self, alg: MasterAlgorithm) -> None:
        if getattr(alg, "variable_step", False):
            return self.loop_variable(alg)
        sy, opt = self.system, self.options
        start, h, N = alg.start, alg.h, alg.n_steps
        self.guard.observe(0, start)
        books = self.books.start(start)
        self.coupling.observe(0, start)
        coupling = self.coupling.start()
        calls = ([self.guard.observe, books] + ([coupling] if coupling else [])
                 + [r.observe for r in self.recorders]
                 + ([self.pacer] if self.pacer is not None else []))
        for r in self.recorders:      # after the books hold the t_0 state
            r.observe(0, start)
        bar = _progress_bar(N, opt.progress)
        tick = max(1, N // 200)
        report = bar is not None or opt.progress_callback is not None
        step = alg.fast_step()
        t = start
        t_last = end_time(sy.experiment, N)   # start + N h, or a single FMU's stop off the grid
        stop = interrupt.STATE       # a stop signal, looked at after every step (~20 ns)
        stops = self.stops           # a stop request with a completed step, likewise
        if self.pacer is not None:
            self.pacer.begin()
        try:
            try:
                for n in range(N):
                    step(n)
                    n1 = n + 1
                    t = start + n1 * h if n1 != N else t_last
                    for f in calls:
                        f(n1, t)
                    self.n_done = n1
                    if report and n1 % tick == 0:
                        if bar is not None:
                            bar.update(tick)
                        if opt.progress_callback is not None:
                            opt.progress_callback(t, sy.experiment.stop)
                    if stop.signum is not None or (stops and _reached(stops, t)):
                        break
            except StopRequested as request:
                self.ended_by = request   # the bus may hold values of the refused step
            made = self.ended_by is None  # the last step was made: its row is written
            if made and stops:
                self.ended_by = stops[0]
            n_end = self.n_done      # N, or the last step made before a stop signal or request
            for r in self.recorders:
                if made:
                    r.finish(n_end, start + n_end * h if n_end != N else t_last)
                r.end_writing()
            for r in self.recorders:
                r.close()      # inside the timed loop: the files are complete when it returns
        except OSError as exc:
            raise RecordingError(exc.filename or self.out, t, exc.strerror or str(exc)) from exc
        finally:
            self.coupling.sync()      # the bound's state, up to the last finished step
            if bar is not None:
                bar.close()

    def loop_variable(self, alg) -> None:
        """The time loop of a variable macro step (:mod:`cosim.engine.algorithm.ecco`): every
        step observed by the guard, the books and the coupling bound; rows recorded at the
        output times ``start + j * every * h`` (and ``stop``), on which steps end exactly."""
        sy, opt = self.system, self.options
        start, h, N, every = alg.start, alg.h, alg.n_steps, self.every
        self.guard.observe(0, start)
        books = self.books.start(start)
        self.coupling.observe(0, start)
        coupling = self.coupling.start()
        calls = ([self.guard.observe, books] + ([coupling] if coupling else [])
                 + ([self.pacer] if self.pacer is not None else []))
        for r in self.recorders:
            r.observe(0, start)
        alg.begin()
        if self.pacer is not None:
            self.pacer.begin()
        bar = _progress_bar(N, opt.progress)
        stop = interrupt.STATE
        t, n_out, rows = start, 0, 0
        self.t_done = start
        step_at = alg.fast_step_at()
        stops = self.stops
        try:
            try:
                while n_out < N:
                    n_next = min(n_out + every, N)
                    target = start + n_next * h
                    while True:
                        dt, lands = alg.schedule(t, target)
                        step_at(t, dt)
                        t_new = target if lands else t + dt
                        self.books.set_step(dt)
                        for f in calls:
                            f(1, t_new)
                        alg.controller.update(dt, alg.error())
                        alg.record(dt)
                        t = self.t_done = t_new
                        self.n_done = alg.n_macro
                        if lands or stop.signum is not None or stops:
                            break
                    if lands:
                        n_out = n_next
                        for r in self.recorders:
                            r.observe(0, t)
                        rows += 1
                        if bar is not None:
                            bar.update(n_next - bar.n)
                        if opt.progress_callback is not None and rows % max(1, N // every // 200) == 0:
                            opt.progress_callback(t, sy.experiment.stop)
                    if stop.signum is not None or stops:
                        if not lands:
                            for r in self.recorders:
                                r.observe(0, t)
                        break
            except StopRequested as request:   # an FMU ended the run at the last point reached
                self.ended_by = request
            made = self.ended_by is None
            if made and stops:
                self.ended_by = stops[0]
            for r in self.recorders:
                if made:
                    r.finish(0, t)
                r.end_writing()
            for r in self.recorders:
                r.close()
        except OSError as exc:
            raise RecordingError(exc.filename or self.out, t, exc.strerror or str(exc)) from exc
        finally:
            self.coupling.sync()
            if bar is not None:
                bar.close()

    # -- teardown
    def close(self, error: CosimError | None) -> None:
        for r in self.recorders:
            try:
                r.close()      # a no-op unless the loop ended early
            except OSError as exc:
                warnings.warn(f"{r.path}: could not finish the file: {exc.strerror or exc}"
                              + (f" (after the run failed: {error})" if error else ""))
        bad = {}
        if isinstance(error, FMUError):
            bad[error.component] = error.status if isinstance(error.status, int) else 3
        for name, slave in self.slaves.items():
            status = bad.get(name)
            try:
                if status is None:
                    slave.terminate()
            except CosimError:
                pass
            finally:
                try:
                    slave.free(failed_status=status)
                except Exception:  # pragma: no cover - cleanup must not mask the result
                    pass


def _reached(stops, t: float) -> bool:
    """The run is at (or past) the end of the earliest completed step that asked to stop
    (a component of ``m`` base steps asks at ``t_n + m h``: the others step on to there)."""
    end = min(r.time for r in stops)
    return t >= end - 1e-9 * max(1.0, abs(end))


def _progress_bar(total: int, on: bool):
    if not on:
        return None
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover
        return None
    return tqdm(total=total, unit="step", desc="cosim", leave=False)


def simulate(system: System, options: RunOptions, *, slave_factory=None) -> RunResult:
    """Run ``system``; write ``results.csv``, ``energy.csv``, ``summary.json`` (or keep the rows in memory).

    Parameters
    ----------
    system : System
        Components (``Component.fmu`` is a path to an ``.fmu``; ``parameters``
        are start values), connections, bonds, passivity checks, outputs.
    options : RunOptions
    slave_factory : callable, optional
        ``slave_factory(name, component) -> SlaveLike`` instead of loading
        ``component.fmu`` (pure-Python test doubles, other FMU back ends).

    Returns
    -------
    RunResult
        ``status == "failed"`` when an FMU (or a loop iteration, or writing a
        file) failed mid-run; files are then kept up to the last finished
        step. ``status == "interrupted"`` when SIGINT or SIGTERM arrived
        (module docstring): the files hold every step made.

    Raises
    ------
    ConfigurationError
        The system cannot be run as described; nothing was simulated. A
        :class:`~cosim.engine.outlock.FolderBusyError` when another live run
        writes ``options.out_dir``.
    cosim.engine.interrupt.Interrupted
        A stop signal was received before this run started.
    """
    with interrupt.handling(), interrupt.deferred():
        interrupt.check()                # no new run once a stop was requested
        writes = options.out_dir is not None and (options.record or options.write_summary)
        lock = _lock(Path(options.out_dir)) if writes else None
        try:
            return _simulate(system, options, slave_factory)
        finally:
            if lock is not None:
                lock.release()
                lock.remove_made()


#: The files of a run in its output folder (removed when a new run takes the folder).
RUN_FILES = ("results.csv", "energy.csv", "summary.json", "results.png", "energy.png")


def _lock(out: Path) -> FolderLock:
    """The output folder's lock, and the folder cleared of an earlier run's files."""
    try:
        lock = FolderLock(out).acquire()
    except OSError as exc:
        raise ConfigurationError(f"output folder {str(out)!r}: cannot use it: "
                                 f"{exc.strerror or exc}") from None
    for name in RUN_FILES:
        try:
            (out / name).unlink()
        except FileNotFoundError:
            pass
        except OSError as exc:
            lock.release()
            raise ConfigurationError(f"{out / name}: cannot replace it: {exc.strerror}") from None
    return lock


def _write_summary(path: Path, data: dict) -> None:
    """``summary.json`` written whole or not at all (temporary file, then ``os.replace``)."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "w", encoding="utf-8") as f:
            json.dump(data, f, indent=2)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            tmp.unlink()
        except OSError:
            pass
        raise


def _verdicts(run: _Run, complete: bool, atol: float) -> dict:
    """Per passivity entry: the books' summary with its verdict (``passed`` only if passive)."""
    if not hasattr(run, "books"):
        return {}
    out = {}
    coupling = getattr(run, "coupling", None)
    ex = run.system.experiment
    slowest = max([c.step or ex.step for c in run.system.components.values()] or [ex.step])
    steps = (ex.stop - ex.start) / slowest
    for j, (name, p) in enumerate(run.books.passivity_summary().items()):
        spec = run.system.passivity[j]
        cover = coupling.covers[j] if coupling else coverage(spec, run.system.bonds)
        found = [r for r in (run.books.non_finite_of(j, cover.bonds),
                             coupling.non_finite.get(j) if coupling else None) if r is not None]
        verdict = decide(p["min_margin"], p["t_min"], p["e0"], cover,
                         coupling.envelope(j) if coupling else None, ex.step, atol, complete,
                         ex.default_step, steps=steps,
                         non_finite=min(found, key=lambda r: r["time"]) if found else None)
        out[name] = {**p, **verdict.to_dict()}
    return out


def _simulate(system: System, options: RunOptions, slave_factory) -> RunResult:
    run = _Run(system, options, slave_factory)
    ex = system.experiment
    t_wall0 = _time.perf_counter()
    error: CosimError | None = None
    loop_time = 0.0
    alg: MasterAlgorithm | None = None
    tmp = Path(tempfile.mkdtemp(prefix="cosim_"))
    interrupt.register_temp(tmp)
    try:
        alg = run.setup(tmp)
        run.initialize(alg)
        run.make_observers(alg)
        interrupt.check()
        t_loop = _time.perf_counter()
        try:
            run.loop(alg)
        finally:
            loop_time = _time.perf_counter() - t_loop
    except ConfigurationError:
        raise
    except CosimError as exc:
        error = exc
    except interrupt.Interrupted:
        pass                             # a stop signal during the setup: STATE.signum says it
    finally:
        if alg is not None:
            try:
                alg.close()
            except CosimError:
                pass
        run.close(error)
        shutil.rmtree(tmp, ignore_errors=True)
        interrupt.unregister_temp(tmp)
    setup_time = _time.perf_counter() - t_wall0 - loop_time
    t_end = (run.t_done if run.t_done is not None else
             end_time(ex, run.n_done) if run.n_done == getattr(run, "n_steps", -1) else
             ex.start + run.n_done * ex.step)
    sim_time = t_end - ex.start
    signum = interrupt.requested()
    status = "interrupted" if signum is not None else "failed" if error is not None else "ok"
    result = RunResult(
        status=status, error=error, t_end=t_end,
        sim_time=sim_time, wall_time=loop_time,
        rtf=sim_time / loop_time if loop_time > 0 else math.inf,
        steps=run.n_done, setup_time=setup_time,
        bonds=run.books.bonds_summary() if hasattr(run, "books") else {},
        passivity=_verdicts(run, error is None, options.passivity_atol),
        algebraic_loops=[{"cycle": lp.cycle, "certain": lp.certain, "iterated": lp.iterated}
                         for lp in (alg.loops if alg else [])],
        results_csv=run.out / "results.csv" if run.files else None,
        energy_csv=run.out / "energy.csv" if run.files else None,
        algorithm=alg.name if alg else "", signal=signum, recording=run.memory,
        real_time=run.pacer.summary() if run.pacer is not None else None,
        ended_by=run.ended_by.to_dict() if run.ended_by is not None else None,
        ecco=alg.summary() if alg is not None and getattr(alg, "variable_step", False) else None,
        coupling_redos=({"steps": alg.passive.redone_steps, "evaluations": alg.passive.redos}
                        if alg is not None and getattr(alg, "passive", None) else None))
    if alg is not None and hasattr(run, "books"):
        result.coupling_cost = transparency_cost(alg, result.bonds)
    LOG.info("%s: %d components set up in %.3f s, %d steps in %.3f s, %s", system.name,
             len(run.slaves), setup_time, run.n_done, loop_time, status)
    if options.write_summary and run.out is not None:
        path = run.out / "summary.json"
        try:
            _write_summary(path, result.summary(system))
            result.summary_json = path
        except OSError as exc:
            if result.error is None:
                result.error = RecordingError(path, t_end, exc.strerror or str(exc))
            if result.status == "ok":
                result.status = "failed"
    return result
