"""Observers, kept apart from the master algorithm (libcosim style).

An observer sees the signal bus (:class:`cosim.engine.algorithm.algorithms.Bus`) at every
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

Reference and hot path
----------------------
The observer classes' ``observe`` methods are the plain reference. The
engine runs the same arithmetic generated once per system:
:class:`EnergyBooks` (all bonds and passivity checks in one call) and
:class:`BlockRecording` (``results.csv`` and ``energy.csv`` from one raw row
of bytes, the columns made by the formatter with the plans of
:class:`Recorder` / :class:`EnergyLog`), bit for bit the same files.
"""

from __future__ import annotations

import abc
import math
from array import array
from operator import itemgetter
from pathlib import Path
from typing import Sequence

from cosim.engine.observer.csvstream import RowBlock, open_csv_stream
from cosim.engine.structure.system import Bond, PassivitySpec, VarRef

__all__ = ["Observer", "Recorder", "BondEnergyObserver", "PassivityObserver", "EnergyLog",
           "csv_value", "EnergyBooks", "BlockRecording"]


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
    """A CSV file of numeric rows, streamed by :mod:`cosim.engine.observer.csvstream`.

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
        Raw rows and their column plan (:class:`cosim.engine.observer.csvstream.CSVStream`).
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
        As :class:`cosim.engine.observer.csvstream.CSVStream` (wall seconds a row may wait;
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
        else:       # in place: compile_energy_books holds these two lists
            self.energy[:] = [E + p * h for E, p in zip(self.energy, self._power)]
        self._power[:] = [Y[e] * Y[f] for e, f in self._ef]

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
        :mod:`cosim.engine.observer._csvformat`) makes :meth:`columns` from it with the same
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


def _num(x: float, env: dict, name: str) -> str:
    """Source text of ``x``: its repr when that reads back to the same double, else a name."""
    if math.isfinite(x):
        return repr(float(x))
    env[name] = x
    return name


class EnergyBooks:
    """The bond and passivity observers' per-step work as one generated call on a flat state.

    The state of every book lives in :attr:`W` (an ``array("d")``) while the
    engine steps: the bond energies, the side-energy outputs' values at
    ``t_0``, each passivity check's ``E`` and ``margin`` (the recorded part,
    :attr:`n_recorded` values), then the powers held over the step.
    :meth:`start` copies the observers' state at ``t_0`` in and returns
    ``observe(n, t)``, which does for ``n >= 1`` what ``bonds.observe(n, t)``
    then each ``passivity[k].observe(n, t)`` do: the same floating-point
    operations in the same order (the module docstring's left Riemann sums;
    eq. 11's margin), slots, signs, ``h`` and ``e0`` bound at generation time.
    ``min_margin`` and ``t_min`` stay attributes of the passivity observers.
    :meth:`sync` writes :attr:`W` back into the observers (their ``energy``,
    ``margin``, powers), so their :meth:`summary` and ``values`` read as if
    their own ``observe`` had run (tests/test_engine_fast.py checks the bits).

    Parameters
    ----------
    bonds : BondEnergyObserver
    passivity : sequence of PassivityObserver
        On the same bus as ``bonds``.
    """

    def __init__(self, bonds: "BondEnergyObserver", passivity: Sequence["PassivityObserver"]):
        self.bonds, self.passivity = bonds, tuple(passivity)
        for p in self.passivity:
            if p._Y is not bonds._Y:
                raise ValueError("EnergyBooks: the observers watch different buses")
        nb = len(bonds.bonds)
        self._present = [(k, side) for k, pair in enumerate(bonds._side)
                         for side, slot in enumerate(pair) if slot is not None]
        npr, npas = len(self._present), len(self.passivity)
        self.i_energy = 0                        # W[k]: bond k's energy (J)
        self.i_e0 = nb                           # W[nb + i]: present side output i at t_0 (J)
        self.i_pas = nb + npr                    # W[i_pas + 2j], +1: check j's E, margin (J)
        self.n_recorded = nb + npr + 2 * npas
        self.i_power = self.n_recorded           # bond powers (W), then the checks' powers
        self.W = array("d", bytes(8 * (self.n_recorded + nb + npas)))

    def start(self):
        """Load the observers' state (after their ``n = 0`` observation); the ``observe`` call."""
        b, W = self.bonds, self.W
        nb = len(b.bonds)
        for k in range(nb):
            W[k] = b.energy[k]
            W[self.i_power + k] = b._power[k]
        for i, (k, side) in enumerate(self._present):
            W[self.i_e0 + i] = b._e0[k][side]
        for j, p in enumerate(self.passivity):
            W[self.i_pas + 2 * j] = p.energy
            W[self.i_pas + 2 * j + 1] = p.margin
            W[self.i_power + nb + j] = p._power
        return self._compile()

    def _compile(self):
        """Generate ``observe``: the state in closure cells, each ``Y`` slot read once,
        the recorded part stored into :attr:`W` after every step."""
        b, W = self.bonds, self.W
        nb, P = len(b.bonds), self.i_power
        env = {"Y": b._Y, "W": W}
        cells = [f"E{k}" for k in range(nb)] + [f"P{k}" for k in range(nb)]
        init = [W[k] for k in range(nb)] + [W[P + k] for k in range(nb)]
        for j, p in enumerate(self.passivity):
            cells += [f"PE{j}", f"PP{j}", f"MIN{j}", f"TMIN{j}"]
            init += [W[self.i_pas + 2 * j], W[P + nb + j], p.min_margin, p.t_min]
        slots = sorted({i for e, f in b._ef for i in (e, f)}
                       | {i for p in self.passivity for e, f, _ in p._ports for i in (e, f)})
        body = [f"        y{i} = Y[{i}]" for i in slots]
        hb = _num(b.h, env, "hb")
        for k, (e, f) in enumerate(b._ef):
            body += [f"        E{k} = E{k} + P{k} * {hb}", f"        W[{k}] = E{k}",
                     f"        P{k} = y{e} * y{f}"]
        for j, p in enumerate(self.passivity):
            iE = self.i_pas + 2 * j
            terms = "".join(f" + {_num(sg, env, f's{j}_{i}')} * y{e} * y{f}"
                            for i, (e, f, sg) in enumerate(p._ports))
            body += [f"        PE{j} = PE{j} + PP{j} * {_num(p.h, env, f'h{j}')}",
                     f"        W[{iE}] = PE{j}",
                     f"        PP{j} = 0.0{terms}",
                     f"        m = PE{j} + {_num(p.e0, env, f'e0_{j}')}",
                     f"        W[{iE + 1}] = m",
                     f"        if m < MIN{j}:",
                     f"            MIN{j} = m",
                     f"            TMIN{j} = t"]
        names = ", ".join(cells)
        lines = ["def make(init):", f"    ({names}{',' if cells else ''}) = init" if cells else "    pass",
                 "    def observe(n, t):"]
        lines += [f"        nonlocal {names}"] if cells else []
        lines += body or ["        return None"]
        lines += ["    def state():", f"        return ({names}{',' if cells else ''})",
                  "    return observe, state"]
        source = "\n".join(lines) + "\n"
        exec(compile(source, "<cosim energy books>", "exec"), env)  # noqa: S102 - own plans
        fn, self._state = env["make"](tuple(init))
        fn.source = source
        return fn

    def sync(self) -> None:
        """Write the books' state back into the observers (after the last step, or a failure).

        Their ``energy``, ``margin``, powers, ``min_margin`` and ``t_min`` then read as
        if their own ``observe`` had run up to the same step.
        """
        state = getattr(self, "_state", None)
        if state is None:
            return
        b, nb = self.bonds, len(self.bonds.bonds)
        v = state()
        b.energy[:] = v[:nb]
        b._power[:] = v[nb:2 * nb]
        for j, p in enumerate(self.passivity):
            p.energy, p._power, p.min_margin, p.t_min = v[2 * nb + 4 * j:2 * nb + 4 * j + 4]
            p.margin = p.energy + p.e0

    def energy_plan(self, y_base: int, w_base: int) -> list:
        """Column plan of ``energy.csv`` over a raw row holding ``Y`` at ``y_base`` and the
        recorded part of :attr:`W` at ``w_base`` (same columns and operations as
        :class:`EnergyLog`'s plan, :meth:`BondEnergyObserver.raw_columns`)."""
        b = self.bonds
        npr = len(self._present)
        where = {}                      # EnergyLog raw index -> index in this row
        for i, (k, side) in enumerate(self._present):
            where[1 + i] = y_base + b._side[k][side]
            where[1 + npr + i] = w_base + self.i_e0 + i
        for k in range(len(b.bonds)):
            where[1 + 2 * npr + k] = w_base + k
        width, plan = b.raw_columns(1)
        for j, p in enumerate(self.passivity):
            w, ops = p.raw_columns(1 + width)
            where[1 + width] = w_base + self.i_pas + 2 * j
            where[1 + width + 1] = w_base + self.i_pas + 2 * j + 1
            width += w
            plan += ops
        return [[op[0], *(where[i] for i in op[1:])] for op in plan]


class BlockRecording(Observer):
    """``results.csv`` and ``energy.csv`` from one raw row per recorded step.

    The row is ``(t, *Y, *W[:n_recorded])``: the whole signal bus and the
    recorded part of the :class:`EnergyBooks` state, copied as bytes
    (:class:`cosim.engine.observer.csvstream.RowBlock`); each file makes its columns with a
    column plan, so the values are the same bits :class:`Recorder` and
    :class:`EnergyLog` write. Same header, ``every``, last point and
    durability rules as those two.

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
        energy = ["time"] + [c for o in (books.bonds, *books.passivity) for c in o.columns()]
        opts = dict(child=child, flush_interval=flush_interval, width=width)
        self._streams = (
            open_csv_stream(self.path, results, **opts,
                            plan=[["v", 1 + bus.y_slot[v]] for v in variables]),
            open_csv_stream(self.energy_path, energy, **opts,
                            plan=books.energy_plan(1, 1 + ny)))
        self._block = RowBlock(self._streams, sources, flush_interval)
        self.write = self._block.write
        self.observe = self._block.observer(self.every)   # the per-step call, generated
        self._finished = False

    @property
    def rows(self) -> int:
        """Rows written so far (per file)."""
        return self._block.rows + self._block._state["k"] // self._block.width

    def observe(self, n: int, t: float) -> None:
        """Write the row of step ``n`` at every ``every``-th step (replaced per instance by
        the generated :meth:`cosim.engine.observer.csvstream.RowBlock.observer`)."""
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
