"""Run a :class:`~cosim.engine.structure.system.System`: instantiate, initialise, step, observe, report.

:func:`simulate` is the one entry point. It keeps the pieces apart
(libcosim style): the slaves (:mod:`cosim.engine.fmi.slave`) talk FMI, the master
algorithm (:mod:`cosim.engine.algorithm.algorithms`) moves values and steps, the observers
(:mod:`cosim.engine.observer.observers`) watch the signal bus and write files.

Hot path
--------
Per macro step the loop makes three Python calls: the algorithm's
:meth:`~cosim.engine.algorithm.algorithms.MasterAlgorithm.fast_step` (one generated function
with every FMI call inlined, :func:`~cosim.engine.algorithm.algorithms.compile_gauss_seidel`
or :func:`~cosim.engine.algorithm.algorithms.compile_jacobi`), the bond and passivity books
(:class:`~cosim.engine.observer.books.EnergyBooks`, one generated function, whose numbers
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
"""

from __future__ import annotations

import json
import math
import shutil
import tempfile
import time as _time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Mapping

from cosim.engine.algorithm.algorithms import Bus, MasterAlgorithm, make_algorithm
from cosim.engine.errors import ConfigurationError, CosimError, FMUError, RecordingError
from cosim.engine.observer.observers import BlockRecording, EnergyBooks
from cosim.engine.fmi.slave import FMUSlave
from cosim.engine.structure.system import System, VarRef
from cosim.engine.structure.timegrid import multiple, step_multiples, time_grid

__all__ = ["RunOptions", "RunResult", "simulate", "recorded_variables",
           "evaluate_e0"]


@dataclass
class RunOptions:
    """How to run (not what): output folder, progress, recording.

    Parameters
    ----------
    out_dir : Path
        Folder for ``results.csv``, ``energy.csv``, ``summary.json`` (created).
    progress : bool
        Show a tqdm progress bar.
    record : bool
        Write ``results.csv`` and ``energy.csv``.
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
        ``loggingOn`` of ``fmi2Instantiate``.
    write_summary : bool
        Write ``summary.json``.
    """
    out_dir: Path
    progress: bool = False
    record: bool = True
    flush_interval: float = 0.1
    format_child: bool | None = None
    passivity_atol: float = 1e-9
    progress_callback: Callable[[float, float], None] | None = None
    logging_on: bool = False
    write_summary: bool = True


@dataclass
class RunResult:
    """What a run did.

    Attributes
    ----------
    status : str
        ``"ok"`` or ``"failed"``.
    error : CosimError or None
        The :class:`FMUError` (or :class:`ConvergenceError`) that ended a failed run.
    t_end : float
        Last communication point reached (s).
    sim_time : float
        Simulated time ``t_end - start`` (s).
    wall_time : float
        Wall-clock time of the time-stepping loop (s); setup excluded.
    rtf : float
        Real-time factor ``sim_time / wall_time``.
    steps : int
        Base-step communication points stepped.
    setup_time : float
        Wall-clock time of loading, instantiating and initialising the FMUs (s).
    bonds, passivity : dict
        Per name, as in ``summary.json``.
    algebraic_loops : list
        The algebraic loops the algorithm found and iterates (component names per loop).
    results_csv, energy_csv, summary_json : Path or None
        The files written (``None`` when not recorded).
    algorithm : str
        The master algorithm that ran (``"gauss-seidel"`` or ``"jacobi"``).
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

    @property
    def ok(self) -> bool:
        """``status == "ok"``."""
        return self.status == "ok"

    def summary(self, system: System | None = None) -> dict:
        """The ``summary.json`` content (JSON-safe: inf/nan become null)."""
        data = {
            "name": system.name if system else None,
            "status": self.status,
            "algorithm": self.algorithm,
            "coupling": system.experiment.coupling if system else None,
            "step": system.experiment.step if system else None,
            "t_end": self.t_end, "steps": self.steps,
            "sim_time": self.sim_time, "wall_time": self.wall_time, "rtf": self.rtf,
            "setup_time": self.setup_time,
            "passivity": self.passivity, "bonds": self.bonds,
            "algebraic_loops": self.algebraic_loops,
            "files": {k: str(v) if v else None for k, v in
                      (("results", self.results_csv), ("energy", self.energy_csv))},
            "error": self.error.to_dict() if self.error is not None else None,
        }
        return _json_safe(data)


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
    """``outputs.variables``, or every Real/Integer/Boolean output of every component."""
    if system.outputs.variables:
        return tuple(system.outputs.variables)
    refs = []
    for name in system.components:
        for v, info in slaves[name].variables.items():
            if info.causality == "output" and info.type in ("Real", "Integer", "Boolean",
                                                            "Enumeration"):
                refs.append(VarRef(name, v))
    return tuple(refs)


def evaluate_e0(spec, slaves: Mapping) -> float:
    """``PassivitySpec.e0`` as a number (J): a float, or an expression over variables.

    Expressions are evaluated safely by :func:`cosim.engine.structure.expr.evaluate`, reading
    each ``component.variable`` from the (initialised) slaves.
    """
    if isinstance(spec.e0, (int, float)) and not isinstance(spec.e0, bool):
        return float(spec.e0)
    where = f"passivity {spec.name!r}: e0 = {spec.e0!r}"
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
        return float(evaluate(spec.e0, lookup))
    except CosimError as exc:
        if isinstance(exc, ConfigurationError) and where in str(exc):
            raise
        raise ConfigurationError(f"{where}: {exc}") from exc
    except ValueError as exc:
        raise ConfigurationError(f"{where}: {exc}") from exc


def _observed(system: System, bonds, recorded) -> list[VarRef]:
    refs = list(recorded)
    for b in bonds:
        refs += [b.effort, b.flow] + [r for r in (b.effort_energy, b.flow_energy) if r]
    for p in system.passivity:
        for port in p.ports:
            refs += [port.effort, port.flow]
    return refs


def _open_slaves(system: System, tmp: Path, factory=None) -> dict:
    """Load every component's FMU, extracting each distinct file once.

    ``factory(name, component) -> SlaveLike`` replaces FMU loading (test doubles).
    """
    from fmpy import extract
    dirs: dict[Path, Path] = {}
    slaves = {}
    for name, comp in system.components.items():
        if factory is not None:
            slaves[name] = factory(name, comp)
            continue
        path = Path(comp.fmu)
        if not path.exists():
            raise ConfigurationError(f"components.{name}.fmu: file {str(path)!r} does not exist")
        key = path.resolve()
        if key not in dirs:
            dirs[key] = Path(extract(str(path), unzipdir=tmp / f"{len(dirs)}_{path.stem}"))
        slaves[name] = FMUSlave(name, path, unzip_dir=dirs[key])
    return slaves


class _Run:
    """State of one :func:`simulate` call (kept small; see :func:`simulate`)."""

    def __init__(self, system: System, options: RunOptions, factory=None):
        self.system, self.options, self.factory = system, options, factory
        self.out = Path(options.out_dir)
        self.slaves: dict = {}
        self.recorders: list = []
        self.failed: dict[str, int] = {}
        self.n_done = 0

    # -- setup
    def setup(self, tmp: Path) -> MasterAlgorithm:
        sy = self.system
        ex = sy.experiment
        time_grid(ex)
        step_multiples(sy)
        self.every = (1 if sy.outputs.interval is None
                      else multiple(sy.outputs.interval, ex.step, "outputs.interval"))
        self.slaves = _open_slaves(sy, tmp, self.factory)
        self.bonds = sy.bonds   # side energies resolved by the loader (None: that side has none)
        self.recorded = recorded_variables(sy, self.slaves) if self.options.record else ()
        self.bus = Bus(sy, self.slaves, _observed(sy, self.bonds, self.recorded))
        self.bus.bind(self.slaves)
        alg = make_algorithm(sy, self.slaves, self.bus)
        for name, slave in self.slaves.items():
            slave.instantiate(self.options.logging_on)
            slave.setup_experiment(ex.start, ex.stop)
            slave.set_start_values(sy.components[name].parameters)
        return alg

    def initialize(self, alg: MasterAlgorithm) -> None:
        for slave in self.slaves.values():
            slave.enter_initialization()
        alg.initialize()
        for slave in self.slaves.values():
            slave.exit_initialization()
        alg.after_initialization()

    def make_observers(self, alg: MasterAlgorithm) -> None:
        sy, opt = self.system, self.options
        e0 = [evaluate_e0(p, self.slaves) for p in sy.passivity]
        self.books = EnergyBooks(self.bus, self.bonds, sy.passivity, e0, sy.experiment.step,
                                 opt.passivity_atol,
                                 corrected=tuple(c.seen for c in alg.corrections) or None)
        alg.attach_books(self.books)
        if opt.record:
            self.out.mkdir(parents=True, exist_ok=True)
            self.recorders = [BlockRecording(self.out, self.bus, self.recorded, self.books,
                                             self.every, flush_interval=opt.flush_interval,
                                             child=opt.format_child)]

    # -- stepping
    def loop(self, alg: MasterAlgorithm) -> None:
        sy, opt = self.system, self.options
        start, h, N = alg.start, alg.h, alg.n_steps
        calls = [self.books.start(start)] + [r.observe for r in self.recorders]
        for r in self.recorders:      # after the books hold the t_0 state
            r.observe(0, start)
        bar = _progress_bar(N, opt.progress)
        tick = max(1, N // 200)
        report = bar is not None or opt.progress_callback is not None
        step = alg.fast_step()
        t = start
        try:
            for n in range(N):
                step(n)
                n1 = n + 1
                t = start + n1 * h
                for f in calls:
                    f(n1, t)
                self.n_done = n1
                if report and n1 % tick == 0:
                    if bar is not None:
                        bar.update(tick)
                    if opt.progress_callback is not None:
                        opt.progress_callback(t, sy.experiment.stop)
            for r in self.recorders:
                r.finish(N, start + N * h)
                r.end_writing()
            for r in self.recorders:
                r.close()      # inside the timed loop: the files are complete when it returns
        except OSError as exc:
            raise RecordingError(exc.filename or self.out, t, exc.strerror or str(exc)) from exc
        finally:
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


def _progress_bar(total: int, on: bool):
    if not on:
        return None
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover
        return None
    return tqdm(total=total, unit="step", desc="cosim", leave=False)


def simulate(system: System, options: RunOptions, *, slave_factory=None) -> RunResult:
    """Run ``system`` and write ``results.csv``, ``energy.csv``, ``summary.json``.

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
        ``status == "failed"`` when an FMU (or a loop iteration) failed
        mid-run; files are then kept up to the last finished step.

    Raises
    ------
    ConfigurationError
        The system cannot be run as described; nothing was simulated.
    """
    run = _Run(system, options, slave_factory)
    ex = system.experiment
    t_wall0 = _time.perf_counter()
    error: CosimError | None = None
    loop_time = 0.0
    alg: MasterAlgorithm | None = None
    tmp = Path(tempfile.mkdtemp(prefix="cosim_"))
    try:
        alg = run.setup(tmp)
        run.initialize(alg)
        run.make_observers(alg)
        t_loop = _time.perf_counter()
        try:
            run.loop(alg)
        finally:
            loop_time = _time.perf_counter() - t_loop
    except ConfigurationError:
        raise
    except CosimError as exc:
        error = exc
    finally:
        if alg is not None:
            try:
                alg.close()
            except CosimError:
                pass
        run.close(error)
        shutil.rmtree(tmp, ignore_errors=True)
    setup_time = _time.perf_counter() - t_wall0 - loop_time
    t_end = ex.start + run.n_done * ex.step
    sim_time = t_end - ex.start
    result = RunResult(
        status="failed" if error is not None else "ok", error=error, t_end=t_end,
        sim_time=sim_time, wall_time=loop_time,
        rtf=sim_time / loop_time if loop_time > 0 else math.inf,
        steps=run.n_done, setup_time=setup_time,
        bonds=run.books.bonds_summary() if hasattr(run, "books") else {},
        passivity=run.books.passivity_summary() if hasattr(run, "books") else {},
        algebraic_loops=[{"cycle": lp.cycle, "certain": lp.certain, "iterated": lp.iterated}
                         for lp in (alg.loops if alg else [])],
        results_csv=run.out / "results.csv" if run.recorders else None,
        energy_csv=run.out / "energy.csv" if run.recorders else None,
        algorithm=alg.name if alg else "")
    if options.write_summary:
        run.out.mkdir(parents=True, exist_ok=True)
        result.summary_json = run.out / "summary.json"
        with open(result.summary_json, "w") as f:
            json.dump(result.summary(system), f, indent=2)
    return result
