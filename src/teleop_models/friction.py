"""Friction laws for the implicit (Moreau-Jean / backward-Euler) integrators.

The tendon joint (eq. 6 of Mahvash & Okamura 2007) and the master
manipulator take one friction law per friction surface. Every law is a
frozen, validated dataclass with no mutable state of its own; the state
it needs (the LuGre bristle deflection ``z``) is a float held by the
block that owns the surface, so :meth:`Block.get_state` saves it.

Step law (the interface every integrator uses)
----------------------------------------------
Over one implicit step of length ``h`` (s) a surface sliding at the new
velocity ``v+`` (m/s, constant over the step: ``x+ = x + h v+``) applies
the friction force (N, opposing motion, positive in +x)::

    F in f0 + c v+ + r Sign(v+),        Sign(0) = [-1, 1],  c >= 0, r >= 0

``step_law(z, v_prev, h)`` returns the triple ``(f0, c, r)``. The affine
part enters the mass matrix and right-hand side, the set-valued part is
handled exactly by the integrator (a soft threshold, see
:func:`implicit_velocity`), so a stuck surface has ``v+ == 0.0`` exactly and
its position does not change by a single bit. The work done on the surface
over the step is ``h v+ (f0 + c v+) + h r |v+|``; ``new_state`` gives the
state after the step and ``stored_energy`` the energy the surface holds (J),
so dissipation = work - stored-energy change.

The pieces of a sub-step both integrators (the tendon joint's two masses,
the manipulator's one) share, each written once here: the number of
sub-steps (:func:`substep_count`), a mass's coefficients from its surface's
step law (:func:`substep_coefficients`), the new velocity
(:func:`implicit_velocity`), the friction work (:func:`friction_work`), the
surface's new state and stored-energy change (:func:`surface_update`) and
backward Euler's algorithmic dissipation ``m dv**2 / 2``
(:func:`kinetic_loss`).

Laws
----
* :class:`CoulombViscous`: Coulomb level ``f_c`` (eq. 8), viscous ``c``,
  optional static (Stribeck) level ``f_s >= f_c``. Set-valued, exact
  sticking. With Stribeck, the level ``r`` of a step is ``f_s`` when the
  surface was stuck at the step start (``v_prev == 0.0``) and the kinetic
  level ``g(v_prev)`` evaluated at the previous velocity (semi-implicit)
  while it slides. Its ``stored_energy`` is 0.
* :class:`LuGre` (Canudas de Wit et al., IEEE TAC 40(3), 1995): bristle
  state ``z`` with ``dz/dt = v - sigma0 |v| z / g(v)`` and force
  ``F = sigma0 z + sigma1 dz/dt + sigma2 v``. Over a step the rate
  ``a = sigma0 |v_prev| / g(v_prev)`` is taken at the previous velocity
  (semi-implicit) and ``z`` is integrated *exactly* for the constant
  ``v+`` (exponential solution, never forward Euler, stable for any ``h``);
  the step force is the exact time average of ``F`` over the step, which is
  affine in ``v+`` (so ``r = 0``). Constant-velocity steady state is exact:
  ``F = g(v) sgn(v) + sigma2 v``. Bristle energy ``sigma0 z**2 / 2``; the
  sigma0 part dissipates ``int sigma0 a z**2 dt >= 0`` exactly; the sigma1
  part ``sigma1 dz v`` can be negative (a property of the LuGre model
  itself: it is passive only while ``sigma1 |v| <= 4 g(v)``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

from .params import require_nonnegative, require_positive

__all__ = [
    "FrictionLaw",
    "CoulombViscous",
    "LuGre",
    "is_plain_coulomb",
    "implicit_velocity",
    "stribeck_level",
    "substep_count",
    "substep_coefficients",
    "friction_work",
    "surface_update",
    "kinetic_loss",
]


@runtime_checkable
class FrictionLaw(Protocol):
    """What an integrator needs from a friction surface (see module docstring)."""

    @property
    def stiffness(self) -> float:
        """Presliding stiffness (N/m) for choosing sub-steps (0: none)."""
        ...

    def initial_state(self) -> float:
        """State of the surface at rest, unloaded."""
        ...

    def step_law(self, z: float, v_prev: float, h: float) -> tuple[float, float, float]:
        """``(f0, c, r)``: force ``F in f0 + c v+ + r Sign(v+)`` over a step."""
        ...

    def new_state(self, z: float, v_prev: float, v_new: float, h: float) -> float:
        """State after a step of ``h`` s at velocity ``v_new``."""
        ...

    def stored_energy(self, z: float) -> float:
        """Energy held by the surface in state ``z`` (J)."""
        ...


def implicit_velocity(a: float, y: float, hr: float) -> float:
    """New velocity of an implicit step with a set-valued Coulomb term.

    Solves ``a v + hr Sign(v) ∋ y`` for ``v`` (the soft threshold), i.e.
    ``min_v a v**2 / 2 - y v + hr |v|``.

    Parameters
    ----------
    a : float
        Effective mass ``m + h c`` (kg), > 0.
    y : float
        Momentum-like right-hand side ``m v + h f_smooth`` (N s).
    hr : float
        Friction impulse bound ``h r`` (N s), >= 0.

    Returns
    -------
    float
        ``(y - hr)/a`` if ``y > hr``, ``(y + hr)/a`` if ``y < -hr``, else
        exactly ``0.0`` (stuck).
    """
    if y > hr:
        return (y - hr) / a
    if y < -hr:
        return (y + hr) / a
    return 0.0


def substep_coefficients(m: float, c: float, h: float,
                         law: tuple[float, float, float]) -> tuple[float, float, float, float, float]:
    """Coefficients of one mass and its friction surface over a sub-step of ``h`` s.

    From the step law ``law = (f0, c_f, r)`` (N, N s/m, N) of the surface
    and the mass ``m`` (kg) with its damping ``c`` (N s/m): ``(f0, c_f, a,
    h r, h / a)`` with the effective mass ``a = m + h (c + c_f)`` (kg) of the
    backward Euler line ``a v+ + h r Sign(v+) ∋ m v + h (f - f0)``, the
    friction impulse bound ``h r`` (N s) and ``h / a`` (s/kg).
    """
    f0, cf, r = law
    a = m + h * (c + cf)
    return f0, cf, a, h * r, h / a


def friction_work(hv: float, v_new: float, f0: float, cf: float, hr: float) -> float:
    """Work done on a surface over a sub-step (J): ``h v+ (f0 + c_f v+) + h r |v+|``.

    ``hv = h v+`` is the sub-step's displacement (m), ``f0``, ``cf`` and
    ``hr`` the surface's coefficients (:func:`substep_coefficients`). The
    friction dissipation of the sub-step is this work minus the change of
    the energy the surface stores (:func:`surface_update`).
    """
    return hv * (f0 + cf * v_new) + hr * abs(v_new)


def surface_update(law: FrictionLaw, z: float, v: float, v_new: float,
                   h: float) -> tuple[float, float]:
    """``(z+, dS)``: a surface's state after a sub-step of ``h`` s from the velocity
    ``v`` to ``v_new`` (m/s), and the change of its stored energy (J)."""
    z_new = law.new_state(z, v, v_new, h)
    return z_new, law.stored_energy(z_new) - law.stored_energy(z)


def kinetic_loss(half_m: float, dv: float) -> float:
    """Backward Euler's algorithmic dissipation of one mass over a sub-step (J), >= 0.

    ``m dv**2 / 2`` for the velocity change ``dv`` (m/s), with ``half_m =
    m / 2`` (kg): the kinetic energy an implicit step removes beyond the
    physics (eq. 6's masses; the manipulator's).
    """
    return half_m * dv * dv


def substep_count(dt: float, omega: float, omega_h: float, max_substep: float) -> int:
    """Number of equal implicit sub-steps in a communication step ``dt`` (s).

    The smallest ``n >= 1`` with ``omega * dt / n <= omega_h`` (accuracy of
    the fastest oscillation, ``omega`` in rad/s; backward Euler's relative
    frequency error is about ``(omega h)**2 / 3`` and its amplitude loss
    ``(omega h)**2 / 2`` per sub-step) and ``dt / n <= max_substep`` (s).
    """
    n = max(1, math.ceil(dt / max_substep * (1.0 - 1e-12)))
    if omega > 0.0:
        n = max(n, math.ceil(dt * omega / omega_h * (1.0 - 1e-12)))
    return n


def stribeck_level(v: float, f_c: float, f_s: float, v_s: float) -> float:
    """Stribeck curve ``g(v) = f_c + (f_s - f_c) exp(-(v/v_s)**2)`` (N)."""
    if f_s == f_c:
        return f_c
    u = v / v_s
    return f_c + (f_s - f_c) * math.exp(-u * u)


def _check_levels(owner: str, f_c: float, f_s: float | None, v_s: float) -> None:
    require_nonnegative(owner, "f_c", f_c)
    if f_s is not None:
        require_nonnegative(owner, "f_s", f_s)
        if f_s < f_c:
            raise ValueError(f"{owner}: parameter f_s = {f_s!r} (static level) must be >= "
                             f"f_c = {f_c!r} (Coulomb level); use f_s=None for no Stribeck effect")
    require_positive(owner, "v_s", v_s)


@dataclass(frozen=True)
class CoulombViscous:
    """Set-valued Coulomb friction with viscous part and optional Stribeck level.

    ``F in c v + g(v) Sign(v)`` with ``g(v) = f_c + (f_s - f_c)
    exp(-(v/v_s)**2)`` (eq. 8 of the paper when ``c = 0`` and no ``f_s``).
    While stuck the force may take any value in ``[-f_s, f_s]``.

    Parameters
    ----------
    f_c : float
        Coulomb (kinetic) friction level (N), >= 0.
    c : float
        Viscous coefficient of the surface (N s/m), >= 0.
    f_s : float or None
        Static (breakaway) level (N), >= f_c; None: no Stribeck effect.
    v_s : float
        Stribeck velocity (m/s), > 0 (used only with ``f_s``).
    """

    f_c: float = field(metadata={"unit": "N", "description": "Coulomb (kinetic) friction level"})
    c: float = field(default=0.0, metadata={"unit": "N.s/m", "description": "viscous friction coefficient"})
    f_s: float | None = field(default=None, metadata={"unit": "N", "description": "static (Stribeck) level >= f_c; None: none"})
    v_s: float = field(default=1e-3, metadata={"unit": "m/s", "description": "Stribeck velocity"})

    def __post_init__(self) -> None:
        _check_levels("CoulombViscous", self.f_c, self.f_s, self.v_s)
        require_nonnegative("CoulombViscous", "c", self.c)

    @property
    def f_static(self) -> float:
        """Breakaway level (N): ``f_s`` or ``f_c``."""
        return self.f_c if self.f_s is None else self.f_s

    @property
    def stiffness(self) -> float:
        """No presliding compliance: 0 N/m."""
        return 0.0

    def level(self, v: float) -> float:
        """Kinetic friction level ``g(v)`` at velocity ``v`` (N)."""
        if self.f_s is None:
            return self.f_c
        return stribeck_level(v, self.f_c, self.f_s, self.v_s)

    def initial_state(self) -> float:
        """No internal state: 0.0."""
        return 0.0

    def step_law(self, z: float, v_prev: float, h: float) -> tuple[float, float, float]:
        """``(0, c, r)`` with ``r = f_s`` if stuck (``v_prev == 0``) else ``g(v_prev)``."""
        if self.f_s is None:
            return 0.0, self.c, self.f_c
        r = self.f_s if v_prev == 0.0 else stribeck_level(v_prev, self.f_c, self.f_s, self.v_s)
        return 0.0, self.c, r

    def new_state(self, z: float, v_prev: float, v_new: float, h: float) -> float:
        """No internal state: 0.0."""
        return 0.0

    def stored_energy(self, z: float) -> float:
        """A Coulomb surface stores nothing: 0 J."""
        return 0.0


def is_plain_coulomb(law: FrictionLaw) -> bool:
    """True for exactly a :class:`CoulombViscous` law without Stribeck level.

    Its step law ``(0, c, f_c)`` depends on neither the state nor the previous
    velocity, and it has no state and stores no energy, so the models' steps
    take its ``step_law`` once per communication step and skip its
    ``new_state``/``stored_energy``. A subclass may override them, so only the
    exact type qualifies.
    """
    return type(law) is CoulombViscous and law.f_s is None


def _phi_psi(x: float) -> tuple[float, float, float]:
    """``exp(-x)``, ``phi = (1 - e^-x)/x`` and ``psi = (x - 1 + e^-x)/x**2``.

    ``phi(0) = 1``, ``psi(0) = 1/2``; ``psi`` by its series for small ``x``
    (no cancellation).
    """
    if x == 0.0:
        return 1.0, 1.0, 0.5
    em1 = math.expm1(-x)
    phi = -em1 / x
    if x < 0.1:
        # psi = sum_{n>=2} (-x)**(n-2)/n!, 8 terms: error < x**8/10! < 3e-15
        term, psi = 0.5, 0.0
        for n in range(2, 10):
            psi += term
            term *= -x / (n + 1)
        return 1.0 + em1, phi, psi
    return 1.0 + em1, phi, (x + em1) / (x * x)


@dataclass(frozen=True)
class LuGre:
    """LuGre dynamic friction (Canudas de Wit et al. 1995).

    ``dz/dt = v - sigma0 |v| z / g(v)``,
    ``F = sigma0 z + sigma1 dz/dt + sigma2 v``,
    ``g(v) = f_c + (f_s - f_c) exp(-(v/v_s)**2)``. Steady state at constant
    ``v``: ``F = g(v) sgn(v) + sigma2 v``. See the module docstring for the
    exact-exponential step.

    Parameters
    ----------
    sigma0 : float
        Bristle stiffness (N/m), > 0.
    sigma1 : float
        Bristle damping (N s/m), >= 0.
    sigma2 : float
        Viscous coefficient (N s/m), >= 0.
    f_c : float
        Coulomb level (N), > 0.
    f_s : float or None
        Static level (N), >= f_c; None means ``f_c``.
    v_s : float
        Stribeck velocity (m/s), > 0.
    """

    sigma0: float = field(metadata={"unit": "N/m", "description": "bristle stiffness"})
    sigma1: float = field(metadata={"unit": "N.s/m", "description": "bristle damping"})
    sigma2: float = field(metadata={"unit": "N.s/m", "description": "viscous friction coefficient"})
    f_c: float = field(metadata={"unit": "N", "description": "Coulomb friction level"})
    f_s: float | None = field(default=None, metadata={"unit": "N", "description": "static (Stribeck) level >= f_c; None: f_c"})
    v_s: float = field(default=1e-3, metadata={"unit": "m/s", "description": "Stribeck velocity"})

    def __post_init__(self) -> None:
        _check_levels("LuGre", self.f_c, self.f_s, self.v_s)
        require_positive("LuGre", "f_c", self.f_c)
        require_positive("LuGre", "sigma0", self.sigma0)
        require_nonnegative("LuGre", "sigma1", self.sigma1)
        require_nonnegative("LuGre", "sigma2", self.sigma2)

    @property
    def stiffness(self) -> float:
        """Presliding (bristle) stiffness ``sigma0`` (N/m)."""
        return self.sigma0

    def level(self, v: float) -> float:
        """``g(v)`` (N)."""
        f_s = self.f_c if self.f_s is None else self.f_s
        return stribeck_level(v, self.f_c, f_s, self.v_s)

    def steady_force(self, v: float) -> float:
        """Steady-state friction at constant velocity ``v``: ``g(v) sgn v + sigma2 v`` (N)."""
        if v == 0.0:
            return 0.0
        return math.copysign(self.level(v), v) + self.sigma2 * v

    def initial_state(self) -> float:
        """Undeflected bristles: ``z = 0``."""
        return 0.0

    def _rate(self, v_prev: float, h: float) -> float:
        """``x = a h = sigma0 |v_prev| h / g(v_prev)`` (dimensionless)."""
        return self.sigma0 * abs(v_prev) * h / self.level(v_prev)

    def step_law(self, z: float, v_prev: float, h: float) -> tuple[float, float, float]:
        """Exact step-average force ``f0 + c v+`` (no set-valued part)."""
        x = self._rate(v_prev, h)
        _, phi, psi = _phi_psi(x)
        # z(t) exact for constant v+ and rate a = x/h:
        #   z+ = z e^-x + v+ h phi,   mean z = z phi + v+ h psi
        # mean F = sigma0 mean z + sigma1 (z+ - z)/h + sigma2 v+
        f0 = z * phi * (self.sigma0 - self.sigma1 * x / h)
        c = self.sigma0 * h * psi + self.sigma1 * phi + self.sigma2
        return f0, c, 0.0

    def new_state(self, z: float, v_prev: float, v_new: float, h: float) -> float:
        """``z+ = z e^-x + v+ h phi(x)``: exact for constant ``v+``."""
        e, phi, _ = _phi_psi(self._rate(v_prev, h))
        return z * e + v_new * h * phi

    def stored_energy(self, z: float) -> float:
        """Bristle energy ``sigma0 z**2 / 2`` (J)."""
        return 0.5 * self.sigma0 * z * z
