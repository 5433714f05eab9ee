"""Declarative pythonfmu base shared by the six teleoperator FMUs.

An FMU script subclasses :class:`BlockSlave` and names, in a few class
attributes, the :class:`teleop_models.block.Block` it wraps:

* ``model_class``: the Block subclass. Its ``input_names``/``output_names``
  and ``port_info`` (port -> (SI unit, description)) are the one place the
  FMU's inputs and outputs come from.
* ``parameters``: a tuple of :class:`ParamSpec` (flat FMU parameter names,
  start values = the DESIGN defaults, units, descriptions), usually made by
  :func:`params_from_dataclass` from the model's frozen parameter dataclass.
* :meth:`BlockSlave.build_model` (override only when the FMU's flat
  parameter names differ from the model's structure): ``values`` -> Block.

Life cycle (FMI 2.0 co-simulation, as pythonfmu 0.7 drives it):

* instantiation builds the model with the default parameters, so every
  output has a start value (``initial="exact"``) before initialisation;
* parameters are final at ``fmi2ExitInitializationMode``: the model is then
  rebuilt, and invalid parameters (``ValueError`` from the model's parameter
  dataclass, naming the parameter) are logged with status fmi2Error and
  re-raised, which pythonfmu reports as a failed (fmi2Fatal) call;
* ``fmi2SetReal`` on an input forwards it to the model at once (so a
  feed-through output read afterwards sees it); a non-finite value is held
  back and the next ``fmi2DoStep`` refuses with fmi2Discard and a log message
  naming the input, so no NaN ever reaches an output;
* ``fmi2DoStep`` steps the model over the communication interval (inputs
  held, zero-order hold) and checks that the outputs are finite;
* ``fmi2GetReal``/``fmi2SetReal`` take a fast path: pythonfmu's default
  looks every value reference up, type-checks it and calls one lambda per
  variable; here each distinct list of value references a master uses
  (usually one per direction) is compiled once into one accessor (an
  ``operator.attrgetter`` over the model's outputs, or a tuple of setters)
  and reused, with the same values and the same ``TypeError`` for a
  non-Real reference (see ``docs/performance.md``);
* ``fmi2GetFMUstate``/``fmi2SetFMUstate`` save/restore the model's complete
  private state (``Block.get_state``/``set_state``) with the held inputs;
  serialisation uses pickle (the bytes stay with the master that made them).

Only ``teleop_models``, ``pythonfmu``, numpy and the standard library are
imported, so the FMU runs from its bundled resources.
"""

from __future__ import annotations

import ctypes
import importlib
import math
import os
import pickle
import sys
from dataclasses import MISSING, dataclass, fields
from operator import attrgetter
from typing import Any, Callable, ClassVar, Mapping
from xml.etree.ElementTree import Element, SubElement

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability
from pythonfmu.enums import Fmi2Initial, Fmi2Status
from pythonfmu.variables import Real, String

__all__ = ["ParamSpec", "params_from_dataclass", "BlockSlave", "RealWithUnit", "SI_UNITS",
           "bootstrap"]

#: SI base-unit exponents (kg, m, s) of the units the models use.
SI_UNITS: dict[str, dict[str, int]] = {
    "1": {}, "m": {"m": 1}, "m/s": {"m": 1, "s": -1}, "s": {"s": 1}, "kg": {"kg": 1},
    "N": {"kg": 1, "m": 1, "s": -2}, "J": {"kg": 1, "m": 2, "s": -2},
    "W": {"kg": 1, "m": 2, "s": -3}, "N/m": {"kg": 1, "s": -2},
    "N.s/m": {"kg": 1, "s": -1}, "m/s2": {"m": 1, "s": -2},
}


def bootstrap(script_globals: dict[str, Any], module: str):
    """Set up an FMU script module and import its model module.

    Call once at the top level of every FMU script, as
    ``_model = bootstrap(globals(), "teleop_models.compensator")``. It

    * compensates a reference-count bug of pythonfmu 0.7's C++ loader: each
      ``fmi2Instantiate`` re-executes the script's top-level code against the
      module's globals and then releases one reference to that dict too many
      (``Py_DECREF`` of the borrowed ``PyModule_GetDict`` result). Left alone,
      a script module whose dict has few referrers is freed while still in
      use, and the process crashes later in the garbage collector. One extra
      reference taken here on every execution of the top-level code balances
      it (the import adds one spare, so the count never dips below the truth);
    * imports ``module`` with this FMU's bundled copy of its package (a
      sibling of the script in the FMU's resources) appended to the
      package's ``__path__``: several FMUs loaded into one process share one
      ``teleop_models`` (from the first FMU that imported it); if that FMU's
      extracted folder has since been removed, importing a submodule not yet
      loaded would otherwise fail.

    Parameters
    ----------
    script_globals : dict
        ``globals()`` of the FMU script.
    module : str
        Dotted name of the model module.

    Returns
    -------
    module
        The imported model module.
    """
    ctypes.pythonapi.Py_IncRef(ctypes.py_object(script_globals))
    package = module.split(".")[0]
    loaded = sys.modules.get(package)
    script_file = script_globals.get("__file__") or ""
    bundled = os.path.join(os.path.dirname(os.path.abspath(script_file)), package)
    if loaded is not None and os.path.isdir(bundled) and bundled not in list(loaded.__path__):
        loaded.__path__.append(bundled)
    return importlib.import_module(module)


@dataclass(frozen=True)
class ParamSpec:
    """One FMU parameter.

    Parameters
    ----------
    name : str
        FMU variable name (the DESIGN contract; never renamed).
    start : float or str
        Start (default) value; a ``str`` makes a String parameter.
    unit : str
        SI unit ("" for strings and unitless values).
    description : str
        One line for modelDescription.xml.
    """

    name: str
    start: float | str
    unit: str = ""
    description: str = ""

    @property
    def is_string(self) -> bool:
        """True for a String parameter (e.g. a model or trajectory choice)."""
        return isinstance(self.start, str)


def params_from_dataclass(cls: type, exclude: tuple[str, ...] = ()) -> tuple[ParamSpec, ...]:
    """FMU parameters from the scalar fields of a parameter dataclass.

    Parameters
    ----------
    cls : type
        Frozen parameter dataclass; each field's ``metadata`` carries
        ``"unit"`` and ``"description"``.
    exclude : tuple of str
        Field names not exposed one-to-one (mapped by hand instead).

    Returns
    -------
    tuple of ParamSpec
        In field order; numbers become Real parameters, strings String ones.
    """
    specs = []
    for f in fields(cls):
        if f.name in exclude:
            continue
        default = f.default
        if default is MISSING and f.default_factory is not MISSING:  # type: ignore[misc]
            default = f.default_factory()  # type: ignore[misc]
        if isinstance(default, bool) or not isinstance(default, (int, float, str)):
            raise TypeError(f"{cls.__name__}.{f.name}: default {default!r} is not a number or "
                            f"string; exclude the field and map it in the FMU's build_model")
        start = default if isinstance(default, str) else float(default)
        specs.append(ParamSpec(f.name, start, f.metadata.get("unit", ""),
                               f.metadata.get("description", "")))
    return tuple(specs)


class RealWithUnit(Real):
    """A pythonfmu ``Real`` that also declares its SI ``unit``."""

    def __init__(self, name: str, unit: str = "", **kwargs: Any) -> None:
        super().__init__(name, **kwargs)
        self.unit = unit

    def to_xml(self) -> Element:
        if self.start is not None and self.start == 0:
            self.start = 0.0  # "0", never "-0"
        node = super().to_xml()
        if self.unit:
            node.find("Real").set("unit", self.unit)
        return node


def _unit_definitions(units: set[str]) -> Element:
    node = Element("UnitDefinitions")
    for unit in sorted(units):
        u = SubElement(node, "Unit", {"name": unit})
        exps = SI_UNITS.get(unit)
        if exps is not None:
            SubElement(u, "BaseUnit", {k: str(v) for k, v in exps.items()})
    return node


def _declare_dependencies(root: Element, feedthrough: Mapping[str, tuple[str, ...]] | None) -> None:
    """Write each output's direct feed-through into ModelStructure/Outputs (``dependencies``).

    ``feedthrough`` is the model's declaration (output -> inputs it depends
    on; unlisted outputs depend on none). ``None`` leaves the attribute out,
    which tells a master to assume every output depends on every input.
    """
    if feedthrough is None:
        return
    index = {sv.get("name"): str(i) for i, sv in enumerate(root.find("ModelVariables"), start=1)}
    name_of = {i: name for name, i in index.items()}
    for unknown in root.find("ModelStructure").find("Outputs"):
        inputs = feedthrough.get(name_of[unknown.get("index")], ())
        unknown.set("dependencies", " ".join(index[n] for n in inputs))
        if inputs:
            unknown.set("dependenciesKind", " ".join("dependent" for _ in inputs))


def _finite(value: float) -> bool:
    return value == value and value not in (math.inf, -math.inf)


class BlockSlave(Fmi2Slave):
    """pythonfmu slave wrapping one :class:`teleop_models.block.Block`.

    Subclasses set ``model_class``, ``params_class``, ``parameters`` and
    ``description`` and, where the flat FMU parameters differ from the
    model's structure, override :meth:`build_model`. The class name is the
    FMU's model identifier and must equal the script's file name.
    """

    model_class: ClassVar[type]
    params_class: ClassVar[type]
    parameters: ClassVar[tuple[ParamSpec, ...]] = ()
    description: ClassVar[str] = ""
    author = "teleop-cosim"
    license = "MIT"
    version = "0.1.0"

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._values: dict[str, Any] = {p.name: p.start for p in self.parameters}
        self._start_time = 0.0
        self._bad_inputs: dict[str, float] = {}
        self._model = self.build_model(dict(self._values))
        self._inputs: dict[str, float] = {n: self._model.input(n) for n in self.model_class.input_names}
        self._outputs: tuple[tuple[str, Callable[[], float]], ...] = tuple(
            (name, self._output_getter(name)) for name in self.model_class.output_names)
        self._register_ports()
        self._register_parameters()
        self._all_outputs = attrgetter(*self.model_class.output_names) \
            if len(self.model_class.output_names) > 1 else None
        self._readers: dict[tuple[int, ...], Callable[[], list]] = {}
        self._writers: dict[tuple[int, ...], Callable[[Any], None]] = {}

    # -- declaration -------------------------------------------------------
    #: An FMU parameter that is a keyword of the model's constructor rather
    #: than a field of ``params_class`` (e.g. the initial position ``q0``).
    constructor_parameter: ClassVar[str | None] = None

    def build_model(self, values: Mapping[str, Any]):
        """Make the model from the FMU parameter ``values`` (name -> value).

        The default passes them one-to-one to ``params_class`` (the model's
        frozen parameter dataclass, which raises ``ValueError`` naming an
        invalid parameter) and that to ``model_class``, with
        ``constructor_parameter`` (if any) as a constructor keyword.
        """
        values = dict(values)
        extra = {}
        if self.constructor_parameter:
            extra[self.constructor_parameter] = values.pop(self.constructor_parameter)
        return self.model_class(self.params_class(**values), **extra)

    def _port_meta(self, name: str) -> tuple[str, str]:
        info = getattr(self.model_class, "port_info", {})
        unit, text = info.get(name, ("", ""))
        return unit, text

    def _register_ports(self) -> None:
        for name in self.model_class.input_names:
            unit, text = self._port_meta(name)
            self.register_variable(RealWithUnit(
                name, unit=unit, description=text, causality=Fmi2Causality.input,
                variability=Fmi2Variability.continuous,
                getter=self._input_getter(name), setter=self._input_setter(name)))
        for name, getter in self._outputs:
            unit, text = self._port_meta(name)
            self.register_variable(RealWithUnit(
                name, unit=unit, description=text, causality=Fmi2Causality.output,
                variability=Fmi2Variability.continuous, initial=Fmi2Initial.exact,
                getter=getter))

    def _register_parameters(self) -> None:
        for spec in self.parameters:
            common = dict(description=spec.description, causality=Fmi2Causality.parameter,
                          variability=Fmi2Variability.fixed,
                          getter=self._param_getter(spec.name), setter=self._param_setter(spec))
            if spec.is_string:
                self.register_variable(String(spec.name, **common))
            else:
                self.register_variable(RealWithUnit(spec.name, unit=spec.unit, **common))

    def _input_getter(self, name: str) -> Callable[[], float]:
        inputs = self._inputs
        return lambda: inputs[name]

    def _input_setter(self, name: str) -> Callable[[float], None]:
        inputs, bad = self._inputs, self._bad_inputs

        def setter(value: float) -> None:
            inputs[name] = value
            if _finite(value):
                self._model.set_input(name, value)
                if bad:
                    bad.pop(name, None)
            else:
                bad[name] = value
        return setter

    def _output_getter(self, name: str) -> Callable[[], float]:
        return lambda: getattr(self._model, name)

    def _param_getter(self, name: str) -> Callable[[], Any]:
        values = self._values
        return lambda: values[name]

    def _param_setter(self, spec: ParamSpec) -> Callable[[Any], None]:
        values = self._values
        if spec.is_string:
            def setter(value: Any) -> None:
                values[spec.name] = str(value)
        else:
            def setter(value: Any) -> None:
                values[spec.name] = float(value)
        return setter

    # -- fast fmi2GetReal / fmi2SetReal ----------------------------------------
    _MAX_CACHED = 64    # distinct value-reference lists compiled per instance

    def _real_var(self, vr: int) -> Real:
        var = self.vars[vr]
        if not isinstance(var, Real):
            raise TypeError(f"Variable with valueReference={vr} is not of type Real!")
        return var

    def _compile_reader(self, vrs: tuple[int, ...]) -> Callable[[], list]:
        """One callable returning the values of ``vrs`` (floats, in order)."""
        variables = [self._real_var(vr) for vr in vrs]
        outputs = set(self.model_class.output_names)
        if vrs and all(v.causality == Fmi2Causality.output and v.name in outputs
                       for v in variables):
            names = [v.name for v in variables]
            if len(names) == 1:
                name = names[0]
                return lambda: [float(getattr(self._model, name))]
            get = attrgetter(*names)
            return lambda: list(map(float, get(self._model)))
        getters = tuple(v.getter for v in variables)
        return lambda: [float(g()) for g in getters]

    def _compile_writer(self, vrs: tuple[int, ...]) -> Callable[[Any], None]:
        """One callable setting ``vrs`` from a sequence of values (in order)."""
        variables = [self._real_var(vr) for vr in vrs]
        for v in variables:
            if v.setter is None:
                raise TypeError(f"Variable with valueReference={v.value_reference} "
                                f"({v.name}) cannot be set")
        inputs = set(self.model_class.input_names)
        if all(v.causality == Fmi2Causality.input and v.name in inputs for v in variables):
            names = tuple(v.name for v in variables)
            held, bad = self._inputs, self._bad_inputs

            def write_inputs(values) -> None:
                set_input = self._model.set_input
                for name, value in zip(names, values):
                    held[name] = value
                    if value - value == 0.0:          # finite (nan and +-inf give nan)
                        set_input(name, value)
                        if bad:
                            bad.pop(name, None)
                    else:
                        bad[name] = value
            return write_inputs
        setters = tuple(v.setter for v in variables)

        def write(values) -> None:
            for setter, value in zip(setters, values):
                setter(value)
        return write

    def get_real(self, vrs):
        """Values of the Real variables ``vrs`` (pythonfmu's ``fmi2GetReal`` hook)."""
        key = tuple(vrs)
        reader = self._readers.get(key)
        if reader is None:
            reader = self._compile_reader(key)
            if len(self._readers) < self._MAX_CACHED:
                self._readers[key] = reader
        return reader()

    def set_real(self, vrs, values) -> None:
        """Set the Real variables ``vrs`` (pythonfmu's ``fmi2SetReal`` hook)."""
        key = tuple(vrs)
        writer = self._writers.get(key)
        if writer is None:
            writer = self._compile_writer(key)
            if len(self._writers) < self._MAX_CACHED:
                self._writers[key] = writer
        writer(values)

    def to_xml(self, model_options: dict[str, str] = dict()) -> Element:  # noqa: B006 (pythonfmu's signature)
        """modelDescription.xml with a ``UnitDefinitions`` section for the declared units."""
        root = super().to_xml(model_options)
        units = {v.unit for v in self.vars.values() if isinstance(v, RealWithUnit) and v.unit}
        if units:
            index = list(root).index(root.find("CoSimulation")) + 1
            root.insert(index, _unit_definitions(units))
        _declare_dependencies(root, self.model_class.feedthrough)
        return root

    # -- FMI life cycle ------------------------------------------------------
    def setup_experiment(self, start_time: float, stop_time: float | None = None,
                         tolerance: float | None = None) -> None:
        self._start_time = float(start_time)

    def enter_initialization_mode(self) -> None:
        try:  # outputs read during initialisation reflect the parameters set so far
            self._rebuild()
        except (TypeError, ValueError):
            pass  # reported, with the parameter named, at exit_initialization_mode

    def exit_initialization_mode(self) -> None:
        try:
            self._rebuild()
        except (TypeError, ValueError) as exc:
            self.log(f"{self.modelName} instance {self.instance_name!r}: invalid parameters: {exc}. "
                     f"Set a valid value before fmi2ExitInitializationMode.", Fmi2Status.error)
            raise

    def _rebuild(self) -> None:
        model = self.build_model(dict(self._values))
        for name, value in self._inputs.items():
            if _finite(value):
                model.set_input(name, value)
        self._model = model

    def do_step(self, current_time: float, step_size: float) -> bool:
        if self._bad_inputs:
            name, value = next(iter(self._bad_inputs.items()))
            self.log(f"{self.modelName} instance {self.instance_name!r}: input {name} = {value} is not "
                     f"finite at t = {current_time} s; step refused. Check the output connected to "
                     f"{name}.", Fmi2Status.error)
            return False
        try:
            self._model.step(step_size)
        except (ValueError, ArithmeticError) as exc:
            self.log(f"{self.modelName} instance {self.instance_name!r}: step at t = {current_time} s "
                     f"failed: {exc}", Fmi2Status.error)
            return False
        if self._all_outputs is not None:
            total = sum(self._all_outputs(self._model))
            if total - total == 0.0:   # all finite; nan/inf (or an overflow) -> check one by one
                return True
        for name, get in self._outputs:
            value = get()
            if not _finite(value):
                self.log(f"{self.modelName} instance {self.instance_name!r}: output {name} = {value} "
                         f"after the step at t = {current_time} s", Fmi2Status.error)
                return False
        return True

    # -- FMU state (fmi2GetFMUstate / fmi2SetFMUstate) ------------------------
    def _get_fmu_state(self) -> dict[str, Any]:
        return {"values": dict(self._values), "inputs": dict(self._inputs),
                "bad_inputs": dict(self._bad_inputs), "model": self._model.get_state()}

    def _set_fmu_state(self, state: dict[str, Any]) -> None:
        if state["values"] != self._values:
            self._values.clear()
            self._values.update(state["values"])
            self._model = self.build_model(dict(self._values))
        self._inputs.clear()
        self._inputs.update(state["inputs"])
        self._bad_inputs.clear()
        self._bad_inputs.update(state["bad_inputs"])
        self._model.set_state(state["model"])

    @staticmethod
    def _fmu_state_to_bytes(state: dict[str, Any]) -> bytes:
        return pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL)

    @staticmethod
    def _fmu_state_from_bytes(state: bytes) -> dict[str, Any]:
        return pickle.loads(state)  # noqa: S301 - bytes produced by _fmu_state_to_bytes for this master
