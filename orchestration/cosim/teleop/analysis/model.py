"""Linear model of the teleoperator of eq. 1-2 with the tendon joint of eq. 6.

Three bodies on one axis (positions in m, positive from the operator toward
the environment)::

    F_h -> [master m, c] --Z_c(s)-- [actuator m1, c1] --k_t-- [joint m2, c2] <- -F_e

* master (eq. 1):        m x_m'' + c x_m' = F_h + f_m
* controller (eq. 2):    f_m = -f_s = -(K + B s) e^{-s T/2} (x_m - q1), sampled
  every T s and held; the zero-order hold is approximated by a delay of T/2
  (a Pade all-pass of order ``pade_order``, :func:`control.pade`);
* tendon joint (eq. 6):  m1 q1'' + c1 q1' = f_s - k_t (q1 - q2),
                         m2 q2'' + c2 q2' = k_t (q1 - q2) - F_e.

``F_h`` is the hand force on the master (N, +x) and ``F_e`` the environment
force on the joint with eq. 6's sign (positive pushes the joint toward -x).
Friction is removed, or replaced by its describing-function (DF) viscous
equivalent at a velocity amplitude ``V``: a Coulomb level ``f_c`` moving as
``V sin(w t)`` has first harmonic ``4 f_c / pi``, i.e. an equivalent viscous
coefficient ``4 f_c / (pi V)`` (N s/m); the friction compensator (eq. 26) at
full slide is a Coulomb force *along* the motion, ``-f_CC`` at the actuator.

Terminations: the operator's hand ``F_h = k_h (x_ref - x_m) + b_h (v_ref - v_m)``
(impedance ``b_h + k_h/s``) and a linear environment ``F_e = k_e (q2 - x_wall)
+ b_e q2'`` (Kelvin-Voigt; a Hunt-Crossley contact linearised at a depth,
:func:`hunt_crossley_linearised`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import control
import numpy as np
from teleop_models.controller import ControllerParams
from teleop_models.manipulator import ManipulatorParams
from teleop_models.tendon_joint import TendonJointParams

__all__ = ["TeleopParams", "Impedance", "FrictionLevels", "describing_function_damping",
           "with_describing_function", "hunt_crossley_linearised", "pade_delay",
           "controller_impedance", "teleoperator_ss", "closed_loop_ss", "closed_loop_growth_rate",
           "step_response", "TerminationPick", "pick_destabilising_terminations", "HAND_GRID",
           "ENV_GRID", "STATE_OUTPUTS"]

#: Outputs of :func:`teleoperator_ss`, in order (m and m/s).
STATE_OUTPUTS: tuple[str, ...] = ("x_m", "v_m", "q1", "v1", "q2", "v2")


def _check(owner: str, name: str, value: float, *, positive: bool = False,
           signed: bool = False) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{owner}: {name} must be a finite number, got {value!r}")
    if positive and value <= 0.0:
        raise ValueError(f"{owner}: {name} must be > 0, got {value!r}")
    if not signed and value < 0.0:
        raise ValueError(f"{owner}: {name} must be >= 0, got {value!r}")


_MASTER, _CONTROLLER, _JOINT = ManipulatorParams(), ControllerParams(), TendonJointParams()


@dataclass(frozen=True)
class TeleopParams:
    """Parameters of the linear teleoperator (SI units).

    Defaults: the built-in FMUs' (docs/fmu-reference.md), read from the
    models' parameter classes :class:`~teleop_models.manipulator.ManipulatorParams`
    (m, c), :class:`~teleop_models.controller.ControllerParams` (K, B) and
    :class:`~teleop_models.tendon_joint.TendonJointParams` (m1, c1, m2, c2, k_t).

    Attributes
    ----------
    m, c : float
        Master mass (kg) and viscous damping (N s/m), eq. 1.
    K, B : float
        Controller stiffness (N/m) and damping (N s/m), eq. 2.
    m1, c1, m2, c2, k_t : float
        Actuator and joint masses (kg), dampings (N s/m), tendon stiffness
        (N/m), eq. 6.
    T : float
        Controller sample period (s); 0 for a continuous controller.
    pade_order : int
        Order of the Pade all-pass standing for the ZOH delay T/2.
    """

    m: float = _MASTER.m
    c: float = _MASTER.c
    K: float = _CONTROLLER.K
    B: float = _CONTROLLER.B
    m1: float = _JOINT.m1
    c1: float = _JOINT.c1
    m2: float = _JOINT.m2
    c2: float = _JOINT.c2
    k_t: float = _JOINT.k_t
    T: float = 0.0
    pade_order: int = 4

    def __post_init__(self) -> None:
        for name in ("m", "m1", "m2", "K", "k_t"):
            _check("TeleopParams", name, getattr(self, name), positive=True)
        for name in ("B", "T"):
            _check("TeleopParams", name, getattr(self, name))
        for name in ("c", "c1", "c2"):   # may be < 0: a DF equivalent of over-compensation
            _check("TeleopParams", name, getattr(self, name), signed=True)
        if not isinstance(self.pade_order, int) or not 1 <= self.pade_order <= 10:
            raise ValueError(f"TeleopParams: pade_order must be an integer in 1..10, "
                             f"got {self.pade_order!r}")


@dataclass(frozen=True)
class Impedance:
    """A spring ``k`` (N/m) in parallel with a damper ``b`` (N s/m): Z(s) = b + k/s.

    Used for the operator's hand (k_h, b_h) and for a linear environment
    (k_e, b_e). Both >= 0, so the termination is passive.
    """

    k: float = 0.0
    b: float = 0.0

    def __post_init__(self) -> None:
        _check("Impedance", "k", self.k)
        _check("Impedance", "b", self.b)

    def __call__(self, s: np.ndarray | complex) -> np.ndarray:
        """Z(s) (N s/m) at complex frequency ``s`` (rad/s)."""
        s = np.asarray(s, dtype=complex)
        return self.b + self.k / s


@dataclass(frozen=True)
class FrictionLevels:
    """Coulomb levels (N) for the describing-function equivalent.

    Attributes
    ----------
    f_c : float
        Master Coulomb level.
    f_c1, f_c2 : float
        Actuator and joint Coulomb levels (eq. 6, 8).
    f_comp : float
        Sum of the compensator's Coulomb levels, sum_i f_CCi = k_ci delta_ci / 2
        (eq. 26); it acts at the actuator *along* the motion.
    """

    f_c: float = 0.0
    f_c1: float = 0.0
    f_c2: float = 0.0
    f_comp: float = 0.0

    def __post_init__(self) -> None:
        for name in ("f_c", "f_c1", "f_c2", "f_comp"):
            _check("FrictionLevels", name, getattr(self, name))


def describing_function_damping(f_c: float, velocity_amplitude: float) -> float:
    """Viscous equivalent (N s/m) of a Coulomb level ``f_c`` (N) at velocity amplitude V (m/s).

    The first harmonic of ``f_c sgn(V sin wt)`` is ``(4 f_c / pi) sin wt``, so
    ``c_eq = 4 f_c / (pi V)``.
    """
    _check("describing_function_damping", "velocity_amplitude", velocity_amplitude, positive=True)
    return 4.0 * f_c / (math.pi * velocity_amplitude)


def with_describing_function(params: TeleopParams, friction: FrictionLevels,
                             velocity_amplitude: float) -> TeleopParams:
    """``params`` with each Coulomb level replaced by its DF viscous equivalent.

    Master ``c += c_eq(f_c)``, actuator ``c1 += c_eq(f_c1 - f_comp)`` (the
    compensator pushes along the motion, eq. 9), joint ``c2 += c_eq(f_c2)``,
    with ``c_eq(f) = 4 f / (pi V)``. An over-compensated actuator
    (``f_comp > f_c1``) gets a negative equivalent damping.
    """
    eq = describing_function_damping(1.0, velocity_amplitude)     # N s/m per N of Coulomb level
    return replace(params, c=params.c + eq * friction.f_c,
                   c1=params.c1 + eq * (friction.f_c1 - friction.f_comp),
                   c2=params.c2 + eq * friction.f_c2)


def hunt_crossley_linearised(k: float, b: float, n: float, depth: float) -> Impedance:
    """Tangent Kelvin-Voigt impedance of ``f = k d^n + b d^n v`` at depth ``d`` (m), v = 0.

    ``k_e = n k d^(n-1)`` (N/m), ``b_e = b d^n`` (N s/m).
    """
    _check("hunt_crossley_linearised", "depth", depth)
    _check("hunt_crossley_linearised", "n", n, positive=True)
    if depth == 0.0:
        return Impedance(0.0, 0.0)
    return Impedance(n * k * depth ** (n - 1.0), b * depth ** n)


def pade_delay(delay: float, order: int) -> control.StateSpace:
    """Pade all-pass approximation of ``e^{-s delay}`` as a well-scaled state space.

    Built as :func:`control.pade` of a unit delay with time rescaled
    (``A/delay``, ``B/delay``), which keeps the matrices O(1). ``delay = 0``
    gives the static gain 1.
    """
    if delay == 0.0:
        return control.ss([], [], [], [[1.0]])
    unit = control.ss(control.tf(*control.pade(1.0, order)))
    return control.ss(unit.A / delay, unit.B / delay, unit.C, unit.D)


def controller_impedance(params: TeleopParams, omega: np.ndarray) -> np.ndarray:
    """Z_c(jw) = (B + K/(jw)) P(jw) (N s/m), the sampled controller of eq. 2 as a series element.

    ``f_m = -Z_c (v_m - v1)`` and ``f_s = -f_m``; ``P`` is the Pade all-pass
    of the ZOH delay T/2 (1 when T = 0), evaluated from :func:`control.pade`
    of a unit delay at ``j w T/2``.
    """
    w = np.asarray(omega, dtype=float)
    spring_damper = control.tf([params.B, params.K], [1.0, 0.0])
    z = np.asarray(spring_damper(1j * w), dtype=complex)
    if params.T > 0.0:
        unit = control.tf(*control.pade(1.0, params.pade_order))
        z = z * np.asarray(unit(1j * w * params.T / 2.0), dtype=complex)
    return z


def _mechanics(p: TeleopParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mass, physical damping and tendon stiffness matrices over (x_m, q1, q2)."""
    M = np.diag([p.m, p.m1, p.m2])
    C = np.diag([p.c, p.c1, p.c2])
    Kt = p.k_t * np.array([[0.0, 0.0, 0.0], [0.0, 1.0, -1.0], [0.0, -1.0, 1.0]])
    return M, C, Kt


def _plant_ss(p: TeleopParams) -> control.StateSpace:
    """Open-loop bodies: inputs (F_h, F_e, f_m), outputs :data:`STATE_OUTPUTS`.

    ``f_m`` acts +1 on the master and -1 on the actuator (f_s = -f_m).
    """
    M, C, Kt = _mechanics(p)
    Minv = np.linalg.inv(M)
    order = [0, 3, 1, 4, 2, 5]          # (x_m, v_m, q1, v1, q2, v2) from (x, v)
    A = np.block([[np.zeros((3, 3)), np.eye(3)], [-Minv @ Kt, -Minv @ C]])
    F = np.array([[1.0, 0.0, 1.0], [0.0, 0.0, -1.0], [0.0, -1.0, 0.0]])   # force map
    B = np.vstack([np.zeros((3, 3)), Minv @ F])
    Cout = np.eye(6)[order]
    return control.ss(A, B, Cout, np.zeros((6, 3)))


def teleoperator_ss(params: TeleopParams) -> control.StateSpace:
    """The teleoperator with its sampled controller closed, as a :class:`control.StateSpace`.

    Inputs ``(F_h, F_e)`` (N); outputs :data:`STATE_OUTPUTS` (m, m/s). The
    controller force ``f_m = -(K (x_m - q1) + B (v_m - v1))`` passes through
    the Pade delay of T/2 (:func:`pade_delay`).
    """
    plant = _plant_ss(params)
    gain = np.array([[-params.K, -params.B, params.K, params.B, 0.0, 0.0]])
    ctrl = pade_delay(params.T / 2.0, params.pade_order) * control.ss([], [], [], gain)
    route = control.ss([], [], [], [[0.0], [0.0], [1.0]])
    closed = control.feedback(plant, route * ctrl, sign=+1)
    return control.ss(closed.A, closed.B[:, :2], closed.C, closed.D[:, :2],
                      inputs=["F_h", "F_e"], outputs=list(STATE_OUTPUTS))


def closed_loop_ss(params: TeleopParams, hand: Impedance, env: Impedance) -> control.StateSpace:
    """Teleoperator held by the hand and touching a linear environment.

    Inputs ``(x_ref, x_wall)`` (m): the hand's reference position (with
    ``v_ref = 0``: a step input) and the environment's surface position.
    Outputs :data:`STATE_OUTPUTS` followed by ``f_u`` (hand force, N) and
    ``f_e`` (environment force, N), with
    ``f_u = k_h (x_ref - x_m) - b_h v_m`` and ``f_e = k_e (q2 - x_wall) + b_e v2``
    (bilateral: valid while the contact holds, f_e >= 0).
    """
    tele = teleoperator_ss(params)
    # (F_h, F_e) = G y + E (x_ref, x_wall)
    G = np.array([[-hand.k, -hand.b, 0.0, 0.0, 0.0, 0.0],
                  [0.0, 0.0, 0.0, 0.0, env.k, env.b]])
    E = np.array([[hand.k, 0.0], [0.0, -env.k]])
    closed = control.feedback(tele, control.ss([], [], [], G), sign=+1)
    Cy, Dy = closed.C, closed.D @ E
    Cf = G @ closed.C
    Df = G @ closed.D @ E + E
    return control.ss(closed.A, closed.B @ E, np.vstack([Cy, Cf]), np.vstack([Dy, Df]),
                      inputs=["x_ref", "x_wall"], outputs=[*STATE_OUTPUTS, "f_u", "f_e"])


def closed_loop_growth_rate(params: TeleopParams, hand: Impedance, env: Impedance) -> float:
    """Largest real part (1/s) of the closed-loop poles of :func:`closed_loop_ss`.

    Positive: the coupled system is unstable (oscillations grow as e^{sigma t}).
    A free-floating system (no spring to ground) has a pole at 0.
    """
    return float(np.max(np.real(np.linalg.eigvals(closed_loop_ss(params, hand, env).A))))


@dataclass(frozen=True)
class TerminationPick:
    """A passive (hand, environment) pair and the closed-loop growth rates it gives.

    Attributes
    ----------
    hand, env : Impedance
        The picked terminations.
    growth_rate : float
        Largest closed-loop pole real part (1/s) with the analysed parameters.
    reference_growth_rate : float or None
        The same with the reference parameters (e.g. the damped controller),
        when given.
    """

    hand: Impedance
    env: Impedance
    growth_rate: float
    reference_growth_rate: float | None = None


#: Candidate hand stiffnesses (N/m) and dampings (N s/m) searched by default.
HAND_GRID: tuple[tuple[float, ...], tuple[float, ...]] = ((300.0, 1000.0, 3000.0),
                                                          (3.0, 10.0, 30.0))
#: Candidate environment stiffnesses (N/m) and dampings (N s/m) searched by default.
ENV_GRID: tuple[tuple[float, ...], tuple[float, ...]] = ((100.0, 1000.0, 10000.0),
                                                         (10.0, 50.0, 200.0))


def _candidates(grid: tuple[tuple[float, ...], tuple[float, ...]], sample_period: float):
    """Impedances b + k/s of a grid that stay passive when sampled: b >= k T (Colgate's b > kT/2, x2)."""
    return [Impedance(k, b) for k in grid[0] for b in grid[1] if b >= k * sample_period]


def pick_destabilising_terminations(params: TeleopParams, reference: TeleopParams | None = None,
                                    hand_grid=HAND_GRID, env_grid=ENV_GRID,
                                    sample_period: float | None = None) -> TerminationPick:
    """The passive hand/environment pair that destabilises ``params`` fastest.

    Searches the grid of spring-damper terminations (each with k > 0, so the
    closed loop has an equilibrium, and ``b >= k T`` so that the termination
    stays passive even when a co-simulation samples it every T s) for the
    largest closed-loop growth rate (:func:`closed_loop_growth_rate`). With
    ``reference`` given, only pairs that leave ``reference`` stable
    (growth rate < 0) are eligible, so the pick isolates what differs between
    the two parameter sets.

    Raises
    ------
    ValueError
        No candidate is eligible.
    """
    T = params.T if sample_period is None else sample_period
    best = None
    for hand in _candidates(hand_grid, T):
        for env in _candidates(env_grid, T):
            ref = closed_loop_growth_rate(reference, hand, env) if reference else None
            if ref is not None and ref >= 0.0:
                continue
            sigma = closed_loop_growth_rate(params, hand, env)
            if best is None or sigma > best.growth_rate:
                best = TerminationPick(hand, env, sigma, ref)
    if best is None:
        raise ValueError("pick_destabilising_terminations: no candidate pair leaves the "
                         "reference parameters stable; widen hand_grid/env_grid")
    return best


def step_response(params: TeleopParams, hand: Impedance, env: Impedance, t: np.ndarray,
                  x_ref: float, x_wall: float = 0.0) -> dict[str, np.ndarray]:
    """Response of :func:`closed_loop_ss` to a hand reference stepped to ``x_ref`` (m) at t = 0.

    The system starts at rest at x = 0 with the environment surface at
    ``x_wall`` (m); returns ``{name: samples}`` for every output of
    :func:`closed_loop_ss` on the time grid ``t`` (s, increasing, from 0).
    """
    t = np.asarray(t, dtype=float)
    sys = closed_loop_ss(params, hand, env)
    U = np.vstack([np.full_like(t, x_ref), np.full_like(t, x_wall)])
    y = np.asarray(control.forced_response(sys, T=t, U=U).outputs)
    return {name: y[i] for i, name in enumerate(sys.output_labels)}
