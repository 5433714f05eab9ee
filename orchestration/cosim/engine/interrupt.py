"""SIGINT and SIGTERM: stop a run between two steps, never inside an FMU.

A PythonFMU runs its Python code in this interpreter, on this thread: a
``KeyboardInterrupt`` raised by Python's default SIGINT handler would land
inside the FMU's ``do_step`` and come back as an ``fmi2Fatal`` (a reported FMU
failure, and an FMU in an undefined state). So, while :func:`handling` is
active (the ``cosim`` command and every :func:`cosim.engine.execution.simulate`
call on the main thread install it), a SIGINT or SIGTERM

* inside a :func:`deferred` zone (where FMUs are loaded: the whole of
  ``simulate``) only records the signal; the run looks at
  :attr:`State.signum` after every step of the stepping loop (one attribute
  read, about 20 ns) and between the phases of its setup, and ends with
  status ``"interrupted"``, its files complete up to the last step;
* outside such a zone (loading a topology, building FMUs, plotting) raises
  :class:`Interrupted` at once, which the command reports (no traceback);
* a second signal aborts at once: the registered temporary folders
  (:func:`register_temp`: extracted FMUs) are removed and the process exits
  with ``128 + signal`` without further clean-up. Files written with
  ``write(2)`` in whole chunks (:mod:`cosim.engine.observer.csvstream`) still
  end with a whole line; rows not yet handed on are lost.

A new run does not start once a stop was requested (``simulate`` raises
:class:`Interrupted` at its start), so a command running several simulations
ends after the current one.

Exit status: ``128 + signal number``, 130 for SIGINT and 143 for SIGTERM
(:mod:`cosim.exit_codes`).
"""

from __future__ import annotations

import atexit
import os
import shutil
import signal
import threading
from contextlib import contextmanager
from typing import Iterator

__all__ = ["Interrupted", "handling", "ignore_at_exit", "deferred", "requested", "check", "register_temp",
           "unregister_temp", "STATE", "SIGNALS", "exit_code", "signal_name"]

#: The signals that stop a run.
SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interrupted(BaseException):
    """A stop signal arrived outside a deferred zone, or before a run started.

    A ``BaseException`` (like ``KeyboardInterrupt``), so ``except Exception``
    clauses let it through.
    """

    def __init__(self, signum: int):
        self.signum = int(signum)
        super().__init__(f"interrupted by {signal_name(self.signum)}")

    @property
    def exit_code(self) -> int:
        """``128 + signal number``."""
        return exit_code(self.signum)


class State:
    """Process-wide interrupt state.

    Attributes
    ----------
    signum : int or None
        The first stop signal received since :func:`handling` began.
    deferred : int
        Depth of nested :func:`deferred` zones.
    late : int or None
        A stop signal received after the command's work (:func:`handling` with ``to_exit``).
    depth : int
        Depth of nested :func:`handling` calls (handlers installed at the outermost).
    """

    def __init__(self):
        self.signum: int | None = None
        self.deferred = 0
        self.depth = 0
        self.temps: set[str] = set()
        self.late: int | None = None


STATE = State()


def exit_code(signum: int) -> int:
    """The shell's exit status of a process ended by ``signum``: ``128 + signum``."""
    return 128 + int(signum)


def signal_name(signum: int) -> str:
    """``"SIGINT"`` for 2, etc."""
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


def _handler(signum, frame) -> None:
    if STATE.signum is not None:
        _abort(signum)
    STATE.signum = signum
    if not STATE.deferred:
        raise Interrupted(signum)


def _abort(signum: int) -> None:
    for path in list(STATE.temps):
        shutil.rmtree(path, ignore_errors=True)
    try:
        os.write(2, f"cosim: {signal_name(signum)} again: aborted\n".encode())
    finally:
        os._exit(exit_code(signum))


def _late(signum, frame) -> None:
    """After the command's work (:func:`handling` with ``to_exit``): a first signal is only
    recorded in :attr:`State.late` (the files are complete; the process is ending), a
    second aborts as :func:`_abort` does."""
    if STATE.late is not None:
        _abort(signum)
    STATE.late = signum
    try:
        os.write(2, f"cosim: {signal_name(signum)} after the command ended (its files are "
                    f"complete); exiting as it ended\n".encode())
    except OSError:
        pass


def _ignore() -> None:
    for sig in SIGNALS:
        signal.signal(sig, signal.SIG_IGN)


def ignore_at_exit() -> None:
    """Ignore SIGINT and SIGTERM once the ``atexit`` callbacks registered after this call
    have run (call it first thing): Python restores the default handlers while it
    finalises, and a signal then would kill the process by the signal, though its
    files are complete and its exit code chosen. Only for a process that ends after
    its command (``cosim``'s own)."""
    if threading.current_thread() is threading.main_thread():
        atexit.register(_ignore)


@contextmanager
def handling(to_exit: bool = False) -> Iterator[State]:
    """Install the stop handlers for SIGINT and SIGTERM (module docstring) for the block.

    Re-entrant: only the outermost call installs (and then restores) the
    handlers and clears :attr:`State.signum`; off the main thread it does nothing.
    With ``to_exit`` (the ``cosim`` process's own command, which ends after the
    block) the handlers are not restored but replaced by one that only records
    a signal (:attr:`State.late`): a Ctrl-C or SIGTERM in the last milliseconds,
    while the interpreter shuts down (``atexit``, the formatter child, Dask),
    neither prints a ``KeyboardInterrupt`` nor kills the process by the signal;
    the exit code stays the command's. A second one aborts at once.
    """
    outer = STATE.depth == 0
    if outer and threading.current_thread() is not threading.main_thread():
        yield STATE
        return
    previous = {}
    if outer:
        STATE.signum = None
        for sig in SIGNALS:
            previous[sig] = signal.signal(sig, _handler)
    STATE.depth += 1
    try:
        yield STATE
    finally:
        STATE.depth -= 1
        if outer:
            for sig, old in previous.items():
                signal.signal(sig, _late if to_exit else old)
            STATE.signum = None


@contextmanager
def deferred() -> Iterator[State]:
    """A zone where a stop signal is only recorded (FMUs may be running)."""
    STATE.deferred += 1
    try:
        yield STATE
    finally:
        STATE.deferred -= 1


def requested() -> int | None:
    """The stop signal received, or None."""
    return STATE.signum


def check() -> None:
    """Raise :class:`Interrupted` when a stop signal was received."""
    if STATE.signum is not None:
        raise Interrupted(STATE.signum)


def register_temp(path) -> None:
    """Remove ``path`` (a folder) if a second signal aborts the process."""
    STATE.temps.add(str(path))


def unregister_temp(path) -> None:
    """Forget a folder given to :func:`register_temp` (it was removed normally)."""
    STATE.temps.discard(str(path))
