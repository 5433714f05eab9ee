"""Position-tracking teleoperation controller, eq. 2 of Mahvash & Okamura (2007).

One axis of eq. 2 with an optional damping term::

    f_m = -K (x_m - x_s) - B (v_m - v_s)      force on the master (N)
    f_s = -K (x_s - x_m) - B (v_s - v_m)      force on the slave actuator (N)

The proportional term is a virtual spring between the two tips (eq. 2's
local feed-forward terms f_{m,l}, f_{s,l} are separate blocks: the friction
compensator adds f_comp to f_s, eq. 9).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .block import Block
from .params import require_nonnegative

__all__ = ["ControllerParams", "TeleopController"]


@dataclass(frozen=True)
class ControllerParams:
    """Gains of eq. 2 (defaults: eq. 27)."""

    K: float = field(default=10000.0, metadata={"unit": "N/m", "description": "proportional position gain (eq. 2, 27)"})
    B: float = field(default=0.0, metadata={"unit": "N.s/m", "description": "velocity (damping) gain"})

    def __post_init__(self) -> None:
        require_nonnegative("ControllerParams", "K", self.K)
        require_nonnegative("ControllerParams", "B", self.B)


class TeleopController(Block):
    """Algebraic controller of eq. 2 (direct feed-through, no state).

    Besides the forces it integrates the energy it delivers at each port,
    ``E_m = int f_m v_m dt`` and ``E_s = int f_s v_s dt`` (J), with the
    inputs held over each step (rectangle rule at the step start), and the
    virtual spring's energy ``E_spring = K (x_m - x_s)^2 / 2`` (J).
    """

    input_names = ("x_m", "v_m", "x_s", "v_s")
    output_names = ("f_m", "f_s", "E_m", "E_s", "E_spring")
    feedthrough = {"f_m": input_names, "f_s": input_names, "E_spring": ("x_m", "x_s")}
    port_info = {
        "x_m": ("m", "master position"),
        "v_m": ("m/s", "master velocity"),
        "x_s": ("m", "slave actuator position"),
        "v_s": ("m/s", "slave actuator velocity"),
        "f_m": ("N", "force on the master, -K(x_m-x_s)-B(v_m-v_s) (eq. 2)"),
        "f_s": ("N", "force on the slave actuator, -K(x_s-x_m)-B(v_s-v_m) (eq. 2)"),
        "E_m": ("J", "energy delivered to the master, int f_m v_m dt"),
        "E_s": ("J", "energy delivered to the slave actuator, int f_s v_s dt"),
        "E_spring": ("J", "energy of the virtual spring, K (x_m-x_s)^2/2"),
    }

    def __init__(self, params: ControllerParams | None = None) -> None:
        super().__init__()
        self.params = params or ControllerParams()
        self._E_m = 0.0
        self._E_s = 0.0
        # -K, B and K/2 as plain floats (hot path); -K (x_m - x_s) is eq. 2's -K * (...)
        self._neg_K, self._B, self._half_K = -self.params.K, self.params.B, 0.5 * self.params.K

    def _state_attrs(self) -> tuple[str, ...]:
        return ("_u", "_E_m", "_E_s")

    E_m = property(lambda self: self._E_m, doc="energy delivered to the master, int f_m v_m dt (J)")
    E_s = property(lambda self: self._E_s, doc="energy delivered to the slave actuator, int f_s v_s dt (J)")

    def _force(self) -> float:
        """Force on the master (N), ``f_m = -K (x_m - x_s) - B (v_m - v_s)`` (eq. 2)."""
        u = self._u
        return self._neg_K * (u["x_m"] - u["x_s"]) - self._B * (u["v_m"] - u["v_s"])

    def _output_values(self) -> tuple[float, float, float, float, float]:
        """``(f_m, f_s = -f_m, E_m, E_s, E_spring = K (x_m - x_s)^2 / 2)`` (N, N, J, J, J)."""
        u = self._u
        f_m = self._force()
        e = u["x_m"] - u["x_s"]
        return (f_m, -f_m, self._E_m, self._E_s, self._half_K * e * e)

    def _advance(self, dt: float) -> None:
        """Port energies over the step, inputs held: ``E_m += f_m v_m dt``, ``E_s += f_s v_s dt``."""
        f_m = self._force()
        self._E_m += f_m * self._u["v_m"] * dt
        self._E_s -= f_m * self._u["v_s"] * dt
