"""Energy-aware coupling at the power bonds: ``experiment.coupling``.

Every declared bond has an effort side ``A`` (its output ``e``, its input fed
from the flow ``f``) and a flow side ``B`` (output ``f``, input fed from
``e``). The energy books measure the energy the coupling itself created at
the bond since ``t_0``, the residual ``R`` (J, > 0: created;
:mod:`cosim.engine.observer.books`). A coupling other than ``"plain"`` feeds
back on it at every macro step ``t_n -> t_{n+1}`` by adding a correction
``C`` to one input of the bond, held over the step:

* at the flow side: ``B``'s input fed from ``e`` gets ``+ C`` (an effort),
  ``C = -W / (f_n h)``, so ``B`` receives ``W`` less energy over the step
  (``sign = -1``);
* at the effort side: ``A``'s input fed from ``f`` gets ``+ C`` (a flow),
  ``C = W / (e_n h)``, so ``A`` delivers ``W`` more energy into the bond than
  reaches ``B`` (``sign = +1``).

The side is the flow side when it has an input fed from ``e``, else the
effort side (it needs an input fed from ``f``): a flow side's output is
usually a state (no direct feed-through), so the damper changes the bond's
effort only where it acts. A side with an energy output sees the
correction in its own books; for a side without one the books subtract the
correction energy from the residual (:mod:`cosim.engine.observer.books`).

``W`` (J) is the energy to remove over the step:

``"passive"``
    Time-domain passivity observer and controller (Hannaford & Ryu, IEEE
    T-RA 18(1), 2002, eq. 8-11): the observer is the residual ``R_n``; the
    controller is a variable damper (``C = sign * alpha * x_n``,
    ``alpha = W / (x_n^2 h) >= 0``, ``x`` the corrected side's own output) that
    acts only when the coupling is active. The damper acts one step after the
    observation (the sides integrate their energies inside their steps), so
    it removes what the observer has seen plus twice the last step's
    increment of the uncorrected residual as the prediction of this step's
    (a safety factor 2): ``W = R_n + 2 max(0, R^b_n - R^b_{n-1})`` when that
    is positive, else 0 (``R^b`` the residual before correction). Energy is
    only ever removed; what the sides create within one step before the
    damper can act (at the first steps, or with ``x_n = 0``) shows as a
    positive residual of at most about one step's increment.
    The damper is bounded, ``|C| <= |y_n|`` (``y`` the other side's output,
    the corrected input's source): it never more than cancels or doubles the
    coupled value, which keeps the correction itself from destabilising the
    step when ``x_n`` is near 0; what it cannot remove waits for the next steps.
``"nepce"``
    Nearly energy-preserving coupling element (Benedikt, Watzenig & Hofer,
    2013): the energy error the coupling has made so far is paid back in the
    next step, ``W = R_n`` of either sign (energy is removed or injected), so
    the residual stays of the order of one step's increment instead of
    accumulating. The same bound ``|C| <= |y_n|`` as for ``"passive"``.

The correction energy ``D`` (J, energy removed from the bond since ``t_0``)
is booked after each step with the held correction and the trapezoid of the
corrected side's output: ``D += sign * C * (x_n + x_{n+1}) / 2 * h``
(``EnergyBooks`` record it per bond; ``energy.csv``: ``residual_before = residual + D``,
``correction_energy = D``). ``x_n == 0`` gives no correction that step.

The corrections are generated into the algorithm's ``step(n)`` from the same
templates as the rest of the macro step (:mod:`cosim.engine.algorithm.codegen`:
the correction is one more term of an input's connection value); ``"plain"``
adds nothing, so its step's source is the same as without this module.

Refused (``ConfigurationError``): a bond with no side energy output (its
residual is undefined), a bond whose corrected side has no input fed from the
other side's output, a bond side that is not stepped at the base step or is a
member of an iterated algebraic loop.
"""

from __future__ import annotations

from array import array
from dataclasses import dataclass

from cosim.engine.errors import ConfigurationError

__all__ = ["COUPLINGS", "BondCorrection", "plan_corrections", "coupling_lines"]

#: The names ``experiment.coupling`` accepts (the first is the default).
COUPLINGS = ("plain", "passive", "nepce")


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
        at most its magnitude.
    """
    k: int
    u: int
    x: int
    sign: float
    seen: bool
    y: int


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


def plan_corrections(system, bus, multiples, loop_members) -> list[BondCorrection]:
    """The corrections of ``system.experiment.coupling`` (empty for ``"plain"``).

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
        plans.append(BondCorrection(k, u, bus.y_slot[x], sign, seen, bus.y_slot[y]))
    return plans


def _controller(name: str, k: int, c: BondCorrection, residual: str, env: dict) -> list[str]:
    """Source lines at ``t_n``: the observer and the correction ``CS[3k]`` of bond ``k``."""
    i, iD = 3 * k, f"W[{env['_i_corr'] + c.k}]"
    lines = [f"r = {residual}", f"x = Y[{c.x}]", f"CS[{i + 1}] = x"]
    if name == "passive":
        lines += [f"rb = r + {iD}", f"inc = rb - CS[{i + 2}]", f"CS[{i + 2}] = rb",
                  "if inc > 0.0:", "    r = r + 2.0 * inc"]
        act = "if r > 0.0 and x != 0.0:"
    else:
        act = "if x != 0.0:"
    return lines + [act, f"    c = {c.sign!r} * r / (x * h)", f"    b = abs(Y[{c.y}])",
                    "    if c > b:", "        c = b", "    elif c < -b:", "        c = -b",
                    f"    CS[{i}] = c", "else:", f"    CS[{i}] = 0.0"]


def _booking(k: int, c: BondCorrection, env: dict) -> list[str]:
    """Source lines at ``t_{n+1}``: the correction energy of the step into the books."""
    i, iD = 3 * k, f"W[{env['_i_corr'] + c.k}]"
    return [f"{iD} = {iD} + {c.sign!r} * CS[{i}] * (0.5 * (CS[{i + 1}] + Y[{c.x}])) * h"]


def coupling_lines(alg, env: dict) -> tuple[list[str], list[str]]:
    """``(at t_n, at t_{n+1})`` source lines of ``alg``'s coupling; sets each unit's
    correction terms (:attr:`cosim.engine.algorithm.units.Unit.terms`).

    Needs the energy books (:meth:`MasterAlgorithm.attach_books`) unless the coupling is ``"plain"``.
    """
    plans = alg.corrections
    if not plans:
        return [], []
    books = alg.books
    if books is None or books.seen != tuple(c.seen for c in plans):
        raise ConfigurationError(f"coupling {alg.system.experiment.coupling!r} needs energy books "
                                 f"that record the correction energy")
    env.update({"CS": array("d", bytes(8 * 3 * len(plans))), "W": books.W, "_i_corr": books.i_corr})
    terms: dict[int, str] = {}
    pre, post = [], []
    for j, c in enumerate(plans):
        pre += _controller(alg.system.experiment.coupling, j, c, books.residual_source(c.k), env)
        post += _booking(j, c, env)
        terms[c.u] = terms.get(c.u, "") + f" + CS[{3 * j}]"
    for u in alg.units.values():
        u.terms = {s: t for s, t in terms.items() if s in _slots(u)}
    return pre, post


def _slots(unit) -> set[int]:
    return {c[0] for c in (*unit.copies, *unit.general)}
