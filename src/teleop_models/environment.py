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

    model: str = field(default="hunt_crossley", metadata={"unit": "", "description": "free, kelvin_voigt or hunt_crossley"})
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

    # -- force law -------------------------------------------------------
    def _elastic(self, d: float) -> float:
        p = self.params
        if d <= 0.0 or p.model == "free":
            return 0.0
        return p.k * d if p.model == "kelvin_voigt" else p.k * d ** p.n

    def _potential(self, d: float) -> float:
        p = self.params
        if d <= 0.0 or p.model == "free":
            return 0.0
        if p.model == "kelvin_voigt":
            return 0.5 * p.k * d * d
        return p.k * d ** (p.n + 1.0) / (p.n + 1.0)

    def force(self, x: float, v: float) -> float:
        """Environment force (N) at position ``x`` (m) and velocity ``v`` (m/s)."""
        p = self.params
        d = x - p.x_wall
        if d <= 0.0 or p.model == "free":
            return 0.0
        damping = p.b * v if p.model == "kelvin_voigt" else p.b * d ** p.n * v
        return max(0.0, self._elastic(d) + damping)

    # -- ports -----------------------------------------------------------
    @property
    def d(self) -> float:
        return self._u["x"] - self.params.x_wall

    @property
    def f_e(self) -> float:
        return self.force(self._u["x"], self._u["v"])

    @property
    def E(self) -> float:
        return self._potential(self.d) + self._E_diss

    def _advance(self, dt: float) -> None:
        x, v = self._u["x"], self._u["v"]
        self._E_diss += (self.force(x, v) - self._elastic(x - self.params.x_wall)) * v * dt
