"""Parameters of the linear model, read from a topology (so analysis and co-simulation agree).

Each component's value of a parameter is the topology's ``parameters`` entry
(or a ``--set`` override), else the start value its FMU declares
(:func:`fmpy.read_model_description`). Components are recognised by their
FMU's model identifier:

========================  ==========  ========================================
model identifier          role        parameters used
========================  ==========  ========================================
``Manipulator``           master      m, c, f_c
``TeleopController``      controller  K, B; its communication step is T
``TendonJoint``           joint       m1, c1, m2, c2, k_t, f_c1, f_c2
``Operator``              operator    k_h, b_h; trajectory, depth, offset, amplitude
``Environment``           environment model, k, b, n, x_wall
``FrictionCompensator``   compensator k_c1..k_c4, delta_c1..delta_c4
========================  ==========  ========================================

Master, controller and joint are required; the others are optional (one
each at most).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

from teleop_models.compensator import LinearCompensatorParams

from cosim.teleop.analysis.model import FrictionLevels, Impedance, TeleopParams

__all__ = ["AnalysisInputError", "EnvironmentSpec", "HandSpec", "TopologyModel", "ROLES",
           "identify_roles", "component_values", "model_from_system", "load_model",
           "equilibrium_depth"]

#: FMU model identifier -> role in the linear model.
ROLES: dict[str, str] = {"Manipulator": "master", "TeleopController": "controller",
                         "TendonJoint": "joint", "Operator": "operator",
                         "Environment": "environment", "FrictionCompensator": "compensator"}
_REQUIRED = ("master", "controller", "joint")


class AnalysisInputError(ValueError):
    """The topology cannot be analysed (the CLI's exit 2); the message names file and parameter."""


@dataclass(frozen=True)
class EnvironmentSpec:
    """The topology's environment: ``model`` (free, kelvin_voigt, hunt_crossley), k, b, n, x_wall (SI)."""

    model: str
    k: float
    b: float
    n: float
    x_wall: float


@dataclass(frozen=True)
class HandSpec:
    """The operator's hand impedance and the deepest position its trajectory commands (m)."""

    impedance: Impedance
    x_command_max: float


@dataclass(frozen=True)
class TopologyModel:
    """Everything the analysis takes from one topology.

    Attributes
    ----------
    name : str
        Topology name.
    source : Path or None
        The topology file.
    params : TeleopParams
        Linear teleoperator, friction removed (T = the controller's step).
    friction : FrictionLevels
        Coulomb levels, for a describing-function equivalent.
    hand : HandSpec or None
        The operator, if the topology has one.
    environment : EnvironmentSpec or None
        The environment, if the topology has one.
    roles : dict
        Role -> component name.
    """

    name: str
    source: Path | None
    params: TeleopParams
    friction: FrictionLevels
    hand: HandSpec | None
    environment: EnvironmentSpec | None
    roles: dict[str, str]


def _model_identifier(fmu: Path) -> str:
    from cosim.engine.structure.topology import model_description
    md = model_description(fmu)
    return md.coSimulation.modelIdentifier if md.coSimulation else md.modelName


def identify_roles(system) -> dict[str, str]:
    """Role -> component name for the components whose FMU is one of :data:`ROLES`.

    Raises
    ------
    AnalysisInputError
        A required role (master, controller, joint) is missing, or a role is
        taken twice.
    """
    where = system.source or system.name
    roles: dict[str, str] = {}
    for name, comp in system.components.items():
        role = ROLES.get(_model_identifier(comp.fmu))
        if role is None:
            continue
        if role in roles:
            raise AnalysisInputError(
                f"{where}: components {roles[role]!r} and {name!r} are both a {role} "
                f"({_ident(role)}); the linear model has one of each")
        roles[role] = name
    missing = [r for r in _REQUIRED if r not in roles]
    if missing:
        raise AnalysisInputError(
            f"{where}: no component with FMU {', '.join(_ident(r) for r in missing)}; "
            f"'cosim analyze' needs one Manipulator, one TeleopController and one TendonJoint")
    return roles


def _ident(role: str) -> str:
    return next(k for k, v in ROLES.items() if v == role)


def component_values(component) -> dict[str, Any]:
    """Parameter values of a component: the FMU's start values overridden by the topology's."""
    from cosim.engine.structure.topology import model_description
    values: dict[str, Any] = {}
    for var in model_description(component.fmu).modelVariables:
        if var.causality != "parameter" or var.start is None:
            continue
        values[var.name] = var.start if var.type == "String" else _number(var.type, var.start)
    values.update(component.parameters)
    return values


def _number(kind: str, text: str) -> Any:
    if kind == "Boolean":
        return text in ("true", "1")
    return float(text)


class _Reader:
    """Reads and checks one component's numeric parameters, naming them in errors."""

    def __init__(self, where: str, component) -> None:
        self.where, self.name, self.values = where, component.name, component_values(component)

    def real(self, var: str, *, positive: bool = False, minimum: float | None = 0.0) -> float:
        if var not in self.values:
            raise AnalysisInputError(f"{self.where}: component {self.name!r} has no parameter {var!r} "
                                     f"(its FMU does not declare it)")
        value = self.values[var]
        fix = f"set components.{self.name}.parameters.{var} or --set {self.name}.{var}=VALUE"
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise AnalysisInputError(f"{self.where}: {self.name}.{var} = {value!r} is not a finite "
                                     f"number ({fix})")
        if positive and value <= 0.0:
            raise AnalysisInputError(f"{self.where}: {self.name}.{var} = {value!r} must be > 0 ({fix})")
        if minimum is not None and value < minimum:
            raise AnalysisInputError(f"{self.where}: {self.name}.{var} = {value!r} must be >= "
                                     f"{minimum:g} ({fix})")
        return float(value)

    def text(self, var: str) -> str:
        return str(self.values.get(var, ""))


def _compensator_level(r: _Reader) -> float:
    """Sum of f_CCi = k_ci delta_ci / 2 over the active elements (eq. 26), N.

    The model's own :attr:`teleop_models.compensator.FrictionCompensatorParams.f_cc_total`
    of the component's ``k_ci``, ``delta_ci`` (an element its FMU does not declare is off).
    """
    values = {f"{name}{i}": r.real(f"{name}{i}") for i in range(1, LinearCompensatorParams.n_elements + 1)
              if f"k_c{i}" in r.values for name in ("k_c", "delta_c")}
    return LinearCompensatorParams.from_elements(values).to_params().f_cc_total


def _hand(r: _Reader) -> HandSpec:
    traj = r.text("trajectory")
    offset = r.real("offset", minimum=None)
    reach = r.real("amplitude", minimum=None) if traj == "sine" else r.real("depth")
    return HandSpec(Impedance(r.real("k_h"), r.real("b_h")), offset + abs(reach))


def _environment(r: _Reader) -> EnvironmentSpec:
    model = r.text("model")
    if model not in ("free", "kelvin_voigt", "hunt_crossley"):
        raise AnalysisInputError(f"{r.where}: {r.name}.model = {model!r}; expected free, "
                                 f"kelvin_voigt or hunt_crossley")
    return EnvironmentSpec(model, r.real("k"), r.real("b"), r.real("n", positive=True),
                           r.real("x_wall", minimum=None))


def model_from_system(system, *, period: float | None = None, pade_order: int = 4) -> TopologyModel:
    """Build the :class:`TopologyModel` of a loaded :class:`cosim.engine.structure.system.System`.

    Parameters
    ----------
    system : cosim.engine.structure.system.System
        From :func:`cosim.engine.structure.topology.load_topology`.
    period : float, optional
        Controller sample period T (s); default the controller component's
        communication step.
    pade_order : int
        Order of the Pade approximation of the ZOH delay T/2.
    """
    where = str(system.source or system.name)
    roles = identify_roles(system)
    rd = {role: _Reader(where, system.components[name]) for role, name in roles.items()}
    m, c, j = rd["master"], rd["controller"], rd["joint"]
    ctrl = system.components[roles["controller"]]
    T = period if period is not None else (ctrl.step or system.experiment.step)
    if not (isinstance(T, (int, float)) and math.isfinite(T) and T >= 0.0):
        raise AnalysisInputError(f"{where}: controller sample period {T!r} s must be >= 0 (--period)")
    params = TeleopParams(m=m.real("m", positive=True), c=m.real("c"),
                          K=c.real("K", positive=True), B=c.real("B"),
                          m1=j.real("m1", positive=True), c1=j.real("c1"),
                          m2=j.real("m2", positive=True), c2=j.real("c2"),
                          k_t=j.real("k_t", positive=True), T=float(T), pade_order=pade_order)
    comp = _compensator_level(rd["compensator"]) if "compensator" in rd else 0.0
    friction = FrictionLevels(m.real("f_c"), j.real("f_c1"), j.real("f_c2"), comp)
    hand = _hand(rd["operator"]) if "operator" in rd else None
    env = _environment(rd["environment"]) if "environment" in rd else None
    return TopologyModel(system.name, system.source, params, friction, hand, env, roles)


def load_model(path: str | Path, sets: Sequence[str] = (), **kwargs) -> TopologyModel:
    """:func:`cosim.engine.structure.topology.load_topology` then :func:`model_from_system` (``kwargs`` to the latter).

    Raises
    ------
    cosim.engine.structure.topology.TopologyError
        The topology itself is invalid (every problem listed).
    AnalysisInputError
        It is valid but cannot be analysed.
    """
    from cosim.engine.structure.topology import load_topology
    return model_from_system(load_topology(path, sets=sets), **kwargs)


def equilibrium_depth(env: EnvironmentSpec, stiffness: float, x_command: float) -> float:
    """Penetration d (m) at which a spring chain pressing from ``x_command`` balances the environment.

    Solves ``stiffness (x_command - x_wall - d) = k d^n`` (Hunt-Crossley; n = 1
    for Kelvin-Voigt) for d in [0, x_command - x_wall] by bisection; 0 when
    the command does not reach the surface. ``stiffness`` (N/m) is the series
    chain between the hand's reference and the joint, e.g. 1/(1/k_h + 1/K + 1/k_t).
    """
    reach = x_command - env.x_wall
    if reach <= 0.0:
        return 0.0
    if env.model == "free" or env.k == 0.0:   # nothing resists: the joint reaches the command
        return reach
    n = env.n if env.model == "hunt_crossley" else 1.0
    lo, hi = 0.0, reach
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if stiffness * (reach - mid) > env.k * mid ** n:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)
