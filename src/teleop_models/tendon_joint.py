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

One implementation of the step (:meth:`TendonJoint._advance`) serves every
tendon and friction law, on local floats: constant step laws (two
:class:`~teleop_models.friction.CoulombViscous` surfaces without Stribeck
level, :func:`~teleop_models.friction.is_plain_coulomb`) give their
coefficients once per communication step, other laws per sub-step with their
states and stored energies; a linear tendon's force is solved in closed form
for the warm-started active set (a kink scan when the regimes change), a
:class:`LinearTendon`'s energy evaluated from its stiffness as a plain float,
any other tendon through its methods.

Energy books (J)
----------------
``E_a = int f_a v1 dt`` and ``E_e = int f_e v2 dt`` add ``f_a (q1+ - q1)``,
``f_e (q2+ - q2)`` per sub-step. ``E_stored`` = kinetic + tendon elastic +
bristle energy. ``E_diss = E_damp + E_fric + E_num`` with ``E_damp += h (c1
v1+^2 + c2 v2+^2)``, ``E_fric`` the friction work minus the bristle energy
change, and ``E_num`` backward Euler's own dissipation ``sum m_i (v_i+ -
v_i)^2 / 2 + F dxi - (U(xi+) - U(xi))`` (``= k_t dxi^2 / 2`` for a linear
tendon; >= 0 for any convex tendon energy ``U``). Each surface's sub-step
coefficients, friction work and state update, and each mass's ``m dv^2 / 2``,
are the manipulator's (:func:`~teleop_models.friction.substep_coefficients`,
:func:`~teleop_models.friction.friction_work`,
:func:`~teleop_models.friction.surface_update`,
:func:`~teleop_models.friction.kinetic_loss`). Then
``E_a - E_e = E_stored + E_diss`` holds to rounding (about 1e-12 J) and, for
Coulomb/viscous friction, ``E_diss`` never decreases.

Transmission-line end at the actuator (:mod:`teleop_models.line`, off with
``Z_line = 0``): the line force ``c_line - Z_line v1+`` acts on ``m1`` inside
each sub-step (``Z_line`` as implicit damping in ``a1``), ``E_line`` adds
``(c_line - Z_line v1+) (q1+ - q1)`` and the books read
``E_a + E_line - E_e = E_stored + E_diss``; ``w_line`` is the outgoing wave of
the step, ``E_wave`` its energy.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import ClassVar, Protocol, runtime_checkable

from .block import Block
from .elastic import PiecewiseLinear, check_table, hooke_energy, hooke_force
from .friction import (CoulombViscous, FrictionLaw, friction_work, implicit_velocity,
                       is_plain_coulomb, kinetic_loss, substep_coefficients, substep_count,
                       surface_update)
from .line import line_power, wave_energy, wave_out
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

    Hooke's law of :mod:`teleop_models.elastic`, as the compensator's
    :class:`~teleop_models.compensator.LinearSpring`.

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
        return hooke_force(self.k_t, s)

    def stiffness(self, s: float) -> float:
        if self.slack and s < 0.0:
            return 0.0
        return self.k_t

    def energy(self, s: float) -> float:
        if self.slack and s < 0.0:
            return 0.0
        return hooke_energy(self.k_t, s)


@dataclass(frozen=True)
class TableTendon:
    """Piecewise-linear tendon through the points ``(stretch[i], force_table[i])``.

    Linear extrapolation with the end slopes beyond the table (a zero first
    slope models slack). The table must give zero force at zero stretch.
    The interpolant and its exact integral are
    :class:`teleop_models.elastic.PiecewiseLinear`, as the compensator's
    :class:`~teleop_models.compensator.TableSpring`.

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
        check_table("TableTendon", "stretch", "force_table", s, f,
                    "a tendon cannot soften into negative stiffness")
        if max(f) - min(f) <= 0.0:
            raise ValueError("TableTendon: force_table is constant; a tendon needs stiffness")
        table = PiecewiseLinear(s, f)
        for name, value in (("stretch", s), ("force_table", f), ("_table", table),
                            ("_e0", table.integral(0.0))):
            object.__setattr__(self, name, value)
        f0 = self.force(0.0)
        if abs(f0) > 1e-12 * max(abs(x) for x in f):
            raise ValueError(f"TableTendon: force at zero stretch is {f0!r} N, must be 0; "
                             f"add the point (0.0, 0.0) to the table")

    @property
    def k_ref(self) -> float:
        """Largest segment stiffness (N/m)."""
        return max(self._table.slopes)

    @property
    def linear(self) -> bool:
        return False

    def force(self, s: float) -> float:
        return self._table.value(s)

    def stiffness(self, s: float) -> float:
        return self._table.slope(s)

    def energy(self, s: float) -> float:
        return self._table.integral(s) - self._e0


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
    """Parameters of eq. 6 (defaults: the reference plant, docs/fmu-reference.md)."""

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
    Z_line: float = field(default=0.0, metadata={
        "unit": "N.s/m", "description": "impedance of a transmission line at the actuator, port c_line/w_line (0: off)"})

    def __post_init__(self) -> None:
        owner = "TendonJointParams"
        for name in ("m1", "m2", "k_t", "omega_h", "max_substep"):
            require_positive(owner, name, getattr(self, name))
        for name in ("c1", "c2", "f_c1", "f_c2", "Z_line"):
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


def _kink_regimes(st: _Step, k: float) -> tuple[int, int]:
    """Regimes of both surfaces at the root of ``H`` for a linear tendon (``k`` N/m).

    ``H(F) = F - k (xi + h (v1(F) - v2(F)))`` is increasing and piecewise
    linear, with a kink where a surface changes regime; the root lies in the
    first interval between kinks whose upper end has ``H >= 0``. Returns the
    regimes inside that interval: the active set whose linear equation the
    step then solves exactly.
    """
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
    return st.regimes(rep)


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
    "w_line": ("N", "outgoing wave of the actuator's line end over the last step, 2 Z_line dq1/dt - c_line"),
    "E_line": ("J", "energy delivered by the line to the actuator, int (c_line - Z_line v1) v1 dt"),
    "E_wave": ("J", "energy of the outgoing wave over the next step, w_line^2 dt/(4 Z_line)"),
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

    input_names: ClassVar[tuple[str, ...]] = ("f_a", "f_e", "c_line")
    optional_inputs: ClassVar[tuple[str, ...]] = ("c_line",)   # 0 with Z_line = 0: no line
    output_names: ClassVar[tuple[str, ...]] = tuple(_OUTPUTS)
    feedthrough: ClassVar[dict[str, tuple[str, ...]]] = {}   # outputs are state only
    port_info: ClassVar[dict[str, tuple[str, str]]] = {
        "f_a": ("N", "actuator force f_a (+x toward the environment)"),
        "f_e": ("N", "environment force on the joint; enters eq. 6 as -f_e"),
        "c_line": ("N", "incident wave of the actuator's transmission line; force c_line - Z_line v1 on m1"),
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
        # The step's plain floats: m1, m2, c1, c2, the stiffness k of a linear tendon
        # (0.0 selects the nonlinear solver) and k/2. A LinearTendon's energy k s^2/2 is
        # evaluated with them in the sub-step loop; any other tendon's by its energy().
        k = tendon.k_ref if tendon.linear else 0.0
        self._consts = (p.m1, p.m2, p.c1, p.c2, k, 0.5 * k)
        self._energy = (None if type(tendon) is LinearTendon and not tendon.slack
                        else tendon.energy)
        # Both step laws constant (plain Coulomb/viscous): taken once per dt, not per sub-step.
        self._plain = is_plain_coulomb(self._fr1) and is_plain_coulomb(self._fr2)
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
        self._E_line = self._w = self._E_wave = 0.0       # actuator's line end (teleop_models.line)
        self._c1z = p.c1 + p.Z_line                      # the line's Z v1 is implicit: damping c1 + Z
        self._per_dt: dict[float, tuple] = {}     # dt -> constants of a step (not state)

    def _state_attrs(self) -> tuple[str, ...]:
        return ("_u", "_q1", "_q2", "_v1", "_v2", "_z1", "_z2", "_F", "_reg",
                "_E_a", "_E_e", "_E_damp", "_E_fric1", "_E_fric2", "_E_num",
                "_E_line", "_w", "_E_wave")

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

    # -- outputs (the state ones here; the others from _output_values) ---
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

    def _output_values(self) -> tuple:
        """All outputs (``output_names`` order): ``f_t = k_t(s)``, stretch ``s = q1 - q2``,
        ``E_stored`` = kinetic + tendon + bristle energy, ``E_diss = E_damp + E_fric + E_num``.

        With the step's specialisations: a LinearTendon's force and energy from the
        plain float ``k``; constant step laws store no energy.
        """
        q1, q2, v1, v2 = self._q1, self._q2, self._v1, self._v2
        m1, m2, _, _, k, half_k = self._consts
        s = q1 - q2
        if self._energy is None:
            f_t, U = k * s, half_k * s * s
        else:
            f_t, U = self._tendon.force(s), self._tendon.energy(s)
        E_stored = 0.5 * (m1 * v1 * v1 + m2 * v2 * v2) + U
        if self._plain:
            E_stored = E_stored + 0.0 + 0.0
        else:
            E_stored = E_stored + self._fr1.stored_energy(self._z1) + self._fr2.stored_energy(self._z2)
        E_damp, E_fric1, E_fric2, E_num = self._E_damp, self._E_fric1, self._E_fric2, self._E_num
        return (q1, v1, q2, v2, f_t, s, self._E_a, self._E_e, E_stored,
                E_damp + E_fric1 + E_fric2 + E_num, E_damp, E_fric1 + E_fric2,
                E_fric1, E_fric2, E_num, self._w, self._E_line, self._E_wave)

    # -- time ------------------------------------------------------------
    def _constants(self, dt: float) -> tuple:
        """What a step of ``dt`` s keeps fixed (cached per ``dt``): sub-step count ``n``
        and length ``h`` (s), ``k h`` (N s/m) and, when both step laws are constant,
        their coefficients (:func:`~teleop_models.friction.substep_coefficients`, surface 1
        then 2), else None."""
        n = self.substeps(dt)
        h = dt / n
        m1, m2, c1, c2, k, _ = self._consts
        surfaces = None
        if self._plain:            # is_plain_coulomb: the step law ignores z and v_prev
            surfaces = (substep_coefficients(m1, self._c1z, h, self._fr1.step_law(0.0, 0.0, h))
                        + substep_coefficients(m2, c2, h, self._fr2.step_law(0.0, 0.0, h)))
        per_dt = (n, h, k * h, surfaces)
        if len(self._per_dt) < 16:
            self._per_dt[dt] = per_dt
        return per_dt

    def _advance(self, dt: float) -> None:
        """One step of ``dt`` s: ``n`` implicit sub-steps with ``f_a``, ``f_e`` held.

        Per sub-step (module docstring): each surface's step law ``(f0, c_f,
        r)`` (once per step when both are constant), momenta ``p_i``, the
        tendon force ``F`` (linear tendon: the exact solution for the
        warm-started active set, and if the surfaces' regimes at that ``F``
        are not that set, the set found by :func:`_kink_regimes` and the
        sub-step again; nonlinear tendon: :func:`_solve_nonlinear`), the
        velocities by the soft threshold (:func:`implicit_velocity`), the
        positions, the surface states and the energy books. All on local
        floats; the state is written back once.
        """
        n, h, kh, surfaces = self._per_dt.get(dt) or self._constants(dt)
        m1, m2, c1, c2, k, half_k = self._consts
        hm1, hm2 = 0.5 * m1, 0.5 * m2
        fr1, fr2, energy, plain = self._fr1, self._fr2, self._energy, self._plain
        f_a, f_e = self._u["f_a"], self._u["f_e"]
        cl, Z, c1z = self._u["c_line"], self.params.Z_line, self._c1z
        line = Z > 0.0 or cl != 0.0               # a line end at m1: force c_line - Z v1 (line.py)
        fl = f_a + cl if line else f_a
        q1, q2, v1, v2, z1, z2, F = self._q1, self._q2, self._v1, self._v2, self._z1, self._z2, self._F
        q10, E_line = q1, self._E_line
        E_a, E_e, E_damp = self._E_a, self._E_e, self._E_damp
        E_fric1, E_fric2, E_num = self._E_fric1, self._E_fric2, self._E_num
        s1, s2 = self._reg
        if plain:
            f01, cf1, a1, hr1, ga1, f02, cf2, a2, hr2, ga2 = surfaces
            hfa = h * (fl - f01)
            hfe = h * (f_e + f02)
        linear_U = energy is None        # a LinearTendon: U = k s^2 / 2
        xi = q1 - q2
        U = half_k * xi * xi if linear_U else energy(xi)
        stale, missed_at = True, -1
        for i in range(n):
            if not plain:                # Stribeck level, LuGre: the step laws of this sub-step
                f01, cf1, a1, hr1, ga1 = substep_coefficients(m1, c1z, h, fr1.step_law(z1, v1, h))
                f02, cf2, a2, hr2, ga2 = substep_coefficients(m2, c2, h, fr2.step_law(z2, v2, h))
                hfa = h * (fl - f01)
                hfe = h * (f_e + f02)
                stale = True
            p1 = m1 * v1 + hfa
            p2 = m2 * v2 - hfe
            while True:                  # once, or twice when the warm start misses
                if stale:                # the linear tendon force's terms for the active set
                    g1 = ga1 if s1 else 0.0
                    g2 = ga2 if s2 else 0.0
                    o1, o2 = hr1 * s1, hr2 * s2
                    den = 1.0 + kh * (g1 + g2)
                    stale = False
                if k:                    # root of F = k (xi + h (v1+ - v2+)) on (s1, s2)
                    F = k * (xi + g1 * (p1 - o1) - g2 * (p2 - o2)) / den
                else:
                    F = _solve_nonlinear(_Step(h, xi, a1, p1, hr1, a2, p2, hr2), self._tendon, F)
                hF = h * F
                y1 = p1 - hF
                y2 = p2 + hF
                v1n = implicit_velocity(a1, y1, hr1)   # stuck: exactly 0.0
                v2n = implicit_velocity(a2, y2, hr2)
                t1 = (v1n > 0.0) - (v1n < 0.0)          # the regime each surface is in
                t2 = (v2n > 0.0) - (v2n < 0.0)
                if k and (t1 != s1 or t2 != s2) and missed_at != i:   # the warm start missed:
                    s1, s2 = _kink_regimes(_Step(h, xi, a1, p1, hr1, a2, p2, hr2), k)
                    stale, missed_at = True, i   # again on the active set of the root
                    continue
                break
            # positions and the books, each old value used before it is overwritten
            hv1 = h * v1n
            hv2 = h * v2n
            q1n = q1 + hv1
            E_a += f_a * (q1n - q1)
            if line:
                E_line += line_power(cl, Z, v1n, hv1)
            q1 = q1n
            q2n = q2 + hv2
            E_e += f_e * (q2n - q2)
            q2 = q2n
            xin = q1 - q2
            dv1 = v1n - v1
            dv2 = v2n - v2
            wf1 = friction_work(hv1, v1n, f01, cf1, hr1)
            wf2 = friction_work(hv2, v2n, f02, cf2, hr2)
            if not plain:                # minus the change of the energy a surface stores
                z1, dS1 = surface_update(fr1, z1, v1, v1n, h)
                z2, dS2 = surface_update(fr2, z2, v2, v2n, h)
                wf1 = wf1 - dS1
                wf2 = wf2 - dS2
            v1 = v1n
            v2 = v2n
            Un = half_k * xin * xin if linear_U else energy(xin)
            E_damp += h * (c1 * v1 * v1 + c2 * v2 * v2)
            E_fric1 += wf1
            E_fric2 += wf2
            E_num += kinetic_loss(hm1, dv1) + kinetic_loss(hm2, dv2) + F * (xin - xi) - (Un - U)
            xi = xin
            U = Un
        self._q1, self._q2, self._v1, self._v2, self._z1, self._z2 = q1, q2, v1, v2, z1, z2
        self._F, self._reg = F, (s1, s2)
        if line:
            self._E_line = E_line
            self._w = wave_out(cl, Z, q1 - q10, dt)
            self._E_wave = wave_energy(self._w, Z, dt)
        else:                                     # no line this step: wave_out(0, 0, ...) = 0
            self._w = self._E_wave = 0.0
        self._E_a, self._E_e, self._E_damp = E_a, E_e, E_damp
        self._E_fric1, self._E_fric2, self._E_num = E_fric1, E_fric2, E_num


def _check_friction(name: str, law: FrictionLaw | None, f_c: float) -> FrictionLaw:
    if law is None:
        return CoulombViscous(f_c)
    if not isinstance(law, FrictionLaw):
        raise TypeError(f"TendonJoint: {name} must be a friction law such as CoulombViscous(f_c)"
                        f" or LuGre(...), got {type(law).__name__}")
    return law
