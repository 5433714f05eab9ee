"""cosim: an fmpy-based FMI co-simulation orchestrator with port-energy accounting.

:mod:`cosim.engine` is generic FMI: FMUs, connections and energy, never friction physics.
:mod:`cosim.teleop` is the teleoperator application on it; :mod:`cosim.cli` the command line.
"""

__version__ = "0.1.0"
