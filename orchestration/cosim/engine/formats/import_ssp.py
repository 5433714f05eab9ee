"""Read an SSP 1.0 system (``.ssp`` archive or unzipped folder) as a cosim :class:`System`.

What is read (SSP 1.0, ``SystemStructure.ssd``)
-----------------------------------------------
* ``ssd:System/ssd:Elements/ssd:Component`` (type
  ``application/x-fmu-sharedlibrary`` or none) with ``source`` an FMU path
  relative to the .ssd (``resources/x.fmu``) or a ``file:`` URI -> a
  component of that name;
* ``ssd:ParameterBindings/ssd:ParameterBinding``: parameter values from an
  ``.ssv`` file (``source``, relative to the .ssd) or inline
  (``ssd:ParameterValues/ssv:ParameterSet``), typed ``ssv:Real``,
  ``ssv:Integer``, ``ssv:Boolean``, ``ssv:String``, ``ssv:Enumeration``,
  with the binding's ``prefix`` put before each name. Several bindings are
  applied in document order (a later value wins), as SSP 1.0 says;
  libcosim applies only a component's first parameter set;
* ``ssd:Connections/ssd:Connection`` (``startElement.startConnector`` ->
  ``endElement.endConnector``) with an optional
  ``ssc:LinearTransformation factor offset`` -> a connection with ``gain``
  and ``offset``;
* ``ssd:DefaultExperiment startTime stopTime``;
* the OSP annotations libcosim reads (type ``com.opensimulationplatform``):
  ``osp:StepSizeHint value`` per component (its step) and
  ``osp:Algorithm/osp:FixedStepAlgorithm baseStepSize`` in the
  DefaultExperiment (the base step; the algorithm then defaults to
  ``jacobi``, which is what libcosim's fixed-step master does), unless our own
  ``org.teleop-cosim`` annotation (written by ``cosim export``) names the
  topology's algorithm.

Without a base step the step is the smallest ``StepSizeHint`` if every
component has one, else ``--step`` must give it (a clear error says so);
without a stopTime ``--stop`` must give it.

Not supported (each reported naming the element): nested ``ssd:System``,
connections to the system's own connectors, signal dictionaries, parameter
mappings, other transformations than ``LinearTransformation``.
Connector declarations are not needed: causality, type and unit come from
each FMU's modelDescription, checked like a topology.json's.
"""

from __future__ import annotations

import atexit
import math
import shutil
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path
from urllib.parse import unquote, urlparse

from cosim.engine import archive, interrupt
from cosim.engine.formats.import_common import Draft, Origin, given_stop, jsonpath, resolve
from cosim.engine.structure.overrides import Overrides
from cosim.engine.structure.system import System
from cosim.engine.structure.topology import Problem, TopologyError

__all__ = ["SSD_FILE", "is_ssp", "read_ssp", "load_ssp"]

SSD_FILE = "SystemStructure.ssd"
_NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
       "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
       "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
       "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
       "cosim": "urn:teleop-cosim:ssp-annotations"}
_OSP_ANNOTATION = "com.opensimulationplatform"
_COSIM_ANNOTATION = "org.teleop-cosim"
_FMU_TYPE = "application/x-fmu-sharedlibrary"
_VALUE_TAGS = ("Real", "Integer", "Boolean", "String", "Enumeration")


def _q(tag: str) -> str:
    prefix, _, local = tag.partition(":")
    return f"{{{_NS[prefix]}}}{local}"


def is_ssp(path: str | Path) -> bool:
    """True for an ``.ssp`` archive, an ``.ssd`` file or a folder holding ``SystemStructure.ssd``."""
    p = Path(path)
    if p.is_dir():
        return (p / SSD_FILE).is_file()
    return p.suffix.lower() in (".ssp", ".ssd")


# --------------------------------------------------------------------------- files
_EXTRACTED: list[str] = []


def _cleanup() -> None:
    for d in _EXTRACTED:
        shutil.rmtree(d, ignore_errors=True)


atexit.register(_cleanup)


def _extract(path: Path) -> Path:
    """Unzip an .ssp into a private temporary folder (removed at exit), with the checks of
    :mod:`cosim.engine.archive` (unsafe member names refused, expanded size capped)."""
    try:
        archive.check_archive(path)
    except archive.ArchiveError as exc:
        raise _fatal(path, exc.member or "$", f"the SSP archive is refused: {exc.reason}",
                     f"set {archive.ENV_MAX_MB} to allow larger archives" if "MiB" in exc.reason
                     else "an .ssp file is a zip archive with SystemStructure.ssd at its root")
    folder = tempfile.mkdtemp(prefix="cosim_ssp_")
    _EXTRACTED.append(folder)
    interrupt.register_temp(folder)
    try:
        archive.extract(path, folder)
    except archive.ArchiveError as exc:
        raise _fatal(path, exc.member or "$", f"the SSP archive is refused: {exc.reason}")
    except OSError as exc:
        raise _fatal(path, "$", f"cannot extract the SSP archive into {folder}: "
                     f"{exc.strerror or exc}", "free space in the temporary folder (TMPDIR)")
    return Path(folder)


def _fatal(file: Path, path: str, message: str, suggestion: str | None = None) -> TopologyError:
    return TopologyError([Problem(path, message, str(file), suggestion)])


def _ssd_file(path: Path) -> tuple[Path, str]:
    """(the .ssd to read, the label messages use)."""
    if path.is_dir():
        ssd = path / SSD_FILE
        if not ssd.is_file():
            raise _fatal(path, "$", f"the folder has no {SSD_FILE}",
                         "give an .ssp archive, an .ssd file or an unzipped SSP folder")
        return ssd, str(ssd)
    if not path.is_file():
        raise _fatal(path, "$", "file not found")
    if path.suffix.lower() == ".ssp":
        ssd = _extract(path) / SSD_FILE
        if not ssd.is_file():
            raise _fatal(path, "$", f"the archive has no {SSD_FILE} at its root")
        return ssd, str(path)
    return path, str(path)


def _parse_xml(file: Path, label: str) -> ET.Element:
    try:
        return ET.parse(file).getroot()
    except ET.ParseError as exc:
        line, col = exc.position
        raise _fatal(Path(label), "$", f"invalid XML at line {line}, column {col + 1}: {exc}")
    except OSError as exc:
        raise _fatal(Path(label), "$", f"cannot read {file}: {exc.strerror}")


def _fmu_file(source: str, base: Path) -> Path:
    if source.startswith("file:"):
        return Path(unquote(urlparse(source).path))
    return (base / unquote(source)).resolve()


# --------------------------------------------------------------------------- values
def _number(text: str | None) -> float | None:
    try:
        value = float(text) if text is not None else None
    except ValueError:
        return None
    return value if value is not None and math.isfinite(value) else None


def _typed_value(el: ET.Element, ns: str):
    """(value, None) of an ssv:/ssc: typed value element child, or (None, error)."""
    for tag in _VALUE_TAGS:
        child = el.find(f"{{{ns}}}{tag}")
        if child is None:
            continue
        text = child.get("value")
        if text is None:
            return None, f"{tag} without a value attribute"
        if tag == "Real":
            v = _number(text)
            return (v, None) if v is not None else (None, f"Real value {text!r} is not a number")
        if tag == "Integer":
            try:
                return int(text), None
            except ValueError:
                return None, f"Integer value {text!r} is not an integer"
        if tag == "Boolean":
            low = text.strip().lower()
            if low in ("true", "1", "false", "0"):
                return low in ("true", "1"), None
            return None, f"Boolean value {text!r} is not true or false"
        return text, None
    return None, f"no typed value ({', '.join(_VALUE_TAGS)})"


# --------------------------------------------------------------------------- reading
class _Reader:
    """Builds the :class:`Draft` of one ``SystemStructure.ssd``."""

    def __init__(self, ssd: Path, label: str):
        self.ssd, self.base = ssd, ssd.parent
        self.draft = Draft({"components": {}, "connections": []}, ssd, label)
        self.root_path = "/ssd:SystemStructureDescription"
        self.hints: dict[str, float] = {}

    def read(self, ov: Overrides) -> Draft:
        root = _parse_xml(self.ssd, self.draft.label)
        if root.tag != _q("ssd:SystemStructureDescription"):
            self.draft.problem("/", f"the root element is {root.tag!r}, not "
                               "ssd:SystemStructureDescription (SSP 1.0 namespace "
                               f"{_NS['ssd']})")
            return self.draft
        self.draft.doc["name"] = root.get("name") or self.ssd.parent.name or "ssp"
        system = root.find("ssd:System", _NS)
        sys_path = f"{self.root_path}/ssd:System"
        if system is None:
            self.draft.problem(self.root_path, "no ssd:System element")
            return self.draft
        self._elements(system, sys_path)
        self._connections(system, sys_path)
        self._experiment(root, ov)
        return self.draft

    # -- elements
    def _elements(self, system: ET.Element, sys_path: str) -> None:
        elements = system.find("ssd:Elements", _NS)
        if elements is None:
            self.draft.problem(sys_path, "no ssd:Elements: the system has no components")
            return
        counts: dict[str, int] = {}
        for el in elements:
            local = el.tag.rpartition("}")[2]
            counts[local] = counts.get(local, 0) + 1
            path = f"{sys_path}/ssd:Elements/ssd:{local}[{counts[local]}]"
            if el.tag != _q("ssd:Component"):
                self.draft.problem(path, f"ssd:{local} elements (nested systems, signal "
                                   "dictionaries) are not supported; flatten the system into "
                                   "FMU components")
                continue
            self._component(el, path)

    def _component(self, el: ET.Element, path: str) -> None:
        name = el.get("name")
        if not name:
            self.draft.problem(path, "ssd:Component without a name")
            return
        path = f"{path.rpartition('[')[0]}[@name={name!r}]"
        kind = el.get("type")
        if kind not in (None, _FMU_TYPE):
            self.draft.problem(f"{path}/@type", f"component {name!r} has type {kind!r}; cosim "
                               f"runs FMUs ({_FMU_TYPE})")
            return
        source = el.get("source")
        if not source:
            self.draft.problem(path, f"component {name!r} has no source FMU")
            return
        spec = {"fmu": str(_fmu_file(source, self.base))}
        self.draft.doc["components"][name] = spec
        self.draft.origin(jsonpath("components", name), path)
        self.draft.origin(jsonpath("components", name, "fmu"), f"{path}/@source")
        params = self._bindings(el, name, path)
        if params:
            spec["parameters"] = params
        hint = self._step_hint(el)
        if hint is not None:
            spec["step"] = hint
            self.hints[name] = hint
            self.draft.origin(jsonpath("components", name, "step"),
                              f"{path}/ssd:Annotations/ssc:Annotation/osp:StepSizeHint/@value")

    def _step_hint(self, el: ET.Element) -> float | None:
        for ann in el.findall("ssd:Annotations/ssc:Annotation", _NS):
            if ann.get("type") == _OSP_ANNOTATION:
                hint = ann.find("osp:StepSizeHint", _NS)
                if hint is not None:
                    return _number(hint.get("value"))
        return None

    def _bindings(self, el: ET.Element, name: str, path: str) -> dict:
        params: dict = {}
        for k, binding in enumerate(el.findall("ssd:ParameterBindings/ssd:ParameterBinding",
                                               _NS), start=1):
            bpath = f"{path}/ssd:ParameterBindings/ssd:ParameterBinding[{k}]"
            if binding.find("ssd:ParameterMapping", _NS) is not None:
                self.draft.problem(f"{bpath}/ssd:ParameterMapping", "parameter mappings are "
                                   "not supported; give the values under the FMU's own names")
                continue
            prefix = binding.get("prefix", "")
            source = binding.get("source")
            if source:
                pset, file, ppath = self._ssv(source, bpath)
            else:
                pset = binding.find("ssd:ParameterValues/ssv:ParameterSet", _NS)
                file, ppath = self.draft.label, f"{bpath}/ssd:ParameterValues/ssv:ParameterSet"
            if pset is not None:
                self._parameter_set(pset, name, prefix, params, file, ppath)
        return params

    def _ssv(self, source: str, bpath: str):
        file = (self.base / unquote(source.partition("#")[0])).resolve()
        if not file.is_file():
            self.draft.problem(f"{bpath}/@source", f"parameter file {source!r} not found "
                               f"(looked for {file})", "the source is relative to the .ssd")
            return None, None, None
        root = _parse_xml(file, str(file))
        if root.tag != _q("ssv:ParameterSet"):
            self.draft.problem(f"{bpath}/@source", f"{source!r} is not an SSP parameter set "
                               f"(root {root.tag!r}, expected ssv:ParameterSet)")
            return None, None, None
        return root, str(file), "/ssv:ParameterSet"

    def _parameter_set(self, pset: ET.Element, comp: str, prefix: str, params: dict,
                       file: str, ppath: str) -> None:
        for k, p in enumerate(pset.findall("ssv:Parameters/ssv:Parameter", _NS), start=1):
            pname = p.get("name")
            xpath = f"{ppath}/ssv:Parameters/ssv:Parameter[{k}]"
            if not pname:
                self.draft.problems.append(_problem(file, xpath, "ssv:Parameter without a name"))
                continue
            xpath = f"{ppath}/ssv:Parameters/ssv:Parameter[@name={pname!r}]"
            value, error = _typed_value(p, _NS["ssv"])
            if error:
                self.draft.problems.append(_problem(file, xpath, f"parameter {pname!r}: {error}"))
                continue
            full = prefix + pname
            params[full] = value
            self.draft.origins[jsonpath("components", comp, "parameters", full)] = \
                Origin(file, xpath)

    # -- connections
    def _connections(self, system: ET.Element, sys_path: str) -> None:
        for k, c in enumerate(system.findall("ssd:Connections/ssd:Connection", _NS), start=1):
            path = f"{sys_path}/ssd:Connections/ssd:Connection[{k}]"
            start, end = c.get("startElement"), c.get("endElement")
            if not start or not end:
                self.draft.problem(path, "connections to the system's own connectors are not "
                                   "supported (no startElement or endElement); connect "
                                   "component connectors directly")
                continue
            conn = {"from": f"{start}.{c.get('startConnector')}",
                    "to": f"{end}.{c.get('endConnector')}"}
            i = len(self.draft.doc["connections"])
            self.draft.origin(jsonpath("connections", i), path)
            self.draft.origin(jsonpath("connections", i, "from"),
                              f"{path}/@startElement,@startConnector")
            self.draft.origin(jsonpath("connections", i, "to"), f"{path}/@endElement,@endConnector")
            self._transformation(c, conn, path)
            self.draft.doc["connections"].append(conn)

    def _transformation(self, c: ET.Element, conn: dict, path: str) -> None:
        for child in c:
            local = child.tag.rpartition("}")[2]
            if child.tag == _q("ssc:LinearTransformation"):
                factor = _number(child.get("factor", "1"))
                offset = _number(child.get("offset", "0"))
                if factor is None or offset is None:
                    self.draft.problem(f"{path}/ssc:LinearTransformation",
                                       "factor and offset must be finite numbers")
                    continue
                conn["gain"], conn["offset"] = factor, offset
                if factor != 1.0:
                    conn["check_units"] = False        # the factor may convert units
            elif local.endswith("Transformation"):
                self.draft.problem(f"{path}/ssc:{local}", f"ssc:{local} is not supported; only "
                                   "ssc:LinearTransformation")

    # -- experiment
    def _experiment(self, root: ET.Element, ov: Overrides) -> None:
        de = root.find("ssd:DefaultExperiment", _NS)
        de_path = f"{self.root_path}/ssd:DefaultExperiment"
        exp: dict = {}
        start = _number(de.get("startTime")) if de is not None else None
        exp["start"] = start if start is not None else 0.0
        self.draft.origin("$.experiment.start", f"{de_path}/@startTime")
        file_stop = _number(de.get("stopTime")) if de is not None else None
        if file_stop is None:
            exp["stop"] = given_stop(ov, exp["start"])
            if exp["stop"] is None:
                self.draft.problem(f"{de_path}/@stopTime", "no stop time in the SSP",
                                   "pass --stop T or --duration T (s)")
            self.draft.stop_from_file = False
        else:
            exp["stop"] = file_stop
            self.draft.origin("$.experiment.stop", f"{de_path}/@stopTime")
        base = self._base_step(de)
        if base is not None:
            exp["step"], exp["algorithm"] = base, "jacobi"
            self.draft.origin("$.experiment.step", f"{de_path}/ssd:Annotations/ssc:Annotation/"
                              "osp:Algorithm/osp:FixedStepAlgorithm/@baseStepSize")
        elif self.hints and len(self.hints) == len(self.draft.doc["components"]):
            exp["step"] = min(self.hints.values())
        elif ov.step is not None:
            exp["step"] = ov.step
            self.draft.step_from_file = False
        else:
            self.draft.problem(de_path, "the SSP gives no step size (no osp:FixedStepAlgorithm "
                               "baseStepSize, and not every component has an osp:StepSizeHint)",
                               "pass --step H (s)")
        ours = self._cosim_algorithm(de)
        if ours is not None:            # written by `cosim export`: couple as the topology did
            exp["algorithm"] = ours
            self.draft.origin("$.experiment.algorithm", f"{de_path}/ssd:Annotations/"
                              "ssc:Annotation/cosim:MasterAlgorithm/@name")
        self.draft.doc["experiment"] = exp

    @staticmethod
    def _cosim_algorithm(de: ET.Element | None) -> str | None:
        if de is None:
            return None
        for ann in de.findall("ssd:Annotations/ssc:Annotation", _NS):
            if ann.get("type") == _COSIM_ANNOTATION:
                algo = ann.find("cosim:MasterAlgorithm", _NS)
                if algo is not None and algo.get("name"):
                    return algo.get("name")
        return None

    def _base_step(self, de: ET.Element | None) -> float | None:
        if de is None:
            return None
        for ann in de.findall("ssd:Annotations/ssc:Annotation", _NS):
            if ann.get("type") == _OSP_ANNOTATION:
                fixed = ann.find("osp:Algorithm/osp:FixedStepAlgorithm", _NS)
                if fixed is not None:
                    return _number(fixed.get("baseStepSize"))
        return None


def _problem(file: str, path: str, message: str) -> Problem:
    return Problem(path, message, file)


# --------------------------------------------------------------------------- entry points
def read_ssp(path: str | Path, overrides: Overrides | None = None) -> Draft:
    """The :class:`~cosim.engine.formats.import_common.Draft` of an SSP (archive, folder or .ssd).

    The ``stop`` (or ``duration``) and ``step`` of ``overrides`` are used only where the SSP gives none.
    """
    ssd, label = _ssd_file(Path(path))
    return _Reader(ssd, label).read(overrides if overrides is not None else Overrides())


def load_ssp(path: str | Path, overrides: Overrides | None = None, **given) -> System:
    """Read an SSP 1.0 system and validate it like a topology.json.

    Parameters
    ----------
    path : str or Path
        An ``.ssp`` archive, an unzipped SSP folder or its ``SystemStructure.ssd``.
    overrides : Overrides, optional
        :class:`~cosim.engine.structure.overrides.Overrides`: ``stop`` (or
        ``duration``) replaces the DefaultExperiment's and is required without
        one; ``step`` rescales the file's steps (ratios kept) and is required
        when the file has none; ``algorithm`` defaults to the
        ``org.teleop-cosim`` annotation's, else jacobi with an OSP fixed-step
        annotation, else gauss-seidel; ``energy`` the side file (default
        ``<name>.energy.json`` beside the input if it exists); the others as
        for a topology.json.
    **given
        Fields of :class:`Overrides` by keyword.

    Returns
    -------
    System
        ``source`` is the .ssd read.

    Raises
    ------
    TopologyError
        Every problem, naming the file and the element (XPath-like).
    """
    ov = Overrides.of(overrides, **given)
    return resolve(read_ssp(path, ov), ov)
