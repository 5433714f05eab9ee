"""Observers, kept apart from the master algorithm (libcosim style).

An observer sees the signal bus (:class:`cosim.algorithms.Bus`) at every
communication point ``t_n = start + n*h`` -- once after initialisation
(``n = 0``) and after every macro step -- through
``observe(n, t)``; it never calls an FMU.

Energy rule (stated once, used by every observer here)
------------------------------------------------------
Port power is ``P = effort * flow`` (W) from the *exchanged* signals, the
values on the bus at the communication point. Over a macro step both are
held at their values at the start of the step (zero-order hold, as the
slaves see their inputs), so the energy (J) is the left Riemann sum

    E(t_n) = sum_{k < n} effort(t_k) * flow(t_k) * h .

Bond residual (Sadjina et al. 2017, "Energy conservation and power bonds in
co-simulations"): each side of a bond integrates its own port energy from its
own continuous signals and the other side's held output; the two disagree by
the energy the coupling itself created or destroyed,
``residual = dE_flow_side - dE_effort_side`` (J), where ``dE`` is the change
of the side's energy output since ``t_0``. For a zero-order-hold coupling
the residual is first order in ``h``.
"""

from __future__ import annotations

import abc
import math
from operator import itemgetter
from pathlib import Path
from typing import Sequence

from .csvstream import open_csv_stream
from .system import Bond, PassivitySpec, VarRef

__all__ = ["Observer", "Recorder", "BondEnergyObserver", "PassivityObserver", "EnergyLog",
           "csv_value"]


def csv_value(x: float) -> str:
    """Shortest round-trip text of a float (``repr``; ``nan`` for missing)."""
    return repr(float(x))


class Observer(abc.ABC):
    """Base class: ``observe(n, t)`` at each communication point, ``close()`` at the end."""

    @abc.abstractmethod
    def observe(self, n: int, t: float) -> None:
        """Called at every communication point t_n = start + n h (s)."""

    def close(self) -> None:
        """Release files; idempotent."""


class _StreamingCSV(Observer):
    """A CSV file of numeric rows, streamed by :mod:`cosim.csvstream`.

    Parameters
    ----------
    path : Path
    header : sequence of str
    every : int
        Write at every ``every``-th base step.
    flush_interval : float
        Longest wall time (s) a row waits before it goes to the file; 0 writes
        and flushes each row inline (crash-proof, slower).
    child : bool, optional
        Format the text in a child process (default: on a multi-core machine).
    width, plan : optional
        Raw rows and their column plan (:class:`cosim.csvstream.CSVStream`).
    """

    def __init__(self, path: Path, header: Sequence[str], every: int,
                 flush_interval: float = 0.1, child: bool | None = None,
                 width: int | None = None, plan: Sequence | None = None):
        if every < 1:
            raise ValueError(f"recording interval must be >= 1 base steps, got {every}")
        self.path = Path(path)
        self.every = int(every)
        self._stream = open_csv_stream(self.path, header, child=child,
                                       flush_interval=flush_interval, width=width, plan=plan)
        self.last_n = -1

    @property
    def rows(self) -> int:
        """Rows written so far."""
        return self._stream.rows

    def finish(self, n: int, t: float) -> None:
        """Write the last point ``n`` if the interval skipped it."""
        if self.last_n != n and n % self.every:
            self.every, every = 1, self.every
            self.observe(n, t)
            self.every = every

    def end_writing(self) -> None:
        """No more rows (the file is completed in the background until :meth:`close`)."""
        self._stream.end_writing()

    def close(self) -> None:
        self._stream.close()


class Recorder(_StreamingCSV):
    """Streams recorded variables to CSV (header ``time,comp.var,...``).

    Parameters
    ----------
    path : Path
        ``results.csv``.
    bus : Bus
        Signal bus; every recorded variable must have a ``Y`` slot.
    variables : sequence of VarRef
    every : int
        Record every ``every``-th base step (output interval / base step).
    flush_interval, child
        As :class:`cosim.csvstream.CSVStream` (wall seconds a row may wait;
        format in a child process).
    """

    def __init__(self, path: Path, bus, variables: Sequence[VarRef], every: int = 1,
                 flush_interval: float = 0.1, child: bool | None = None):
        self.variables = tuple(variables)
        self._Y = bus.Y
        self._idx = tuple(bus.y_slot[v] for v in self.variables)
        k = len(self._idx)
        self._get = (itemgetter(*self._idx) if k > 1 else   # one C call for the whole row
                     (lambda Y, i=self._idx[0]: (Y[i],)) if k else (lambda Y: ()))
        super().__init__(path, ["time"] + [str(v) for v in self.variables], every,
                         flush_interval, child)

    def observe(self, n: int, t: float) -> None:
        if n % self.every:
            return
        self._stream.write(t, self._get(self._Y))
        self.last_n = n


class BondEnergyObserver(Observer):
    """Integrates every bond's energy from the exchanged signals (module docstring rule).

    Parameters
    ----------
    bus : Bus
    bonds : sequence of Bond
        With ``effort_energy`` / ``flow_energy`` resolved (or None).
    h : float
        Base step (s).

    Attributes
    ----------
    energy : list of float
        ``int effort * flow dt`` (J) per bond, ZOH at step start.
    """

    def __init__(self, bus, bonds: Sequence[Bond], h: float):
        self.bonds = tuple(bonds)
        self.h = float(h)
        self._Y = bus.Y
        slot = bus.y_slot
        self._ef = tuple((slot[b.effort], slot[b.flow]) for b in self.bonds)
        self._side = tuple((slot[b.effort_energy] if b.effort_energy else None,
                            slot[b.flow_energy] if b.flow_energy else None) for b in self.bonds)
        self.energy = [0.0] * len(self.bonds)
        self._power = [0.0] * len(self.bonds)
        self._e0 = [(0.0, 0.0)] * len(self.bonds)
        present = [slot for pair in self._side for slot in pair if slot is not None]
        self._side_get = (itemgetter(*present) if len(present) > 1 else
                          (lambda Y, i=present[0]: (Y[i],)) if present else (lambda Y: ()))
        self._e0_present: tuple = (0.0,) * len(present)

    def observe(self, n: int, t: float) -> None:
        Y, h = self._Y, self.h
        if n == 0:
            self._e0 = [(Y[a] if a is not None else 0.0, Y[b] if b is not None else 0.0)
                        for a, b in self._side]
            self._e0_present = tuple(e for pair, e0 in zip(self._side, self._e0)
                                     for slot, e in zip(pair, e0) if slot is not None)
        else:
            self.energy = [E + p * h for E, p in zip(self.energy, self._power)]
        self._power = [Y[e] * Y[f] for e, f in self._ef]

    def side_energies(self, k: int) -> tuple[float | None, float | None]:
        """Change since ``t_0`` of bond ``k``'s effort-side and flow-side energy outputs (J)."""
        a, b = self._side[k]
        Y = self._Y
        return (None if a is None else Y[a] - self._e0[k][0],
                None if b is None else Y[b] - self._e0[k][1])

    def residual(self, k: int) -> float | None:
        """``dE_flow - dE_effort`` (J); with one side only, that side against the bond energy."""
        ea, eb = self.side_energies(k)
        if ea is not None and eb is not None:
            return eb - ea
        if eb is not None:
            return eb - self.energy[k]
        if ea is not None:
            return self.energy[k] - ea
        return None

    def columns(self) -> list[str]:
        """energy.csv column names."""
        cols = []
        for b in self.bonds:
            cols += [f"{b.name}.energy", f"{b.name}.effort_energy", f"{b.name}.flow_energy",
                     f"{b.name}.residual"]
        return cols

    def values(self) -> list[float]:
        """Current values of :meth:`columns` (nan where undefined).

        The reference reading of the columns; ``energy.csv`` gets the same
        bits from :meth:`raw_columns`' plan (tests/test_csvstream.py).
        """
        out = []
        Y, nan = self._Y, math.nan
        for k, (a, b) in enumerate(self._side):
            E = self.energy[k]
            ea = Y[a] - self._e0[k][0] if a is not None else nan
            eb = Y[b] - self._e0[k][1] if b is not None else nan
            r = (eb - ea if a is not None and b is not None else eb - E if b is not None
                 else E - ea if a is not None else nan)
            out += (E, ea, eb, r)
        return out

    def raw_columns(self, offset: int) -> tuple[int, list]:
        """``(width, plan)`` of this observer's part of a raw energy row starting at ``offset``.

        The part holds the side-energy outputs present, their values at t_0,
        then the bond energies (:meth:`raw_values`); the plan (see
        :mod:`cosim._csvformat`) makes :meth:`columns` from it with the same
        operations as :meth:`values`.
        """
        present = [(k, side) for k, pair in enumerate(self._side)
                   for side, slot in enumerate(pair) if slot is not None]
        where = {key: offset + i for i, key in enumerate(present)}
        n = len(present)
        plan = []
        for k, (a, b) in enumerate(self._side):
            E = offset + 2 * n + k
            ea = ["d", where[k, 0], where[k, 0] + n] if a is not None else ["nan"]
            eb = ["d", where[k, 1], where[k, 1] + n] if b is not None else ["nan"]
            if a is not None and b is not None:
                r = ["dd", *eb[1:], *ea[1:]]
            elif b is not None:
                r = ["dv", *eb[1:], E]
            elif a is not None:
                r = ["vd", E, *ea[1:]]
            else:
                r = ["nan"]
            plan += [["v", E], ea, eb, r]
        return 2 * n + len(self.bonds), plan

    def raw_values(self) -> tuple:
        """The parts of :meth:`raw_columns`' row: side outputs, their t_0 values, energies."""
        return self._side_get(self._Y), self._e0_present, self.energy

    def summary(self) -> dict:
        """``{bond: {"energy", "effort_energy", "flow_energy", "residual", ...}}`` (J)."""
        res = {}
        for k, b in enumerate(self.bonds):
            ea, eb = self.side_energies(k)
            res[b.name] = {"energy": self.energy[k], "residual": self.residual(k),
                           "effort_energy": ea, "flow_energy": eb,
                           "effort": str(b.effort), "flow": str(b.flow),
                           "effort_energy_variable": str(b.effort_energy) if b.effort_energy else None,
                           "flow_energy_variable": str(b.flow_energy) if b.flow_energy else None}
        return res


class PassivityObserver(Observer):
    """Passivity of a port set (eq. 11): ``E(t) + e0 >= 0`` for all ``t``.

    ``E(t) = int sum_ports sign * effort * flow dt`` by the module's ZOH
    rule; ``margin(t) = E(t) + e0``; tracks its minimum over the
    communication points and the time of that minimum.

    Parameters
    ----------
    spec : PassivitySpec
    bus : Bus
    e0 : float
        Initial-energy constant (J), already evaluated.
    h : float
        Base step (s).
    atol : float
        Passed when ``min_margin >= -atol`` (J), to forgive round-off.
    """

    def __init__(self, spec: PassivitySpec, bus, e0: float, h: float, atol: float = 1e-9):
        self.spec = spec
        self.e0 = float(e0)
        self.h = float(h)
        self.atol = float(atol)
        self._Y = bus.Y
        self._ports = tuple((bus.y_slot[p.effort], bus.y_slot[p.flow], float(p.sign))
                            for p in spec.ports)
        self.energy = 0.0
        self.margin = self.e0
        self.min_margin = math.inf
        self.t_min = math.nan
        self._power = 0.0

    def observe(self, n: int, t: float) -> None:
        if n:
            self.energy += self._power * self.h
        Y = self._Y
        p = 0.0
        for e, f, s in self._ports:
            p += s * Y[e] * Y[f]
        self._power = p
        m = self.energy + self.e0
        self.margin = m
        if m < self.min_margin:
            self.min_margin = m
            self.t_min = t

    @property
    def passed(self) -> bool:
        """``min_margin >= -atol``."""
        return self.min_margin >= -self.atol

    def summary(self) -> dict:
        """``{"passed", "min_margin", "t_min", "e0", "energy"}``."""
        return {"passed": self.passed, "min_margin": self.min_margin, "t_min": self.t_min,
                "e0": self.e0, "energy": self.energy,
                "e0_expression": self.spec.e0 if isinstance(self.spec.e0, str) else None}

    def columns(self) -> list[str]:
        return [f"{self.spec.name}.E", f"{self.spec.name}.margin"]

    def values(self) -> list[float]:
        return [self.energy, self.margin]

    def raw_columns(self, offset: int) -> tuple[int, list]:
        """``(width, plan)`` of this observer's raw part (``E``, ``margin``) at ``offset``."""
        return 2, [["v", offset], ["v", offset + 1]]

    def raw_values(self) -> tuple:
        """The one part of :meth:`raw_columns`' row."""
        return ((self.energy, self.margin),)


class EnergyLog(_StreamingCSV):
    """Streams the bond and passivity observers' energies to ``energy.csv``.

    Must be observed after the observers it logs (it reads their state).
    """

    def __init__(self, path: Path, sources: Sequence, every: int = 1,
                 flush_interval: float = 0.1, child: bool | None = None):
        self.sources = tuple(sources)
        header = ["time"] + [c for s in self.sources for c in s.columns()]
        width, plan = 1, []
        for source in self.sources:      # raw rows; the columns are made where the text is
            w, ops = source.raw_columns(width)
            width += w
            plan += ops
        self._parts = tuple(s.raw_values for s in self.sources)
        super().__init__(path, header, every, flush_interval, child, width, plan)

    def observe(self, n: int, t: float) -> None:
        if n % self.every:
            return
        parts = []
        for raw in self._parts:
            parts += raw()
        self._stream.write_parts(t, *parts)
        self.last_n = n
