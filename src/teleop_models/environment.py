"""Unilateral environments the slave joint probes: free space, Kelvin-Voigt, Hunt-Crossley.

Penetration ``d = x - x_wall`` (m, positive inside the environment, which
lies in +x). The environment force ``f_e`` (N) is the force it applies on
the joint, counted positive when it pushes back toward -x, as in eq. 6
(``m2 q2'' = f_t - f_e - ...``). It is unilateral: ``f_e >= 0`` always (it
never pulls) and ``f_e = 0`` for ``d <= 0``.

* ``free``:          f_e = 0
* ``kelvin_voigt``:  f_e = max(0, k d + b v)
* ``hunt_crossley``: f_e = max(0, k d^n + b d^n v)     (Hunt & Crossley 1975)

The reference foam is Hunt-Crossley with k = 1000, b = 50, n = 1.5, about
3.7 N at the reference probe's 26 mm commanded depth.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .block import Block
from .params import require_choice, require_finite, require_nonnegative, require_positive

__all__ = ["EnvironmentParams", "Environment", "ENVIRONMENT_MODELS"]

ENVIRONMENT_MODELS = ("free", "kelvin_voigt", "hunt_crossley")


@dataclass(frozen=True)
class EnvironmentParams:
    """Parameters of the environment (defaults: the reference foam)."""

    model: str = field(default="hunt_crossley", metadata={"unit": "", "description": "environment model",
                                                          "choices": ENVIRONMENT_MODELS})
    x_wall: float = field(default=0.01, metadata={"unit": "m", "description": "surface position; contact for x > x_wall"})
    k: float = field(default=1000.0, metadata={"unit": "N/m", "description": "stiffness (N/m^n for hunt_crossley)"})
    b: float = field(default=50.0, metadata={"unit": "N.s/m", "description": "damping (N.s/m^(n+1) for hunt_crossley)"})
    n: float = field(default=1.5, metadata={"unit": "1", "description": "Hunt-Crossley exponent"})

    def __post_init__(self) -> None:
        require_choice("EnvironmentParams", "model", self.model, ENVIRONMENT_MODELS)
        require_finite("EnvironmentParams", "x_wall", self.x_wall)
        require_nonnegative("EnvironmentParams", "k", self.k)
        require_nonnegative("EnvironmentParams", "b", self.b)
        require_positive("EnvironmentParams", "n", self.n)


class Environment(Block):
    """A memoryless unilateral environment with an energy account.

    ``E`` (J) is the energy absorbed, ``int f_e v dt``, split as the elastic
    potential of the current penetration (exact: ``k d^2/2`` or
    ``k d^(n+1)/(n+1)``) plus the dissipated part, ``int (f_e - f_el) v dt``,
    integrated over each step with the inputs held (rectangle rule). For a
    purely elastic environment ``E`` is therefore exact whatever the step.
    """

    input_names = ("x", "v")
    output_names = ("f_e", "E", "d")
    feedthrough = {"f_e": ("x", "v"), "E": ("x",), "d": ("x",)}
    port_info = {
        "x": ("m", "position of the probing point"),
        "v": ("m/s", "velocity of the probing point"),
        "f_e": ("N", "force on the probe, >= 0, pushing toward -x"),
        "E": ("J", "energy absorbed by the environment, int f_e v dt"),
        "d": ("m", "penetration x - x_wall (negative: no contact)"),
    }

    def __init__(self, params: EnvironmentParams | None = None) -> None:
        super().__init__()
        self.params = params or EnvironmentParams()
        self._E_diss = 0.0
        # the model choice resolved once, the parameters as plain floats (hot path)
        p = self.params
        self._free = p.model == "free"
        self._kelvin_voigt = p.model == "kelvin_voigt"
        self._x_wall, self._k, self._b, self._n = p.x_wall, p.k, p.b, p.n
        self._half_k, self._n1 = 0.5 * p.k, p.n + 1.0

    def _state_attrs(self) -> tuple[str, ...]:
        return ("_u", "_E_diss")

    # -- force law ---------------------------------------------------------
    def _law(self, d: float, v: float) -> tuple[float, float, float]:
        """``(f_e, f_el, U)`` at penetration ``d`` (m), velocity ``v`` (m/s): total and
        elastic force (N) and the elastic potential (J).

        ``f_el = k d`` (Kelvin-Voigt) or ``k d^n`` (Hunt-Crossley), damping
        ``b v`` or ``b d^n v``, ``f_e = max(0, f_el + damping)``,
        ``U = k d^2/2`` or ``k d^(n+1)/(n+1)``; all 0 out of contact
        (``d <= 0``) and in free space.
        """
        if d <= 0.0 or self._free:
            return 0.0, 0.0, 0.0
        if self._kelvin_voigt:
            elastic, damping, potential = self._k * d, self._b * v, self._half_k * d * d
        else:
            dn = d ** self._n
            elastic, damping = self._k * dn, self._b * dn * v
            potential = self._k * d ** self._n1 / self._n1
        total = elastic + damping
        return (total if total > 0.0 else 0.0), elastic, potential     # max(0.0, total)

    def force(self, x: float, v: float) -> float:
        """Environment force (N) at position ``x`` (m) and velocity ``v`` (m/s)."""
        return self._law(x - self._x_wall, v)[0]

    # -- ports -----------------------------------------------------------
    def _output_values(self) -> tuple[float, float, float]:
        """``(f_e, E, d)``: force (N), absorbed energy (J: the elastic potential plus
        the dissipated part), both from :meth:`_law`, and penetration ``d = x - x_wall`` (m)."""
        u = self._u
        d = u["x"] - self._x_wall
        f_e, _, potential = self._law(d, u["v"])
        return f_e, potential + self._E_diss, d

    def _advance(self, dt: float) -> None:
        """``E_diss += (f_e - f_el) v dt`` with the inputs held (rectangle rule)."""
        v = self._u["v"]
        f_e, elastic, _ = self._law(self._u["x"] - self._x_wall, v)
        self._E_diss += (f_e - elastic) * v * dt
