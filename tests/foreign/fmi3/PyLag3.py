"""PyLag3: a first-order lag T x' = k u - x as an FMI 3.0 co-simulation FMU made with PythonFMU3.

The exact zero-order-hold step x(t + h) = a x + (1 - a) k u, a = exp(-h / T); outputs x (Float64),
steps (Int32, fmi3DoStep calls) and above (Boolean, x > 1). Built by ``tests/test_fmi3.py``
with ``python -m pythonfmu3 build``.
"""
import math

from pythonfmu3 import Boolean, Float64, Fmi3Causality, Fmi3Slave, Fmi3Variability, Int32


class PyLag3(Fmi3Slave):
    """first-order lag T x' = k u - x, exact zero-order-hold step"""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.time = 0.0
        self.u = 0.0
        self.x = 1.0
        self.T = 0.5
        self.k = 2.0
        self.steps = 0
        self.above = False
        self.register_variable(Float64("time", causality=Fmi3Causality.independent,
                                       variability=Fmi3Variability.continuous))
        self.register_variable(Float64("u", causality=Fmi3Causality.input, start=0.0))
        self.register_variable(Float64("x", causality=Fmi3Causality.output))
        self.register_variable(Float64("T", causality=Fmi3Causality.parameter,
                                       variability=Fmi3Variability.tunable, start=0.5))
        self.register_variable(Float64("k", causality=Fmi3Causality.parameter,
                                       variability=Fmi3Variability.tunable, start=2.0))
        self.register_variable(Int32("steps", causality=Fmi3Causality.output))
        self.register_variable(Boolean("above", causality=Fmi3Causality.output))

    def do_step(self, current_time, step_size):
        a = math.exp(-step_size / self.T)
        self.x = a * self.x + (1 - a) * self.k * self.u
        self.steps += 1
        self.above = self.x > 1.0
        self.time = current_time + step_size
        return True
