"""The recorded rows kept in memory, as numpy structured arrays (the files' twin).

:class:`MemoryRecording` watches the bus like
:class:`~cosim.engine.observer.observers.BlockRecording` does: the same raw
row ``(t, *Y, *W[:n_recorded])`` per recorded step, copied as bytes by the
same :class:`~cosim.engine.observer.csvstream.RowBlock`, the same ``every``
and last-point rule. Instead of text it keeps the bytes; :meth:`results`
and :meth:`energy` turn them into arrays with the column plans the CSV
files use (:mod:`cosim.engine.observer._csvformat`), evaluated column-wise
by numpy with the same IEEE operations (a difference of doubles is the same
bits in numpy as in Python), so ``repr`` of every value is the text in
``results.csv`` / ``energy.csv``.

The time column is ``float("%.15g" % t)``: the communication point
``t_n = start + n h`` as the files print it (``0.3``, not
``0.30000000000000004``), so the arrays equal the parsed files exactly and
``"%.15g" % time`` is the files' text (15 significant digits read back to
the same decimal).
"""

from __future__ import annotations

from typing import Sequence

from cosim.engine.observer.csvstream import RowBlock
from cosim.engine.observer.observers import EnergyBooks, Observer
from cosim.engine.structure.system import VarRef

__all__ = ["MemoryRecording", "plan_columns", "structured"]

#: Wall seconds between hand-offs: the block is handed on when full (32 KiB), so
#: this only has to be longer than any run (a finite number: it is source text).
_NEVER = 1e9


class _Bytes:
    """A :class:`RowBlock` stream that appends the raw rows to a bytearray."""

    path = None

    def __init__(self, width: int):
        self.width = width
        self.data = bytearray()
        self.closed = False

    def write_raw(self, chunk) -> None:
        self.data += chunk


class MemoryRecording(Observer):
    """Keep the rows of ``results.csv`` and ``energy.csv`` in memory (module docstring).

    Parameters
    ----------
    bus : Bus
    variables : sequence of VarRef
        The recorded variables (the results columns).
    books : EnergyBooks
    every : int
        Record every ``every``-th base step (output interval / base step).
    """

    path = None

    def __init__(self, bus, variables: Sequence[VarRef], books: EnergyBooks, every: int = 1):
        if every < 1:
            raise ValueError(f"recording interval must be >= 1 base steps, got {every}")
        self.every = int(every)
        ny = len(bus.y_slot)
        w_rec = memoryview(books.W)[:books.n_recorded]
        sources = ([bus.Y] if ny else []) + ([w_rec] if books.n_recorded else [])
        self._sink = _Bytes(1 + ny + books.n_recorded)
        self._block = RowBlock([self._sink], sources, _NEVER)
        self.observe = self._block.observer(self.every)   # the per-step call, generated
        self.results_header = ["time"] + [str(v) for v in variables]
        self.energy_header = ["time"] + [c for o in (books.bonds, *books.passivity)
                                         for c in o.columns()]
        self._results_plan = [["v", 1 + bus.y_slot[v]] for v in variables]
        self._energy_plan = books.energy_plan(1, 1 + ny)
        self._finished = False
        self._raw = None

    @property
    def rows(self) -> int:
        """Rows recorded so far."""
        return self._block.rows + self._block._state["k"] // self._block.width

    def observe(self, n: int, t: float) -> None:
        """Record step ``n`` at every ``every``-th step (replaced per instance by the
        generated :meth:`cosim.engine.observer.csvstream.RowBlock.observer`)."""
        if n % self.every == 0:
            self._block.write(t)

    def finish(self, n: int, t: float) -> None:
        """Record the last point ``n`` (once) if the interval skipped it."""
        if n % self.every and not self._finished:
            self._block.write(t)
        self._finished = True

    def end_writing(self) -> None:
        """No more rows."""
        self._block.flush()

    def close(self) -> None:
        """Keep what is left in the block; no row comes after; idempotent."""
        self._block.flush()
        self._sink.closed = True

    def raw(self):
        """The rows as a ``(rows, width)`` float64 array (the block's raw layout); after
        :meth:`close` a view of the kept bytes, before it a copy."""
        import numpy as np
        if self._raw is not None:
            return self._raw
        self._block.flush()
        data = self._sink.data if self._sink.closed else bytes(self._sink.data)
        raw = np.frombuffer(data, dtype=np.float64).reshape(-1, self._sink.width)
        if self._sink.closed:
            self._raw = raw
        return raw

    def results(self):
        """The ``results.csv`` rows: a structured array with its header's fields."""
        return structured(self.results_header, self.raw(), self._results_plan)

    def energy(self):
        """The ``energy.csv`` rows: a structured array with its header's fields."""
        return structured(self.energy_header, self.raw(), self._energy_plan)


def plan_columns(raw, plan: Sequence) -> list:
    """The columns a column plan (:mod:`cosim.engine.observer._csvformat`) makes from raw rows.

    Parameters
    ----------
    raw : numpy.ndarray
        ``(rows, width)`` float64.
    plan : sequence of list
        Operations ``["v", i]``, ``["d", i, j]``, ``["dd", i, j, k, l]``,
        ``["dv", i, j, k]``, ``["vd", k, i, j]``, ``["nan"]`` over raw indices,
        evaluated in the order the formatter evaluates them.
    """
    import numpy as np
    c = lambda i: raw[:, i]           # noqa: E731 - one column
    ops = {"v": lambda i: c(i), "d": lambda i, j: c(i) - c(j),
           "dd": lambda i, j, k, l: (c(i) - c(j)) - (c(k) - c(l)),
           "dv": lambda i, j, k: (c(i) - c(j)) - c(k),
           "vd": lambda k, i, j: c(k) - (c(i) - c(j)),
           "nan": lambda: np.full(len(raw), np.nan)}
    return [ops[op[0]](*op[1:]) for op in plan]


def structured(header: Sequence[str], raw, plan: Sequence):
    """A structured array of float64 fields ``header``: the time as the files print it
    (module docstring), then :func:`plan_columns`."""
    import numpy as np
    names = list(header)
    out = np.empty(len(raw), dtype=[(name, "f8") for name in names])
    out[names[0]] = [float("%.15g" % t) for t in raw[:, 0].tolist()]
    for name, col in zip(names[1:], plan_columns(raw, plan)):
        out[name] = col
    return out
