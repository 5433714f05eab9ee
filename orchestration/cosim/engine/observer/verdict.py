"""How far to trust a passivity verdict: the coupling's own energy error at a port set.

A passivity entry (eq. 11) is judged on its margin ``m(t) = E(t) + e0``
(J), ``E`` integrated from the exchanged signals (the bus account of
:mod:`cosim.engine.observer.observers`). The co-simulation keeps other
accounts of the same energies -- each bond side's own energy output -- and
where they disagree with the bus, the coupling itself created or destroyed
energy. This module bounds that disagreement at the bonds an entry touches
and decides the verdict only when the bound cannot flip the margin's sign
(docs/passivity.md: the argument, a worked example, the refine loop).

Coupling error of a bond
    Bond ``k`` has the bus energy ``E_k(t)`` and, for each side ``s`` that
    declares an energy output, that side's own account ``dE_s(t)`` (the change
    of the output since ``t_0``), deviating by ``d_s = dE_s - E_k`` (J, signed). Its
    coupling error is ``c_k(t) = sum_s |d_s(t)|`` (J). With one side, ``c_k = |residual_k|``;
    with both, ``c_k >= |residual_k| = |dE_flow - dE_effort|`` (triangle inequality).

Shifts of a bond
    What the bond's accounts can do to an entry's margin, with its sign: on a port of sign
    ``sigma``, taking side ``s``'s account moves the port's energy by ``sigma d_s``; inside the
    entry, the energy the coupling made there (``d_flow``, ``-d_effort``, ``d_flow - d_effort``
    by the accounts taken) reaches the ports at most in full and, having left the port set,
    lowered its energy: the margin of the network that did not make it is higher by between 0
    and that energy. With 0 (the bus account) among them, ``lo_k = max(0, -shifts)`` and
    ``up_k = max(0, shifts)`` (:func:`_shifts`).

Touched bonds
    The bonds that share a signal (effort or flow variable) with one of the
    entry's ports: the bonds declared on the ports, and the bonds through
    which another component pushes on a port's signal (a second force summed
    into the port's effort, acting on the port's flow: energy the coupling makes
    there is made inside the port set and can leave through its ports).

Energy-aware coupling
    With ``experiment.coupling`` ``"passive"`` or ``"nepce"`` a correction ``C`` is held on
    one input of each bond (:mod:`cosim.engine.algorithm.coupling`), and the corrected side
    exchanges ``E_k - D_k`` (a corrected effort at the flow side) or ``E_k + D_k`` (a
    corrected flow at the effort side), ``D_k`` the correction energy of the books (J,
    removed > 0). When that side declares an energy output, its account ``dE_s`` has
    seen the correction and the sum above holds it. Otherwise the corrected side's account
    is the bus energy with ``D_k``, and the correction moves the margin of an account by
    ``-D_k`` or by 0, never by ``+D_k`` (``e * f`` is power from the effort side to the
    flow side, a port's sign makes its term power into the port set): a port set on the
    corrected side receives ``E_k - D_k`` or delivers ``E_k + D_k``, one on the other side
    exchanges the bus energy its own inputs and outputs carried, and a correction inside the
    port set dissipates ``D_k`` there, energy the network without it would have kept or
    given out through its ports. ``D_k`` values the correction by the books' left sum; its
    true energy, the correction times the integral of the corrected side's output, lies in
    ``[D_min_k, D_max_k]`` (the books' left and right values, per step the smaller and the
    larger, summed) when that output is monotone within each step. So ``max(D_max_k, 0)``
    widens only the lower end of the interval, ``max(-D_min_k, 0)`` only the upper end
    (docs/passivity.md: the derivation).

Bound and verdict
    ``b_lo(t) = sum over touched k of lo_k(t)`` and ``b_up(t) = sum of up_k(t)``; with the
    correction terms, plus ``sum max(D_max_k, 0)`` and ``sum max(-D_min_k, 0)`` over the touched
    bonds whose corrected side has no energy output. At every
    communication point the margin any mix of the accounts gives lies in ``[m(t) - b_lo(t),
    m(t) + b_up(t)]``, so the minimum over the run of any of them lies in ``[L, U]`` with
    ``L = min_t (m - b_lo)`` and ``U = min_t (m + b_up)``. The verdict is
    ``passive`` when ``L >= -atol``, ``active`` when ``U < -atol``, else
    ``inconclusive``; ``residual_bound = max_t max(b_lo, b_up)`` bounds the margin's
    error at every time. An entry with a port on which no bond is declared,
    or touching a bond without any side energy output, has no bound
    (``residual_bound`` None) and is ``inconclusive``: nothing states how far
    its margin could be off.

Finite or not decided
    The books and the observer check every energy, power, margin and bound they hold at every
    step (one sum each, ``x - x != 0`` for a non-finite ``x``): the first non-finite one is
    recorded with its time, bond and variables, and nothing after it is booked into the
    minimum margin, ``L``, ``U`` or ``max b``. Such an entry is ``inconclusive`` unless a
    violation was proven before (``active``).

Too coarse
    A run whose slowest component makes fewer than :data:`MIN_STEPS` communication steps
    carries no verdict: ``inconclusive``, the step that reaches them suggested
    (docs/passivity.md: the rule and the shipped topologies measured).

:class:`CouplingErrorObserver` tracks ``L``, ``U`` and ``max b`` at every
communication point (one call per step, like
:class:`~cosim.engine.observer.observers.EnergyBooks`); :func:`decide` is a
pure function from those numbers to a :class:`Verdict`.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Sequence

from cosim.engine.observer.observers import Observer
from cosim.engine.structure.system import Bond, PassivitySpec

__all__ = ["VERDICTS", "MAX_HALVINGS", "MIN_STEPS", "coarse_halvings", "step_count", "overall_verdict", "Coverage", "coverage", "Envelope", "Verdict", "decide",
           "halvings_needed", "CouplingErrorObserver"]

#: The verdicts of a passivity entry.
VERDICTS = ("passive", "active", "inconclusive")

#: ``cosim check --refine`` halves the step at most this many times (1/64 of the step).
MAX_HALVINGS = 6

#: A run whose slowest component makes fewer communication steps than this carries no verdict:
#: ``inconclusive``, "too coarse" (docs/passivity.md: the shipped topologies measured).
MIN_STEPS = 100


# --------------------------------------------------------------------------- which bonds
@dataclass(frozen=True)
class Coverage:
    """The bonds a passivity entry's bound is made of.

    Attributes
    ----------
    bonds : tuple of int
        Indices (into ``System.bonds``) of the touched bonds, declaration order.
    names : tuple of str
        Their names.
    unbonded_ports : tuple of str
        ``"effort x flow"`` of each port on which no bond is declared.
    unmeasured : tuple of str
        Touched bonds with neither an effort-side nor a flow-side energy output.
    """

    bonds: tuple[int, ...]
    names: tuple[str, ...]
    unbonded_ports: tuple[str, ...] = ()
    unmeasured: tuple[str, ...] = ()

    @property
    def bounded(self) -> bool:
        """Every port has a bond and every touched bond an energy output: a bound exists."""
        return not self.unbonded_ports and not self.unmeasured


def coverage(spec: PassivitySpec, bonds: Sequence[Bond]) -> Coverage:
    """The touched bonds of ``spec`` (module docstring) and what is missing for a bound."""
    signals = {ref for p in spec.ports for ref in (p.effort, p.flow)}
    touched = [k for k, b in enumerate(bonds) if b.effort in signals or b.flow in signals]
    on_port = {(b.effort, b.flow) for b in bonds}
    unbonded = tuple(f"{p.effort} x {p.flow}" for p in spec.ports
                     if (p.effort, p.flow) not in on_port)
    unmeasured = tuple(bonds[k].name for k in touched
                       if bonds[k].effort_energy is None and bonds[k].flow_energy is None)
    return Coverage(tuple(touched), tuple(bonds[k].name for k in touched), unbonded, unmeasured)


# --------------------------------------------------------------------------- the numbers
@dataclass(frozen=True)
class Envelope:
    """What :class:`CouplingErrorObserver` measured for one entry (J, s).

    Attributes
    ----------
    margin_lower, t_lower : float
        ``L = min_t (m(t) - b_lo(t))`` and its time.
    margin_upper, t_upper : float
        ``U = min_t (m(t) + b_up(t))`` and its time.
    bound, t_bound : float
        ``max_t max(b_lo(t), b_up(t))`` and its time.
    at_lower, at_upper : dict of str to float
        Each touched bond's share of ``b_lo`` at ``t_lower`` (``lo_k + max(D_max_k, 0)``) / of
        ``b_up`` at ``t_upper`` (``up_k + max(-D_min_k, 0)``); ``lo_k`` / ``up_k`` without a
        correction term.
    bond_max : dict of str to float
        Each touched bond's ``max_t (c_k(t) + max(D_max_k(t), 0) + max(-D_min_k(t), 0))``
        (``max_t c_k(t)`` without a correction term).
    """

    margin_lower: float
    t_lower: float
    margin_upper: float
    t_upper: float
    bound: float
    t_bound: float
    at_lower: dict = field(default_factory=dict)
    at_upper: dict = field(default_factory=dict)
    bond_max: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Verdict:
    """A passivity entry's verdict with the numbers behind it (J, s).

    Attributes
    ----------
    verdict : str
        ``passive``, ``active`` or ``inconclusive``.
    min_margin, t_min, e0 : float
        The margin's minimum over the run, its time, the initial-energy constant.
    residual_bound : float or None
        ``max_t max(b_lo(t), b_up(t))``: the most the coupling's energy error at the
        touched bonds moves the margin either way at any time; None when no bound exists.
    margin_lower, margin_upper : float or None
        ``L`` and ``U``: the minimum margin of any of the co-simulation's accounts
        lies in ``[L, U]``.
    bond_errors : dict of str to float
        Each touched bond's largest coupling error ``max_t c_k(t)`` (with ``max(D_max_k, 0) +
        max(-D_min_k, 0)`` added where the correction counts, module docstring).
    dominant_bond : str or None
        For an inconclusive verdict, the touched bond with the largest share at
        the time that decides it; else the one with the largest ``max_t c_k``.
    suggested_step : float or None
        For an inconclusive, bounded verdict: the ``--step`` value (s) at which
        the bound would fall below the margin if the coupling error is first
        order in the step: ``experiment.step / 2**k`` (every component step
        halved ``k`` times, ratios kept). ``cosim check --refine`` measures it.
    step : float
        The base step of the run (s, the smallest component step).
    margin_alone : str
        ``passive`` / ``active``: what the margin says without the bound.
    unbonded_ports, unmeasured_bonds : tuple of str
        Why there is no bound (see :class:`Coverage`).
    reason : str
        One line: why this verdict.
    t_lower, t_upper : float or None
        The times (s) of ``L`` and ``U`` (not of the least margin: that is ``t_min``).
    steps_coarsest : int or None
        Communication steps of the slowest component over the run (:data:`MIN_STEPS`).
    non_finite : dict or None
        The first energy, power, margin or bound of the entry that was not finite:
        ``time`` (s), ``bond`` (or None), ``variable`` and ``text``.
    """

    verdict: str
    min_margin: float
    t_min: float
    e0: float
    residual_bound: float | None
    margin_lower: float | None
    margin_upper: float | None
    bond_errors: dict
    dominant_bond: str | None
    suggested_step: float | None
    step: float
    margin_alone: str
    unbonded_ports: tuple[str, ...] = ()
    unmeasured_bonds: tuple[str, ...] = ()
    reason: str = ""
    t_lower: float | None = None
    t_upper: float | None = None
    steps_coarsest: int | None = None
    non_finite: dict | None = None

    @property
    def passed(self) -> bool:
        """Only a proven ``passive`` passes."""
        return self.verdict == "passive"

    def to_dict(self) -> dict:
        """The ``summary.json`` fields (``passed`` included)."""
        d = asdict(self)
        d["unbonded_ports"] = list(self.unbonded_ports)
        d["unmeasured_bonds"] = list(self.unmeasured_bonds)
        d["passed"] = self.passed
        return d


def overall_verdict(verdicts) -> str | None:
    """The verdict of a whole check: ``active`` if any entry is, else ``inconclusive`` if any
    is, else ``passive``; None when there is no entry (nothing was checked)."""
    seen = set(verdicts)
    if not seen:
        return None
    return "active" if "active" in seen else "inconclusive" if seen - {"passive"} else "passive"


def halvings_needed(bound: float, margin: float) -> int | None:
    """Smallest ``k >= 1`` with ``bound / 2**k < |margin|`` (first-order coupling error); None if
    ``margin`` is 0 or not finite."""
    if not (math.isfinite(bound) and math.isfinite(margin)) or margin == 0.0:
        return None
    return max(1, math.floor(math.log2(bound / abs(margin))) + 1) if bound > 0 else 1


def _worst(errors: dict) -> str | None:
    return max(errors, key=errors.get) if errors else None


def _fmt(x: float) -> str:
    return f"{x:.4g}"


def coarse_halvings(steps: float) -> int:
    """Smallest ``k >= 1`` with ``steps * 2**k >= MIN_STEPS``: the halvings of every step that
    give a run too coarse to carry a verdict enough steps (``steps``: the span over the slowest
    component's step, below 1 when that step is longer than the run)."""
    return max(1, math.ceil(math.log2(MIN_STEPS / steps) - 1e-9))


def step_count(steps: float) -> int:
    """The communication steps a slowest component makes when ``steps`` = span / its step
    (a step longer than the rest of the run is cut: at least 1)."""
    return max(1, math.ceil(steps - 1e-9))


def _not_finite(min_margin: float, env: Envelope) -> str | None:
    """The first number the verdict would use that is not finite, as ``name = value``."""
    named = [("min_margin", min_margin), ("margin_lower", env.margin_lower),
             ("margin_upper", env.margin_upper), ("residual_bound", env.bound)]
    named += [(f"bond_errors[{k!r}]", v) for k, v in env.bond_max.items()]
    return next((f"{n} = {v!r}" for n, v in named if not math.isfinite(v)), None)


def decide(min_margin: float, t_min: float, e0: float, cover: Coverage,
           envelope: Envelope | None, step: float, atol: float = 1e-9,
           complete: bool = True, default_step: float | None = None,
           steps: int | None = None, non_finite: dict | None = None) -> Verdict:
    """The verdict of one passivity entry (module docstring).

    Parameters
    ----------
    min_margin, t_min, e0 : float
        The passivity observer's ``min_t (E + e0)`` (J), its time (s) and ``e0`` (J).
    cover : Coverage
    envelope : Envelope or None
        The measured ``L``, ``U`` and bound; None when ``cover`` has no bound.
    step : float
        Base step of the run (s).
    atol : float
        Round-off forgiven (J): passive needs ``L >= -atol``, active ``U < -atol``.
    complete : bool
        False when the run stopped early (an FMU failure, a non-finite value):
        ``active`` can still be proven up to that time, ``passive`` cannot.
    default_step : float, optional
        ``experiment.step`` of the run (s; the value ``--step`` replaces), for
        :attr:`Verdict.suggested_step`; default ``step``.
    steps : float, optional
        The run's span over its slowest component's step (the largest). Fewer than
        :data:`MIN_STEPS` steps (:func:`step_count`): the run is too coarse to carry a verdict,
        ``inconclusive``. None: not judged.
    non_finite : dict, optional
        The first energy, power, margin or bound of this entry that was not finite (the
        books' or the observer's record: ``time``, ``bond``, ``variable``, ``text``): nothing
        after that time is booked; ``active`` can be proven before it, ``passive`` cannot.
    """
    finite = math.isfinite(min_margin)
    alone = "passive" if finite and min_margin >= -atol else "active"
    base = dict(min_margin=min_margin, t_min=t_min, e0=e0, step=step, margin_alone=alone,
                unbonded_ports=cover.unbonded_ports, unmeasured_bonds=cover.unmeasured,
                steps_coarsest=None if steps is None else step_count(steps),
                non_finite=non_finite)
    none = dict(residual_bound=None, margin_lower=None, margin_upper=None, t_lower=None,
                t_upper=None, bond_errors={}, dominant_bond=None, suggested_step=None)
    if not cover.bounded:
        missing = ([f"no bond is declared on port {p}" for p in cover.unbonded_ports]
                   + [f"bond {b!r} has no energy output on either side" for b in cover.unmeasured])
        why = "; ".join(missing) or "no bound was measured"
        return Verdict("inconclusive", reason=f"unbounded: {why}; the margin alone says {alone}",
                       **none, **base)
    if envelope is None:
        return Verdict("inconclusive", reason="the run stopped before the coupling error was "
                                              "measured", **none, **base)
    env = envelope
    numbers = dict(residual_bound=env.bound, margin_lower=env.margin_lower,
                   margin_upper=env.margin_upper, t_lower=env.t_lower, t_upper=env.t_upper,
                   bond_errors=dict(env.bond_max))
    h0 = step if default_step is None else default_step
    if env.margin_upper < -atol and math.isfinite(env.margin_upper):
        if steps is None or step_count(steps) >= MIN_STEPS:
            return Verdict("active", dominant_bond=_worst(env.at_upper) or _worst(env.bond_max),
                           suggested_step=None,
                           reason=(f"margin + coupling error = {_fmt(env.margin_upper)} J < 0 at "
                                   f"t = {env.t_upper:.6g} s (t_upper): active whichever account "
                                   f"is right"), **numbers, **base)
    if non_finite is not None:
        return Verdict("inconclusive", dominant_bond=non_finite.get("bond"), suggested_step=None,
                       reason=(f"not finite: {non_finite['text']}; nothing after that time is "
                               f"booked, so passivity over the run is not shown"),
                       **numbers, **base)
    bad = _not_finite(min_margin, env)
    if bad is not None:
        return Verdict("inconclusive", dominant_bond=None, suggested_step=None,
                       reason=f"not finite: {bad}; no verdict rests on it", **numbers, **base)
    if steps is not None and step_count(steps) < MIN_STEPS:
        k, n = coarse_halvings(steps), step_count(steps)
        return Verdict("inconclusive", dominant_bond=_worst(env.bond_max),
                       suggested_step=h0 / 2 ** k,
                       reason=(f"too coarse: the slowest component makes {n} step"
                               f"{'s' if n != 1 else ''} over the run, fewer than {MIN_STEPS}; "
                               f"try --step {h0 / 2 ** k:.4g} (cosim check --refine measures it)"),
                       **numbers, **base)
    if not complete:
        return Verdict("inconclusive", dominant_bond=_worst(env.bond_max), suggested_step=None,
                       reason="the run stopped early: passivity over the whole experiment is not "
                              "shown", **numbers, **base)
    if env.margin_lower >= -atol:
        return Verdict("passive", dominant_bond=_worst(env.bond_max), suggested_step=None,
                       reason=(f"margin - coupling error >= {_fmt(env.margin_lower)} J at every "
                               f"time (that lower end at t = {env.t_lower:.6g} s, t_lower; "
                               f"round-off forgiven: {atol:g} J): passive whichever account is "
                               f"right"), **numbers, **base)
    # undecided: the margin at the deciding time against the coupling error there
    if alone == "passive":
        t_dec, errors = env.t_lower, env.at_lower
        m_dec = env.margin_lower + sum(errors.values())
    else:
        t_dec, errors = env.t_upper, env.at_upper
        m_dec = env.margin_upper - sum(errors.values())
    b_dec = sum(errors.values())
    k = halvings_needed(b_dec, m_dec)
    dominant = _worst(errors) or _worst(env.bond_max)
    times = "once" if k == 1 else f"{k} times"
    hint = (f"; try --step {h0 / 2 ** k:.4g} (the steps halved {times}; cosim check --refine "
            f"measures it)" if k is not None else "; the margin is 0 there: no step decides it")
    return Verdict("inconclusive", dominant_bond=dominant,
                   suggested_step=h0 / 2 ** k if k is not None else None,
                   reason=(f"the coupling error {_fmt(b_dec)} J (mostly bond {dominant!r}) exceeds "
                           f"the margin {_fmt(m_dec)} J at t = {t_dec:.6g} s{hint}"),
                   **numbers, **base)


# --------------------------------------------------------------------------- the observer
#: A side's place among a bond's deviations (:meth:`CouplingErrorObserver.start`).
_KIND = {"effort": 0, "flow": 1}


def _damper_sides(d_min: float, d_max: float) -> tuple[float, float]:
    """``(dl, du)``: how a bond's correction energy (J, removed > 0), known to lie in
    ``[d_min, d_max]``, widens the margin's interval when the corrected side has no energy
    output of its own (module docstring).

    The correction moves the margin of an account by ``-d`` (the corrected side's account) or
    by 0 (the bus's, the uncorrected side's), never by ``+d``, ``d`` its true energy:
    ``dl = max(d_max, 0)`` widens the lower end, ``du = max(-d_min, 0)`` the upper one
    (docs/passivity.md, the derivation).
    """
    return (d_max if d_max > 0.0 else 0.0), (-d_min if d_min < 0.0 else 0.0)


def _shifts(spec: PassivitySpec, bond: Bond, kinds: Sequence[str], at: int) -> tuple:
    """The shifts (J) the accounts of a bond can make to the margin of ``spec`` (module
    docstring), from the deviations ``d[at]`` (effort side) and ``d[at + 1]`` (flow side),
    ``dE_s - E_k`` of its declared sides: each ``(a, sign, b)`` is ``sign * d[a]`` (``b < 0``)
    or ``d[a] - d[b]``.

    On a port of the entry (power into the set ``sign * e * f``): taking a side's account for
    the bus's moves the port's energy by ``sign * (dE_s - E_k)``. Inside the entry (a touched
    bond that is no port): the energy the coupling made there, what the flow side received
    minus what the effort side delivered, each by its own account or the bus's
    (``f - e``, ``f``, ``-e``), which reaches the ports at most in full, raising the margin of
    the network that did not make it (made energy > 0 may have left through the ports).
    """
    port = [p.sign for p in spec.ports if (p.effort, p.flow) == (bond.effort, bond.flow)]
    e, f = at + _KIND["effort"], at + _KIND["flow"]
    if port:
        sg = float(port[0])
        return tuple((at + _KIND[kind], sg, -1) for kind in kinds)
    made = []
    if "flow" in kinds:
        made.append((f, 1.0, -1))
    if "effort" in kinds:
        made.append((e, -1.0, -1))
    if len(kinds) == 2:
        made.append((f, 0.0, e))
    return tuple(made)


class CouplingErrorObserver(Observer):
    """Tracks ``L``, ``U`` and ``max b`` (module docstring) of every bounded passivity entry.

    Observe it after the :class:`~cosim.engine.observer.observers.EnergyBooks`
    of the same step: it reads the bond energies and margins the books keep
    in their ``W`` (slots ``i_energy + k`` and ``i_pas + 2 j + 1``) and the
    side-energy outputs on the bus.

    Parameters
    ----------
    bus : Bus
    bonds : sequence of Bond
        ``System.bonds``, in the order of the books.
    specs : sequence of PassivitySpec
        ``System.passivity``, in the order of the books.
    books : EnergyBooks
    """

    def __init__(self, bus, bonds: Sequence[Bond], specs: Sequence[PassivitySpec], books):
        self.bonds, self.specs, self.books = tuple(bonds), tuple(specs), books
        self.covers = [coverage(s, self.bonds) for s in self.specs]
        self.entries = [j for j, c in enumerate(self.covers) if c.bounded]
        used = sorted({k for j in self.entries for k in self.covers[j].bonds})
        self._sides = {k: [bus.y_slot[r] for r in (self.bonds[k].effort_energy,
                                                   self.bonds[k].flow_energy) if r is not None]
                       for k in used}
        self._kinds = {k: [kind for kind, r in (("effort", self.bonds[k].effort_energy),
                                                ("flow", self.bonds[k].flow_energy)) if r is not None]
                       for k in used}
        self._Y = bus.Y
        self._e0: dict[int, float] = {}
        self._state = None
        self._fn = None
        self._values: dict[int, list] = {}
        self._bond_max: dict[int, float] = {k: 0.0 for k in used}
        #: entry -> ``{"time", "bond", "variable", "text"}``: the first time (s) its margin or
        #: bound was not finite (that step and the later ones are not booked into L, U, max b).
        self.non_finite: dict[int, dict] = {}

    def observe(self, n: int, t: float) -> None:
        """At ``n = 0``: read the side outputs' values at ``t_0`` and start ``L = U = e0``;
        after that, :meth:`start`'s call (the engine calls that one directly)."""
        if n:
            if self._fn is None:
                self._fn = self.start() or (lambda n, t: None)
            self._fn(n, t)
            return
        Y = self._Y
        self._e0 = {slot: Y[slot] for sides in self._sides.values() for slot in sides}
        for j in self.entries:
            m = self.books.e0[j]                    # the t_0 margin: E(t_0) = 0
            zeros = tuple(0.0 for _ in self.covers[j].bonds)
            # L, t_L, U, t_U, max b, t of max b, c_k at t_L, c_k at t_U
            self._values[j] = [m, t, m, t, 0.0, t, zeros, zeros]

    def start(self):
        """The per-step call ``observe(n, t)`` for ``n >= 1`` (None when no entry is bounded).

        Per touched bond ``k``: the deviations ``dE_s - E_k`` of its declared sides, their
        magnitudes' sum ``c_k`` (widened by the damper's correction energy when the corrected
        side has no energy output, :func:`_damper_sides`) and its running maximum; per entry
        ``j``: each bond's shifts of the margin (:func:`_shifts`), ``b = max(bl, bu)`` and the
        running ``L``, ``U`` and ``max b`` with their times and the ``c_k`` there.
        """
        if not self.entries:
            return None
        W, books, Y = self.books.W, self.books, self._Y
        used = sorted(self._sides)
        M = [self._bond_max[k] for k in used]
        V = [list(self._values[j]) for j in self.entries]
        at = {k: i for i, k in enumerate(used)}
        D = [0.0] * (2 * len(used))        # per bond i: dE_s - E_k of its effort (2i), flow (2i+1) side
        widen = [(0.0, 0.0)] * len(used)   # per bond: (dl, du) of an unseen correction
        bonds = []
        for i, k in enumerate(used):
            sides = tuple((2 * i + _KIND[kind], s, float(self._e0[s]))
                          for kind, s in zip(self._kinds[k], self._sides[k]))
            damped = books.corrected and not books.seen[k]
            bonds.append((i, books.i_energy + k, sides, damped, books.i_corr_min + k,
                          books.i_corr_max + k))
        bonds = tuple(bonds)
        entries = tuple(
            (j, V[v], books.i_pas + 2 * j + 1,
             tuple((at[k], bonds[at[k]][3], _shifts(self.specs[j], self.bonds[k], self._kinds[k], 2 * at[k]))
                   for k in self.covers[j].bonds),
             [0.0] * len(self.covers[j].bonds), [0.0] * len(self.covers[j].bonds))
            for v, j in enumerate(self.entries))
        non_finite = self._non_finite_at

        def observe(n, t):
            for i, iE, sides, damped, i_min, i_max in bonds:
                e = W[iE]
                c = 0.0
                for slot, s, e0 in sides:
                    x = D[slot] = Y[s] - e0 - e
                    c = c + abs(x)
                if damped:
                    dl, du = widen[i] = _damper_sides(W[i_min], W[i_max])
                    c = c + dl + du
                if c > M[i] and c - c == 0.0:
                    M[i] = c
            for j, cell, i_margin, parts, lo, up in entries:
                q, bl, bu = 0, 0.0, 0.0
                for i, damped, shifts in parts:
                    lk = uk = 0.0                  # max(0.0, ...) of the shifts, as max() takes it
                    for ka, sa, kb in shifts:
                        v = sa * D[ka] if kb < 0 else D[ka] - D[kb]
                        if -v > lk:
                            lk = -v
                        if v > uk:
                            uk = v
                    if damped:
                        dl, du = widen[i]
                        lk, uk = lk + dl, uk + du
                    bl += lk                       # 0.0 + lk is lk: the first part's bits
                    bu += uk
                    lo[q], up[q] = lk, uk
                    q += 1
                b = bl if bl > bu else bu
                m = W[i_margin]
                s = m + bl + bu
                if s - s != 0.0:        # not finite: not booked, recorded
                    non_finite(j, t, tuple(lo), tuple(up))
                    continue
                x = m - bl
                if x < cell[0]:
                    cell[0], cell[1], cell[6] = x, t, tuple(lo)
                x = m + bu
                if x < cell[2]:
                    cell[2], cell[3], cell[7] = x, t, tuple(up)
                if b > cell[4]:
                    cell[4], cell[5] = b, t

        self._state = lambda: (*M, *(x for cell in V for x in cell))
        self._fn = observe
        return observe

    def _non_finite_at(self, j: int, t: float, lo: tuple, up: tuple) -> None:
        """Record the first time (s) entry ``j``'s margin or bound is not finite, naming the
        touched bond and its energy outputs (:attr:`non_finite`)."""
        if j in self.non_finite:
            return
        ks = self.covers[j].bonds
        k = next((k for k, a, b in zip(ks, lo, up) if not (math.isfinite(a) and math.isfinite(b))),
                 None)
        if k is None:
            self.non_finite[j] = {"time": t, "bond": None, "variable": f"{self.specs[j].name}.margin",
                                  "text": f"the margin of {self.specs[j].name!r} is not finite at "
                                          f"t = {t:.6g} s"}
            return
        b = self.bonds[k]
        outputs = " and ".join(str(r) for r in (b.effort_energy, b.flow_energy) if r is not None)
        self.non_finite[j] = {"time": t, "bond": b.name, "variable": outputs,
                              "text": f"bond {b.name!r}: the coupling error from {outputs} is not "
                                      f"finite at t = {t:.6g} s"}

    def sync(self) -> None:
        """Read the per-step call's state back (after the last step, or a failure)."""
        if self._state is None:
            return
        v = list(self._state())
        used = sorted(self._sides)
        for k in used:
            self._bond_max[k] = v.pop(0)
        for j in self.entries:
            self._values[j] = v[:8]
            del v[:8]

    def envelope(self, j: int) -> Envelope | None:
        """The measured numbers of passivity entry ``j`` (None if it has no bound or was not observed)."""
        if j not in self._values:
            return None
        lo, t_lo, up, t_up, b, t_b, c_lo, c_up = self._values[j]
        names = self.covers[j].names
        ks = self.covers[j].bonds
        return Envelope(lo, t_lo, up, t_up, b, t_b, dict(zip(names, c_lo)), dict(zip(names, c_up)),
                        {n: self._bond_max[k] for n, k in zip(names, ks)})
