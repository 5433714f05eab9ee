"""The FMI 2.0 co-simulation slave adapter over fmpy's :class:`fmpy.fmi2.FMU2Slave`.

Two layers, as in fmpy:

* :class:`FMI2Calls` -- the thin layer: the raw ctypes functions fmpy loaded
  from the FMU's shared library, each call checked; any status worse than
  ``fmi2Warning`` raises :class:`~cosim.engine.errors.FMUError` naming the component,
  the FMI function, the status and the simulation time.
* :class:`FMUSlave` -- the adapter the master algorithms talk to: life cycle
  (instantiate, setup, initialisation mode, terminate, free), start values of
  any type by name, FMU state save/restore, and the hot-path trio
  :meth:`FMUSlave.set_inputs`, :meth:`FMUSlave.do_step`,
  :meth:`FMUSlave.get_outputs`, each one FMI call per value type on
  preallocated value-reference arrays, reading and writing the engine's
  signal buffers in place (no allocation per step).

The hot path binds to two ctypes ``c_double`` arrays owned by the engine
(:class:`cosim.engine.algorithm.algorithms.Bus`): ``U`` holds every connected input, ``Y``
every variable anyone reads. A component's Real inputs are a contiguous slice
of ``U`` and its Real reads a contiguous slice of ``Y``, so ``fmi2SetReal`` /
``fmi2GetReal`` work directly on the bus through a pointer to the slice's first element.
Integer and Boolean variables go through a small own ``c_int`` buffer and are
converted (round-half-even / nonzero) on the way; a String variable's slot
holds the number of its text in the run's string table
(:class:`cosim.engine.observer._csvformat.StringTable`).

Any object with the same attributes and methods (see :class:`SlaveLike`) can
stand in for an FMU, e.g. the pure-Python mock slaves of the tests.

FMU log messages
----------------
Every message an FMU logs goes into its slave's :attr:`FMUSlave.log` (the
last 50) and at once onto the Python logger :data:`FMU_LOGGER` (``cosim.fmu``)
as ``component 'NAME' [fmi2Error]: text``, at the level :data:`FMU_LEVELS`
gives its status (ERROR for fmi2Discard, fmi2Error, fmi2Fatal; WARNING for
fmi2Warning; INFO for fmi2OK and fmi2Pending). An
:class:`~cosim.engine.errors.FMUError` quotes the last warnings and errors
(an FMU's reason for refusing, e.g. a parameter out of range). FMI 2.0 lets
an FMU stay silent unless ``loggingOn`` is true at ``fmi2Instantiate``
(PythonFMU's FMUs do), so the engine instantiates with ``loggingOn`` by
default (:class:`cosim.engine.execution.RunOptions`). When :data:`FMU_LOGGER`
shows INFO at instantiation (the command line's ``--log-level info`` and
below), :meth:`FMUSlave.instantiate` also calls
``fmi2SetDebugLogging(fmi2True, 0, NULL)``: every log category on.
"""

from __future__ import annotations

import ctypes
import difflib
import logging
import os
import shutil
import tempfile
from collections import deque
from ctypes import byref, c_double, c_int, c_size_t, c_uint, c_void_p, c_char_p
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Protocol, Sequence

from cosim.engine import archive, interrupt
from cosim.engine.fmi import pythonfmu_runtime
from cosim.engine.errors import ConfigurationError, FMUError, StopRequested, status_name

__all__ = ["VariableInfo", "SlaveLike", "FMI2Calls", "FMUSlave", "read_variables",
           "open_slave", "coerce_start_value", "FMU_LOGGER", "FMU_LEVELS", "fmpy_slave"]

#: The logger that FMU messages at fmi2Warning or worse go to (module docstring).
FMU_LOGGER = logging.getLogger("cosim.fmu")

#: The :mod:`logging` level of an FMU message by its fmi2Status (0 OK ... 5 Pending).
FMU_LEVELS = (logging.INFO, logging.WARNING, logging.ERROR, logging.ERROR, logging.ERROR,
              logging.INFO)

_OK_MAX = 1          # fmi2Warning: anything above is a failure
_SETTABLE = {"parameter", "input"}


@dataclass(frozen=True)
class VariableInfo:
    """One model variable as declared in modelDescription.xml."""
    name: str
    vr: int
    type: str                 # "Real" | "Integer" | "Boolean" | "String" | "Enumeration"
    causality: str            # "parameter" | "input" | "output" | "local" | ...
    variability: str
    unit: str | None = None
    start: Any = None


class SlaveLike(Protocol):
    """What a master algorithm needs of a slave (an FMU or a test double).

    Attributes
    ----------
    name : str
        Instance name.
    variables : dict of str to VariableInfo
    feedthrough : dict of str to frozenset of str or None
        For each output, the inputs it depends on directly (at the same
        communication point); ``None``: not declared (assume all inputs).
    can_get_set_state : bool
    can_vary_step : bool, optional
        The FMU accepts a different step size at each ``fmi2DoStep``
        (``canHandleVariableCommunicationStepSize``); absent: assumed true.
    time : float
        The slave's current communication point (s).

    A slave may also offer ``raw_real_calls()`` (:meth:`FMUSlave.raw_real_calls`);
    the macro step (:class:`cosim.engine.algorithm.steps.UnitCalls`) then makes
    its FMI calls directly instead of calling the three hot-path methods.
    """
    name: str
    variables: dict
    feedthrough: dict
    can_get_set_state: bool
    time: float

    def bind(self, inputs: Sequence[str], u_index: Sequence[int], U,
             reads: Sequence[str], y_index: Sequence[int], Y) -> None: ...
    def set_inputs(self) -> None: ...
    def do_step(self, t: float, h: float) -> None: ...
    def get_outputs(self) -> None: ...
    def get_state(self, state=None): ...
    def set_state(self, state) -> None: ...
    def free_state(self, state) -> None: ...
    def enable_rollback(self, on: bool = True) -> None: ...
    def get_value(self, name: str) -> Any: ...


# --------------------------------------------------------------------------- logging
_LOGS: dict[int, tuple[str, deque, Any, Any]] = {}   # key -> (component, its log, status names, its slave)
_next_log_key = [1]
_QUOTED = 3          # warnings/errors an FMUError quotes


def fmpy_slave(cls, **kwargs):
    """``cls(**kwargs)`` (fmpy's ``FMU2Slave`` or ``FMU3Slave``) with the working folder kept.

    fmpy changes into the binary's folder to load it and changes back only when
    the load succeeds; a binary that cannot load would leave the process in the
    extracted FMU's folder (a temporary one, removed next), and every relative
    path after it (the output folder's lock, the CSV files) would miss.
    """
    cwd = os.getcwd()
    try:
        return cls(**kwargs)
    finally:
        if os.getcwd() != cwd:
            os.chdir(cwd)


def register_log(name: str, names=status_name, owner=None) -> tuple[int, deque]:
    """A fresh log of the last 50 messages of instance ``name`` and its callback key.

    ``names(status) -> str`` names a status in the FMU's FMI version
    (``fmi2Warning``, ``fmi3Warning``); ``owner`` is the slave, whose
    ``api.error_times`` (when it has one) notes when an error was logged. The
    key is the FMU's instance environment; :func:`log_record` files a message
    under it.
    """
    key = _next_log_key[0]
    _next_log_key[0] += 1
    log: deque = deque(maxlen=50)
    _LOGS[key] = (name, log, names, owner)
    return key, log


def unregister_log(key: int) -> None:
    """Forget the log of ``key`` (messages arriving later are dropped)."""
    _LOGS.pop(key, None)


def log_record(key, status, message) -> bool:  # pragma: no cover - called from C callbacks
    """File one FMU message (bytes) under ``key``; warnings and worse also go to :data:`FMU_LOGGER`.
    False when ``key`` is none of ours."""
    text = message.decode("utf-8", "replace") if message else ""
    entry = _LOGS.get(key or 0)
    if entry is None:
        return False
    name, log, names, owner = entry
    status = int(status)
    log.append((status, text))
    api = getattr(owner, "api", None)
    if status >= 3 and api is not None:   # where an error came: a step refused then fails
        api.error_times.append(getattr(owner, "time", None))
    try:
        level = FMU_LEVELS[status] if 0 <= status < len(FMU_LEVELS) else logging.ERROR
        if FMU_LOGGER.isEnabledFor(level):
            FMU_LOGGER.log(level, "component %r [%s]: %s", name, names(status),
                           " ".join(text.split()))
    except Exception:  # noqa: BLE001 - nothing may escape into the FMU's C code
        pass
    return True


def _log_message(env, instance_name, status, category, message):  # pragma: no cover - C callback
    if log_record(env, status, message):
        return
    try:                     # not ours: fmpy's own instances (see _make_callbacks)
        from fmpy.fmi2 import printLogMessage
        printLogMessage(env, instance_name, status, category, message)
    except Exception:  # noqa: BLE001 - nothing may escape into the FMU's C code
        pass


def quoted_log(log: deque, names=status_name) -> str:
    """The FMU's last warnings and errors (else its last message) as one line, or ""."""
    bad = [(st, text) for st, text in log if st >= 1][-_QUOTED:] or list(log)[-1:]
    return " | ".join(f"[{names(st)}] {' '.join(text.split())}" for st, text in bad)


#: The one logger thunk, never freed: fmpy's logger proxy keeps the last logger it
#: wrapped in one C global, which fmpy's own default callbacks then call too.
_LOGGER: list = []


def _make_callbacks(key: int):
    """A fresh ``fmi2CallbackFunctions`` whose logger stores into ``_LOGS[key]``."""
    from fmpy import calloc, free
    from fmpy.fmi2 import (fmi2CallbackFunctions, fmi2CallbackLoggerTYPE,
                           fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE)
    cb = fmi2CallbackFunctions()
    if not _LOGGER:
        _LOGGER.append(fmi2CallbackLoggerTYPE(_log_message))
    cb.logger = _LOGGER[0]
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    cb.componentEnvironment = key
    try:  # formats the variadic message in C, then calls our logger
        from fmpy.logging import addLoggerProxy
        addLoggerProxy(byref(cb))
    except Exception:  # pragma: no cover - platform without the proxy library
        pass
    return cb


# --------------------------------------------------------------------------- thin layer
class FMI2Calls:
    """Checked raw FMI 2.0 calls on one instance.

    Parameters
    ----------
    fmu : fmpy.fmi2.FMU2Slave
        The loaded (not yet instantiated) fmpy slave.
    component : str
        Instance name, used in error messages.
    log : deque
        Where the FMU's log messages land; the last one is quoted in errors.
    """

    def __init__(self, fmu, component: str, log: deque):
        self.fmu = fmu
        self.f = fmu._functions          # raw ctypes functions, argtypes set by fmpy
        self.component = component
        self.log = log
        self.c = None                    # fmi2Component
        self.time: float | None = None   # last communication point (s)
        self.error_times: deque = deque(maxlen=8)   # where the FMU logged fmi2Error or worse

    def fail(self, function: str, status: int, time: float | None = None) -> FMUError:
        """The :class:`FMUError` for a failed call (quotes the FMU's last log message).

        An ``fmi2DoStep`` that returned ``fmi2Discard`` while the FMU reports
        ``fmi2Terminated`` is no failure, :class:`StopRequested` instead, unless
        the FMU logged an error (``fmi2Error`` or worse) in that step: PythonFMU
        reports ``fmi2Terminated`` after every refused step, also when its
        slave refused because something went wrong.
        """
        if function == "fmi2DoStep" and int(status) == 2:
            stop = self.stop_request(self.time if time is None else time)
            if stop is not None:
                return stop
        quoted = quoted_log(self.log)
        msg = f"FMU log: {quoted}" if quoted else ""
        return FMUError(self.component, function, int(status),
                        self.time if time is None else time, msg)

    def stop_request(self, time: float) -> StopRequested | None:
        """:class:`StopRequested` if ``fmi2GetBooleanStatus(fmi2Terminated)`` is true and the
        FMU logged no error in the step from ``time`` (s), else None."""
        if any(e is not None and abs(e - time) <= 1e-9 * max(1.0, abs(time))
               for e in self.error_times):
            return None
        flag, last = c_int(0), c_double(time)
        try:
            if self.f["fmi2GetBooleanStatus"](self.c, 3, byref(flag)) > _OK_MAX or not flag.value:
                return None
            if self.f["fmi2GetRealStatus"](self.c, 2, byref(last)) > _OK_MAX:
                last.value = time
        except Exception:  # noqa: BLE001 - an FMU without the status functions
            return None
        return StopRequested(self.component, "fmi2DoStep", time, last.value)

    def call(self, function: str, *args) -> int:
        """Call ``function(c, *args)``; raise :class:`FMUError` on Discard/Error/Fatal."""
        status = self.f[function](self.c, *args)
        if status > _OK_MAX:
            raise self.fail(function, status)
        return status


def _untyped(dll, name: str, hold_gil: bool = False):
    """A new ctypes function pointer to ``name`` in ``dll``, no ``argtypes``, ``c_int`` result.

    ``dll[name]`` makes a fresh pointer (attribute access would return the
    one fmpy typed), so the typed prototypes used elsewhere stay as they are.
    ``hold_gil``: call it through ``ctypes.PyDLL``, i.e. without releasing
    the GIL, for an FMU that takes the GIL itself on every call (PythonFMU's
    C++ layer does, ``PyGILState_Ensure``): releasing it only to take it back
    costs about 0.1 us per call (``benchmarks/bench_engine.py``). Other FMUs
    are called with the GIL released, so Python threads (a progress bar, a
    Dask worker's heartbeat) keep running during a long ``fmi2DoStep``.
    """
    if hold_gil:
        dll = ctypes.PyDLL(dll._name, handle=dll._handle)
    f = dll[name]
    f.restype = c_int
    return f


# --------------------------------------------------------------------------- adapter
def read_variables(model_description) -> tuple[dict[str, VariableInfo], dict]:
    """Variables and output feed-through of an fmpy ``ModelDescription``.

    Returns
    -------
    variables : dict of str to VariableInfo
    feedthrough : dict of str to frozenset of str or None
        For each output, the *inputs* among its ModelStructure dependencies
        (states and time are not feed-through). ``None`` when the
        ``dependencies`` attribute is absent: FMI 2.0 (section 2.2.8) then
        says the output may depend on every input.
    """
    variables = {}
    for v in model_description.modelVariables:
        unit = getattr(v, "unit", None) or (getattr(v.declaredType, "unit", None)
                                            if getattr(v, "declaredType", None) else None)
        variables[v.name] = VariableInfo(v.name, int(v.valueReference), v.type,
                                         v.causality or "local", v.variability or "continuous",
                                         unit, v.start)
    feed: dict[str, frozenset | None] = {}
    for unknown in model_description.outputs:
        if unknown.dependencies is None:
            feed[unknown.variable.name] = None
        else:
            feed[unknown.variable.name] = frozenset(
                d.name for d in unknown.dependencies if d.causality == "input")
    for name, info in variables.items():   # outputs missing from ModelStructure
        if info.causality == "output" and name not in feed:
            feed[name] = None
    return variables, feed


def coerce_start_value(component: str, info: VariableInfo, value):
    """``value`` converted to ``info.type``; :class:`ConfigurationError` if impossible."""
    where = f"component {component!r}, parameter {info.name!r} ({info.type})"
    if info.type == "Real":
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
    elif info.type in ("Integer", "Enumeration"):
        if isinstance(value, bool):
            pass
        elif isinstance(value, int) or (isinstance(value, float) and value.is_integer()):
            return int(value)
    elif info.type == "Boolean":
        if isinstance(value, bool) or value in (0, 1):
            return bool(value)
    elif info.type == "String":
        if isinstance(value, str):
            return value
    raise ConfigurationError(f"{where}: cannot set it to {value!r} ({type(value).__name__}); "
                             f"give a {info.type} value")


def read_model_description(name: str, path: Path):
    """fmpy's ``ModelDescription`` of the ``.fmu`` at ``path`` for component ``name``.

    Raises
    ------
    ConfigurationError
        The file does not exist or holds no readable modelDescription.xml.
    """
    from fmpy import read_model_description as read
    if not path.exists():
        raise ConfigurationError(f"component {name!r}: FMU file {str(path)!r} does not exist")
    try:
        return read(str(path), validate=False)
    except Exception as exc:
        raise ConfigurationError(f"component {name!r}: cannot read {str(path)!r}: {exc}") from exc


class _IntGroup:
    """Integer/Boolean variables exchanged through an own ``c_int`` buffer."""

    def __init__(self, vrs, index, boolean: bool):
        self.n = len(vrs)
        self.vr = (c_uint * self.n)(*vrs)
        self.buf = (c_int * self.n)()
        self.index = tuple(index)
        self.boolean = boolean


class _StrGroup:
    """String variables: texts through ``c_char_p``, numbers of a StringTable on the bus."""

    def __init__(self, vrs, index, table):
        self.n = len(vrs)
        self.vr = (c_uint * self.n)(*vrs)
        self.buf = (c_char_p * self.n)()
        self.index = tuple(index)
        self.table = table

    def set(self, slave, U) -> None:
        raw = self.table.raw
        for k, i in enumerate(self.index):
            self.buf[k] = raw[int(U[i])]
        st = slave.api.f["fmi2SetString"](slave._c, self.vr, self.n, self.buf)
        if st > _OK_MAX:
            raise slave.api.fail("fmi2SetString", st, slave.time)

    def get(self, slave, Y) -> None:
        st = slave.api.f["fmi2GetString"](slave._c, self.vr, self.n, self.buf)
        if st > _OK_MAX:
            raise slave.api.fail("fmi2GetString", st, slave.time)
        number = self.table.number
        for k, i in enumerate(self.index):
            Y[i] = number((self.buf[k] or b"").decode("utf-8", "replace"))


class FMUSlave:
    """One FMI 2.0 co-simulation instance, ready for a master algorithm.

    Parameters
    ----------
    name : str
        Instance name (the component's key in the topology).
    fmu_path : path-like
        The ``.fmu`` file.
    unzip_dir : path-like, optional
        An already extracted copy (shared by instances of the same FMU);
        default: extract to a temporary directory removed by :meth:`free`.
    model_description : fmpy ModelDescription, optional
        Already read (:func:`cosim.engine.fmi.importer.open_slave`); default: read here.

    Notes
    -----
    Life cycle: ``instantiate -> setup_experiment -> set_start_values ->
    enter_initialization -> (set/get) -> exit_initialization -> bind ->
    (set_inputs, do_step, get_outputs)* -> terminate -> free``.
    """

    def __init__(self, name: str, fmu_path, unzip_dir=None, model_description=None):
        from fmpy.fmi2 import FMU2Slave
        path = Path(fmu_path)
        md = model_description or read_model_description(name, path)
        if not str(md.fmiVersion).startswith("2.") or md.coSimulation is None:
            raise ConfigurationError(
                f"component {name!r}: {str(path)!r} is not an FMI 2.0 co-simulation FMU "
                f"(fmiVersion {md.fmiVersion}, coSimulation {'yes' if md.coSimulation else 'no'})")
        self.name = name
        self.path = path
        self.model_description = md
        self.variables, self.feedthrough = read_variables(md)
        self.can_get_set_state = bool(md.coSimulation.canGetAndSetFMUstate)
        #: ``canHandleVariableCommunicationStepSize``: the master may change the step (``ecco``).
        self.can_vary_step = bool(md.coSimulation.canHandleVariableCommunicationStepSize)
        #: The FMU is PythonFMU-made: it runs in this interpreter and takes the GIL itself.
        self.takes_gil = str(md.generationTool or "").startswith("PythonFMU")
        self._own_dir = unzip_dir is None
        self.unzip_dir = Path(unzip_dir) if unzip_dir is not None else self._extract(name, path)
        self._log_key, self.log = register_log(name, owner=self)
        try:
            fmu = fmpy_slave(FMU2Slave, guid=md.guid, unzipDirectory=str(self.unzip_dir),
                            modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        except Exception as exc:
            self._cleanup_dir()
            raise ConfigurationError(f"component {name!r}: cannot load {str(path)!r}: {exc}") from exc
        self.fmu = fmu
        self.api = FMI2Calls(fmu, name, self.log)
        self.time = 0.0
        self._state = "loaded"
        self._noset = 1
        #: Stop requests made with a completed step (:meth:`note_stop`); the run's
        #: time loop gives every slave one shared list and ends after the step that filled it.
        self.stop_requests: list = []
        self._stop_at: StopRequested | None = None
        f = self.api.f
        self._fSetReal, self._fGetReal = f["fmi2SetReal"], f["fmi2GetReal"]
        self._fSetInt, self._fGetInt = f["fmi2SetInteger"], f["fmi2GetInteger"]
        self._fSetBool, self._fGetBool = f["fmi2SetBoolean"], f["fmi2GetBoolean"]
        self._fDoStep = f["fmi2DoStep"]
        self.set_inputs = self._noop
        self.get_outputs = self._noop

    # ------------------------------------------------------------ life cycle
    def instantiate(self, logging_on: bool = False) -> None:
        """``fmi2Instantiate`` (co-simulation, not visible), with ``loggingOn``; then
        ``fmi2SetDebugLogging`` on when :data:`FMU_LOGGER` shows INFO (module docstring)."""
        from fmpy.fmi2 import fmi2CoSimulation
        self._callbacks = _make_callbacks(self._log_key)
        uri = (self.unzip_dir / "resources").as_uri()
        c = self.api.f["fmi2Instantiate"](self.name.encode(), fmi2CoSimulation,
                                          self.model_description.guid.encode(), uri.encode(),
                                          byref(self._callbacks), 0, 1 if logging_on else 0)
        if not c:
            raise self.api.fail("fmi2Instantiate", 3, None)
        self.api.c = self._c = c
        self.fmu.component = c
        self._state = "instantiated"
        if logging_on and FMU_LOGGER.isEnabledFor(logging.INFO):
            self.api.call("fmi2SetDebugLogging", 1, 0, None)   # every category

    def setup_experiment(self, start: float, stop: float | None = None,
                         tolerance: float | None = None) -> None:
        """``fmi2SetupExperiment(start, stop)`` (s)."""
        self.time = start
        self.api.call("fmi2SetupExperiment", 0 if tolerance is None else 1,
                      0.0 if tolerance is None else float(tolerance), float(start),
                      0 if stop is None else 1, 0.0 if stop is None else float(stop))

    def variable(self, name: str, role: str = "variable") -> VariableInfo:
        """The :class:`VariableInfo` of ``name``; unknown names get a did-you-mean."""
        try:
            return self.variables[name]
        except KeyError:
            close = difflib.get_close_matches(name, self.variables, n=3)
            hint = f"; did you mean {', '.join(repr(c) for c in close)}?" if close else ""
            raise ConfigurationError(
                f"component {self.name!r} ({self.path.name}) has no {role} {name!r}{hint}") from None

    def set_start_values(self, values: Mapping[str, Any]) -> None:
        """Set parameters/inputs by name before initialisation, one FMI call per value.

        Raises
        ------
        ConfigurationError
            Unknown variable, not a parameter/input, or a value of the wrong type.
        """
        for name, value in values.items():
            info = self.variable(name, "parameter")
            if info.causality not in _SETTABLE:
                raise ConfigurationError(
                    f"component {self.name!r}: {name!r} is a {info.causality} variable; "
                    f"only parameters and inputs take start values")
            self.set_value(name, coerce_start_value(self.name, info, value))

    def set_value(self, name: str, value) -> None:
        """Set one variable by name (any type); slow path."""
        info = self.variable(name)
        vr = (c_uint * 1)(info.vr)
        if info.type == "Real":
            self.api.call("fmi2SetReal", vr, 1, (c_double * 1)(float(value)))
        elif info.type in ("Integer", "Enumeration"):
            self.api.call("fmi2SetInteger", vr, 1, (c_int * 1)(int(value)))
        elif info.type == "Boolean":
            self.api.call("fmi2SetBoolean", vr, 1, (c_int * 1)(1 if value else 0))
        elif info.type == "String":
            self.api.call("fmi2SetString", vr, 1, (c_char_p * 1)(str(value).encode("utf-8")))
        else:  # pragma: no cover
            raise ConfigurationError(f"component {self.name!r}: {name!r} has unsupported type {info.type}")

    def get_value(self, name: str):
        """Value of one variable by name (float, int, bool or str); slow path."""
        info = self.variable(name)
        vr = (c_uint * 1)(info.vr)
        if info.type == "Real":
            buf = (c_double * 1)()
            self.api.call("fmi2GetReal", vr, 1, buf)
            return buf[0]
        if info.type in ("Integer", "Enumeration", "Boolean"):
            buf = (c_int * 1)()
            self.api.call("fmi2GetBoolean" if info.type == "Boolean" else "fmi2GetInteger",
                          vr, 1, buf)
            return bool(buf[0]) if info.type == "Boolean" else buf[0]
        buf = (c_char_p * 1)()
        self.api.call("fmi2GetString", vr, 1, buf)
        return (buf[0] or b"").decode("utf-8")

    def enter_initialization(self) -> None:
        """``fmi2EnterInitializationMode``."""
        self.api.call("fmi2EnterInitializationMode")
        self._state = "initializing"

    def exit_initialization(self) -> None:
        """``fmi2ExitInitializationMode``."""
        self.api.call("fmi2ExitInitializationMode")
        self._state = "stepping"

    def terminate(self) -> None:
        """``fmi2Terminate`` (only after a successful initialisation)."""
        if self._state in ("initializing", "stepping"):
            self._state = "terminated"
            self.api.call("fmi2Terminate")

    def free(self, failed_status: int | None = None) -> None:
        """``fmi2FreeInstance``, unload the library, remove the extracted copy.

        ``failed_status`` is the status of a failed call: after ``fmi2Fatal``
        the FMU may not be called at all (FMI 2.0 section 2.1.3), so the
        instance is then left alone.
        """
        try:
            if self._state != "loaded" and failed_status != 4:
                self.api.f["fmi2FreeInstance"](self._c)
            self._state = "loaded"
            if self.takes_gil:
                pythonfmu_runtime.release(self.fmu.dll)   # before exit, see that module
            self.fmu.freeLibrary()
        finally:
            unregister_log(self._log_key)
            self._cleanup_dir()

    @staticmethod
    def _extract(name: str, path: Path) -> Path:
        """A private extracted copy (:mod:`cosim.engine.archive`: names checked, size capped)."""
        folder = Path(tempfile.mkdtemp(prefix="cosim_fmu_"))
        interrupt.register_temp(folder)
        try:
            return archive.extract(path, folder)
        except archive.ArchiveError as exc:
            shutil.rmtree(folder, ignore_errors=True)
            interrupt.unregister_temp(folder)
            raise ConfigurationError(f"component {name!r}: {exc}") from None

    def _cleanup_dir(self) -> None:
        if self._own_dir:
            shutil.rmtree(self.unzip_dir, ignore_errors=True)
            interrupt.unregister_temp(self.unzip_dir)

    # ------------------------------------------------------------ hot path
    def bind(self, inputs: Sequence[str], u_index: Sequence[int], U,
             reads: Sequence[str], y_index: Sequence[int], Y, strings=None) -> None:
        """Wire the slave to the engine's buffers.

        Parameters
        ----------
        inputs, u_index : the variables :meth:`set_inputs` writes, and their
            slots in ``U``; the Real ones must be contiguous ascending slots.
        U : ctypes ``c_double`` array
        reads, y_index : the variables :meth:`get_outputs` reads, and their
            slots in ``Y`` (Real ones contiguous ascending).
        Y : ctypes ``c_double`` array
        strings : StringTable, optional
            The numbers String slots hold (needed when a String variable is bound).
        """
        self._U, self._Y = U, Y
        self._strings = strings
        self._in = self._groups(inputs, u_index, U, "input")
        self._out = self._groups(reads, y_index, Y, "read")
        self.set_inputs = self._pick(self._in, self._set_real, self._set_all)
        self.get_outputs = self._pick(self._out, self._get_real, self._get_all)

    def _groups(self, names, index, buf, role):
        real = [(self.variable(n, role).vr, i) for n, i in zip(names, index)
                if self.variables[n].type == "Real"]
        other = {}
        for n, i in zip(names, index):
            info = self.variables[n]
            if info.type in ("Integer", "Enumeration", "Boolean", "String"):
                key = "s" if info.type == "String" else info.type == "Boolean"
                other.setdefault(key, []).append((info.vr, i))
            elif info.type != "Real":
                raise ConfigurationError(
                    f"component {self.name!r}: {n!r} is a {info.type} variable; only Real, "
                    f"Integer, Boolean, Enumeration and String variables can be connected "
                    f"or observed")
        slots = [i for _, i in real]
        if slots and slots != list(range(slots[0], slots[0] + len(slots))):
            raise ValueError("Real slots of a slave must be contiguous")  # engine bug guard
        n = len(real)
        rvr = (c_uint * n)(*[v for v, _ in real]) if n else None
        ptr = (ctypes.cast(ctypes.addressof(buf) + 8 * slots[0], ctypes.POINTER(c_double))
               if n else None)   # buf is kept alive by self._U / self._Y
        ints = tuple(_StrGroup([v for v, _ in g], [i for _, i in g], self._strings)
                     if boolean == "s" else
                     _IntGroup([v for v, _ in g], [i for _, i in g], boolean)
                     for boolean, g in other.items())
        return (n, rvr, ptr, ints)

    def _pick(self, groups, real_only, general):
        n, _, _, ints = groups
        if not ints:
            return real_only if n else self._noop
        return general

    def _noop(self) -> None:
        return None

    def _set_real(self) -> None:
        n, vr, ptr, _ = self._in
        st = self._fSetReal(self._c, vr, n, ptr)
        if st > _OK_MAX:
            raise self.api.fail("fmi2SetReal", st, self.time)

    def _get_real(self) -> None:
        n, vr, ptr, _ = self._out
        st = self._fGetReal(self._c, vr, n, ptr)
        if st > _OK_MAX:
            raise self.api.fail("fmi2GetReal", st, self.time)

    def _set_all(self) -> None:
        if self._in[0]:
            self._set_real()
        U = self._U
        for g in self._in[3]:
            if isinstance(g, _StrGroup):
                g.set(self, U)
                continue
            buf = g.buf
            for k, i in enumerate(g.index):
                buf[k] = (U[i] != 0.0) if g.boolean else round(U[i])
            fn, name = (self._fSetBool, "fmi2SetBoolean") if g.boolean else (self._fSetInt, "fmi2SetInteger")
            st = fn(self._c, g.vr, g.n, buf)
            if st > _OK_MAX:
                raise self.api.fail(name, st, self.time)

    def _get_all(self) -> None:
        if self._out[0]:
            self._get_real()
        Y = self._Y
        for g in self._out[3]:
            if isinstance(g, _StrGroup):
                g.get(self, Y)
                continue
            fn, name = (self._fGetBool, "fmi2GetBoolean") if g.boolean else (self._fGetInt, "fmi2GetInteger")
            st = fn(self._c, g.vr, g.n, g.buf)
            if st > _OK_MAX:
                raise self.api.fail(name, st, self.time)
            buf = g.buf
            for k, i in enumerate(g.index):
                Y[i] = float(buf[k] != 0) if g.boolean else float(buf[k])

    def raw_real_calls(self):
        """The bound Real-only hot path as plain values, for a master that inlines it.

        The functions are fresh ctypes pointers to the FMU's ``fmi2SetReal``,
        ``fmi2DoStep``, ``fmi2GetReal`` *without* ``argtypes`` (restype
        ``c_int``): ctypes then converts nothing, about 0.35 us less per call
        than fmpy's typed prototypes (``benchmarks/bench_engine.py``), so
        every argument is passed as a ctypes object of the exact C type.

        Returns
        -------
        tuple or None
            ``(c, fSetReal, n_in, vr_in, ptr_in, fDoStep, noset, fGetReal, n_out,
            vr_out, ptr_out, fail)``: the instance (``c_void_p``), the untyped
            functions, the counts (``c_size_t``), the value-reference arrays and
            bus pointers :meth:`bind` made, ``noSetFMUStatePriorToCurrentPoint``
            (``c_int``) and :meth:`FMI2Calls.fail`. A master calling
            ``fSetReal(c, vr_in, n_in, ptr_in)``, ``fDoStep(c, t, h, noset)``
            (``t``, ``h`` as ``c_double``), ``fGetReal(c, vr_out, n_out, ptr_out)``
            with the same status checks does exactly what :meth:`set_inputs`,
            :meth:`do_step`, :meth:`get_outputs` do (it must also set
            :attr:`time` to ``t + h``). None when Integer or Boolean values are
            exchanged (then those methods must be used).
        """
        n_in, vin, pin, ints_in = self._in
        n_out, vout, pout, ints_out = self._out
        if ints_in or ints_out:
            return None
        dll, hold = self.fmu.dll, self.takes_gil
        fset, fstep, fget = (_untyped(dll, f, hold) for f in ("fmi2SetReal", "fmi2DoStep",
                                                                "fmi2GetReal"))
        return (c_void_p(self._c), fset, c_size_t(n_in), vin, pin, fstep, c_int(self._noset),
                fget, c_size_t(n_out), vout, pout, self.api.fail)

    def do_step(self, t: float, h: float) -> None:
        """``fmi2DoStep(t, h)``: advance from communication point ``t`` (s) by ``h`` (s)."""
        if self._stop_at is not None:
            raise self._stop_at
        st = self._fDoStep(self._c, t, h, self._noset)
        if st > _OK_MAX:
            self.step_refused(st, t, h)
        self.time = t + h

    def step_refused(self, status: int, t: float, h: float) -> None:
        """What ``fmi2DoStep(t, h)`` returning ``status`` (worse than fmi2Warning) means.

        A stop request (:meth:`FMI2Calls.fail`) whose ``fmi2LastSuccessfulTime``
        is the step's end ``t + h`` (to 1e-9 relative): the FMU made the whole
        step, so the step counts as made, its values are read and recorded, and
        the request is noted (:meth:`note_stop`); the run ends at ``t + h``, as
        fmpy ends it. Any other refusal raises: :class:`StopRequested` at ``t``
        (the step not made) or :class:`FMUError`.
        """
        exc = self.api.fail("fmi2DoStep", status, t)
        end = t + h
        if not (isinstance(exc, StopRequested) and
                (exc.last_successful_time >= end or
                 abs(exc.last_successful_time - end) <= 1e-9 * max(1.0, abs(end)))):
            raise exc
        self.note_stop(StopRequested(self.name, exc.function, end, exc.last_successful_time,
                                     exc.message))

    def note_stop(self, request: StopRequested) -> None:
        """Note a stop request made with a completed step: it goes to :attr:`stop_requests`
        (the time loop ends after this step, its row recorded), and a further
        :meth:`do_step` raises it without calling the FMU."""
        self._stop_at = request
        self.stop_requests.append(request)

    def enable_rollback(self, on: bool = True) -> None:
        """Tell ``fmi2DoStep`` that the master may restore an earlier state
        (``noSetFMUStatePriorToCurrentPoint = false``)."""
        self._noset = 0 if on else 1

    # ------------------------------------------------------------ FMU state
    def get_state(self, state=None):
        """``fmi2GetFMUstate``; reuses ``state`` (overwritten in place) when given."""
        if not self.can_get_set_state:
            raise ConfigurationError(f"component {self.name!r} cannot get/set its FMU state "
                                     f"(canGetAndSetFMUstate is false)")
        if state is None:
            state = c_void_p()
        self.api.call("fmi2GetFMUstate", byref(state))
        return state

    def set_state(self, state) -> None:
        """``fmi2SetFMUstate``."""
        self.api.call("fmi2SetFMUstate", state)

    def free_state(self, state) -> None:
        """``fmi2FreeFMUstate``."""
        if state is not None and state.value:
            self.api.call("fmi2FreeFMUstate", byref(state))


def open_slave(name: str, fmu_path, unzip_dir=None) -> FMUSlave:
    """Load an FMI 2.0 FMU as :class:`FMUSlave` (not yet instantiated); any FMI
    version: :func:`cosim.engine.fmi.importer.open_slave`."""
    return FMUSlave(name, fmu_path, unzip_dir)
