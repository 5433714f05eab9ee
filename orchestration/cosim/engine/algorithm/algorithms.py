"""Master algorithms: Jacobi and Gauss-Seidel as interchangeable strategies.

The parts, one module each (libcosim style):

* :mod:`~cosim.engine.algorithm.bus` -- the signal bus ``Y`` / ``U`` and the
  connections' index plans;
* :mod:`cosim.engine.structure.timegrid` -- the time grid: base step ``h``,
  ``t_n = start + n*h`` from the integer ``n``, components stepping every
  ``m`` base steps, the last step cut at ``stop``;
* :mod:`~cosim.engine.algorithm.loops` -- the component graph: algebraic loops
  and the Gauss-Seidel order;
* :mod:`~cosim.engine.algorithm.units` -- one unit per component, loop blocks
  solved by fixed-point iteration;
* :mod:`~cosim.engine.algorithm.steps` -- the coupling rules of a macro step
  (a connection's value, feed and step, publish) as plain objects over index plans;
* :mod:`~cosim.engine.algorithm.coupling` -- ``experiment.coupling``: the
  energy-aware corrections at the bonds (passive, nepce), acting before and after the step;
* :mod:`~cosim.engine.algorithm.master` -- planning and initialisation shared
  by the algorithms;
* :mod:`~cosim.engine.algorithm.gauss_seidel`, :mod:`~cosim.engine.algorithm.jacobi`
  -- the two algorithms, each arranging one ``step(n)`` per system;
* :mod:`~cosim.engine.algorithm.ecco` -- ECCO: either exchange with the macro
  step adapted to the bonds' residual energy.

This module is the table of algorithms by name (:data:`ALGORITHMS`, the names
``experiment.algorithm`` accepts) and :func:`make_algorithm`; it also
re-exports the parts' public names.
"""

from __future__ import annotations

from typing import Mapping

from cosim.engine.algorithm.bus import Bus
from cosim.engine.algorithm.ecco import Ecco, EccoSettings
from cosim.engine.algorithm.gauss_seidel import GaussSeidel, gauss_seidel_steps
from cosim.engine.algorithm.jacobi import Jacobi, jacobi_steps
from cosim.engine.algorithm.loops import (AlgebraicLoopWarning, LoopInfo, component_order,
                                          find_algebraic_loops)
from cosim.engine.algorithm.master import MasterAlgorithm
from cosim.engine.algorithm.units import LoopBlock, Unit
from cosim.engine.errors import ConfigurationError
from cosim.engine.structure.system import System
from cosim.engine.structure.timegrid import step_multiples, time_grid

__all__ = ["Bus", "Unit", "LoopBlock", "MasterAlgorithm", "Jacobi", "GaussSeidel",
           "AlgebraicLoopWarning", "LoopInfo", "make_algorithm", "ALGORITHMS",
           "step_multiples", "time_grid", "find_algebraic_loops", "component_order",
           "gauss_seidel_steps", "jacobi_steps", "Ecco", "EccoSettings"]

#: The master algorithms by the name ``experiment.algorithm`` gives (the first is the default).
ALGORITHMS: dict[str, type[MasterAlgorithm]] = {cls.name: cls for cls in (GaussSeidel, Jacobi, Ecco)}


def make_algorithm(system: System, slaves: Mapping, bus: Bus) -> MasterAlgorithm:
    """The algorithm named by ``system.experiment.algorithm`` (a key of :data:`ALGORITHMS`).

    Raises
    ------
    ConfigurationError
        An unknown name (the message lists the known ones).
    """
    name = system.experiment.algorithm
    try:
        cls = ALGORITHMS[name]
    except (KeyError, TypeError):
        raise ConfigurationError(f"experiment.algorithm = {name!r} is unknown; use "
                                 f"{' or '.join(repr(n) for n in ALGORITHMS)}") from None
    return cls(system, slaves, bus)
