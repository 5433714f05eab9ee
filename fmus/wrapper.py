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
  dataclass, naming the parameter) are logged with status fmi2Error (the
  FMU's loader then returns fmi2Error and refuses every later ``fmi2DoStep``
  with fmi2Error); without the loader, every later ``fmi2DoStep`` is refused
  (fmi2Discard), for hosts that read no status;
* no exception ever leaves a hook pythonfmu calls (:func:`_fails_safe`): an
  exception that escapes makes pythonfmu 0.7 release the instance's Python
  objects while keeping their pointers, and the next call crashes the host.
  A failing hook logs the exception with status fmi2Error and returns a
  neutral value (NaN for a Real read, which the status marks unusable); the
  loader (``loader/fmu_loader.c``) turns the message into fmi2Error and
  follows FMI 2.0's state machine from there (docs/fmus.md, "Failures");
* ``fmi2SetReal`` on an input forwards it to the model at once (so a
  feed-through output read afterwards sees it); a non-finite value is held
  back and the next ``fmi2DoStep`` refuses with fmi2Discard and a log message
  naming the input, so no NaN ever reaches an output;
* ``fmi2DoStep`` steps the model over the communication interval (inputs
  held, zero-order hold) and checks that the outputs are finite;
* ``fmi2GetReal``/``fmi2SetReal`` take a fast path (pythonfmu's
  default looks every value reference up, type-checks it and calls one
  lambda per variable): each distinct list of value references a master
  uses (usually one per direction) is compiled once and reused. A set of
  inputs is one call of the model's bulk writer (``Block.input_writer``,
  all values checked finite at once); ``fmi2DoStep`` reads all outputs in
  one call (``Block.output_reader``), checks them with one sum and keeps
  the tuple, from which ``fmi2GetReal`` picks its values until the next
  set or step. Same values and the same ``TypeError`` for a non-Real
  reference as the default (see ``docs/performance.md``);
* ``fmi2GetFMUstate``/``fmi2SetFMUstate`` save/restore the model's complete
  private state (``Block.get_state``/``set_state``) with the held inputs;
  serialisation uses pickle (the bytes stay with the master that made them).

Only ``teleop_models``, ``pythonfmu`` and the standard library are imported
(no numpy, no other package), so the FMU runs from its bundled resources in
any CPython 3.10+ (the interpreter the FMU's loader starts has no
site-packages; ``docs/fmus.md``).
"""

from __future__ import annotations

import ctypes
import functools
import importlib
import math
import os
import pickle
import sys
from dataclasses import MISSING, dataclass, fields
from operator import itemgetter
from typing import Any, Callable, ClassVar, Mapping, Sequence
from xml.etree.ElementTree import Element, SubElement

from pythonfmu import DefaultExperiment, Fmi2Causality, Fmi2Slave, Fmi2Variability
from pythonfmu.enums import Fmi2Initial, Fmi2Status
from pythonfmu.variables import Real, String

__all__ = ["ParamSpec", "params_from_dataclass", "BlockSlave", "RealWithUnit", "SI_UNITS",
           "bootstrap", "declared_starts"]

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


def declared_starts(resources: str | None) -> dict[str, str]:
    """The parameters' start values in the FMU's own ``modelDescription.xml`` (name -> text).

    An exported FMU copy (``cosim export``) carries a component's parameter
    values as the start values of its ``modelDescription.xml``, so that a host
    that sets no parameter (FMI 2.0 lets it rely on the start values) runs the
    component as the topology says. The FMU reads them at instantiation; for
    an FMU as built they equal the defaults.

    Parameters
    ----------
    resources : str or None
        The FMU's resources folder (pythonfmu's ``resources`` argument); the
        description is its sibling ``../modelDescription.xml``.

    Returns
    -------
    dict
        ``{}`` when there is no description (while the FMU is being built).
    """
    if not resources:
        return {}
    path = os.path.join(os.path.dirname(os.path.abspath(resources)), "modelDescription.xml")
    if not os.path.isfile(path):
        return {}
    from xml.etree.ElementTree import parse
    starts = {}
    for sv in parse(path).getroot().iter("ScalarVariable"):
        if sv.get("causality") == "parameter":
            for typed in sv:
                if typed.get("start") is not None:
                    starts[sv.get("name")] = typed.get("start")
    return starts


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
    choices : tuple of str
        For a String parameter: its allowed values (empty: any string). They
        are declared in modelDescription.xml twice, for people and for tools:
        the description ends in ``(one of: a, b, c)``, and the
        ``VendorAnnotations`` entry of the tool ``cosim`` lists them
        (:func:`_annotations`; docs/fmus.md).
    """

    name: str
    start: float | str
    unit: str = ""
    description: str = ""
    choices: tuple[str, ...] = ()

    @property
    def full_description(self) -> str:
        """The description with the allowed values, ``text (one of: a, b, c)``."""
        if not self.choices:
            return self.description
        return f"{self.description} (one of: {', '.join(self.choices)})".lstrip()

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
        ``"unit"`` and ``"description"``, a String field's also ``"choices"``
        (its allowed values, when they are a fixed set).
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
                               f.metadata.get("description", ""),
                               tuple(f.metadata.get("choices", ()))))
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


#: The tool name of the ``VendorAnnotations`` entry that lists String parameters' allowed values.
ANNOTATION_TOOL = "cosim"


def _annotations(root: Element, specs, optional: Sequence[str]) -> None:
    """Declare each String parameter's allowed values and the model's optional inputs in
    ``VendorAnnotations`` (before ``ModelVariables``, where FMI 2.0 puts it)::

        <VendorAnnotations><Tool name="cosim">
          <AllowedValues variable="model"><Value>free</Value>...</AllowedValues>
          <OptionalInput variable="c_line"/>
        </Tool></VendorAnnotations>

    An optional input (``Block.optional_inputs``) left at its start value leaves the
    model's law as without the port, so a master need not warn that it is unconnected.
    """
    chosen = [s for s in specs if s.is_string and s.choices]
    if not chosen and not optional:
        return
    node = Element("VendorAnnotations")
    tool = SubElement(node, "Tool", {"name": ANNOTATION_TOOL})
    for spec in chosen:
        entry = SubElement(tool, "AllowedValues", {"variable": spec.name})
        for value in spec.choices:
            SubElement(entry, "Value").text = value
    for name in optional:
        SubElement(tool, "OptionalInput", {"variable": name})
    root.insert(list(root).index(root.find("ModelVariables")), node)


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


def _fails_safe(fallback: Callable[[tuple], Any] = lambda args: None):
    """Decorate a pythonfmu hook so that no exception leaves it.

    An exception is logged with status fmi2Error (naming the instance, the
    hook and the exception) and ``fallback(args)`` is returned instead.

    Parameters
    ----------
    fallback : callable
        ``args -> value`` the hook returns after an exception (``args``: the
        hook's positional arguments; the value references come first).
    """
    def wrap(method: Callable) -> Callable:
        @functools.wraps(method)
        def hook(self, *args):
            try:
                return method(self, *args)
            except Exception as exc:  # noqa: BLE001 - the host must get a status, never a crash
                _log_failure(self, method.__name__, exc)
                return fallback(args)
        return hook
    return wrap


def _log_failure(slave, hook: str, exc: Exception) -> None:
    """Log an exception a hook caught, with status fmi2Error (the instance, the hook, the
    exception): what :func:`_fails_safe` does, for the hot hooks that catch inline."""
    slave.log(f"{slave.modelName} instance {slave.instance_name!r}: {hook} failed: "
              f"{type(exc).__name__}: {exc}", Fmi2Status.error)


def _filled(value: Any) -> Callable[[tuple], list]:
    """A :func:`_fails_safe` fallback: ``value`` once per value reference."""
    return lambda args: [value] * len(args[0])


class BlockSlave(Fmi2Slave):
    """pythonfmu slave wrapping one :class:`teleop_models.block.Block`.

    Subclasses set ``model_class``, ``params_class``, ``parameters`` and
    ``description`` and, where the flat FMU parameters differ from the
    model's structure, override :meth:`build_model`. The class name is the
    FMU's model identifier and must equal the script's file name.
    """

    model_class: ClassVar[type]
    params_class: ClassVar[type]
    #: modelDescription.xml's DefaultExperiment: a communication step (s) at which the FMU
    #: alone, fed smooth inputs, is within 1 % (root mean square, of each output's range) of
    #: itself at an eighth of it (measured: tests/test_fmu_hosts.py). Not the step of a network:
    #: ``cosim export`` measures that one for the exported system.
    default_experiment: ClassVar[DefaultExperiment] = DefaultExperiment(start_time=0.0,
                                                                        step_size=1e-3)
    parameters: ClassVar[tuple[ParamSpec, ...]] = ()
    description: ClassVar[str] = ""
    author = "teleop-cosim"
    license = "MIT"
    version = "0.1.0"

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._values: dict[str, Any] = {p.name: p.start for p in self.parameters}
        declared = declared_starts(kwargs.get("resources"))
        for spec in self.parameters:
            if spec.name in declared:
                text = declared[spec.name]
                self._values[spec.name] = text if spec.is_string else float(text)
        self._start_time = 0.0
        self._bad_inputs: dict[str, float] = {}    # non-finite inputs held back from the model
        self._invalid: str | None = None           # why the parameters were refused
        self._readers: dict[tuple[int, ...], tuple] = {}
        self._writers: dict[tuple[int, ...], tuple] = {}
        self._input_setters: dict[str, Callable[[float], None]] = {}
        self._bind(self.build_model(dict(self._values)))
        self._register_ports()
        self._register_parameters()

    def _bind(self, model) -> None:
        """Make ``model`` the wrapped one: bound methods for the hot path, caches dropped."""
        self._model = model
        self._step = model.stepper()
        self._all_outputs = model.output_reader(self.model_class.output_names)
        self._out_cache: tuple | None = None    # all outputs, valid until the next set/step
        self._readers.clear()
        self._writers.clear()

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
        for name in self.model_class.output_names:
            unit, text = self._port_meta(name)
            self.register_variable(RealWithUnit(
                name, unit=unit, description=text, causality=Fmi2Causality.output,
                variability=Fmi2Variability.continuous, initial=Fmi2Initial.exact,
                getter=self._output_getter(name)))

    def _register_parameters(self) -> None:
        for spec in self.parameters:
            common = dict(description=spec.full_description, causality=Fmi2Causality.parameter,
                          variability=Fmi2Variability.fixed,
                          getter=self._param_getter(spec.name), setter=self._param_setter(spec))
            if spec.is_string:
                self.register_variable(String(spec.name, **common))
            else:
                self.register_variable(RealWithUnit(spec.name, unit=spec.unit, **common))

    def _input_getter(self, name: str) -> Callable[[], float]:
        bad = self._bad_inputs
        return lambda: bad[name] if name in bad else self._model.input(name)

    def _input_setter(self, name: str) -> Callable[[float], None]:
        bad = self._bad_inputs

        def setter(value: float) -> None:
            try:
                self._model.set_input(name, value)     # refuses a non-finite value
                bad.pop(name, None)
            except (ValueError, ArithmeticError):
                bad[name] = value
            self._out_cache = None
        self._input_setters[name] = setter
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

    def _compile_reader(self, vrs: tuple[int, ...]) -> tuple[Callable | None, Callable | None]:
        """How :meth:`get_real` reads ``vrs``: ``(pick, None)`` or ``(None, reader)``.

        Outputs only: ``pick`` (an ``itemgetter`` of indices or of a slice)
        takes them from the tuple of all outputs, which :meth:`do_step`
        computes and checks once per step (and :meth:`_refresh_outputs`
        again only after a new input). Anything else: ``reader()`` calls the
        variables' getters.
        """
        variables = [self._real_var(vr) for vr in vrs]
        position = {name: i for i, name in enumerate(self.model_class.output_names)}
        if vrs and all(v.causality == Fmi2Causality.output and v.name in position
                       for v in variables):
            index = [position[v.name] for v in variables]
            first = index[0]
            if index == list(range(first, first + len(index))):
                return itemgetter(slice(first, first + len(index))), None
            return itemgetter(*index), None
        getters = tuple(v.getter for v in variables)
        return None, lambda: [float(g()) for g in getters]

    def _refresh_outputs(self) -> tuple:
        self._out_cache = values = self._all_outputs()
        return values

    def _compile_writer(self, vrs: tuple[int, ...]) -> tuple[Callable[[Any], None], tuple | None]:
        """How :meth:`set_real` writes ``vrs``: ``(write, names)``.

        Inputs only: ``write`` is the model's bulk writer (every value checked
        finite at once, ``ValueError`` otherwise) and ``names`` the inputs;
        anything else: ``write`` calls the variables' setters, ``names`` is None.
        """
        variables = [self._real_var(vr) for vr in vrs]
        for v in variables:
            if v.setter is None:
                raise TypeError(f"Variable with valueReference={v.value_reference} "
                                f"({v.name}) cannot be set")
        inputs = set(self.model_class.input_names)
        if all(v.causality == Fmi2Causality.input and v.name in inputs for v in variables):
            names = tuple(v.name for v in variables)
            return self._model.input_writer(names), names
        setters = tuple(v.setter for v in variables)

        def write(values) -> None:
            for setter, value in zip(setters, values):
                setter(value)
        return write, None

    def get_real(self, vrs):
        """Values of the Real variables ``vrs`` (pythonfmu's ``fmi2GetReal`` hook); NaN for
        each after an exception, which is logged (as :func:`_fails_safe`, caught inline:
        this hook is called every step)."""
        try:
            key = tuple(vrs)
            pick, reader = (self._readers.get(key)
                            or self._cache(self._readers, key, self._compile_reader))
            if reader is not None:
                return reader()
            return list(pick(self._out_cache or self._refresh_outputs()))
        except Exception as exc:  # noqa: BLE001 - the host must get a status, never a crash
            _log_failure(self, "get_real", exc)
            return [math.nan] * len(vrs)

    def set_real(self, vrs, values) -> None:
        """Set the Real variables ``vrs`` (pythonfmu's ``fmi2SetReal`` hook).

        A non-finite input is held back from the model (the next
        :meth:`do_step` refuses, naming it); the others are set. Any other
        exception is logged (as :func:`_fails_safe`, caught inline: this hook is
        called every step).
        """
        try:
            self._out_cache = None
            key = tuple(vrs)
            write, names = (self._writers.get(key)
                            or self._cache(self._writers, key, self._compile_writer))
            if names is None:
                write(values)
                return
            try:
                write(values)
            except (ValueError, ArithmeticError):   # a non-finite value or an overflow: one by one
                setters = self._input_setters
                for name, value in zip(names, values):
                    setters[name](value)
                return
            if self._bad_inputs:
                for name in names:
                    self._bad_inputs.pop(name, None)
        except Exception as exc:  # noqa: BLE001 - the host must get a status, never a crash
            _log_failure(self, "set_real", exc)

    def _cache(self, cache: dict, key: tuple, compile_: Callable) -> Any:
        entry = compile_(key)
        if len(cache) < self._MAX_CACHED:
            cache[key] = entry
        return entry

    def to_xml(self, model_options: dict[str, str] = dict()) -> Element:  # noqa: B006 (pythonfmu's signature)
        """modelDescription.xml with a ``UnitDefinitions`` section for the declared units, the
        outputs' feed-through and the String parameters' allowed values."""
        root = super().to_xml(model_options)
        units = {v.unit for v in self.vars.values() if isinstance(v, RealWithUnit) and v.unit}
        if units:
            index = list(root).index(root.find("CoSimulation")) + 1
            root.insert(index, _unit_definitions(units))
        _declare_dependencies(root, self.model_class.feedthrough)
        _annotations(root, self.parameters, getattr(self.model_class, "optional_inputs", ()))
        return root

    get_integer = _fails_safe(_filled(0))(Fmi2Slave.get_integer)
    get_boolean = _fails_safe(_filled(False))(Fmi2Slave.get_boolean)
    get_string = _fails_safe(_filled(""))(Fmi2Slave.get_string)
    set_integer = _fails_safe()(Fmi2Slave.set_integer)
    set_boolean = _fails_safe()(Fmi2Slave.set_boolean)
    set_string = _fails_safe()(Fmi2Slave.set_string)
    terminate = _fails_safe()(Fmi2Slave.terminate)

    # -- FMI life cycle ------------------------------------------------------
    @_fails_safe()
    def setup_experiment(self, start_time: float, stop_time: float | None = None,
                         tolerance: float | None = None) -> None:
        self._start_time = float(start_time)

    @_fails_safe()
    def enter_initialization_mode(self) -> None:
        try:  # outputs read during initialisation reflect the parameters set so far
            self._rebuild()
        except (TypeError, ValueError):
            pass  # reported, with the parameter named, at exit_initialization_mode

    @_fails_safe()
    def exit_initialization_mode(self) -> None:
        try:
            self._rebuild()
            self._invalid = None
        except (TypeError, ValueError) as exc:
            self._invalid = f"invalid parameters: {exc}"
            self.log(f"{self.modelName} instance {self.instance_name!r}: {self._invalid}. "
                     f"Set a valid value before fmi2ExitInitializationMode.", Fmi2Status.error)

    def _rebuild(self) -> None:
        model, old = self.build_model(dict(self._values)), self._model
        for name in self.model_class.input_names:
            if name not in self._bad_inputs:
                model.set_input(name, old.input(name))
        self._bind(model)

    def do_step(self, current_time: float, step_size: float) -> bool:
        """One step (pythonfmu's ``fmi2DoStep`` hook): False, logged, when it is refused
        or fails; an unexpected exception is logged as :func:`_fails_safe` does (caught
        inline: this hook is called every step)."""
        try:
            if self._invalid:
                self.log(f"{self.modelName} instance {self.instance_name!r}: step at t = "
                         f"{current_time} s refused: {self._invalid}", Fmi2Status.error)
                return False
            if self._bad_inputs:
                name, value = next(iter(self._bad_inputs.items()))
                self.log(f"{self.modelName} instance {self.instance_name!r}: input {name} = "
                         f"{value} is not finite at t = {current_time} s; step refused. Check the "
                         f"output connected to {name}.", Fmi2Status.error)
                return False
            try:
                if not step_size > 0.0:
                    raise ValueError(f"the step size must be > 0, got {step_size}")
                self._step(step_size)
            except (ValueError, ArithmeticError) as exc:
                self._out_cache = None
                self.log(f"{self.modelName} instance {self.instance_name!r}: step at t = "
                         f"{current_time} s failed: {exc}", Fmi2Status.error)
                return False
            self._out_cache = values = self._all_outputs()
            total = sum(values)
            if total - total == 0.0:   # all finite; nan/inf (or an overflow) -> check one by one
                return True
            for name, value in zip(self.model_class.output_names, values):
                if not math.isfinite(value):
                    self.log(f"{self.modelName} instance {self.instance_name!r}: output {name} = "
                             f"{value} after the step at t = {current_time} s", Fmi2Status.error)
                    return False
            return True
        except Exception as exc:  # noqa: BLE001 - the host must get a status, never a crash
            _log_failure(self, "do_step", exc)
            return False

    # -- FMU state (fmi2GetFMUstate / fmi2SetFMUstate) ------------------------
    @_fails_safe()
    def _get_fmu_state(self) -> dict[str, Any]:
        return {"values": dict(self._values), "bad_inputs": dict(self._bad_inputs),
                "model": self._model.get_state()}

    @_fails_safe()
    def _set_fmu_state(self, state: dict[str, Any]) -> None:
        if state["values"] != self._values:
            self._values.clear()
            self._values.update(state["values"])
            self._bind(self.build_model(dict(self._values)))
        self._bad_inputs.clear()
        self._bad_inputs.update(state["bad_inputs"])
        self._model.set_state(state["model"])
        self._out_cache = None

    @staticmethod
    def _fmu_state_to_bytes(state: dict[str, Any]) -> bytes:
        return pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL)

    @staticmethod
    def _fmu_state_from_bytes(state: bytes) -> dict[str, Any]:
        return pickle.loads(state)  # noqa: S301 - bytes produced by _fmu_state_to_bytes for this master
