"""The human operator's hand: an impedance tracking a reference trajectory.

``f_u = k_h (x_ref - x) + b_h (v_ref - v)`` (N), the force the hand applies
on the master handle, positive in +x (toward the environment).

Trajectories (t in s from the start of the run):

* ``probe``: x_ref = offset + depth/2 (1 - cos(2 pi t / period)); starts at
  rest, reaches ``offset + depth`` at t = period/2 and returns.
* ``sine``:  x_ref = offset + amplitude sin(2 pi t / period).
* ``tap``: in every period one probe stroke of depth ``depth`` lasting the
  first tenth of the period (``TAP_FRACTION``), at rest at ``offset`` for
  the other nine tenths: with ``tau = t - period floor(t / period)`` and
  ``T_tap = period / 10``, x_ref = offset + depth/2 (1 - cos(2 pi tau / T_tap))
  for tau < T_tap, x_ref = offset (v_ref = 0) after it. Position and
  velocity are continuous; the hand taps the environment and dwells.

Time is counted as t = t_base + n * dt (integer steps), never t += dt.

One implementation of the trajectory (``_Trajectory``: the trajectory choice
and its constants resolved once) serves :func:`reference`,
:func:`reference_integral` and :class:`Operator`, which caches the reference
at its current time (``cos``/``sin`` at a step's end are the next step's
start values).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from .block import Block
from .params import require_choice, require_finite, require_nonnegative, require_positive

__all__ = ["OperatorParams", "Operator", "TRAJECTORIES", "TAP_FRACTION", "reference",
           "reference_integral"]

TRAJECTORIES = ("probe", "sine", "tap")

#: The share of the period a ``tap`` stroke lasts (1); the rest is a dwell at ``offset``.
TAP_FRACTION = 0.1


@dataclass(frozen=True)
class OperatorParams:
    """Hand impedance and reference trajectory (defaults: the reference probe)."""

    k_h: float = field(default=3000.0, metadata={"unit": "N/m", "description": "hand stiffness"})
    b_h: float = field(default=30.0, metadata={"unit": "N.s/m", "description": "hand damping"})
    trajectory: str = field(default="probe", metadata={"unit": "", "description": "reference trajectory",
                                                       "choices": TRAJECTORIES})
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
    """Reference position (m) and velocity (m/s) at time ``t`` (s).

    ``probe``: ``offset + depth/2 (1 - cos w t)``, ``depth/2 w sin w t``;
    ``sine``: ``offset + amplitude sin w t``, ``amplitude w cos w t``;
    ``w = 2 pi / period``; ``tap``: the module docstring's stroke and dwell.
    """
    return _Trajectory(params).at(t)[2:]


def reference_integral(params: OperatorParams, t0: float, t1: float) -> float:
    """Exact integral of the reference position over [t0, t1] (m s)."""
    trajectory = _Trajectory(params)
    return trajectory.integral(trajectory.at(t0), trajectory.at(t1))


class _Trajectory:
    """The reference trajectory of one ``params`` (:func:`reference`,
    :func:`reference_integral` and :class:`Operator` use it), constants precomputed.

    ``at(t)`` returns ``(t, p, x_ref, v_ref)``: time (s), the primitive's
    trigonometric term ``p`` (``sin(w t)`` for probe, ``cos(w t)`` for sine;
    for tap the primitive ``int_0^t x_ref dt`` itself, m s), reference
    position (m) and velocity (m/s). The integral of ``x_ref`` over
    ``[t0, t1]`` is ``lin (t1 - t0) - amp (p1 - p0)`` (m s; tap: ``lin = 0``,
    ``amp = -1``).
    """

    __slots__ = ("w", "probe", "tap", "offset", "scale", "v_scale", "lin", "amp", "period",
                 "t_tap", "per_period")

    def __init__(self, params: OperatorParams) -> None:
        self.w = w = 2.0 * math.pi / params.period
        self.probe = params.trajectory == "probe"
        self.tap = params.trajectory == "tap"
        self.offset = params.offset
        if self.tap:
            self.period = params.period
            self.t_tap = t_tap = TAP_FRACTION * params.period
            self.w = w = 2.0 * math.pi / t_tap
            half = 0.5 * params.depth
            self.scale, self.v_scale = half, half * w
            self.lin, self.amp = 0.0, -1.0
            self.per_period = params.offset * params.period + half * t_tap
        elif self.probe:
            half = 0.5 * params.depth
            self.scale, self.v_scale = half, half * w
            self.lin, self.amp = params.offset + half, half / w
        else:
            self.scale, self.v_scale = params.amplitude, params.amplitude * w
            self.lin, self.amp = params.offset, params.amplitude / w

    def at(self, t: float) -> tuple[float, float, float, float]:
        """``(t, p, x_ref, v_ref)`` at time ``t`` (s)."""
        if self.tap:
            return self._tap(t)
        wt = self.w * t
        c, s = math.cos(wt), math.sin(wt)
        if self.probe:
            return t, s, self.offset + self.scale * (1.0 - c), self.v_scale * s
        return t, c, self.offset + self.scale * s, self.v_scale * c

    def _tap(self, t: float) -> tuple[float, float, float, float]:
        """``at(t)`` of the tap trajectory: ``p`` is ``int_0^t x_ref dt`` (m s)."""
        k = math.floor(t / self.period)
        tau = t - k * self.period
        u = min(tau, self.t_tap)
        wu = self.w * u
        p = k * self.per_period + self.offset * tau + self.scale * (u - math.sin(wu) / self.w)
        if tau >= self.t_tap:
            return t, p, self.offset, 0.0
        return t, p, self.offset + self.scale * (1.0 - math.cos(wu)), self.v_scale * math.sin(wu)

    def integral(self, a: tuple, b: tuple) -> float:
        """``int x_ref dt`` (m s) from the time of ``a`` to that of ``b`` (both from :meth:`at`)."""
        return self.lin * (b[0] - a[0]) - self.amp * (b[1] - a[1])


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
        self._trajectory = _Trajectory(self.params)
        self._now = self._trajectory.at(self.time)   # reference at self.time (not state)

    def _state_attrs(self) -> tuple[str, ...]:
        return ("_u", "_t_base", "_n", "_h", "_E")

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore a state of :meth:`get_state` (the cached reference is recomputed)."""
        super().set_state(state)
        self._now = self._trajectory.at(self.time)

    @property
    def time(self) -> float:
        """Current time (s): t_base + n * h."""
        return self._t_base + self._n * self._h

    E = property(lambda self: self._E, doc="energy delivered to the handle, int f_u v dt (J)")

    def _output_values(self) -> tuple[float, float, float, float]:
        """``(f_u, x_ref, v_ref, E)``: ``f_u = k_h (x_ref - x) + b_h (v_ref - v)`` (N)
        with the reference at the current time (m, m/s), and ``E`` (J)."""
        _, _, x_ref, v_ref = self._now
        u, p = self._u, self.params
        return p.k_h * (x_ref - u["x"]) + p.b_h * (v_ref - u["v"]), x_ref, v_ref, self._E

    def _advance(self, dt: float) -> None:
        """``E += v [k_h (int x_ref dt - x dt) + b_h (x_ref(t1) - x_ref(t0) - v dt)]``
        over ``[t0, t1 = t0 + dt]``, then the clock moves to ``t_base + n dt``
        (nothing changes if the trajectory raises)."""
        p, x, v, traj = self.params, self._u["x"], self._u["v"], self._trajectory
        start = self._now
        t0, x_ref0 = start[0], start[2]
        t1 = t0 + dt
        end = traj.at(t1)
        spring = p.k_h * (traj.integral(start, end) - x * dt)
        damper = p.b_h * (end[2] - x_ref0 - v * dt)
        t_base, n, h = (self._t_base, self._n, dt) if dt == self._h else (t0, 0, dt)
        n += 1
        t = t_base + n * h           # the new time (:attr:`time`)
        # t and t1 are never -0.0 (n h > 0, dt > 0), so t == t1 means the same bits
        now = end if t == t1 else traj.at(t)
        self._E += v * (spring + damper)
        self._t_base, self._n, self._h, self._now = t_base, n, h, now
