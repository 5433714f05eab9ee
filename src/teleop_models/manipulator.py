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
change) + ``E_num`` (backward Euler's ``m (v+ - v)**2 / 2 >= 0``). The
sub-step's coefficients, friction work, surface update and ``E_num`` are the
tendon joint's: :func:`~teleop_models.friction.substep_coefficients`,
:func:`~teleop_models.friction.friction_work`,
:func:`~teleop_models.friction.surface_update`,
:func:`~teleop_models.friction.kinetic_loss`.

Transmission-line end (:mod:`teleop_models.line`, off with ``Z_line = 0``):
the line force ``c_line - Z_line v+`` is applied inside each sub-step, its
``Z_line`` as implicit damping, ``E_line`` adds ``(c_line - Z_line v+) (x+ - x)``
and the books read ``E + E_line = E_stored + E_diss``; ``w_line`` is the
outgoing wave of the step, ``E_wave`` its energy.

One implementation of the step (:meth:`Manipulator._advance`) serves every
law: a law whose step law is constant (a
:class:`~teleop_models.friction.CoulombViscous` surface without Stribeck
level, the default; :func:`~teleop_models.friction.is_plain_coulomb`) gives
its coefficients once per communication step, any other law per sub-step,
with its state and stored energy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

from .block import Block
from .friction import (CoulombViscous, FrictionLaw, friction_work, implicit_velocity,
                       is_plain_coulomb, kinetic_loss, substep_coefficients, substep_count,
                       surface_update)
from .line import line_power, wave_energy, wave_out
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
    Z_line: float = field(default=0.0, metadata={
        "unit": "N.s/m", "description": "impedance of a transmission line at the port c_line/w_line (0: off)"})

    def __post_init__(self) -> None:
        owner = "ManipulatorParams"
        require_positive(owner, "m", self.m)
        require_nonnegative(owner, "c", self.c)
        require_nonnegative(owner, "f_c", self.f_c)
        require_positive(owner, "max_substep", self.max_substep)
        require_positive(owner, "omega_h", self.omega_h)
        require_nonnegative(owner, "Z_line", self.Z_line)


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

    input_names: ClassVar[tuple[str, ...]] = ("f", "c_line")
    optional_inputs: ClassVar[tuple[str, ...]] = ("c_line",)   # 0 with Z_line = 0: no line
    output_names: ClassVar[tuple[str, ...]] = (
        "x", "v", "E", "E_kin", "E_stored", "E_diss", "E_damp", "E_fric", "E_num",
        "w_line", "E_line", "E_wave")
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
        "c_line": ("N", "incident wave of the transmission line; line force c_line - Z_line v"),
        "w_line": ("N", "outgoing wave of the last step, 2 Z_line dx/dt - c_line"),
        "E_line": ("J", "energy delivered by the line, int (c_line - Z_line v) v dt"),
        "E_wave": ("J", "energy of the outgoing wave over the next step, w_line^2 dt/(4 Z_line)"),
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
        self._E_line = self._w = self._E_wave = 0.0       # transmission-line end (teleop_models.line)
        self._cz = self.params.c + self.params.Z_line     # the line's Z v is implicit: damping c + Z
        self._plain = is_plain_coulomb(friction)    # constant step law: once per dt
        self._half_m = 0.5 * self.params.m
        self._per_dt: dict[float, tuple] = {}     # dt -> constants of a step (not state)

    def _state_attrs(self) -> tuple[str, ...]:
        return ("_u", "_x", "_v", "_z", "_E", "_E_damp", "_E_fric", "_E_num",
                "_E_line", "_w", "_E_wave")

    @property
    def friction(self) -> FrictionLaw:
        """The friction law of the guide (immutable)."""
        return self._friction

    # -- outputs (the state ones here; the others from _output_values) ---
    x = property(lambda self: self._x, doc="position (m)")
    v = property(lambda self: self._v, doc="velocity (m/s)")
    E = property(lambda self: self._E, doc="energy delivered by f, int f v dt (J)")
    E_damp = property(lambda self: self._E_damp, doc="viscous dissipation (J)")
    E_fric = property(lambda self: self._E_fric, doc="friction dissipation (J)")
    E_num = property(lambda self: self._E_num, doc="integrator dissipation (J)")

    def _output_values(self) -> tuple:
        """All outputs (``output_names`` order): ``E_kin = m v^2/2``, ``E_stored = E_kin``
        + the surface's stored energy, ``E_diss = E_damp + E_fric + E_num``."""
        v = self._v
        E_kin = self._half_m * v * v
        # a constant step law (is_plain_coulomb) stores no energy
        E_stored = E_kin + (0.0 if self._plain else self._friction.stored_energy(self._z))
        E_damp, E_fric, E_num = self._E_damp, self._E_fric, self._E_num
        return (self._x, v, self._E, E_kin, E_stored, E_damp + E_fric + E_num, E_damp, E_fric, E_num,
                self._w, self._E_line, self._E_wave)

    # -- time ------------------------------------------------------------
    def substeps(self, dt: float) -> int:
        """Number of implicit sub-steps used for a communication step ``dt``."""
        p = self.params
        return substep_count(dt, self._omega, p.omega_h, p.max_substep)

    def _constants(self, dt: float) -> tuple:
        """What a step of ``dt`` s keeps fixed (cached per ``dt``): sub-step count ``n``,
        length ``h`` (s), ``c h`` (kg), ``m/2`` (kg) and, for a constant step law, its
        coefficients (:func:`~teleop_models.friction.substep_coefficients`), else None."""
        n = self.substeps(dt)
        h = dt / n
        m, c = self.params.m, self.params.c
        law = (substep_coefficients(m, self._cz, h, self._friction.step_law(0.0, 0.0, h))
               if self._plain else None)
        per_dt = (n, h, c * h, 0.5 * m, law)
        if len(self._per_dt) < 16:
            self._per_dt[dt] = per_dt
        return per_dt

    def _advance(self, dt: float) -> None:
        """One step of ``dt`` s: ``n`` implicit sub-steps with ``f`` held.

        Per sub-step: the law's step law ``(f0, c_f, r)`` (once per step when
        it is constant), the new velocity by the soft threshold
        (:func:`implicit_velocity`), the position, the surface state and the
        energy books (module docstring). All on local floats; the state is
        written back once.
        """
        n, h, ch, half_m, surface = self._per_dt.get(dt) or self._constants(dt)
        m, c, law = self.params.m, self._cz, self._friction
        plain = surface is not None
        f = self._u["f"]
        cl, Z = self._u["c_line"], self.params.Z_line
        line = Z > 0.0 or cl != 0.0               # a line end: force c_line - Z v (line.py)
        fl = f + cl if line else f
        x, v, z = self._x, self._v, self._z
        x0, E_line = x, self._E_line
        E, E_damp, E_fric, E_num = self._E, self._E_damp, self._E_fric, self._E_num
        if plain:
            f0, cf, a, hr, _ = surface
            hf = h * (fl - f0)
        dS = 0.0                                  # stored-energy change (0: constant law)
        while n:                                  # the n sub-steps (cheaper than a range)
            n -= 1
            if not plain:                         # Stribeck level, LuGre: this sub-step's law
                f0, cf, a, hr, _ = substep_coefficients(m, c, h, law.step_law(z, v, h))
                hf = h * (fl - f0)
            v_new = implicit_velocity(a, m * v + hf, hr)
            hv = h * v_new
            x_new = x + hv
            if not plain:
                z, dS = surface_update(law, z, v, v_new, h)
            E += f * (x_new - x)
            E_damp += ch * v_new * v_new
            E_fric += friction_work(hv, v_new, f0, cf, hr) - dS
            E_num += kinetic_loss(half_m, v_new - v)
            if line:
                E_line += line_power(cl, Z, v_new, hv)
            x, v = x_new, v_new
        self._x, self._v, self._z = x, v, z
        if line:
            self._E_line = E_line
            self._w = wave_out(cl, Z, x - x0, dt)
            self._E_wave = wave_energy(self._w, Z, dt)
        else:                                     # no line this step: wave_out(0, 0, ...) = 0
            self._w = self._E_wave = 0.0
        self._E, self._E_damp, self._E_fric, self._E_num = E, E_damp, E_fric, E_num

