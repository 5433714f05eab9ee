"""Master algorithms: Jacobi and Gauss-Seidel as interchangeable strategies.

The signal bus
--------------
:class:`Bus` lays every exchanged value into two flat ``c_double`` buffers:
``Y`` holds every variable anyone reads (connection sources, observed and
recorded variables), ``U`` every connected input. A connection is
``U[target] = gain * sum(Y[sources]) + offset`` (an OSP Sum plus a linear
transformation); the index plans are precomputed, so a macro step does no
dictionary look-up and no allocation beyond Python floats.

Time grid (libcosim style)
--------------------------
Base step ``h``; macro step ``n`` goes from ``t_n = start + n*h`` to
``t_{n+1}``, always computed from the integer ``n`` (never ``t += h``). A
component with step ``m*h`` (``m`` a positive integer) steps at every base
step with ``n % m == 0``, over ``min(m, N-n)*h`` (the last step is cut at
``stop``).

Jacobi
    Every due component gets its inputs from ``Y`` at ``t_n``, then steps;
    only then are outputs published: every connection is delayed one step.
    A slower component's outputs are published when the base clock reaches
    the end of its step (libcosim's rule), so every value in ``Y`` at
    ``t_n`` is its source's value at ``t_n`` (zero-order hold in between).
Gauss-Seidel
    Components step one after another in the order below; each gets its
    inputs just before its step and publishes its outputs right after it, so
    inputs from components earlier in the order are already their values at
    the end of their step (``t_{n+1}``, or ``t_{n+m}`` for a slower one: the
    look-ahead that makes Gauss-Seidel an explicit sampled-data coupling with
    no extra delay when state-like components come first).

Order rule (documented choice)
------------------------------
Direct feed-through of a component: output ``y`` depends on input ``u`` at
the same communication point when ``u`` is among ``y``'s ModelStructure
``dependencies``; when the attribute is absent, FMI 2.0 (section 2.2.8)
says ``y`` may depend on every input, and we assume so ("assumed" edges).
The Gauss-Seidel order is a topological order of the component graph with an
edge ``A -> B`` for each connection from ``A`` into ``B``. Cycles (feedback)
are broken at a component whose remaining inputs all lack feed-through (a
state-like component such as a mass, which is then stepped first with
inputs held from ``t_n``); ties go to the order of declaration.

Algebraic loops
---------------
A cycle in the variable graph (connection edges plus feed-through edges) is
an algebraic loop. If it closes with declared dependencies alone, it is
certain; otherwise only assumed. With ``Experiment.max_iterations == 0`` a
certain loop raises :class:`~cosim.engine.errors.AlgebraicLoopError` (message lists
the cycle), an assumed one gives :class:`AlgebraicLoopWarning` and is broken
like any feedback cycle. With ``max_iterations > 0`` each loop's components
(which must all have ``canGetAndSetFMUstate`` and the base step) form a
block solved per macro step by fixed-point iteration with rollback: save the
FMU states, sweep (set inputs, doStep, get outputs), recompute the block's
internal inputs from the new outputs; stop when no input changed by more
than ``tol * max(1, |u|)`` (``tol`` = ``Experiment.tolerance``, default
1e-10), else restore the states and sweep again. The converged step holds
the block's inputs at the loop's solution at ``t_{n+1}``.
"""

from __future__ import annotations

import abc
import ctypes
import math
import warnings
from dataclasses import dataclass
from typing import Mapping, Sequence

from cosim.engine.errors import AlgebraicLoopError, ConfigurationError, ConvergenceError
from cosim.engine.structure.system import Connection, System, VarRef

__all__ = ["Bus", "Unit", "LoopBlock", "MasterAlgorithm", "Jacobi", "GaussSeidel",
           "AlgebraicLoopWarning", "LoopInfo", "make_algorithm", "ALGORITHMS",
           "step_multiples", "time_grid", "find_algebraic_loops", "component_order",
           "compile_gauss_seidel"]

DEFAULT_TOLERANCE = 1e-10


class AlgebraicLoopWarning(UserWarning):
    """A possible algebraic loop (feed-through only assumed) broken by a one-step delay."""


# --------------------------------------------------------------------------- time grid
def _multiple(value: float, base: float, what: str) -> int:
    if not value > 0:
        raise ConfigurationError(f"{what} = {value!r} s must be positive")
    m = round(value / base)
    if m < 1 or abs(m * base - value) > 1e-9 * max(value, base):
        raise ConfigurationError(f"{what} = {value!r} s is not an integer multiple of the base "
                                 f"step {base!r} s; use e.g. {max(m, 1) * base!r} s")
    return m


def time_grid(experiment) -> int:
    """Number of base steps ``N`` with ``start + N*step == stop``.

    Raises
    ------
    ConfigurationError
        Non-positive step, ``stop <= start``, or a span not a multiple of the step.
    """
    h = experiment.step
    if not h > 0:
        raise ConfigurationError(f"experiment.step = {h!r} s must be positive")
    span = experiment.stop - experiment.start
    if not span > 0:
        raise ConfigurationError(f"experiment.stop ({experiment.stop!r} s) must be after "
                                 f"experiment.start ({experiment.start!r} s)")
    return _multiple(span, h, "experiment.stop - experiment.start")


def step_multiples(system: System) -> dict[str, int]:
    """Each component's step as a multiple of the base step (``Component.step``)."""
    h = system.experiment.step
    return {name: 1 if c.step is None else _multiple(c.step, h, f"components.{name}.step")
            for name, c in system.components.items()}


# --------------------------------------------------------------------------- bus
class Bus:
    """Flat signal buffers ``Y`` (read values) and ``U`` (connected inputs).

    Parameters
    ----------
    system : System
    slaves : mapping of str to SlaveLike
        Loaded slaves by component name (their ``variables`` are used).
    observed : sequence of VarRef
        Extra variables to read after each step (observers, recorder).

    Attributes
    ----------
    Y, U : ctypes ``c_double`` arrays
    y_slot, u_slot : dict of VarRef to int
    reads, inputs : dict of str to list of str
        Per component, the variables read / set, in slot order.
    transfers : dict of str to (copies, general)
        ``copies``: ``((u, y), ...)`` for plain one-to-one connections;
        ``general``: ``((u, (y, ...), gain, offset), ...)``.
    sources : dict of VarRef to tuple of VarRef
        Per connected input, its sources.
    """

    def __init__(self, system: System, slaves: Mapping, observed: Sequence[VarRef] = ()):
        self.system = system
        targets: dict[VarRef, Connection] = {}
        wanted: dict[str, dict[str, None]] = {n: {} for n in system.components}
        for k, conn in enumerate(system.connections):
            where = f"connections[{k}]"
            info = self._info(slaves, conn.target, f"{where}.to")
            if info.causality != "input":
                raise ConfigurationError(f"{where}.to: {conn.target} is a {info.causality} "
                                         f"variable; a connection must feed an input")
            if conn.target in targets:
                raise ConfigurationError(f"{where}.to: input {conn.target} is already fed by "
                                         f"another connection; sum the sources in one 'from' list")
            targets[conn.target] = conn
            if not conn.sources:
                raise ConfigurationError(f"{where}.from: no source")
            for src in conn.sources:
                self._info(slaves, src, f"{where}.from")
                wanted[src.component][src.variable] = None
        for ref in observed:
            self._info(slaves, ref, "observed variable")
            wanted[ref.component][ref.variable] = None
        self.connections = targets
        self.sources = {t: c.sources for t, c in targets.items()}
        self.y_slot: dict[VarRef, int] = {}
        self.u_slot: dict[VarRef, int] = {}
        self.reads: dict[str, list[str]] = {}
        self.inputs: dict[str, list[str]] = {}
        for name in system.components:
            variables = slaves[name].variables
            names = sorted(wanted[name], key=lambda v: variables[v].type != "Real")
            self.reads[name] = names
            for v in names:
                self.y_slot[VarRef(name, v)] = len(self.y_slot)
            ins = sorted((t.variable for t in targets if t.component == name),
                         key=lambda v: variables[v].type != "Real")
            self.inputs[name] = ins
            for v in ins:
                self.u_slot[VarRef(name, v)] = len(self.u_slot)
        self.Y = (ctypes.c_double * max(1, len(self.y_slot)))()
        self.U = (ctypes.c_double * max(1, len(self.u_slot)))()
        self.transfers = {name: self._plan(name) for name in system.components}

    @staticmethod
    def _info(slaves, ref: VarRef, where: str):
        if ref.component not in slaves:
            raise ConfigurationError(f"{where}: unknown component {ref.component!r}")
        slave = slaves[ref.component]
        if ref.variable not in slave.variables:
            import difflib
            close = difflib.get_close_matches(ref.variable, slave.variables, n=3)
            hint = f"; did you mean {', '.join(repr(c) for c in close)}?" if close else ""
            raise ConfigurationError(f"{where}: component {ref.component!r} has no variable "
                                     f"{ref.variable!r}{hint}")
        return slave.variables[ref.variable]

    def _plan(self, name: str):
        copies, general = [], []
        for v in self.inputs[name]:
            target = VarRef(name, v)
            conn = self.connections[target]
            ys = tuple(self.y_slot[s] for s in conn.sources)
            if len(ys) == 1 and conn.gain == 1.0 and conn.offset == 0.0:
                copies.append((self.u_slot[target], ys[0]))
            else:
                general.append((self.u_slot[target], ys, float(conn.gain), float(conn.offset)))
        return tuple(copies), tuple(general)

    def bind(self, slaves: Mapping) -> None:
        """Bind every slave's hot-path calls to its slices of ``Y`` and ``U``."""
        for name, slave in slaves.items():
            slave.bind(self.inputs[name], [self.u_slot[VarRef(name, v)] for v in self.inputs[name]],
                       self.U, self.reads[name],
                       [self.y_slot[VarRef(name, v)] for v in self.reads[name]], self.Y)

    def target_value(self, target: VarRef) -> float:
        """``gain * sum(sources) + offset`` from the current ``Y`` (slow path)."""
        conn = self.connections[target]
        return conn.gain * sum(self.Y[self.y_slot[s]] for s in conn.sources) + conn.offset

    def value(self, ref: VarRef) -> float:
        """Current value of a read variable."""
        return self.Y[self.y_slot[ref]]


# --------------------------------------------------------------------------- graphs
@dataclass
class LoopInfo:
    """One algebraic loop found in the variable graph."""
    cycle: list[str]                 # closed: first == last
    components: list[str]
    certain: bool                    # closes with declared dependencies alone
    iterated: bool = False

    def __str__(self) -> str:
        return " -> ".join(self.cycle)


def _feedthrough_edges(system: System, slaves: Mapping, bus: Bus):
    """Variable graph: ``{node: {succ: declared?}}`` with nodes ``"comp.var"``."""
    graph: dict[str, dict[str, bool]] = {}
    for target, sources in bus.sources.items():
        for s in sources:
            graph.setdefault(str(s), {})[str(target)] = True
    for name in system.components:
        slave = slaves[name]
        connected = bus.inputs[name]
        for out, deps in slave.feedthrough.items():
            for u in connected:
                if deps is None or u in deps:
                    graph.setdefault(f"{name}.{u}", {})[f"{name}.{out}"] = deps is not None
    return graph


def _sccs(nodes: Sequence[str], succ) -> list[list[str]]:
    """Strongly connected components (iterative Tarjan), in discovery order."""
    index, low, on, stack, out = {}, {}, set(), [], []
    counter = [0]
    for root in nodes:
        if root in index:
            continue
        work = [(root, iter(succ(root)))]
        index[root] = low[root] = counter[0]; counter[0] += 1
        stack.append(root); on.add(root)
        while work:
            v, it = work[-1]
            nxt = next(it, None)
            if nxt is not None:
                if nxt not in index:
                    index[nxt] = low[nxt] = counter[0]; counter[0] += 1
                    stack.append(nxt); on.add(nxt)
                    work.append((nxt, iter(succ(nxt))))
                elif nxt in on:
                    low[v] = min(low[v], index[nxt])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop(); on.discard(w); comp.append(w)
                    if w == v:
                        break
                out.append(comp)
    return out


def _cycle_through(start: str, members: set, succ) -> list[str]:
    """A shortest closed cycle ``start -> ... -> start`` inside ``members`` (BFS)."""
    parent = {start: None}
    queue = [start]
    for v in queue:
        for w in succ(v):
            if w == start:
                path = [v]
                while parent[path[-1]] is not None:
                    path.append(parent[path[-1]])
                return path[::-1] + [start]
            if w in members and w not in parent:
                parent[w] = v
                queue.append(w)
    return [start, start]  # pragma: no cover - start is on a cycle by construction


def find_algebraic_loops(system: System, slaves: Mapping, bus: Bus) -> list[LoopInfo]:
    """Every algebraic loop (cyclic SCC of the variable graph), with one cycle each."""
    graph = _feedthrough_edges(system, slaves, bus)
    order = {n: i for i, n in enumerate(graph)}
    for succs in graph.values():
        for w in succs:
            order.setdefault(w, len(order))
    nodes = sorted(order, key=order.get)
    declared = lambda v: [w for w, d in graph.get(v, {}).items() if d]  # noqa: E731
    certain_sets = [set(c) for c in _sccs(nodes, declared)
                    if len(c) > 1 or c[0] in declared(c[0])]
    loops = []
    for comp in _sccs(nodes, lambda v: list(graph.get(v, {}))):
        if len(comp) == 1 and comp[0] not in graph.get(comp[0], {}):
            continue
        members = set(comp)
        certain = [s for s in certain_sets if s <= members]
        start = min(certain[0] if certain else members, key=order.get)
        succ = declared if certain else (lambda v: list(graph.get(v, {})))
        cycle = _cycle_through(start, certain[0] if certain else members, succ)
        names = sorted({v.partition(".")[0] for v in comp}, key=list(system.components).index)
        loops.append(LoopInfo(cycle, names, bool(certain)))
    return loops


def component_order(names: Sequence[str], edges: Mapping[tuple[str, str], bool]) -> list[str]:
    """Gauss-Seidel order of ``names`` (declaration order breaks ties).

    ``edges[(a, b)]`` is True when the connection ``a -> b`` feeds an input of
    ``b`` with direct feed-through (strong), False otherwise (weak). Kahn's
    algorithm; when every remaining node has a predecessor, the first node
    whose remaining in-edges are all weak goes next (else the one with the
    fewest strong in-edges).
    """
    rank = {n: i for i, n in enumerate(names)}
    preds: dict[str, dict[str, bool]] = {n: {} for n in names}
    for (a, b), strong in edges.items():
        if a != b and a in preds and b in preds:
            preds[b][a] = preds[b].get(a, False) or strong
    order, left = [], list(names)
    while left:
        ready = [n for n in left if not preds[n]]
        if not ready:
            ready = sorted(left, key=lambda n: (sum(preds[n].values()), rank[n]))
        nxt = ready[0]
        order.append(nxt)
        left.remove(nxt)
        for n in left:
            preds[n].pop(nxt, None)
    return order


# --------------------------------------------------------------------------- execution units
class Unit:
    """One component's hot-path record: its slave's bound calls and transfer plan."""
    __slots__ = ("name", "slave", "m", "copies", "general", "set_inputs", "do_step",
                 "get_outputs", "end", "block", "fused")

    def __init__(self, name: str, slave, m: int, transfers):
        self.name, self.slave, self.m = name, slave, m
        self.copies, self.general = transfers
        self.set_inputs = slave.set_inputs
        self.do_step = slave.do_step
        self.get_outputs = slave.get_outputs
        self.end = 0
        self.block = False
        self.fused = None      # set/doStep/get in one call (GaussSeidel, m == 1), see bind_fused

    def bind_fused(self) -> None:
        """Use the slave's ``step_and_publish()`` when it has one (after the bus is bound)."""
        make = getattr(self.slave, "step_and_publish", None)
        self.fused = make() if (make is not None and self.m == 1) else None

    def transfer(self, Y, U) -> None:
        """Write this component's connected inputs into ``U`` from ``Y``."""
        for ui, yi in self.copies:
            U[ui] = Y[yi]
        for ui, ys, g, o in self.general:
            s = 0.0
            for yi in ys:
                s += Y[yi]
            U[ui] = g * s + o


class LoopBlock:
    """Components of an algebraic loop, solved by fixed-point iteration with rollback.

    Parameters
    ----------
    units : list of Unit
        Members in sweep order (all with ``m == 1`` and FMU state support).
    internal : tuple of (u_slot, y_slots, gain, offset)
        The members' inputs fed from members: the iteration variables.
    max_iterations : int
    tolerance : float
        Convergence: ``|u_new - u| <= tolerance * max(1, |u_new|)`` for every internal input.
    jacobi : bool
        Sweep Jacobi-style (all step, then all publish) instead of sequentially.
    """
    block = True

    def __init__(self, units, internal, max_iterations: int, tolerance: float, jacobi: bool):
        self.units = list(units)
        self.name = "+".join(u.name for u in self.units)
        self.internal = tuple(internal)
        self.max_iterations = max_iterations
        self.tolerance = tolerance
        self.jacobi = jacobi
        self.states = [None] * len(self.units)
        self.iterations = 0          # total sweeps done (diagnostics)
        for u in self.units:
            u.slave.enable_rollback(True)

    def residual(self, Y, U) -> float:
        """Largest scaled change of an internal input if it were updated from ``Y`` now."""
        r = 0.0
        for ui, ys, g, o in self.internal:
            s = 0.0
            for yi in ys:
                s += Y[yi]
            v = g * s + o
            d = abs(v - U[ui]) / max(1.0, abs(v))
            if d > r:
                r = d
        return r

    def _sweep(self, Y, U, t: float, h: float | None) -> None:
        for u in self.units:
            u.transfer(Y, U)
            u.set_inputs()
            if h is not None:
                u.do_step(t, h)
            if not self.jacobi or h is None:
                u.get_outputs()
        if self.jacobi and h is not None:
            for u in self.units:
                u.get_outputs()

    def solve(self, Y, U, t: float, h: float | None) -> int:
        """Iterate one macro step ``t -> t+h`` (``h=None``: initialisation, no step).

        Returns the number of sweeps; raises :class:`ConvergenceError`.
        """
        if h is not None:
            for k, u in enumerate(self.units):
                self.states[k] = u.slave.get_state(self.states[k])
        r = float("inf")
        for it in range(1, self.max_iterations + 1):
            self._sweep(Y, U, t, h)
            self.iterations += 1
            r = self.residual(Y, U)
            if r <= self.tolerance:
                return it
            if h is not None and it < self.max_iterations:
                for k, u in enumerate(self.units):
                    u.slave.set_state(self.states[k])
        raise ConvergenceError([u.name for u in self.units], t, self.max_iterations, r,
                               self.tolerance)

    def free_states(self) -> None:
        """Release the saved FMU states."""
        for k, u in enumerate(self.units):
            if self.states[k] is not None:
                try:
                    u.slave.free_state(self.states[k])
                finally:
                    self.states[k] = None


# --------------------------------------------------------------------------- algorithms
class MasterAlgorithm(abc.ABC):
    """Base of the master algorithms: plan building, initialisation, macro steps.

    Parameters
    ----------
    system : System
    slaves : mapping of str to SlaveLike
        Instantiated slaves, in initialisation mode when :meth:`initialize` runs.
    bus : Bus
        Already bound to the slaves (:meth:`Bus.bind`).

    Attributes
    ----------
    order : list of str
        The component order (Gauss-Seidel stepping order; Jacobi's
        initialisation order).
    loops : list of LoopInfo
    n_steps : int
        Number of base steps ``N``.
    """
    name = "base"
    jacobi = False

    def __init__(self, system: System, slaves: Mapping, bus: Bus):
        self.system, self.slaves, self.bus = system, slaves, bus
        ex = system.experiment
        self.start, self.h = float(ex.start), float(ex.step)
        self.n_steps = time_grid(ex)
        self.multiples = step_multiples(system)
        self.loops = find_algebraic_loops(system, slaves, bus)
        self.units = {n: Unit(n, slaves[n], self.multiples[n], bus.transfers[n])
                      for n in system.components}
        for u in self.units.values():
            u.bind_fused()
        groups = self._loop_groups()
        self.order = self._order(groups)
        self.entries = self._entries(groups)

    # -- planning
    def _loop_groups(self) -> list[list[str]]:
        """Components to iterate together (union of overlapping iterated loops)."""
        ex = self.system.experiment
        certain = [lp for lp in self.loops if lp.certain]
        if ex.max_iterations <= 0:
            if certain:
                raise AlgebraicLoopError(
                    [lp.cycle for lp in certain],
                    "Set experiment.max_iterations > 0 to solve it by fixed-point iteration "
                    "(every FMU in the loop needs canGetAndSetFMUstate), or break the loop with "
                    "a component without direct feed-through")
            for lp in self.loops:
                warnings.warn(AlgebraicLoopWarning(
                    f"possible algebraic loop {lp} (direct feed-through assumed: the "
                    f"modelDescription declares no output dependencies); broken by a one-step "
                    f"delay"), stacklevel=3)
            return []
        groups: list[set[str]] = []
        for lp in self.loops:
            bad = [c for c in lp.components if not self.slaves[c].can_get_set_state]
            slow = [c for c in lp.components if self.multiples[c] != 1]
            if bad or slow:
                why = (f"{', '.join(bad)} cannot get/set its FMU state" if bad else
                       f"{', '.join(slow)} does not run at the base step")
                if lp.certain:
                    raise AlgebraicLoopError([lp.cycle], f"It cannot be iterated: {why}")
                warnings.warn(AlgebraicLoopWarning(
                    f"possible algebraic loop {lp} not iterated ({why}); broken by a "
                    f"one-step delay"), stacklevel=3)
                continue
            lp.iterated = True
            merged = set(lp.components)
            for g in [g for g in groups if g & merged]:
                merged |= g
                groups.remove(g)
            groups.append(merged)
        names = list(self.system.components)
        return [sorted(g, key=names.index) for g in groups]

    def _edges(self) -> dict[tuple[str, str], bool]:
        edges: dict[tuple[str, str], bool] = {}
        for target, sources in self.bus.sources.items():
            feed = self.slaves[target.component].feedthrough
            strong = any(d is None or target.variable in d for d in feed.values())
            for s in sources:
                key = (s.component, target.component)
                edges[key] = edges.get(key, False) or strong
        return edges

    def _order(self, groups) -> list[str]:
        edges = self._edges()
        names = list(self.system.components)
        head = {c: g[0] for g in groups for c in g}
        rep = lambda c: head.get(c, c)  # noqa: E731
        cond: dict[tuple[str, str], bool] = {}
        for (a, b), s in edges.items():
            if rep(a) != rep(b):
                cond[(rep(a), rep(b))] = cond.get((rep(a), rep(b)), False) or s
        order = []
        for n in component_order([n for n in names if rep(n) == n], cond):
            members = [g for g in groups if g[0] == n]
            order += component_order(members[0], edges) if members else [n]
        return order

    def _entries(self, groups):
        ex = self.system.experiment
        tol = DEFAULT_TOLERANCE if ex.tolerance is None else float(ex.tolerance)
        group_of = {c: tuple(g) for g in groups for c in g}
        entries, done = [], set()
        for name in self.order:
            if name not in group_of:
                entries.append(self.units[name])
                continue
            g = group_of[name]
            if g in done:
                continue
            done.add(g)
            members = [n for n in self.order if n in g]
            internal = []
            for m in members:
                for ui, ys, gain, off in self._all_transfers(m):
                    srcs = [s for s in self.bus.sources[self._target_of(m, ui)]]
                    if any(s.component in g for s in srcs):
                        internal.append((ui, ys, gain, off))
            entries.append(LoopBlock([self.units[m] for m in members], internal,
                                     ex.max_iterations, tol, self.jacobi))
        return entries

    def _all_transfers(self, name):
        copies, general = self.bus.transfers[name]
        return [(u, (y,), 1.0, 0.0) for u, y in copies] + list(general)

    def _target_of(self, name, ui):
        for v in self.bus.inputs[name]:
            if self.bus.u_slot[VarRef(name, v)] == ui:
                return VarRef(name, v)
        raise KeyError(ui)  # pragma: no cover

    @property
    def blocks(self) -> list[LoopBlock]:
        """The iterated loop blocks."""
        return [e for e in self.entries if e.block]

    # -- running
    def time(self, n: int) -> float:
        """``t_n = start + n*h`` (s), from the integer step count."""
        return self.start + n * self.h

    def initialize(self) -> None:
        """Propagate values through the connections in initialisation mode.

        Reads every slave, then in the component order sets each one's inputs
        and reads it again (iterating loop blocks without stepping), so
        feed-through chains start consistent at ``t_0``.
        """
        Y, U = self.bus.Y, self.bus.U
        for u in self.units.values():
            u.get_outputs()
        for e in self.entries:
            if e.block:
                e.solve(Y, U, self.start, None)
            else:
                e.transfer(Y, U)
                e.set_inputs()
                e.get_outputs()

    def after_initialization(self) -> None:
        """Read every slave once more after ``fmi2ExitInitializationMode``."""
        for u in self.units.values():
            u.get_outputs()
            u.end = 0

    @abc.abstractmethod
    def step(self, n: int) -> None:
        """Advance the whole system from ``t_n`` to ``t_{n+1}``."""

    def fast_step(self):
        """The callable ``step(n)`` the time loop uses: :meth:`step` unless specialised."""
        return self.step

    def _feed_and_step(self, u: Unit, n: int, t: float, h: float, Y, U) -> bool:
        """Copy unit ``u``'s inputs from the bus and step it if it is due at step ``n``.

        Returns True when it stepped (a unit of m base steps steps when n % m == 0).
        """
        if u.m == 1:
            for ui, yi in u.copies:
                U[ui] = Y[yi]
            if u.general:
                u.transfer(Y, U)
            u.set_inputs()
            u.do_step(t, h)
            return True
        if n % u.m == 0:
            u.transfer(Y, U)
            u.set_inputs()
            self._step_unit(u, n, t)
            return True
        return False

    def _step_unit(self, u: Unit, n: int, t: float) -> None:
        k = self.n_steps - n
        if k > u.m:
            k = u.m
        u.do_step(t, k * self.h)
        u.end = n + k

    def close(self) -> None:
        """Free saved FMU states of the loop blocks."""
        for b in self.blocks:
            b.free_states()


class GaussSeidel(MasterAlgorithm):
    """Sequential stepping in :attr:`order`; inputs taken just before each step.

    :meth:`step` is the reference implementation; :meth:`fast_step` is the
    same sweep generated once per system (:func:`compile_gauss_seidel`).
    """
    name = "gauss-seidel"

    def fast_step(self):
        """The specialised ``step(n)`` (:func:`compile_gauss_seidel`), built on first use."""
        fn = getattr(self, "_fast", None)
        if fn is None:
            fn = self._fast = compile_gauss_seidel(self)
        return fn

    def step(self, n: int) -> None:
        t = self.start + n * self.h
        Y, U = self.bus.Y, self.bus.U
        h = self.h
        for u in self.entries:
            if u.block:
                u.solve(Y, U, t, h)
                continue
            fused = u.fused
            if fused is not None:             # m == 1: copy inputs, then set/doStep/get
                for ui, yi in u.copies:
                    U[ui] = Y[yi]
                if u.general:
                    u.transfer(Y, U)
                fused(t, h)
            elif self._feed_and_step(u, n, t, h, Y, U):
                u.get_outputs()


class Jacobi(MasterAlgorithm):
    """All components step from ``t_n`` values, then all publish (one-step delay).

    :meth:`step` is the reference implementation; :meth:`fast_step` is the
    same step generated once per system (:func:`compile_jacobi`).
    """
    name = "jacobi"
    jacobi = True

    def fast_step(self):
        """The specialised ``step(n)`` (:func:`compile_jacobi`), built on first use."""
        fn = getattr(self, "_fast", None)
        if fn is None:
            fn = self._fast = compile_jacobi(self)
        return fn

    def step(self, n: int) -> None:
        t = self.start + n * self.h
        Y, U = self.bus.Y, self.bus.U
        h = self.h
        entries = self.entries
        for u in entries:                 # 1. step from values at t_n
            if u.block:
                continue
            self._feed_and_step(u, n, t, h, Y, U)
        for u in entries:                 # 2. loop blocks (outside inputs still at t_n)
            if u.block:
                u.solve(Y, U, t, h)
        for u in entries:                 # 3. publish values at t_{n+1}
            if not u.block and (u.m == 1 or u.end == n + 1):
                u.get_outputs()


# --------------------------------------------------------------------------- specialisation
def _number(x: float, env: dict, name: str) -> str:
    """Source text of the float ``x``: its repr when that reads back exactly, else a name."""
    if math.isfinite(x):
        return repr(float(x))
    env[name] = x
    return name


def _transfer_source(unit: Unit, k: int, env: dict, pad: str) -> list[str]:
    """Lines doing :meth:`Unit.transfer` (same operations, same order)."""
    lines = [f"{pad}U[{ui}] = Y[{yi}]" for ui, yi in unit.copies]
    for j, (ui, ys, g, o) in enumerate(unit.general):
        s = "(0.0" + "".join(f" + Y[{yi}]" for yi in ys) + ")"
        if g == 1.0 and o == 0.0 and str(o) == "0.0":
            # 1.0 * s and s + 0.0 are s bit for bit: the sum starts at +0.0, so it
            # is never -0.0 (the one value + 0.0 would change)
            lines.append(f"{pad}U[{ui}] = {s}")
            continue
        lines.append(f"{pad}U[{ui}] = {_number(g, env, f'g{k}_{j}')} * {s} + "
                     f"{_number(o, env, f'o{k}_{j}')}")
    return lines


def _raw_unit_parts(unit: Unit, k: int, raw, env: dict, pad: str) -> tuple[list[str], list[str]]:
    """Lines for a Real-only FMU unit: ``(feed and step, publish)``, i.e. what
    :meth:`Unit.transfer`, ``set_inputs``, ``do_step`` (with, for a unit of
    ``m`` base steps, the cut at ``stop`` and ``Unit.end``, as
    :meth:`MasterAlgorithm._step_unit`) and ``get_outputs`` do, inlined.

    The calls are untyped (:meth:`FMUSlave.raw_real_calls`): the time goes in
    the step's shared ``c_double`` ``tv``, the step size in ``hv`` (or, for a
    unit of ``m`` base steps, ``hkv``), the other arguments as made at bind time.
    """
    c, fset, n_in, vin, pin, fstep, noset, fget, n_out, vout, pout, fail = raw
    env.update({f"c{k}": c, f"set{k}": fset, f"vin{k}": vin, f"pin{k}": pin, f"nin{k}": n_in,
                f"dostep{k}": fstep, f"noset{k}": noset, f"get{k}": fget, f"vout{k}": vout,
                f"pout{k}": pout, f"nout{k}": n_out, f"fail{k}": fail, f"s{k}": unit.slave,
                f"u{k}": unit})
    slow = unit.m != 1
    feed = _transfer_source(unit, k, env, pad)
    if n_in.value:
        feed += [f"{pad}st = set{k}(c{k}, vin{k}, nin{k}, pin{k})",
                 f"{pad}if st > 1:",
                 f"{pad}    raise fail{k}('fmi2SetReal', st, s{k}.time)"]
    if slow:
        feed += [f"{pad}kk = N - n",
                 f"{pad}if kk > {unit.m}:",
                 f"{pad}    kk = {unit.m}",
                 f"{pad}hk = kk * h",
                 f"{pad}hkv.value = hk"]
    hk, hv = ("hk", "hkv") if slow else ("h", "hv")
    feed += [f"{pad}st = dostep{k}(c{k}, tv, {hv}, noset{k})",
             f"{pad}if st > 1:",
             f"{pad}    raise fail{k}('fmi2DoStep', st, t)",
             f"{pad}s{k}.time = t + {hk}"]
    if slow:
        feed.append(f"{pad}u{k}.end = n + kk")
    publish = []
    if n_out.value:
        publish = [f"{pad}st = get{k}(c{k}, vout{k}, nout{k}, pout{k})",
                   f"{pad}if st > 1:",
                   f"{pad}    raise fail{k}('fmi2GetReal', st, s{k}.time)"]
    return feed, publish


def _raw_calls(unit: Unit):
    """:meth:`FMUSlave.raw_real_calls` of the unit's slave, None for other slaves."""
    raw = getattr(unit.slave, "raw_real_calls", None)
    return raw() if raw is not None else None


def _generated(alg: "MasterAlgorithm", body: list[str], env: dict):
    """Compile ``def step(n)`` with ``body`` in ``env`` (plus the shared names)."""
    env.update({"start": alg.start, "h": alg.h, "N": alg.n_steps, "Y": alg.bus.Y, "U": alg.bus.U,
                "feed": alg._feed_and_step, "tv": ctypes.c_double(),
                "hv": ctypes.c_double(alg.h), "hkv": ctypes.c_double()})
    source = "\n".join(["def step(n):", "    t = start + n * h", "    tv.value = t"] + body) + "\n"
    code = compile(source, f"<cosim {alg.name} step of {alg.system.name}>", "exec")
    exec(code, env)  # noqa: S102 - generated from the engine's own integer/float plans
    step = env["step"]
    step.source = source
    return step


def compile_gauss_seidel(alg: "GaussSeidel"):
    """One generated ``step(n)`` doing exactly what :meth:`GaussSeidel.step` does.

    Every index, value-reference array, bus pointer, ctypes function and FMU
    handle is bound at generation time, so a macro step makes no attribute
    look-up and no call beyond the FMI calls themselves: per Real-only FMU
    unit the copies into ``U``, ``fmi2SetReal``, ``fmi2DoStep``,
    ``fmi2GetReal`` with the same status checks (the same
    :class:`~cosim.engine.errors.FMUError` with component, function, status and
    time), ``slave.time`` and, for a unit of ``m`` base steps, the step cut at
    ``stop`` and ``Unit.end`` (as :meth:`MasterAlgorithm._step_unit`). Loop
    blocks and other slaves (Integer/Boolean exchange, test doubles) are
    called through their general methods. Same floating-point operations in
    the same order, so the bus values are the same bits.
    """
    env: dict = {}
    lines: list[str] = []
    for k, u in enumerate(alg.entries):
        if u.block:
            env[f"solve{k}"] = u.solve
            lines.append(f"    solve{k}(Y, U, t, h)")
            continue
        raw = _raw_calls(u)
        if raw is not None:
            slow = u.m != 1
            feed, publish = _raw_unit_parts(u, k, raw, env, "        " if slow else "    ")
            lines += ([f"    if n % {u.m} == 0:"] if slow else []) + feed + publish
        elif u.fused is not None:
            env[f"fused{k}"] = u.fused
            lines += _transfer_source(u, k, env, "    ") + [f"    fused{k}(t, h)"]
        else:
            env.update({f"u{k}": u, f"publish{k}": u.get_outputs})
            lines += [f"    if feed(u{k}, n, t, h, Y, U):", f"        publish{k}()"]
    return _generated(alg, lines, env)


def compile_jacobi(alg: "Jacobi"):
    """One generated ``step(n)`` doing exactly what :meth:`Jacobi.step` does.

    The three phases of :meth:`Jacobi.step` with the units' calls inlined as
    in :func:`compile_gauss_seidel`: every unit due at ``n`` is fed and
    stepped from the values at ``t_n``, then the loop blocks are solved, then
    every unit whose step ended at ``n + 1`` publishes its outputs.
    """
    env: dict = {}
    step, solve, publish = [], [], []
    for k, u in enumerate(alg.entries):
        if u.block:
            env[f"solve{k}"] = u.solve
            solve.append(f"    solve{k}(Y, U, t, h)")
            continue
        env[f"u{k}"] = u
        slow = u.m != 1
        raw = _raw_calls(u)
        if raw is None:
            env[f"publish{k}"] = u.get_outputs
            step.append(f"    feed(u{k}, n, t, h, Y, U)")
            publish += ([f"    if u{k}.end == n + 1:", f"        publish{k}()"] if slow
                        else [f"    publish{k}()"])
            continue
        pad = "        " if slow else "    "
        feed, get = _raw_unit_parts(u, k, raw, env, pad)
        step += ([f"    if n % {u.m} == 0:"] if slow else []) + feed
        if get:
            publish += ([f"    if u{k}.end == n + 1:"] if slow else []) + get
    return _generated(alg, step + solve + publish, env)


ALGORITHMS = {"jacobi": Jacobi, "gauss-seidel": GaussSeidel, "gauss_seidel": GaussSeidel,
              "gaussseidel": GaussSeidel}


def make_algorithm(system: System, slaves: Mapping, bus: Bus) -> MasterAlgorithm:
    """The algorithm named by ``system.experiment.algorithm`` ("jacobi" | "gauss-seidel")."""
    key = str(system.experiment.algorithm).lower()
    try:
        cls = ALGORITHMS[key]
    except KeyError:
        raise ConfigurationError(f"experiment.algorithm = {system.experiment.algorithm!r} is "
                                 f"unknown; use 'jacobi' or 'gauss-seidel'") from None
    return cls(system, slaves, bus)
