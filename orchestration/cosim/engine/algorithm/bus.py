"""The signal bus: every exchanged value in two flat ``c_double`` buffers.

``Y`` holds every variable anyone reads (connection sources, observed and
recorded variables), ``U`` every connected input. A connection is
``U[target] = gain * sum(Y[sources]) + offset`` (an OSP Sum plus a linear
transformation); a plain one (one source, gain 1, offset 0) is a copy. The
index plans (:attr:`Bus.transfers`) are made here once; the loops that move
the values run over them (:mod:`cosim.engine.algorithm.steps`), so
a macro step does no dictionary look-up and no allocation beyond Python floats.

A String variable's slot holds the number of its text in the run's
:class:`~cosim.engine.observer._csvformat.StringTable` (:attr:`Bus.strings`),
so a String connection (String to String, one source, no gain or offset) is a
copy too.
"""

from __future__ import annotations

import ctypes
from typing import Mapping, Sequence

from cosim.engine.errors import ConfigurationError
from cosim.engine.structure.system import Connection, System, VarRef

__all__ = ["Bus"]


class Bus:
    """Flat signal buffers ``Y`` (read values) and ``U`` (connected inputs).

    Parameters
    ----------
    system : System
    slaves : mapping of str to SlaveLike
        Loaded slaves by component name (their ``variables`` are used).
    observed : sequence of VarRef
        Extra variables to read after each step (observers, recorder).

    Attributes
    ----------
    Y, U : ctypes ``c_double`` arrays
    y_slot, u_slot : dict of VarRef to int
    reads, inputs : dict of str to list of str
        Per component, the variables read / set, in slot order.
    transfers : dict of str to (copies, general)
        ``copies``: ``((u, y), ...)`` for plain one-to-one connections;
        ``general``: ``((u, (y, ...), gain, offset), ...)``.
    sources : dict of VarRef to tuple of VarRef
        Per connected input, its sources.
    types : dict of VarRef to str
        The FMI type of every variable in ``Y`` and ``U``.
    strings : StringTable
        The texts whose numbers the String slots hold.
    """

    def __init__(self, system: System, slaves: Mapping, observed: Sequence[VarRef] = ()):
        self.system = system
        targets: dict[VarRef, Connection] = {}
        wanted: dict[str, dict[str, None]] = {n: {} for n in system.components}
        for k, conn in enumerate(system.connections):
            where = f"connections[{k}]"
            info = self._info(slaves, conn.target, f"{where}.to")
            if info.causality != "input":
                raise ConfigurationError(f"{where}.to: {conn.target} is a {info.causality} "
                                         f"variable; a connection must feed an input")
            if conn.target in targets:
                raise ConfigurationError(f"{where}.to: input {conn.target} is already fed by "
                                         f"another connection; sum the sources in one 'from' list")
            targets[conn.target] = conn
            if not conn.sources:
                raise ConfigurationError(f"{where}.from: no source")
            for src in conn.sources:
                self._info(slaves, src, f"{where}.from")
                wanted[src.component][src.variable] = None
            self._check_strings(slaves, conn, info, where)
        for ref in observed:
            self._info(slaves, ref, "observed variable")
            wanted[ref.component][ref.variable] = None
        self.connections = targets
        self.sources = {t: c.sources for t, c in targets.items()}
        self.y_slot: dict[VarRef, int] = {}
        self.u_slot: dict[VarRef, int] = {}
        self.reads: dict[str, list[str]] = {}
        self.inputs: dict[str, list[str]] = {}
        for name in system.components:
            variables = slaves[name].variables
            names = sorted(wanted[name], key=lambda v: variables[v].type != "Real")
            self.reads[name] = names
            for v in names:
                self.y_slot[VarRef(name, v)] = len(self.y_slot)
            ins = sorted((t.variable for t in targets if t.component == name),
                         key=lambda v: variables[v].type != "Real")
            self.inputs[name] = ins
            for v in ins:
                self.u_slot[VarRef(name, v)] = len(self.u_slot)
        self.types = {ref: slaves[ref.component].variables[ref.variable].type
                      for ref in (*self.y_slot, *self.u_slot)}
        from cosim.engine.observer._csvformat import StringTable
        self.strings = StringTable()
        self.Y = (ctypes.c_double * max(1, len(self.y_slot)))()
        self.U = (ctypes.c_double * max(1, len(self.u_slot)))()
        self.transfers = {name: self._plan(name) for name in system.components}

    @staticmethod
    def _info(slaves, ref: VarRef, where: str):
        if ref.component not in slaves:
            raise ConfigurationError(f"{where}: unknown component {ref.component!r}")
        slave = slaves[ref.component]
        if ref.variable not in slave.variables:
            import difflib
            close = difflib.get_close_matches(ref.variable, slave.variables, n=3)
            hint = f"; did you mean {', '.join(repr(c) for c in close)}?" if close else ""
            raise ConfigurationError(f"{where}: component {ref.component!r} has no variable "
                                     f"{ref.variable!r}{hint}")
        return slave.variables[ref.variable]

    @staticmethod
    def _check_strings(slaves, conn: Connection, info, where: str) -> None:
        """A String input only from one String output (no gain, offset or sum), and back."""
        types = [slaves[s.component].variables[s.variable].type for s in conn.sources]
        if info.type != "String" and "String" not in types:
            return
        if info.type != "String" or set(types) != {"String"}:
            pairs = ", ".join(f"{s} ({t})" for s, t in zip(conn.sources, types))
            raise ConfigurationError(
                f"{where}: cannot connect {pairs} to {conn.target} ({info.type}); a String "
                f"variable connects only to a String variable")
        if len(conn.sources) != 1 or conn.gain != 1.0 or conn.offset != 0.0:
            raise ConfigurationError(f"{where}: {conn.target} is a String input; it takes one "
                                     f"String source, without gain or offset")

    def _plan(self, name: str):
        copies, general = [], []
        for v in self.inputs[name]:
            target = VarRef(name, v)
            conn = self.connections[target]
            ys = tuple(self.y_slot[s] for s in conn.sources)
            if len(ys) == 1 and conn.gain == 1.0 and conn.offset == 0.0:
                copies.append((self.u_slot[target], ys[0]))
            else:
                general.append((self.u_slot[target], ys, float(conn.gain), float(conn.offset)))
        return tuple(copies), tuple(general)

    def bind(self, slaves: Mapping) -> None:
        """Bind every slave's hot-path calls to its slices of ``Y`` and ``U``."""
        for name, slave in slaves.items():
            texts = any(self.types[VarRef(name, v)] == "String"
                        for v in (*self.inputs[name], *self.reads[name]))
            slave.bind(self.inputs[name], [self.u_slot[VarRef(name, v)] for v in self.inputs[name]],
                       self.U, self.reads[name],
                       [self.y_slot[VarRef(name, v)] for v in self.reads[name]], self.Y,
                       **({"strings": self.strings} if texts else {}))
