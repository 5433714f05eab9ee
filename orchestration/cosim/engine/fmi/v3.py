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
String                                    String        start values, get/set by name
========================================  ============  ===============================

fmpy resolves every function of the FMI 3.0 API when it loads the library, so
an FMU whose binary lacks one is refused at load (exit 2, "cannot load").
Connections check the engine type, so an Int32 output may feed an Int64 input
(or an FMI 2.0 Integer input). Array variables (``<Dimension>``), Binary and
Clock variables keep their own type (``"Float64 array"``, ``"Binary"``,
``"Clock"``): they can be neither set, connected nor recorded, and a topology
that names one is refused (exit 2).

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
complete: the slave returns normally, so the values at the new communication
point ``t + h`` are read and recorded like any other, and its next
:meth:`FMI3Slave.do_step` raises :class:`~cosim.engine.errors.StopRequested`
(component, time ``t + h``) without calling the FMU. With ``fmi3Discard`` the
step was not made, and :class:`~cosim.engine.errors.StopRequested` is raised
at once with time ``t``. Either way the last communication point every
component completed is the stop time, as for an FMI 2.0 FMU that returns
``fmi2Discard`` with ``fmi2Terminated`` true. A request on the last step of
the run needs no signal. :class:`~cosim.engine.errors.StopRequested` is a
:class:`~cosim.engine.errors.CosimError`: the run ends the way
:func:`cosim.engine.execution.simulate` ends a run on an error it reports
(the files keep every row up to the stop time; ``summary.json``'s ``error``
names the component, ``fmi3DoStep`` and the time), and every slave is then
terminated and freed normally.

Failing calls raise :class:`FMI3Error` (an :class:`~cosim.engine.errors.FMUError`
whose status reads ``fmi3Error`` etc.); FMU log messages go to the slave's
``log`` and, from ``fmi3Warning`` on, to :data:`~cosim.engine.fmi.slave.FMU_LOGGER`
as ``component 'NAME' [fmi3Warning]: text``.
"""

from __future__ import annotations

import ctypes
from ctypes import byref, c_bool, c_char_p, c_double, c_uint, c_void_p
from dataclasses import replace
from pathlib import Path
from typing import Any, Sequence

from cosim.engine.errors import ConfigurationError, FMUError, StopRequested
from cosim.engine.fmi.slave import (FMUSlave, fmpy_slave, log_record, quoted_log, read_model_description,
                                    read_variables, register_log, unregister_log)

__all__ = ["ENGINE_TYPES", "engine_type", "start_value", "EngineVariable", "interface_problem",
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


class EngineVariable:
    """An fmpy FMI 3.0 variable seen with the engine's type (``type``);
    ``fmi_type`` is its FMI 3.0 type, every other attribute is fmpy's."""

    __slots__ = ("_var", "type", "fmi_type", "start")

    def __init__(self, var):
        self._var = var
        self.type = engine_type(var)
        self.fmi_type = var.type
        self.start = start_value(self.type, var.start)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._var, name)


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
    """Variables of one FMI 3.0 type exchanged through an own buffer of that C type."""

    def __init__(self, fmi_type: str, vrs, index, ctype):
        self.n = len(vrs)
        self.vr = (c_uint * self.n)(*vrs)
        self.buf = (ctype * self.n)()
        self.index = tuple(index)
        self.kind = ("bool" if fmi_type == "Boolean" else
                     "float" if fmi_type.startswith("Float") else "int")
        self.set_name = f"fmi3Set{'Int64' if fmi_type == 'Enumeration' else fmi_type}"
        self.get_name = self.set_name.replace("Set", "Get", 1)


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
        variables, self.feedthrough = read_variables(md)
        by_name = {v.name: v for v in md.modelVariables}
        #: name -> FMI 3.0 type ("Float64", "Int32", ...); ``variables`` hold the engine's.
        self.fmi_types = {n: by_name[n].type for n in variables}
        self.variables = {n: replace(info, type=engine_type(by_name[n]),
                                     start=start_value(engine_type(by_name[n]), info.start))
                          for n, info in variables.items()}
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
        self._stop_at: float | None = None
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
                f"scalar Float, Int, Boolean, Enumeration and String variables only")
        return info, self.fmi_types[name]

    def set_value(self, name: str, value) -> None:
        """Set one variable by name (any supported type); slow path."""
        info, kind = self._scalar(name)
        vr = (c_uint * 1)(info.vr)
        if kind == "String":
            self.call("fmi3SetString", vr, 1, (c_char_p * 1)(str(value).encode("utf-8")), 1)
            return
        g = _Group(kind, [info.vr], [0], _ctype(kind))
        g.buf[0] = _to_c(g.kind, value)
        self.call(g.set_name, vr, 1, g.buf, 1)

    def get_value(self, name: str):
        """Value of one variable by name (float, int, bool or str); slow path."""
        info, kind = self._scalar(name)
        vr = (c_uint * 1)(info.vr)
        if kind == "String":
            buf = (c_char_p * 1)()
            self.call("fmi3GetString", vr, 1, buf, 1)
            return (buf[0] or b"").decode("utf-8")
        g = _Group(kind, [info.vr], [0], _ctype(kind))
        self.call(g.get_name, vr, 1, g.buf, 1)
        v = g.buf[0]
        return bool(v) if g.kind == "bool" else float(v) if g.kind == "float" else int(v)

    # ------------------------------------------------------------ hot path
    def bind(self, inputs: Sequence[str], u_index: Sequence[int], U,
             reads: Sequence[str], y_index: Sequence[int], Y) -> None:
        """Wire the slave to the engine's buffers (as :meth:`FMUSlave.bind`).

        Float64 variables on contiguous slots are exchanged in place through
        a pointer into the bus; the other types through own buffers.
        """
        self._U, self._Y = U, Y
        self._in = self._groups(inputs, u_index, U, "input")
        self._out = self._groups(reads, y_index, Y, "read")
        self.set_inputs = self._set_all if (self._in[0] or self._in[3]) else self._noop
        self.get_outputs = self._get_all if (self._out[0] or self._out[3]) else self._noop

    def _groups(self, names, index, buf, role):
        by_type: dict[str, list] = {}
        for n, i in zip(names, index):
            info = self.variable(n, role)
            if info.type not in ("Real", "Integer", "Enumeration", "Boolean"):
                raise ConfigurationError(
                    f"component {self.name!r}: {n!r} is a {info.type} variable; only scalar "
                    f"Float, Int, Enumeration and Boolean variables can be connected or observed")
            by_type.setdefault(self.fmi_types[n], []).append((info.vr, i))
        direct = by_type.pop("Float64", [])
        slots = [i for _, i in direct]
        if slots and slots != list(range(slots[0], slots[0] + len(slots))):
            by_type["Float64"], direct, slots = direct, [], []   # not one slice: buffered
        n = len(direct)
        vr = (c_uint * n)(*[v for v, _ in direct]) if n else None
        ptr = (ctypes.cast(ctypes.addressof(buf) + 8 * slots[0], ctypes.POINTER(c_double))
               if n else None)   # buf is kept alive by self._U / self._Y
        groups = tuple(_Group(t, [v for v, _ in g], [i for _, i in g], _ctype(t))
                       for t, g in by_type.items())
        for g in groups:
            g.set_fn, g.get_fn = self.f[g.set_name], self.f[g.get_name]
        return (n, vr, ptr, groups)

    def _set_all(self) -> None:
        n, vr, ptr, groups = self._in
        c = self._c
        if n:
            st = self._fSet64(c, vr, n, ptr, n)
            if st > _OK_MAX:
                raise self.fail("fmi3SetFloat64", st, self.time)
        U = self._U
        for g in groups:
            buf, kind = g.buf, g.kind
            for k, i in enumerate(g.index):
                buf[k] = _to_c(kind, U[i])
            st = g.set_fn(c, g.vr, g.n, buf, g.n)
            if st > _OK_MAX:
                raise self.fail(g.set_name, st, self.time)

    def _get_all(self) -> None:
        n, vr, ptr, groups = self._out
        c = self._c
        if n:
            st = self._fGet64(c, vr, n, ptr, n)
            if st > _OK_MAX:
                raise self.fail("fmi3GetFloat64", st, self.time)
        Y = self._Y
        for g in groups:
            st = g.get_fn(c, g.vr, g.n, g.buf, g.n)
            if st > _OK_MAX:
                raise self.fail(g.get_name, st, self.time)
            buf = g.buf
            for k, i in enumerate(g.index):
                Y[i] = float(buf[k])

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
            raise self._stop_request(self._stop_at)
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
            self._stop_at = t + h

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


def _ctype(fmi_type: str):
    from fmpy import fmi3
    return getattr(fmi3, f"fmi3{'Int64' if fmi_type == 'Enumeration' else fmi_type}")


def _to_c(kind: str, value):
    if kind == "bool":
        return bool(value)
    if kind == "float":
        return float(value)
    return int(round(value)) if isinstance(value, float) else int(value)

