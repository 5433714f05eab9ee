"""Monolithic reference simulation of the whole teleoperator probing foam (no FMI).

The network is the paper's Figures 1, 3 and 5 in one loop:

    operator hand --f_u--> master <--f_m-- controller (eq. 2) --f_s--+
                                                                     +--> f_a (eq. 9) --> tendon joint (eq. 6) --> foam
                            compensator (eq. 10, 26) --f_comp--------+

The digital parts (controller, compensator) are sampled every
``control_period`` (s) and held (ZOH), as on the real system. The physical
parts (hand impedance, master, tendon joint, foam) are coupled every
``control_period / plant_substeps``: the hand and foam forces are re-evaluated
each sub-step, so this loop is the ground truth that co-simulation results,
which exchange every signal only once per macro step, are held against.

Metrics follow the paper's section IV.C: the transparency error
``|f_u - f_e|`` (N) while the joint is more than ``contact_depth`` inside the
foam (Fig. 9).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .compensator import FrictionCompensator, LinearCompensatorParams, eq28_params
from .controller import ControllerParams, TeleopController
from .environment import Environment, EnvironmentParams
from .manipulator import Manipulator, ManipulatorParams
from .operator import Operator, OperatorParams
from .params import require_nonnegative, require_positive
from .tendon_joint import TendonJoint, TendonJointParams

__all__ = ["ScenarioConfig", "ScenarioResult", "simulate_reference", "NO_COMPENSATION", "REFERENCE_B"]

#: Compensator parameters with every element off.
NO_COMPENSATION = LinearCompensatorParams(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

#: Controller damping of the reference scenario (N s/m). The 1 kHz zero-order
#: hold of K = 10000 N/m injects about K T / 2 = 5 N s/m of negative damping
#: (Colgate & Schenkel 1997) at the slave actuator, ten times its c1 = 0.5;
#: with friction compensated, B = 0 leaves a sampled-data limit cycle whose
#: amplitude depends on the integrator's numerical damping. B = 10 > K T / 2
#: removes it (``tests/test_scenario.py`` shows both).
REFERENCE_B = 10.0

SIGNALS = ("t", "x_ref", "x_m", "v_m", "q1", "v1", "q2", "v2",
           "f_u", "f_m", "f_s", "f_comp", "f_e", "E_ctrl_s", "E_foam")


@dataclass(frozen=True)
class ScenarioConfig:
    """The reference scenario (the teleoperator probing foam), one dataclass per component.

    Every default is the built-in FMUs', except the controller damping
    ``B = REFERENCE_B`` (see there why).
    """

    operator: OperatorParams = field(default_factory=OperatorParams)
    master: ManipulatorParams = field(default_factory=ManipulatorParams)
    controller: ControllerParams = field(default_factory=lambda: ControllerParams(B=REFERENCE_B))
    compensator: LinearCompensatorParams = field(default_factory=eq28_params)
    joint: TendonJointParams = field(default_factory=TendonJointParams)
    environment: EnvironmentParams = field(default_factory=EnvironmentParams)
    stop: float = 4.0                 # s
    control_period: float = 1e-3      # s, controller/compensator sample time
    plant_substeps: int = 10          # physical coupling steps per control period
    contact_depth: float = 0.002      # m, metrics only where q2 - x_wall > contact_depth

    def __post_init__(self) -> None:
        require_positive("ScenarioConfig", "stop", self.stop)
        require_positive("ScenarioConfig", "control_period", self.control_period)
        require_positive("ScenarioConfig", "plant_substeps", self.plant_substeps)
        require_nonnegative("ScenarioConfig", "contact_depth", self.contact_depth)

    def without_compensation(self) -> "ScenarioConfig":
        """The same scenario with every compensator element off."""
        from dataclasses import replace
        return replace(self, compensator=NO_COMPENSATION)


@dataclass(frozen=True)
class ScenarioResult:
    """Signals sampled at the control instants t_n = n * control_period (SI units)."""

    config: ScenarioConfig
    signals: dict[str, np.ndarray]

    def __getitem__(self, name: str) -> np.ndarray:
        return self.signals[name]

    @property
    def in_contact(self) -> np.ndarray:
        """Mask of samples where the joint is more than ``contact_depth`` inside the foam."""
        depth = self["q2"] - self.config.environment.x_wall
        return depth > self.config.contact_depth

    @property
    def force_error_in_contact(self) -> float:
        """Mean |f_u - f_e| (N) over the samples in contact (Fig. 9's transparency error)."""
        mask = self.in_contact
        return float(np.mean(np.abs(self["f_u"][mask] - self["f_e"][mask])))

    @property
    def max_force_error_in_contact(self) -> float:
        """Max |f_u - f_e| (N) over the samples in contact."""
        mask = self.in_contact
        return float(np.max(np.abs(self["f_u"][mask] - self["f_e"][mask])))

    @property
    def peak_foam_force(self) -> float:
        """Largest environment force (N)."""
        return float(np.max(self["f_e"]))


class _Network:
    """The six blocks and their wiring (private to this module)."""

    def __init__(self, cfg: ScenarioConfig) -> None:
        self.op = Operator(cfg.operator)
        self.master = Manipulator(cfg.master)
        self.ctrl = TeleopController(cfg.controller)
        self.comp = FrictionCompensator(cfg.compensator)
        self.joint = TendonJoint(cfg.joint)
        self.foam = Environment(cfg.environment)

    def sample_controllers(self, dt: float) -> tuple[float, float]:
        """Sample the digital controller and compensator; return (f_m, f_a) held over dt."""
        m, j = self.master, self.joint
        self.ctrl.step(dt, x_m=m.x, v_m=m.v, x_s=j.q1, v_s=j.v1)
        self.comp.set_input("q", j.q1)
        f_a = self.ctrl.f_s + self.comp.f_comp
        self.comp.step(dt)
        return self.ctrl.f_m, f_a

    def plant_step(self, h: float, f_m: float, f_a: float) -> None:
        """One physical coupling step: hand and foam forces re-evaluated."""
        m, j = self.master, self.joint
        self.op.set_input("x", m.x); self.op.set_input("v", m.v)
        self.foam.set_input("x", j.q2); self.foam.set_input("v", j.v2)
        f_u, f_e = self.op.f_u, self.foam.f_e
        self.op.step(h)
        self.foam.step(h)
        m.step(h, f=f_u + f_m)
        j.step(h, f_a=f_a, f_e=f_e)

    def record(self, out: dict[str, np.ndarray], n: int, t: float) -> None:
        m, j = self.master, self.joint
        self.op.set_input("x", m.x); self.op.set_input("v", m.v)
        self.foam.set_input("x", j.q2); self.foam.set_input("v", j.v2)
        self.ctrl.set_input("x_m", m.x); self.ctrl.set_input("v_m", m.v)
        self.ctrl.set_input("x_s", j.q1); self.ctrl.set_input("v_s", j.v1)
        self.comp.set_input("q", j.q1)
        values = (t, self.op.x_ref, m.x, m.v, j.q1, j.v1, j.q2, j.v2, self.op.f_u,
                  self.ctrl.f_m, self.ctrl.f_s, self.comp.f_comp, self.foam.f_e,
                  self.ctrl.E_s, self.foam.E)
        for name, value in zip(SIGNALS, values):
            out[name][n] = value


def simulate_reference(config: ScenarioConfig | None = None) -> ScenarioResult:
    """Run the monolithic reference scenario.

    Parameters
    ----------
    config : ScenarioConfig, optional
        Scenario; default: the reference (eq. 27, 28; foam probe, 4 s).

    Returns
    -------
    ScenarioResult
        Signals at t_n = n * control_period, n = 0 .. N (N = stop / control_period).
    """
    cfg = config or ScenarioConfig()
    T = cfg.control_period
    n_steps = int(round(cfg.stop / T))
    h = T / cfg.plant_substeps
    net = _Network(cfg)
    out = {name: np.empty(n_steps + 1) for name in SIGNALS}
    for n in range(n_steps):
        net.record(out, n, n * T)
        f_m, f_a = net.sample_controllers(T)
        for _ in range(cfg.plant_substeps):
            net.plant_step(h, f_m, f_a)
    net.record(out, n_steps, n_steps * T)
    return ScenarioResult(cfg, out)
