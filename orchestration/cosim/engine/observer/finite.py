"""No non-finite number passes: every value read from an FMU is checked at every communication point.

The signal bus ``Y`` (:class:`cosim.engine.algorithm.algorithms.Bus`) holds
every value the run reads from the FMUs (connection sources, bond and
passivity signals, recorded variables). :class:`FiniteGuard` is the first
observer of each communication point: one ``sum`` over ``Y`` (read as
doubles through a memoryview) and one ``math.isfinite`` per step -- a NaN or
an infinity anywhere makes the sum non-finite. Only then is ``Y`` searched
slot by slot; a finite sum that overflowed (values near 1.8e308) finds no
culprit and the run goes on.

A non-finite value raises :class:`~cosim.engine.errors.NonFiniteError` naming
the component, the variable and the time, *before* the energy books or the
recording see that point: ``results.csv`` and ``energy.csv`` keep every row
before it, and the run ends as ``failed`` (the CLI's exit 3).
"""

from __future__ import annotations

import math
from typing import Sequence

from cosim.engine.errors import NonFiniteError
from cosim.engine.observer.observers import Observer
from cosim.engine.structure.system import VarRef

__all__ = ["FiniteGuard", "first_non_finite"]


def first_non_finite(values: Sequence[float], names: Sequence[VarRef]) -> tuple[VarRef, float] | None:
    """``(variable, value)`` of the first non-finite entry of ``values`` (slot order), else None."""
    for ref, x in zip(names, values):
        if not math.isfinite(x):
            return ref, x
    return None


class FiniteGuard(Observer):
    """Stops the run at the first non-finite value on the bus.

    Parameters
    ----------
    bus : Bus
        Its ``Y`` (a ``c_double`` array) and ``y_slot`` (variable -> slot).

    Notes
    -----
    ``observe(n, t)`` costs one memoryview ``sum`` over the bus and one
    ``isfinite`` per communication point (about 2 us for 40 values).
    """

    def __init__(self, bus):
        self._names = [None] * len(bus.Y)
        for ref, slot in bus.y_slot.items():
            self._names[slot] = ref
        self._values = memoryview(bus.Y).cast("B").cast("d")
        values, isfinite, locate = self._values, math.isfinite, self._locate

        def observe(n: int, t: float) -> None:
            if not isfinite(sum(values)):
                locate(t)

        self.observe = observe

    def observe(self, n: int, t: float) -> None:  # replaced per instance in __init__
        """Raise :class:`NonFiniteError` if a value read at ``t`` (s) is NaN or infinite."""
        if not math.isfinite(sum(self._values)):
            self._locate(t)

    def _locate(self, t: float) -> None:
        found = first_non_finite(self._values, self._names)
        if found is not None and found[0] is not None:
            ref, x = found
            raise NonFiniteError(ref.component, ref.variable, t, x)
