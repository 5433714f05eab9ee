"""The master manipulator: one mass with damping and friction.

``m x'' + c x' + f_fric = f`` with ``f`` the net applied force (operator
hand plus controller force ``f_m`` of eq. 2, N, positive in +x) and
``f_fric`` any law of :mod:`teleop_models.friction` (default: set-valued
Coulomb, ``f_c``). Integrated by backward Euler (Moreau-Jean) sub-steps with
the force held (ZOH): per sub-step of ``h`` s the new velocity solves
``(m + h c + h c_f) v+ + h r Sign(v+) ∋ m v + h (f - f0)`` exactly (soft
threshold), so the mass sticks with ``v == 0.0`` and ``x`` unchanged to the
bit while ``|f| <= f_c``; then ``x+ = x + h v+``.

Energy books (J), closing to rounding: ``E = E_stored + E_diss`` with
``E = int f v dt`` (each sub-step adds ``f (x+ - x)``), ``E_stored`` =
kinetic + friction-surface (LuGre bristle) energy and ``E_diss`` =
``E_damp`` (``c h v+**2``) + ``E_fric`` (friction work minus bristle energy
change) + ``E_num`` (backward Euler's ``m (v+ - v)**2 / 2 >= 0``).

Two implementations of the step, chosen at construction by the friction
law's exact type: the general one (:meth:`Manipulator._substep`, any law)
and, for a :class:`~teleop_models.friction.CoulombViscous` surface without
Stribeck level (the default), a specialised loop (:meth:`Manipulator._advance`
itself, so the common case costs no dispatch) that does the same floating-point
operations in the same order, so both give the same results to the bit
(``tests/test_fast_manipulator_operator.py``). The outputs are properties
(their definition); :meth:`Manipulator.output_reader` computes all of them
in one call with the same operations.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, ClassVar, Sequence

from .block import Block
from .friction import (CoulombViscous, FrictionLaw, implicit_velocity, is_plain_coulomb,
                       substep_count)
from .params import require_finite, require_nonnegative, require_positive

__all__ = ["ManipulatorParams", "Manipulator"]


@dataclass(frozen=True)
class ManipulatorParams:
    """Master manipulator parameters (defaults: the reference scenario)."""

    m: float = field(default=0.1, metadata={"unit": "kg", "description": "moving mass"})
    c: float = field(default=0.2, metadata={"unit": "N.s/m", "description": "viscous damping"})
    f_c: float = field(default=0.02, metadata={"unit": "N", "description": "Coulomb friction level"})
    max_substep: float = field(default=1e-3, metadata={
        "unit": "s", "description": "longest internal implicit sub-step"})
    omega_h: float = field(default=0.02, metadata={
        "unit": "1", "description": "bound on omega*h for a compliant (LuGre) friction surface"})

    def __post_init__(self) -> None:
        owner = "ManipulatorParams"
        require_positive(owner, "m", self.m)
        require_nonnegative(owner, "c", self.c)
        require_nonnegative(owner, "f_c", self.f_c)
        require_positive(owner, "max_substep", self.max_substep)
        require_positive(owner, "omega_h", self.omega_h)


class Manipulator(Block):
    """Master device: ``m x'' + c x' + f_fric = f`` with exact sticking.

    Parameters
    ----------
    params : ManipulatorParams, optional
        Mass, damping, Coulomb level and sub-step bounds.
    x0 : float
        Initial position (m); the device starts at rest.
    friction : FrictionLaw, optional
        Friction law of the guide; default ``CoulombViscous(params.f_c)``.
        When given it replaces ``params.f_c`` (``params.c`` still applies).

    Notes
    -----
    Sub-steps per communication step ``dt``: the fewest with
    ``h <= max_substep`` and, for a compliant friction law of stiffness
    ``sigma0``, ``sqrt(sigma0/m) h <= omega_h``.
    """

    input_names: ClassVar[tuple[str, ...]] = ("f",)
    output_names: ClassVar[tuple[str, ...]] = (
        "x", "v", "E", "E_kin", "E_stored", "E_diss", "E_damp", "E_fric", "E_num")
    feedthrough: ClassVar[dict[str, tuple[str, ...]]] = {}   # outputs are state only
    port_info: ClassVar[dict[str, tuple[str, str]]] = {
        "f": ("N", "net force applied to the manipulator (+x toward the environment)"),
        "x": ("m", "position"),
        "v": ("m/s", "velocity"),
        "E": ("J", "energy delivered by f, int f v dt"),
        "E_kin": ("J", "kinetic energy m v^2/2"),
        "E_stored": ("J", "kinetic + friction-surface (bristle) energy"),
        "E_diss": ("J", "dissipated energy E_damp + E_fric + E_num (never decreases for Coulomb)"),
        "E_damp": ("J", "energy dissipated by the viscous damping c"),
        "E_fric": ("J", "energy dissipated by friction"),
        "E_num": ("J", "algorithmic dissipation of the implicit integrator, >= 0"),
    }

    def __init__(self, params: ManipulatorParams | None = None, x0: float = 0.0,
                 friction: FrictionLaw | None = None) -> None:
        super().__init__()
        self.params = params or ManipulatorParams()
        require_finite("Manipulator", "x0", x0)
        if friction is None:
            friction = CoulombViscous(self.params.f_c)
        elif not isinstance(friction, FrictionLaw):
            raise TypeError(f"Manipulator: friction must be a friction law such as "
                            f"CoulombViscous(f_c) or LuGre(...), got {type(friction).__name__}")
        self._friction = friction
        omega = math.sqrt(friction.stiffness / self.params.m)
        self._omega = omega
        self._x = float(x0)
        self._v = 0.0
        self._z = friction.initial_state()
        self._E = 0.0
        self._E_damp = 0.0
        self._E_fric = 0.0
        self._E_num = 0.0
        self._fast = _fast_path_applies(friction)   # the step's implementation (module docstring)
        self._per_dt: dict[float, tuple] = {}     # dt -> constants of a step (not state)

    def _state_attrs(self) -> tuple[str, ...]:
        return ("_u", "_x", "_v", "_z", "_E", "_E_damp", "_E_fric", "_E_num")

    @property
    def friction(self) -> FrictionLaw:
        """The friction law of the guide (immutable)."""
        return self._friction

    # -- outputs ---------------------------------------------------------
    @property
    def x(self) -> float:
        return self._x

    @property
    def v(self) -> float:
        return self._v

    @property
    def E(self) -> float:
        return self._E

    @property
    def E_kin(self) -> float:
        return 0.5 * self.params.m * self._v * self._v

    @property
    def E_stored(self) -> float:
        return self.E_kin + self._friction.stored_energy(self._z)

    @property
    def E_damp(self) -> float:
        return self._E_damp

    @property
    def E_fric(self) -> float:
        return self._E_fric

    @property
    def E_num(self) -> float:
        return self._E_num

    @property
    def E_diss(self) -> float:
        return self._E_damp + self._E_fric + self._E_num

    def output_reader(self, names: Sequence[str]) -> Callable[[], tuple]:
        """All outputs (``output_names``, in order) in one call; other ``names``:
        :meth:`Block.output_reader`.

        The values equal the properties to the bit (same operations); a
        Coulomb/viscous surface's ``stored_energy`` is the constant 0.0.
        """
        names = tuple(names)
        if names != self.output_names:
            return super().output_reader(names)
        half_m = 0.5 * self.params.m
        stored_energy = None if self._fast else self._friction.stored_energy

        def read() -> tuple:
            v = self._v
            E_kin = half_m * v * v
            E_surface = 0.0 if stored_energy is None else stored_energy(self._z)
            E_damp, E_fric, E_num = self._E_damp, self._E_fric, self._E_num
            return (self._x, v, self._E, E_kin, E_kin + E_surface, E_damp + E_fric + E_num,
                    E_damp, E_fric, E_num)
        return read

    # -- time ------------------------------------------------------------
    def substeps(self, dt: float) -> int:
        """Number of implicit sub-steps used for a communication step ``dt``."""
        p = self.params
        return substep_count(dt, self._omega, p.omega_h, p.max_substep)

    def _constants(self, dt: float) -> tuple:
        """What a step of ``dt`` s keeps fixed (cached per ``dt``): sub-step count
        ``n`` and length ``h`` (s); for the Coulomb fast path also ``m`` (kg), the
        surface's viscous ``c_f`` (N s/m), ``m/2`` (kg), the effective mass
        ``a = m + h (c + c_f)`` (kg), the friction impulse bound ``h f_c`` and its
        negative (N s) and ``c h`` (kg)."""
        n = self.substeps(dt)
        h = dt / n
        per_dt: tuple = (n, h)
        if self._fast:
            m, c, law = self.params.m, self.params.c, self._friction
            hr = h * law.f_c
            per_dt += (m, law.c, 0.5 * m, m + h * (c + law.c), hr, -hr, c * h)
        if len(self._per_dt) < 16:
            self._per_dt[dt] = per_dt
        return per_dt

    def _advance_general(self, dt: float) -> None:
        """Any friction law: :meth:`_substep` ``n`` times with ``f`` held."""
        n, h = (self._per_dt.get(dt) or self._constants(dt))[:2]
        f = self._u["f"]
        for _ in range(n):
            self._substep(h, f)

    def _advance(self, dt: float) -> None:
        """One step of ``dt`` s: :meth:`_advance_general` specialised to a
        :class:`CoulombViscous` surface without Stribeck level (``_fast``; any
        other law: :meth:`_advance_general`).

        The same floating-point operations in the same order as
        :meth:`_substep` (so the results are equal to the bit), with
        ``step_law = (0, c_f, f_c)`` and what does not change over the step
        hoisted out of the sub-step loop (:meth:`_constants`, ``h (f - 0)``);
        :func:`implicit_velocity` is inlined, ``new_state`` and
        ``stored_energy`` are 0 (so ``E_fric`` adds the friction work alone).
        """
        if not self._fast:
            return self._advance_general(dt)
        n, h, m, cf, half_m, a, hr, nhr, ch = self._per_dt.get(dt) or self._constants(dt)
        f = self._u["f"]
        hf = h * (f - 0.0)
        x, v = self._x, self._v
        E, E_damp, E_fric, E_num = self._E, self._E_damp, self._E_fric, self._E_num
        while n:                                  # the n sub-steps (cheaper than a range)
            n -= 1
            y = m * v + hf
            if y > hr:
                v_new = (y - hr) / a
            elif y < nhr:
                v_new = (y + hr) / a
            else:
                v_new = 0.0                       # stuck: exactly
            hv = h * v_new
            x_new = x + hv
            E += f * (x_new - x)
            E_damp += ch * v_new * v_new
            E_fric += hv * (0.0 + cf * v_new) + hr * abs(v_new)
            E_num += half_m * (v_new - v) ** 2
            x, v = x_new, v_new
        self._x, self._v, self._z = x, v, 0.0
        self._E, self._E_damp, self._E_fric, self._E_num = E, E_damp, E_fric, E_num

    def _substep(self, h: float, f: float) -> None:
        """One implicit sub-step of ``h`` s with any friction law, then the energy books."""
        m, c = self.params.m, self.params.c
        law, x, v, z = self._friction, self._x, self._v, self._z
        f0, cf, r = law.step_law(z, v, h)
        v_new = implicit_velocity(m + h * (c + cf), m * v + h * (f - f0), h * r)
        x_new = x + h * v_new
        z_new = law.new_state(z, v, v_new, h)
        w_fric = h * v_new * (f0 + cf * v_new) + h * r * abs(v_new)
        self._E += f * (x_new - x)
        self._E_damp += c * h * v_new * v_new
        self._E_fric += w_fric - (law.stored_energy(z_new) - law.stored_energy(z))
        self._E_num += 0.5 * m * (v_new - v) ** 2
        self._x, self._v, self._z = x_new, v_new, z_new


def _fast_path_applies(friction: FrictionLaw) -> bool:
    """True when the specialised :meth:`Manipulator._advance` gives the general result: a
    Coulomb/viscous surface without Stribeck level (exact type: a subclass may
    override what the specialised loop inlines)."""
    return is_plain_coulomb(friction)
