"""Energy-aware coupling at the power bonds: ``experiment.coupling``.

Every declared bond has an effort side ``A`` (its output ``e``, its input fed
from the flow ``f``) and a flow side ``B`` (output ``f``, input fed from
``e``). The energy books measure the energy the coupling itself created at
the bond since ``t_0``, the residual ``R`` (J, > 0: created;
:mod:`cosim.engine.observer.books`). A coupling other than ``"plain"`` adds a
correction ``C`` to one input of each bond, held over the macro step
``t_n -> t_{n+1}``:

* at the flow side (``sign = -1``): ``B``'s input fed from ``e`` gets ``+ C`` (an effort);
* at the effort side (``sign = +1``): ``A``'s input fed from ``f`` gets ``+ C`` (a flow).

The side is the flow side when it has an input fed from ``e``, else the
effort side. ``x`` is the corrected side's own port output (``f`` or ``e``).
The books value the correction like every exchanged signal, by the energy
rule (held values, left Riemann sum): the correction energy removed from the
bond in the step is ``sign * C * x_n * h`` (J), summed into ``D``; the smaller and the
larger of it and ``sign * C * x_{n+1} * h`` are summed into ``D_min`` and ``D_max``, the
bounds of the true correction energy the verdict uses (:func:`_booker`). A side with an
energy output sees the correction in its own books; for a side without one the
books subtract ``D`` from the measured residual. So, with ``s = -sign x_n h``,
a bond's residual at ``t_{n+1}`` is ``R = Rt + s C``, ``Rt`` what the step makes
of it otherwise.

``"passive"``
    Time-domain passivity observer and controller (Hannaford & Ryu, IEEE
    T-RA 18(1), 2002, eq. 8-11) made exact for a sampled co-simulation. The
    observer is the residual at the end of the step, ``R_{n+1}``; the
    controller a variable damper that acts only when the observer would be
    positive and then dissipates exactly the excess. The step is made with
    no damper (:class:`PassiveControl` saved every FMU state first); if a
    bond's ``R_{n+1} > 0`` the step is redone from the saved states with the
    damper efforts ``C`` that give ``R_{n+1} = -delta`` at that bond
    (``delta = 1e-6`` of the excess, at least 1e-15 J), found by Broyden's
    method on the redone steps (:meth:`PassiveControl.redo`). So at every
    bond and every step ``R <= 0``: the coupling never creates energy. Bonds
    corrected at one input share the one damper effort the step sees; it is
    split among them in proportion to the energy each must lose. Jacobi only
    (its sides step from ``t_n`` values, so a redo repeats the step exactly),
    and every FMU must get and set its state.
``"nepce"``
    Nearly energy-preserving coupling element (Benedikt, Watzenig & Hofer,
    2013): the energy error made so far is paid back over the next steps, of
    either sign, without redoing a step: ``C = sign * g * R_n x_n / ((x_n^2 + eps_n^2) h)``
    (``g`` = :data:`NEPCE_GAIN`, the share paid back per step: 1 on the zero-order hold;
    ``eps_n^2`` the recent mean square of ``x``, :data:`NEPCE_FLOW_SCALE`: the step pays back
    ``g x^2 / (x^2 + eps^2)`` of ``R_n``, none at ``x_n = 0``), bounded by ``|C| <= |y_n|``
    (``y`` the corrected input's source): it never more than cancels or doubles the coupled value.
``"passive-foh"``, ``"nepce-foh"``
    The same on an extrapolated hold: the corrected input is its source extrapolated to
    ``t_{n+1}``, plus the correction: ``"nepce-foh"`` linearly, ``y_n + (y_n - y_{n-1})``
    (``g = 0.25``); ``"passive-foh"`` by the slope-limited quadratic extrapolation
    (:func:`hold_increment`: first order at a jump or a turn of the source, up to second
    order where it is smooth); the extrapolation's term is part of ``C`` and of ``D`` (it is energy the
    master puts into the bond). It cuts the one-step delay of Jacobi coupling
    at the bonds (docs/coupling.md, measurements).

The corrections are objects of the algorithm's macro step (:func:`coupling_actions`:
``pre`` at ``t_n``, ``post`` at ``t_{n+1}``; the correction is one more term of an input's
connection value, :func:`cosim.engine.algorithm.steps.transfer`); ``"plain"`` adds nothing.

Every coupling but ``"plain"`` reports its transparency cost, the energy its correction took
against the energy through the corrected ports (:func:`transparency_cost`).

Refused (``ConfigurationError``): a topology with no bond at all (the coupling would act on
nothing; the message names the outputs exchanged both ways, :func:`candidate_bonds`), a bond with no side energy output (its
residual is undefined), a bond whose corrected side has no input fed from the
other side's output, a bond side that is not stepped at the base step or is a
member of an iterated algebraic loop; ``"passive"`` under an algorithm other
than Jacobi or with an FMU that cannot get and set its state; a ``-foh`` form with
``experiment.feedthrough`` ``"resolved"``.
"""

from __future__ import annotations

import ctypes
from array import array
from dataclasses import dataclass

from cosim.engine.errors import ConfigurationError, ConvergenceError

__all__ = ["COUPLINGS", "BondCorrection", "plan_corrections", "coupling_actions", "PassiveControl",
           "DamperError", "transparency_cost", "cost_text", "COST_LIMIT", "candidate_bonds"]

#: The names ``experiment.coupling`` accepts (the first is the default).
COUPLINGS = ("plain", "passive", "nepce", "passive-foh", "nepce-foh")


def method(name: str) -> tuple[str, bool]:
    """``(method, extrapolated)`` of a coupling name: ``"passive-foh"`` is ``("passive", True)``."""
    base, _, hold = name.partition("-")
    return base, hold == "foh"



@dataclass(frozen=True)
class BondCorrection:
    """Where and how one bond is corrected (module docstring).

    Attributes
    ----------
    k : int
        The bond's index in ``System.bonds`` (and the books).
    u : int
        ``U`` slot of the corrected input.
    x : int
        ``Y`` slot of the corrected side's own port output (``f`` at the flow side, ``e`` at the effort side).
    sign : float
        -1.0 at the flow side (an effort correction), +1.0 at the effort side (a flow correction).
    seen : bool
        The corrected side's energy output is part of the bond's residual (it sees the correction).
    y : int
        ``Y`` slot of the other side's port output (the source of the corrected input); ``|C|`` is
        at most its magnitude (``"nepce"``).
    e, f : int
        ``Y`` slots of the bond's effort and flow (the books' bond power ``e f``).
    """
    k: int
    u: int
    x: int
    sign: float
    seen: bool
    y: int
    e: int = -1
    f: int = -1


def _input_fed_by(bus, component: str, source) -> int | None:
    for target, sources in bus.sources.items():
        if target.component == component and source in sources:
            return bus.u_slot[target]
    return None


def _choose(bus, b):
    """``(u slot, x, sign, seen, y)`` of the corrected input: the flow side's, else the
    effort side's; None when no input fits."""
    flow = (_input_fed_by(bus, b.flow.component, b.effort), b.flow, -1.0, b.flow_energy is not None,
            b.effort)
    effort = (_input_fed_by(bus, b.effort.component, b.flow), b.effort, 1.0,
              b.effort_energy is not None, b.flow)
    for c in (flow, effort):
        if c[0] is not None:
            return c
    return None


def plan_corrections(system, bus, multiples, loop_members, slaves=None) -> list[BondCorrection]:
    """The corrections of ``system.experiment.coupling`` (empty for ``"plain"``).

    ``slaves`` (by component name): for ``"passive"`` every one must get and set its FMU
    state (the step is redone, module docstring).

    Raises
    ------
    ConfigurationError
        A bond this coupling cannot correct (module docstring), naming the bond and the fix.
    """
    name = system.experiment.coupling
    if name == "plain":
        return []
    if name not in COUPLINGS:
        raise ConfigurationError(f"experiment.coupling = {name!r} is unknown; use "
                                 f"{' or '.join(repr(c) for c in COUPLINGS)}")
    fix = "or use coupling 'plain'"
    if method(name)[1] and system.experiment.feedthrough == "resolved":
        raise ConfigurationError(
            f"coupling {name!r} extrapolates the bond inputs to cut the step of delay that held "
            f"feed-through outputs carry; with experiment.feedthrough 'resolved' they carry none "
            f"and the extrapolation over-predicts (docs/coupling.md); use coupling "
            f"{method(name)[0]!r} with feedthrough 'resolved', or --feedthrough held")
    if method(name)[0] == "passive" and system.experiment.algorithm != "jacobi":
        raise ConfigurationError(
            f"coupling {name!r} keeps the coupling's energy <= 0 at every step by redoing the "
            f"step with the damper that meets it, which is done for the Jacobi algorithm only "
            f"(experiment.algorithm is {system.experiment.algorithm!r}); use --algorithm jacobi "
            f"{fix}")
    if method(name)[0] == "passive":
        stateless = [c for c, sl in (slaves or {}).items() if not sl.can_get_set_state]
        if stateless:
            raise ConfigurationError(
                f"coupling {name!r} redoes a macro step from the saved FMU states, but "
                f"{', '.join(repr(c) for c in stateless)} cannot get and set its FMU state "
                f"(canGetAndSetFMUstate is false); use coupling 'nepce' {fix}")
    if not system.bonds:
        raise ConfigurationError(_no_bond(name, bus))
    plans = []
    for k, b in enumerate(system.bonds):
        where = f"bonds[{k}] ({b.name!r})"
        if b.flow_energy is None and b.effort_energy is None:
            raise ConfigurationError(
                f"{where}: coupling {name!r} needs the bond's residual, but neither side has an "
                f"energy output; declare effort_energy or flow_energy, {fix}")
        for comp in (b.effort.component, b.flow.component):
            if multiples[comp] != 1:
                raise ConfigurationError(
                    f"{where}: coupling {name!r} corrects bonds between components stepped at the "
                    f"base step only; {comp!r} steps every {multiples[comp]} base steps; give it the "
                    f"base step, {fix}")
            if comp in loop_members:
                raise ConfigurationError(
                    f"{where}: coupling {name!r} cannot correct a bond of the iterated algebraic loop "
                    f"of {comp!r}; set experiment.max_iterations to 0, {fix}")
        choice = _choose(bus, b)
        if choice is None:
            raise ConfigurationError(
                f"{where}: coupling {name!r} corrects an input of {b.flow.component!r} fed from "
                f"{b.effort} or of {b.effort.component!r} fed from {b.flow}, but no connection "
                f"feeds one; connect them, {fix}")
        u, x, sign, seen, y = choice
        plans.append(BondCorrection(k, u, bus.y_slot[x], sign, seen, bus.y_slot[y],
                                    bus.y_slot[b.effort], bus.y_slot[b.flow]))
    return plans


def candidate_bonds(bus) -> dict[tuple[str, str], tuple[list[str], list[str]]]:
    """Components that exchange outputs both ways, the candidates for a power bond.

    Returns ``{(a, b): (outputs of a feeding b, outputs of b feeding a)}`` (variable names, in
    connection order): a bond's effort is one of them, its flow one of the others."""
    feeds: dict[tuple[str, str], list[str]] = {}
    for target, sources in bus.sources.items():
        for src in sources:
            if src.component != target.component:
                out = feeds.setdefault((src.component, target.component), [])
                if str(src) not in out:
                    out.append(str(src))
    return {(a, b): (outs, feeds[(b, a)]) for (a, b), outs in feeds.items()
            if (b, a) in feeds and a < b}


def _no_bond(name: str, bus) -> str:
    """The refusal of a coupling with no bond to act on, naming what to declare."""
    pairs = candidate_bonds(bus)
    hint = ("; these components exchange outputs both ways, each pair a bond to declare with one "
            "output as effort and one of the other's as flow: "
            + "; ".join(f"{a} ({', '.join(x)}) <-> {b} ({', '.join(y)})"
                        for (a, b), (x, y) in pairs.items())
            if pairs else "; no two components here exchange outputs both ways")
    return (f"coupling {name!r} acts at the declared power bonds, but the topology declares none "
            f"(\"bonds\" is empty or absent), so it would run as 'plain'{hint}; declare them under "
            f"\"bonds\" with the sides' energy outputs (docs/topology.md, bonds), or use coupling "
            f"'plain'")


#: ``"passive"``: most redos of one macro step before the run fails (:class:`PassiveControl`).
MAX_REDOS = 100

#: ``"nepce"``: the share of the residual paid back per step, by hold (False: zero order, True:
#: first order, ``"nepce-foh"``). Measured in docs/coupling.md: the full payback of the original
#: element on the extrapolated input excites the bonds whose other side answers the corrected
#: side's output at once.
NEPCE_GAIN = {False: 1.0, True: 0.25}


#: ``"nepce"``: the payback's flow scale, ``eps^2 = NEPCE_FLOW_SCALE * <x^2>``, and the memory of
#: the mean square ``<x^2>`` (steps, an exponential average). The payback of a step is
#: ``g R x^2 / (x^2 + eps^2)`` of the residual ``R``: full while the flow is large against its
#: recent level, none as it goes to 0, where ``R / x`` would be unbounded (docs/coupling.md,
#: why nepce made the force worse).
NEPCE_FLOW_SCALE = 1.0
NEPCE_MEMORY = 100


def hold_increment(d: float, d_prev: float) -> float:
    """The limited quadratic extrapolation's increment over ``y_n`` (same unit as ``y``).

    The quadratic extrapolation to ``t_{n+1}`` is ``y_n + d + (d - d_prev)``, ``d = y_n - y_{n-1}``
    and ``d_prev = y_{n-1} - y_{n-2}``. Its curvature term ``q = d - d_prev`` is limited by the
    minmod rule of slope-limited (MUSCL) reconstruction: kept only where it has the slope's sign,
    and at most ``|d|``; so the increment lies between the linear one, ``d``, and ``2 d``. A jump
    or a turn of the source (friction switching, a velocity reversal) gives the linear
    extrapolation, not twice the jump.

    Used by ``"passive-foh"``; ``"nepce-foh"`` keeps the linear extrapolation, which this one
    made worse (docs/coupling.md, measurements).
    """
    q = d - d_prev
    if q * d <= 0.0:
        return d
    return d + (q if abs(q) < abs(d) else d)


class _Nepce:
    """``"nepce"``'s correction at ``t_n`` (:meth:`pre`) and its booking at ``t_{n+1}``
    (:meth:`post`), over the coupling's state ``CS`` (module docstring).

    Per bond ``j``: ``C = sign g R x / ((x^2 + eps^2) h)`` into ``CS[3j]`` (``foh``: plus the
    source's linear extrapolation), ``x_n`` into ``CS[3j+1]``, the source ``y_n`` into
    ``CS[3j+2]``; ``eps^2`` = :data:`NEPCE_FLOW_SCALE` times the exponential mean of ``x^2``
    (``XS[j]``, memory :data:`NEPCE_MEMORY` steps); ``GP[j]`` sums the port energy
    ``|e_n f_n| h`` for :func:`transparency_cost`.
    """
    redoes = False

    def __init__(self, plans, books, Y, CS, GP, foh: bool):
        self.XS = XS = array("d", bytes(8 * len(plans)))
        gain, eps2, lam = NEPCE_GAIN[foh], NEPCE_FLOW_SCALE, 1.0 / NEPCE_MEMORY
        rows = tuple((j, 3 * j, c.e, c.f, c.y, c.x, c.sign, books.residual_function(c.k))
                     for j, c in enumerate(plans))
        for j, c in enumerate(plans):
            CS[3 * j + 2] = Y[c.y]       # the source's value at t_0

        def pre(n, t, h):
            for j, i, e, f, iy, ix, sign, residual in rows:
                GP[j] += abs(Y[e] * Y[f]) * h
                y = Y[iy]
                xp = y - CS[i + 2] if foh else 0.0
                CS[i + 2] = y
                r = residual()
                x = Y[ix]
                CS[i + 1] = x
                XS[j] += lam * (x * x - XS[j])
                q = x * x + eps2 * XS[j]
                if q > 0.0:
                    c = sign * gain * r * x / (q * h)
                    b = abs(y)
                    if c > b:
                        c = b
                    elif c < -b:
                        c = -b
                    CS[i] = xp + c
                else:
                    CS[i] = xp
        book = _booker(plans, books, Y, CS)
        self.pre = pre
        self.post = lambda n, t, h: book(h)


def _booker(plans, books, Y, CS, base=None):
    """``book(h)`` at ``t_{n+1}``, after the step's outputs are on the bus: the correction
    energy of the step into the books (J, removed > 0).

    ``D`` grows by the energy rule's value ``dL = sign C_n x_n h`` (the held correction times
    the corrected side's output at ``t_n``); ``D_min`` and ``D_max`` by the smaller and the
    larger of ``dL`` and ``dR = sign C_n x_{n+1} h`` (``x_{n+1} = Y[c.x]`` now), the bounds of
    the step's true correction energy ``sign C_n int x dt`` when ``x`` is monotone within the
    step (module docstring of :mod:`cosim.engine.observer.books`).

    ``base``: the array of the three values per bond the step adds to (``D``, ``D_min``,
    ``D_max`` at ``t_n``, at ``3j``; default the books' own, so the book accumulates); a redone
    step adds to the values saved at ``t_n`` (:class:`PassiveControl`).
    """
    W = books.W
    rows = tuple((3 * j, c.x, c.sign, books.i_corr + c.k, books.i_corr_min + c.k,
                  books.i_corr_max + c.k) for j, c in enumerate(plans))

    def book(h):
        for i, x, sign, iD, iLo, iHi in rows:
            dL = sign * CS[i] * CS[i + 1] * h
            dR = sign * CS[i] * Y[x] * h
            if base is None:
                d, lo, hi = W[iD], W[iLo], W[iHi]
            else:
                d, lo, hi = base[i], base[i + 1], base[i + 2]
            W[iD] = d + dL
            if dL < dR:
                W[iLo] = lo + dL
                W[iHi] = hi + dR
            else:
                W[iLo] = lo + dR
                W[iHi] = hi + dL
    return book


class DamperError(ConvergenceError):
    """``"passive"``: no damper kept every bond's residual ``<= 0`` over a macro step.

    ``components`` are the bonds still positive, ``residual`` the largest residual (J).
    """

    def __init__(self, components, time: float, iterations: int, residual: float,
                 tolerance: float = 0.0):
        super().__init__(components, time, iterations, residual, tolerance)
        self.args = (f"coupling 'passive': bond {', '.join(self.components)}: no damper kept the "
                     f"coupling's energy <= 0 over the step at t = {time:.9g} s after {iterations} "
                     f"redos (residual {residual:.3g} J); reduce the step or use coupling 'nepce'",)

    def __str__(self) -> str:
        return self.args[0]

    def to_dict(self) -> dict:
        """JSON-ready description (``summary.json``'s ``error``)."""
        return {**super().to_dict(), "function": "passivity controller", "message": str(self)}


class PassiveControl:
    """``"passive"``: the exact time-domain passivity controller of a macro step (module docstring).

    At ``t_n`` (:meth:`save`) it saves every slave's FMU state, the bus and the books'
    correction energies, and sets every damper to 0. After the step (:meth:`check`) it
    evaluates each bond's residual at ``t_{n+1}`` exactly as the books will; if one is
    positive it restores the saved state and redoes the whole macro step with a damper
    chosen by a secant iteration so that every residual lands at ``-delta <= 0``
    (:meth:`redo`).

    Attributes
    ----------
    redone_steps : int
        Macro steps that were redone (the damper acted).
    redos : int
        Redone step evaluations in total.
    """

    redoes = True

    def __init__(self, alg, plans, books, CS, GP, extrapolate: bool = False):
        self.alg, self.plans, self.books = alg, plans, books
        self.extrapolate = extrapolate
        self.units = list(alg.units.values())
        self.slaves = [u.slave for u in self.units]
        for s in self.slaves:
            s.enable_rollback(True)
        self.states = [None] * len(self.slaves)
        self.times = [0.0] * len(self.slaves)
        self.ends = [0] * len(self.units)
        self.Y, self.W, self.CS = alg.bus.Y, books.W, CS
        self.Y0 = (ctypes.c_double * len(self.Y))()
        self._nbytes = ctypes.sizeof(self.Y0)
        self.WN = array("d", self.W)
        self.D0 = array("d", bytes(8 * 3 * len(plans)))    # D, D_min, D_max at t_n, per plan
        self.P = [0.0] * len(plans)
        self.gross = GP                         # sum |e_n f_n| h per plan (J, transparency_cost)
        self.h = alg.h
        self.redone_steps = 0
        self.redos = 0
        self.X = [0.0] * len(plans)
        self.prev = [alg.bus.Y[c.y] for c in plans]
        self.diff = [0.0] * len(plans)          # y_{n-1} - y_{n-2} (hold_increment)
        keys: dict = {}
        for j, c in enumerate(plans):
            keys.setdefault((c.u, c.x, c.sign), []).append(j)
        self.groups = list(keys.values())
        self._bond_residuals = tuple(books.residual_function(c.k, self.WN) for c in plans)
        self._book_redo = _booker(plans, books, self.Y, CS, self.D0)
        self._book = _booker(plans, books, self.Y, CS)
        #: ``redo_step(n)``: the macro step without this coupling (set by
        #: :func:`cosim.engine.algorithm.steps.assemble`), what :meth:`redo` repeats.
        self.redo_step = None

    def pre(self, n: int, t: float, h: float) -> None:
        """At ``t_n``: :meth:`save`."""
        self.save()

    def post(self, n: int, t: float, h: float) -> None:
        """At ``t_{n+1}``: the step's correction energy into the books, then :meth:`check`."""
        self._book(h)
        self.check(n)

    def save(self) -> None:
        """At ``t_n``: save what a redo restores; the dampers off; ``x_n`` and the bond powers."""
        Y, CS, W = self.Y, self.CS, self.W
        ctypes.memmove(self.Y0, Y, self._nbytes)
        for j, s in enumerate(self.slaves):
            self.states[j] = s.get_state(self.states[j])
            self.times[j] = s.time
        for j, u in enumerate(self.units):
            self.ends[j] = u.end
        books = self.books
        X, prev, D0 = self.X, self.prev, self.D0
        for j, c in enumerate(self.plans):
            y = Y[c.y]
            d = y - prev[j]
            X[j] = hold_increment(d, self.diff[j]) if self.extrapolate else 0.0
            self.diff[j] = d
            prev[j] = y
            CS[3 * j] = X[j]
            CS[3 * j + 1] = Y[c.x]
            D0[3 * j] = W[books.i_corr + c.k]
            D0[3 * j + 1] = W[books.i_corr_min + c.k]
            D0[3 * j + 2] = W[books.i_corr_max + c.k]
            self.P[j] = Y[c.e] * Y[c.f]
            self.gross[j] += abs(self.P[j]) * self.h

    def residuals(self) -> tuple:
        """Every bond's residual (J) at ``t_{n+1}`` as the books will record it: the bond
        energy advanced by the books' own law (``E + e_n f_n h``)."""
        WN, W = self.WN, self.W
        WN[:] = W
        ie = self.books.i_energy
        for j, c in enumerate(self.plans):
            WN[ie + c.k] = W[ie + c.k] + self.P[j] * self.h
        return tuple(f() for f in self._bond_residuals)

    def check(self, n: int) -> None:
        """After the step: redo it (:meth:`redo`) when a bond's residual would be positive."""
        r = self.residuals()
        for v in r:
            if v > 0.0:
                self.redo(n, r)
                return

    def _restore(self) -> None:
        ctypes.memmove(self.Y, self.Y0, self._nbytes)
        for j, s in enumerate(self.slaves):
            s.set_state(self.states[j])
            s.time = self.times[j]
        for j, u in enumerate(self.units):
            u.end = self.ends[j]

    def redo(self, n: int, r: tuple) -> None:
        """Redo macro step ``n`` until every residual is ``<= 0`` (module docstring).

        Bonds corrected at the same input with the same ``x`` form a group: the step
        sees only the group's total damper effort ``S``. Each bond's residual splits
        exactly into ``R_j = Rt_j(S) + s_j C_j`` with ``s_j = -sign_j x_n h`` (the
        books' share of the bond's own damper effort ``C_j``) and the rest ``Rt_j``.
        For a group of bonds ``G`` the step is redone at the ``S`` solving

            F(S) = sum_{j in G} max(Rt_j(S) + delta_j, 0) + s S = 0,

        and ``C_j = -max(Rt_j(S) + delta_j, 0) / s`` (every ``C_j`` dissipates, ``sum C_j = S``),
        so each positive bond lands at ``-delta_j`` (``delta_j = 1e-6`` of its first
        excess, at least 1e-15 J, more than the books' round-off). The groups with a positive
        bond are solved together by Broyden's method, the first Jacobian the diagonal
        ``s`` (with ``x_n = 0``: ``-sign (x_n + x_{n+1}) / 2 h``).

        Raises
        ------
        ConvergenceError
            No damper met every bond's bound within :data:`MAX_REDOS` redos.
        """
        import numpy as np
        CS, Y, h, plans, X = self.CS, self.Y, self.h, self.plans, self.X
        body = self.redo_step
        self.redone_steps += 1
        groups = self.groups
        delta = [max(1e-15, 1e-6 * v) if v > 0.0 else 1e-15 for v in r]
        act: list[int] = []
        J = np.zeros((0, 0))
        prev = None
        for _ in range(MAX_REDOS):
            grown = False
            for g, members in enumerate(groups):
                if g not in act and any(r[j] > 0.0 for j in members):
                    act.append(g)
                    grown = True
            if grown:
                J2 = np.zeros((len(act), len(act)))
                J2[:J.shape[0], :J.shape[0]] = J
                for i in range(J.shape[0], len(act)):
                    J2[i, i] = self._slope(groups[act[i]][0])
                J, prev = J2, None
            S = np.empty(len(act))
            F = np.empty(len(act))
            parts = []
            for i, g in enumerate(act):
                members = groups[g]
                s = self._share(members[0])
                S[i] = sum(CS[3 * j] for j in members)
                rt = [r[j] - s * (CS[3 * j] - X[j]) for j in members]
                need = [max(v + delta[j], 0.0) for v, j in zip(rt, members)]
                F[i] = ((sum(need) + s * (S[i] - sum(X[j] for j in members))) if s != 0.0
                        else max(v + delta[j] for v, j in zip(rt, members)))
                parts.append((members, s, rt))
            if prev is not None:
                dS, dF = S - prev[0], F - prev[1]
                nn = float(dS @ dS)
                if nn > 0.0:
                    J = J + np.outer(dF - J @ dS, dS) / nn
            prev = (S, F)
            try:
                dS = np.linalg.solve(J, -F)
            except np.linalg.LinAlgError:
                dS = -F / np.where(np.diag(J) == 0.0, 1.0, np.diag(J))
            for i, (members, s, rt) in enumerate(parts):
                S_new = float(S[i] + dS[i])
                if s != 0.0 and len(members) > 1:
                    # the split at the new S, from the rest at the old one (exact at the root)
                    need = [max(v + delta[j], 0.0) for v, j in zip(rt, members)]
                    total = sum(need)
                    damp = S_new - sum(X[j] for j in members)
                    for j, q in zip(members, need):
                        CS[3 * j] = X[j] + (damp * q / total if total > 0.0 else damp / len(members))
                else:
                    CS[3 * members[0]] = S_new - sum(X[j] for j in members[1:])
                    for j in members[1:]:
                        CS[3 * j] = X[j]
            self._restore()
            body(n)
            self._book_redo(self.h)
            self.redos += 1
            r = self.residuals()
            if all(v <= 0.0 for v in r):
                return
        bad = [self.books.bonds[c.k].name for j, c in enumerate(plans) if r[j] > 0.0]
        raise DamperError(bad, self.alg.start + n * h, MAX_REDOS, max(r), 0.0)

    def _share(self, j: int) -> float:
        """``s_j = -sign_j x_n h``: the change of bond ``j``'s residual per unit of its damper effort."""
        return -self.plans[j].sign * self.CS[3 * j + 1] * self.h

    def _slope(self, j: int) -> float:
        """The first Jacobian entry of bond ``j``'s group (:meth:`redo`)."""
        s = self._share(j)
        if s == 0.0 or s != s:
            c = self.plans[j]
            s = -c.sign * 0.5 * (self.CS[3 * j + 1] + self.Y[c.x]) * self.h
        if s == 0.0 or s != s:
            c = self.plans[j]
            s = -c.sign * (abs(self.Y[c.y]) + 1.0) * self.h     # a probe: no flow so far
        return s

    def free_states(self) -> None:
        """Release the saved FMU states."""
        for j, s in enumerate(self.slaves):
            if self.states[j] is not None:
                try:
                    s.free_state(self.states[j])
                finally:
                    self.states[j] = None


def coupling_actions(alg):
    """The coupling of ``alg``'s macro step: an object with ``pre(n, t, h)`` at ``t_n``,
    ``post(n, t, h)`` at ``t_{n+1}`` and ``redoes`` (:class:`PassiveControl`, which redoes
    the step, also as ``alg.passive``); None for ``"plain"``. Sets each unit's correction
    terms (:attr:`cosim.engine.algorithm.units.Unit.terms`, indices into the returned
    object's ``CS``).

    Needs the energy books (:meth:`MasterAlgorithm.attach_books`) unless the coupling is ``"plain"``.
    """
    plans = alg.corrections
    if not plans:
        return None
    books = alg.books
    if books is None or books.seen != tuple(c.seen for c in plans):
        raise ConfigurationError(f"coupling {alg.system.experiment.coupling!r} needs energy books "
                                 f"that record the correction energy")
    alg.port_gross = GP = array("d", bytes(8 * len(plans)))
    CS = array("d", bytes(8 * 3 * len(plans)))
    terms: dict[int, tuple] = {}
    for j, c in enumerate(plans):
        terms[c.u] = terms.get(c.u, ()) + (3 * j,)
    for u in alg.units.values():
        u.terms = {s: t for s, t in terms.items() if s in _slots(u)}
    base, foh = method(alg.system.experiment.coupling)
    if base == "passive":
        coupling = alg.passive = PassiveControl(alg, plans, books, CS, GP, foh)
    else:
        coupling = _Nepce(plans, books, alg.bus.Y, CS, GP, foh)
    coupling.CS = CS
    return coupling


#: The share of the port energy a correction may take before the run is flagged
#: (:func:`transparency_cost`; docs/coupling.md, transparency cost).
COST_LIMIT = 0.05


def transparency_cost(alg, bonds: dict) -> dict | None:
    """``summary.json``'s ``coupling_cost``: what the correction took from (or paid back to) the
    corrected bonds, against the energy that passed through them (None with ``"plain"``).

    ``bonds`` is the books' summary (:meth:`cosim.engine.observer.books.EnergyBooks.bonds_summary`).
    Per bond: ``correction_energy`` ``D`` (J, > 0 removed, < 0 injected or paid back, the books'
    value), ``port_energy`` ``G = sum_n |e_n f_n| h`` (J, the energy through the port either way, by
    the books' energy rule) and ``share = |D| / G``. In total: ``correction_energy`` ``sum D``,
    ``correction_energy_abs`` ``sum |D|``, ``port_energy`` ``sum G``, ``share = sum |D| / sum G``,
    ``limit`` (:data:`COST_LIMIT`) and ``exceeded``: ``share > limit``, a run whose result the
    coupling, not the physics, decided.
    """
    plans = alg.corrections
    gross = getattr(alg, "port_gross", None)
    if not plans or gross is None:
        return None
    per = {}
    for j, c in enumerate(plans):
        name = alg.system.bonds[c.k].name
        d = bonds.get(name, {}).get("correction_energy")
        d = float("nan") if d is None else float(d)
        per[name] = {"correction_energy": d, "port_energy": gross[j],
                     "share": abs(d) / gross[j] if gross[j] > 0.0 else (0.0 if d == 0.0 else None)}
    total_g = sum(gross)
    total_abs = sum(abs(b["correction_energy"]) for b in per.values())
    share = total_abs / total_g if total_g > 0.0 else (0.0 if total_abs == 0.0 else float("inf"))
    return {"correction_energy": sum(b["correction_energy"] for b in per.values()),
            "correction_energy_abs": total_abs, "port_energy": total_g, "share": share,
            "limit": COST_LIMIT, "exceeded": not share <= COST_LIMIT, "bonds": per}


def cost_text(name: str, cost: dict) -> str:
    """The console line of :func:`transparency_cost`'s ``cost`` for coupling ``name``."""
    text = (f"coupling {name!r}: the correction removed {cost['correction_energy']:.4g} J in all "
            f"(sum of |D| {cost['correction_energy_abs']:.4g} J) at the bonds, "
            f"{100 * cost['share']:.3g} % of the {cost['port_energy']:.4g} J through their ports")
    if cost["exceeded"]:
        text += (f": more than {100 * cost['limit']:g} %, the coupling, not the physics, decided "
                 f"this run (docs/coupling.md, transparency cost)")
    return text


def _slots(unit) -> set[int]:
    return {c[0] for c in (*unit.copies, *unit.general)}
