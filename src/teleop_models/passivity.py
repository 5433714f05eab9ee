"""Passivity math of Mahvash & Okamura (2007), section III.C-D.

* :func:`distance_traveled`: the operator ``D`` of eq. 12 for a sampled signal.
* :func:`port_energy`, :func:`work_from_positions`: energy ``int f v dt`` of
  sampled port signals (power into the component = effort x flow).
* :func:`passivity_margin`: ``min_t (E(t) + e0)`` of eq. 11/13 and where it occurs.
* :func:`check_theorem1`, :func:`check_multiple_elements`: the conditions of
  Theorem I (single element) and of its multiple-element extension (III.D),
  saying which condition fails and by how much, and the energy constant ``e0``.
* :func:`tendon_lag`, :func:`lag_range`, :func:`max_lag`: the displacement lag
  ``Delta_tendon`` between actuator and joint.

What "maximum displacement lag" must mean
------------------------------------------
Theorem I asks ``Delta_tendon <= Delta_comp`` with ``Delta_tendon`` "the
maximum displacement lag between the actuator and the joint". The proof's
case 2 (eq. 24) needs: after the slider reverses, the actuator cannot travel
``Delta_comp`` without dragging the joint along. While the joint sticks the
actuator travels exactly as much as the lag ``l = q1 - q2`` changes, and the
lag can swing over its whole range ``max l - min l``; with the proof's
``l(0) = 0`` that range is up to twice ``max |l|`` (a joint with Coulomb
friction driven back and forth in free space: ``l`` swings over
``+-f_cb2/k_t``). So the condition is stated here for the **peak-to-peak lag**
``R = max l - min l`` (which is ``>= max|l|`` when ``l(0) = 0``): if
``R <= Delta_comp``, the function ``g = q2 + c`` (``c`` the mid-range of ``l``)
stays within ``Delta_comp/2`` of ``q1``, and the slider of eq. 10, the laziest
follower of ``q1`` within that band, travels at most ``D(g) + Delta_comp =
D(q2) + Delta_comp``, inside the paper's bound (25). With ``max|l|`` only, the
theorem is false (``tests/test_passivity.py`` simulates a counterexample).
:func:`tendon_lag` gives the quasi-static peak-to-peak estimate
``(f_e_max - f_e_min + 2 f_c2)/k_t`` (the joint moves forward at tendon force
``f_e_max + f_c2`` and back at ``f_e_min - f_c2``); ``peak_to_peak=False``
gives the paper's reading ``(f_e_max + f_c2)/k_t``.

Energy constant for several elements
------------------------------------
For the network of Fig. 5 with friction surfaces ``j`` (Coulomb levels
``f_cbj``, positions ``s_j``: ``s = q1`` for the actuator, ``q2`` for the
joint) and elements ``i`` (eq. 26), eq. 14-15 become
``int (f_c q1' - f_e q2') dt = (kinetic + tendon + damping >= 0)
+ sum_j f_cbj D(s_j) - int f_comp dq1``, and eq. 16 per element gives
``int f_comp dq1 = sum_i [f_CCi D(p_i) + U_i(e_i) - U_i(e_i(0))]``. With the
sliders started at the minimum extension (``U_i(e_i) <= U_i(e_i(0))``, eq. 17)
and element ``i`` paired with surface ``j(i)``, the network is passive if
``sum_i [f_cbj(i) D(s_j(i)) - f_CCi D(p_i)] + e0 >= 0``. Each term is
``>= f_cbj(i) (D(s_j(i)) - D(p_i)) >= -2 f_cbj(i) Delta_i`` under the two
conditions for that pair (``f_CCi <= f_cbj(i)``, eq. 20; lag of surface
``j(i)`` behind ``q1`` at most ``Delta_i``, eq. 25), so
``e0 = sum_i 2 f_cbj(i) Delta_i``; surfaces no element is paired with only add
dissipation. (Each surface should be paired with at most one element.) For
a spring not started at its minimum extension, ``U_i(Delta_i/2) -
U_i(e_i(0))`` more is needed per element; the checkers add it for linear
springs (``f_CCi Delta_i (1 - s^2)/4``, ``s`` = ``initial_extension``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from .params import require_finite, require_nonnegative, require_positive

__all__ = [
    "distance_traveled", "port_energy", "work_from_positions", "passivity_margin",
    "PassivityMargin", "ElementPairing", "ConditionCheck", "TheoremResult",
    "check_theorem1", "check_multiple_elements", "tendon_lag", "lag_range", "max_lag",
]


def _as_1d(name: str, x: Sequence[float]) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.ndim != 1 or a.size == 0:
        raise ValueError(f"{name} must be a non-empty 1-D sequence of samples, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} contains non-finite samples (first at index {int(np.argmin(np.isfinite(a)))})")
    return a


def _same_length(**arrays: np.ndarray) -> None:
    sizes = {k: v.size for k, v in arrays.items()}
    if len(set(sizes.values())) != 1:
        raise ValueError(f"signals must have the same number of samples, got {sizes}")


def _result(increments: np.ndarray, cumulative: bool) -> float | np.ndarray:
    if cumulative:
        return np.concatenate(([0.0], np.cumsum(increments)))
    return float(np.sum(increments))


# ----------------------------------------------------------------------------
# sampled-signal operators
# ----------------------------------------------------------------------------
def distance_traveled(x: Sequence[float], *, cumulative: bool = False) -> float | np.ndarray:
    """Distance traveled, the operator ``D`` of eq. 12: ``sum_k |x_k - x_{k-1}|``.

    Exact for a signal that is monotone between samples (piecewise linear).

    Parameters
    ----------
    x : sequence of float
        Samples of a position (m).
    cumulative : bool
        If True return ``D`` at every sample (array, ``D[0] = 0``).

    Returns
    -------
    float or ndarray
        ``D(x)`` (m).
    """
    return _result(np.abs(np.diff(_as_1d("x", x))), cumulative)


def port_energy(effort: Sequence[float], flow: Sequence[float], dt: float, *,
                method: str = "rectangle", cumulative: bool = False) -> float | np.ndarray:
    """Energy ``int effort * flow dt`` (J) of sampled port signals.

    Parameters
    ----------
    effort, flow : sequence of float
        Samples at ``t_k = t_0 + k dt`` of the effort (N) and the flow (m/s).
    dt : float
        Sample interval (s), > 0.
    method : {"rectangle", "trapezoid"}
        ``"rectangle"``: both held from the left sample over each interval
        (``sum_k e_k f_k dt``, ZOH); ``"trapezoid"``: trapezoid rule on the power.
    cumulative : bool
        If True return the energy at every sample (``E[0] = 0``).

    Returns
    -------
    float or ndarray
        Energy into the component (J).
    """
    e, f = _as_1d("effort", effort), _as_1d("flow", flow)
    _same_length(effort=e, flow=f)
    require_positive("port_energy", "dt", dt)
    power = e * f
    if method == "rectangle":
        inc = power[:-1] * dt
    elif method == "trapezoid":
        inc = 0.5 * (power[:-1] + power[1:]) * dt
    else:
        raise ValueError(f"port_energy: method = {method!r} must be 'rectangle' or 'trapezoid'")
    return _result(inc, cumulative)


def work_from_positions(effort: Sequence[float], x: Sequence[float], *,
                        cumulative: bool = False) -> float | np.ndarray:
    """Work ``sum_k effort_k (x_{k+1} - x_k)`` (J): exact for an effort held (ZOH) over each interval.

    Parameters
    ----------
    effort : sequence of float
        Effort samples (N), effort ``k`` held on ``[t_k, t_{k+1})``.
    x : sequence of float
        Port positions (m) at ``t_k``.
    cumulative : bool
        If True return the work at every sample (``W[0] = 0``).
    """
    e, xa = _as_1d("effort", effort), _as_1d("x", x)
    _same_length(effort=e, x=xa)
    return _result(e[:-1] * np.diff(xa), cumulative)


@dataclass(frozen=True)
class PassivityMargin:
    """Result of :func:`passivity_margin`.

    Attributes
    ----------
    min_margin : float
        ``min_t (E(t) + e0)`` (J); passive (eq. 11) iff ``>= 0``.
    index : int
        Sample index of the minimum (first one).
    t_min : float or None
        Time of the minimum (s), if times were given.
    e0 : float
        The energy constant used (J).
    """

    min_margin: float
    index: int
    t_min: float | None
    e0: float

    @property
    def passed(self) -> bool:
        """True if the margin never goes below zero."""
        return self.min_margin >= 0.0


def passivity_margin(values: Sequence[float], e0: float = 0.0, *, kind: str = "energy",
                     dt: float | None = None, t: Sequence[float] | None = None) -> PassivityMargin:
    """Minimum over time of ``E(t) + e0`` (eq. 11, 13).

    Parameters
    ----------
    values : sequence of float
        Energy into the network at each sample (J, ``kind="energy"``; the
        first sample is ``t = 0``) or power (W, ``kind="power"``, integrated
        with the rectangle rule, ``E[0] = 0``, needs ``dt``).
    e0 : float
        Initial-energy constant (J), >= 0.
    kind : {"energy", "power"}
    dt : float, optional
        Sample interval (s); gives ``t_min = index dt`` when ``t`` is absent.
    t : sequence of float, optional
        Sample times (s).
    """
    require_nonnegative("passivity_margin", "e0", e0)
    v = _as_1d("values", values)
    if kind == "power":
        if dt is None:
            raise ValueError("passivity_margin: kind='power' needs dt (the sample interval in s)")
        require_positive("passivity_margin", "dt", dt)
        energy = np.concatenate(([0.0], np.cumsum(v[:-1] * dt)))
    elif kind == "energy":
        energy = v
    else:
        raise ValueError(f"passivity_margin: kind = {kind!r} must be 'energy' or 'power'")
    margin = energy + e0
    i = int(np.argmin(margin))
    if t is not None:
        ta = _as_1d("t", t)
        _same_length(values=v, t=ta)
        t_min: float | None = float(ta[i])
    else:
        t_min = i * dt if dt is not None else None
    return PassivityMargin(float(margin[i]), i, t_min, float(e0))


# ----------------------------------------------------------------------------
# Theorem I and its multiple-element extension
# ----------------------------------------------------------------------------
@dataclass(frozen=True)
class ElementPairing:
    """A compensator element and the friction surface it cancels (section III.D).

    Parameters
    ----------
    f_cc : float
        Coulomb level of the element, ``f_CCi`` (N).
    delta_comp : float
        Breakaway distance ``Delta_i`` (m).
    f_surface : float
        Coulomb level of the paired friction surface (N), e.g. ``f_cb2``.
    lag : float
        Peak-to-peak displacement lag between that surface and the
        compensator input ``q1`` (m): ``Delta_tendon`` for the joint, ~0 for
        the actuator (see the module notes).
    element : str
        Label of the element (messages).
    surface : str
        Name of the surface's friction level (messages), e.g. "f_cb2".
    lag_name : str
        Name of the lag (messages), e.g. "Delta_tendon".
    """

    f_cc: float = field(metadata={"unit": "N", "description": "Coulomb level of the element"})
    delta_comp: float = field(metadata={"unit": "m", "description": "breakaway distance of the element"})
    f_surface: float = field(metadata={"unit": "N", "description": "Coulomb level of the paired surface"})
    lag: float = field(metadata={"unit": "m", "description": "peak-to-peak lag of the surface behind q1"})
    element: str = "1"
    surface: str = "f_cb2"
    lag_name: str = "Delta_tendon"

    def __post_init__(self) -> None:
        who = f"ElementPairing {self.element}"
        for name in ("f_cc", "delta_comp", "f_surface", "lag"):
            require_nonnegative(who, name, getattr(self, name))

    @property
    def active(self) -> bool:
        """False for an element that is off (``f_CC = 0`` or ``Delta = 0``)."""
        return self.f_cc > 0.0 and self.delta_comp > 0.0


@dataclass(frozen=True)
class ConditionCheck:
    """One condition of Theorem I for one element.

    Attributes
    ----------
    element : str
    condition : int
        1: ``f_CC <= f_cb`` (friction level); 2: ``lag <= Delta_comp``.
    value, limit : float
        Left and right side (N for condition 1, m for condition 2).
    passed : bool
    excess : float
        ``value - limit`` (> 0 when it fails).
    message : str
    """

    element: str
    condition: int
    value: float
    limit: float
    passed: bool
    excess: float
    message: str


@dataclass(frozen=True)
class TheoremResult:
    """Verdict of :func:`check_theorem1` / :func:`check_multiple_elements`.

    Attributes
    ----------
    passed : bool
        True if every condition holds (the network of Fig. 5 is then passive
        with ``e0``).
    checks : tuple of ConditionCheck
    e0 : float
        Energy constant (J): ``e0_paper + e0_spring``.
    e0_paper : float
        ``sum_i 2 f_cbi Delta_i`` (J) (``2 f_cb2 Delta_comp`` for one element).
    e0_spring : float
        Extra constant for springs not started at their minimum extension (J).
    """

    passed: bool
    checks: tuple[ConditionCheck, ...]
    e0: float
    e0_paper: float
    e0_spring: float

    @property
    def failures(self) -> tuple[ConditionCheck, ...]:
        """The conditions that fail."""
        return tuple(c for c in self.checks if not c.passed)

    def summary(self) -> str:
        """One line per failing condition, or a pass line with ``e0``."""
        if self.passed:
            return f"Theorem I holds: passive with e0 = {self.e0:.6g} J"
        return "Theorem I fails: " + "; ".join(c.message for c in self.failures)

    def __str__(self) -> str:
        return self.summary()


_REL_TOL = 1e-12


def _mm(x: float) -> str:
    return f"{x * 1e3:.6g} mm"


def _check_pair(p: ElementPairing) -> tuple[ConditionCheck, ConditionCheck]:
    ok1 = p.f_cc <= p.f_surface * (1 + _REL_TOL)
    d1 = p.f_cc - p.f_surface
    m1 = (f"element {p.element}: f_CC = {p.f_cc:.6g} N "
          + (f"<= {p.surface} = {p.f_surface:.6g} N (margin {-d1:.6g} N)" if ok1 else
             f"exceeds {p.surface} = {p.f_surface:.6g} N by {d1:.6g} N (condition 1, f_CC <= {p.surface})"))
    ok2 = p.lag <= p.delta_comp * (1 + _REL_TOL)
    d2 = p.lag - p.delta_comp
    m2 = (f"element {p.element}: {p.lag_name} = {_mm(p.lag)} "
          + (f"<= Delta_comp = {_mm(p.delta_comp)} (margin {_mm(-d2)})" if ok2 else
             f"exceeds Delta_comp = {_mm(p.delta_comp)} by {_mm(d2)} "
             f"(condition 2, {p.lag_name} <= Delta_comp)"))
    return (ConditionCheck(p.element, 1, p.f_cc, p.f_surface, ok1, d1, m1),
            ConditionCheck(p.element, 2, p.lag, p.delta_comp, ok2, d2, m2))


def check_multiple_elements(pairings: Sequence[ElementPairing], *,
                            initial_extension: float = -1.0) -> TheoremResult:
    """Theorem I extended to several elements (section III.D, eq. 26).

    Each element must have ``f_CCi <= f_cb`` of its paired surface and a
    breakaway distance ``Delta_i`` at least the (peak-to-peak) lag of that
    surface behind the compensator input. Elements that are off are skipped.

    Parameters
    ----------
    pairings : sequence of ElementPairing
    initial_extension : float
        ``s`` in [-1, 1] of the compensator (``q(0) - p(0) = s Delta/2``);
        for ``|s| < 1`` the linear-spring energy ``f_CC Delta (1 - s^2)/4``
        per element is added to ``e0``.

    Returns
    -------
    TheoremResult
        With ``e0 = sum_i 2 f_cbi Delta_i (+ spring term)``; derivation in
        the module docstring.
    """
    require_finite("check_multiple_elements", "initial_extension", initial_extension)
    if not -1.0 <= initial_extension <= 1.0:
        raise ValueError(f"check_multiple_elements: initial_extension = {initial_extension!r} "
                         f"must lie in [-1, 1]")
    for i, p in enumerate(pairings):
        if not isinstance(p, ElementPairing):
            raise ValueError(f"check_multiple_elements: pairings[{i}] = {p!r} must be an ElementPairing")
    active = [p for p in pairings if p.active]
    checks = tuple(c for p in active for c in _check_pair(p))
    e0_paper = sum(2.0 * p.f_surface * p.delta_comp for p in active)
    e0_spring = sum(0.25 * p.f_cc * p.delta_comp * (1.0 - initial_extension ** 2) for p in active)
    return TheoremResult(all(c.passed for c in checks), checks, e0_paper + e0_spring, e0_paper, e0_spring)


def check_theorem1(f_cc: float, delta_comp: float, f_cb2: float, delta_tendon: float, *,
                   initial_extension: float = -1.0) -> TheoremResult:
    """Theorem I (section III.C): one element, joint friction only (``f_fric1 = 0``, eq. 7).

    Conditions: 1. ``f_CC <= f_cb2``; 2. ``Delta_tendon <= Delta_comp``, with
    ``Delta_tendon`` the peak-to-peak lag ``max(q1-q2) - min(q1-q2)`` (module
    notes). ``e0 = 2 f_cb2 Delta_comp``.

    Parameters
    ----------
    f_cc : float
        Coulomb level of the compensator (N).
    delta_comp : float
        Breakaway distance (m).
    f_cb2 : float
        Coulomb friction level of the joint (N, eq. 8).
    delta_tendon : float
        Peak-to-peak tendon lag (m); see :func:`tendon_lag`, :func:`lag_range`.
    initial_extension : float
        As in :func:`check_multiple_elements`.
    """
    return check_multiple_elements(
        [ElementPairing(f_cc, delta_comp, f_cb2, delta_tendon, "1", "f_cb2", "Delta_tendon")],
        initial_extension=initial_extension)


# ----------------------------------------------------------------------------
# tendon lag
# ----------------------------------------------------------------------------
def tendon_lag(k_t: float, f_e_max: float, f_c2: float, *, f_e_min: float = 0.0,
               peak_to_peak: bool = True) -> float:
    """Quasi-static displacement lag of a linear tendon (m).

    The joint moves forward when the tendon force reaches ``f_e_max + f_c2``
    and backward when it drops to ``f_e_min - f_c2``; the lag is that force
    over ``k_t``. Inertia and damping forces are neglected (slow motion): at
    each breakaway the joint-tendon mass-spring rings and adds about
    ``v / omega_t`` to each side of the swing (``v`` the stroke speed,
    ``omega_t = sqrt(k_t/m2)``), so use :func:`lag_range` of a simulation, or
    a margin, for fast strokes.

    Parameters
    ----------
    k_t : float
        Tendon stiffness (N/m), > 0.
    f_e_max, f_e_min : float
        Largest and smallest environment force on the joint (N).
    f_c2 : float
        Joint Coulomb level (N).
    peak_to_peak : bool
        True (default): the range ``max l - min l`` over a run starting at
        ``l = 0``, ``(max(f_e_max + f_c2, 0) - min(f_e_min - f_c2, 0)) / k_t``,
        the quantity Theorem I needs; False: the paper's
        ``max |l| = max(|f_e_max + f_c2|, |f_e_min - f_c2|) / k_t``.
    """
    require_positive("tendon_lag", "k_t", k_t)
    require_nonnegative("tendon_lag", "f_c2", f_c2)
    require_finite("tendon_lag", "f_e_max", f_e_max)
    require_finite("tendon_lag", "f_e_min", f_e_min)
    if f_e_min > f_e_max:
        raise ValueError(f"tendon_lag: f_e_min = {f_e_min!r} N exceeds f_e_max = {f_e_max!r} N")
    hi, lo = f_e_max + f_c2, f_e_min - f_c2
    if peak_to_peak:
        return (max(hi, 0.0) - min(lo, 0.0)) / k_t
    return max(abs(hi), abs(lo)) / k_t


def lag_range(q1: Sequence[float], q2: Sequence[float]) -> float:
    """Peak-to-peak lag ``max(q1-q2) - min(q1-q2)`` (m) of sampled positions."""
    a, b = _as_1d("q1", q1), _as_1d("q2", q2)
    _same_length(q1=a, q2=b)
    lag = a - b
    return float(lag.max() - lag.min())


def max_lag(q1: Sequence[float], q2: Sequence[float]) -> float:
    """Paper's reading of the lag, ``max |q1 - q2|`` (m)."""
    a, b = _as_1d("q1", q1), _as_1d("q2", q2)
    _same_length(q1=a, q2=b)
    return float(np.max(np.abs(a - b)))
