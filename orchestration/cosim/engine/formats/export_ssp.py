"""Export a :class:`~cosim.engine.structure.system.System` as an SSP 1.0 archive (``.ssp``).

The archive holds ``SystemStructure.ssd`` and ``resources/<name>.fmu``. It
validates against the SSP 1.0 schemas (as shipped with fmpy) and runs in
libcosim (``CosimExecution.from_ssp_file``).

Mapping (topology.json -> SSP 1.0)
----------------------------------
* component -> ``<ssd:Component type="application/x-fmu-sharedlibrary"
  source="resources/X.fmu">`` with one ``<ssd:Connector>`` per connected or
  parameterised variable (kind from the FMU's causality, type
  ``ssc:Real``/``Integer``/``Boolean``/``String``);
* parameters -> the start values of a copy of the component's FMU
  (``resources/<FMU>_<component>.fmu``, :mod:`.export_starts`; one copy per
  distinct FMU and values), so that a host that applies no parameter set
  runs them, and inline ``<ssd:ParameterBindings>`` /
  ``<ssd:ParameterValues>`` / ``<ssv:ParameterSet name="parameters">``
  (typed values; every component's set has that one name, which a host such
  as ecos applies with ``--parameterSet parameters``);
* ``{"from": "a.y", "to": "b.u", "gain", "offset"}`` -> ``<ssd:Connection>``
  with ``<ssc:LinearTransformation factor offset>`` when not (1, 0);
* component step sizes and the base step -> the OSP annotations libcosim reads
  (``osp:StepSizeHint`` per component, ``osp:FixedStepAlgorithm
  baseStepSize`` in ``ssd:DefaultExperiment``); other tools ignore them.

Summed connections (a list in ``from``, ``u = gain * sum(y_i) + offset``)
have no SSP 1.0 counterpart (a connection joins one connector to one
connector): :func:`expand_sums` replaces each by a ``SignalSum`` component
(the built-in summing FMU, ``y = k1*u1 + ... + k8*u8 + offset``) named
``sum_<target component>_<target variable>``, fed by one connection per
source, with ``k_i = gain`` and ``offset``, stepping at the base step, and
connects its ``y`` to the target. Under a Jacobi master (libcosim's
``fixedStep``) this adds one base step of delay on that path compared with
the summed connection (outputs are read only after ``fmi2DoStep``); the
exported system is the expanded one, and ``cosim run exported.ssp`` runs
exactly it. More than eight sources are refused (:class:`SspExportError`).

Bonds, passivity checks and outputs have no SSP counterpart: they are
written beside the archive as ``<name>.energy.json`` (the topology.json
sections, which ``cosim run <name>.ssp`` reads back automatically).
"""

from __future__ import annotations

import json
import re
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import replace
from pathlib import Path

from cosim.engine.errors import ConfigurationError
from cosim.engine.formats.export_starts import (PARAMETER_SET, copy_name, start_value_text,
                                              with_start_values)
from cosim.engine.structure.system import Component, Connection, System, VarRef

__all__ = ["SSD_NS", "SSC_NS", "SSV_NS", "OSP_SSP_NS", "SUM_FMU", "SUM_INPUTS",
           "SspExportError", "ssd_document", "expand_sums", "energy_document", "component_fmus",
           "export_ssp"]

#: The built-in summing FMU that stands in for summed connections, and its input count.
SUM_FMU = "SignalSum"
SUM_INPUTS = 8

SSD_NS = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC_NS = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV_NS = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
OSP_SSP_NS = "http://opensimulationplatform.com/SSP/OSPAnnotations"
#: Our own annotation (SSP 1.0 section 5: vendor annotations): the topology's master algorithm,
#: so ``cosim run`` of an exported archive couples as the topology did (libcosim ignores it).
COSIM_SSP_NS = "urn:teleop-cosim:ssp-annotations"
COSIM_ANNOTATION = "org.teleop-cosim"
OSP_ANNOTATION = "com.opensimulationplatform"


class SspExportError(ConfigurationError):
    """The system uses something SSP 1.0 cannot express."""


def _g(x: float) -> str:
    return repr(float(x))


def _variables(fmu: Path) -> dict:
    """Name -> variable with the engine's type (an FMI 3.0 Float64 is Real, :mod:`cosim.engine.fmi.importer`)."""
    from fmpy import read_model_description
    from cosim.engine.fmi.importer import engine_variables
    return engine_variables(read_model_description(str(fmu)))


def _kind(var) -> str:
    return {"input": "input", "output": "output", "parameter": "parameter",
            "calculatedParameter": "calculatedParameter"}.get(var.causality, "local")


def _type_tag(var, prefix: str) -> str:
    return prefix + {"Enumeration": "Integer"}.get(var.type, var.type)


def _value_text(var, value) -> str:
    return start_value_text(value, var.type)


def _check_connections(system: System) -> None:
    for i, c in enumerate(system.connections):
        if len(c.sources) != 1:
            raise SspExportError(
                f"connections[{i}] (to {c.target}) sums {len(c.sources)} sources; SSP 1.0 "
                f"connections join one connector to one connector: replace the sum by a "
                f"summing component first (expand_sums)")


def _sum_name(target: VarRef, taken: set[str]) -> str:
    base = re.sub(r"\W", "_", f"sum_{target.component}_{target.variable}")
    name, k = base, 2
    while name in taken:
        name, k = f"{base}_{k}", k + 1
    return name


def expand_sums(system: System, sum_fmu: str | Path | None = None) -> System:
    """The system with every summed connection replaced by a ``SignalSum`` component.

    Parameters
    ----------
    system : System
    sum_fmu : path-like, optional
        The summing FMU (default: the built-in ``SignalSum``, built if needed).

    Returns
    -------
    System
        Same components plus one ``sum_<comp>_<var>`` per summed connection
        (step = the base step; parameters ``k1..kn = gain`` when gain != 1,
        ``offset`` when != 0), its sources wired to ``u1..un`` and its ``y``
        to the target; bonds, passivity and outputs unchanged. A system
        without summed connections is returned as is.

    Raises
    ------
    SspExportError
        A connection with more than :data:`SUM_INPUTS` sources.
    """
    if all(len(c.sources) == 1 for c in system.connections):
        return system
    if sum_fmu is None:
        from cosim.engine.catalog import catalog
        sum_fmu = catalog().fmu_path(SUM_FMU)
    components = dict(system.components)
    connections: list[Connection] = []
    for i, c in enumerate(system.connections):
        if len(c.sources) == 1:
            connections.append(c)
            continue
        if len(c.sources) > SUM_INPUTS:
            raise SspExportError(f"connections[{i}] (to {c.target}) sums {len(c.sources)} "
                                 f"sources; the summing FMU {SUM_FMU} has {SUM_INPUTS} inputs: add a "
                                 f"{SUM_FMU} component to the topology that sums some of them")
        name = _sum_name(c.target, set(components))
        params: dict = {}
        if c.gain != 1.0:
            params.update({f"k{k + 1}": float(c.gain) for k in range(len(c.sources))})
        if c.offset != 0.0:
            params["offset"] = float(c.offset)
        components[name] = Component(name, Path(sum_fmu), params, system.experiment.step)
        connections += [Connection((src,), VarRef(name, f"u{k + 1}"))
                        for k, src in enumerate(c.sources)]
        connections.append(Connection((VarRef(name, "y"),), c.target))
    return replace(system, components=components, connections=tuple(connections))


def _ref(ref: VarRef | None) -> str | None:
    return None if ref is None else str(ref)


def energy_document(system: System) -> dict:
    """The ``bonds``, ``passivity`` and ``outputs`` of ``system`` as topology.json sections.

    Energy variables are written explicitly (``null`` where a side has
    none), so reading the file back gives the same bonds.
    """
    doc: dict = {}
    if system.bonds:
        doc["bonds"] = [{"name": b.name, "effort": str(b.effort), "flow": str(b.flow),
                         "effort_energy": _ref(b.effort_energy),
                         "flow_energy": _ref(b.flow_energy)} for b in system.bonds]
    if system.passivity:
        doc["passivity"] = [{"name": p.name, "e0": p.e0,
                             "ports": [{"effort": str(q.effort), "flow": str(q.flow),
                                        "sign": q.sign} for q in p.ports]}
                            for p in system.passivity]
    out: dict = {}
    if system.outputs.interval is not None:
        out["interval"] = system.outputs.interval
    if system.outputs.variables:
        out["variables"] = [str(v) for v in system.outputs.variables]
    if out:
        doc["outputs"] = out
    return doc


def _used(system: System) -> dict[str, list[str]]:
    """Connected and parameterised variables per component, in first-use order."""
    used: dict[str, list[str]] = {n: list(c.parameters) for n, c in system.components.items()}
    for c in system.connections:
        for ref in (*c.sources, c.target):
            if ref.variable not in used[ref.component]:
                used[ref.component].append(ref.variable)
    return used


def _component(elements: ET.Element, name: str, system: System, used: list[str],
               resource: str) -> None:
    comp = system.components[name]
    variables = _variables(Path(comp.fmu))
    el = ET.SubElement(elements, "ssd:Component", name=name, source=resource,
                       type="application/x-fmu-sharedlibrary")
    conns = ET.SubElement(el, "ssd:Connectors")
    for v in used:
        if v not in variables:
            raise SspExportError(f"components.{name}: the FMU has no variable {v!r}; check the "
                                 f"spelling with 'cosim inspect'")
        c = ET.SubElement(conns, "ssd:Connector", name=v, kind=_kind(variables[v]))
        ET.SubElement(c, _type_tag(variables[v], "ssc:"))
    if comp.parameters:
        pvs = ET.SubElement(ET.SubElement(ET.SubElement(el, "ssd:ParameterBindings"),
                                          "ssd:ParameterBinding"), "ssd:ParameterValues")
        pset = ET.SubElement(pvs, "ssv:ParameterSet", version="1.0", name=PARAMETER_SET)
        params = ET.SubElement(pset, "ssv:Parameters")
        for v, value in comp.parameters.items():
            p = ET.SubElement(params, "ssv:Parameter", name=v)
            ET.SubElement(p, _type_tag(variables[v], "ssv:"), value=_value_text(variables[v],
                                                                                 value))
    step = comp.step if comp.step is not None else system.experiment.step
    ann = ET.SubElement(ET.SubElement(el, "ssd:Annotations"), "ssc:Annotation",
                        type=OSP_ANNOTATION)
    ET.SubElement(ann, "osp:StepSizeHint", value=_g(step))


def _connection(parent: ET.Element, c: Connection) -> None:
    src: VarRef = c.sources[0]
    el = ET.SubElement(parent, "ssd:Connection", startElement=src.component,
                       startConnector=src.variable, endElement=c.target.component,
                       endConnector=c.target.variable)
    if c.gain != 1.0 or c.offset != 0.0:
        ET.SubElement(el, "ssc:LinearTransformation", factor=_g(c.gain), offset=_g(c.offset))


def ssd_document(system: System, resources: dict[str, str], step_note: str | None = None) -> str:
    """The ``SystemStructure.ssd`` text; ``resources`` maps component -> ``source``;
    ``step_note`` (how the base step was found, :mod:`.export_step`) goes into the
    ``cosim:CommunicationStep`` annotation of the DefaultExperiment."""
    _check_connections(system)
    root = ET.Element("ssd:SystemStructureDescription", {
        "xmlns:ssd": SSD_NS, "xmlns:ssc": SSC_NS, "xmlns:ssv": SSV_NS, "xmlns:osp": OSP_SSP_NS,
        "xmlns:cosim": COSIM_SSP_NS,
        "name": system.name, "version": "1.0"})
    sys_el = ET.SubElement(root, "ssd:System", name=system.name)
    elements = ET.SubElement(sys_el, "ssd:Elements")
    used = _used(system)
    for name in system.components:
        _component(elements, name, system, used[name], resources[name])
    if system.connections:
        conns = ET.SubElement(sys_el, "ssd:Connections")
        for c in system.connections:
            _connection(conns, c)
    ex = system.experiment
    de = ET.SubElement(root, "ssd:DefaultExperiment", startTime=_g(ex.start), stopTime=_g(ex.stop))
    ann = ET.SubElement(ET.SubElement(de, "ssd:Annotations"), "ssc:Annotation",
                        type=OSP_ANNOTATION)
    ET.SubElement(ET.SubElement(ann, "osp:Algorithm"), "osp:FixedStepAlgorithm",
                  baseStepSize=_g(ex.step))
    ours = ET.SubElement(de.find("ssd:Annotations"), "ssc:Annotation", type=COSIM_ANNOTATION)
    ET.SubElement(ours, "cosim:MasterAlgorithm", name=str(ex.algorithm))
    if step_note:
        ET.SubElement(ours, "cosim:CommunicationStep", value=_g(ex.step)).text = step_note
    ET.indent(root, space="  ")
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def component_fmus(system: System, tmp: Path, prefix: str, error: type) -> tuple[dict, dict]:
    """The FMU file of each component in an export: ``(component -> archive name, file ->
    archive name)``.

    A component with parameters gets a copy of its FMU with them as start values
    (:func:`~.export_starts.with_start_values`, written into ``tmp``; FMI 2.0 only), shared
    with the components of the same FMU and values; the others share the FMU itself. Archive names
    are ``prefix + file name``, made unique.
    """
    resources: dict[str, str] = {}
    files: dict[Path, str] = {}
    copies: dict[tuple, Path] = {}
    for name, comp in system.components.items():
        fmu = Path(comp.fmu)
        if not fmu.is_file():
            raise error(f"components.{name}.fmu: file {str(fmu)!r} does not exist; "
                        f"build the built-in FMUs with 'cosim build'")
        src, arc = fmu.resolve(), f"{prefix}{fmu.name}"
        if comp.parameters:
            key = (src, json.dumps(comp.parameters, sort_keys=True, default=str))
            if key not in copies:
                copies[key] = with_start_values(fmu, comp.parameters,
                                                tmp / f"{len(copies)}_{copy_name(fmu, name)}")
            if copies[key] is not None:
                src, arc = copies[key], f"{prefix}{copy_name(fmu, name)}"
        if src not in files:
            base, k = arc, 2
            while arc in files.values():
                arc, k = f"{base[:-4]}_{k}.fmu", k + 1
            files[src] = arc
        resources[name] = files[src]
    return resources, files


def export_ssp(system: System, path: str | Path, *, energy_file: bool = True,
               step_note: str | None = None) -> Path:
    """Write the SSP 1.0 archive ``path`` (``SystemStructure.ssd`` + ``resources/*.fmu``).

    Parameters
    ----------
    system : System
        A resolved system (:func:`cosim.engine.structure.topology.load_topology`); summed
        connections are replaced by summing components (:func:`expand_sums`).
    path : str or Path
        The ``.ssp`` file to write (parent folders created).
    energy_file : bool
        Also write the bonds, passivity checks and outputs beside it as
        ``<stem>.energy.json`` (when the system has any).
    step_note : str, optional
        How the base step was found (:func:`ssd_document`).

    Returns
    -------
    Path
        The written archive.

    Raises
    ------
    SspExportError
        A sum of more than eight sources, a missing FMU or an unknown variable.
    """
    out = Path(path)
    if out.suffix.lower() != ".ssp":
        raise SspExportError(f"output {str(out)!r}: an SSP archive must end in '.ssp'")
    system = expand_sums(system)
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="cosim_ssp_") as tmp:
        resources, files = component_fmus(system, Path(tmp), "resources/", SspExportError)
        text = ssd_document(system, resources, step_note)
        with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zf:
            zf.writestr("SystemStructure.ssd", text)
            for src, arc in files.items():
                zf.write(src, arc)
    energy = energy_document(system)
    if energy_file and energy:
        side = out.with_name(out.stem + ".energy.json")
        side.write_text(json.dumps(energy, indent=2) + "\n", encoding="utf-8")
    return out
