"""cosim as a library: run, check, load and sweep topologies from Python (docs/api.md).

The ``cosim`` command is a thin layer over these functions (``cosim run`` is
:func:`load_system` then :func:`simulate`; ``cosim check`` is :func:`load_system`
then :func:`check`), so a script gets the numbers, files and errors the
command line gets:

* nothing is written unless ``out`` is given (then the files of ``cosim run``:
  ``results.csv``, ``energy.csv``, ``summary.json``, and the plots with
  ``plots=True``); without it
  the rows are kept in memory (:mod:`cosim.engine.observer.memory`), the same
  numbers as the files;
* nothing is printed unless ``progress=True`` (a tqdm bar on stderr);
* bad input raises the command line's exceptions with the same messages:
  :class:`~cosim.engine.structure.topology.TopologyError` (every problem, each
  with its JSON path, or ``set['comp.var']`` for an override, and a
  did-you-mean) and :class:`~cosim.engine.errors.ConfigurationError` (found
  by the engine before it stepped); nothing was simulated;
* a run that fails once the FMUs step does not raise: ``Result.status`` is
  ``"failed"``, ``Result.error`` the :class:`~cosim.engine.errors.FMUError`,
  and the results hold every step before it (the command's exit 3).

A topology is a ``topology.json`` path, a shipped name (``"teleop_foam"``), a
dict in the topology.json schema (:func:`load` gives one to edit), an SSP
(``.ssp``, ``.ssd``, folder) or an ``OspSystemStructure.xml``.
"""

from __future__ import annotations

import csv
import os
import tempfile
import warnings
from dataclasses import dataclass, field, fields as dataclass_fields
from functools import cached_property
from pathlib import Path
from typing import Any, Mapping, Sequence

from cosim.engine.structure.overrides import Overrides
from cosim.engine.structure.system import System
from cosim.exit_codes import EXIT_ACTIVE, EXIT_FAILED, EXIT_INCONCLUSIVE, EXIT_OK

__all__ = ["run", "check", "load", "sweep", "load_system", "simulate", "Result", "Check",
           "verdict_of", "VERDICTS", "Overrides", "overrides_of"]

#: Verdicts of a passivity entry (``Result.verdicts``); ``Check.verdicts`` adds ``"failed"``.
VERDICTS = ("passive", "active", "inconclusive")


# --------------------------------------------------------------------------- input
def _python(value: Any) -> Any:
    """A numpy scalar as the Python number it holds; a path as text; else unchanged."""
    if type(value).__module__ == "numpy" and hasattr(value, "item"):
        return value.item()
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    return value


def _key_path(path: str, key: str) -> str:
    return f"{path}.{key}" if key.isidentifier() else f'{path}["{key}"]'


def _plain(doc: Any, path: str, problems: list) -> Any:
    """A deep copy of ``doc`` of JSON types only (dict, list, str, number, bool, None);
    tuples become lists, numpy scalars numbers, paths text; a problem per other value."""
    from cosim.engine.structure.topology import Problem
    doc = _python(doc)
    if isinstance(doc, Mapping):
        out = {}
        for key, value in doc.items():
            if not isinstance(key, str):
                problems.append(Problem(path, f"key {key!r} is not a string"))
                continue
            out[key] = _plain(value, _key_path(path, key), problems)
        return out
    if isinstance(doc, (list, tuple)):
        return [_plain(v, f"{path}[{i}]", problems) for i, v in enumerate(doc)]
    if doc is None or isinstance(doc, (str, bool, int, float)):
        return doc
    problems.append(Problem(path, f"a {type(doc).__name__} is not a JSON value",
                            None, "use dicts, lists, strings, numbers, booleans and None"))
    return None


def _document(topology: Mapping) -> dict:
    """``topology`` as a plain JSON document; TopologyError naming each bad value."""
    from cosim.engine.structure.topology import TopologyError
    problems: list = []
    doc = _plain(topology, "$", problems)
    if problems:
        raise TopologyError(problems)
    return doc


def _overrides(values) -> tuple:
    """``set`` as :func:`~cosim.engine.structure.topology.load_topology`'s ``sets``: a mapping
    gives ``(name, value)`` pairs; texts ``"comp.var=value"`` (``--set``) stay texts."""
    if values is None:
        return ()
    if isinstance(values, str):
        return (values,)
    if isinstance(values, Mapping):
        return tuple((str(k), _python(v)) for k, v in values.items())
    return tuple(values)


def load(topology: str | os.PathLike | Mapping, *, base_dir: str | os.PathLike | None = None) -> dict:
    """A topology as an editable dict in the topology.json schema (docs/topology.md).

    Parameters
    ----------
    topology : str, path-like or dict
        A ``topology.json`` path or a shipped name; a dict is copied.
    base_dir : path-like, optional
        For a dict: the folder its relative FMU paths are relative to
        (default: the current directory).

    Returns
    -------
    dict
        A deep copy, not validated (:func:`run` validates). Relative ``.fmu``
        paths are made absolute (against the file's folder), so the dict runs
        from any directory; built-in FMU names stay names. ``name`` is set to
        the file name when the file has none, so a run of the dict is named
        like a run of the file.

    Raises
    ------
    TopologyError
        No such file or shipped name (with a did-you-mean), not JSON, a value
        that is not JSON.
    """
    from cosim.engine.catalog import catalog
    from cosim.engine.structure.topology import read_topology
    if isinstance(topology, Mapping):
        doc, folder = _document(topology), Path(base_dir) if base_dir is not None else Path.cwd()
    else:
        doc, file = read_topology(topology)
        folder = file.resolve().parent
        doc.setdefault("name", file.stem)
    builtin = set(catalog().fmu_names)
    components = doc.get("components")
    for comp in (components.values() if isinstance(components, dict) else ()):
        fmu = comp.get("fmu") if isinstance(comp, dict) else None
        if isinstance(fmu, str) and fmu not in builtin and not Path(fmu).is_absolute():
            comp["fmu"] = str((folder / fmu).resolve())
    return doc


def overrides_of(overrides: Overrides | None = None, **given) -> Overrides:
    """An :class:`~cosim.engine.structure.overrides.Overrides` from the API's keywords:
    ``set`` (a mapping ``{"comp.var": value}`` or ``--set`` texts) becomes ``sets``,
    the others are its fields (``begin``, ``stop``, ``duration``, ``step``,
    ``interval``, ``algorithm``, ``coupling``, ``feedthrough``, ``energy``, ``max_steps``,
    ``inputs``) and
    replace those of ``overrides``; None values keep them.

    Raises
    ------
    TypeError
        A keyword that is no override (with the list of those there are); ``sets``,
        :class:`Overrides`' field, is spelled ``set`` here (the message says so).
    """
    if "sets" in given:
        raise TypeError("sets= is Overrides' field; the keyword of cosim.run, check, sweep and "
                        "load_system is set= (set={'comp.var': value} or --set texts)")
    keywords = sorted({f.name for f in dataclass_fields(Overrides)} - {"sets"} | {"set"})
    unknown = sorted(set(given) - set(keywords))
    if unknown:
        raise TypeError(f"unknown override {', '.join(unknown)}; the override keywords are "
                        f"{', '.join(keywords)}")
    if "set" in given:
        given["sets"] = _overrides(given.pop("set"))
    given = {k: (_python(v) if k != "sets" else v) for k, v in given.items()
             if v is not None and not (k == "sets" and v == ())}
    return Overrides.of(overrides, **given)


def load_system(topology, overrides: Overrides | None = None, *,
                base_dir: str | os.PathLike | None = None, **given) -> System:
    """Validate a topology with its overrides: the :class:`~cosim.engine.structure.system.System` to run.

    Parameters
    ----------
    topology : str, path-like or dict
        See the module docstring.
    overrides : Overrides, optional
        Everything the run changes of the file, as one value
        (:class:`~cosim.engine.structure.overrides.Overrides`); the keywords
        below build one (and replace its fields).
    begin, stop : float, optional
        Override ``experiment.start`` t0 / ``experiment.stop`` (s), as ``-b`` / ``--stop``.
    duration : float, optional
        Simulated time (s): stop = t0 + duration, as ``-d``; with ``stop`` both
        must agree.
    step : float, optional
        Override ``experiment.step`` (s); component steps keep their ratio to
        it, and the file's output interval is kept when a multiple of the new
        base step, else rescaled the same way (as ``--step``).
    interval : float, optional
        Output interval of the recorded rows (s), an integer multiple of the
        base step (as ``--interval``).
    algorithm : str, optional
        ``"gauss-seidel"``, ``"jacobi"`` or ``"ecco"`` (adaptive macro step, settings in
        ``experiment.ecco``; docs/coupling.md).
    set : mapping or sequence of str, optional
        Parameter start values ``{"comp.var": value}`` (a Python value of the
        variable's type), or ``--set`` texts ``"comp.var=value"``.
    energy : path-like, optional
        For an SSP or OSP input: the JSON file with the ``bonds``, ``passivity``
        and ``outputs`` sections (default ``NAME.energy.json`` beside it).
    base_dir : path-like, optional
        For a dict: the folder its relative FMU paths resolve against
        (default: the current directory).
    max_steps : int, optional
        Most base steps the run may take (``--max-steps``; default
        :data:`cosim.engine.structure.topology.MAX_STEPS`).
    coupling : str, optional
        Override ``experiment.coupling``: ``"plain"``, ``"passive"``, ``"nepce"``, ``"passive-foh"`` or ``"nepce-foh"``
        (``docs/coupling.md``).
    feedthrough : str, optional
        Override ``experiment.feedthrough``: ``"held"`` or ``"resolved"`` (``docs/coupling.md``).
    inputs : path-like, optional
        For a single ``.fmu``: a CSV of input values over time, as fmpy's
        ``simulate_fmu(input=...)`` (:mod:`cosim.engine.formats.single_fmu`).

    Raises
    ------
    TopologyError
        Every problem found, each with its file, JSON path, message and a
        did-you-mean where one fits.
    TypeError
        A keyword that is no override.
    """
    from cosim.engine.formats.import_osp import is_osp, load_osp
    from cosim.engine.formats.import_ssp import is_ssp, load_ssp
    from cosim.engine.structure.topology import Problem, TopologyError, load_document, load_topology
    ov = overrides_of(overrides, **given)
    from cosim.engine.formats.single_fmu import is_fmu, load_fmu
    if not isinstance(topology, Mapping) and is_fmu(topology) and ov.energy is None:
        return load_fmu(topology, ov)
    if ov.inputs is not None:
        raise TopologyError([Problem("--input", "--input is for a single .fmu", None,
                                     "give the FMU file as TOPOLOGY, or connect a source "
                                     "component in the topology")])
    if isinstance(topology, Mapping):
        if ov.energy is None:
            return load_document(_document(topology), None, base_dir=base_dir, overrides=ov)
    elif is_ssp(topology):
        return load_ssp(topology, ov)
    elif is_osp(topology):
        return load_osp(topology, ov)
    if ov.energy is not None:
        raise TopologyError([Problem("--energy", "--energy is for .ssp and "
                                     "OspSystemStructure.xml inputs; a topology.json holds its "
                                     "own bonds, passivity and outputs", None,
                                     "put the sections into the topology file")])
    return load_topology(topology, ov)


def _system(topology, overrides: Overrides | None, base_dir, given: dict) -> System:
    """``topology`` itself when it is a System (no overrides allowed), else :func:`load_system`."""
    if isinstance(topology, System):
        named = [k for k, v in given.items() if v is not None and v != ()]
        if overrides is not None:
            named += overrides.given()
        if base_dir is not None:
            named.append("base_dir")
        if named:
            raise TypeError(f"a System is run as loaded; give {', '.join(named)} to load_system")
        return topology
    return load_system(topology, overrides, base_dir=base_dir, **given)


# --------------------------------------------------------------------------- results
def verdict_of(entry: Mapping) -> str:
    """The verdict of one ``summary["passivity"]`` entry: its ``verdict``, else
    ``"passive"`` when it ``passed`` and ``"active"`` when not."""
    verdict = entry.get("verdict")
    if verdict is not None:
        return verdict
    return "passive" if entry.get("passed") else "active"


def _read_csv(path: Path):
    """A results/energy CSV file as a structured array (every value parsed exactly).

    A column of integers only (Integer, Enumeration, Boolean values; a Real is
    always written with a ``.``, an exponent, ``nan`` or ``inf``) is int64; one
    that is not all numbers (a String variable) holds its texts (object).
    """
    import numpy as np
    with open(path, newline="") as f:
        reader = csv.reader(f)
        header = next(reader, ["time"])
        rows = [r for r in reader if len(r) == len(header)]
    cols = list(zip(*rows)) if rows else [()] * len(header)
    kinds = ["f8"] + [_kind(c) for c in cols[1:]]
    convert = {"f8": float, "i8": int, "O": str}
    data = [tuple(convert[k](x) for k, x in zip(kinds, r)) for r in rows]
    return np.array(data, dtype=[(h, k) for h, k in zip(header, kinds)])


def _kind(texts) -> str:
    """``i8``, ``f8`` or ``O`` for one column's texts (:func:`_read_csv`)."""
    if texts and all(t.lstrip("-").isdigit() for t in texts):
        return "i8"
    try:
        for t in texts:
            float(t)
    except ValueError:
        return "O"
    return "f8"


@dataclass
class Result:
    """One run: the recorded rows, the energies, the summary and the verdicts.

    Attributes
    ----------
    system : System
        What was run (after the overrides).
    run_result : cosim.engine.execution.RunResult
        The engine's account (status, error, times, bonds, passivity).
    out : Path or None
        The folder of the files, None when nothing was written.
    """

    system: System
    run_result: Any
    out: Path | None = None

    def __repr__(self) -> str:
        return (f"Result(name={self.name!r}, status={self.status!r}, "
                f"t_end={self.run_result.t_end!r}, verdicts={self.verdicts!r}, out={self.out!r})")

    @property
    def name(self) -> str:
        """The topology's name."""
        return self.system.name

    @property
    def status(self) -> str:
        """``"ok"``, ``"failed"`` (an FMU failed once stepping, or a file could not be
        written; see :attr:`error`) or ``"interrupted"`` (SIGINT or SIGTERM arrived)."""
        return self.run_result.status

    @property
    def ok(self) -> bool:
        """``status == "ok"``."""
        return self.run_result.ok

    @property
    def error(self):
        """The :class:`~cosim.engine.errors.FMUError` that ended a failed run, else None."""
        return self.run_result.error

    @cached_property
    def results(self):
        """``results.csv`` as a numpy structured array: fields ``"time"`` (s), then each
        recorded ``"comp.var"``; one row per recorded communication point.

        The values are the bits the file holds (``repr`` of each is the file's
        text); the time is the file's ``%.15g`` text read back (``0.3``, not
        ``0.30000000000000004``). Zero rows and no fields when the run failed
        before its first row.
        """
        return self._table("results")

    @cached_property
    def energy(self):
        """``energy.csv`` as a structured array: ``"time"``, per bond ``NAME.energy``,
        ``NAME.effort_energy``, ``NAME.flow_energy``, ``NAME.residual`` and per passivity
        entry ``NAME.E``, ``NAME.margin`` (J; nan where a side has no energy output)."""
        return self._table("energy")

    def _table(self, which: str):
        import numpy as np
        rec = self.run_result.recording
        if rec is not None:
            return rec.results() if which == "results" else rec.energy()
        path = self.run_result.results_csv if which == "results" else self.run_result.energy_csv
        if path is not None and Path(path).is_file():
            return _read_csv(Path(path))
        if self.run_result.steps == 0 and not self.ok:
            return np.empty(0, dtype=[])
        raise ValueError(f"{self.name}: this run recorded no {which} (it ran without recording)")

    @cached_property
    def summary(self) -> dict:
        """The ``summary.json`` content (inf and nan as None; ``files`` None when none)."""
        return self.run_result.summary(self.system)

    @property
    def verdicts(self) -> dict[str, str]:
        """Passivity entry name -> ``"passive"``, ``"active"`` or ``"inconclusive"``
        (:func:`verdict_of`); for a failed run, over the steps before the failure."""
        return {name: verdict_of(p) for name, p in self.summary["passivity"].items()}

    def to_pandas(self, which: str = "results"):
        """:attr:`results` (or ``which="energy"``: :attr:`energy`) as a pandas DataFrame.

        Raises
        ------
        ImportError
            pandas is not installed (the structured arrays need only numpy).
        """
        if which not in ("results", "energy"):
            raise ValueError(f"which={which!r}: give 'results' or 'energy'")
        try:
            import pandas
        except ImportError:
            raise ImportError("Result.to_pandas needs pandas, which is not installed "
                              "(pip install pandas); Result.results and Result.energy are the "
                              "same tables as numpy structured arrays") from None
        return pandas.DataFrame(self.results if which == "results" else self.energy)


# --------------------------------------------------------------------------- run
def _units(system: System) -> dict[str, str]:
    """``"comp.var"`` -> declared unit, for the plot labels."""
    from cosim.engine.structure.topology import model_description
    units = {}
    for name, comp in system.components.items():
        try:
            md = model_description(comp.fmu)
        except Exception:  # units only decorate the plots
            continue
        for v in md.modelVariables:
            unit = v.unit or getattr(v.declaredType, "unit", None)
            if unit:
                units[f"{name}.{v.name}"] = unit
    return units


def _plots(system: System, out: Path) -> list[Path]:
    """``results.png`` and ``energy.png`` of a run folder; a plotting bug only warns."""
    from cosim.engine.view.plots import plot_run
    try:
        return plot_run(out, name=system.name, units=_units(system))
    except Exception as exc:  # pragma: no cover - a plotting bug must not hide the results
        warnings.warn(f"plotting failed: {exc}")
        return []


def simulate(system: System, *, out: str | os.PathLike | None = None, progress: bool = False,
             memory: bool = True, record: bool = True, plots: bool = False,
             real_time: bool = False) -> Result:
    """Run a loaded :class:`~cosim.engine.structure.system.System` (:func:`load_system`).

    Parameters
    ----------
    system : System
    out : path-like, optional
        Write ``results.csv``, ``energy.csv``, ``summary.json`` (and, with
        ``plots``, ``results.png`` and ``energy.png``) there, as ``cosim run -o``.
    progress : bool
        A tqdm progress bar on stderr.
    memory : bool
        Keep the recorded rows in memory for :attr:`Result.results`; False with
        ``out`` reads them back from the files when asked (``cosim run``, which
        never asks).
    record : bool
        Record the outputs and energies at all (False: only the summary).
    plots : bool
        With ``out``: also draw ``results.png`` and ``energy.png``, as ``cosim run
        --plots`` (default False: drawing takes longer than a shipped run; never after a
        stop signal, nor when a file could not be written).
    real_time : bool
        Pace the stepping to the wall clock and report its lateness in
        ``summary["real_time"]`` (``--real-time``, docs/api.md).

    Raises
    ------
    ConfigurationError
        The engine found the system cannot run as described (nothing simulated);
        a :class:`~cosim.engine.outlock.FolderBusyError` when another live run
        writes ``out``.
    """
    from cosim.engine.errors import ConfigurationError, CosimError
    from cosim.engine.execution import RunOptions, RunResult, simulate as engine_simulate
    folder = Path(out) if out is not None else None
    options = RunOptions(out_dir=folder, progress=progress, record=record,
                         memory=record and (memory or folder is None), real_time=real_time)
    try:
        result = engine_simulate(system, options)
    except ConfigurationError:
        raise
    except CosimError as exc:       # an engine that raises instead of returning "failed"
        result = RunResult("failed", exc, system.experiment.start, 0.0, 0.0, 0.0)
    if folder is not None and record and plots and _plottable(result):
        _plots(system, folder)
    return Result(system, result, folder)


def _plottable(result) -> bool:
    """Plot a finished or failed run, not an interrupted one (stop now) nor one whose
    files could not be written (a full disk)."""
    from cosim.engine.errors import RecordingError
    return result.status == "ok" or (result.status == "failed"
                                     and not isinstance(result.error, RecordingError))


def run(topology, overrides: Overrides | None = None, *, out: str | os.PathLike | None = None,
        progress: bool = False, base_dir: str | os.PathLike | None = None,
        real_time: bool = False, plots: bool = False, **given) -> Result:
    """Run a topology; the rows in memory, files only with ``out``.

    Parameters
    ----------
    topology : str, path-like, dict or System
        A ``topology.json`` path, a shipped name, a dict in the topology.json
        schema (relative FMU paths against ``base_dir``, default the current
        directory), an SSP or OSP input; or a System from :func:`load_system`
        (then no overrides).
    overrides : Overrides, optional
        As :func:`load_system`.
    begin, stop, duration, step, interval, algorithm, coupling, feedthrough, set, energy, max_steps
        Keywords of :func:`load_system`: ``set={"compensator.delta_c1": 2e-4}``.
    base_dir : path-like, optional
        As :func:`load_system`.
    out : path-like, optional
        Write the files of ``cosim run -o OUT`` there; default: no file.
    plots : bool
        With ``out``: also draw ``results.png`` and ``energy.png`` (``cosim run --plots``;
        default False).
    progress : bool
        A tqdm progress bar on stderr (default: nothing printed).
    real_time : bool
        Pace the run to the wall clock (``--real-time``): each macro step waits
        until t_wall0 + (t - t0); ``summary["real_time"]`` reports the lateness
        achieved (:class:`cosim.engine.pacing.Pacer`).

    Returns
    -------
    Result

    Raises
    ------
    TopologyError
        Bad input, with every problem's JSON path (nothing simulated).
    ConfigurationError
        The engine refused the system (nothing simulated).
    """
    system = _system(topology, overrides, base_dir, given)
    return simulate(system, out=out, progress=progress, real_time=real_time, plots=plots)


# --------------------------------------------------------------------------- check
@dataclass
class Check:
    """The passivity verdicts of one topology, as ``cosim check`` judges them.

    Attributes
    ----------
    name : str
    status : str
        ``"ok"``, ``"failed"`` (the run failed; :attr:`error`) or ``"interrupted"``
        (SIGINT or SIGTERM arrived; :attr:`signal`).
    verdicts : dict
        Passivity entry -> ``"passive"``, ``"active"``, ``"inconclusive"``; for
        every entry of a run that did not finish, its status (``"failed"``,
        ``"interrupted"``).
    passivity : dict
        Entry -> the engine's numbers (``min_margin``, ``t_min``, ``e0`` in J
        and s, ...), floats as they are (inf, nan).
    error : CosimError or None
    wall_time : float
        Stepping time (s).
    t_end : float
        Last communication point reached (s).
    steps : int
        Base steps made.
    signal : int or None
        The stop signal of an interrupted run.
    summary : dict
        The ``summary.json`` content (its ``verdict``: the whole check's, :attr:`verdict`).
    warnings : tuple of str
        The inputs with a physical unit that no connection feeds (they keep their start value).
    """

    name: str
    status: str
    verdicts: dict
    passivity: dict = field(repr=False)
    error: Any = None
    wall_time: float = 0.0
    t_end: float = 0.0
    steps: int = 0
    signal: int | None = None
    summary: dict = field(default_factory=dict, repr=False)
    warnings: tuple = ()

    @property
    def verdict(self) -> str | None:
        """The whole check's verdict: ``active`` if any entry is, else ``inconclusive`` if any
        is (a run that did not finish: each entry's status counts as inconclusive), else
        ``passive``; None when nothing was checked."""
        from cosim.engine.observer.verdict import overall_verdict
        return overall_verdict(v if v in VERDICTS else "inconclusive" for v in self.verdicts.values())

    @property
    def exit_code(self) -> int:
        """``cosim check``'s exit code of this topology (:mod:`cosim.exit_codes`; an
        interrupted run: the signal's, :func:`cosim.engine.interrupt.exit_code`)."""
        if self.status == "interrupted":
            from cosim.engine.interrupt import exit_code
            return exit_code(self.signal)
        if self.status != "ok":
            return EXIT_FAILED
        verdicts = set(self.verdicts.values())
        if "active" in verdicts:
            return EXIT_ACTIVE
        return EXIT_INCONCLUSIVE if "inconclusive" in verdicts else EXIT_OK

    @property
    def passed(self) -> bool:
        """The run finished and every entry is passive."""
        return self.status == "ok" and all(v == "passive" for v in self.verdicts.values())


def check(topology, overrides: Overrides | None = None, *,
          out: str | os.PathLike | None = None, progress: bool = False,
          base_dir: str | os.PathLike | None = None, allow_empty: bool = False,
          strict: bool = False, **given) -> Check:
    """Run a topology and judge every passivity entry (``cosim check``, one topology).

    Parameters are those of :func:`run` (without ``real_time``); without ``out`` nothing is recorded
    (only the energy books run), with it the run's ``results.csv``,
    ``energy.csv`` and ``summary.json`` are kept there (no plots).
    ``allow_empty``: a topology without a passivity entry is run (and passes) instead of
    refused (``--allow-empty``). An input with a physical unit left unconnected (it keeps its
    start value: :func:`cosim.engine.structure.topology.unconnected_inputs`) is named in
    :attr:`Check.warnings`; with ``strict`` (``--strict``) it is refused before the run.

    Raises
    ------
    TopologyError, ConfigurationError
        As :func:`run`; a :class:`~cosim.engine.errors.ConfigurationError` too when the
        topology has no passivity entry and ``allow_empty`` is False (nothing to check is
        not a pass; ``cosim check``'s exit 2), or when ``strict`` and an input is unconnected.
    """
    from cosim.engine.errors import ConfigurationError
    from cosim.engine.structure.topology import unconnected_inputs
    system = _system(topology, overrides, base_dir, given)
    if not system.passivity and not allow_empty:
        raise ConfigurationError(
            f"nothing to check: {system.name} has no passivity entry ($.passivity); declare one, "
            f"or allow it (cosim check --allow-empty, cosim.check(..., allow_empty=True))")
    warned = tuple(unconnected_inputs(system))
    if strict and warned:
        raise ConfigurationError(f"--strict: {'; '.join(warned)}")
    result = simulate(system, out=out, progress=progress, memory=False, record=out is not None,
                      plots=False)
    engine = result.run_result
    passivity = dict(engine.passivity)
    verdicts = {name: verdict_of(p) if engine.ok else engine.status for name, p in passivity.items()}
    return Check(system.name, engine.status, verdicts, passivity, engine.error, engine.wall_time,
                 engine.t_end, engine.steps, engine.signal, result.summary, warned)


# --------------------------------------------------------------------------- sweep
def _topology_file(topology, folder: Path, base_dir) -> str:
    """A path or shipped name as it is; a dict written to ``folder/topology.json``
    (FMU paths made absolute, :func:`load`) so every worker can read it."""
    import json
    if not isinstance(topology, Mapping):
        return os.fspath(topology)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "topology.json"
    path.write_text(json.dumps(load(topology, base_dir=base_dir), indent=1), encoding="utf-8")
    return str(path)


def _column_array(values: list):
    """One sweep.csv column as numpy values and dtype: float (None as nan), bool, text
    (None as ""), or object for a bool column with missing cells."""
    import numpy as np
    present = [v for v in values if v is not None]
    if present and all(isinstance(v, bool) for v in present):
        return (values, "?") if len(present) == len(values) else (values, object)
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in present):
        return [np.nan if v is None else float(v) for v in values], "f8"
    texts = ["" if v is None else str(v) for v in values]
    return texts, f"U{max(1, *map(len, texts))}"


def _sweep_array(rows: list[dict], columns: Sequence[str]):
    import numpy as np
    cols = [_column_array([r.get(c) for r in rows]) for c in columns]
    out = np.empty(len(rows), dtype=[(c, dt) for c, (_, dt) in zip(columns, cols)])
    for c, (values, _) in zip(columns, cols):
        out[c] = values
    return out


def sweep(topology, grid: Mapping[str, Sequence], *, stop: float | None = None,
          step: float | None = None, algorithm: str | None = None,
          set: Mapping | Sequence[str] | None = None, workers: int | None = None,
          scheduler: str | None = None, metrics: str | None = None,
          record: bool = True, out: str | os.PathLike | None = None, progress: bool = False,
          base_dir: str | os.PathLike | None = None, max_steps: int | None = None,
          begin: float | None = None, duration: float | None = None,
          interval: float | None = None, coupling: str | None = None,
          feedthrough: str | None = None, **unknown):
    """Run every point of a parameter grid (``cosim sweep``, :mod:`cosim.engine.sweep`).

    Parameters
    ----------
    topology : str, path-like or dict
        A ``topology.json`` path, a shipped name or a dict (written to
        ``OUT/topology.json`` for the workers, FMU paths made absolute).
    grid : mapping
        ``{"comp.var": values}``: the cartesian product is swept, the first
        axis varying slowest.
    stop, step, algorithm, set, base_dir, max_steps, begin, duration, interval, coupling, feedthrough
        As :func:`run` (``algorithm``: ``"gauss-seidel"``, ``"jacobi"`` or ``"ecco"``); ``set``
        values are fixed for every point (a grid value wins).
    workers : int, optional
        ``LocalCluster`` worker processes; 0 runs the points one after another
        in this process, without Dask. Default: a small grid (points x simulated
        time at most :data:`cosim.engine.sweep.IN_PROCESS_SECONDS`) in this
        process, a larger one on one worker per CPU.
    scheduler : str, optional
        The address of an existing Dask scheduler.
    metrics : str or None
        ``"module:function"``, ``f(run_dir, summary) -> dict`` per point (``cosim
        sweep``'s default is ``"cosim.metrics:scenario_metrics"``); None: none.
    record : bool
        Record each point's rows (the metrics read them).
    out : path-like, optional
        Keep ``sweep.csv`` and ``sweep.json`` there (a rerun into it resumes);
        default: a temporary folder, removed at the end.
    progress : bool
        A tqdm bar over the points on stderr.

    Returns
    -------
    numpy.ndarray
        The rows of ``sweep.csv`` in grid order, a structured array with its
        columns (docs/sweep.md): numbers as float64 (empty cells nan), text
        as str, ``passivity.NAME.passed`` as bool (object with None where a
        point has none). ``pandas.DataFrame(array)`` makes a frame of it.

    Raises
    ------
    TopologyError
        Bad input, nothing run (a bad grid, an unknown parameter with a
        did-you-mean, ...).
    TypeError
        An unknown keyword (``sets=`` is spelled ``set=``).
    """
    if unknown:
        overrides_of(**unknown)          # the TypeError naming the keyword (and set= for sets=)
    from cosim.engine.sweep import SweepSpec, run_sweep
    axes = tuple((str(name), tuple(_python(v) for v in values)) for name, values in grid.items())
    texts = _set_texts(set)
    with tempfile.TemporaryDirectory(prefix="cosim_sweep_") as tmp:
        folder = Path(out) if out is not None else Path(tmp)
        spec = SweepSpec(_topology_file(topology, folder, base_dir), axes, folder, stop=stop,
                         step=step, algorithm=algorithm, sets=tuple(texts), metrics=metrics,
                         record=record, workers=workers, scheduler=scheduler,
                         max_steps=max_steps, begin=begin, duration=duration, interval=interval,
                         coupling=coupling, feedthrough=feedthrough)
        result = run_sweep(spec, progress=progress)
        with open(result.path, newline="") as f:
            columns = next(csv.reader(f), [])
        return _sweep_array(result.rows, columns)


def _set_texts(values) -> list[str]:
    """``set`` as the ``--set`` texts a sweep stores (floats exactly, by ``repr``)."""
    def text(value) -> str:
        if isinstance(value, bool):
            return "true" if value else "false"
        return repr(value) if isinstance(value, float) else str(value)
    return [item if isinstance(item, str) else f"{item[0]}={text(item[1])}"
            for item in _overrides(values)]
