"""The resolved description of a co-simulation system.

:func:`cosim.engine.structure.topology.load_topology` turns a ``topology.json`` (or, later, an
SSP / OSP file) into a :class:`System`; the execution layer
(:mod:`cosim.engine.execution`) runs a :class:`System`. Nothing here reads files or
touches FMUs: these are plain, immutable records.

Variable references are :class:`VarRef` ``(component, variable)`` pairs,
written ``"component.variable"`` in JSON.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Union

__all__ = ["VarRef", "Experiment", "Component", "Connection", "Bond", "Port",
           "PassivitySpec", "OutputSpec", "System"]


@dataclass(frozen=True)
class VarRef:
    """A variable of a component, ``component.variable`` in JSON."""
    component: str
    variable: str

    @classmethod
    def parse(cls, text: str) -> "VarRef":
        comp, sep, var = text.partition(".")
        if not sep or not comp or not var:
            raise ValueError(f"{text!r} is not of the form 'component.variable'")
        return cls(comp, var)

    def __str__(self) -> str:
        return f"{self.component}.{self.variable}"


@dataclass(frozen=True)
class Experiment:
    """Time grid: t_n = start + n * step (s), n = 0 .. round((stop-start)/step)."""
    start: float = 0.0
    stop: float = 1.0
    step: float = 1e-3
    algorithm: str = "gauss-seidel"   # "jacobi" | "gauss-seidel"
    tolerance: float | None = None    # fixed-point iteration tolerance (algebraic loops)
    max_iterations: int = 0           # 0: no iteration (plain explicit coupling)
    # experiment.step as loaded (s): the step of every component without its own, the value
    # --step replaces (cosim check --refine halves it); not part of the time grid's identity
    default_step: float | None = field(default=None, compare=False)
    coupling: str = "plain"           # "plain" | "passive" | "nepce" | "passive-foh" | "nepce-foh" (docs/coupling.md)
    feedthrough: str = "held"         # "held" | "resolved" (cosim.engine.algorithm.feedthrough)
    # experiment.ecco (cosim.engine.algorithm.ecco.EccoSettings) with algorithm "ecco"; None: defaults
    ecco: object | None = None
    # each fixed step is doStep(t_n, t_(n+1) - t_n), as fmpy's simulate_fmu steps (a single
    # FMU run alone); False: doStep(t_n, step), the same h every step (topologies)
    step_to_grid: bool = False


@dataclass(frozen=True)
class Component:
    """One FMU instance.

    ``step`` is the component's communication step (s), a positive integer
    multiple of the experiment's base step; ``None`` means the base step.
    ``parameters`` maps variable names to start values (float, int, bool or str).
    """
    name: str
    fmu: Path
    parameters: dict[str, Union[float, int, bool, str]] = field(default_factory=dict)
    step: float | None = None


@dataclass(frozen=True)
class Connection:
    """``target = gain * sum(sources) + offset`` (an OSP Sum plus LinearTransformation)."""
    sources: tuple[VarRef, ...]
    target: VarRef
    gain: float = 1.0
    offset: float = 0.0


@dataclass(frozen=True)
class Bond:
    """A power bond between two components (libcosim's power bonds; Sadjina et al. 2017).

    ``effort`` is an output of one component (the effort side), ``flow`` an
    output of the other (the flow side); the bond's energy is
    ``int effort * flow dt`` integrated from the exchanged signals (J).
    ``effort_energy`` / ``flow_energy`` name each side's own energy output for
    this port, ``None`` where that side has none (the topology loader fills
    in the default ``<component>.E`` when that variable exists). The energy the coupling itself made is
    ``residual = E_flow_side - E_effort_side`` (J).
    """
    name: str
    effort: VarRef
    flow: VarRef
    effort_energy: VarRef | None = None
    flow_energy: VarRef | None = None


@dataclass(frozen=True)
class Port:
    """One port of a passivity check: power in = sign * effort * flow (W)."""
    effort: VarRef
    flow: VarRef
    sign: float = 1.0


@dataclass(frozen=True)
class PassivitySpec:
    """Passivity (eq. 11): min over t of  int_0^t sum_ports sign*effort*flow dt + e0  >= 0.

    ``e0`` is a number or an arithmetic expression over component variables
    (e.g. ``"2 * joint.f_c2 * compensator.delta_c2"``), evaluated after
    initialisation.
    """
    name: str
    ports: tuple[Port, ...]
    e0: Union[float, str] = 0.0


@dataclass(frozen=True)
class OutputSpec:
    """What the recorder writes: every ``interval`` seconds (a multiple of the base step)."""
    interval: float | None = None          # None: every base step
    variables: tuple[VarRef, ...] = ()     # empty: every output of every component


@dataclass(frozen=True)
class System:
    """A whole co-simulation: components, wiring, energy bookkeeping, recording."""
    name: str
    experiment: Experiment
    components: dict[str, Component]
    connections: tuple[Connection, ...] = ()
    bonds: tuple[Bond, ...] = ()
    passivity: tuple[PassivitySpec, ...] = ()
    outputs: OutputSpec = field(default_factory=OutputSpec)
    source: Path | None = None   # the file it came from, for messages
