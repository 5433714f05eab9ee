"""FMU ``SignalSum``: ``y = k1*u1 + ... + k8*u8 + offset``, a summing junction.

SSP 1.0 connections join one connector to one connector, so a summed input
(``"from": [a, b]`` in topology.json, an OSP ``Sum`` function) needs a
component that adds: ``cosim export --format ssp`` inserts one
``SignalSum`` per summed connection (unused inputs stay 0).

Variables
---------
inputs ``u1`` .. ``u8`` (Real, start 0, unitless: the sum passes any unit)
output ``y`` (Real, ``initial="exact"``, start 0)
parameters ``k1`` .. ``k8`` (Real, start 1): per-input gains;
``offset`` (Real, start 0): added to the sum.

Timing: ``y`` is algebraic in the inputs (direct feed-through, declared in
ModelStructure): a ``fmi2GetReal`` after ``fmi2SetReal`` already sees the
new inputs, in initialisation mode too, so initial values propagate through
it. ``fmi2DoStep`` does nothing. Under a Jacobi master (libcosim
``fixedStep``) outputs are read only after ``fmi2DoStep``, so a path through
a ``SignalSum`` is one base step later than a direct summed connection;
under Gauss-Seidel with the sum ordered between its sources and its target
there is no extra delay (see ``docs/topology.md``, "Running SSP and OSP
systems").

Pure Python (no numpy, no ``teleop_models``).
"""

from __future__ import annotations

from xml.etree.ElementTree import Element

from pythonfmu import DefaultExperiment, Fmi2Causality, Fmi2Slave, Fmi2Variability
from pythonfmu.enums import Fmi2Initial
from pythonfmu.variables import Real

from teleop_fmus.wrapper import bootstrap, declared_starts

bootstrap(globals(), "teleop_fmus.wrapper")   # pythonfmu 0.7 reference-count workaround

__all__ = ["SignalSum", "N_INPUTS"]

#: Number of summed inputs ``u1`` .. ``uN``.
N_INPUTS = 8


class SignalSum(Fmi2Slave):
    """Weighted sum ``y = sum_i k_i u_i + offset`` of up to eight Real signals."""

    description = ("Summing junction y = k1*u1 + ... + k8*u8 + offset (unused inputs 0); "
                   "stands in for summed connections in SSP 1.0")
    author = "teleop-cosim"
    license = "MIT"
    version = "0.1.0"
    #: algebraic (exact at any step); the step is the export's (cosim export writes it)
    default_experiment = DefaultExperiment(start_time=0.0, step_size=1e-3)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._u = [0.0] * N_INPUTS
        self._k = [1.0] * N_INPUTS
        self.offset = 0.0
        for i in range(N_INPUTS):
            self.register_variable(Real(
                f"u{i + 1}", description=f"summand {i + 1}", causality=Fmi2Causality.input,
                variability=Fmi2Variability.continuous,
                getter=self._item(self._u, i), setter=self._store(self._u, i)))
        self.register_variable(Real(
            "y", description="k1*u1 + ... + k8*u8 + offset", causality=Fmi2Causality.output,
            variability=Fmi2Variability.continuous, initial=Fmi2Initial.exact,
            getter=self._y))
        for i in range(N_INPUTS):
            self.register_variable(Real(
                f"k{i + 1}", description=f"gain of u{i + 1}", causality=Fmi2Causality.parameter,
                variability=Fmi2Variability.fixed,
                getter=self._item(self._k, i), setter=self._store(self._k, i)))
        self.register_variable(Real(
            "offset", description="added to the weighted sum", causality=Fmi2Causality.parameter,
            variability=Fmi2Variability.fixed))
        declared = declared_starts(kwargs.get("resources"))   # an exported copy's start values
        self._k[:] = [float(declared.get(f"k{i + 1}", k)) for i, k in enumerate(self._k)]
        self.offset = float(declared.get("offset", self.offset))

    @staticmethod
    def _item(values: list, i: int):
        return lambda: values[i]

    @staticmethod
    def _store(values: list, i: int):
        def setter(value: float) -> None:
            values[i] = float(value)
        return setter

    def _y(self) -> float:
        s = 0.0
        for k, u in zip(self._k, self._u):
            s += k * u
        return s + self.offset

    def do_step(self, current_time: float, step_size: float) -> bool:
        """Nothing to integrate: ``y`` follows the inputs at once."""
        return True

    def to_xml(self, model_options: dict = dict()) -> Element:  # noqa: B006 (pythonfmu's signature)
        """modelDescription.xml with ``y`` depending on every ``u_i`` (direct feed-through)."""
        root = super().to_xml(model_options)
        names = [sv.get("name") for sv in root.find("ModelVariables")]
        index = {n: str(i) for i, n in enumerate(names, start=1)}
        inputs = [index[f"u{i + 1}"] for i in range(N_INPUTS)]
        for unknown in root.find("ModelStructure").find("Outputs"):
            unknown.set("dependencies", " ".join(inputs))
            unknown.set("dependenciesKind", " ".join("dependent" for _ in inputs))
        return root
