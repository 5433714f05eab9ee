"""The human operator's hand: an impedance tracking a reference trajectory.

``f_u = k_h (x_ref - x) + b_h (v_ref - v)`` (N), the force the hand applies
on the master handle, positive in +x (toward the environment).

Trajectories (t in s from the start of the run):

* ``probe``: x_ref = offset + depth/2 (1 - cos(2 pi t / period)); starts at
  rest, reaches ``offset + depth`` at t = period/2 and returns.
* ``sine``:  x_ref = offset + amplitude sin(2 pi t / period).

Time is counted as t = t_base + n * dt (integer steps), never t += dt.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from .block import Block
from .params import require_choice, require_finite, require_nonnegative, require_positive

__all__ = ["OperatorParams", "Operator", "TRAJECTORIES", "reference", "reference_integral"]

TRAJECTORIES = ("probe", "sine")


@dataclass(frozen=True)
class OperatorParams:
    """Hand impedance and reference trajectory (defaults: the reference probe)."""

    k_h: float = field(default=3000.0, metadata={"unit": "N/m", "description": "hand stiffness"})
    b_h: float = field(default=30.0, metadata={"unit": "N.s/m", "description": "hand damping"})
    trajectory: str = field(default="probe", metadata={"unit": "", "description": "probe or sine"})
    depth: float = field(default=0.036, metadata={"unit": "m", "description": "probe stroke"})
    period: float = field(default=4.0, metadata={"unit": "s", "description": "trajectory period"})
    offset: float = field(default=0.0, metadata={"unit": "m", "description": "reference offset"})
    amplitude: float = field(default=0.001, metadata={"unit": "m", "description": "sine amplitude"})

    def __post_init__(self) -> None:
        require_nonnegative("OperatorParams", "k_h", self.k_h)
        require_nonnegative("OperatorParams", "b_h", self.b_h)
        require_choice("OperatorParams", "trajectory", self.trajectory, TRAJECTORIES)
        require_nonnegative("OperatorParams", "depth", self.depth)
        require_positive("OperatorParams", "period", self.period)
        require_finite("OperatorParams", "offset", self.offset)
        require_finite("OperatorParams", "amplitude", self.amplitude)


def reference(params: OperatorParams, t: float) -> tuple[float, float]:
    """Reference position (m) and velocity (m/s) at time ``t`` (s)."""
    w = 2.0 * math.pi / params.period
    if params.trajectory == "probe":
        half = 0.5 * params.depth
        return params.offset + half * (1.0 - math.cos(w * t)), half * w * math.sin(w * t)
    return params.offset + params.amplitude * math.sin(w * t), params.amplitude * w * math.cos(w * t)


def reference_integral(params: OperatorParams, t0: float, t1: float) -> float:
    """Exact integral of the reference position over [t0, t1] (m s)."""
    w = 2.0 * math.pi / params.period
    if params.trajectory == "probe":
        half = 0.5 * params.depth
        return (params.offset + half) * (t1 - t0) - half / w * (math.sin(w * t1) - math.sin(w * t0))
    return params.offset * (t1 - t0) - params.amplitude / w * (math.cos(w * t1) - math.cos(w * t0))


class Operator(Block):
    """Hand impedance tracking :func:`reference`.

    ``E`` (J) is the energy delivered to the handle, ``int f_u v dt``,
    integrated exactly over each step for the inputs ``x``, ``v`` held and
    the reference moving: ``v [k_h (int x_ref dt - x h) + b_h (dx_ref - v h)]``.
    """

    input_names = ("x", "v")
    output_names = ("f_u", "x_ref", "v_ref", "E")
    feedthrough = {"f_u": ("x", "v")}
    port_info = {
        "x": ("m", "handle (master) position"),
        "v": ("m/s", "handle (master) velocity"),
        "f_u": ("N", "hand force on the handle, k_h(x_ref-x)+b_h(v_ref-v)"),
        "x_ref": ("m", "reference position"),
        "v_ref": ("m/s", "reference velocity"),
        "E": ("J", "energy delivered to the handle, int f_u v dt (inputs held)"),
    }

    def __init__(self, params: OperatorParams | None = None, t0: float = 0.0) -> None:
        super().__init__()
        self.params = params or OperatorParams()
        self._t_base = float(t0)
        self._n = 0
        self._h = 0.0
        self._E = 0.0

    @property
    def time(self) -> float:
        """Current time (s): t_base + n * h."""
        return self._t_base + self._n * self._h

    @property
    def x_ref(self) -> float:
        return reference(self.params, self.time)[0]

    @property
    def v_ref(self) -> float:
        return reference(self.params, self.time)[1]

    @property
    def f_u(self) -> float:
        x_ref, v_ref = reference(self.params, self.time)
        return self.params.k_h * (x_ref - self._u["x"]) + self.params.b_h * (v_ref - self._u["v"])

    @property
    def E(self) -> float:
        return self._E

    def _advance(self, dt: float) -> None:
        p, x, v, t0 = self.params, self._u["x"], self._u["v"], self.time
        t1 = t0 + dt
        spring = p.k_h * (reference_integral(p, t0, t1) - x * dt)
        damper = p.b_h * (reference(p, t1)[0] - reference(p, t0)[0] - v * dt)
        self._E += v * (spring + damper)
        if dt != self._h:
            self._t_base, self._n, self._h = self.time, 0, dt
        self._n += 1
