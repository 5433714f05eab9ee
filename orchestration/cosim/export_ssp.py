"""Export a :class:`~cosim.system.System` as an SSP 1.0 archive (``.ssp``).

The archive holds ``SystemStructure.ssd`` and ``resources/<name>.fmu``. It
validates against the SSP 1.0 schemas (as shipped with fmpy) and runs in
libcosim (``CosimExecution.from_ssp_file``).

Mapping (topology.json -> SSP 1.0)
----------------------------------
* component -> ``<ssd:Component type="application/x-fmu-sharedlibrary"
  source="resources/X.fmu">`` with one ``<ssd:Connector>`` per connected or
  parameterised variable (kind from the FMU's causality, type
  ``ssc:Real``/``Integer``/``Boolean``/``String``);
* parameters -> inline ``<ssd:ParameterBindings>`` /
  ``<ssd:ParameterValues>`` / ``<ssv:ParameterSet>`` (typed values);
* ``{"from": "a.y", "to": "b.u", "gain", "offset"}`` -> ``<ssd:Connection>``
  with ``<ssc:LinearTransformation factor offset>`` when not (1, 0);
* component step sizes and the base step -> the OSP annotations libcosim reads
  (``osp:StepSizeHint`` per component, ``osp:FixedStepAlgorithm
  baseStepSize`` in ``ssd:DefaultExperiment``); other tools ignore them.

Not expressible, refused with :class:`SspExportError`: summed connections
(a list in ``from``). SSP 1.0 connections join one connector to one
connector; issue 7 asks for a small summing FMU to stand in for the sum,
which is not implemented yet. Bonds, passivity checks and outputs have no
SSP counterpart and are not exported.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

from .errors import ConfigurationError
from .system import Connection, System, VarRef

__all__ = ["SSD_NS", "SSC_NS", "SSV_NS", "OSP_SSP_NS", "SspExportError", "ssd_document",
           "export_ssp"]

SSD_NS = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC_NS = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV_NS = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
OSP_SSP_NS = "http://opensimulationplatform.com/SSP/OSPAnnotations"
OSP_ANNOTATION = "com.opensimulationplatform"


class SspExportError(ConfigurationError):
    """The system uses something SSP 1.0 cannot express."""


def _g(x: float) -> str:
    return repr(float(x))


def _variables(fmu: Path) -> dict:
    from fmpy import read_model_description
    return {v.name: v for v in read_model_description(str(fmu)).modelVariables}


def _kind(var) -> str:
    return {"input": "input", "output": "output", "parameter": "parameter",
            "calculatedParameter": "calculatedParameter"}.get(var.causality, "local")


def _type_tag(var, prefix: str) -> str:
    return prefix + {"Enumeration": "Integer"}.get(var.type, var.type)


def _value_text(var, value) -> str:
    if var.type == "Real":
        return _g(value)
    if var.type in ("Integer", "Enumeration"):
        return str(int(value))
    if var.type == "Boolean":
        return "true" if (value if isinstance(value, bool) else
                          str(value).lower() in ("1", "true")) else "false"
    return str(value)


def _check_connections(system: System) -> None:
    for i, c in enumerate(system.connections):
        if len(c.sources) != 1:
            raise SspExportError(
                f"connections[{i}] (to {c.target}) sums {len(c.sources)} sources; SSP 1.0 "
                f"connections join one connector to one connector. Export to OSP "
                f"('--format osp', an OSP Sum function) or add a summing FMU to the topology")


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
        pset = ET.SubElement(pvs, "ssv:ParameterSet", version="1.0", name=f"{name}_parameters")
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


def ssd_document(system: System, resources: dict[str, str]) -> str:
    """The ``SystemStructure.ssd`` text; ``resources`` maps component -> ``source``."""
    _check_connections(system)
    root = ET.Element("ssd:SystemStructureDescription", {
        "xmlns:ssd": SSD_NS, "xmlns:ssc": SSC_NS, "xmlns:ssv": SSV_NS, "xmlns:osp": OSP_SSP_NS,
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
    ET.indent(root, space="  ")
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def export_ssp(system: System, path: str | Path) -> Path:
    """Write the SSP 1.0 archive ``path`` (``SystemStructure.ssd`` + ``resources/*.fmu``).

    Parameters
    ----------
    system : System
        A resolved system (:func:`cosim.topology.load_topology`).
    path : str or Path
        The ``.ssp`` file to write (parent folders created).

    Returns
    -------
    Path
        The written archive.

    Raises
    ------
    SspExportError
        A summed connection (not expressible in SSP 1.0), a missing FMU or
        an unknown variable.
    """
    out = Path(path)
    if out.suffix.lower() != ".ssp":
        raise SspExportError(f"output {str(out)!r}: an SSP archive must end in '.ssp'")
    resources, files = {}, {}
    for name, comp in system.components.items():
        fmu = Path(comp.fmu)
        if not fmu.is_file():
            raise SspExportError(f"components.{name}.fmu: file {str(fmu)!r} does not exist; "
                                 f"build the built-in FMUs with 'cosim build'")
        key = fmu.resolve()
        if key not in files:
            arc = f"resources/{fmu.name}"
            while arc in files.values():
                arc = f"resources/{fmu.stem}_{len(files)}.fmu"
            files[key] = arc
        resources[name] = files[key]
    text = ssd_document(system, resources)
    out.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("SystemStructure.ssd", text)
        for src, arc in files.items():
            zf.write(src, arc)
    return out
