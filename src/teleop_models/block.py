"""The common shape of every model: a causal block seen only through ports.

Each model of :mod:`teleop_models` is a plain Python object with

* frozen, validated parameters (a dataclass, see :mod:`teleop_models.params`),
* private state (never touched from outside; saved and restored as a whole
  with :meth:`Block.get_state` / :meth:`Block.set_state`),
* named input ports (``input_names``), set with :meth:`Block.set_input` or as
  keyword arguments of :meth:`Block.step`,
* named output ports (``output_names``), read with :meth:`Block.output` or as
  attributes of the same name. An output is a function of the state and of
  the *current* inputs, so a block with direct feed-through (the controller,
  the environment, the compensator) answers a new input at once, as an FMI
  co-simulation slave must. A model defines its outputs once, in
  ``_output_values()`` (all of them, in ``output_names`` order); the bulk
  reader returns that method and every output the class does not define as
  an attribute of its own (typically a bare state variable) is a property
  reading it,
* ``step(dt)``: advance the state over one communication interval of ``dt``
  seconds with the inputs held constant (zero-order hold), through the
  model's one step implementation ``_advance(dt)``.

The FMU wrappers in ``fmus/`` and the monolithic reference simulation both
drive models only through this interface (drake's systems framework, in
miniature). Nothing here knows about FMI.
"""

from __future__ import annotations

import copy
import math
from operator import itemgetter
from typing import Any, Callable, ClassVar, Sequence

__all__ = ["Block"]


class Block:
    """Base class of a model with named input and output ports.

    Subclasses declare ``input_names`` and ``output_names`` and implement
    :meth:`_advance` (the step) and :meth:`_output_values` (the outputs). An
    output name the subclass does not define as an attribute becomes a
    property returning its entry of :meth:`_output_values` (documented from
    ``port_info``), so each output is written once.
    """

    input_names: ClassVar[tuple[str, ...]] = ()
    output_names: ClassVar[tuple[str, ...]] = ()
    #: Direct feed-through: output name -> the inputs its *current* value
    #: depends on. Outputs not listed depend on no input (they are state).
    #: ``None``: not declared (a master must assume every output depends on
    #: every input).
    feedthrough: ClassVar[dict[str, tuple[str, ...]] | None] = None
    #: Inputs whose default value leaves the model's law as if the port did not
    #: exist (an unused transmission-line end): left unconnected, they change
    #: nothing, so a master need not warn of them.
    optional_inputs: ClassVar[tuple[str, ...]] = ()

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if cls._output_values is Block._output_values:
            return                                   # outputs are the class's own attributes
        info = getattr(cls, "port_info", {})
        for i, name in enumerate(cls.output_names):
            if not hasattr(cls, name):
                unit, text = info.get(name, ("", ""))
                setattr(cls, name, property(lambda self, i=i: self._output_values()[i],
                                            doc=f"{text} ({unit})" if unit else text))

    def __init__(self) -> None:
        self._u: dict[str, float] = dict.fromkeys(self.input_names, 0.0)

    # -- ports -----------------------------------------------------------
    def set_input(self, name: str, value: float) -> None:
        """Set input port ``name`` to ``value`` (held until the next set)."""
        if name not in self._u:
            raise KeyError(f"{type(self).__name__} has no input {name!r}; "
                           f"inputs are {', '.join(self.input_names)}")
        value = float(value)
        if not math.isfinite(value):
            raise ValueError(f"{type(self).__name__}: input {name} = {value} is not finite")
        self._u[name] = value

    def input(self, name: str) -> float:
        """Current value of input port ``name``."""
        return self._u[name]

    def output(self, name: str) -> float:
        """Current value of output port ``name``."""
        if name not in self.output_names:
            raise KeyError(f"{type(self).__name__} has no output {name!r}; "
                           f"outputs are {', '.join(self.output_names)}")
        return float(getattr(self, name))

    def outputs(self) -> dict[str, float]:
        """All outputs as a dict (convenient, not fast)."""
        return {name: float(v) for name, v in zip(self.output_names, self._output_values())}

    def _output_values(self) -> tuple:
        """Every output, in ``output_names`` order: the definition of the outputs.

        Models override it (computing shared terms once); this default reads
        the attributes of the same names.
        """
        return tuple(getattr(self, name) for name in self.output_names)

    # -- bulk access (a master's hot path) -------------------------------
    def input_writer(self, names: Sequence[str]) -> Callable[[Sequence[float]], None]:
        """A callable setting the inputs ``names`` from one sequence of values.

        Same effect as :meth:`set_input` per name, in one call: the values
        (floats, one per name) are checked finite all at once (their sum; an
        infinite sum is checked value by value, so only a value that is not
        finite raises) and stored. A non-finite value raises ``ValueError``
        naming the non-finite inputs and stores nothing; so does a wrong number of
        values. Unknown names raise ``KeyError`` here, not per call.

        The writer is a closure over ``names``: for one, two or four names
        (what a host sets of every model in the shipped networks) it unpacks the values, checks their
        sum and stores each by name, with no loop (about 0.1 us a call for two
        inputs, against 0.4 us for ``dict.update(zip(names, values))``); for
        any other count it loops over the names.
        """
        names = tuple(names)
        for name in names:
            if name not in self._u:
                self.set_input(name, 0.0)          # raises the KeyError naming the inputs
        if not names:
            return lambda values: None

        def refuse(values: Sequence[float]) -> None:
            if len(values) != len(names):
                raise ValueError(f"{type(self).__name__}: {len(values)} values for the "
                                 f"{len(names)} inputs {', '.join(names)}")
            bad = [f"{n} = {v}" for n, v in zip(names, values) if not math.isfinite(v)]
            if bad:
                raise ValueError(f"{type(self).__name__}: input {', '.join(bad)} is not finite")

        return _writer(self, names, refuse)

    def output_reader(self, names: Sequence[str]) -> Callable[[], tuple]:
        """A callable returning the current values of the outputs ``names`` as a tuple.

        For ``output_names`` (all, in order) it is :meth:`_output_values`
        itself; for other lists, the entries picked from it. The values are
        those of the output attributes.
        """
        names = tuple(names)
        for name in names:
            if name not in self.output_names:
                self.output(name)                  # raises the KeyError naming the outputs
        values = self._output_values
        if names == self.output_names:
            return values
        if not names:
            return tuple
        index = [self.output_names.index(name) for name in names]
        if len(index) == 1:
            i = index[0]
            return lambda: (values()[i],)
        pick = itemgetter(*index)
        return lambda: pick(values())

    # -- time ------------------------------------------------------------
    def step(self, dt: float, **inputs: float) -> None:
        """Advance one communication interval of ``dt`` seconds.

        Keyword arguments set input ports first; the inputs are then held
        constant over the interval.
        """
        for name, value in inputs.items():
            self.set_input(name, value)
        if not dt > 0.0:
            raise ValueError(f"{type(self).__name__}.step: dt must be > 0, got {dt}")
        self._advance(dt)

    def stepper(self) -> Callable[[float], None]:
        """The hot-path form of :meth:`step`: ``f(dt)`` with the inputs already set.

        For a master that sets inputs with :meth:`input_writer` and checks
        ``dt > 0`` itself; it skips the keyword handling and the check.
        """
        return self._advance

    def _advance(self, dt: float) -> None:  # pragma: no cover - interface
        raise NotImplementedError(f"{type(self).__name__} must implement _advance")

    # -- state -----------------------------------------------------------
    def _state_attrs(self) -> tuple[str, ...]:
        """Names of the instance attributes that make up the state.

        The default is every instance attribute except the parameters
        (``params``), which are immutable and shared.
        """
        return tuple(k for k in vars(self) if k != "params")

    def get_state(self) -> dict[str, Any]:
        """A deep copy of the private state (inputs included)."""
        return {k: copy.deepcopy(getattr(self, k)) for k in self._state_attrs()}

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore a state returned by :meth:`get_state`."""
        for k, v in state.items():
            setattr(self, k, copy.deepcopy(v))


def _writer(block: Block, names: tuple[str, ...],
            refuse: Callable[[Sequence[float]], None]) -> Callable[[Sequence[float]], None]:
    """The bulk writer of :meth:`Block.input_writer` for ``names`` (at least one).

    A sum that is not finite (``total - total != 0.0``: nan, +-inf, or an
    overflowing sum of finite values) and a wrong number of values call
    ``refuse``, which raises unless every value is finite. The store reads
    ``block._u`` at each call (:meth:`Block.set_state` replaces it).
    """
    if len(names) == 1:
        (a,) = names

        def write(values: Sequence[float]) -> None:
            try:
                (x,) = values
            except ValueError:
                refuse(values)
            if x - x != 0.0:
                refuse(values)
            block._u[a] = x
        return write
    if len(names) == 2:
        a, b = names

        def write(values: Sequence[float]) -> None:
            try:
                x, y = values
            except ValueError:
                refuse(values)
            total = x + y
            if total - total != 0.0:
                refuse(values)
            u = block._u
            u[a] = x
            u[b] = y
        return write
    if len(names) == 4:
        a, b, c, d = names

        def write(values: Sequence[float]) -> None:
            try:
                x, y, z, w = values
            except ValueError:
                refuse(values)
            total = x + y + z + w
            if total - total != 0.0:
                refuse(values)
            u = block._u
            u[a] = x
            u[b] = y
            u[c] = z
            u[d] = w
        return write
    count = len(names)

    def write(values: Sequence[float]) -> None:
        if len(values) != count:
            refuse(values)
        total = sum(values)
        if total - total != 0.0:
            refuse(values)
        u = block._u
        for name, x in zip(names, values):
            u[name] = x
    return write
