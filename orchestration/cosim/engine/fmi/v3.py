"""The FMI 3.0 co-simulation slave adapter over fmpy's :class:`fmpy.fmi3.FMU3Slave`.

:class:`FMI3Slave` offers the master algorithms what :class:`~cosim.engine.fmi.slave.FMUSlave`
offers for FMI 2.0 (the same life cycle, :class:`~cosim.engine.fmi.slave.SlaveLike`
methods and log handling), so FMI 2.0 and FMI 3.0 FMUs run side by side in one system.
:func:`cosim.engine.fmi.importer.open_slave` picks the adapter from the
modelDescription's ``fmiVersion``.

Variable types
--------------
The engine's variable model has the FMI 2.0 types; FMI 3.0's map onto them
(:data:`ENGINE_TYPES`):

========================================  ============  ===============================
FMI 3.0                                   engine        on the signal bus (a C double)
========================================  ============  ===============================
Float64, Float32                          Real          Float32 rounded to float on set
Int8, UInt8, Int16, UInt16, Int32,        Integer       rounded half to even on set (not
UInt32, Int64, UInt64                                   range-checked per step); exact up
                                                        to 2**53 in magnitude
Boolean                                   Boolean       nonzero is true
Enumeration (Int64 calls)                 Enumeration   as Integer
String                                    String        the number of its text in the
                                                        run's StringTable
an array's element ``y[1]``, ...          its type's    the whole array is got (and, for
                                                        an input, set) per step
========================================  ============  ===============================

fmpy resolves every function of the FMI 3.0 API when it loads the library, so
an FMU whose binary lacks one is refused at load (exit 2, "cannot load").
Connections check the engine type, so an Int32 output may feed an Int64 input
(or an FMI 2.0 Integer input). An array variable (``<Dimension>``) of known
size is seen as its elements (:func:`array_elements`: ``y[1]``, ``y[2]``, ...,
``y[1,2]`` for two dimensions, 1-based, row-major), each one a variable of
the array's type; the array itself keeps the type ``"Float64 array"``, and
Binary and Clock variables theirs (``"Binary"``, ``"Clock"``): those can be
neither set, connected nor recorded, a topology that names one is refused
(exit 2) and the default recording leaves them out.

Stepping
--------
The FMU is instantiated without event mode and without early return
(``eventModeUsed = earlyReturnAllowed = false``), so every ``fmi3DoStep``
either completes its whole step or fails. ``start`` and ``stop`` of
:meth:`FMI3Slave.setup_experiment` go to ``fmi3EnterInitializationMode``
(FMI 3.0 has no ``fmi2SetupExperiment``).

Stop requests
-------------
An FMU may ask to end the simulation: ``fmi3DoStep`` sets
``terminateSimulation``. With status ``fmi3OK``/``fmi3Warning`` the step is
complete: the slave returns normally and notes the request
(:meth:`~cosim.engine.fmi.slave.FMUSlave.note_stop`), so the values at the new
communication point ``t + h`` are read and recorded like any other, and the
run's time loop ends after that step (a further :meth:`FMI3Slave.do_step`
would raise :class:`~cosim.engine.errors.StopRequested` without calling the
FMU). With ``fmi3Discard`` the step was not made, and
:class:`~cosim.engine.errors.StopRequested` is raised at once with time
``t``. An FMI 2.0 FMU that returns ``fmi2Discard`` with ``fmi2Terminated`` is
treated the same way: as a made step when ``fmi2LastSuccessfulTime`` is the
step's end, as a refused one otherwise. The run ends normally
(:mod:`cosim.engine.execution`), ``summary.json``'s ``ended_by`` naming the
component, ``fmi3DoStep`` and the time, and every slave is then terminated
and freed normally.

Failing calls raise :class:`FMI3Error` (an :class:`~cosim.engine.errors.FMUError`
whose status reads ``fmi3Error`` etc.); FMU log messages go to the slave's
``log`` and, from ``fmi3Warning`` on, to :data:`~cosim.engine.fmi.slave.FMU_LOGGER`
as ``component 'NAME' [fmi3Warning]: text``.
"""

from __future__ import annotations

import ctypes
from ctypes import byref, c_bool, c_double, c_uint, c_void_p
from dataclasses import replace
from pathlib import Path
from typing import Any, Sequence

from cosim.engine.errors import ConfigurationError, FMUError, StopRequested
from cosim.engine.fmi.slave import (FMUSlave, _StrGroup, fmpy_slave, log_record, quoted_log,
                                    read_model_description, read_variables, register_log,
                                    unregister_log)

__all__ = ["ENGINE_TYPES", "engine_type", "start_value", "array_elements", "EngineVariable",
           "engine_view", "interface_problem",
           "FMI3Error", "FMI3Slave", "status_name3"]

_OK_MAX = 1          # fmi3Warning: anything above is a failure

#: FMI 3.0 type -> the engine's type (module docstring).
ENGINE_TYPES = {"Float64": "Real", "Float32": "Real",
                "Int8": "Integer", "UInt8": "Integer", "Int16": "Integer", "UInt16": "Integer",
                "Int32": "Integer", "UInt32": "Integer", "Int64": "Integer", "UInt64": "Integer",
                "Boolean": "Boolean", "String": "String", "Enumeration": "Enumeration"}

_STATUS = ("fmi3OK", "fmi3Warning", "fmi3Discard", "fmi3Error", "fmi3Fatal")


def status_name3(status) -> str:
    """``fmi3Status`` name of ``status``, e.g. ``3 -> "fmi3Error"``."""
    if isinstance(status, str):
        return status
    st = int(status)
    return _STATUS[st] if 0 <= st < len(_STATUS) else f"illegal status {st}"


class FMI3Error(FMUError):
    """An FMI 3.0 call returned ``fmi3Discard``, ``fmi3Error`` or ``fmi3Fatal`` (CLI exit 3)."""

    @property
    def status_name(self) -> str:
        """``fmi3Status`` name, e.g. ``"fmi3Error"``."""
        return status_name3(self.status)


def engine_type(var) -> str:
    """The engine's type of an fmpy FMI 3.0 ``ModelVariable`` (module docstring)."""
    if getattr(var, "dimensions", None):
        return f"{var.type} array"
    return ENGINE_TYPES.get(var.type, var.type)


def start_value(kind: str, text):
    """A start value as fmpy reads it from an FMI 3.0 file (text) in the engine's ``kind``
    (``float``, ``int``, ``bool``; other kinds and unparsable text unchanged)."""
    if not isinstance(text, str):
        return text
    try:
        if kind == "Real":
            return float(text)
        if kind in ("Integer", "Enumeration"):
            return int(text)
    except ValueError:
        return text
    if kind == "Boolean":
        return {"true": True, "1": True, "false": False, "0": False}.get(text.strip(), text)
    return text


def array_elements(var) -> list[tuple[str, int]]:
    """The elements of an FMI 3.0 array variable as ``(name, flat index)``: ``y[1]``, ``y[2]``,
    ... (``y[1,2]`` for two dimensions), 1-based, in the FMU's row-major order; [] for a
    scalar or an array whose size fmpy cannot tell (a dimension held by a variable without
    a start value)."""
    shape = getattr(var, "shape", None) or ()
    if not getattr(var, "dimensions", None) or not shape or 0 in shape:
        return []
    import itertools
    return [(f"{var.name}[{','.join(str(i + 1) for i in idx)}]", k)
            for k, idx in enumerate(itertools.product(*(range(n) for n in shape)))]


def _element_start(var, k: int):
    """Element ``k`` of an array's start value (fmpy keeps it as text ``"1 2"``), or None."""
    text = var.start
    if text is None:
        return None
    parts = str(text).split()
    return parts[k] if k < len(parts) else None


class EngineVariable:
    """An fmpy FMI 3.0 variable seen with the engine's type (``type``);
    ``fmi_type`` is its FMI 3.0 type, every other attribute is fmpy's. For an array
    element (``element`` its flat index), ``name`` is the element's (``y[1]``) and the
    type the scalar one."""

    __slots__ = ("_var", "type", "fmi_type", "start", "name", "element")

    def __init__(self, var, element: tuple[str, int] | None = None):
        self._var = var
        self.fmi_type = var.type
        if element is None:
            self.name, self.element = var.name, None
            self.type = engine_type(var)
            self.start = start_value(self.type, var.start)
        else:
            self.name, self.element = element
            self.type = ENGINE_TYPES.get(var.type, var.type)
            self.start = start_value(self.type, _element_start(var, self.element))

    def __getattr__(self, name: str) -> Any:
        return getattr(self._var, name)


def engine_view(md) -> dict:
    """Name -> :class:`EngineVariable` of every variable of ``md``, each array followed by
    its elements (:func:`array_elements`)."""
    out = {}
    for v in md.modelVariables:
        out[v.name] = EngineVariable(v)
        for element in array_elements(v):
            out[element[0]] = EngineVariable(v, element)
    return out


def interface_problem(md, file_name: str) -> str | None:
    """Why an FMI 3.0 model description cannot be a co-simulation slave, or None."""
    if md.coSimulation is None:
        kinds = [k for k, present in (("model exchange", md.modelExchange),
                                      ("scheduled execution", md.scheduledExecution)) if present]
        return (f"{file_name} is an FMI 3.0 FMU without co-simulation "
                f"({' and '.join(kinds) or 'no interface'} only); cosim runs co-simulation FMUs")
    return None


_LOG_CALLBACK = None


def _log3(env, status, category, message):  # pragma: no cover - C callback
    log_record(env, status, message)


def _log_callback():
    """The one ``fmi3LogMessageCallback`` (kept alive for the process)."""
    global _LOG_CALLBACK
    if _LOG_CALLBACK is None:
        from fmpy.fmi3 import fmi3LogMessageCallback
        _LOG_CALLBACK = fmi3LogMessageCallback(_log3)
    return _LOG_CALLBACK


class _Group:
    """Scalar variables of one FMI 3.0 type exchanged through an own buffer of that C type."""

    def __init__(self, fmi_type: str, vrs, index, ctype):
        self.n = len(vrs)
        self.vr = (c_uint * self.n)(*vrs)
        self.buf = (ctype * self.n)()
        self.index = tuple(index)
        self.kind = ("bool" if fmi_type == "Boolean" else
                     "float" if fmi_type.startswith("Float") else "int")
        self.set_name = f"fmi3Set{'Int64' if fmi_type == 'Enumeration' else fmi_type}"
        self.get_name = self.set_name.replace("Set", "Get", 1)

    def bind(self, f) -> "_Group":
        """Take the FMU's set and get functions from ``f`` (fmpy's function table)."""
        self.set_fn, self.get_fn = f[self.set_name], f[self.get_name]
        return self

    def set(self, slave, U) -> None:
        """The bus values ``U[index]`` into the FMU (converted to the C type)."""
        buf, kind = self.buf, self.kind
        for k, i in enumerate(self.index):
            buf[k] = _to_c(kind, U[i])
        slave.checked(self.set_fn, self.set_name, self.vr, self.n, buf, self.n)

    def get(self, slave, Y) -> None:
        """The FMU's values into ``Y[index]`` (as doubles)."""
        buf = self.buf
        slave.checked(self.get_fn, self.get_name, self.vr, self.n, buf, self.n)
        for k, i in enumerate(self.index):
            Y[i] = float(buf[k])


class _ArrayGroup(_Group):
    """Elements of one array variable: the whole array through an own buffer, ``picks``
    ``(flat index, bus slot)`` the elements exchanged. Setting reads the array first, so
    the elements not connected keep their values; ``known`` (the values set so far, for
    a slave not yet initialised, which may not be read) stands in for that read."""

    def __init__(self, fmi_type: str, vr: int, size: int, picks, ctype, known=None):
        super().__init__(fmi_type, [vr], [], ctype)
        self.size, self.buf, self.picks, self.known = size, (ctype * size)(), tuple(picks), known

    def set(self, slave, U) -> None:
        buf, kind = self.buf, self.kind
        if self.known is None:
            slave.checked(self.get_fn, self.get_name, self.vr, 1, buf, self.size)
        else:
            for k, x in enumerate(self.known):
                buf[k] = _to_c(kind, x)
        for k, i in self.picks:
            buf[k] = _to_c(kind, U[i])
        slave.checked(self.set_fn, self.set_name, self.vr, 1, buf, self.size)

    def get(self, slave, Y) -> None:
        buf = self.buf
        slave.checked(self.get_fn, self.get_name, self.vr, 1, buf, self.size)
        for k, i in self.picks:
            Y[i] = float(buf[k])


class _StrGroup3(_StrGroup):
    """String variables: texts through ``fmi3String`` buffers, on the bus the numbers of a
    :class:`~cosim.engine.observer._csvformat.StringTable`."""

    set_name, get_name = "fmi3SetString", "fmi3GetString"

    def bind(self, f) -> "_StrGroup3":
        self.set_fn, self.get_fn = f[self.set_name], f[self.get_name]
        return self

    def set(self, slave, U) -> None:
        raw = self.table.raw
        for k, i in enumerate(self.index):
            self.buf[k] = raw[int(U[i])]
        slave.checked(self.set_fn, self.set_name, self.vr, self.n, self.buf, self.n)

    def get(self, slave, Y) -> None:
        slave.checked(self.get_fn, self.get_name, self.vr, self.n, self.buf, self.n)
        number = self.table.number
        for k, i in enumerate(self.index):
            Y[i] = number((self.buf[k] or b"").decode("utf-8", "replace"))


class FMI3Slave(FMUSlave):
    """One FMI 3.0 co-simulation instance, ready for a master algorithm.

    Parameters
    ----------
    name : str
        Instance name (the component's key in the topology).
    fmu_path : path-like
        The ``.fmu`` file.
    unzip_dir : path-like, optional
        An already extracted copy; default: a temporary one removed by :meth:`free`.
    model_description : fmpy ModelDescription, optional
        Already read; default: read here.

    Notes
    -----
    Life cycle as :class:`~cosim.engine.fmi.slave.FMUSlave`'s:
    ``instantiate -> setup_experiment -> set_start_values -> enter_initialization
    -> exit_initialization -> bind -> (set_inputs, do_step, get_outputs)* ->
    terminate -> free``. :meth:`raw_real_calls` is None: the master calls the
    three hot-path methods.
    """

    def __init__(self, name: str, fmu_path, unzip_dir=None, model_description=None):
        from fmpy.fmi3 import FMU3Slave
        path = Path(fmu_path)
        md = model_description or read_model_description(name, path)
        problem = (f"{path.name} is FMI {md.fmiVersion}, not 3.0"
                   if not str(md.fmiVersion).startswith("3.") else interface_problem(md, path.name))
        if problem:
            raise ConfigurationError(f"component {name!r}: {problem}")
        self.name, self.path, self.model_description = name, path, md
        variables, feed = read_variables(md)
        view = engine_view(md)
        #: name -> FMI 3.0 type ("Float64", "Int32", ...); ``variables`` hold the engine's.
        self.fmi_types = {n: v.fmi_type for n, v in view.items()}
        self.variables = {n: replace(variables[v._var.name], name=n, type=v.type, start=v.start)
                          for n, v in view.items()}
        #: array element name -> (its array's name, flat index, the array's size)
        self.elements = {n: (v._var.name, v.element, len(array_elements(v._var)))
                         for n, v in view.items() if v.element is not None}
        self.feedthrough = _element_feedthrough(feed, self.elements)
        self._md_vars = {v.name: v for v in md.modelVariables}
        self._array_starts: dict[str, list] = {}   # array -> its values set before initialisation
        self.can_get_set_state = bool(md.coSimulation.canGetAndSetFMUstate)
        self.takes_gil = False
        self._own_dir = unzip_dir is None
        self.unzip_dir = Path(unzip_dir) if unzip_dir is not None else self._extract(name, path)
        self._log_key, self.log = register_log(name, status_name3)
        try:
            fmu = fmpy_slave(FMU3Slave, guid=md.guid, unzipDirectory=str(self.unzip_dir),
                            modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        except Exception as exc:
            unregister_log(self._log_key)
            self._cleanup_dir()
            raise ConfigurationError(f"component {name!r}: cannot load {str(path)!r}: {exc}") from exc
        self.fmu = fmu
        self.f = fmu._functions          # raw ctypes functions, argtypes set by fmpy
        self._c = None
        self.time = 0.0
        self._start, self._stop, self._tolerance = 0.0, None, None
        self._state = "loaded"
        self._noset = True
        self._stop_at: StopRequested | None = None
        self.stop_requests: list = []
        self._flags = (c_bool(), c_bool(), c_bool(), c_double())
        self._flag_refs = tuple(byref(x) for x in self._flags)
        self._fDoStep = self.f["fmi3DoStep"]
        self._fSet64, self._fGet64 = self.f["fmi3SetFloat64"], self.f["fmi3GetFloat64"]
        self.set_inputs = self._noop
        self.get_outputs = self._noop

    # ------------------------------------------------------------ calls
    def fail(self, function: str, status: int, time: float | None = None) -> FMI3Error:
        """The :class:`FMI3Error` for a failed call (quotes the FMU's last log messages)."""
        quoted = quoted_log(self.log, status_name3)
        return FMI3Error(self.name, function, int(status), self.time if time is None else time,
                         f"FMU log: {quoted}" if quoted else "")

    def call(self, function: str, *args) -> int:
        """``function(instance, *args)``; :class:`FMI3Error` on Discard/Error/Fatal."""
        status = self.f[function](self._c, *args)
        if status > _OK_MAX:
            raise self.fail(function, status)
        return status

    # ------------------------------------------------------------ life cycle
    def instantiate(self, logging_on: bool = False) -> None:
        """``fmi3InstantiateCoSimulation`` (not visible, no event mode, no early return)."""
        from fmpy.fmi3 import fmi3IntermediateUpdateCallback
        self._no_update = fmi3IntermediateUpdateCallback()     # NULL: no intermediate update
        resources = str(self.unzip_dir / "resources") + "/"
        c = self.f["fmi3InstantiateCoSimulation"](
            self.name.encode(), self.model_description.guid.encode(), resources.encode(),
            False, bool(logging_on), False, False, (c_uint * 0)(), 0,
            c_void_p(self._log_key), _log_callback(), self._no_update)
        if not c:
            raise self.fail("fmi3InstantiateCoSimulation", 3, None)
        self._c = c
        self.fmu.component = c
        self._state = "instantiated"

    def setup_experiment(self, start: float, stop: float | None = None,
                         tolerance: float | None = None) -> None:
        """Keep start and stop time (s) and tolerance for :meth:`enter_initialization`."""
        self.time = start
        self._start, self._stop, self._tolerance = float(start), stop, tolerance

    def enter_initialization(self) -> None:
        """``fmi3EnterInitializationMode(tolerance, start, stop)``."""
        tol, stop = self._tolerance, self._stop
        self.call("fmi3EnterInitializationMode", tol is not None,
                  0.0 if tol is None else float(tol), self._start,
                  stop is not None, 0.0 if stop is None else float(stop))
        self._state = "initializing"

    def exit_initialization(self) -> None:
        """``fmi3ExitInitializationMode`` (the FMU is then in step mode)."""
        self.call("fmi3ExitInitializationMode")
        self._state = "stepping"

    def terminate(self) -> None:
        """``fmi3Terminate`` (only after a successful initialisation)."""
        if self._state in ("initializing", "stepping"):
            self._state = "terminated"
            self.call("fmi3Terminate")

    def free(self, failed_status: int | None = None) -> None:
        """``fmi3FreeInstance`` (not after ``fmi3Fatal``), unload, remove the extracted copy."""
        try:
            if self._state != "loaded" and failed_status != 4:
                self.f["fmi3FreeInstance"](self._c)
            self._state = "loaded"
            self.fmu.freeLibrary()
        finally:
            unregister_log(self._log_key)
            self._cleanup_dir()

    # ------------------------------------------------------------ values by name
    def _scalar(self, name: str):
        info = self.variable(name)
        if info.type not in ENGINE_TYPES.values():
            raise ConfigurationError(
                f"component {self.name!r}: {name!r} is a {info.type} variable; cosim exchanges "
                f"scalar Float, Int, Boolean, Enumeration and String variables and array "
                f"elements ({name}[1], ...) only")
        return info, self.fmi_types[name]

    def checked(self, fn, function: str, *args) -> None:
        """``fn(instance, *args)`` (the raw ctypes ``function``); :class:`FMI3Error` on
        Discard/Error/Fatal."""
        st = fn(self._c, *args)
        if st > _OK_MAX:
            raise self.fail(function, st, self.time)

    def _one(self, name: str):
        """A group exchanging variable ``name`` alone (slot 0), bound to the FMU."""
        info, kind = self._scalar(name)
        if kind == "String":
            from cosim.engine.observer._csvformat import StringTable
            return _StrGroup3([info.vr], [0], StringTable()).bind(self.f)
        if name in self.elements:
            array, k, size = self.elements[name]
            known = None
            if self._state == "instantiated":   # start values, and those set since
                known = self._array_starts.setdefault(array, [
                    self.variables[e].start or 0 for e, _ in array_elements(self._md_vars[array])])
            return _ArrayGroup(kind, info.vr, size, [(k, 0)], _ctype(kind), known).bind(self.f)
        return _Group(kind, [info.vr], [0], _ctype(kind)).bind(self.f)

    def set_value(self, name: str, value) -> None:
        """Set one variable or array element by name (any supported type); slow path."""
        g = self._one(name)
        if isinstance(g, _StrGroup3):
            g.set(self, [g.table.number(str(value))])
            return
        g.set(self, [value])
        if isinstance(g, _ArrayGroup) and g.known is not None:
            g.known[g.picks[0][0]] = value

    def get_value(self, name: str):
        """Value of one variable or array element by name (float, int, bool or str); slow path."""
        g, Y = self._one(name), [0.0]
        g.get(self, Y)
        if isinstance(g, _StrGroup3):
            return g.table.texts[int(Y[0])]
        return bool(Y[0]) if g.kind == "bool" else Y[0] if g.kind == "float" else int(Y[0])

    # ------------------------------------------------------------ hot path
    def bind(self, inputs: Sequence[str], u_index: Sequence[int], U,
             reads: Sequence[str], y_index: Sequence[int], Y, strings=None) -> None:
        """Wire the slave to the engine's buffers (as :meth:`FMUSlave.bind`).

        Float64 variables on contiguous slots are exchanged in place through
        a pointer into the bus; the other types, array elements and Strings
        (``strings``: the run's StringTable) through own buffers.
        """
        self._U, self._Y = U, Y
        self._strings = strings
        self._in = self._groups(inputs, u_index, U, "input")
        self._out = self._groups(reads, y_index, Y, "read")
        self.set_inputs = self._set_all if (self._in[0] or self._in[3]) else self._noop
        self.get_outputs = self._get_all if (self._out[0] or self._out[3]) else self._noop

    def _groups(self, names, index, buf, role):
        by_type: dict[str, list] = {}
        arrays: dict[str, list] = {}
        for n, i in zip(names, index):
            info = self.variable(n, role)
            if info.type not in ENGINE_TYPES.values():
                raise ConfigurationError(
                    f"component {self.name!r}: {n!r} is a {info.type} variable; only scalar "
                    f"Float, Int, Enumeration, Boolean and String variables and array elements "
                    f"can be connected or observed")
            if n in self.elements:
                arrays.setdefault(self.elements[n][0], []).append((self.elements[n][1], i))
            else:
                by_type.setdefault(self.fmi_types[n], []).append((info.vr, i))
        direct = by_type.pop("Float64", [])
        slots = [i for _, i in direct]
        if slots and slots != list(range(slots[0], slots[0] + len(slots))):
            by_type["Float64"], direct, slots = direct, [], []   # not one slice: buffered
        n = len(direct)
        vr = (c_uint * n)(*[v for v, _ in direct]) if n else None
        ptr = (ctypes.cast(ctypes.addressof(buf) + 8 * slots[0], ctypes.POINTER(c_double))
               if n else None)   # buf is kept alive by self._U / self._Y
        groups = [_StrGroup3([v for v, _ in g], [i for _, i in g], self._strings) if t == "String"
                  else _Group(t, [v for v, _ in g], [i for _, i in g], _ctype(t))
                  for t, g in by_type.items()]
        for array, picks in arrays.items():
            kind, size = self.fmi_types[array], len(array_elements(self._md_vars[array]))
            groups.append(_ArrayGroup(kind, self.variables[array].vr, size, picks, _ctype(kind)))
        return (n, vr, ptr, tuple(g.bind(self.f) for g in groups))

    def _set_all(self) -> None:
        n, vr, ptr, groups = self._in
        if n:
            self.checked(self._fSet64, "fmi3SetFloat64", vr, n, ptr, n)
        U = self._U
        for g in groups:
            g.set(self, U)

    def _get_all(self) -> None:
        n, vr, ptr, groups = self._out
        if n:
            self.checked(self._fGet64, "fmi3GetFloat64", vr, n, ptr, n)
        Y = self._Y
        for g in groups:
            g.get(self, Y)

    def raw_real_calls(self):
        """None: the FMI 3.0 hot path is :meth:`set_inputs`, :meth:`do_step`, :meth:`get_outputs`."""
        return None

    def do_step(self, t: float, h: float) -> None:
        """``fmi3DoStep(t, h)``: advance from communication point ``t`` (s) by ``h`` (s).

        Raises
        ------
        StopRequested
            The FMU asked to end the simulation (module docstring).
        FMI3Error
            The step failed, or the FMU returned early although not allowed to.
        """
        if self._stop_at is not None:
            raise self._stop_at
        event, terminate, early, last = self._flags
        st = self._fDoStep(self._c, t, h, self._noset, *self._flag_refs)
        if st > _OK_MAX:
            if st == 2 and terminate.value:
                raise self._stop_request(t)
            raise self.fail("fmi3DoStep", st, t)
        if early.value:
            raise FMI3Error(self.name, "fmi3DoStep", st, t,
                            f"returned early at t = {last.value:.9g} s although "
                            "earlyReturnAllowed is false")
        self.time = t + h
        if terminate.value:
            self.note_stop(self._stop_request(t + h))

    def _stop_request(self, time: float) -> StopRequested:
        quoted = quoted_log(self.log, status_name3)
        return StopRequested(self.name, "fmi3DoStep", time,
                             message="the FMU set terminateSimulation" + (f"; FMU log: {quoted}" if quoted else ""))

    def enable_rollback(self, on: bool = True) -> None:
        """Tell ``fmi3DoStep`` that the master may restore an earlier state."""
        self._noset = not on

    # ------------------------------------------------------------ FMU state
    def get_state(self, state=None):
        """``fmi3GetFMUState``; reuses ``state`` (overwritten in place) when given."""
        if not self.can_get_set_state:
            raise ConfigurationError(f"component {self.name!r} cannot get/set its FMU state "
                                     f"(canGetAndSetFMUState is false)")
        if state is None:
            state = c_void_p()
        self.call("fmi3GetFMUState", byref(state))
        return state

    def set_state(self, state) -> None:
        """``fmi3SetFMUState``."""
        self.call("fmi3SetFMUState", state)

    def free_state(self, state) -> None:
        """``fmi3FreeFMUState``."""
        if state is not None and state.value:
            self.call("fmi3FreeFMUState", byref(state))


def _element_feedthrough(feed: dict, elements: dict) -> dict:
    """``feed`` (output -> inputs it depends on) with array inputs replaced by their elements
    and each element of an array output depending on what the array does."""
    of = {}
    for name, (array, _, _) in elements.items():
        of.setdefault(array, []).append(name)

    def expand(deps):
        return None if deps is None else frozenset(e for d in deps for e in of.get(d, [d]))
    out = {name: expand(deps) for name, deps in feed.items()}
    for name, (array, _, _) in elements.items():
        if array in feed:
            out[name] = out[array]
    return out


def _ctype(fmi_type: str):
    from fmpy import fmi3
    return getattr(fmi3, f"fmi3{'Int64' if fmi_type == 'Enumeration' else fmi_type}")


def _to_c(kind: str, value):
    if kind == "bool":
        return bool(value)
    if kind == "float":
        return float(value)
    return int(round(value)) if isinstance(value, float) else int(value)

