"""cosim: an fmpy-based FMI 2.0 co-simulation orchestrator with port-energy accounting.

Generic FMI: it knows FMUs, connections and energy, never friction physics
(it never imports :mod:`teleop_models`).
"""

__version__ = "0.1.0"
