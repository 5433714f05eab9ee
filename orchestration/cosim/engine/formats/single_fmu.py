"""One FMU run alone (``cosim run X.fmu``), as fmpy's ``simulate_fmu`` runs it.

:func:`load_fmu` makes the :class:`~cosim.engine.structure.system.System` of
one ``.fmu``: one component named after the model, the experiment from the
FMU's ``DefaultExperiment`` (:func:`fmpy_experiment`, as fmpy's
``simulate_fmu``: start ``startTime`` or 0, stop ``stopTime`` or start + 1 s,
step the co-simulation ``fixedInternalStepSize``, else ``stepSize``, doubled
until the run has at most 1000 steps, else ``fmpy.util.auto_interval`` of the
duration, 500 to 1000 steps; ``stop``/``step`` override them), on fmpy's time
grid (``experiment.step_to_grid``: each step ``doStep(t_n, t_(n+1) - t_n)``, a
stop off the grid cut into the last step), every output it can record
recorded (:func:`recordable_outputs`), inputs at their start values. A problem
with the experiment it names the FMU's attribute (``DefaultExperiment
stepSize``), not the JSON path of the document it writes. With an input file (:func:`read_input_csv`) the inputs follow it as in
fmpy (``fmpy.simulation.Input``): a CSV whose first column is ``time`` (s,
non-decreasing; a repeated time is a jump) and whose other columns name
inputs. Before each step from ``t_n`` the FMU gets

* a continuous Real input: the table linearly interpolated at ``t_n`` (at a
  jump, the value after it);
* a discrete input (Integer, Boolean, Enumeration, a discrete Real): the value
  of the last row at or before ``t_n``;
* before the first row / after the last: the first / last value.

The table feeds the FMU through a source component named ``input`` (its
outputs are not recorded), run with the Jacobi algorithm so the step from
``t_n`` gets the value at ``t_n``, as in fmpy.
"""

from __future__ import annotations

import csv
import difflib
import math
import re
import warnings
import zipfile
from bisect import bisect_left
from dataclasses import replace
from pathlib import Path

from cosim.engine.errors import ConfigurationError
from cosim.engine.fmi.slave import VariableInfo
from cosim.engine.structure.system import Component, Connection, VarRef
from cosim.engine.structure.timegrid import integer_multiple

__all__ = ["is_fmu", "load_fmu", "fmpy_experiment", "recordable_outputs", "read_input_csv",
           "InputTable", "InputSlave", "fmpy_interpolate"]

def is_fmu(topology) -> bool:
    """``topology`` names an existing ``.fmu`` file."""
    try:
        path = Path(topology)
    except TypeError:
        return False
    return path.suffix.lower() == ".fmu" and path.is_file()


def _isclose(a: float, b: float) -> bool:
    """fmpy.simulation's ``isclose`` (``math.isclose``: relative 1e-9)."""
    return math.isclose(a, b)


def _model(path: Path):
    from fmpy import read_model_description
    try:
        return read_model_description(str(path), validate=False)
    except (zipfile.BadZipFile, OSError, KeyError, Exception) as exc:  # noqa: BLE001 - any bad archive
        raise ConfigurationError(f"{path}: cannot read the FMU: {exc}") from None


def recordable_outputs(md, file_name: str) -> list[str]:
    """The outputs of ``md`` a run records, in the model's order: every scalar output and
    every element of an array output (``y[1]``, ... for FMI 3.0); the others (Binary,
    Clock, an array of unknown size) are named in one warning (fmpy records no Binary and
    no Clock either)."""
    from cosim.engine.fmi.importer import SCALAR_TYPES, engine_variables
    kept, left = [], []
    for name, v in engine_variables(md).items():
        if v.causality != "output":
            continue
        if v.type in SCALAR_TYPES:
            kept.append(name)
        elif not getattr(v, "dimensions", None) or not getattr(v, "shape", None):
            left.append(f"{name} ({v.type})")
    if left:
        warnings.warn(f"{file_name}: not recorded: {', '.join(left)}; cosim records scalar "
                      f"outputs and array elements (docs/foreign-fmus.md#value-types)",
                      stacklevel=3)
    return kept


def fmpy_experiment(md, ov, file_name: str) -> tuple[float, float, float, float | None]:
    """Start, stop and step (s) of a single-FMU run as fmpy's ``simulate_fmu`` chooses them
    (module docstring), and the grid stop when the stop is off the grid (else None).

    Start ``DefaultExperiment.startTime`` or 0, stop ``stopTime`` or start + 1 s
    (``ov``'s begin, stop, duration first); step ``ov.step``, else the FMU's
    ``fixedInternalStepSize`` or ``stepSize`` doubled until the run has at most
    1000 steps, else ``fmpy.util.auto_interval`` of the duration. The grid stop
    is the first grid point ``start + N h`` at or after the stop when the stop is
    off the grid and the FMU can vary its step (the run's last step is then cut
    at the stop), the last one before it when it cannot (the run then ends there,
    as in fmpy, with a warning: the stop returned is that point).
    """
    ex = md.defaultExperiment
    start = float(ex.startTime) if ex is not None and ex.startTime is not None else 0.0
    t_stop = float(ex.stopTime) if ex is not None and ex.stopTime is not None else start + 1.0
    if ov.begin is not None:
        start = float(ov.begin)
    if ov.stop is not None:
        t_stop = float(ov.stop)
    elif ov.duration is not None:
        t_stop = start + float(ov.duration)
    fixed = getattr(md.coSimulation, "fixedInternalStepSize", None)
    own = fixed if fixed is not None else ex.stepSize if ex is not None else None
    if ov.step is not None:
        h = float(ov.step)
    elif own is not None:
        h = float(own)
        while h > 0 and (t_stop - start) / h > 1000:
            h *= 2
    else:
        from fmpy.util import auto_interval
        h = float(auto_interval(t_stop - start))
    span = t_stop - start
    if not (h > 0 and span > 0 and math.isfinite(span / h)) or integer_multiple(span, h):
        return start, t_stop, h, None
    if md.coSimulation.canHandleVariableCommunicationStepSize:
        return start, t_stop, h, start + math.ceil(span / h) * h
    n = math.floor(span / h)
    if n < 1:
        return start, t_stop, h, None
    warnings.warn(f"{file_name}: the stop {t_stop:.9g} s is off the grid of {h:.9g} s steps and "
                  f"the FMU cannot shorten a step (canHandleVariableCommunicationStepSize is "
                  f"false): the run ends at {start + n * h:.9g} s, as fmpy's", stacklevel=3)
    return start, start + n * h, h, start + n * h


def _of_the_fmu(problem, md, outputs: list[str]):
    """``problem`` of the document :func:`load_fmu` wrote, told in the FMU's terms: its
    DefaultExperiment attribute, its output (``outputs``, as recorded), or the FMU itself,
    instead of a JSON path the user never wrote (command-line problems stay as they are)."""
    path = problem.path
    if not path.startswith("$"):
        return problem
    own = "fixedInternalStepSize" if getattr(md.coSimulation, "fixedInternalStepSize", None) \
        is not None else "DefaultExperiment stepSize"
    where = {"$.experiment.start": "DefaultExperiment startTime",
             "$.experiment.stop": "DefaultExperiment stopTime", "$.experiment.step": own}
    recorded = re.match(r"\$\.outputs\.variables\[(\d+)\]", path)
    text = (where[path] if path in where else
            f"output {outputs[int(recorded.group(1))]}" if recorded else "the FMU")
    return type(problem)(text, problem.message, problem.file, problem.suggestion)


def load_fmu(path, overrides=None):
    """The System of the FMU at ``path`` run alone (module docstring).

    Parameters
    ----------
    path : path-like
        The ``.fmu``.
    overrides : Overrides, optional
        As :func:`cosim.engine.structure.topology.load_document` (``stop``,
        ``step``, ... instead of the DefaultExperiment's; ``sets`` keys are
        ``NAME.variable`` with NAME the component, the model's name), and
        ``inputs``: the input CSV file (:func:`read_input_csv`).

    Raises
    ------
    TopologyError, ConfigurationError
        A bad override or input file (the CLI's exit 2).
    """
    from cosim.engine.structure.overrides import Overrides
    from cosim.engine.structure.topology import Problem, TopologyError, load_document
    ov = overrides if overrides is not None else Overrides()
    inputs = ov.inputs
    path = Path(path).resolve()
    try:
        md = _model(path)
    except ConfigurationError as exc:
        raise TopologyError([Problem("TOPOLOGY", str(exc))]) from None
    name = re.sub(r"\W", "_", str(md.modelName or path.stem)) or "fmu"
    if name == "input":
        name = "fmu"
    start, t_stop, h, grid_stop = fmpy_experiment(md, ov, path.name)
    outputs = recordable_outputs(md, path.name)
    doc = {"name": name,
           "experiment": {"start": start, "stop": t_stop if grid_stop is None else grid_stop,
                          "step": h,
                          "algorithm": "jacobi" if inputs is not None else "gauss-seidel"},
           "components": {name: {"fmu": str(path)}},
           "outputs": {"variables": [f"{name}.{v}" for v in outputs]}}
    given = replace(ov, inputs=None)
    if grid_stop is not None:   # validated on the grid, then cut at the stop (time_grid)
        given = replace(given, stop=None, duration=None, step=None)
    try:
        system = load_document(doc, path, base_dir=path.parent, overrides=given)
    except TopologyError as exc:
        raise TopologyError([_of_the_fmu(p, md, outputs) for p in exc.problems]) from None
    system = replace(system, experiment=replace(system.experiment, step_to_grid=True,
                                                stop=system.experiment.stop if grid_stop is None
                                                else t_stop))
    if inputs is None:
        return system
    try:
        table = read_input_csv(inputs, {v.name: v for v in md.modelVariables
                                        if v.causality == "input"})
    except ConfigurationError as exc:
        raise TopologyError([Problem("--input", str(exc))]) from None
    comps = {"input": Component("input", table, {}), **system.components}
    conns = system.connections + tuple(
        Connection((VarRef("input", c),), VarRef(name, c)) for c in table.columns)
    return replace(system, components=comps, connections=conns)


class InputTable:
    """An input file read (:func:`read_input_csv`): ``t`` and one column per input.

    Attributes
    ----------
    path : Path
    t : list of float
        Times (s), non-decreasing.
    columns : dict of str to list of float
        Per input name, its values.
    types, discrete : dict of str to str / bool
        The input's FMI type; whether it is held (not interpolated).
    """

    def __init__(self, path: Path, t, columns, types, discrete):
        self.path, self.t, self.columns = Path(path), t, columns
        self.types, self.discrete = types, discrete

    def __fspath__(self) -> str:
        return str(self.path)

    def open_slave(self, name: str) -> "InputSlave":
        """The source component that feeds the table (:class:`InputSlave`)."""
        return InputSlave(name, self)


def _problem(path, line, column, text):
    where = f"{path}" + (f", row {line}" if line else "") + (f", column {column!r}" if column else "")
    return ConfigurationError(f"{where}: {text}")


def read_input_csv(path, inputs: dict) -> InputTable:
    """Read an input CSV (module docstring) against the FMU's ``inputs`` (name -> fmpy variable).

    Raises
    ------
    ConfigurationError
        Naming the file, the row (the file's line number, the header being 1)
        and the column of the first problem, with the likely fix.
    """
    path = Path(path)
    try:
        with open(path, newline="", encoding="utf-8") as f:
            rows = list(csv.reader(f))
    except (OSError, UnicodeDecodeError) as exc:
        raise _problem(path, None, None, f"cannot read it: {getattr(exc, 'strerror', None) or exc}") from None
    if not rows or not rows[0]:
        raise _problem(path, 1, None, "no header; the first line names the columns: time,INPUT,...")
    header = [h.strip().strip('"') for h in rows[0]]
    if header[0] != "time":
        raise _problem(path, 1, header[0], "the first column must be 'time' (s)")
    for name in header[1:]:
        if name not in inputs:
            close = difflib.get_close_matches(name, inputs, n=3)
            hint = (f"; did you mean {', '.join(repr(c) for c in close)}?" if close else
                    f"; the FMU's inputs: {', '.join(sorted(inputs)) or 'none'}")
            raise _problem(path, 1, name, f"not an input of the FMU{hint}")
        if inputs[name].type == "String":
            raise _problem(path, 1, name, "a String input cannot be read from an input file; "
                                          "give it with --set")
        if getattr(inputs[name], "dimensions", None) or inputs[name].type in ("Binary", "Clock"):
            kind = "an array" if getattr(inputs[name], "dimensions", None) else f"a {inputs[name].type}"
            raise _problem(path, 1, name, f"{kind} input cannot be read from an input file "
                                          f"(fmpy's read_csv reads scalar numbers)")
    if len(set(header)) != len(header):
        raise _problem(path, 1, None, "a column name appears twice")
    if len(rows) < 2:
        raise _problem(path, 2, None, "no data rows")
    t, cols = [], {n: [] for n in header[1:]}
    for line, row in enumerate(rows[1:], 2):
        if not row:
            continue
        if len(row) != len(header):
            raise _problem(path, line, None, f"{len(row)} values, the header has {len(header)}")
        values = []
        for name, text in zip(header, row):
            try:
                x = float(text)
            except ValueError:
                raise _problem(path, line, name, f"{text.strip()!r} is not a number") from None
            if not math.isfinite(x):
                raise _problem(path, line, name, f"{text.strip()!r} is not a finite number")
            values.append(x)
        if t and values[0] < t[-1]:
            raise _problem(path, line, "time", f"time {values[0]!r} s is before the row above "
                                               f"({t[-1]!r} s); times must not decrease")
        t.append(values[0])
        for name, x in zip(header[1:], values[1:]):
            cols[name].append(x)
    from cosim.engine.fmi.v3 import ENGINE_TYPES     # FMI 3.0 Float64 ... seen as Real ...
    types = {n: ENGINE_TYPES.get(inputs[n].type, inputs[n].type) for n in cols}
    discrete = {n: types[n] != "Real" or inputs[n].variability in ("discrete", "tunable")
                for n in cols}
    return InputTable(path, t, cols, types, discrete)


def fmpy_interpolate(time: float, t, values, discrete: bool, after_event: bool) -> float:
    """The value fmpy's ``Input.interpolate`` gives at ``time`` (s), for one column."""
    if len(t) < 2:
        return values[0]
    i0 = bisect_left(t, time)
    if i0 == 0:
        return values[0]
    if i0 == len(t):
        return values[-1]
    if discrete:
        i = i0 - 1
        if after_event:
            while i + 1 < len(t) and (t[i + 1] < time or _isclose(time, t[i + 1])):
                i += 1
        return values[i]
    if _isclose(time, t[i0]) and i0 < len(t) - 1 and _isclose(t[i0], t[i0 + 1]):
        if after_event:
            while i0 < len(t) - 1 and _isclose(t[i0], t[i0 + 1]):
                i0 += 1
        return values[i0]
    i0 -= 1
    t0, t1 = t[i0], t[i0 + 1]
    w0 = (t1 - time) / (t1 - t0)
    w1 = 1 - w0
    return w0 * values[i0] + w1 * values[i0 + 1]


class InputSlave:
    """A source component (:class:`cosim.engine.fmi.slave.SlaveLike`) whose outputs follow an
    :class:`InputTable`: at communication point ``t`` (s) each output is
    :func:`fmpy_interpolate` of its column (after an event at ``t`` once stepping)."""

    can_get_set_state = False

    def __init__(self, name: str, table: InputTable):
        self.name, self.table, self.time = name, table, 0.0
        self.variables = {c: VariableInfo(c, k, table.types[c], "output", "discrete")
                          for k, c in enumerate(table.columns)}
        self.feedthrough = {c: frozenset() for c in table.columns}
        self._after_event = False

    def instantiate(self, logging_on: bool = False) -> None: ...
    def setup_experiment(self, start, stop=None, tolerance=None) -> None: self.time = start
    def set_start_values(self, values) -> None: ...
    def enter_initialization(self) -> None: ...
    def exit_initialization(self) -> None: self._after_event = True
    def terminate(self) -> None: ...
    def free(self, failed_status=None) -> None: ...
    def enable_rollback(self, on: bool = True) -> None: ...
    def set_inputs(self) -> None: ...

    def get_value(self, name: str) -> float:
        tb = self.table
        return fmpy_interpolate(self.time, tb.t, tb.columns[name], tb.discrete[name],
                                self._after_event)

    def bind(self, inputs, u_index, U, reads, y_index, Y, strings=None) -> None:
        self._reads, self._Y = list(zip(reads, y_index)), Y

    def get_outputs(self) -> None:
        for name, i in self._reads:
            self._Y[i] = self.get_value(name)

    def do_step(self, t: float, h: float) -> None:
        self.time = t + h

    def get_state(self, state=None):
        raise ConfigurationError(f"component {self.name!r} (an input file) has no FMU state")

    set_state = free_state = get_state
