"""Exceptions of the co-simulation engine.

Every failing FMI call surfaces as one :class:`FMUError` that names the
component (instance), the FMI function, the returned ``fmi2Status`` and the
simulation time, so a user sees at once *which* FMU failed, *where* and *when*.

Hierarchy::

    CosimError
    |-- FMUError            an FMI call returned fmi2Discard/Error/Fatal (run fails, CLI exit 3)
    |-- ConvergenceError    fixed-point iteration of an algebraic loop did not converge (exit 3)
    |-- NonFiniteError      an FMU output read NaN or +-inf (run stops, exit 3)
    |-- StopRequested       an FMU asked to end the simulation (ends the run normally at that time)
    `-- ConfigurationError  the system cannot be run as described (CLI exit 2)
        `-- AlgebraicLoopError  direct-feedthrough cycle and no iteration allowed
"""

from __future__ import annotations

__all__ = ["CosimError", "FMUError", "ConvergenceError", "ConfigurationError", "RecordingError",
           "NonFiniteError", "StopRequested",
           "AlgebraicLoopError", "STATUS_NAMES", "status_name"]

#: ``fmi2Status`` names by value (FMI 2.0 standard, section 2.1.3).
STATUS_NAMES = ("fmi2OK", "fmi2Warning", "fmi2Discard", "fmi2Error", "fmi2Fatal", "fmi2Pending")


def status_name(status: int | str | None) -> str:
    """Name of an ``fmi2Status`` value, e.g. ``3 -> "fmi2Error"``; strings pass through."""
    if status is None:
        return "unknown"
    if isinstance(status, str):
        return status
    if 0 <= int(status) < len(STATUS_NAMES):
        return STATUS_NAMES[int(status)]
    return f"illegal status {int(status)}"


class CosimError(Exception):
    """Base class of every error raised by the :mod:`cosim` engine."""


class ConfigurationError(CosimError, ValueError):
    """The system cannot be run as described (bad variable, step size, parameter...)."""


class AlgebraicLoopError(ConfigurationError):
    """A cycle of direct-feedthrough dependencies that the master may not iterate.

    Parameters
    ----------
    cycles : list of list of str
        Each cycle as the closed list of variables ``["a.y", "b.u", "b.w", "a.u", "a.y"]``.
    hint : str
        How to resolve it.
    """

    def __init__(self, cycles: list[list[str]], hint: str = ""):
        self.cycles = [list(c) for c in cycles]
        text = "; ".join(" -> ".join(c) for c in self.cycles)
        msg = f"algebraic loop{'s' if len(self.cycles) > 1 else ''}: {text}"
        super().__init__(msg + (f". {hint}" if hint else ""))


class FMUError(CosimError):
    """An FMI function returned an error status.

    Parameters
    ----------
    component : str
        Instance name of the component (the key in ``topology.json``'s ``components``).
    function : str
        FMI function name, e.g. ``"fmi2DoStep"``.
    status : int or str
        The returned ``fmi2Status`` (int) or a name such as ``"fmi2Error"``.
    time : float or None
        Simulation time (s) of the call (the communication point for
        ``fmi2DoStep``), ``None`` before the experiment started.
    message : str
        Extra detail, e.g. the FMU's last log message.
    """

    def __init__(self, component: str, function: str, status: int | str,
                 time: float | None = None, message: str = ""):
        self.component = component
        self.function = function
        self.status = status
        self.time = time
        self.message = message
        super().__init__(str(self))

    @property
    def status_name(self) -> str:
        """``fmi2Status`` name, e.g. ``"fmi2Error"``."""
        return status_name(self.status)

    def __str__(self) -> str:
        when = "before the experiment started" if self.time is None else f"at t = {self.time:.9g} s"
        text = (f"component {self.component!r}: {self.function} returned "
                f"{self.status_name} {when}")
        return text + (f": {self.message}" if self.message else "")

    def __reduce__(self):
        return (type(self), (self.component, self.function, self.status, self.time, self.message))

    def to_dict(self) -> dict:
        """JSON-ready description (``summary.json``'s ``error``)."""
        return {"type": type(self).__name__, "component": self.component,
                "function": self.function, "status": self.status_name,
                "time": self.time, "message": str(self)}


class StopRequested(CosimError):
    """An FMU asked to end the simulation: a legal end of the run, not a failure.

    FMI 2.0 (section 4.2.3): ``fmi2DoStep`` returned ``fmi2Discard`` and
    ``fmi2GetBooleanStatus(fmi2Terminated)`` is true. When
    ``fmi2LastSuccessfulTime`` is the step's end, the FMU made the step: the
    step counts as made, its row is recorded and the run ends there (as fmpy
    ends it); otherwise the run ends at the communication point the refused
    step started from (every component is there). FMI 3.0: ``fmi3DoStep`` set
    ``terminateSimulation``; with ``fmi3OK`` the step was made and the run
    ends at its end, its row recorded, with ``fmi3Discard`` at its start
    (:mod:`cosim.engine.fmi.v3`). Every slave is then terminated normally.

    Parameters
    ----------
    component : str
        Instance name of the component that asked.
    function : str
        The FMI function that carried the request, e.g. ``"fmi2DoStep"``.
    time : float
        Simulation time (s) the run ends at.
    last_successful_time : float, optional
        FMI 2.0: the FMU's ``fmi2LastSuccessfulTime`` (s); default ``time``.
    message : str
        Detail, e.g. the FMU's last log messages.
    """

    reason = "stop requested by FMU"

    def __init__(self, component: str, function: str, time: float,
                 last_successful_time: float | None = None, message: str = ""):
        self.component, self.function, self.time, self.message = component, function, time, message
        self.last_successful_time = time if last_successful_time is None else last_successful_time
        super().__init__(str(self))

    def __str__(self) -> str:
        text = (f"component {self.component!r}: {self.reason} ({self.function}) "
                f"at t = {self.time:.9g} s")
        return text + (f": {self.message}" if self.message else "")

    def __reduce__(self):
        return (type(self), (self.component, self.function, self.time,
                             self.last_successful_time, self.message))

    def to_dict(self) -> dict:
        """JSON-ready description (``summary.json``'s ``ended_by``)."""
        return {"component": self.component, "function": self.function, "time": self.time,
                "last_successful_time": self.last_successful_time, "reason": self.reason,
                "message": str(self)}


class ConvergenceError(CosimError):
    """Fixed-point iteration of an algebraic loop did not converge.

    Parameters
    ----------
    components : sequence of str
        The components of the loop.
    time : float
        Communication point (s) of the failing macro step.
    iterations : int
        Iterations done.
    residual : float
        Largest input change of the last iteration.
    tolerance : float
        The tolerance it had to meet.
    """

    def __init__(self, components, time: float, iterations: int, residual: float,
                 tolerance: float):
        self.components = tuple(components)
        self.time = time
        self.iterations = iterations
        self.residual = residual
        self.tolerance = tolerance
        super().__init__(
            f"algebraic loop {', '.join(self.components)}: fixed-point iteration did not "
            f"converge at t = {time:.9g} s after {iterations} iterations (input change "
            f"{residual:.3g} > tolerance {tolerance:.3g}); raise experiment.max_iterations, "
            f"loosen experiment.tolerance, or reduce the step")

    def __reduce__(self):
        return (type(self), (self.components, self.time, self.iterations, self.residual,
                             self.tolerance))

    def to_dict(self) -> dict:
        """JSON-ready description (``summary.json``'s ``error``)."""
        return {"type": type(self).__name__, "component": ", ".join(self.components),
                "function": "fixed-point iteration", "status": "not converged",
                "time": self.time, "message": str(self)}


class RecordingError(CosimError):
    """A result file could not be written (disk full, formatter process died).

    Parameters
    ----------
    path : str
        The file.
    time : float
        Communication point (s) of the write that failed.
    reason : str
        The operating system's message.
    """

    def __init__(self, path: str, time: float, reason: str):
        self.path, self.time, self.reason = str(path), time, reason
        super().__init__(f"{self.path}: recording failed at t = {time:.9g} s: {reason}")

    def __reduce__(self):
        return (type(self), (self.path, self.time, self.reason))

    def to_dict(self) -> dict:
        """JSON-ready description (``summary.json``'s ``error``)."""
        return {"type": type(self).__name__, "component": None, "function": "record",
                "status": "error", "time": self.time, "path": self.path, "message": str(self)}


class NonFiniteError(CosimError):
    """A value read from an FMU is not a finite number (NaN, +inf or -inf).

    The run stops at the communication point where it was read; the rows
    before it are kept and no passivity verdict is ``passive``.

    Parameters
    ----------
    component : str
        Instance name of the component whose output it is.
    variable : str
        The variable (its FMU name).
    time : float
        Communication point (s) at which the value was read.
    value : float
        The value read (``nan``, ``inf`` or ``-inf``).
    """

    def __init__(self, component: str, variable: str, time: float, value: float):
        self.component, self.variable, self.time, self.value = component, variable, time, value
        super().__init__(f"component {component!r}: output {variable!r} = {value!r} at "
                         f"t = {time:.9g} s (not a finite number; the rows before t = "
                         f"{time:.9g} s are kept)")

    def __reduce__(self):
        return (type(self), (self.component, self.variable, self.time, self.value))

    def to_dict(self) -> dict:
        """JSON-ready description (``summary.json``'s ``error``; the value as text)."""
        return {"type": type(self).__name__, "component": self.component,
                "function": "fmi2GetReal", "status": "non-finite value",
                "variable": self.variable, "value": repr(self.value),
                "time": self.time, "message": str(self)}
