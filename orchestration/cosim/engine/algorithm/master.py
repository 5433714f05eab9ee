"""What every master algorithm shares: planning, initialisation, the arranged step.

A :class:`MasterAlgorithm` turns a :class:`~cosim.engine.structure.system.System`,
its slaves and the bus into entries to step: one
:class:`~cosim.engine.algorithm.units.Unit` per component, in the component
order (:func:`~cosim.engine.algorithm.loops.component_order`), with the
components of each iterated algebraic loop in one
:class:`~cosim.engine.algorithm.units.LoopBlock`. A subclass says how a macro
step arranges them into its ``step(n)`` from the parts of
:mod:`cosim.engine.algorithm.steps` (and, for an algorithm of variable step,
``step_at(t, h)`` from the same actions).

Algebraic loops
---------------
With ``Experiment.max_iterations == 0`` a certain loop raises
:class:`~cosim.engine.errors.AlgebraicLoopError` (message lists the cycle), an
assumed one gives :class:`~cosim.engine.algorithm.loops.AlgebraicLoopWarning`
and is broken like any feedback cycle. With ``max_iterations > 0`` each
loop's components (which must all have ``canGetAndSetFMUstate`` and the base
step) form a block solved per macro step by fixed-point iteration with
rollback: save the FMU states, sweep (set inputs, doStep, get outputs),
recompute the block's internal inputs from the new outputs; stop when no
input changed by more than ``tol * max(1, |u|)`` (``tol`` =
``Experiment.tolerance``, default 1e-10), else restore the states and sweep
again. The converged step holds the block's inputs at the loop's solution at
``t_{n+1}``.
"""

from __future__ import annotations

import abc
import warnings
from typing import Mapping

from cosim.engine.algorithm.bus import Bus
from cosim.engine.algorithm.coupling import plan_corrections
from cosim.engine.algorithm.steps import sweep
from cosim.engine.algorithm.loops import AlgebraicLoopWarning, component_order, find_algebraic_loops
from cosim.engine.algorithm.units import LoopBlock, Unit
from cosim.engine.errors import AlgebraicLoopError
from cosim.engine.structure.system import System
from cosim.engine.structure.timegrid import step_multiples, time_grid

__all__ = ["MasterAlgorithm", "DEFAULT_TOLERANCE"]

DEFAULT_TOLERANCE = 1e-10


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
    corrections : list of BondCorrection
        The coupling's bond corrections (:mod:`cosim.engine.algorithm.coupling`; empty: plain).
    books : EnergyBooks or None
        The energy books the corrections read and write (:meth:`attach_books`).
    passive : PassiveControl or None
        The ``"passive"`` coupling's controller (made with the step; its counts of redone steps).
    """
    name = "base"
    jacobi = False
    #: True: the macro step varies (:meth:`fast_step_at`; :mod:`cosim.engine.algorithm.ecco`).
    variable_step = False

    def __init__(self, system: System, slaves: Mapping, bus: Bus):
        self.system, self.slaves, self.bus = system, slaves, bus
        ex = system.experiment
        self.start, self.h = float(ex.start), float(ex.step)
        self.n_steps = time_grid(ex)
        self.multiples = step_multiples(system)
        self.loops = find_algebraic_loops(system, slaves, bus)
        self.units = {n: Unit(n, slaves[n], self.multiples[n], bus.transfers[n])
                      for n in system.components}
        groups = self._loop_groups()
        self.order = self._order(groups)
        self.entries = self._entries(groups)
        self.corrections = plan_corrections(system, bus, self.multiples,
                                            {c for g in groups for c in g}, slaves)
        self.books = None
        self.passive = None
        self._steps = None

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
            entries.append(LoopBlock([self.units[m] for m in members], self._internal(members, g),
                                     ex.max_iterations, tol, self.jacobi))
        return entries

    def _internal(self, members, group) -> tuple[tuple, tuple]:
        """The members' inputs fed from inside the group, as ``(copies, general)``."""
        inside = {self.bus.u_slot[t] for t, sources in self.bus.sources.items()
                  if t.component in group and any(s.component in group for s in sources)}
        copies, general = [], []
        for name in members:
            c, g = self.bus.transfers[name]
            copies += [x for x in c if x[0] in inside]
            general += [x for x in g if x[0] in inside]
        return tuple(copies), tuple(general)

    @property
    def blocks(self) -> list[LoopBlock]:
        """The iterated loop blocks."""
        return [e for e in self.entries if e.block]

    # -- running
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
                sweep([e], False, False, Y, U)(self.start, None)

    def after_initialization(self) -> None:
        """Read every slave once more after ``fmi2ExitInitializationMode``."""
        for u in self.units.values():
            u.get_outputs()
            u.end = 0

    def attach_books(self, books) -> None:
        """The energy books the coupling's corrections observe (before the first step)."""
        self.books = books

    @abc.abstractmethod
    def _arrange(self):
        """This algorithm's macro steps (:class:`~cosim.engine.algorithm.steps.Steps`,
        :func:`~cosim.engine.algorithm.steps.assemble`)."""

    def _arranged(self):
        """The macro steps, made once per system on first use (after the slaves are
        instantiated)."""
        if self._steps is None:
            self._steps = self._arrange()
        return self._steps

    def fast_step(self):
        """The callable ``step(n)`` the fixed-step time loop uses: the algorithm's one
        implementation, from ``t_n = start + n * h`` to ``t_{n+1}``."""
        return self._arranged().step

    def fast_step_at(self):
        """The callable ``step_at(t, h)`` the variable-step time loop uses: the same
        actions from ``t`` over ``h`` (s); only for an algorithm with :attr:`variable_step`."""
        step_at = self._arranged().step_at
        if step_at is None:
            raise TypeError(f"{self.name}: the macro step is fixed; step(n) only")
        return step_at

    def step(self, n: int) -> None:
        """Advance the whole system from ``t_n`` to ``t_{n+1}`` (calls :meth:`fast_step`'s function)."""
        self.fast_step()(n)

    def step_at(self, t: float, h: float) -> None:
        """Advance the whole system from ``t`` over ``h`` (s) (:meth:`fast_step_at`'s function)."""
        self.fast_step_at()(t, h)

    def close(self) -> None:
        """Free saved FMU states of the loop blocks and of the ``"passive"`` coupling."""
        for b in self.blocks:
            b.free_states()
        if self.passive is not None:
            self.passive.free_states()
