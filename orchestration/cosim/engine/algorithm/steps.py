"""The coupling rules of a macro step, written once as plain Python over precomputed plans.

Each master algorithm arranges the parts made here into one macro step per
system (:func:`~cosim.engine.algorithm.gauss_seidel.gauss_seidel_steps`,
:func:`~cosim.engine.algorithm.jacobi.jacobi_steps`; :func:`assemble`): a list of
actions ``act(n, t, h)`` run in order, and for a variable macro step
(:mod:`~cosim.engine.algorithm.ecco`) the same list as ``step_at(t, h)``. There
is no other implementation of them.

* A connection's value (:func:`transfer`): a copy passes ``Y[y]`` on as it
  is; any other connection is ``gain * (0.0 + Y[y1] + Y[y2] ...) + offset``,
  summed left to right (when ``gain == 1`` and ``offset == 0`` the product and
  the sum are left out: they would not change a bit, the sum starting at
  ``+0.0`` is never ``-0.0``); a coupling's corrections ``CS[i]`` are added to
  it after, in bond order. The same value writes an input and measures a loop
  block's residual (:func:`residual`).
* A unit's calls (:class:`UnitCalls`): its inputs from ``Y`` and
  ``fmi2SetReal``; ``fmi2DoStep`` over ``h`` or, for a unit of ``m`` base
  steps, over ``min(m, N - n) * h`` (the last step cut at ``stop``; the unit's
  ``end`` set to ``n + min(m, N - n)``); its publish: ``fmi2GetReal`` into
  ``Y``. A unit steps at the steps ``n`` with ``n % m == 0`` (:func:`when_due`);
  a slower unit's outputs are published when the base clock reaches the end of
  its step (:func:`when_ended`, used by Jacobi). A loop block's sweeps and the
  initial feed of each unit are made of the same parts (:func:`sweep`).

Two ways of making the same calls, chosen per unit: a Real-only FMU is called
through its untyped ctypes functions (:meth:`FMUSlave.raw_real_calls`, every
index, array, pointer and handle bound once, the same status checks and
:class:`~cosim.engine.errors.FMUError` as the slave's methods, and
``slave.time`` kept); any other slave (Integer or Boolean exchange, a test
double) through its ``set_inputs`` / ``do_step`` / ``get_outputs``.
"""

from __future__ import annotations

import ctypes
from typing import Callable, NamedTuple

from cosim.engine.structure.timegrid import end_time

__all__ = ["transfer", "residual", "UnitCalls", "when_due", "when_ended", "sweep", "Steps",
           "assemble"]


def _general(c) -> tuple:
    """``(u, ys, gain, offset, scaled)`` of a general connection ``(u, ys, gain, offset)``."""
    u, ys, g, o = c
    return u, tuple(ys), g, o, not (g == 1.0 and o == 0.0 and str(o) == "0.0")


def _value(Y, ys, g, o, scaled):
    s = 0.0
    for yi in ys:
        s = s + Y[yi]
    return g * s + o if scaled else s


def transfer(copies, general, Y, U, terms=None, CS=None) -> Callable[[], None]:
    """``feed()``: ``U[u] = <connection value>`` for every input of a unit (module docstring).

    ``copies`` and ``general`` are the unit's connections in the form of
    :attr:`cosim.engine.algorithm.bus.Bus.transfers`; ``terms`` (``{u: (i, ...)}``) adds the
    coupling's corrections ``CS[i]`` to an input's value, in order.
    """
    terms = terms or {}
    plain = tuple((u, y) for u, y in copies if u not in terms)
    corrected = tuple((u, y, tuple(terms[u])) for u, y in copies if u in terms)
    gen = tuple(_general(c) + (tuple(terms.get(c[0], ())),) for c in general)

    def feed():
        for u, y in plain:
            U[u] = Y[y]
        for u, y, cs in corrected:
            v = Y[y]
            for i in cs:
                v = v + CS[i]
            U[u] = v
        for u, ys, g, o, scaled, cs in gen:
            v = _value(Y, ys, g, o, scaled)
            for i in cs:
                v = v + CS[i]
            U[u] = v
    return feed


def residual(copies, general) -> Callable:
    """``residual(Y, U)``: the largest ``|v - U[u]| / max(1, |v|)`` over the given inputs,
    ``v`` the value their connections give from ``Y`` now (0.0 for none; NaN is skipped)."""
    plan = tuple((u, (y,), 1.0, 0.0, False) for u, y in copies) + tuple(_general(c) for c in general)

    def measure(Y, U):
        r = 0.0
        for u, ys, g, o, scaled in plan:
            v = _value(Y, ys, g, o, scaled)
            d = abs(v - U[u]) / max(1.0, abs(v))
            if d > r:
                r = d
        return r
    return measure


def _raw_calls(unit):
    """:meth:`FMUSlave.raw_real_calls` of the unit's slave, None for other slaves."""
    raw = getattr(unit.slave, "raw_real_calls", None)
    return raw() if raw is not None else None


class UnitCalls:
    """One unit's feed, step and publish, every call's arguments bound once.

    Parameters
    ----------
    unit : Unit
    Y, U : ctypes arrays
        The bus.
    clock : (tv, hv, hkv, N)
        The shared ``c_double`` of the step's start ``t`` (s), of its size ``h`` (s) and of a
        slower unit's step ``min(m, N - n) * h`` (s); ``N`` the number of base steps.
    corrected : bool
        Feed with the coupling's corrections of the unit's inputs (:attr:`Unit.terms`, over ``CS``).

    Attributes
    ----------
    feed : callable
        ``feed()``: the inputs from ``Y``, then ``fmi2SetReal``.
    step : callable
        ``step(n, t, h)``: ``fmi2DoStep`` from ``t`` (the raw call takes ``t`` from ``tv``
        and the size from ``hv``, or ``hkv`` for a unit of ``m`` base steps).
    publish : callable or None
        ``publish()``: ``fmi2GetReal`` into ``Y``; None when the unit has no output.
    """

    def __init__(self, unit, Y, U, clock, corrected: bool = True, CS=None):
        tv, hv, hkv, N = clock
        terms = getattr(unit, "terms", None) if corrected else None
        move = transfer(unit.copies, unit.general, Y, U, terms, CS)
        raw = _raw_calls(unit)
        slave, m = unit.slave, unit.m
        # the one-closure form of a raw unit at the base step (:meth:`_flat`)
        if raw is None or m != 1:
            self._flat_args = None
        else:
            terms = terms or {}
            plain = tuple((u, y) for u, y in unit.copies if u not in terms)
            sums = tuple((g[0], g[1]) for g in map(_general, unit.general)
                         if not g[4] and g[0] not in terms)       # 0.0 + Y[y1] + Y[y2] ...
            rest = (tuple(c for c in unit.copies if c[0] in terms),
                    tuple(c for c in unit.general if (c[0], tuple(c[1])) not in sums))
            self._flat_args = (plain, sums, transfer(*rest, Y, U, terms, CS) if any(rest) else None,
                               Y, U, raw, slave, tv, hv)
        if raw is None:
            set_inputs, do_step = unit.set_inputs, unit.do_step

            def feed():
                move()
                set_inputs()
            self.publish = unit.get_outputs
            take = do_step
        else:
            c, fset, n_in, vin, pin, fstep, noset, fget, n_out, vout, pout, fail = raw
            if n_in.value:
                def feed():
                    move()
                    st = fset(c, vin, n_in, pin)
                    if st > 1:
                        raise fail("fmi2SetReal", st, slave.time)
            else:
                feed = move
            self.publish = None
            if n_out.value:
                def publish():
                    st = fget(c, vout, n_out, pout)
                    if st > 1:
                        raise fail("fmi2GetReal", st, slave.time)
                self.publish = publish
            size = hv if m == 1 else hkv

            def take(t, hk):      # a refused step: step_refused raises, or notes a completed stop
                st = fstep(c, tv, size, noset)
                if st > 1:
                    slave.step_refused(st, t, hk)
                slave.time = t + hk
        self.feed = feed
        if m == 1:
            self.step = lambda n, t, h: take(t, h)
        else:
            def step(n, t, h):
                kk = N - n
                if kk > m:
                    kk = m
                hk = kk * h
                hkv.value = hk
                take(t, hk)
                unit.end = n + kk
            self.step = step

    def _flat(self, publishing: bool) -> Callable:
        """``act(n, t, h)`` of a raw unit at the base step: feed, step and (``publishing``)
        publish in one function, the calls of :attr:`feed`, :attr:`step`, :attr:`publish`."""
        plain, sums, rest, Y, U, raw, slave, tv, hv = self._flat_args
        c, fset, n_in, vin, pin, fstep, noset, fget, n_out, vout, pout, fail = raw
        setting, getting = bool(n_in.value), publishing and bool(n_out.value)

        def act(n, t, h):
            for u, y in plain:
                U[u] = Y[y]
            for u, ys in sums:
                v = 0.0
                for y in ys:
                    v = v + Y[y]
                U[u] = v
            if rest is not None:      # corrected or scaled connections
                rest()
            if setting:
                st = fset(c, vin, n_in, pin)
                if st > 1:
                    raise fail("fmi2SetReal", st, slave.time)
            st = fstep(c, tv, hv, noset)
            if st > 1:      # a refused step: step_refused raises, or notes a completed stop
                slave.step_refused(st, t, h)
            slave.time = t + h
            if getting:
                st = fget(c, vout, n_out, pout)
                if st > 1:
                    raise fail("fmi2GetReal", st, slave.time)
        return act

    def feed_step(self) -> Callable:
        """``act(n, t, h)``: feed, step."""
        if self._flat_args is not None:
            return self._flat(False)
        feed, step = self.feed, self.step

        def act(n, t, h):
            feed()
            step(n, t, h)
        return act

    def feed_step_publish(self) -> Callable:
        """``act(n, t, h)``: feed, step, publish."""
        feed, step, publish = self.feed, self.step, self.publish
        if self._flat_args is not None:
            return self._flat(True)
        if publish is None:
            return self.feed_step()

        def act(n, t, h):
            feed()
            step(n, t, h)
            publish()
        return act

    def feed_publish(self) -> Callable:
        """``act(n, t, h)``: feed, publish (no step)."""
        feed, publish = self.feed, self.publish

        def act(n, t, h):
            feed()
            if publish is not None:
                publish()
        return act

    def publish_act(self) -> Callable | None:
        """``act(n, t, h)``: publish; None when there is nothing to publish."""
        publish = self.publish
        return None if publish is None else (lambda n, t, h: publish())


def when_due(unit, act):
    """``act`` run at the steps ``n`` where a unit of ``m`` base steps steps (``n % m == 0``)."""
    m = unit.m
    if m == 1 or act is None:
        return act

    def due(n, t, h):
        if n % m == 0:
            act(n, t, h)
    return due


def when_ended(unit, act):
    """``act`` run when the unit's step ends at ``t_{n+1}`` (every step for ``m == 1``)."""
    if unit.m == 1 or act is None:
        return act

    def ended(n, t, h):
        if unit.end == n + 1:
            act(n, t, h)
    return ended


def solve_act(block, Y, U):
    """A loop block's fixed-point iteration over the macro step (:meth:`LoopBlock.solve`)."""
    solve = block.solve
    return lambda n, t, h: solve(Y, U, t, h)


def sweep(units, jacobi: bool, stepping: bool, Y, U) -> Callable:
    """``sweep(t, h)``: one sweep of a loop block's units (all of one base step).

    ``stepping``: each unit is fed and stepped over ``h`` from ``t`` and
    publishes right after its step, or (``jacobi``) all publish after the
    last step; otherwise (initialisation) each is fed and publishes, no step.
    """
    tv, hv = ctypes.c_double(), ctypes.c_double()
    calls = [UnitCalls(u, Y, U, (tv, hv, None, None)) for u in units]
    if not stepping:
        acts = [c.feed_publish() for c in calls]
    elif jacobi:
        acts = [c.feed_step() for c in calls] + [a for a in (c.publish_act() for c in calls) if a]
    else:
        acts = [c.feed_step_publish() for c in calls]
    acts = tuple(acts)

    def run(t, h):
        if stepping:
            tv.value = t
            hv.value = h
        for act in acts:
            act(0, t, h)
    return run


class Steps(NamedTuple):
    """The macro steps of one system (:func:`assemble`), made from one list of actions.

    Attributes
    ----------
    step : callable
        ``step(n)``: the fixed step from ``t_n = start + n * h`` to ``t_{n+1}`` (``h``
        ``experiment.step``, s).
    step_at : callable or None
        ``step_at(t, h)``: the same actions from ``t`` over ``h`` (s), for a variable macro
        step (:mod:`cosim.engine.algorithm.ecco`); None unless asked for.
    """
    step: Callable[[int], None]
    step_at: Callable[[float, float], None] | None


class Clock:
    """The shared ``c_double`` values the raw calls of one system's step read.

    ``tv``: the step's start (s); ``hv``: its size (s); ``hkv``: a slower unit's step (s);
    ``N``: the number of base steps.
    """

    def __init__(self, n_steps: int):
        self.tv, self.hv, self.hkv = ctypes.c_double(), ctypes.c_double(), ctypes.c_double()
        self.N = n_steps

    def values(self) -> tuple:
        return self.tv, self.hv, self.hkv, self.N


def assemble(alg, clock: Clock, body: list, coupling=None) -> Steps:
    """``step(n)`` running the actions ``body`` (each ``act(n, t, h)``, None entries left out)
    from ``t_n`` over ``h``; ``coupling``'s ``pre(n, t, h)`` before and ``post(n, t, h)`` after
    them (:class:`cosim.engine.algorithm.coupling.Correction`); a coupling that redoes the step
    gets ``body`` alone as ``redo(n)`` (:meth:`~cosim.engine.algorithm.coupling.PassiveControl.redo`).

    With ``experiment.step_to_grid`` the step from ``t_n`` is ``t_(n+1) - t_n`` (both from
    ``n``; fmpy's ``simulate_fmu`` steps so) instead of ``experiment.step``: the two differ in
    the last bit at some ``n``; the last step ends at
    :func:`~cosim.engine.structure.timegrid.end_time` (``stop`` when it is off the grid).

    For an algorithm of variable step (``alg.variable_step``) the same actions also make
    ``step_at(t, h)``, ``t`` and ``h`` (s) its arguments. Only for actions that do not depend
    on ``n``: every unit at the base step and no coupling that redoes the step (else
    ``ValueError``).
    """
    redo = coupling is not None and coupling.redoes
    variable = alg.variable_step
    if variable and (redo or any(u.m != 1 for u in alg.units.values())):
        raise ValueError(f"{alg.name}: a variable macro step needs every component at the base "
                         f"step and a coupling that does not redo the step")
    acts = tuple(a for a in body if a is not None)
    if coupling is not None:
        full = (coupling.pre, *acts, coupling.post)
    else:
        full = acts
    start, h0, N = alg.start, alg.h, alg.n_steps
    tv, hv = clock.tv, clock.hv
    grid = getattr(alg.system.experiment, "step_to_grid", False)
    t_end = end_time(alg.system.experiment, N) if grid else None

    def make(run):
        if grid:          # h_n = t_(n+1) - t_n
            def step(n):
                t = start + n * h0
                tv.value = t
                h = (start + (n + 1) * h0 if n + 1 < N else t_end) - t
                hv.value = h
                for act in run:
                    act(n, t, h)
        else:
            def step(n):
                t = start + n * h0
                tv.value = t
                hv.value = h0
                for act in run:
                    act(n, t, h0)
        return step

    if redo:
        coupling.redo_step = make(acts)
    step_at = None
    if variable:
        def step_at(t, h):
            tv.value = t
            hv.value = h
            for act in full:
                act(0, t, h)
    return Steps(make(full), step_at)
