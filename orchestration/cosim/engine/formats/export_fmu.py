"""Export a :class:`~cosim.engine.structure.system.System` as one co-simulation FMU (an fmpy container FMU).

``cosim export TOPOLOGY --format fmu -o Network.fmu`` writes an FMI 2.0
co-simulation FMU that holds the member FMUs (in ``resources/``) and fmpy's
container runtime (``binaries/<platform>/container_fmu``, shipped with fmpy
0.3.x for linux64, win64 and darwin64), configured by
``resources/container.json``. Another tool steps the whole network as a single
component; the importing machine needs whatever the member FMUs need (ours,
on Linux x86-64: a CPython 3.10+ shared library and no Python packages, as for
the FMUs alone; ``docs/fmus.md``), not fmpy and not cosim. When a member fails
to instantiate, fmpy 0.3's container passes on the member's log message and
then aborts the host process (a Rust ``todo!()`` in its instantiation error
path): our members fail cleanly, the container does not.

How fmpy's container steps (read from its source, ``native/container-fmu``)
--------------------------------------------------------------------------
``fmi2DoStep(t, H)`` repeats, until ``t + H``, one fixed step of
``fixedStepSize``: every member ``doStep`` from its current inputs, *then*
every connection in file order (get the source, set the target). That is our
:class:`~cosim.engine.algorithm.algorithms.Jacobi` master: every connection is delayed one
step. ``fmi2ExitInitializationMode`` applies the connections once (still in
initialisation mode), then leaves initialisation in every member. Container
variables map onto member variables (a set goes to every mapping, a get reads
the first); start values in ``container.json`` are set at instantiation.
The container has no sums, gains, offsets or per-member step sizes.

Mapping (topology.json -> container)
------------------------------------
* component -> member instance (FMU extracted once per distinct file).
* plain connection -> container connection.
* summed connection, gain or offset (``u = g * sum(y_i) + o``) -> a
  ``SignalSum`` member (``y = sum k_i u_i + offset``, direct feed-through,
  the catalog's ``SignalSum`` FMU) with ``k_i = g``: the connections into the
  sums come first in ``container.json`` and a sum's ``y`` follows its inputs
  on the next get, so the target sees ``g * sum(y_i(t_{n+1})) + o`` at the
  same transfer as a direct connection: no extra delay (unlike a SignalSum
  under libcosim, which reads outputs only after steps). A sum sits in its
  target's container when all its sources are there too, else in the outer one.
* transfer order: fmpy's container gets and sets one connection after the
  other, so a feed-through output read after one of its inputs was set would
  see the new input (not Jacobi). The connections are ordered so that every
  read of a feed-through output precedes the sets of the inputs it depends
  on (from ModelStructure; :func:`order_links`), which is possible whenever
  there is no algebraic loop.
* exposed outputs that depend on a connected input at the same instant (a
  feed-through output, or a connected input itself) would show the value
  *after* the transfer; each is read through a ``SignalSum`` probe sampled
  in the transfer before its inputs change, which is the value ``cosim run``
  records (the value right after the step).
* per-component step sizes: the network FMU's step ``H`` is the largest
  component step. Components with a smaller step ``H/k`` (``k`` an integer)
  go, grouped by step, into an inner container with ``fixedStepSize = H/k``
  (their mutual connections inside it) that the outer container steps over
  ``H``: the inner members step ``k`` times with their outside inputs held,
  which is what our Jacobi master does with a faster component whose sources
  are slower (libcosim's rule: a slow output is published at the end of its
  step). A 0.5 ms component among 1 ms components exports exactly.
* parameters -> start values in ``container.json``; every parameter of every
  component is a container parameter ``comp.var`` (the topology's value or
  the FMU's default as start), so an importer can change it.
* exposed outputs ``comp.var``: the topology's recorded variables
  (``outputs.variables``; all outputs when empty) plus ``expose``; free
  (unconnected) inputs become container inputs ``comp.var``.

What it cannot express (:class:`FmuExportError`, naming the item and the fix):
a component step that does not divide the largest one; a connection between
two components of different sub-rates; a sum of more than eight sources.
Initialisation: the container applies the connections once in
initialisation mode; ``cosim run`` propagates feed-through chains in
component order. Both agree when the initial outputs do not depend on the
connected inputs' start values (true of every shipped topology).

What changes semantics (:class:`FmuExportWarning`): a Gauss-Seidel topology
runs Jacobi-coupled in the container (compare with ``cosim run --algorithm
jacobi``); iterated algebraic loops (``max_iterations > 0``) are not iterated.
Bonds, passivity checks and recording intervals have no FMU counterpart.
"""

from __future__ import annotations

import json
import tempfile
import uuid
import warnings
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Mapping, Sequence

from cosim.engine.algorithm.jacobi import Jacobi
from cosim.engine.errors import ConfigurationError
from cosim.engine.formats.export_starts import start_value_text
from cosim.engine.structure.system import Component, System, VarRef

__all__ = ["FmuExportError", "FmuExportWarning", "Member", "Layer", "NetworkPlan",
           "plan_network", "order_links", "export_fmu", "CONTAINER_VERSION", "SUM_INPUTS"]

#: ``containerVersion`` the container runtime shipped with fmpy 0.3.x expects.
CONTAINER_VERSION = "0.1.0"
#: Inputs ``u1..uN`` of the ``SignalSum`` FMU.
SUM_INPUTS = 8
#: (FMI 2.0 platform folder, container runtime sub-path in fmpy) per platform.
_PLATFORMS = (("linux64", "x86_64-linux/container_fmu.so"),
              ("win64", "x86_64-windows/container_fmu.dll"),
              ("darwin64", "x86_64-darwin/container_fmu.dylib"))
_TYPES = {"Real": "Float64", "Integer": "Int32", "Enumeration": "Int32",
          "Boolean": "Boolean", "String": "String"}


class FmuExportError(ConfigurationError):
    """The system uses something the container FMU cannot reproduce exactly."""


class FmuExportWarning(UserWarning):
    """The network FMU's results differ in kind from ``cosim run`` of the topology as given."""


# --------------------------------------------------------------------------- plan
@dataclass(frozen=True)
class Member:
    """One FMU instance of a container: an original component, a sum or an inner container."""
    name: str
    fmu: Path | None                           # None: an inner container, built first
    parameters: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Layer:
    """One container: its members, its fixed step (s) and its plain connections.

    ``links`` are ``(source, target)`` pairs inside this layer in transfer
    order; for the outer layer an end in an inner layer is named
    ``VarRef(<layer name>, "comp.var")``.
    """
    name: str
    step: float
    members: tuple[Member, ...]
    links: tuple[tuple[VarRef, VarRef], ...]


@dataclass(frozen=True)
class NetworkPlan:
    """What goes where: the outer layer, the inner (faster) layers, the owner of each component."""
    outer: Layer
    inner: tuple[Layer, ...]
    layer_of: dict[str, str]                   # component, sum or probe name -> layer name
    sums: dict[str, VarRef]                    # sum member -> the input it feeds
    probes: dict[VarRef, str] = field(default_factory=dict)   # sampled variable -> probe


def _sum_name(target: VarRef, taken: Iterable[str]) -> str:
    name = f"sum_{target.component}_{target.variable}"
    while name in taken:
        name += "_"
    return name


def _expand(system: System, sum_fmu: Path | None):
    """Components + sum members, sum sources, and plain links with every link into a sum first."""
    comps: dict[str, Member] = {n: Member(n, Path(c.fmu), dict(c.parameters))
                                for n, c in system.components.items()}
    into_sums, links, sums = [], [], {}
    for i, c in enumerate(system.connections):
        if len(c.sources) == 1 and c.gain == 1.0 and c.offset == 0.0:
            links.append((c.sources[0], c.target))
            continue
        where = f"connections[{i}] (to {c.target})"
        if len(c.sources) > SUM_INPUTS:
            raise FmuExportError(f"{where} sums {len(c.sources)} sources; the SignalSum FMU "
                                 f"adds at most {SUM_INPUTS}: split the sum in the topology")
        if sum_fmu is None:
            raise FmuExportError(f"{where}: a sum, gain or offset needs the built-in SignalSum "
                                 f"FMU, which is not available; build it with 'cosim build'")
        name = _sum_name(c.target, comps)
        params = {f"k{k + 1}": float(c.gain) for k in range(len(c.sources))}
        if c.offset != 0.0:
            params["offset"] = float(c.offset)
        comps[name] = Member(name, Path(sum_fmu), params)
        sums[name] = (i, c)
        into_sums += [(s, VarRef(name, f"u{k + 1}")) for k, s in enumerate(c.sources)]
        links.append((VarRef(name, "y"), c.target))
    return comps, sums, into_sums + links


def _sum_rate(i: int, conn, ks: dict[str, int], steps: dict[str, float]) -> int:
    """The rate group of a sum: its target's if every source shares it, else the network's.

    A sum in the outer container is refreshed at every outer transfer; one in an
    inner container at every inner transfer. Sources on both sides of an inner
    container's boundary would reach the target a fast step late.
    """
    k_t = ks[conn.target.component]
    k_s = {ks[s.component] for s in conn.sources}
    if k_s == {k_t}:
        return k_t
    if k_s == {1}:
        return 1
    names = ", ".join(f"{s} ({steps[s.component]!r} s)" for s in conn.sources)
    raise FmuExportError(
        f"connections[{i}] (to {conn.target}, step {steps[conn.target.component]!r} s) sums "
        f"sources of different steps: {names}; the network FMU cannot refresh such a sum both "
        f"inside and outside the faster container. Give the sources and the target one step")


def _step(system: System, comp: Component) -> float:
    return float(comp.step if comp.step is not None else system.experiment.step)


def _rates(steps: dict[str, float], system: System) -> tuple[float, dict[str, int]]:
    """The network step ``H`` (the largest component step) and ``k = H / step`` per member."""
    big = max(steps.values())
    owner = max(steps, key=steps.get)
    ks = {}
    for name, h in steps.items():
        k = round(big / h)
        if k < 1 or abs(k * h - big) > 1e-9 * big:
            raise FmuExportError(
                f"components.{name}.step = {h!r} s does not divide the network FMU's step "
                f"{big!r} s (the largest component step, of {owner!r}); the container steps "
                f"every member over {big!r} s. Use a step of {big!r} s divided by an integer, "
                f"e.g. {big / max(1, round(big / h))!r} s")
        ks[name] = k
    return big, ks


def _inner_name(k: int, taken: Iterable[str]) -> str:
    name = f"rate_{k}"
    while name in taken:
        name += "_"
    return name


Feedthrough = Mapping[str, Mapping[str, "frozenset[str] | None"]]


def order_links(links: Sequence[tuple[VarRef, VarRef]], feedthrough: Feedthrough,
                 sums: Iterable[str]) -> tuple[list[tuple[VarRef, VarRef]], list[str]]:
    """Transfer order that gives every target the sources' values from right after the step.

    fmpy's container gets and sets one connection after the other, so a
    feed-through output read after one of its inputs was set would already
    see the new input. Constraints (a DAG unless there is an algebraic loop):
    a link reading ``B.y`` comes before every link setting an input of ``B``
    that ``y`` depends on (``feedthrough[B][y]``, ``None`` = all inputs; an
    input read back depends on itself); every link into a sum comes before the
    link out of it (a sum is transparent: its output is read after its inputs
    were set). Ties keep the declaration order. Returns the order and, for a
    cycle (possible algebraic loop), the messages naming the links it broke.
    """
    import heapq
    sums = set(sums)
    sets_of: dict[str, list[tuple[int, str]]] = {}
    out_of_sum: dict[str, int] = {}
    for j, (src, dst) in enumerate(links):
        sets_of.setdefault(dst.component, []).append((j, dst.variable))
        if src.component in sums:
            out_of_sum[src.component] = j
    succ = [set() for _ in links]
    for j, (src, dst) in enumerate(links):
        if dst.component in sums and dst.component in out_of_sum:
            succ[j].add(out_of_sum[dst.component])
        if src.component in sums:
            continue
        deps = feedthrough.get(src.component, {}).get(src.variable, frozenset())
        for k, u in sets_of.get(src.component, ()):
            if k != j and (deps is None or u in deps):
                succ[j].add(k)
    indeg = [0] * len(links)
    for j in range(len(links)):
        for k in succ[j]:
            indeg[k] += 1
    ready = [j for j in range(len(links)) if indeg[j] == 0]
    heapq.heapify(ready)
    order, done, broken = [], set(), []       # Kahn's algorithm
    while len(order) < len(links):
        if not ready:
            j = min(k for k in range(len(links)) if k not in done)
            src, dst = links[j]
            broken.append(f"possible algebraic loop through {src} -> {dst}: its source may "
                          f"already see inputs set earlier in the same transfer")
        else:
            j = heapq.heappop(ready)
            if j in done:
                continue
        done.add(j)
        order.append(links[j])
        for k in succ[j]:
            indeg[k] -= 1
            if indeg[k] == 0 and k not in done:
                heapq.heappush(ready, k)
    return order, broken


def _needs_probe(ref: VarRef, feedthrough: Feedthrough, fed: dict[str, set[str]]) -> bool:
    """True when ``ref`` changes during a transfer (it depends on an input set by a link)."""
    deps = feedthrough.get(ref.component, {}).get(ref.variable, frozenset())
    inputs = fed.get(ref.component, set())
    return bool(inputs) and (deps is None or bool(deps & inputs))


def plan_network(system: System, sum_fmu: Path | None = None,
                 feedthrough: Feedthrough | None = None,
                 outputs: Sequence[VarRef] = ()) -> NetworkPlan:
    """Lay the system out as an outer container and one inner container per faster step.

    Parameters
    ----------
    system : System
    sum_fmu : Path, optional
        The ``SignalSum`` FMU, needed for sums, gains, offsets and probes.
    feedthrough : mapping, optional
        Per component, output (or input) name -> the inputs it depends on at
        the same instant (``None``: all); an input maps to itself. Default: none.
    outputs : sequence of VarRef
        The variables the network FMU exposes as outputs.

    Raises
    ------
    FmuExportError
        A step that does not divide the largest one, a connection between two
        different faster rates, a sum of more than eight sources, or a sum or
        probe without ``sum_fmu``.
    """
    feedthrough = feedthrough or {}
    comps, sum_conns, links = _expand(system, sum_fmu)
    steps = {n: _step(system, c) for n, c in system.components.items()}
    big, ks = _rates(steps, system)
    for name, (i, conn) in sum_conns.items():
        ks[name] = _sum_rate(i, conn, ks, steps)
    inner_names = {k: _inner_name(k, comps) for k in sorted(set(ks.values())) if k > 1}
    layer_of = {n: inner_names.get(ks[n], "network") for n in comps}
    fed: dict[str, set[str]] = {}
    for _, dst in links:
        fed.setdefault(dst.component, set()).add(dst.variable)
    crossing = [src for src, dst in links
                if layer_of[src.component] != "network" and layer_of[dst.component] == "network"]
    probes: dict[VarRef, str] = {}
    for ref in [*outputs, *crossing]:
        if ref in probes or ref.component in sum_conns or not _needs_probe(ref, feedthrough, fed):
            continue
        if sum_fmu is None:
            raise FmuExportError(f"{ref} depends on inputs at the same instant; sampling it "
                                 f"right after the step needs the built-in SignalSum FMU")
        name = _sum_name(ref, comps).replace("sum_", "probe_", 1)
        comps[name] = Member(name, Path(sum_fmu))
        layer_of[name] = layer_of[ref.component]
        probes[ref] = name
        links.append((ref, VarRef(name, "u1")))
    buckets: dict[str, list] = {n: [] for n in ["network", *inner_names.values()]}
    for src, dst in links:
        ls, ld = layer_of[src.component], layer_of[dst.component]
        if ls == ld:
            buckets[ls].append((src, dst))
        elif ls != "network" and ld != "network":
            raise FmuExportError(
                f"the connection {src} -> {dst} joins two components with different steps "
                f"({steps[src.component]!r} s and {steps[dst.component]!r} s), both shorter "
                f"than the network step {big!r} s; the container exchanges between them only "
                f"every {big!r} s. Give both the same step, or one the network step")
        else:
            buckets["network"].append((_outer_ref(src, ls), _outer_ref(dst, ld)))
    layers = {}
    for lname, k in [("network", 1)] + [(v, k) for k, v in inner_names.items()]:
        order, broken = order_links(buckets[lname], feedthrough, sum_conns)
        for msg in broken:
            warnings.warn(FmuExportWarning(msg), stacklevel=3)
        members = [comps[n] for n in comps if layer_of[n] == lname]
        if lname == "network":
            members += [Member(v, None) for v in inner_names.values()]
        layers[lname] = Layer(lname, big / k, tuple(members), tuple(order))
    sums = {name: conn.target for name, (i, conn) in sum_conns.items()}
    return NetworkPlan(layers["network"], tuple(layers[v] for v in inner_names.values()),
                       layer_of, sums, probes)


def _outer_ref(ref: VarRef, layer: str) -> VarRef:
    return ref if layer == "network" else VarRef(layer, str(ref))


# --------------------------------------------------------------------------- semantics
def _semantic_warnings(system: System) -> list[str]:
    ex = system.experiment
    out = []
    if ex.algorithm != Jacobi.name:
        out.append(f"experiment.algorithm = {ex.algorithm!r}: the network FMU couples "
                   f"Jacobi-style (fmpy's container steps every member, then applies every "
                   f"connection), so it reproduces 'cosim run --algorithm jacobi', not "
                   f"{ex.algorithm!r}; compare with --algorithm jacobi, or set "
                   f"\"algorithm\": \"jacobi\" in the topology")
    if ex.max_iterations > 0:
        out.append(f"experiment.max_iterations = {ex.max_iterations}: the container does not "
                   f"iterate algebraic loops; every loop is broken by a one-step delay")
    return out


# --------------------------------------------------------------------------- variables
@dataclass
class _Var:
    """A container variable: its model-description attributes and member mappings."""
    name: str
    type: str
    causality: str
    variability: str
    mappings: list                              # [(member index, value reference)]
    start: str | None = None                    # modelDescription start
    config_start: str | None = None             # set at instantiation (container.json)
    unit: str | None = None
    description: str | None = None
    initial: str | None = None


def _text(var, value) -> str:
    return start_value_text(value, var.type)


def _start_text(var) -> str | None:
    if var.start is None:
        return None
    return _text(var, var.start) if var.type != "String" else str(var.start)


class _Builder:
    """Collects one container's members, variables and connections, then writes the FMU."""

    def __init__(self, layer: Layer, descriptions: dict[str, object]):
        self.layer = layer
        self.mds = descriptions                  # member name -> fmpy ModelDescription
        self.index = {m.name: i for i, m in enumerate(layer.members)}
        self.vars: dict[str, _Var] = {}

    def member_var(self, ref: VarRef):
        md = self.mds[ref.component]
        for v in md.modelVariables:
            if v.name == ref.variable:
                return v
        import difflib
        names = [v.name for v in md.modelVariables]
        close = difflib.get_close_matches(ref.variable, names, n=3)
        hint = f"; did you mean {', '.join(repr(c) for c in close)}?" if close else ""
        raise FmuExportError(f"{ref}: component {ref.component!r} has no variable "
                             f"{ref.variable!r}{hint}")

    def add(self, name: str, ref: VarRef, causality: str, config_start=None,
            via: VarRef | None = None) -> None:
        """Expose member variable ``ref`` as container variable ``name``.

        ``via``: the member variable actually mapped (a probe's ``y``); ``ref``
        still gives the type, unit and description.
        """
        if name in self.vars:
            return
        v = self.member_var(ref)
        vr = self.member_var(via).valueReference if via is not None else v.valueReference
        mapped = via if via is not None else ref
        if v.type not in _TYPES:
            raise FmuExportError(f"{ref}: variables of type {v.type} cannot be exposed")
        variability = v.variability or "continuous"
        if causality == "parameter":
            variability = v.variability if v.variability in ("fixed", "tunable") else "fixed"
        elif v.type != "Real" and variability == "continuous":
            variability = "discrete"
        start = _text(v, config_start) if config_start is not None else _start_text(v)
        initial = None
        if causality == "output":
            initial = "calculated"
            start = None
        elif causality == "input" and start is None:
            start = "0" if v.type != "String" else ""
        self.vars[name] = _Var(
            name, v.type, causality, variability,
            [(self.index[mapped.component], vr)], start,
            _text(v, config_start) if config_start is not None else None,
            getattr(v, "unit", None) or (v.declaredType.unit if getattr(v, "declaredType", None)
                                         is not None else None),
            v.description, initial)

    def connections(self) -> list[dict]:
        out = []
        for src, dst in self.layer.links:
            vs, vd = self.member_var(src), self.member_var(dst)
            if _TYPES.get(vs.type) != _TYPES.get(vd.type):
                raise FmuExportError(f"connection {src} -> {dst}: {vs.type} into {vd.type}")
            out.append({"variableType": _TYPES[vs.type],
                        "srcComponent": self.index[src.component],
                        "srcValueReferences": [vs.valueReference],
                        "dstComponent": self.index[dst.component],
                        "dstValueReferences": [vd.valueReference]})
        return out


# --------------------------------------------------------------------------- writing
def _model_description(name: str, guid: str, step: float, start: float, stop: float,
                       variables: Sequence[_Var], description: str):
    from fmpy.model_description import (CoSimulation, DefaultExperiment, ModelDescription,
                                        ModelVariable, Unknown)
    mvs = []
    for v in variables:
        mv = ModelVariable(name=v.name, type=v.type, causality=v.causality,
                           variability=v.variability, description=v.description,
                           canHandleMultipleSetPerTimeInstant=False)
        mv.start = v.start
        mv.initial = v.initial
        if v.type == "Real" and v.unit:
            mv.unit = v.unit
        mvs.append(mv)
    for i, mv in enumerate(mvs, start=1):      # the container reads VR 0 as time
        mv.valueReference = i
    outputs = [Unknown(variable=mv) for mv in mvs if mv.causality == "output"]
    md = ModelDescription(
        fmiVersion="2.0", modelName=name, instantiationToken=guid, description=description,
        generationTool="cosim export --format fmu (fmpy container FMU)",
        coSimulation=CoSimulation(modelIdentifier="container_fmu",
                                  canHandleVariableCommunicationStepSize=False,
                                  fixedInternalStepSize=step),
        defaultExperiment=DefaultExperiment(startTime=repr(start), stopTime=repr(stop),
                                            stepSize=repr(step)),
        modelVariables=mvs)
    md.outputs = outputs
    md.initialUnknowns = [Unknown(variable=u.variable) for u in outputs]
    md.unitDefinitions = _units(mvs)
    return md


def _units(mvs) -> list:
    from fmpy.model_description import Unit
    names = sorted({mv.unit for mv in mvs if getattr(mv, "unit", None)})
    return [Unit(name=n) for n in names]


def _runtime_dir() -> Path:
    import fmpy.container_fmu as cf
    return Path(cf.__file__).parent / "binaries"


def _write_container(path: Path, layer: Layer, builder: _Builder, fmus: dict[str, Path],
                     system: System, description: str) -> None:
    """Zip one container FMU from its members' FMU files."""
    guid = "{" + str(uuid.uuid4()) + "}"
    ex = system.experiment
    variables = list(builder.vars.values())
    md = _model_description(layer.name if layer.name != "network" else system.name, guid,
                            layer.step, ex.start, ex.stop, variables, description)
    folders, components = {}, []
    for m in layer.members:
        key = fmus[m.name].resolve()
        if key not in folders:
            folders[key] = f"{len(folders)}_{fmus[m.name].stem}"
        mmd = builder.mds[m.name]
        components.append({"fmiMajorVersion": mmd.fmiVersion.split(".")[0], "name": m.name,
                           "instantiationToken": mmd.guid,
                           "modelIdentifier": mmd.coSimulation.modelIdentifier,
                           "path": folders[key]})
    config = {"containerVersion": CONTAINER_VERSION, "instantiationToken": guid,
              "fixedStepSize": layer.step, "parallelDoStep": False, "components": components,
              "variables": [_config_var(v) for v in variables],
              "connections": builder.connections()}
    from fmpy.model_description import write_model_description
    with tempfile.TemporaryDirectory(prefix="cosim_fmu_") as tmp:
        md_path = Path(tmp) / "modelDescription.xml"
        write_model_description(md, md_path)
        with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
            zf.write(md_path, "modelDescription.xml")
            zf.writestr("resources/container.json", json.dumps(config, indent=2))
            for src, folder in folders.items():
                with zipfile.ZipFile(src) as inner:
                    for info in inner.infolist():
                        if not info.is_dir():
                            zf.writestr(f"resources/{folder}/{info.filename}",
                                        inner.read(info))
            runtime = _runtime_dir()
            for platform, lib in _PLATFORMS:
                if (runtime / lib).is_file():
                    zf.write(runtime / lib, f"binaries/{platform}/{Path(lib).name}")


def _config_var(v: _Var) -> dict:
    d = {"variableType": _TYPES[v.type],
         "mappings": [{"component": c, "valueReference": vr} for c, vr in v.mappings]}
    if v.config_start is not None:
        d["start"] = [v.config_start]
    return d


# --------------------------------------------------------------------------- exposure
def _recorded(system: System, mds: dict) -> list[VarRef]:
    if system.outputs.variables:
        return list(system.outputs.variables)
    return [VarRef(n, v.name) for n in system.components
            for v in mds[n].modelVariables if v.causality == "output"]


def _exposed(system: System, mds: dict,
             expose: Sequence[VarRef]) -> list[tuple[str, VarRef, str, object]]:
    """``(name, ref, causality, config start)`` for every top-level variable, in order."""
    fed = {c.target for c in system.connections}
    out, seen = [], set()
    for name, comp in system.components.items():
        for v in mds[name].modelVariables:
            ref = VarRef(name, v.name)
            if v.causality == "parameter":
                value = comp.parameters.get(v.name)
                out.append((str(ref), ref, "parameter", value))
                seen.add(ref)
            elif v.causality == "input" and ref not in fed:
                out.append((str(ref), ref, "input", None))
                seen.add(ref)
    for name, comp in system.components.items():
        for p in comp.parameters:
            if VarRef(name, p) not in seen:
                raise FmuExportError(f"components.{name}.parameters.{p}: not a parameter of "
                                     f"the FMU (causality is not 'parameter'); it cannot be a "
                                     f"start value of the network FMU")
    for ref in [*_recorded(system, mds), *expose]:
        if ref.component not in system.components:
            raise FmuExportError(f"exposed variable {ref}: unknown component "
                                 f"{ref.component!r}")
        if ref not in seen:
            out.append((str(ref), ref, "output", None))
            seen.add(ref)
    return out


def _read_descriptions(members: Iterable[Member], fmus: dict[str, Path]) -> dict:
    from fmpy import read_model_description
    out = {}
    for m in members:
        try:
            out[m.name] = read_model_description(str(fmus[m.name]))
        except Exception as exc:  # noqa: BLE001 - fmpy raises several kinds
            raise FmuExportError(f"components.{m.name}.fmu: cannot read "
                                 f"{str(fmus[m.name])!r} ({exc})") from exc
        if not str(out[m.name].fmiVersion).startswith("2."):
            raise FmuExportError(f"components.{m.name}.fmu: {fmus[m.name].name} is FMI "
                                 f"{out[m.name].fmiVersion}; the network FMU takes FMI 2.0 members "
                                 "only (export the system as OSP or SSP instead)")
    return out


def _feedthrough(mds: dict) -> dict[str, dict]:
    """Per member: output -> inputs it depends on (``None``: all); each input -> itself."""
    out = {}
    for name, md in mds.items():
        ft: dict = {v.name: frozenset({v.name}) for v in md.modelVariables
                    if v.causality == "input"}
        for u in md.outputs:
            ft[u.variable.name] = (None if u.dependencies is None else
                                   frozenset(d.name for d in u.dependencies))
        out[name] = ft
    return out


def _start_value(md, name: str) -> float | None:
    for v in md.modelVariables:
        if v.name == name and v.type == "Real" and v.start is not None:
            return float(v.start)
    return None


def _initial_mismatches(system: System, mds: dict, feedthrough: Feedthrough) -> list[str]:
    """Connections whose initial value differs from the target's start and reaches a
    feed-through output: the container's one initialisation transfer (Jacobi) then
    gives that output another initial value than ``cosim run`` (which propagates)."""
    out = []
    for i, c in enumerate(system.connections):
        t = c.target
        reads = [y for y, deps in feedthrough.get(t.component, {}).items()
                 if y != t.variable and (deps is None or t.variable in deps)]
        starts = [_start_value(mds[s.component], s.variable) for s in c.sources]
        u0 = _start_value(mds[t.component], t.variable)
        if not reads or u0 is None or any(x is None for x in starts):
            continue
        value = c.gain * sum(starts) + c.offset
        if value != u0:
            out.append(f"connections[{i}] (to {t}): starts at {value!r} but {t} starts at "
                       f"{u0!r}, and {t.component}.{reads[0]} depends on it; the container "
                       f"initialises with one Jacobi transfer, so its first steps differ from "
                       f"'cosim run'. Make the source start at the target's start value (e.g. "
                       f"move the offset into the source's parameters)")
    return out


def _build_layer(layer: Layer, plan: NetworkPlan, system: System, fmus: dict[str, Path],
                 exposed, out: Path) -> None:
    """Write the container FMU of one layer; ``exposed`` as in :func:`_exposed`."""
    mds = _read_descriptions(layer.members, fmus)
    b = _Builder(layer, mds)
    inner = layer.name != "network"

    def via(ref: VarRef) -> VarRef | None:
        return VarRef(plan.probes[ref], "y") if ref in plan.probes else None

    for name, ref, causality, start in exposed:
        owner = plan.layer_of.get(ref.component, "network")
        probe = via(ref) if causality == "output" else None
        if inner and owner == layer.name:
            b.add(str(ref), ref, causality, start, probe)
        elif not inner:
            b.add(name, _outer_ref(ref, owner), causality,
                  start if owner == "network" else None, probe if owner == "network" else None)
    for m in layer.members:                     # member parameters the plan sets (sums)
        if m.name in plan.sums:
            for p, value in m.parameters.items():
                b.add(f"{m.name}.{p}", VarRef(m.name, p), "parameter", value)
    if inner:
        for src, dst in plan.outer.links:       # what crosses this layer's boundary
            for ref, causality in ((src, "output"), (dst, "input")):
                if ref.component == layer.name:
                    inner_ref = VarRef.parse(ref.variable)
                    b.add(ref.variable, inner_ref, causality, None,
                          via(inner_ref) if causality == "output" else None)
    what = ("faster members stepped at " + repr(layer.step) + " s") if inner else system.name
    _write_container(out, layer, b, fmus, system, f"cosim network FMU: {what}")


def export_fmu(system: System, path: str | Path, *, expose: Sequence[str | VarRef] = (),
               sum_fmu: str | Path | None = None) -> Path:
    """Write the whole network as one FMI 2.0 co-simulation FMU (an fmpy container).

    Parameters
    ----------
    system : System
        A resolved system (:func:`cosim.engine.structure.topology.load_topology`).
    path : str or Path
        The ``.fmu`` to write (parent folders created).
    expose : sequence of str or VarRef
        Extra member variables (``"comp.var"``) to expose as outputs, besides
        the recorded ones (``outputs.variables``) and every parameter and free input.
    sum_fmu : str or Path, optional
        The ``SignalSum`` FMU; default the built-in one
        (the catalog's ``fmu_path``), built when missing and only if needed.

    Returns
    -------
    Path
        The written FMU. Its step (``DefaultExperiment stepSize``) is the
        largest component step ``H``; an importer must step it by multiples of ``H``.

    Raises
    ------
    FmuExportError
        Something the container cannot reproduce exactly (see module docstring).

    Warns
    -----
    FmuExportWarning
        Gauss-Seidel coupling or loop iteration that the container replaces by Jacobi.
    """
    out = Path(path)
    if out.suffix.lower() != ".fmu":
        raise FmuExportError(f"output {str(out)!r}: a network FMU must end in '.fmu'")
    for name, comp in system.components.items():
        if not Path(comp.fmu).is_file():
            raise FmuExportError(f"components.{name}.fmu: file {str(comp.fmu)!r} does not "
                                 f"exist; build the built-in FMUs with 'cosim build'")
    extra = [VarRef.parse(e) if isinstance(e, str) else e for e in expose]
    needs_sum = any(not (len(c.sources) == 1 and c.gain == 1.0 and c.offset == 0.0)
                    for c in system.connections)
    fmus = {n: Path(c.fmu) for n, c in system.components.items()}
    mds = _read_descriptions([Member(n, fmus[n]) for n in system.components], fmus)
    exposed = _exposed(system, mds, extra)
    feedthrough = _feedthrough(mds)
    outputs = [ref for _, ref, causality, _ in exposed if causality == "output"]
    fed: dict[str, set[str]] = {}
    for c in system.connections:
        fed.setdefault(c.target.component, set()).add(c.target.variable)
    if sum_fmu is None and (needs_sum or any(_needs_probe(r, feedthrough, fed)
                                             for r in outputs)):
        from cosim.engine.catalog import catalog
        sum_fmu = catalog().fmu_path("SignalSum")
    plan = plan_network(system, Path(sum_fmu) if sum_fmu is not None else None,
                        feedthrough, outputs)
    for msg in _semantic_warnings(system) + _initial_mismatches(system, mds, feedthrough):
        warnings.warn(FmuExportWarning(msg), stacklevel=2)
    fmus.update({m.name: Path(sum_fmu) for layer in (plan.outer, *plan.inner)
                 for m in layer.members if m.fmu is not None and m.name not in fmus})
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="cosim_network_") as tmp:
        for layer in plan.inner:
            fmus[layer.name] = Path(tmp) / f"{layer.name}.fmu"
            _build_layer(layer, plan, system, fmus, exposed, fmus[layer.name])
        part = out.with_name(out.name + ".part")
        _build_layer(plan.outer, plan, system, fmus, exposed, part)
        part.replace(out)
    return out
