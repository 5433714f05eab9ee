"""Tendon-driven joint, eq. 6 of Mahvash & Okamura (2007).

::

    m1 q1'' + c1 q1' + f_fric1 = -f_t + f_a        actuator
    m2 q2'' + c2 q2' + f_fric2 =  f_t - f_e        joint
    f_t = k_t(q1 - q2)                             tendon (possibly nonlinear)

``f_a`` is the actuator force and ``f_e`` the environment force on the joint
(the environment pushes the joint with ``-f_e``: ``f_e >= 0`` resists
penetration of a wall at +x). Each friction surface takes any law of
:mod:`teleop_models.friction` (default: set-valued Coulomb ``f_c1``,
``f_c2`` of eq. 8; the damping ``c1``, ``c2`` is separate).

Integrator
----------
Backward Euler (Moreau-Jean) sub-steps with the inputs held (ZOH). With the
friction step laws ``F_i in f0_i + cf_i v_i+ + r_i Sign(v_i+)`` and the
*implicit* tendon force ``F = k_t(xi+)``, ``xi+ = xi + h (v1+ - v2+)``::

    a1 v1+ + h r1 Sign(v1+) ∋ p1 - h F,   a1 = m1 + h (c1 + cf1),  p1 = m1 v1 + h (f_a - f01)
    a2 v2+ + h r2 Sign(v2+) ∋ p2 + h F,   a2 = m2 + h (c2 + cf2),  p2 = m2 v2 - h (f_e + f02)

Given ``F`` each line is a soft threshold (:func:`implicit_velocity`), so
``H(F) = F - k_t(xi + h (v1+(F) - v2+(F)))`` is strictly increasing with
slope >= 1 and has one root: this is the convex problem
``min 1/2 v'Av - b'v + h sum r_i |v_i|`` (with ``A = M + hC + h^2 K`` for a
linear tendon) reduced to the tendon force. For a linear tendon ``H`` is
piecewise linear with four kinks; the root is found exactly (warm-started
active set, else a scan of the kinks). For a nonlinear tendon a safeguarded
Newton iteration (bisection fallback) runs to machine precision. A stuck
surface gets ``v == 0.0`` exactly and keeps its position to the bit.

Sub-steps per communication step ``dt``: the fewest with ``omega h <=
omega_h`` (``omega = sqrt(k_ref (1/m1 + 1/m2))``, ``k_ref`` the tendon's
largest stiffness; also ``sqrt(sigma0_i/m_i)`` for a LuGre surface) and
``h <= max_substep``. Defaults (0.04, 1e-4 s) give h = 0.1 ms (``omega h =
0.037`` for the reference plant), 10 sub-steps per 1 ms: the monolithic
reference's plant step (:mod:`teleop_models.scenario`). Backward Euler's
algorithmic damping ratio is about ``omega h / 2`` (reported as ``E_num``).

Two implementations of the step, chosen at construction by the laws' exact
types: the general one (:meth:`TendonJoint._substep`, any tendon and
friction law) and, for the common case of a :class:`LinearTendon` without
slack and two :class:`~teleop_models.friction.CoulombViscous` surfaces
without Stribeck level, a specialised loop
(:meth:`TendonJoint._advance_linear_coulomb`, about 3x faster) that does the
same floating-point operations in the same order, so both give the same
results to the bit (``tests/test_fast_paths.py``).

Energy books (J)
----------------
``E_a = int f_a v1 dt`` and ``E_e = int f_e v2 dt`` add ``f_a (q1+ - q1)``,
``f_e (q2+ - q2)`` per sub-step. ``E_stored`` = kinetic + tendon elastic +
bristle energy. ``E_diss = E_damp + E_fric + E_num`` with ``E_damp += h (c1
v1+^2 + c2 v2+^2)``, ``E_fric`` the friction work minus the bristle energy
change, and ``E_num`` backward Euler's own dissipation ``sum m_i (v_i+ -
v_i)^2 / 2 + F dxi - (U(xi+) - U(xi))`` (``= k_t dxi^2 / 2`` for a linear
tendon; >= 0 for any convex tendon energy ``U``). Then
``E_a - E_e = E_stored + E_diss`` holds to rounding (about 1e-12 J) and, for
Coulomb/viscous friction, ``E_diss`` never decreases.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import ClassVar, Protocol, runtime_checkable

from .block import Block
from .friction import (CoulombViscous, FrictionLaw, implicit_velocity, is_plain_coulomb,
                       substep_count)
from .params import require_finite, require_nonnegative, require_positive

__all__ = [
    "TendonJointParams",
    "TendonJoint",
    "Tendon",
    "LinearTendon",
    "TableTendon",
    "CallableTendon",
]


# ---------------------------------------------------------------------------
# tendons
# ---------------------------------------------------------------------------
@runtime_checkable
class Tendon(Protocol):
    """Force-stretch law ``k_t(.)`` of eq. 6 with its energy.

    ``force`` must be nondecreasing (so ``energy`` is convex), with
    ``energy(0) == 0`` and ``d energy / d s == force``.
    """

    k_ref: float
    linear: bool

    def force(self, s: float) -> float:
        """Tendon force (N) at stretch ``s = q1 - q2`` (m)."""
        ...

    def stiffness(self, s: float) -> float:
        """Tangent stiffness ``d force / d s`` (N/m)."""
        ...

    def energy(self, s: float) -> float:
        """Elastic energy ``int_0^s force`` (J)."""
        ...


@dataclass(frozen=True)
class LinearTendon:
    """Linear tendon ``f_t = k_t s``; with ``slack``, ``f_t = k_t max(s, 0)``.

    Parameters
    ----------
    k_t : float
        Stiffness (N/m), > 0.
    slack : bool
        If True the tendon goes slack (no force) below zero stretch.
    """

    k_t: float = field(metadata={"unit": "N/m", "description": "tendon stiffness"})
    slack: bool = field(default=False, metadata={"unit": "", "description": "no force below zero stretch"})

    def __post_init__(self) -> None:
        require_positive("LinearTendon", "k_t", self.k_t)

    @property
    def k_ref(self) -> float:
        """Largest stiffness (N/m)."""
        return self.k_t

    @property
    def linear(self) -> bool:
        """True when the force is linear everywhere (no slack)."""
        return not self.slack

    def force(self, s: float) -> float:
        if self.slack and s < 0.0:
            return 0.0
        return self.k_t * s

    def stiffness(self, s: float) -> float:
        if self.slack and s < 0.0:
            return 0.0
        return self.k_t

    def energy(self, s: float) -> float:
        if self.slack and s < 0.0:
            return 0.0
        return 0.5 * self.k_t * s * s


@dataclass(frozen=True)
class TableTendon:
    """Piecewise-linear tendon through the points ``(stretch[i], force_table[i])``.

    Linear extrapolation with the end slopes beyond the table (a zero first
    slope models slack). The table must give zero force at zero stretch.

    Parameters
    ----------
    stretch : sequence of float
        Strictly increasing stretches (m), at least two.
    force_table : sequence of float
        Nondecreasing forces (N), same length.
    """

    stretch: tuple[float, ...] = field(metadata={"unit": "m", "description": "table stretches"})
    force_table: tuple[float, ...] = field(metadata={"unit": "N", "description": "table forces"})

    def __post_init__(self) -> None:
        s = tuple(float(x) for x in self.stretch)
        f = tuple(float(x) for x in self.force_table)
        _check_table(s, f)
        slopes = tuple((f[i + 1] - f[i]) / (s[i + 1] - s[i]) for i in range(len(s) - 1))
        cum = [0.0]                       # int_{s[0]}^{s[i]} force, trapezoids (exact)
        for i in range(len(s) - 1):
            cum.append(cum[-1] + 0.5 * (f[i] + f[i + 1]) * (s[i + 1] - s[i]))
        for name, value in (("stretch", s), ("force_table", f), ("_slopes", slopes),
                            ("_cum", tuple(cum)), ("_e0", 0.0)):
            object.__setattr__(self, name, value)
        object.__setattr__(self, "_e0", self._from_first(0.0))
        f0 = self.force(0.0)
        if abs(f0) > 1e-12 * max(abs(x) for x in f):
            raise ValueError(f"TableTendon: force at zero stretch is {f0!r} N, must be 0; "
                             f"add the point (0.0, 0.0) to the table")

    def _segment(self, s: float) -> int:
        i = bisect.bisect_right(self.stretch, s) - 1
        return min(max(i, 0), len(self.stretch) - 2)

    def _from_first(self, s: float) -> float:
        """``int_{stretch[0]}^s force`` (J), exact on the linear pieces."""
        i = self._segment(s)
        d = s - self.stretch[i]
        return self._cum[i] + self.force_table[i] * d + 0.5 * self._slopes[i] * d * d

    @property
    def k_ref(self) -> float:
        """Largest segment stiffness (N/m)."""
        return max(self._slopes)

    @property
    def linear(self) -> bool:
        return False

    def force(self, s: float) -> float:
        i = self._segment(s)
        return self.force_table[i] + self._slopes[i] * (s - self.stretch[i])

    def stiffness(self, s: float) -> float:
        return self._slopes[self._segment(s)]

    def energy(self, s: float) -> float:
        return self._from_first(s) - self._e0


def _check_table(s: Sequence[float], f: Sequence[float]) -> None:
    if len(s) < 2 or len(s) != len(f):
        raise ValueError(f"TableTendon: stretch and force_table need the same length >= 2, "
                         f"got {len(s)} and {len(f)}")
    for i, (x, y) in enumerate(zip(s, f)):
        require_finite("TableTendon", f"stretch[{i}]", x)
        require_finite("TableTendon", f"force_table[{i}]", y)
    for i in range(len(s) - 1):
        if not s[i + 1] > s[i]:
            raise ValueError(f"TableTendon: stretch must be strictly increasing, but "
                             f"stretch[{i + 1}] = {s[i + 1]!r} <= stretch[{i}] = {s[i]!r}")
        if f[i + 1] < f[i]:
            raise ValueError(f"TableTendon: force_table must be nondecreasing (a tendon "
                             f"cannot soften into negative stiffness), but force_table[{i + 1}]"
                             f" = {f[i + 1]!r} < force_table[{i}] = {f[i]!r}")
    if max(f) - min(f) <= 0.0:
        raise ValueError("TableTendon: force_table is constant; a tendon needs stiffness")


@dataclass(frozen=True)
class CallableTendon:
    """Tendon given by user functions.

    Parameters
    ----------
    force_fn : callable
        ``force_fn(s) -> N``, nondecreasing in the stretch ``s`` (m).
    energy_fn : callable
        ``energy_fn(s) -> J`` = ``int_0^s force_fn``; ``energy_fn(0) == 0``.
    k_ref : float
        Largest tangent stiffness over the working range (N/m), > 0; sets the
        sub-step length.
    stiffness_fn : callable, optional
        ``d force / d s`` (N/m); default: a central difference (it only
        steers Newton's iteration, not the result).
    """

    force_fn: Callable[[float], float]
    energy_fn: Callable[[float], float]
    k_ref: float = field(metadata={"unit": "N/m", "description": "largest tangent stiffness"})
    stiffness_fn: Callable[[float], float] | None = None

    def __post_init__(self) -> None:
        for name in ("force_fn", "energy_fn"):
            if not callable(getattr(self, name)):
                raise ValueError(f"CallableTendon: {name} must be callable")
        if self.stiffness_fn is not None and not callable(self.stiffness_fn):
            raise ValueError("CallableTendon: stiffness_fn must be callable or None")
        require_positive("CallableTendon", "k_ref", self.k_ref)
        e0 = float(self.energy_fn(0.0))
        if e0 != 0.0:
            raise ValueError(f"CallableTendon: energy_fn(0) = {e0!r}; measure the tendon "
                             f"energy from zero stretch (subtract energy_fn(0))")

    @property
    def linear(self) -> bool:
        return False

    def force(self, s: float) -> float:
        return float(self.force_fn(s))

    def stiffness(self, s: float) -> float:
        if self.stiffness_fn is not None:
            return float(self.stiffness_fn(s))
        d = 1e-7 * (1e-3 + abs(s))
        return max(0.0, (self.force_fn(s + d) - self.force_fn(s - d)) / (2.0 * d))

    def energy(self, s: float) -> float:
        return float(self.energy_fn(s))


# ---------------------------------------------------------------------------
# parameters
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class TendonJointParams:
    """Parameters of eq. 6 (defaults: DESIGN.md reference plant)."""

    m1: float = field(default=0.1, metadata={"unit": "kg", "description": "actuator mass m1"})
    m2: float = field(default=0.3, metadata={"unit": "kg", "description": "joint mass m2"})
    c1: float = field(default=0.5, metadata={"unit": "N.s/m", "description": "actuator damping c1"})
    c2: float = field(default=0.5, metadata={"unit": "N.s/m", "description": "joint damping c2"})
    k_t: float = field(default=10000.0, metadata={"unit": "N/m", "description": "tendon stiffness k_t"})
    f_c1: float = field(default=0.55, metadata={"unit": "N", "description": "actuator Coulomb friction level"})
    f_c2: float = field(default=0.45, metadata={"unit": "N", "description": "joint Coulomb friction level (f_cb2, eq. 8)"})
    omega_h: float = field(default=0.04, metadata={
        "unit": "1", "description": "bound on omega*h of the internal sub-step (accuracy)"})
    max_substep: float = field(default=1e-4, metadata={
        "unit": "s", "description": "longest internal implicit sub-step"})

    def __post_init__(self) -> None:
        owner = "TendonJointParams"
        for name in ("m1", "m2", "k_t", "omega_h", "max_substep"):
            require_positive(owner, name, getattr(self, name))
        for name in ("c1", "c2", "f_c1", "f_c2"):
            require_nonnegative(owner, name, getattr(self, name))


# ---------------------------------------------------------------------------
# the implicit step: root of H(F) = F - k_t(xi + h (v1(F) - v2(F)))
# ---------------------------------------------------------------------------
def _regime(y: float, hr: float) -> int:
    """Sliding direction of a soft threshold: +1, -1 or 0 (stuck)."""
    return 1 if y > hr else (-1 if y < -hr else 0)


class _Step:
    """Data of one implicit sub-step (forces held): ``h`` (s), stretch ``xi``
    (m), effective masses ``a_i`` (kg), momenta ``p_i`` (N s), friction
    impulse bounds ``hr_i`` (N s)."""

    __slots__ = ("h", "xi", "a1", "p1", "hr1", "a2", "p2", "hr2")

    def __init__(self, h: float, xi: float, a1: float, p1: float, hr1: float,
                 a2: float, p2: float, hr2: float) -> None:
        self.h, self.xi = h, xi
        self.a1, self.p1, self.hr1 = a1, p1, hr1
        self.a2, self.p2, self.hr2 = a2, p2, hr2

    def velocities(self, F: float) -> tuple[float, float]:
        return (implicit_velocity(self.a1, self.p1 - self.h * F, self.hr1),
                implicit_velocity(self.a2, self.p2 + self.h * F, self.hr2))

    def regimes(self, F: float) -> tuple[int, int]:
        return _regime(self.p1 - self.h * F, self.hr1), _regime(self.p2 + self.h * F, self.hr2)

    def kinks(self) -> list[float]:
        h = self.h
        return sorted(((self.p1 - self.hr1) / h, (self.p1 + self.hr1) / h,
                       (-self.hr2 - self.p2) / h, (self.hr2 - self.p2) / h))


def _linear_force(st: _Step, k: float, s1: int, s2: int) -> float:
    """Root of ``F = k (xi + h (v1 - v2))`` with the regimes fixed."""
    h = st.h
    g1 = h / st.a1 if s1 else 0.0
    g2 = h / st.a2 if s2 else 0.0
    y1 = st.p1 - st.hr1 * s1
    y2 = st.p2 - st.hr2 * s2
    return k * (st.xi + g1 * y1 - g2 * y2) / (1.0 + k * h * (g1 + g2))


def _solve_linear(st: _Step, k: float, guess: tuple[int, int]) -> tuple[float, tuple[int, int]]:
    """Exact tendon force for a linear tendon; returns ``(F, regimes)``."""
    F = _linear_force(st, k, *guess)
    reg = st.regimes(F)
    if reg == guess:
        return F, reg

    def H(F: float) -> float:
        v1, v2 = st.velocities(F)
        return F - k * (st.xi + st.h * (v1 - v2))

    lo, hi = -math.inf, math.inf
    for b in st.kinks():
        if H(b) >= 0.0:
            hi = b
            break
        lo = b
    if lo == -math.inf:
        rep = hi - abs(hi) - 1.0
    elif hi == math.inf:
        rep = lo + abs(lo) + 1.0
    else:
        rep = 0.5 * (lo + hi)
    reg = st.regimes(rep)
    return _linear_force(st, k, *reg), reg


def _solve_nonlinear(st: _Step, tendon: Tendon, F: float) -> float:
    """Safeguarded Newton on ``H(F)`` starting at ``F`` (tendon force, N)."""
    h2 = st.h * st.h
    lo, hi = -math.inf, math.inf
    for _ in range(200):
        v1, v2 = st.velocities(F)
        xi_new = st.xi + st.h * (v1 - v2)
        Hv = F - tendon.force(xi_new)
        if Hv == 0.0:
            return F
        if Hv > 0.0:
            hi = F
        else:
            lo = F
        dH = 1.0 + tendon.stiffness(xi_new) * h2 * ((v1 != 0.0) / st.a1 + (v2 != 0.0) / st.a2)
        F_new = F - Hv / dH
        if not lo < F_new < hi:
            F_new = 0.5 * (lo + hi) if math.isfinite(lo) and math.isfinite(hi) else F_new
        if abs(F_new - F) <= 4e-16 * abs(F) + 1e-14 or F_new in (lo, hi):
            return F_new
        F = F_new
    raise RuntimeError(f"TendonJoint: tendon force iteration did not converge (F = {F!r} N, "
                       f"stretch = {st.xi!r} m); check that the tendon force is nondecreasing")


# ---------------------------------------------------------------------------
# the block
# ---------------------------------------------------------------------------
_OUTPUTS = {
    "q1": ("m", "actuator position"),
    "v1": ("m/s", "actuator velocity"),
    "q2": ("m", "joint position"),
    "v2": ("m/s", "joint velocity"),
    "f_t": ("N", "tendon force k_t(q1 - q2) (eq. 6)"),
    "stretch": ("m", "tendon stretch q1 - q2"),
    "E_a": ("J", "energy delivered by the actuator, int f_a v1 dt"),
    "E_e": ("J", "energy delivered to the environment, int f_e v2 dt"),
    "E_stored": ("J", "kinetic + tendon elastic + bristle energy"),
    "E_diss": ("J", "E_damp + E_fric + E_num; never decreases for Coulomb friction"),
    "E_damp": ("J", "energy dissipated by the damping c1, c2"),
    "E_fric": ("J", "energy dissipated by friction (both surfaces)"),
    "E_fric1": ("J", "energy dissipated by the actuator friction"),
    "E_fric2": ("J", "energy dissipated by the joint friction"),
    "E_num": ("J", "algorithmic dissipation of the implicit integrator, >= 0"),
}


class TendonJoint(Block):
    """Two masses, a tendon and two friction surfaces (eq. 6), implicit.

    Parameters
    ----------
    params : TendonJointParams, optional
        Masses, damping, tendon stiffness, Coulomb levels, sub-step bounds.
    friction1, friction2 : FrictionLaw, optional
        Actuator and joint friction laws; default ``CoulombViscous(f_c1)``,
        ``CoulombViscous(f_c2)`` (when given they replace ``f_c1``/``f_c2``).
    tendon : Tendon, optional
        Force-stretch law; default ``LinearTendon(k_t)`` (when given it
        replaces ``k_t``).
    q0 : float
        Initial position of both masses (m); at rest, tendon unstretched.

    Notes
    -----
    Inputs ``f_a``, ``f_e`` (N) are held over a step; outputs are state only
    (no feed-through). See the module docstring for the integrator and the
    energy books.
    """

    input_names: ClassVar[tuple[str, ...]] = ("f_a", "f_e")
    output_names: ClassVar[tuple[str, ...]] = tuple(_OUTPUTS)
    feedthrough: ClassVar[dict[str, tuple[str, ...]]] = {}   # outputs are state only
    port_info: ClassVar[dict[str, tuple[str, str]]] = {
        "f_a": ("N", "actuator force f_a (+x toward the environment)"),
        "f_e": ("N", "environment force on the joint; enters eq. 6 as -f_e"),
        **_OUTPUTS,
    }

    def __init__(self, params: TendonJointParams | None = None,
                 friction1: FrictionLaw | None = None, friction2: FrictionLaw | None = None,
                 tendon: Tendon | None = None, q0: float = 0.0) -> None:
        super().__init__()
        p = self.params = params or TendonJointParams()
        require_finite("TendonJoint", "q0", q0)
        self._fr1 = _check_friction("friction1", friction1, p.f_c1)
        self._fr2 = _check_friction("friction2", friction2, p.f_c2)
        if tendon is None:
            tendon = LinearTendon(p.k_t)
        elif not isinstance(tendon, Tendon):
            raise TypeError(f"TendonJoint: tendon must be a LinearTendon, TableTendon or "
                            f"CallableTendon, got {type(tendon).__name__}")
        self._tendon = tendon
        # plain floats for the inner loop; k_lin = 0.0 selects the nonlinear solver
        self._consts = (p.m1, p.m2, p.c1, p.c2, tendon.k_ref if tendon.linear else 0.0)
        self._omega = max(math.sqrt(tendon.k_ref * (1.0 / p.m1 + 1.0 / p.m2)),
                          math.sqrt(self._fr1.stiffness / p.m1),
                          math.sqrt(self._fr2.stiffness / p.m2))
        self._q1 = self._q2 = float(q0)
        self._v1 = self._v2 = 0.0
        self._z1, self._z2 = self._fr1.initial_state(), self._fr2.initial_state()
        self._F = 0.0                 # tendon force of the last sub-step (N)
        self._reg = (0, 0)            # last active set (warm start)
        self._E_a = self._E_e = self._E_damp = 0.0
        self._E_fric1 = self._E_fric2 = self._E_num = 0.0
        self._nh_cache: dict[float, tuple[int, float]] = {}
        self._fast = _fast_path_applies(tendon, self._fr1, self._fr2)
        if self._fast:   # (m1, m2, c1, c2, k_t, c of each surface, k_t/2) as plain floats
            self._fast_consts = (p.m1, p.m2, p.c1, p.c2, tendon.k_t, self._fr1.c, self._fr2.c,
                                 0.5 * tendon.k_t)
            self._fast_cache: dict[float, tuple] = {}

    def _state_attrs(self) -> tuple[str, ...]:
        return ("_u", "_q1", "_q2", "_v1", "_v2", "_z1", "_z2", "_F", "_reg",
                "_E_a", "_E_e", "_E_damp", "_E_fric1", "_E_fric2", "_E_num")

    # -- configuration ---------------------------------------------------
    @property
    def friction1(self) -> FrictionLaw:
        """Actuator friction law."""
        return self._fr1

    @property
    def friction2(self) -> FrictionLaw:
        """Joint friction law."""
        return self._fr2

    @property
    def tendon(self) -> Tendon:
        """Tendon force-stretch law."""
        return self._tendon

    @property
    def omega(self) -> float:
        """Fastest natural frequency used for the sub-step choice (rad/s)."""
        return self._omega

    def substeps(self, dt: float) -> int:
        """Number of implicit sub-steps for a communication step ``dt`` (s)."""
        return substep_count(dt, self._omega, self.params.omega_h, self.params.max_substep)

    # -- outputs ---------------------------------------------------------
    q1 = property(lambda self: self._q1, doc="actuator position (m)")
    v1 = property(lambda self: self._v1, doc="actuator velocity (m/s)")
    q2 = property(lambda self: self._q2, doc="joint position (m)")
    v2 = property(lambda self: self._v2, doc="joint velocity (m/s)")
    E_a = property(lambda self: self._E_a, doc="int f_a v1 dt (J)")
    E_e = property(lambda self: self._E_e, doc="int f_e v2 dt (J)")
    E_damp = property(lambda self: self._E_damp, doc="damping dissipation (J)")
    E_fric1 = property(lambda self: self._E_fric1, doc="actuator friction dissipation (J)")
    E_fric2 = property(lambda self: self._E_fric2, doc="joint friction dissipation (J)")
    E_num = property(lambda self: self._E_num, doc="integrator dissipation (J)")

    @property
    def stretch(self) -> float:
        """Tendon stretch ``q1 - q2`` (m)."""
        return self._q1 - self._q2

    @property
    def f_t(self) -> float:
        """Tendon force ``k_t(q1 - q2)`` (N)."""
        return self._tendon.force(self._q1 - self._q2)

    @property
    def E_fric(self) -> float:
        """Friction dissipation of both surfaces (J)."""
        return self._E_fric1 + self._E_fric2

    @property
    def E_diss(self) -> float:
        """Total dissipation ``E_damp + E_fric + E_num`` (J)."""
        return self._E_damp + self._E_fric1 + self._E_fric2 + self._E_num

    @property
    def E_stored(self) -> float:
        """Kinetic + tendon elastic + bristle energy (J)."""
        p = self.params
        return (0.5 * (p.m1 * self._v1 * self._v1 + p.m2 * self._v2 * self._v2)
                + self._tendon.energy(self._q1 - self._q2)
                + self._fr1.stored_energy(self._z1) + self._fr2.stored_energy(self._z2))

    def output_reader(self, names):
        """All outputs in one frame when the fast path applies (see :meth:`Block.output_reader`).

        The same operations as the properties, inlined for a linear tendon and
        Coulomb surfaces (``force = k_t s``, ``energy = k_t s^2/2``, no stored
        surface energy: ``+ 0.0``, kept so that ``-0.0`` rounds the same way).
        """
        if not self._fast or tuple(names) != self.output_names:
            return super().output_reader(names)
        m1, m2 = self.params.m1, self.params.m2
        k_t = self._tendon.k_t

        def read() -> tuple:
            q1, q2, v1, v2 = self._q1, self._q2, self._v1, self._v2
            s = q1 - q2
            E_damp, E_fric1, E_fric2, E_num = self._E_damp, self._E_fric1, self._E_fric2, self._E_num
            E_stored = 0.5 * (m1 * v1 * v1 + m2 * v2 * v2) + 0.5 * k_t * s * s + 0.0 + 0.0
            return (q1, v1, q2, v2, k_t * s, s, self._E_a, self._E_e, E_stored,
                    E_damp + E_fric1 + E_fric2 + E_num, E_damp, E_fric1 + E_fric2,
                    E_fric1, E_fric2, E_num)
        return read

    # -- time ------------------------------------------------------------
    def stepper(self):
        """:meth:`Block.stepper`: the fast or the general advance, chosen once."""
        return self._advance_linear_coulomb if self._fast else self._advance_general

    def _advance(self, dt: float) -> None:
        if self._fast:
            self._advance_linear_coulomb(dt)
        else:
            self._advance_general(dt)

    def _split(self, dt: float) -> tuple[int, float]:
        """``(n, h)``: sub-step count and length for ``dt`` (cached per ``dt``)."""
        nh = self._nh_cache.get(dt)
        if nh is None:
            n = self.substeps(dt)
            nh = (n, dt / n)
            if len(self._nh_cache) < 16:
                self._nh_cache[dt] = nh
        return nh

    def _advance_general(self, dt: float) -> None:
        """Any tendon, any friction laws: :meth:`_substep` ``n`` times."""
        n, h = self._split(dt)
        f_a, f_e = self._u["f_a"], self._u["f_e"]
        for _ in range(n):
            self._substep(h, f_a, f_e)

    def _fast_constants(self, dt: float) -> tuple:
        """What :meth:`_advance_linear_coulomb` keeps fixed over a step of ``dt`` s
        (cached per ``dt``): ``n, h``, effective masses ``a_i = m_i + h (c_i +
        c_fi)`` (kg), friction impulse bounds ``h r_i`` and their negatives (N s),
        ``h / a_i`` (s/kg) and ``k_t h`` (N s/m)."""
        n, h = self._split(dt)
        m1, m2, c1, c2, k, cf1, cf2, _ = self._fast_consts
        r1, r2 = self._fr1.f_c, self._fr2.f_c
        a1 = m1 + h * (c1 + cf1)
        a2 = m2 + h * (c2 + cf2)
        hr1, hr2 = h * r1, h * r2
        per_dt = (n, h, a1, a2, hr1, hr2, -hr1, -hr2, h / a1, h / a2, k * h)
        if len(self._fast_cache) < 16:
            self._fast_cache[dt] = per_dt
        return per_dt

    def _advance_linear_coulomb(self, dt: float) -> None:
        """:meth:`_advance_general` specialised to a linear tendon and two
        :class:`CoulombViscous` surfaces without Stribeck level.

        The same floating-point operations in the same order as the general
        path (so the results are equal to the bit), with what does not change
        over the step hoisted out of the sub-step loop: ``a_i``, ``h r_i``,
        ``h f_a``, ``h/a_i``, and per active set the terms of
        :func:`_linear_force`; ``step_law`` is ``(0, c_i, f_c_i)``,
        ``new_state`` and ``stored_energy`` are 0; the tendon energy at the
        sub-step start is the one computed at the end of the previous
        sub-step. A missed warm start falls back to :func:`_solve_linear`.
        """
        per_dt = self._fast_cache.get(dt) or self._fast_constants(dt)
        n, h, a1, a2, hr1, hr2, nhr1, nhr2, ga1, ga2, kh = per_dt
        m1, m2, c1, c2, k, cf1, cf2, half_k = self._fast_consts
        f_a, f_e = self._u["f_a"], self._u["f_e"]
        hfa = h * (f_a - 0.0)
        hfe = h * (f_e + 0.0)
        q1, q2, v1, v2 = self._q1, self._q2, self._v1, self._v2
        E_a, E_e, E_damp = self._E_a, self._E_e, self._E_damp
        E_fric1, E_fric2, E_num = self._E_fric1, self._E_fric2, self._E_num
        s1, s2 = self._reg
        g1 = ga1 if s1 else 0.0
        g2 = ga2 if s2 else 0.0
        o1, o2 = hr1 * s1, hr2 * s2
        den = 1.0 + kh * (g1 + g2)
        xi = q1 - q2
        U = half_k * xi * xi
        F = self._F
        for _ in range(n):
            p1 = m1 * v1 + hfa
            p2 = m2 * v2 - hfe
            # _solve_linear: the force of the warm-started active set (s1, s2) ...
            F = k * (xi + g1 * (p1 - o1) - g2 * (p2 - o2)) / den
            hF = h * F
            y1 = p1 - hF
            y2 = p2 + hF
            # ... kept if its regimes are (s1, s2); then implicit_velocity, |v|
            if s1 > 0:
                hit = y1 > hr1
                v1n = (y1 - hr1) / a1
                w1 = v1n
            elif s1:
                hit = y1 < nhr1
                v1n = (y1 + hr1) / a1
                w1 = -v1n
            else:
                hit = nhr1 <= y1 <= hr1
                v1n = w1 = 0.0
            if s2 > 0:
                hit = hit and y2 > hr2
                v2n = (y2 - hr2) / a2
                w2 = v2n
            elif s2:
                hit = hit and y2 < nhr2
                v2n = (y2 + hr2) / a2
                w2 = -v2n
            else:
                hit = hit and nhr2 <= y2 <= hr2
                v2n = w2 = 0.0
            if not hit:   # regime change: the exact kink scan of the general path
                F, (s1, s2) = _solve_linear(_Step(h, xi, a1, p1, hr1, a2, p2, hr2), k, (s1, s2))
                hF = h * F
                y1 = p1 - hF
                y2 = p2 + hF
                v1n = implicit_velocity(a1, y1, hr1)
                v2n = implicit_velocity(a2, y2, hr2)
                w1, w2 = abs(v1n), abs(v2n)
                g1 = ga1 if s1 else 0.0
                g2 = ga2 if s2 else 0.0
                o1, o2 = hr1 * s1, hr2 * s2
                den = 1.0 + kh * (g1 + g2)
            # the books, each old value used before it is overwritten (no tuple packing)
            hv1 = h * v1n
            hv2 = h * v2n
            q1n = q1 + hv1
            E_a += f_a * (q1n - q1)
            q1 = q1n
            q2n = q2 + hv2
            E_e += f_e * (q2n - q2)
            q2 = q2n
            xin = q1 - q2
            dv1 = v1n - v1
            dv2 = v2n - v2
            v1 = v1n
            v2 = v2n
            Un = half_k * xin * xin
            E_damp += h * (c1 * v1 * v1 + c2 * v2 * v2)
            E_fric1 += hv1 * (0.0 + cf1 * v1) + hr1 * w1
            E_fric2 += hv2 * (0.0 + cf2 * v2) + hr2 * w2
            E_num += 0.5 * (m1 * dv1 * dv1 + m2 * dv2 * dv2) + F * (xin - xi) - (Un - U)
            xi = xin
            U = Un
        self._q1, self._q2, self._v1, self._v2 = q1, q2, v1, v2
        self._z1 = self._z2 = 0.0
        self._F, self._reg = F, (s1, s2)
        self._E_a, self._E_e, self._E_damp = E_a, E_e, E_damp
        self._E_fric1, self._E_fric2, self._E_num = E_fric1, E_fric2, E_num

    def _substep(self, h: float, f_a: float, f_e: float) -> None:
        """One implicit sub-step of ``h`` s, then its energy books."""
        m1, m2, c1, c2, k_lin = self._consts
        fr1, fr2, tendon = self._fr1, self._fr2, self._tendon
        q1, q2, v1, v2, z1, z2 = self._q1, self._q2, self._v1, self._v2, self._z1, self._z2
        f01, cf1, r1 = fr1.step_law(z1, v1, h)
        f02, cf2, r2 = fr2.step_law(z2, v2, h)
        xi = q1 - q2
        st = _Step(h, xi, m1 + h * (c1 + cf1), m1 * v1 + h * (f_a - f01), h * r1,
                   m2 + h * (c2 + cf2), m2 * v2 - h * (f_e + f02), h * r2)
        if k_lin:
            F, self._reg = _solve_linear(st, k_lin, self._reg)
        else:
            F = _solve_nonlinear(st, tendon, self._F)
        v1n, v2n = st.velocities(F)
        q1n, q2n = q1 + h * v1n, q2 + h * v2n
        z1n, z2n = fr1.new_state(z1, v1, v1n, h), fr2.new_state(z2, v2, v2n, h)
        # energy books (module docstring): ports, damping, friction, integrator
        xin = q1n - q2n
        dv1, dv2 = v1n - v1, v2n - v2
        self._E_a += f_a * (q1n - q1)
        self._E_e += f_e * (q2n - q2)
        self._E_damp += h * (c1 * v1n * v1n + c2 * v2n * v2n)
        self._E_fric1 += (h * v1n * (f01 + cf1 * v1n) + h * r1 * abs(v1n)
                          - (fr1.stored_energy(z1n) - fr1.stored_energy(z1)))
        self._E_fric2 += (h * v2n * (f02 + cf2 * v2n) + h * r2 * abs(v2n)
                          - (fr2.stored_energy(z2n) - fr2.stored_energy(z2)))
        self._E_num += (0.5 * (m1 * dv1 * dv1 + m2 * dv2 * dv2)
                        + F * (xin - xi) - (tendon.energy(xin) - tendon.energy(xi)))
        self._q1, self._q2, self._v1, self._v2, self._z1, self._z2 = q1n, q2n, v1n, v2n, z1n, z2n
        self._F = F


def _fast_path_applies(tendon: Tendon, fr1: FrictionLaw, fr2: FrictionLaw) -> bool:
    """True when :meth:`TendonJoint._advance_linear_coulomb` gives the general result:
    a linear tendon without slack and two Coulomb/viscous surfaces without Stribeck level
    (exact types: a subclass may override what the specialised loop inlines)."""
    return (type(tendon) is LinearTendon and not tendon.slack
            and is_plain_coulomb(fr1) and is_plain_coulomb(fr2))


def _check_friction(name: str, law: FrictionLaw | None, f_c: float) -> FrictionLaw:
    if law is None:
        return CoulombViscous(f_c)
    if not isinstance(law, FrictionLaw):
        raise TypeError(f"TendonJoint: {name} must be a friction law such as CoulombViscous(f_c)"
                        f" or LuGre(...), got {type(law).__name__}")
    return law
