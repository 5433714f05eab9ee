"""Real-time pacing of a run (``cosim run --real-time``): :class:`Pacer`.

Macro step ``n`` ends at simulated time ``t_n = t0 + n*h``; its *deadline* is
the wall-clock time ``w0 + (t_n - t0) = w0 + n*h``, with ``w0`` the wall clock
(:func:`time.perf_counter`) when stepping begins. After each macro step (and
its observers) the pacer waits until that deadline: it sleeps to
:data:`SPIN` seconds before it, then polls the clock, because a plain
:func:`time.sleep` wakes tens of microseconds late on a loaded Linux machine.
A step whose computation ends after its deadline is *late*; it is not waited
for, and the following steps run at once until the run has caught up (the
deadlines stay ``w0 + n*h``: time never drifts).

The *lateness* of step ``n`` is ``released - deadline`` (s), ``released``
being the wall time the pacer lets the next step start: about 0 (a few
microseconds) for a step on time, the overrun for a late one. ``summary.json``
reports it under ``"real_time"`` (:meth:`Pacer.summary`).
"""

from __future__ import annotations

import math
import time
from array import array

__all__ = ["Pacer", "SPIN", "percentile"]

#: Seconds before a deadline at which the pacer stops sleeping and polls the clock.
SPIN = 2e-4


def percentile(sorted_values, q: float) -> float:
    """The nearest-rank ``q``-quantile (0 < q <= 1) of ascending values; nan when empty."""
    n = len(sorted_values)
    if n == 0:
        return math.nan
    return sorted_values[min(n, max(1, math.ceil(q * n))) - 1]


class Pacer:
    """Waits after every macro step until its wall-clock deadline and books the lateness.

    Parameters
    ----------
    h : float
        The base step (s).
    t0 : float
        The start time (s): the step ending at ``t`` has the deadline
        ``w0 + (t - t0)`` (``w0 + n*h`` on a fixed grid; a variable macro step,
        ``ecco``, is paced the same way).
    clock, sleep : callable, optional
        The wall clock (s) and the sleep (s); :func:`time.perf_counter` and
        :func:`time.sleep` by default.
    """

    def __init__(self, h: float, t0: float = 0.0, clock=time.perf_counter, sleep=time.sleep):
        self.h, self.t0, self.clock, self.sleep = h, t0, clock, sleep
        self.w0 = 0.0
        self.lateness = array("d")
        self.late = 0

    def begin(self) -> None:
        """Start the wall clock: the deadline of step ``n`` is ``now + n*h``."""
        self.w0 = self.clock()

    def __call__(self, n: int, t: float) -> None:
        """After macro step ``n`` (ending at ``t`` s): wait for its deadline, book the lateness."""
        deadline = self.w0 + (t - self.t0)
        clock = self.clock
        now = clock()
        if now > deadline:
            self.late += 1
        else:
            wait = deadline - now - SPIN
            if wait > 0:
                self.sleep(wait)
            while (now := clock()) < deadline:
                pass
        self.lateness.append(now - deadline)

    def summary(self) -> dict:
        """``summary.json``'s ``"real_time"``: per macro step ``|lateness|`` (s) median,
        p99 (nearest rank) and max, the number of steps and of late steps, the step (s)."""
        size = sorted(abs(x) for x in self.lateness)
        return {"step": self.h, "steps": len(size), "late_steps": self.late,
                "lateness_median": percentile(size, 0.5), "lateness_p99": percentile(size, 0.99),
                "lateness_max": size[-1] if size else math.nan,
                "spin": SPIN}
