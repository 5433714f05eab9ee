"""Observers, kept apart from the master algorithm (libcosim style).

An observer sees the signal bus (:class:`cosim.engine.algorithm.bus.Bus`) at every
communication point ``t_n = start + n*h`` -- once after initialisation
(``n = 0``) and after every macro step -- through ``observe(n, t)``; it never
calls an FMU. The engine has two:

* :class:`~cosim.engine.observer.books.EnergyBooks` (re-exported here): the
  bond energies and passivity checks, one closure call per step;
* :class:`BlockRecording`: ``results.csv`` and ``energy.csv`` from one raw row
  of bytes per recorded step, the columns made by the formatter with column
  plans (:mod:`cosim.engine.observer._csvformat`).
"""

from __future__ import annotations

import abc
from pathlib import Path
from typing import Sequence

from cosim.engine.observer.books import EnergyBooks
from cosim.engine.observer._csvformat import register_strings
from cosim.engine.observer.csvstream import RowBlock, new_group, open_csv_stream
from cosim.engine.structure.system import VarRef

__all__ = ["Observer", "EnergyBooks", "BlockRecording", "column_plan"]


def column_plan(bus, ref: VarRef, offset: int = 1) -> list:
    """The ``results.csv`` column plan of ``ref`` (:mod:`cosim.engine.observer._csvformat`).

    Real: the value; Integer, Enumeration, Boolean: the value as an integer
    (``3``, ``1``); String: the text (CSV-quoted) from the bus's string table.
    """
    value = ["v", offset + bus.y_slot[ref]]
    kind = getattr(bus, "types", {}).get(ref, "Real")
    if kind == "String":
        return ["s", register_strings(bus.strings), value]
    return value if kind == "Real" else ["i", value]


class Observer(abc.ABC):
    """Base class: ``observe(n, t)`` at each communication point, ``close()`` at the end."""

    @abc.abstractmethod
    def observe(self, n: int, t: float) -> None:
        """Called at every communication point t_n = start + n h (s)."""

    def close(self) -> None:
        """Release files; idempotent."""


class BlockRecording(Observer):
    """``results.csv`` and ``energy.csv`` from one raw row per recorded step.

    The row is ``(t, *Y, *W[:n_recorded])``: the whole signal bus and the
    recorded part of the :class:`EnergyBooks` state, copied as bytes
    (:class:`cosim.engine.observer.csvstream.RowBlock`); each file makes its columns with a
    column plan: ``results.csv`` the recorded variables' ``Y`` slots,
    ``energy.csv`` :meth:`EnergyBooks.energy_plan`. A row is written at every
    ``every``-th base step and at the last step (:meth:`finish`); rows are
    handed on under :class:`cosim.engine.observer.csvstream.CSVStream`'s
    durability rule.

    Parameters
    ----------
    out : Path
        Folder of the two files.
    bus : Bus
    variables : sequence of VarRef
        The recorded variables (``results.csv`` columns).
    books : EnergyBooks
    every : int
    flush_interval, child
        As :class:`cosim.engine.observer.csvstream.CSVStream`.
    """

    def __init__(self, out: Path, bus, variables: Sequence[VarRef], books: EnergyBooks,
                 every: int = 1, flush_interval: float = 0.1, child: bool | None = None):
        if every < 1:
            raise ValueError(f"recording interval must be >= 1 base steps, got {every}")
        self.every = int(every)
        self.path = Path(out) / "results.csv"
        self.energy_path = Path(out) / "energy.csv"
        ny = len(bus.y_slot)
        w_rec = memoryview(books.W)[:books.n_recorded]
        sources = ([bus.Y] if ny else []) + ([w_rec] if books.n_recorded else [])
        width = 1 + ny + books.n_recorded
        results = ["time"] + [str(v) for v in variables]
        energy = ["time"] + books.columns()
        plan = [column_plan(bus, v) for v in variables]
        if any(op[0] == "s" for op in plan):      # the texts live in this process
            child = False
        opts = dict(child=child, flush_interval=flush_interval, width=width, group=new_group())
        self._streams = (
            open_csv_stream(self.path, results, **opts, plan=plan),
            open_csv_stream(self.energy_path, energy, **opts,
                            plan=books.energy_plan(1, 1 + ny)))
        self._block = RowBlock(self._streams, sources, flush_interval)
        self.write = self._block.write
        self.observe = self._block.observer(self.every)   # the per-step call, a closure
        self._finished = False

    @property
    def rows(self) -> int:
        """Rows written so far (per file)."""
        return self._block.rows + self._block._state["k"] // self._block.width

    def observe(self, n: int, t: float) -> None:
        """Write the row of step ``n`` at every ``every``-th step (replaced per instance by
        the closure of :meth:`cosim.engine.observer.csvstream.RowBlock.observer`)."""
        if n % self.every == 0:
            self.write(t)

    def finish(self, n: int, t: float) -> None:
        """Write the last point ``n`` (once) if the interval skipped it."""
        if n % self.every and not self._finished:
            self.write(t)
        self._finished = True

    def end_writing(self) -> None:
        """No more rows (the files are completed in the background until :meth:`close`)."""
        self._block.flush()
        for s in self._streams:
            s.end_writing()

    def close(self) -> None:
        """Hand on what is left and complete both files; idempotent."""
        try:
            if not self._streams[0].closed:
                self._block.flush()
        finally:
            errors = []
            for s in self._streams:
                try:
                    s.close()
                except OSError as exc:
                    errors.append(exc)
            if errors:
                raise errors[0]
