"""The energy books: every bond's energy and every passivity check, one definition each.

The books see the signal bus (:class:`cosim.engine.algorithm.bus.Bus`) at every
communication point ``t_n = start + n*h`` -- once after initialisation
(``n = 0``) and after every macro step; they never call an FMU.

Energy rule
-----------
Port power is ``P = effort * flow`` (W) from the *exchanged* signals, the
values on the bus at the communication point. Over a macro step both are
held at their values at the start of the step (zero-order hold, as the
slaves see their inputs), so the energy (J) is the left Riemann sum

    E(t_n) = sum_{k < n} effort(t_k) * flow(t_k) * h .

Under a variable macro step (``ecco``) ``h`` is each step's own length
``t_{k+1} - t_k``, and the books observe every macro step, not only the
output times.

Bond residual
-------------
(Sadjina et al. 2017, "Energy conservation and power bonds in
co-simulations"): each side of a bond integrates its own port energy from its
own continuous signals and the other side's held output; the two disagree by
the energy the coupling itself created or destroyed,
``residual = dE_flow_side - dE_effort_side`` (J), where ``dE`` is the change
of the side's energy output since ``t_0``. With one side's energy output
only, that side is compared with the bond energy ``E``: ``dE_flow - E`` or
``E - dE_effort``. For a zero-order-hold coupling the residual is first order in ``h``.

Passivity (eq. 11)
------------------
A port set is passive when ``E(t) + e0 >= 0`` for all ``t``, with
``E(t) = int sum_ports sign * effort * flow dt`` by the energy rule;
``margin(t) = E(t) + e0`` (J), its minimum over the communication points and
the time of that minimum are tracked.

Coupling correction
-------------------
With an energy-aware coupling (``experiment.coupling`` other than ``"plain"``,
:mod:`cosim.engine.algorithm.coupling`) the books get one more
recorded value per bond, ``D`` (J): the energy the coupling's correction
removed from the bond since ``t_0`` (positive: dissipated by the damper;
negative: injected). The coupling writes it. The ``residual`` column is then
the energy the corrected coupling created and ``residual_before = residual +
D`` the residual without the correction. When the corrected input belongs to
a side whose energy output the residual uses, that output has seen the
correction: ``residual`` is the expression above and ``residual_before`` adds
``D``; otherwise (the residual uses the bond energy ``E`` for that side) the
expression above is ``residual_before`` and ``residual`` subtracts ``D``.
``D`` values the held correction by the energy rule above (its value times the
corrected side's output at ``t_n``, times ``h``), like every exchanged signal.
The correction's true energy over a step is its value times the integral of
that output over the step, which the left sum misses where the output changes
within the step; so the books also keep ``D_min`` and ``D_max`` (J): per step
the smaller and the larger of the left value and the right one (the
correction times the output at ``t_{n+1}``, times ``h``), summed since
``t_0``. ``D_min <= D <= D_max``; for an output monotone within each step the
true correction energy lies in ``[D_min, D_max]`` (docs/passivity.md).

Non-finite numbers
------------------
Every value on the bus is finite (:mod:`cosim.engine.observer.finite`), but their products
need not be (``1e200 * 1e200``). Each observation adds every energy, power and margin (and
correction energy) into one sum; a non-finite sum records, per bond and per check, the first
time it went non-finite and what did it (:attr:`EnergyBooks.non_finite`), and a non-finite
margin is never taken as the minimum (docs/passivity.md, "Non-finite numbers").

One source each
---------------
The per-step laws (the two Riemann sums, the powers, the margin and its
minimum) are written once, in :meth:`EnergyBooks.start`'s ``observe(n, t)``, a loop
over the bonds' and checks' index plans. The side-energy changes and the residual are
the column expressions of :func:`bond_columns`: ``energy.csv``'s formatter
evaluates them (:mod:`cosim.engine.observer._csvformat`), and so does
:meth:`EnergyBooks.bonds_summary`, with the same compiled plan.
"""

from __future__ import annotations

import math
from array import array
from typing import Sequence

from cosim.engine.observer._csvformat import column, compile_plan
from cosim.engine.structure.system import Bond, PassivitySpec

__all__ = ["EnergyBooks", "bond_columns"]

NAN = ["nan"]

#: A corrected bond's last four columns (``energy.csv``: ``BOND.<key>``; ``summary.json``'s ``bonds``).
CORRECTION_KEYS = ("residual_before", "correction_energy", "correction_energy_min",
                   "correction_energy_max")


def bond_columns(energy: list, effort_side: tuple | None, flow_side: tuple | None) -> list:
    """A bond's four ``energy.csv`` columns as column-plan expressions (:mod:`._csvformat`).

    Parameters
    ----------
    energy : plan expression
        The bond energy ``E`` (J).
    effort_side, flow_side : (now, at_t0) plan expressions, or None
        A side's energy output now and at ``t_0`` (J); None: that side has none.

    Returns
    -------
    list
        ``[E, dE_effort, dE_flow, residual]`` (module docstring; ``nan`` where undefined).
    """
    d_effort = ["-", *effort_side] if effort_side else NAN
    d_flow = ["-", *flow_side] if flow_side else NAN
    if effort_side and flow_side:
        residual = ["-", d_flow, d_effort]
    elif flow_side:
        residual = ["-", d_flow, energy]
    elif effort_side:
        residual = ["-", energy, d_effort]
    else:
        residual = NAN
    return [energy, d_effort, d_flow, residual]


class EnergyBooks:
    """Bond energies and passivity checks on one bus, stepped by one call per observation.

    Parameters
    ----------
    bus : Bus
        ``Y`` and ``y_slot`` are used; every variable named must have a slot.
    bonds : sequence of Bond
        With ``effort_energy`` / ``flow_energy`` resolved (None: that side has none).
    passivity : sequence of PassivitySpec
    e0 : sequence of float
        Each check's initial-energy constant (J), already evaluated.
    h : float
        Base step (s).
    atol : float
        A check passes when ``min_margin >= -atol`` (J), to forgive round-off.
    corrected : sequence of bool, optional
        Per bond, whether its measured residual sees the coupling's correction
        (module docstring); given: each bond's correction energy ``D`` and its bounds
        ``D_min``, ``D_max`` are recorded.
    variable_step : bool
        The macro step varies (``experiment.algorithm`` ``"ecco"``): the sums use the
        step just made, set by :meth:`set_step` before each observation, instead of ``h``.

    Attributes
    ----------
    W : array of float
        The recorded state, updated at every observation: the bond energies
        (J, from :attr:`i_energy`), the side-energy outputs present at ``t_0``
        (J, from :attr:`i_e0`, in bond order, effort side first), each check's
        ``E`` and ``margin`` (J, from :attr:`i_pas`), with ``corrected`` each bond's
        correction energy ``D`` (J, from :attr:`i_corr`), its ``D_min`` (from
        :attr:`i_corr_min`) and its ``D_max`` (from :attr:`i_corr_max`); :attr:`n_recorded`
        values.
    """

    def __init__(self, bus, bonds: Sequence[Bond], passivity: Sequence[PassivitySpec] = (),
                 e0: Sequence[float] = (), h: float = 1.0, atol: float = 1e-9,
                 corrected: Sequence[bool] | None = None, variable_step: bool = False):
        self.bonds, self.passivity = tuple(bonds), tuple(passivity)
        self.e0 = tuple(float(x) for x in e0)
        if len(self.e0) != len(self.passivity):
            raise ValueError(f"EnergyBooks: {len(self.passivity)} passivity checks, "
                             f"{len(self.e0)} e0 values")
        self.h, self.atol = float(h), float(atol)
        self.variable_step = bool(variable_step)
        self._Y = bus.Y
        slot = bus.y_slot
        self._ef = tuple((slot[b.effort], slot[b.flow]) for b in self.bonds)
        self._side = tuple((slot[b.effort_energy] if b.effort_energy else None,
                            slot[b.flow_energy] if b.flow_energy else None) for b in self.bonds)
        self._ports = tuple(tuple((slot[p.effort], slot[p.flow], float(p.sign)) for p in spec.ports)
                            for spec in self.passivity)
        self._slot = slot
        #: ``("bond", k)`` / ``("check", j)`` -> ``{"time", "bond", "variable", "text"}``: the first
        #: time (s) that bond's or check's energy, power or margin was not finite.
        self.non_finite: dict = {}
        self._present = [(k, side) for k, pair in enumerate(self._side)
                         for side, s in enumerate(pair) if s is not None]
        nb, npr = len(self.bonds), len(self._present)
        self.i_energy = 0                        # W[k]: bond k's energy (J)
        self.i_e0 = nb                           # W[nb + i]: present side output i at t_0 (J)
        self.i_pas = nb + npr                    # W[i_pas + 2j], +1: check j's E, margin (J)
        self.i_corr = nb + npr + 2 * len(self.passivity)   # W[i_corr + k]: bond k's D (J)
        self.seen = None if corrected is None else tuple(bool(x) for x in corrected)
        self.corrected = self.seen is not None
        if self.corrected and len(self.seen) != nb:
            raise ValueError(f"EnergyBooks: {nb} bonds, {len(self.seen)} correction flags")
        self.i_corr_min = self.i_corr + nb     # W[i_corr_min + k]: bond k's D_min (J)
        self.i_corr_max = self.i_corr + 2 * nb  # W[i_corr_max + k]: bond k's D_max (J)
        self.n_recorded = self.i_corr + (3 * nb if self.corrected else 0)
        self.W = array("d", bytes(8 * self.n_recorded))
        self._C = None
        self._hb = [self.h]
        self._summary_plan = None

    # -- the laws
    def _guard_w(self) -> tuple:
        """The ``W`` indices the non-finite guard sums after every bond's energy and power and
        every check's energy and power (:meth:`start`'s ``observe``): every margin, then (with
        a correction) every correction energy."""
        return tuple(self.i_pas + 2 * j + 1 for j in range(len(self.passivity))) + (
            tuple(range(self.i_corr, self.n_recorded)) if self.corrected else ())

    def _non_finite_at(self, t: float) -> None:
        """Record, for each bond and check not recorded yet, the first time (s) its energy,
        power or margin is not finite, and what made it so (:attr:`non_finite`)."""
        cells = self._cells()
        nb, Y = len(self.bonds), self._Y
        for k, b in enumerate(self.bonds):
            if ("bond", k) in self.non_finite:
                continue
            e, f = Y[self._ef[k][0]], Y[self._ef[k][1]]
            extra = ([self.W[i + k] for i in (self.i_corr, self.i_corr_min, self.i_corr_max)]
                     if self.corrected else [])
            if not all(math.isfinite(x) for x in (cells[k], cells[nb + k], *extra)):
                self.non_finite[("bond", k)] = {
                    "time": t, "bond": b.name, "variable": f"{b.effort} x {b.flow}",
                    "text": (f"bond {b.name!r}: power {b.effort} x {b.flow} = {e!r} x {f!r} or its "
                             f"energy is not finite at t = {t:.6g} s")}
        base = 2 * nb
        for j, spec in enumerate(self.passivity):
            if ("check", j) in self.non_finite:
                continue
            energy, power = cells[base + 4 * j], cells[base + 4 * j + 1]
            if math.isfinite(energy) and math.isfinite(power) and math.isfinite(energy + self.e0[j]):
                continue
            port = next((p for p in spec.ports
                         if not math.isfinite(Y[self._slot[p.effort]] * Y[self._slot[p.flow]])),
                        None) or spec.ports[0]
            e, f = Y[self._slot[port.effort]], Y[self._slot[port.flow]]
            self.non_finite[("check", j)] = {
                "time": t, "bond": None, "variable": f"{port.effort} x {port.flow}",
                "text": (f"passivity {spec.name!r}: port power {port.effort} x {port.flow} = {e!r} "
                         f"x {f!r} or the port energy is not finite at t = {t:.6g} s")}

    def non_finite_of(self, j: int, bonds: Sequence[int] = ()) -> dict | None:
        """The earliest non-finite record (:attr:`non_finite`) of check ``j`` or of one of
        ``bonds`` (indices into the books' bonds), else None; a bond's before the check's at the
        same time (the cause before its effect)."""
        found = [self.non_finite[key] for key in [*(("bond", k) for k in bonds), ("check", j)]
                 if key in self.non_finite]
        return min(found, key=lambda r: r["time"]) if found else None

    def _initial(self) -> tuple:
        """The cells before ``t_0``: energies and powers 0, minimum margins inf, times nan."""
        nb = len(self.bonds)
        return (0.0,) * (2 * nb) + (0.0, 0.0, math.inf, math.nan) * len(self.passivity)

    def start(self, t0: float):
        """Observe ``t_0`` (s); returns ``observe(n, t)``, the observation at ``t_n``, ``n >= 1``.

        The books start anew: energies 0, side outputs at ``t_0`` taken from the bus.

        Per bond ``k`` (module docstring) ``E_k += P_k h`` with the power of the last
        observation, then ``P_k = e f`` now; per check ``j`` the same with the port power
        ``PP_j = 0.0 + sum s_i e_i f_i`` (ports in order), the margin ``m = PE_j + e0_j`` and
        its minimum (a non-finite margin is never the minimum). The state lives in one list
        of cells (:meth:`_initial`'s layout), the recorded part is stored into :attr:`W`.
        """
        Y, W = self._Y, self.W
        for i in range(len(W)):
            W[i] = 0.0
        self.non_finite = {}
        C = self._C = list(self._initial())
        nb = len(self.bonds)
        hb = self._hb = [self.h]
        bonds = tuple((k, nb + k, e, f, self.i_energy + k) for k, (e, f) in enumerate(self._ef))
        checks = tuple((2 * nb + 4 * j, self.i_pas + 2 * j, ports, self.e0[j])
                       for j, ports in enumerate(self._ports))
        sides = tuple((self.i_e0 + i, self._side[k][side]) for i, (k, side) in enumerate(self._present))
        g_w = self._guard_w()
        non_finite = self._non_finite_at

        def observe(n, t, first=False):
            # s: the non-finite guard's sum, in the order of the cells and then _guard_w; 0.0 + x is x but for the
            # sign of a zero, which changes no sum's finiteness
            s = 0.0
            h = hb[0]
            for k, p, e, f, iE in bonds:
                if not first:
                    E = C[k] = C[k] + C[p] * h
                    W[iE] = E
                P = C[p] = Y[e] * Y[f]
                s = s + C[k] + P
            for c, iE, ports, e0 in checks:
                if not first:
                    PE = C[c] = C[c] + C[c + 1] * h
                    W[iE] = PE
                pp = 0.0
                for e, f, sg in ports:
                    pp = pp + sg * Y[e] * Y[f]
                C[c + 1] = pp
                s = s + C[c] + pp
                m = C[c] + e0
                W[iE + 1] = m
                if m < C[c + 2] and m - m == 0.0:
                    C[c + 2] = m
                    C[c + 3] = t
            for i in g_w:
                s = s + W[i]
            if s - s != 0.0:
                non_finite(t)

        for i, y in sides:                       # side outputs at t_0
            W[i] = Y[y]
        observe(0, t0, True)
        return observe

    def set_step(self, h: float) -> None:
        """The step (s) the next observation closes (books made with ``variable_step``)."""
        self._hb[0] = h

    def _cells(self) -> tuple:
        return tuple(self._C) if self._C is not None else self._initial()

    # -- the columns
    def columns(self) -> list[str]:
        """``energy.csv`` column names after ``time``: per bond ``energy``, ``effort_energy``,
        ``flow_energy``, ``residual``; per check ``E``, ``margin``; with a corrected coupling
        per bond ``residual_before``, ``correction_energy``, ``correction_energy_min``,
        ``correction_energy_max`` (all J)."""
        cols = []
        for b in self.bonds:
            cols += [f"{b.name}.energy", f"{b.name}.effort_energy", f"{b.name}.flow_energy",
                     f"{b.name}.residual"]
        for p in self.passivity:
            cols += [f"{p.name}.E", f"{p.name}.margin"]
        if self.corrected:
            for b in self.bonds:
                cols += [f"{b.name}.{key}" for key in CORRECTION_KEYS]
        return cols

    def energy_plan(self, y_base: int, w_base: int) -> list:
        """Column plan (:mod:`cosim.engine.observer._csvformat`) of :meth:`columns` over a
        raw row holding ``Y`` at ``y_base`` and :attr:`W` at ``w_base``."""
        plan = []
        for k in range(len(self.bonds)):
            plan += self._bond_plan(k, y_base, w_base)
        for j in range(len(self.passivity)):
            plan += [["v", w_base + self.i_pas + 2 * j], ["v", w_base + self.i_pas + 2 * j + 1]]
        if self.corrected:
            for k in range(len(self.bonds)):
                plan += [self._residual_before(k, y_base, w_base)] + [
                    ["v", w_base + i + k] for i in (self.i_corr, self.i_corr_min, self.i_corr_max)]
        return plan

    def _residual_before(self, k: int, y_base: int, w_base: int) -> list:
        measured = bond_columns(*self._bond_args(k, y_base, w_base))[3]
        return ["+", measured, ["v", w_base + self.i_corr + k]] if self.seen[k] else measured

    def _bond_args(self, k: int, y_base: int, w_base: int) -> tuple:
        where = {(i, side): j for j, (i, side) in enumerate(self._present)}
        sides = [None if s is None else (["v", y_base + s], ["v", w_base + self.i_e0 + where[k, j]])
                 for j, s in enumerate(self._side[k])]
        return (["v", w_base + self.i_energy + k], *sides)

    def _bond_plan(self, k: int, y_base: int, w_base: int) -> list:
        """Bond ``k``'s :func:`bond_columns` over a raw row (``Y`` at ``y_base``, ``W`` at
        ``w_base``); with an unseen correction the residual subtracts ``D`` (module docstring)."""
        cols = bond_columns(*self._bond_args(k, y_base, w_base))
        if self.corrected and not self.seen[k] and cols[3] != NAN:
            cols[3] = ["-", cols[3], ["v", w_base + self.i_corr + k]]
        return cols

    def residual_function(self, k: int, W=None):
        """``residual()``: bond ``k``'s residual (J) now, read from the bus and the books' state
        ``W`` (default :attr:`W`), the ``residual`` column's own operations
        (:func:`cosim.engine.observer._csvformat.column`); None when the bond has no side
        energy output (the residual is undefined)."""
        if self._side[k] == (None, None):
            return None
        Y, ny = self._Y, len(self._Y)
        W = self.W if W is None else W

        def at(i):
            if i < ny:
                return lambda r: Y[i]
            return lambda r: W[i - ny]
        value = column(self._bond_plan(k, 0, ny)[3], at)
        return lambda: value(None)

    # -- the numbers
    def bonds_summary(self) -> dict:
        """``{bond: {"energy", "residual", "effort_energy", "flow_energy", "effort", "flow",
        "effort_energy_variable", "flow_energy_variable"}}`` (with a corrected coupling also
        the :data:`CORRECTION_KEYS`), energies in J (None where a side has no energy output),
        as :meth:`energy_plan` gives them from the bus now."""
        if self._summary_plan is None:
            self._summary_plan = compile_plan(self.energy_plan(1, 1 + len(self._Y)))
        values = self._summary_plan([0.0, *self._Y, *self.W])
        res = {}
        tail = 4 * len(self.bonds) + 2 * len(self.passivity)
        for k, b in enumerate(self.bonds):
            energy, d_effort, d_flow, residual = values[4 * k:4 * k + 4]
            a, f = self._side[k]
            extra = (dict(zip(CORRECTION_KEYS, values[tail + 4 * k:tail + 4 * k + 4]))
                     if self.corrected else {})
            res[b.name] = {"energy": energy,
                           "residual": None if a is None and f is None else residual,
                           "effort_energy": None if a is None else d_effort,
                           "flow_energy": None if f is None else d_flow,
                           "effort": str(b.effort), "flow": str(b.flow),
                           "effort_energy_variable": str(b.effort_energy) if b.effort_energy else None,
                           "flow_energy_variable": str(b.flow_energy) if b.flow_energy else None,
                           **extra}
        return res

    def passivity_summary(self) -> dict:
        """``{check: {"passed", "min_margin", "t_min", "e0", "energy", "e0_expression"}}``:
        ``passed`` is ``min_margin >= -atol``; energies in J, ``t_min`` in s."""
        cells = self._cells()
        base = 2 * len(self.bonds)
        res = {}
        for j, spec in enumerate(self.passivity):
            energy, _, min_margin, t_min = cells[base + 4 * j:base + 4 * j + 4]
            res[spec.name] = {"passed": min_margin >= -self.atol, "min_margin": min_margin,
                              "t_min": t_min, "e0": self.e0[j], "energy": energy,
                              "e0_expression": spec.e0 if isinstance(spec.e0, str) else None}
        return res
