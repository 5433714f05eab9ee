"""Parameter sweeps: the cartesian product of parameter grids, one full co-simulation per point.

``cosim sweep TOPOLOGY --grid comp.var=v1,v2,... [--grid ...]`` runs every
point through Dask (:mod:`dask.distributed`): a ``LocalCluster`` of worker
*processes* on this machine by default (FMUs are not thread-safe and
pythonfmu holds the GIL, so one thread per worker), or an existing cluster
given by its scheduler address, so a sweep that outgrows one machine needs
no code change. ``workers=0`` runs the points serially in this process (no
Dask). Without ``workers`` and ``scheduler`` a small grid runs in this process
too (:func:`runs_in_process`: points to run x simulated time per point at most
:data:`IN_PROCESS_SECONDS`), where starting a cluster would cost more than the
points.

Workers share nothing with the client but the scheduler. The client loads
the topology and sends each point its content (:mod:`cosim.engine.packing`:
the document, the overrides, the FMUs by sha256); the FMU bytes go to each
worker once, in a worker plugin (:mod:`cosim.engine.cluster`), which also
refuses workers of another cosim version. A point runs in a private folder
on its worker; its row (and, with ``keep_runs``, its files as bytes) comes
back, and only the client writes ``OUT``.

Results
-------
``OUT/sweep.csv`` gets one row per point, written (and flushed) as soon as the
point finishes: ``id`` (:func:`point_id`), each grid parameter under its own
name, ``status`` (``ok`` / ``failed`` / ``bad_input``), ``error`` and, for FMU
failures, ``error_component``, ``error_function``, ``error_time`` (s);
``t_end``, ``wall_time`` (stepping loop, s), ``setup_time`` (s), ``rtf``,
``point_time`` (the whole point: loading, run, metrics; s), then per passivity
entry ``passivity.NAME.min_margin`` (J), ``passivity.NAME.verdict`` (``passive`` /
``active`` / ``inconclusive``, :mod:`cosim.engine.observer.verdict`),
``passivity.NAME.residual_bound``, ``.margin_lower``, ``.margin_upper`` (J; empty
when no bond bounds the entry) and ``passivity.NAME.passed`` (true only for a
``passive`` verdict), per
bond ``bond.NAME.residual`` (J, end of run: the energy the coupling made,
see docs/topology.md) and every metric as ``metric.KEY``. The columns are the
union over the rows; a row that brings a new column rewrites the file once.
``OUT/sweep.json`` records the settings every point shares (topology, stop,
step, algorithm, fixed ``--set`` overrides, metrics, recording, and begin,
duration, interval when given).

Resume
------
Rerunning into the same ``OUT`` skips every point whose id already has a row
with status ``ok``. Points recorded as ``failed`` or ``bad_input`` are run
again and their old row is replaced (a failure may be transient: a killed
worker, a busy machine); so the file holds at most one row per id. A sweep
of other shared settings (``sweep.json`` differs) into the same folder is
refused as bad input.

Failures never abort a sweep: a bad parameter value (rejected by the
loader: ``bad_input``), an FMU error (``failed``, naming the component, FMI
function and time), an exception in a worker or a dead worker process
(``failed``) each become that point's row.
"""

from __future__ import annotations

import atexit
import csv
import hashlib
import importlib
import itertools
import json
import math
import numbers
import os
import shutil
import tempfile
import time
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Iterable, Iterator, Sequence

from cosim.engine.errors import ConfigurationError
from cosim.engine.outlock import FolderLock
from cosim.engine.packing import PackedTopology, cosim_version, local_fmus, pack_topology, unpack
from cosim.engine.structure.overrides import Overrides
from cosim.engine.structure.system import System, VarRef
from cosim.engine.structure.topology import (Problem, TopologyError, did_you_mean, load_document, model_description,
                                             number_or_text, parse_json, read_topology, resolve_topology)

if TYPE_CHECKING:
    from cosim.engine.cluster import ShipReport

__all__ = ["SweepSpec", "SweepResult", "parse_grid", "grid_points", "iter_points", "grid_size",
           "Linspace", "MAX_POINTS", "point_id", "run_point",
           "run_sweep", "run_points", "read_sweep", "sweep_report", "SWEEP_CSV", "STATUSES"]

SWEEP_CSV = "sweep.csv"
_MANIFEST = "sweep.json"
#: Row statuses.
STATUSES = ("ok", "failed", "bad_input")
_GRID_HINT = "e.g. --grid mass.k=5000,10000,20000 or --grid mass.k=5000:20000:4"
_TEXT_COLUMNS = frozenset({"id", "status", "error", "error_component", "error_function"})
_BASE = ("status", "error", "error_component", "error_function", "error_time",
         "t_end", "wall_time", "setup_time", "rtf", "point_time")

Grid = tuple[tuple[str, Sequence], ...]
#: Most points a grid may have unless ``--max-points`` (:attr:`SweepSpec.max_points`) allows more;
#: a larger grid is refused by its count, before a value is generated.
MAX_POINTS = 10**6


# --------------------------------------------------------------------------- spec / result
@dataclass(frozen=True)
class SweepSpec:
    """What to sweep and how (all shared by every point).

    Attributes
    ----------
    topology : str
        A topology.json path or a shipped topology name.
    grid : tuple of (str, tuple)
        ``(("compensator.k_c1", (1000.0, 2000.0)), ...)``: the cartesian
        product of the axes is swept, the first axis varying slowest.
    out_dir : Path
        ``sweep.csv`` goes here; per-point run folders under ``out_dir/"points"/ID``.
    stop, step : float, optional
        Override ``experiment.stop`` / ``experiment.step`` (s), as ``cosim run
        --stop/--step``.
    max_steps : int, optional
        Most base steps a point may take (default
        :data:`cosim.engine.structure.topology.MAX_STEPS`).
    algorithm : str, optional
        Override the master algorithm.
    sets : tuple of str
        Fixed ``"comp.var=value"`` overrides of every point, applied before
        the point's grid values (a grid value wins).
    metrics : str or None
        ``"module:function"``, ``f(run_dir, summary) -> dict[str, float]``,
        imported where the point runs (its module must be installed on the
        workers); ``None`` (default): none.
    record : bool
        Write each point's ``results.csv``/``energy.csv`` (metrics need them).
    keep_runs : bool
        Keep the per-point folders (else removed once the metrics are taken).
    workers : int or None
        ``LocalCluster`` worker processes; ``0``: serial in this process,
        without Dask; None (default): :func:`runs_in_process` decides, else
        ``os.cpu_count()`` workers.
    scheduler : str or None
        Address of an existing Dask scheduler (``workers`` is then ignored).
        Its workers need only cosim installed, in this client's version:
        they get the topology and the FMUs from the client, and the rows
        (and kept runs) come back to it.
    begin : float, optional
        Start time t0 (s), overrides ``experiment.start`` (``-b/--begin``).
    duration : float, optional
        Simulated time (s): stop = begin + duration (``-d/--duration``; with
        ``stop`` both must name the same stop time).
    interval : float, optional
        Output interval of each point's ``results.csv`` (s), an integer
        multiple of the base step (``--interval``).
    coupling, feedthrough : str, optional
        ``experiment.coupling`` and ``experiment.feedthrough`` of every point
        (``--coupling``, ``--feedthrough``; docs/coupling.md).
    max_points : int
        Most points the grid may have (default :data:`MAX_POINTS`; ``--max-points``).

    Every point is loaded with :attr:`overrides` plus its grid values, so it
    runs as ``cosim run`` with the same options and ``--set`` values would.
    """

    topology: str
    grid: Grid
    out_dir: Path
    stop: float | None = None
    step: float | None = None
    algorithm: str | None = None
    sets: tuple[str, ...] = ()
    metrics: str | None = None
    record: bool = True
    keep_runs: bool = False
    workers: int | None = None
    scheduler: str | None = None
    max_steps: int | None = None
    begin: float | None = None
    duration: float | None = None
    interval: float | None = None
    coupling: str | None = None
    feedthrough: str | None = None
    max_points: int = MAX_POINTS

    @property
    def overrides(self) -> Overrides:
        """The load-time overrides every point shares (:class:`~cosim.engine.structure.overrides.Overrides`):
        the time options, the algorithm, the coupling, the feed-through, the fixed ``sets``
        and ``max_steps``."""
        return Overrides(begin=self.begin, stop=self.stop, duration=self.duration, step=self.step,
                         interval=self.interval, algorithm=self.algorithm, coupling=self.coupling,
                         feedthrough=self.feedthrough, sets=tuple(self.sets),
                         max_steps=self.max_steps)


@dataclass
class SweepResult:
    """What :func:`run_sweep` did.

    Attributes
    ----------
    rows : list of dict
        One row per point of the grid, in grid order (skipped points: their
        stored row, as :func:`read_sweep` reads it).
    path : Path
        ``sweep.csv``.
    n_run, n_skipped, n_failed : int
        Points simulated now, points skipped (already ok), points whose row
        is not ok.
    wall_time : float
        Wall time of the whole sweep (s).
    shipped : ShipReport or None
        The FMUs sent to the cluster's workers before the points
        (:class:`cosim.engine.cluster.ShipReport`); None when no cluster ran.
    where : str
        Where the points ran: ``"in this process"``, ``"on a LocalCluster of N
        workers"`` or ``"on the scheduler ADDRESS"`` (empty when none ran).
    notes : list of str
        What the user should know of the sweep's settings (metrics that cannot
        apply to this topology: :func:`metric_notes`).
    """

    rows: list[dict]
    path: Path
    n_run: int
    n_skipped: int
    n_failed: int
    wall_time: float
    shipped: ShipReport | None = None
    where: str = ""
    notes: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        """Every point ok."""
        return self.n_failed == 0


# --------------------------------------------------------------------------- grid
def _value(text: str):
    """A grid value from text: int, else float, else the stripped text (enumerations)."""
    return number_or_text(text.strip())


class Linspace(Sequence):
    """``N`` evenly spaced floats from ``a`` to ``b`` inclusive, computed on demand.

    The values are those of ``numpy.linspace(a, b, n)`` bit for bit (``a + i*step``,
    ``step = (b - a)/(n - 1)``, the last one ``b``), but a range of 10^9 points
    takes no memory until its values are read.
    """

    def __init__(self, a: float, b: float, n: int):
        self.a, self.b, self.n = float(a), float(b), int(n)
        self._step = (self.b - self.a) / (self.n - 1) if self.n > 1 else 0.0

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i):
        if isinstance(i, slice):
            return tuple(self[j] for j in range(*i.indices(self.n)))
        if i < 0:
            i += self.n
        if not 0 <= i < self.n:
            raise IndexError(i)
        return self.b if i == self.n - 1 and self.n > 1 else float(i) * self._step + self.a

    def distinct(self) -> bool:
        """No two values are the same double (false when the step is lost to rounding).

        A step over 4 ulp of the larger end cannot be lost (each value is within
        1.5 ulp of its exact place); a smaller one is checked value by value,
        for at most 10^6 values (a longer range with such a step is refused).
        """
        if self.n == 1:
            return True
        if abs(self._step) > 4 * math.ulp(max(abs(self.a), abs(self.b))):
            return True
        return self.n <= 10**6 and all(x != y for x, y in zip(self, itertools.islice(self, 1, None)))

    def __eq__(self, other) -> bool:
        if isinstance(other, Linspace):
            return (self.a, self.b, self.n) == (other.a, other.b, other.n)
        return tuple(self) == tuple(other) if isinstance(other, Sequence) else NotImplemented

    def __hash__(self) -> int:
        return hash((self.a, self.b, self.n))

    def __repr__(self) -> str:
        return f"Linspace({self.a!r}, {self.b!r}, {self.n})"


def _linspace(text: str, rhs: str) -> Linspace:
    parts = rhs.split(":")
    try:
        a, b, n = float(parts[0]), float(parts[1]), int(parts[2])
    except (IndexError, ValueError):
        n = None
    if len(parts) != 3 or n is None or n < 1 or not (math.isfinite(a) and math.isfinite(b)):
        raise TopologyError([Problem(f"--grid {text}", f"{rhs!r} is not a range START:STOP:N "
                                     "(two numbers and a point count N >= 1)", None, _GRID_HINT)])
    return Linspace(a, b, n)


def parse_grid(texts: Sequence[str], max_points: int = MAX_POINTS) -> Grid:
    """Grid axes from ``--grid`` texts.

    Parameters
    ----------
    texts : sequence of str
        Each ``"comp.var=v1,v2,..."`` (values read as int, else float, else
        text such as an enumeration item) or ``"comp.var=START:STOP:N"``:
        ``N`` evenly spaced floats from ``START`` to ``STOP`` inclusive
        (``numpy.linspace``'s values, generated on demand: :class:`Linspace`).
    max_points : int
        Most points the product of the axes may have (:data:`MAX_POINTS`).

    Returns
    -------
    tuple of (str, sequence)
        ``((name, values), ...)`` in the order given.

    Raises
    ------
    TopologyError
        Every malformed text (no ``=``, no values, an empty or repeated
        value, a bad range, a parameter given twice), path ``--grid TEXT``;
        a grid of more than ``max_points`` points (path ``--grid``, counted
        from the axes' lengths before any value is made).
    """
    axes, wheres, problems = [], [], []
    for text in texts:
        name, sep, rhs = text.partition("=")
        name, rhs = name.strip(), rhs.strip()
        where = f"--grid {text}"
        try:
            VarRef.parse(name)
        except ValueError as exc:
            problems.append(Problem(where, str(exc), None, _GRID_HINT))
            continue
        if not sep or not rhs:
            problems.append(Problem(where, "no values: expected comp.var=v1,v2,...", None, _GRID_HINT))
            continue
        try:
            values = (_linspace(text, rhs) if ":" in rhs and "," not in rhs
                      else tuple(_value(v) for v in rhs.split(",")))
        except TopologyError as exc:
            problems += exc.problems
            continue
        axes.append((name, values))
        wheres.append(where)
    problems += _size_problems(axes, max_points) or _axis_problems(axes, wheres)
    if problems:
        raise TopologyError(problems)
    return tuple(axes)


def grid_size(grid: Grid) -> int:
    """The number of points of ``grid``: the product of its axes' lengths (nothing expanded)."""
    return math.prod(len(values) for _, values in grid)


def _size_problems(axes: Grid, max_points: int) -> list[Problem]:
    """A grid of more than ``max_points`` points, refused by its count."""
    n = grid_size(axes)
    if n <= max_points:
        return []
    counts = " x ".join(f"{len(v)}" for _, v in axes)
    return [Problem("--grid", f"the grid has {n:.4g} points ({counts}), more than the limit of "
                    f"{max_points:.4g}", None,
                    f"use fewer points, or allow them with --max-points {n}" if n <= 10**15
                    else "use fewer points")]


def _canon(value) -> str:
    """Text of a value for hashing: numbers by their float repr (1000 == 1000.0 == 1e3)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return f"s:{value}"
    return f"f:{float(value)!r}"


def _axis_problems(axes: Sequence[tuple[str, tuple]], wheres: Sequence[str]) -> list[Problem]:
    """Repeated parameters, empty or repeated values; ``wheres[i]`` names axis i in messages."""
    problems, seen = [], set()
    for (name, values), where in zip(axes, wheres):
        if name in seen:
            problems.append(Problem(where, f"parameter {name} has two grid axes",
                                    None, "give all its values in one --grid"))
        seen.add(name)
        if isinstance(values, Linspace):
            if not values.distinct():
                problems.append(Problem(where, f"the range of {name} repeats values (its "
                                        "step is zero or lost to rounding)", None, _GRID_HINT))
            continue
        texts = [_canon(v) for v in values]
        if not values or any(t == "s:" for t in texts):
            problems.append(Problem(where, f"empty value in the grid of {name}", None, _GRID_HINT))
        elif len(set(texts)) != len(texts):
            dup = next(v for v, t in zip(values, texts) if texts.count(t) > 1)
            problems.append(Problem(where, f"value {dup!r} listed twice for {name}"))
    return problems


def grid_points(grid: Grid) -> list[dict[str, object]]:
    """The cartesian product of the axes, first axis slowest: ``[{name: value}, ...]``."""
    return list(iter_points(grid))


def iter_points(grid: Grid) -> Iterator[dict[str, object]]:
    """:func:`grid_points` one point at a time (the axes' values read as they are needed)."""
    names = [name for name, _ in grid]
    for index in itertools.product(*(range(len(v)) for _, v in grid)):
        yield {name: values[i] for name, (_, values), i in zip(names, grid, index)}


def point_id(point: dict) -> str:
    """Stable 12-hex-digit id of a point's parameter values (the resume key).

    Independent of the order of the axes; numbers are hashed as floats, so
    ``1000``, ``1000.0`` and ``1e3`` are the same point.
    """
    text = json.dumps(sorted((str(k), _canon(v)) for k, v in point.items()))
    return hashlib.sha1(text.encode()).hexdigest()[:12]


def _value_text(value) -> str:
    """``--set`` text of a grid value: exact for floats (numpy scalars too)."""
    if isinstance(value, (bool, str)):
        return str(value)
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):
        return repr(float(value))
    return str(value)


def _set_texts(point: dict) -> list[str]:
    return [f"{name}={_value_text(value)}" for name, value in point.items()]


# --------------------------------------------------------------------------- checks
def _check_names(system: System, grid: Grid) -> list[Problem]:
    """Each grid name must be a settable parameter of a component (with did-you-mean)."""
    problems = []
    for name, _ in grid:
        where = f"--grid {name}"
        ref = VarRef.parse(name)
        comp = system.components.get(ref.component)
        if comp is None:
            problems.append(Problem(where, f"unknown component {ref.component!r}", None,
                                    did_you_mean(ref.component, system.components)))
            continue
        variables = {v.name: v for v in model_description(comp.fmu).modelVariables}
        params = [n for n, v in variables.items() if v.causality == "parameter"]
        var = variables.get(ref.variable)
        if var is None:
            problems.append(Problem(where, f"unknown parameter {name}: the FMU {Path(comp.fmu).name} "
                                    f"has no variable {ref.variable!r}",
                                    None, did_you_mean(ref.variable, params, f"{ref.component}.")
                                    or (f"parameters: {', '.join(params)}" if params else None)))
        elif var.causality != "parameter" or var.variability not in ("fixed", "tunable"):
            problems.append(Problem(where, f"{name} is not a settable parameter (causality "
                                    f"{var.causality}, variability {var.variability})", None,
                                    did_you_mean(ref.variable, params, f"{ref.component}.")))
    return problems


def _preflight(spec: SweepSpec) -> tuple[dict, Path, System]:
    """Load the topology with the fixed overrides and check the grid; raises TopologyError.

    Returns the document, its file and the loaded system (:func:`_pack`'s input).
    """
    problems = (_size_problems(spec.grid, spec.max_points)
                or _axis_problems(spec.grid, [f"grid {name}" for name, _ in spec.grid]))
    for name, _ in spec.grid:
        try:
            VarRef.parse(name)
        except ValueError as exc:
            problems.append(Problem(f"--grid {name}", str(exc), None, _GRID_HINT))
    if spec.workers is not None and spec.workers < 0:
        problems.append(Problem("--workers", f"{spec.workers} workers: give N >= 1, or 0 to run "
                                "the points serially in this process"))
    if problems:
        raise TopologyError(problems)
    doc, file, system = _load(spec)
    problems = _check_names(system, spec.grid)
    if problems:
        raise TopologyError(problems)
    return doc, file, system


def _load(spec: SweepSpec) -> tuple[dict, Path, System]:
    """The topology document, its file, and the system with the fixed overrides (TopologyError)."""
    doc, file = read_topology(spec.topology)
    system = load_document(doc, file, overrides=spec.overrides)
    return doc, file, system


#: Shared settings that sweep.json holds only when given (a folder written without them still resumes).
_OPTIONAL_SETTINGS = ("begin", "duration", "interval", "coupling", "feedthrough")


def _manifest(spec: SweepSpec) -> dict:
    mine = {"topology": spec.topology, "stop": spec.stop, "step": spec.step,
            "algorithm": spec.algorithm, "sets": list(spec.sets), "metrics": spec.metrics,
            "record": spec.record}
    mine.update({k: getattr(spec, k) for k in _OPTIONAL_SETTINGS if getattr(spec, k) is not None})
    return mine


def _read_manifest(path: Path) -> dict:
    """An earlier sweep's ``sweep.json``; TopologyError naming it when it is not such a file."""
    try:
        theirs = parse_json(path.read_bytes().decode("utf-8"), str(path))
    except (OSError, UnicodeDecodeError) as exc:
        theirs = exc
    if not isinstance(theirs, dict):
        raise TopologyError([Problem("$", f"not the sweep.json of a cosim sweep ({theirs})"[:300],
                                     str(path), "use another output folder, or delete it")])
    return theirs


def _check_manifest(spec: SweepSpec) -> None:
    path = Path(spec.out_dir) / _MANIFEST
    mine = _manifest(spec)
    if path.is_file():
        theirs = _read_manifest(path)
        keys = [*mine, *(k for k in _OPTIONAL_SETTINGS if k in theirs and k not in mine)]
        diff = [f"{k} {theirs.get(k)!r} (now {mine.get(k)!r})" for k in keys
                if theirs.get(k) != mine.get(k)]
        if diff:
            raise TopologyError([Problem(f"-o {spec.out_dir}", "the folder holds a sweep with other "
                                         "shared settings: " + ", ".join(diff), None,
                                         "use another output folder, or delete its sweep.csv and "
                                         "sweep.json")])
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(mine, indent=2) + "\n")


# --------------------------------------------------------------------------- one point
_EXTRACTED: dict[tuple[str, int, int], Path] = {}
_EXTRACT_ROOT: list[Path] = []


def _extracted_dir(fmu: Path) -> Path:
    """This process's extracted copy of ``fmu``, keyed by path, mtime and size.

    fmpy unzips an FMU on every load; a sweep worker loads the same FMUs for
    every point, so each process extracts each FMU file once (the copy is
    removed when the process exits).
    """
    p = Path(fmu).resolve()
    st = p.stat()
    key = (str(p), st.st_mtime_ns, st.st_size)
    if key not in _EXTRACTED:
        from cosim.engine import archive, interrupt
        if not _EXTRACT_ROOT:
            _EXTRACT_ROOT.append(Path(tempfile.mkdtemp(prefix="cosim_sweep_fmus_")))
            atexit.register(shutil.rmtree, _EXTRACT_ROOT[0], True)
            interrupt.register_temp(_EXTRACT_ROOT[0])
        target = _EXTRACT_ROOT[0] / f"{len(_EXTRACTED)}_{p.stem}"
        try:
            _EXTRACTED[key] = archive.extract(p, target)
        except archive.ArchiveError as exc:
            raise ConfigurationError(str(exc)) from None
    return _EXTRACTED[key]


def _cached_slave(name: str, component):
    """``simulate``'s slave factory: the FMU's slave (:func:`~cosim.engine.fmi.importer.open_slave`)
    on the cached copy."""
    from cosim.engine.fmi.importer import open_slave
    return open_slave(name, component.fmu, unzip_dir=_extracted_dir(component.fmu))


def _load_metric(text: str) -> Callable[[Path, dict], dict]:
    module, sep, func = text.partition(":")
    if not sep:
        raise ValueError(f"metrics {text!r} is not of the form module:function")
    return getattr(importlib.import_module(module), func)


def _recorded(system: System) -> set[str]:
    """The ``"comp.var"`` names each point's results.csv holds (``outputs.variables``, or
    every output of every component when it names none)."""
    if system.outputs.variables:
        return {str(v) for v in system.outputs.variables}
    from cosim.engine.structure.topology import model_description
    return {f"{name}.{v.name}" for name, comp in system.components.items()
            for v in model_description(comp.fmu).modelVariables if v.causality == "output"}


def metric_notes(spec: SweepSpec, system: System) -> list[str]:
    """Why ``spec.metrics`` gives no ``metric.*`` columns on this topology, if it cannot.

    A metric function may declare what it reads as ``needs``: a tuple of
    alternatives, each a tuple of ``"comp.var"`` names of which one must be
    recorded (``(("hand.f",), ("probe.x", "handle.x"))``). A metric
    without ``needs`` is not judged. Without recording (``record=False``) no
    metric has rows to read.
    """
    if not spec.metrics:
        return []
    if not spec.record:
        return [f"metrics {spec.metrics}: nothing is recorded (--no-record), so no metric.* "
                "columns"]
    try:
        needs = getattr(_load_metric(spec.metrics), "needs", None)
    except (ImportError, AttributeError, ValueError):
        return []           # each point reports it (its row's error)
    if not needs:
        return []
    recorded = _recorded(system)
    missing = [alts for alts in needs if not any(a in recorded for a in alts)]
    if not missing:
        return []
    names = lambda groups: ", ".join(" or ".join(alts) for alts in groups)
    return [f"metrics {spec.metrics} need {names(needs)} recorded; {system.name} records no "
            f"{names(missing)}, so there are no metric.* columns (record them in "
            "outputs.variables, or give --metrics none)"]


#: Without ``workers`` and ``scheduler``: a grid of at most this much simulated time in all
#: (points to run x stop - start of each, s) runs in this process (:func:`runs_in_process`).
IN_PROCESS_SECONDS = 20.0


def runs_in_process(spec: SweepSpec, n_points: int, system: System) -> bool:
    """Whether ``n_points`` points run serially in this process rather than on Dask.

    ``workers == 0``: yes; ``scheduler`` or ``workers >= 1``: no (as asked); neither given:
    when ``n_points x (stop - start) <= IN_PROCESS_SECONDS``, so a small grid does not pay
    for starting a ``LocalCluster`` (seconds: a scheduler, the worker processes, their
    imports, the FMUs shipped).
    """
    if spec.scheduler:
        return False
    if spec.workers is not None:
        return spec.workers == 0
    ex = system.experiment
    return n_points * (ex.stop - ex.start) <= IN_PROCESS_SECONDS


def _where(spec: SweepSpec, serial: bool) -> str:
    if serial:
        return "in this process"
    if spec.scheduler:
        return f"on the scheduler {spec.scheduler}"
    n = spec.workers or os.cpu_count() or 1
    return f"on a LocalCluster of {n} worker{'s' if n != 1 else ''}"


def _parameter_values(system: System) -> dict[str, float]:
    """Every Real parameter of the run (``"comp.var"`` -> value): the FMU start, then overrides."""
    values = {}
    for name, comp in system.components.items():
        for v in model_description(comp.fmu).modelVariables:
            if v.causality != "parameter" or v.type != "Real":
                continue
            value = comp.parameters.get(v.name, v.start)
            try:
                values[f"{name}.{v.name}"] = float(value)
            except (TypeError, ValueError):
                pass
    return values


def _summary_columns(summary: dict) -> dict:
    row = {k: summary.get(k) for k in ("t_end", "wall_time", "setup_time", "rtf")}
    for name, p in (summary.get("passivity") or {}).items():
        row[f"passivity.{name}.min_margin"] = p.get("min_margin")
        for key in ("verdict", "residual_bound", "margin_lower", "margin_upper"):
            row[f"passivity.{name}.{key}"] = p.get(key)
        row[f"passivity.{name}.passed"] = p.get("passed")
    for name, b in (summary.get("bonds") or {}).items():
        row[f"bond.{name}.residual"] = b.get("residual")
    return row


def _error_columns(error) -> dict:
    if error is None:
        return {}
    if hasattr(error, "to_dict"):
        d = error.to_dict()
        return {"error": d.get("message") or str(error), "error_component": d.get("component"),
                "error_function": d.get("function"), "error_time": d.get("time")}
    return {"error": f"{type(error).__name__}: {error}"}


@dataclass(frozen=True)
class _Job:
    """What every point of a sweep sends its worker: content, no path of the client.

    ``version`` is the client's ``cosim.__version__``; a worker of another
    version refuses the point.
    """

    topology: PackedTopology
    overrides: Overrides             # shared by every point; its grid values are added as sets
    metrics: str | None
    record: bool
    keep_runs: bool
    version: str
    log_level: int | None = None     # the client's ``cosim`` logger level, for the worker's messages


def _pack(spec: SweepSpec, doc: dict, file: Path, system: System) -> tuple[_Job, dict[str, Path]]:
    """The job of ``spec`` and its FMU files on this machine (sha256 -> path)."""
    import logging
    packed, files = pack_topology(doc, file, system)
    return _Job(packed, spec.overrides, spec.metrics, spec.record, spec.keep_runs, cosim_version(),
                logging.getLogger("cosim").getEffectiveLevel()), files


def _worker_messages(level: int | None) -> None:
    """In a worker process without handlers of its own: the ``cosim`` loggers (FMU messages
    among them, :data:`cosim.engine.fmi.slave.FMU_LOGGER`) on stderr at the client's level,
    as ``fmu error: component 'NAME' [fmi2Error]: ...`` (the client's own process keeps its
    handlers)."""
    import logging
    import sys
    logger = logging.getLogger("cosim")
    if level is None or logger.handlers:
        return

    class _Format(logging.Formatter):
        def format(self, record) -> str:
            who = "fmu" if record.name == "cosim.fmu" else "cosim"
            return f"{who} {record.levelname.lower()}: {record.getMessage()}"

    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(_Format())
    logger.addHandler(handler)
    logger.setLevel(level)
    logger.propagate = False


def run_point(spec: SweepSpec, point: dict) -> dict:
    """One full co-simulation of ``point`` in this process; its sweep row.

    Never raises for a failure of the point: a value the loader rejects
    (or a topology that does not load) gives status ``bad_input``; an FMU
    failure, a failing metric or any other exception gives ``failed``, with
    the error (and, for FMU failures, the component, FMI function and time)
    in the row. The run folder is ``spec.out_dir/"points"/ID`` (kept when
    ``spec.keep_runs``).
    """
    spec = replace(spec, out_dir=Path(spec.out_dir).resolve())
    try:
        job, files = _pack(spec, *_load(spec))
    except (TopologyError, ConfigurationError) as exc:
        return {"id": point_id(point), **point, "status": "bad_input", "error": _bad_input_text(exc)}
    row, _ = _run_job(job, point, files, _run_dir(spec, point))
    return row


def _run_dir(spec: SweepSpec, point: dict) -> Path:
    return Path(spec.out_dir) / "points" / point_id(point)


def _bad_input_text(exc: Exception) -> str:
    return "; ".join(str(p) for p in exc.problems) if isinstance(exc, TopologyError) else str(exc)


def _run_job(job: _Job, point: dict, files: dict[str, Path] | None = None,
             run_dir: Path | None = None) -> tuple[dict, dict[str, bytes] | None]:
    """Run ``point`` of ``job`` in this process: its row, and its run folder's files when kept.

    Parameters
    ----------
    files : dict, optional
        sha256 -> FMU file; default: the FMUs shipped to this worker
        (:func:`cosim.engine.packing.local_fmus`).
    run_dir : Path, optional
        The run folder (left in place when ``job.keep_runs``); default: a
        private folder in the worker's scratch space, removed, whose files
        come back as bytes (``{relative path: bytes}``) when ``job.keep_runs``.
    """
    t0 = time.perf_counter()
    _worker_messages(job.log_level)
    row = {"id": point_id(point), **point}
    private = run_dir is None
    if private:
        run_dir = Path(tempfile.mkdtemp(prefix="cosim_point_", dir=_scratch()))
    kept = None
    try:
        if cosim_version() != job.version:
            raise RuntimeError(f"this worker runs cosim {cosim_version()}, the client cosim "
                               f"{job.version}")
        row.update(_simulate_point(job, point, run_dir, local_fmus() if files is None else files))
    except (TopologyError, ConfigurationError) as exc:
        row.update(status="bad_input", error=_bad_input_text(exc))
    except Exception as exc:  # noqa: BLE001 - a sweep records every failure of a point
        row.update(status="failed", **_error_columns(exc))
    finally:
        if private and job.keep_runs:
            kept = {str(f.relative_to(run_dir)): f.read_bytes()
                    for f in sorted(run_dir.rglob("*")) if f.is_file()}
        if private or not job.keep_runs:
            shutil.rmtree(run_dir, ignore_errors=True)
    row["point_time"] = time.perf_counter() - t0
    return row, kept


def _scratch() -> str | None:
    """The Dask worker's local directory (cleaned by Dask), else the temporary folder."""
    try:
        from distributed import get_worker
        return get_worker().local_directory
    except (ImportError, ValueError):
        return None


def _simulate_point(job: _Job, point: dict, run_dir: Path, files: dict[str, Path]) -> dict:
    from cosim.engine.execution import RunOptions, simulate
    system = unpack(job.topology, files, job.overrides,
                    sets=(*job.overrides.sets, *_set_texts(point)))
    if run_dir.exists():
        shutil.rmtree(run_dir)
    # format_child=False: every core already runs a worker; a formatter process per file
    # would only add its start-up (about 20 ms of CPU) to each point
    result = simulate(system, RunOptions(out_dir=run_dir, record=job.record, format_child=False),
                      slave_factory=_cached_slave)
    summary = result.summary(system)
    row = {"status": result.status, **_error_columns(result.error), **_summary_columns(summary)}
    if result.ok and job.metrics:
        summary["parameters"] = _parameter_values(system)
        try:
            metrics = _load_metric(job.metrics)(run_dir, summary)
        except Exception as exc:  # noqa: BLE001
            return {**row, "status": "failed", "error": f"metrics {job.metrics}: "
                    f"{type(exc).__name__}: {exc}"}
        row.update({f"metric.{k}": v for k, v in metrics.items()})
    return row


def _place_run(run_dir: Path, files: dict[str, bytes]) -> None:
    """Write a kept run that came back as bytes to ``run_dir``; its summary.json names the files there."""
    if run_dir.exists():
        shutil.rmtree(run_dir)
    for rel, data in files.items():
        target = run_dir / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        if rel == "summary.json":
            summary = json.loads(data)
            summary["files"] = {k: str(run_dir / Path(v).name) if v else None
                                for k, v in (summary.get("files") or {}).items()}
            data = json.dumps(summary, indent=2).encode()
        target.write_bytes(data)


# --------------------------------------------------------------------------- sweep.csv
def _rank(column: str) -> int:
    if column == "id":
        return 0
    if column in _BASE:
        return 2
    for k, prefix in enumerate(("passivity.", "bond.", "metric."), start=3):
        if column.startswith(prefix):
            return k
    return 1   # a parameter (of this grid or of an earlier one in the same folder)


def _cell(value) -> str:
    if value is None:
        return ""
    return repr(value) if isinstance(value, float) else str(value)


def _parse_cell(column: str, text: str):
    if text == "":
        return None
    if column in _TEXT_COLUMNS or column.endswith(".verdict"):
        return text
    if text in ("True", "False"):
        return text == "True"
    return _value(text)


def read_sweep(path: Path) -> list[dict]:
    """The rows of a ``sweep.csv`` (numbers as int/float, ``True``/``False`` as bool, empty as None)."""
    with open(path, newline="", encoding="utf-8") as f:
        return [{k: _parse_cell(k, v) for k, v in r.items()} for r in csv.DictReader(f)]


class _SweepFile:
    """``sweep.csv``: append rows as they come; extend the header by rewriting when needed."""

    def __init__(self, path: Path, grid_names: Sequence[str]):
        self.path = Path(path)
        self.first = ["id", *grid_names, *_BASE]
        self.rows: list[dict] = []
        self.columns: list[str] = []          # the header on disk
        if self.path.is_file():
            self.rows, self.columns = self._read()

    def _read(self) -> tuple[list[dict], list[str]]:
        """The rows and header of an earlier sweep's file; TopologyError naming the file and
        line when it is not a sweep.csv (bytes that are not UTF-8 text, a NUL, no ``id``)."""
        try:
            rows = read_sweep(self.path)
            with open(self.path, newline="", encoding="utf-8") as f:
                columns = next(csv.reader(f), [])
        except (UnicodeDecodeError, csv.Error, ValueError) as exc:
            raise TopologyError([Problem("$", f"not the sweep.csv of a cosim sweep: "
                                         f"{str(exc)[:200]}", str(self.path),
                                         "use another output folder, or delete its sweep.csv "
                                         "and sweep.json")]) from None
        if rows and "id" not in columns:
            raise TopologyError([Problem("$", "not the sweep.csv of a cosim sweep: no 'id' column",
                                         str(self.path), "use another output folder, or delete "
                                         "its sweep.csv and sweep.json")])
        return rows, columns

    def _order(self, rows: Iterable[dict], first: Sequence[str]) -> list[str]:
        seen = dict.fromkeys(first)
        for r in rows:
            seen.update(dict.fromkeys(r))
        names = list(seen)
        return sorted(names, key=lambda c: (_rank(c), names.index(c)))

    def drop(self, ids: set[str]) -> None:
        """Remove the rows of ``ids`` (points about to be run again); rewrite only if any."""
        kept = [r for r in self.rows if r.get("id") not in ids]
        if len(kept) != len(self.rows):
            self.rows = kept
            self._rewrite()

    def _rewrite(self) -> None:
        tmp = self.path.with_suffix(".csv.tmp")
        with _naming(tmp):
            with open(tmp, "w", newline="") as f:
                w = csv.writer(f)
                w.writerow(self.columns)
                for r in self.rows:
                    w.writerow([_cell(r.get(c)) for c in self.columns])
            os.replace(tmp, self.path)

    def append(self, row: dict) -> None:
        self.rows.append(row)
        columns = self._order([row], self.columns or self.first)
        if columns != self.columns or not self.path.is_file():
            self.columns = columns
            self._rewrite()
            return
        with _naming(self.path), open(self.path, "a", newline="") as f:
            csv.writer(f).writerow([_cell(row.get(c)) for c in self.columns])
            f.flush()


@contextmanager
def _naming(path: Path):
    """An :class:`OSError` of writing ``path`` (a full disk names no file) with its file name."""
    try:
        yield
    except OSError as exc:
        if exc.filename is not None:
            raise
        raise OSError(exc.errno, exc.strerror, str(path)) from None


# --------------------------------------------------------------------------- execution
def _serial(job: _Job, files: dict[str, Path], spec: SweepSpec,
            points: list[dict]) -> Iterator[tuple[dict, None]]:
    """Run each point in this process, with the client's own FMU files, in ``OUT/points/ID``."""
    for p in points:
        yield _run_job(job, p, files, _run_dir(spec, p))


def _distributed(client, job: _Job, points: list[dict]) -> Iterator[tuple[dict, dict | None]]:
    """Submit every point, yield (row, kept files) as they complete (a lost task: a failed row)."""
    from dask.distributed import as_completed
    futures = {client.submit(_run_job, job, p, pure=False): p for p in points}
    for fut in as_completed(futures):
        try:
            row, kept = fut.result()
        except Exception as exc:  # noqa: BLE001 - e.g. KilledWorker: the FMU crashed the process
            p = futures[fut]
            row, kept = {"id": point_id(p), **p, "status": "failed",
                         "error": f"worker: {type(exc).__name__}: {exc}"}, None
        fut.release()
        yield row, kept


def _prepare(client, spec: SweepSpec, files: dict[str, Path]):
    """Refuse workers of another cosim version, then ship the FMUs they lack (a ShipReport)."""
    from cosim.engine.cluster import check_versions, ship_fmus
    states = check_versions(client, spec.scheduler)
    return ship_fmus(client, files, states)


def _local_client(workers: int | None):
    """A ``LocalCluster`` of ``workers`` single-threaded processes (no dashboard) and its client."""
    import logging
    import warnings
    from dask.distributed import Client, LocalCluster
    with warnings.catch_warnings(), _workers_ignore_sigint():   # the scheduler's health endpoint moves
        warnings.filterwarnings("ignore", message="Port .* is already in use")   # off a busy 8787
        cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1,
                               processes=True, dashboard_address=None, host="127.0.0.1",
                               silence_logs=logging.ERROR)
    return Client(cluster), cluster


@contextmanager
def _workers_ignore_sigint():
    """SIGINT ignored while the cluster's worker processes start, so that they inherit it
    ignored (an ignored signal stays ignored across ``exec``, and Python keeps it so).

    A Ctrl-C reaches the whole process group: the workers would each print a
    ``KeyboardInterrupt`` traceback. The client alone handles it
    (:mod:`cosim.engine.interrupt`) and closes the cluster, which ends them.
    The price: a Ctrl-C in the second or two while the cluster starts is not
    seen by the client either (the next one is).
    """
    import signal
    import threading
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    handler = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, handler)


def _connect(address: str):
    """A client of the scheduler at ``address``; bad input when it cannot be reached."""
    from dask.distributed import Client
    try:
        return Client(address, timeout=10)
    except (OSError, TimeoutError, ValueError) as exc:
        raise TopologyError([Problem(f"--scheduler {address}", f"cannot connect to the Dask "
                                     f"scheduler: {exc}", None, "start one with `dask scheduler` "
                                     "(and `dask worker ADDRESS`), or drop --scheduler")]) from exc


@contextmanager
def _client_for(spec: SweepSpec, client, serial: bool) -> Iterator:
    """The Dask client to use (``None``: serial in-process), closing what it opened."""
    if client is not None or serial:
        yield client
        return
    if spec.scheduler:
        c, cluster = _connect(spec.scheduler), None
    else:
        c, cluster = _local_client(spec.workers)
    try:
        yield c
    finally:
        c.close()
        if cluster is not None:
            cluster.close()


def run_points(spec: SweepSpec, points: Sequence[dict], progress: bool = False,
               client=None) -> list[dict]:
    """Run a list of points (any set, not only a grid) the way :func:`run_sweep` does; no sweep.csv.

    ``spec.grid`` is ignored (only its shared settings are used); the Dask
    choice is :func:`run_sweep`'s (``client``, ``spec.scheduler``, a new
    ``LocalCluster`` of ``spec.workers``, or serial: :func:`runs_in_process`).

    Returns
    -------
    list of dict
        The rows (:func:`run_point`), in the order of ``points``.

    Raises
    ------
    TopologyError
        The topology does not load with the shared settings, or the
        cluster is refused (see :func:`run_sweep`).
    """
    points = list(points)
    if not points:
        return []
    spec = _absolute(spec)
    doc, file, system = _load(spec)
    job, files = _pack(spec, doc, file, system)
    serial = client is None and runs_in_process(spec, len(points), system)
    rows = {row["id"]: row for row in _iter_rows(spec, job, files, points, progress, client, serial)}
    return [rows[point_id(p)] for p in points]


def _iter_rows(spec: SweepSpec, job: _Job, files: dict[str, Path], points: list[dict], progress: bool,
               client, serial: bool, shipped: list | None = None) -> Iterator[dict]:
    """Rows of ``points`` as they complete, kept runs placed in ``OUT/points``; a progress bar.

    No client is started for no points. ``shipped`` gets the cluster's
    :class:`~cosim.engine.cluster.ShipReport`.
    """
    if not points:
        return
    from tqdm import tqdm
    with _client_for(spec, client, serial) as c:
        if c is None:
            results = _serial(job, files, spec, points)
        else:
            report = _prepare(c, spec, files)
            if shipped is not None:
                shipped.append(report)
            results = _distributed(c, job, points)
        with tqdm(total=len(points), unit="point", desc="sweep", disable=not progress) as bar:
            for row, kept in results:
                if kept is not None:
                    _place_run(Path(spec.out_dir) / "points" / row["id"], kept)
                yield row
                bar.update(1)


def _absolute(spec: SweepSpec) -> SweepSpec:
    """The topology file and ``out_dir`` as absolute paths (for sweep.json; shipped names stay names)."""
    topo = spec.topology
    path = Path(topo)
    if path.is_file():
        topo = str(path.resolve())
    else:
        resolve_topology(topo)   # raises TopologyError with the did-you-mean
    return replace(spec, topology=topo, out_dir=Path(spec.out_dir).resolve())


def run_sweep(spec: SweepSpec, progress: bool = False, client=None) -> SweepResult:
    """Run every point of ``spec.grid`` not already done; write ``sweep.csv`` as they finish.

    Parameters
    ----------
    spec : SweepSpec
    progress : bool
        A tqdm progress bar over the points (stderr).
    client : dask.distributed.Client, optional
        Run on this client's cluster; otherwise ``spec.scheduler``, or a new
        ``LocalCluster`` of ``spec.workers`` processes (closed at the end),
        or serially in this process when ``spec.workers == 0``.

    Returns
    -------
    SweepResult

    Raises
    ------
    TopologyError
        Bad input, nothing run: unknown topology, a bad ``--set``, a grid
        name that is not a settable parameter (with a did-you-mean), a
        malformed grid, ``workers < 0``, an unreachable scheduler (10 s
        timeout), a worker of another cosim version, an output folder
        holding a sweep of other settings.
    cosim.engine.outlock.FolderBusyError
        Another live sweep writes the output folder.

    Notes
    -----
    When every point is already done nothing is started (no cluster) and
    ``sweep.csv`` is not touched.
    """
    t0 = time.perf_counter()
    spec = _absolute(spec)
    doc, file, system = _preflight(spec)
    with FolderLock(spec.out_dir):       # one sweep per folder (cosim.engine.outlock)
        return _run_sweep(spec, progress, client, t0, (doc, file, system))


def _run_sweep(spec: SweepSpec, progress: bool, client, t0: float, loaded) -> SweepResult:
    doc, file, system = loaded
    sheet = _SweepFile(Path(spec.out_dir) / SWEEP_CSV, [n for n, _ in spec.grid])   # read only
    _check_manifest(spec)
    points = grid_points(spec.grid)      # at most spec.max_points (_preflight)
    ids = [point_id(p) for p in points]
    done = {r["id"]: r for r in sheet.rows if r.get("status") == "ok"}
    todo = [p for p, i in zip(points, ids) if i not in done]
    new: dict[str, dict] = {}
    shipped: list = []
    job, files = _pack(spec, doc, file, system) if todo else (None, {})
    serial = client is None and runs_in_process(spec, len(todo), system)
    for row in _iter_rows(spec, job, files, todo, progress, client, serial, shipped):
        if not new:   # the old rows of points run again go once a point is done (not on refusal)
            sheet.drop({point_id(p) for p in todo})
        sheet.append(row)
        new[row["id"]] = row
    if not spec.keep_runs:
        try:
            (Path(spec.out_dir) / "points").rmdir()   # only when empty
        except OSError:
            pass
    rows = [new.get(i) or done[i] for i in ids]
    where = ("on the caller's Dask client" if client is not None else _where(spec, serial)) if todo else ""
    return SweepResult(rows=rows, path=sheet.path, n_run=len(todo), n_skipped=len(points) - len(todo),
                       n_failed=sum(r.get("status") != "ok" for r in rows),
                       wall_time=time.perf_counter() - t0, shipped=shipped[0] if shipped else None,
                       where=where, notes=metric_notes(spec, system))


#: ``cosim sweep`` lists at most this many points on the console (all are in sweep.csv).
REPORT_POINTS = 50


def _point_line(row: dict, names: Sequence[str], grid_names: Sequence[str]) -> str:
    """``ID  comp.var=value ...  ok  entry: verdict (min margin, coupling error bound) ...``
    of one row (``-`` for an entry no bond bounds)."""
    values = " ".join(f"{n}={_cell(row.get(n))}" for n in grid_names)
    if row.get("status") != "ok":
        return f"  {row['id']}  {values}  {row.get('status')} (the error: sweep.csv, stderr)"
    verdicts = ", ".join(f"{n}: {row.get(f'passivity.{n}.verdict') or '-'} "
                         f"(min margin {_margin(row.get(f'passivity.{n}.min_margin'))} J, "
                         f"coupling error <= {_margin(row.get(f'passivity.{n}.residual_bound'))} J)"
                         for n in names)
    return f"  {row['id']}  {values}  ok  {verdicts}".rstrip()


def _margin(value) -> str:
    try:
        return format(float(value), ".4g")
    except (TypeError, ValueError):
        return "-"


def sweep_report(result: SweepResult, grid_names: Sequence[str] = ()) -> str:
    """The text ``cosim sweep`` prints: counts and where the points ran, the file, each
    point's verdicts (at most :data:`REPORT_POINTS`), the verdicts counted per passivity
    entry, and the notes (:attr:`SweepResult.notes`)."""
    n = len(result.rows)
    where = f", {result.where}" if result.where else ""
    lines = [f"{n} points: {result.n_run} run, {result.n_skipped} skipped, {result.n_failed} failed "
             f"({result.wall_time:.3g} s wall{where})", f"wrote {result.path}"]
    shipped = result.shipped
    if shipped is not None and shipped.fmus:
        lines.append(f"shipped {shipped.fmus} FMU{'s' if shipped.fmus != 1 else ''} "
                     f"({shipped.bytes / 1e6:.3g} MB) to {shipped.workers} "
                     f"worker{'s' if shipped.workers != 1 else ''} in {shipped.seconds:.2g} s")
    names = list(dict.fromkeys(k[len("passivity."):-len(".passed")] for r in result.rows for k in r
                               if k.startswith("passivity.") and k.endswith(".passed")))
    if result.rows:
        lines.append("")
        lines += [_point_line(r, names, grid_names) for r in result.rows[:REPORT_POINTS]]
        if n > REPORT_POINTS:
            lines.append(f"  ... {n - REPORT_POINTS} more points in {result.path.name}")
    if names:
        lines.append("")
        lines.append(f"{'passivity':<20} {'passive':>8} {'active':>8} {'inconclusive':>13} "
                     f"{'no result':>10}")
        for name in names:
            vals = [r.get(f"passivity.{name}.verdict") if r.get("status") == "ok" else None
                    for r in result.rows]
            lines.append(f"{name:<20} {vals.count('passive'):>8} {vals.count('active'):>8} "
                         f"{vals.count('inconclusive'):>13} {vals.count(None):>10}")
    lines += [f"note: {note}" for note in result.notes]
    return "\n".join(lines)
