"""The recorded rows kept in memory, as numpy structured arrays (the files' twin).

:class:`MemoryRecording` watches the bus like
:class:`~cosim.engine.observer.observers.BlockRecording` does: the same raw
row ``(t, *Y, *W[:n_recorded])`` per recorded step, copied as bytes by the
same :class:`~cosim.engine.observer.csvstream.RowBlock`, the same ``every``
and last-point rule. Instead of text, each block of raw rows becomes rows of
two structured arrays at once, by the column plans the CSV files use
(:mod:`cosim.engine.observer._csvformat`) evaluated column-wise by numpy with
the same IEEE operations (a difference of doubles is the same bits in numpy
as in Python), so ``repr`` of every value is the text in ``results.csv`` /
``energy.csv``.

The time column is ``float("%.15g" % t)``: the communication point
``t_n = start + n h`` as the files print it (``0.3``, not
``0.30000000000000004``), so the arrays equal the parsed files exactly and
``"%.15g" % time`` is the files' text (15 significant digits read back to
the same decimal).
"""

from __future__ import annotations

from typing import Sequence

from cosim.engine.observer.csvstream import RowBlock
from cosim.engine.observer.books import EnergyBooks
from cosim.engine.observer.observers import Observer
from cosim.engine.structure.system import VarRef

__all__ = ["MemoryRecording", "plan_columns"]

#: Wall seconds between hand-offs: the block is handed on when full (32 KiB), so
#: this only has to be longer than any run (a finite number: it is source text).
_NEVER = 1e9


class _Sink:
    """A :class:`RowBlock` stream that gives each block of raw rows to a function."""

    path = None

    def __init__(self, width: int, take):
        self.width, self.write_raw = width, take


class MemoryRecording(Observer):
    """Keep the rows of ``results.csv`` and ``energy.csv`` in memory (module docstring).

    Each block of raw rows the :class:`RowBlock` hands on (32 KiB, about 4096
    values) is turned into its columns at once and stored into two structured
    arrays made for ``rows`` rows, so the memory held is the two tables, never
    the raw rows (the unused tail of an array is never touched, so it costs
    address space only).

    Parameters
    ----------
    bus : Bus
    variables : sequence of VarRef
        The recorded variables (the results columns).
    books : EnergyBooks
    every : int
        Record every ``every``-th base step (output interval / base step).
    steps : int, optional
        Base steps of the run (the arrays are made for the rows that gives);
        default: the arrays grow as needed.
    """

    path = None

    def __init__(self, bus, variables: Sequence[VarRef], books: EnergyBooks, every: int = 1,
                 steps: int | None = None):
        import numpy as np
        if every < 1:
            raise ValueError(f"recording interval must be >= 1 base steps, got {every}")
        self.every = int(every)
        ny = len(bus.y_slot)
        w_rec = memoryview(books.W)[:books.n_recorded]
        sources = ([bus.Y] if ny else []) + ([w_rec] if books.n_recorded else [])
        self._width = 1 + ny + books.n_recorded
        self._block = RowBlock([_Sink(self._width, self._take)], sources, _NEVER)
        self.observe = self._block.observer(self.every)   # the per-step call, a closure
        self.results_header = ["time"] + [str(v) for v in variables]
        self.energy_header = ["time"] + books.columns()
        from cosim.engine.observer.observers import column_plan
        self._strings = bus.strings if hasattr(bus, "strings") else None   # keeps the texts
        self._plans = ([column_plan(bus, v) for v in variables],
                       books.energy_plan(1, 1 + ny))
        rows = 1024 if steps is None else steps // self.every + 2
        kinds = {"i": "i8", "s": "O"}
        self._tables = [np.empty(rows, dtype=[(name, kinds.get(op[0], "f8")) for name, op in
                                              zip(header, [["v"]] + list(plan))])
                        for header, plan in zip((self.results_header, self.energy_header),
                                                self._plans)]
        self._n = 0
        self._finished = False

    def _take(self, chunk) -> None:
        """Store a block of raw rows (bytes of ``k * width`` doubles) as table rows."""
        import numpy as np
        raw = np.frombuffer(chunk, dtype=np.float64).reshape(-1, self._width)
        i, j = self._n, self._n + len(raw)
        if j > len(self._tables[0]):
            self._tables = [_grown(t, i, j) for t in self._tables]
        time = [float("%.15g" % t) for t in raw[:, 0].tolist()]
        for table, plan in zip(self._tables, self._plans):
            names = table.dtype.names
            table[names[0]][i:j] = time
            for name, col in zip(names[1:], plan_columns(raw, plan)):
                table[name][i:j] = col
        self._n = j

    @property
    def rows(self) -> int:
        """Rows recorded so far."""
        return self._n + self._block._state["k"] // self._block.width

    def observe(self, n: int, t: float) -> None:
        """Record step ``n`` at every ``every``-th step (replaced per instance by the
        closure of :meth:`cosim.engine.observer.csvstream.RowBlock.observer`)."""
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
        """Store what is left in the block; idempotent."""
        self._block.flush()

    def results(self):
        """The ``results.csv`` rows: a structured array with its header's fields."""
        self._block.flush()
        return self._tables[0][:self._n]

    def energy(self):
        """The ``energy.csv`` rows: a structured array with its header's fields."""
        self._block.flush()
        return self._tables[1][:self._n]


def _grown(table, used: int, need: int):
    """``table`` with room for ``need`` rows (twice as many, at least), ``used`` rows kept."""
    import numpy as np
    out = np.empty(max(need, 2 * len(table)), dtype=table.dtype)
    out[:used] = table[:used]
    return out


def plan_columns(raw, plan: Sequence) -> list:
    """The columns a column plan (:mod:`cosim.engine.observer._csvformat`) makes from raw rows.

    Parameters
    ----------
    raw : numpy.ndarray
        ``(rows, width)`` float64.
    plan : sequence of list
        One expression per column over raw indices: ``["v", i]``, ``["-", a, b]``
        (``a``, ``b`` expressions), ``["nan"]``; each evaluated column-wise with the
        IEEE operations it spells, in the order it spells them (the formatter's bits);
        ``["i", a]`` as int64, ``["s", key, a]`` as the texts (an object array).
    """
    from cosim.engine.observer._csvformat import _TABLES
    import numpy as np

    def column(op):
        name, *args = op
        if name == "v":
            return raw[:, args[0]]
        if name == "-":
            return column(args[0]) - column(args[1])
        if name == "nan":
            return np.full(len(raw), np.nan)
        if name == "i":
            return column(args[0]).astype(np.int64)
        if name == "s":
            texts = _TABLES[args[0]].texts
            return np.array([texts[int(k)] for k in column(args[1]).tolist()], dtype=object)
        raise ValueError(f"bad column plan operation {op!r}")
    return [column(op) for op in plan]
