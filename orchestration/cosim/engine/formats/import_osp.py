"""Read libcosim's ``OspSystemStructure.xml`` as a cosim :class:`System`.

What is read (OSP system structure 0.1, namespace
``http://opensimulationplatform.com/MSMI/OSPSystemStructure``; a file
without the namespace is read the same way)
-----------------------------------------------------------------------
* ``StartTime``, ``EndTime`` (``StopTime`` accepted too; libcosim itself
  never reads a stop time, ``--stop`` overrides it and is required without
  one), ``BaseStepSize`` (libcosim's default 0.1 s when absent);
* ``Algorithm``: ``fixedStep`` (the default) -> ``jacobi``, which is
  libcosim's fixed-step master; ``ecco`` is refused unless ``--algorithm``
  chooses a fixed-step master;
* ``Simulators/Simulator name source stepSize`` (``source`` relative to
  the XML or a ``file:`` URI; ``stepSize`` the component's step) with
  ``InitialValues/InitialValue variable`` typed ``Real``, ``Integer``,
  ``Boolean``, ``String`` or ``Enumeration`` -> parameters;
* ``Connections/VariableConnection`` (two ``Variable simulator name``; the
  output end found from the FMUs' causality, as libcosim does) -> a
  connection;
* ``Functions/LinearTransformation name factor offset`` and
  ``Functions/Sum name inputCount`` with their ``SignalConnection``s
  (variable -> ``in`` / ``in[i]``, ``out`` -> variable) -> a connection with
  ``gain`` and ``offset``, or a summed connection (``from`` a list);
* ``powerBond="NAME"`` on two ``VariableConnection``s (as ``cosim export
  --format osp`` writes them for libcosim's ECCO) -> a bond ``NAME``. The
  effort is the signal whose unit is not a velocity (m/s, rad/s); failing
  that, the first of the two connections. An energy side file's ``bonds``
  replace these.

Not supported (reported naming the element): ``VectorSum`` functions,
``VariableGroupConnection``, ``SignalGroupConnection``, and ECCO.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path
from urllib.parse import unquote, urlparse

from cosim.engine.formats.import_common import Draft, given_stop, jsonpath, resolve
from cosim.engine.structure.overrides import Overrides
from cosim.engine.structure.system import System
from cosim.engine.structure.topology import Problem, TopologyError, model_description

__all__ = ["OSP_NAMESPACE", "CONFIG_NAME", "is_osp", "read_osp", "load_osp"]

OSP_NAMESPACE = "http://opensimulationplatform.com/MSMI/OSPSystemStructure"
CONFIG_NAME = "OspSystemStructure.xml"
DEFAULT_BASE_STEP = 0.1            # s, libcosim's default BaseStepSize
_VALUE_TAGS = ("Real", "Integer", "Boolean", "String", "Enumeration")
_FLOW_UNITS = ("m/s", "rad/s")


def is_osp(path: str | Path) -> bool:
    """True for an ``*.xml`` file or a folder holding ``OspSystemStructure.xml``."""
    p = Path(path)
    if p.is_dir():
        return (p / CONFIG_NAME).is_file()
    return p.suffix.lower() == ".xml"


def _fatal(file: str, path: str, message: str, suggestion: str | None = None) -> TopologyError:
    return TopologyError([Problem(path, message, file, suggestion)])


def _number(text: str | None) -> float | None:
    try:
        return float(text) if text is not None else None
    except ValueError:
        return None


class _Reader:
    """Builds the :class:`Draft` of one OspSystemStructure.xml."""

    def __init__(self, file: Path):
        self.file, self.base = file, file.parent
        self.draft = Draft({"components": {}, "connections": []}, file, str(file))
        self.ns = ""
        self.fmus: dict[str, dict] = {}         # simulator -> {variable: ScalarVariable}

    def tag(self, name: str) -> str:
        return f"{{{self.ns}}}{name}" if self.ns else name

    def find(self, el: ET.Element, *names: str) -> ET.Element | None:
        for name in names:
            el = el.find(self.tag(name)) if el is not None else None
        return el

    def read(self, ov: Overrides) -> Draft:
        try:
            root = ET.parse(self.file).getroot()
        except ET.ParseError as exc:
            line, col = exc.position
            raise _fatal(str(self.file), "$", f"invalid XML at line {line}, column {col + 1}: "
                         f"{exc}") from None
        except OSError as exc:
            raise _fatal(str(self.file), "$", f"cannot read the file: {exc.strerror}") from None
        self.ns = root.tag[1:].partition("}")[0] if root.tag.startswith("{") else ""
        if root.tag != self.tag("OspSystemStructure"):
            self.draft.problem("/", f"the root element is {root.tag!r}, not OspSystemStructure")
            return self.draft
        self.draft.doc["name"] = (self.file.parent.name if self.file.name == CONFIG_NAME
                                  else self.file.stem) or "osp"
        self._experiment(root, ov)
        self._simulators(root)
        self._connections(root)
        return self.draft

    # -- experiment
    def _time(self, root: ET.Element, *names: str) -> tuple[float | None, str | None]:
        for name in names:
            el = self.find(root, name)
            if el is not None:
                value = _number((el.text or "").strip())
                if value is None:
                    self.draft.problem(f"/OspSystemStructure/{name}",
                                       f"{name} {el.text!r} is not a number")
                return value, name
        return None, None

    def _experiment(self, root: ET.Element, ov: Overrides) -> None:
        start, _ = self._time(root, "StartTime")
        end, end_tag = self._time(root, "EndTime", "StopTime")
        base, base_tag = self._time(root, "BaseStepSize")
        exp: dict = {"start": start if start is not None else 0.0,
                     "step": base if base is not None else DEFAULT_BASE_STEP}
        self.draft.origin("$.experiment.start", "/OspSystemStructure/StartTime")
        self.draft.origin("$.experiment.step", f"/OspSystemStructure/{base_tag or 'BaseStepSize'}")
        if end is None:
            exp["stop"] = given_stop(ov, exp["start"])
            if exp["stop"] is None:
                self.draft.problem("/OspSystemStructure/EndTime", "no EndTime in the file",
                                   "pass --stop T or --duration T (s)")
            self.draft.stop_from_file = False
        else:
            exp["stop"] = end
            self.draft.origin("$.experiment.stop", f"/OspSystemStructure/{end_tag}")
        algo = self.find(root, "Algorithm")
        name = (algo.text or "").strip() if algo is not None else "fixedStep"
        if name == "fixedStep":
            exp["algorithm"] = "jacobi"
        elif ov.algorithm is None:
            self.draft.problem("/OspSystemStructure/Algorithm",
                               f"algorithm {name!r}: cosim runs fixed-step masters only",
                               "pass --algorithm jacobi (libcosim's fixedStep) at BaseStepSize")
        self.draft.doc["experiment"] = exp

    # -- simulators
    def _simulators(self, root: ET.Element) -> None:
        sims = self.find(root, "Simulators")
        if sims is None:
            self.draft.problem("/OspSystemStructure", "no Simulators element")
            return
        for k, sim in enumerate(sims.findall(self.tag("Simulator")), start=1):
            name = sim.get("name")
            path = f"/OspSystemStructure/Simulators/Simulator[{k}]"
            if not name or not sim.get("source"):
                self.draft.problem(path, "a Simulator needs a name and a source")
                continue
            path = f"/OspSystemStructure/Simulators/Simulator[@name={name!r}]"
            self._simulator(sim, name, path)

    def _simulator(self, sim: ET.Element, name: str, path: str) -> None:
        source = sim.get("source")
        fmu = (Path(unquote(urlparse(source).path)) if source.startswith("file:")
               else (self.base / unquote(source)).resolve())
        spec: dict = {"fmu": str(fmu)}
        self.draft.doc["components"][name] = spec
        self.draft.origin(jsonpath("components", name), path)
        self.draft.origin(jsonpath("components", name, "fmu"), f"{path}/@source")
        if sim.get("stepSize") is not None:
            step = _number(sim.get("stepSize"))
            if step is None:
                self.draft.problem(f"{path}/@stepSize", f"stepSize {sim.get('stepSize')!r} is "
                                   "not a number")
            else:
                spec["step"] = step
                self.draft.origin(jsonpath("components", name, "step"), f"{path}/@stepSize")
        try:
            self.fmus[name] = {v.name: v for v in model_description(fmu).modelVariables}
        except Exception:      # reported by the validation, naming the source
            self.fmus[name] = {}
        params = {}
        ivs = self.find(sim, "InitialValues")
        for iv in (ivs if ivs is not None else ()):
            var = iv.get("variable")
            ivpath = f"{path}/InitialValues/InitialValue[@variable={var!r}]"
            value = self._value(iv, ivpath, var)
            if var and value is not None:
                params[var] = value
                self.draft.origin(jsonpath("components", name, "parameters", var), ivpath)
        if params:
            spec["parameters"] = params

    def _value(self, iv: ET.Element, path: str, var: str | None):
        typed = next((c for c in iv if c.tag in {self.tag(t) for t in _VALUE_TAGS}), None)
        if not var or typed is None or typed.get("value") is None:
            self.draft.problem(path, "an InitialValue needs a variable and one typed value "
                               f"({', '.join(_VALUE_TAGS)}) with a value attribute")
            return None
        kind, text = typed.tag.rpartition("}")[2], typed.get("value")
        if kind == "Real":
            value = _number(text)
        elif kind in ("Integer", "Enumeration"):
            value = int(text) if text.strip().lstrip("+-").isdigit() else None
        elif kind == "Boolean":
            value = {"true": True, "1": True, "false": False, "0": False}.get(text.strip().lower())
        else:
            return text
        if value is None:
            self.draft.problem(path, f"{kind} value {text!r} cannot be read")
        return value

    # -- connections
    def _causality(self, sim: str | None, var: str | None) -> str | None:
        v = self.fmus.get(sim or "", {}).get(var or "")
        return v.causality if v is not None else None

    def _endpoint(self, el: ET.Element | None) -> str | None:
        if el is None or not el.get("simulator") or not el.get("name"):
            return None
        return f"{el.get('simulator')}.{el.get('name')}"

    def _connections(self, root: ET.Element) -> None:
        conns = self.find(root, "Connections")
        if conns is None:
            return
        bonds: dict[str, list[tuple[int, str]]] = {}
        for kind in ("VariableGroupConnection", "SignalGroupConnection"):
            for k, _ in enumerate(conns.findall(self.tag(kind)), start=1):
                self.draft.problem(f"/OspSystemStructure/Connections/{kind}[{k}]",
                                   f"{kind} is not supported; connect the variables one by one")
        for k, vc in enumerate(conns.findall(self.tag("VariableConnection")), start=1):
            path = f"/OspSystemStructure/Connections/VariableConnection[{k}]"
            ends = vc.findall(self.tag("Variable"))
            a, b = (self._endpoint(e) for e in (ends + [None, None])[:2])
            if a is None or b is None:
                self.draft.problem(path, "a VariableConnection needs two Variable elements "
                                   "with simulator and name")
                continue
            src, dst, (sp, dp) = a, b, (1, 2)
            first = ends[0]
            if self._causality(first.get("simulator"), first.get("name")) not in (
                    "output", "calculatedParameter", None):
                src, dst, (sp, dp) = b, a, (2, 1)
            i = self._add({"from": src, "to": dst}, path, f"{path}/Variable[{sp}]",
                          f"{path}/Variable[{dp}]")
            if vc.get("powerBond"):
                bonds.setdefault(vc.get("powerBond"), []).append((i, path))
        self._functions(root, conns)
        self._bonds(bonds)

    def _add(self, conn: dict, path: str, from_path: str, to_path: str) -> int:
        i = len(self.draft.doc["connections"])
        self.draft.doc["connections"].append(conn)
        self.draft.origin(jsonpath("connections", i), path)
        self.draft.origin(jsonpath("connections", i, "from"), from_path)
        self.draft.origin(jsonpath("connections", i, "to"), to_path)
        return i

    def _functions(self, root: ET.Element, conns: ET.Element) -> None:
        signals: dict[str, dict[str, list[tuple[str, str]]]] = {}
        for k, sc in enumerate(conns.findall(self.tag("SignalConnection")), start=1):
            path = f"/OspSystemStructure/Connections/SignalConnection[{k}]"
            sig, var = sc.find(self.tag("Signal")), self._endpoint(sc.find(self.tag("Variable")))
            if sig is None or var is None or not sig.get("function") or not sig.get("name"):
                self.draft.problem(path, "a SignalConnection needs a Signal (function, name) "
                                   "and a Variable (simulator, name)")
                continue
            signals.setdefault(sig.get("function"), {}).setdefault(sig.get("name"), []).append(
                (var, path))
        funcs = self.find(root, "Functions")
        declared = set()
        for k, fn in enumerate(funcs if funcs is not None else (), start=1):
            kind, name = fn.tag.rpartition("}")[2], fn.get("name")
            path = f"/OspSystemStructure/Functions/{kind}[@name={name!r}]"
            declared.add(name)
            if kind == "LinearTransformation":
                self._linear(fn, name, path, signals.get(name, {}))
            elif kind == "Sum":
                self._sum(fn, name, path, signals.get(name, {}))
            else:
                self.draft.problem(path, f"{kind} functions are not supported (only "
                                   "LinearTransformation and Sum)")
        for name in signals:
            if name not in declared:
                _, where = next(iter(signals[name].values()))[0]
                self.draft.problem(f"{where}/Signal/@function", f"unknown function {name!r}",
                                   f"functions: {', '.join(sorted(declared))}" if declared else
                                   "declare it under Functions")

    def _outs(self, name: str, path: str, sigs: dict) -> list[tuple[str, str]]:
        outs = sigs.get("out", [])
        if not outs:
            self.draft.problem(path, f"function {name!r}: no SignalConnection from its 'out'")
        return outs

    def _one_in(self, name: str, signal: str, path: str, sigs: dict) -> tuple[str, str] | None:
        ins = sigs.get(signal, [])
        if len(ins) != 1:
            self.draft.problem(path, f"function {name!r}: signal {signal!r} needs exactly one "
                               f"SignalConnection, found {len(ins)}")
            return None
        return ins[0]

    def _linear(self, fn: ET.Element, name: str, path: str, sigs: dict) -> None:
        factor, offset = _number(fn.get("factor", "1")), _number(fn.get("offset", "0"))
        if factor is None or offset is None:
            self.draft.problem(path, "factor and offset must be numbers")
            return
        src = self._one_in(name, "in", path, sigs)
        for dst, dpath in self._outs(name, path, sigs):
            if src is not None:
                conn = {"from": src[0], "to": dst, "gain": factor, "offset": offset}
                if factor != 1.0:
                    conn["check_units"] = False
                self._add(conn, dpath, f"{src[1]}/Variable", f"{dpath}/Variable")

    def _sum(self, fn: ET.Element, name: str, path: str, sigs: dict) -> None:
        count = fn.get("inputCount", "")
        if not count.isdigit() or int(count) < 1:
            self.draft.problem(f"{path}/@inputCount", f"inputCount {count!r} is not a positive "
                               "integer")
            return
        ins = [self._one_in(name, f"in[{i}]", path, sigs) for i in range(int(count))]
        for dst, dpath in self._outs(name, path, sigs):
            if all(ins):
                i = self._add({"from": [s for s, _ in ins], "to": dst}, dpath, path,
                              f"{dpath}/Variable")
                for k, (_, spath) in enumerate(ins):
                    self.draft.origin(jsonpath("connections", i, "from", k), f"{spath}/Variable")

    # -- power bonds
    def _unit(self, ref: str) -> str:
        comp, _, var = ref.partition(".")
        v = self.fmus.get(comp, {}).get(var)
        return (getattr(v, "unit", None) or getattr(getattr(v, "declaredType", None), "unit",
                                                   None) or "") if v is not None else ""

    def _bonds(self, bonds: dict[str, list[tuple[int, str]]]) -> None:
        out = []
        for name, conns in bonds.items():
            if len(conns) != 2:
                where = conns[0][1]
                self.draft.problem(f"{where}/@powerBond", f"power bond {name!r} has "
                                   f"{len(conns)} VariableConnection(s); it needs two (effort "
                                   "one way, flow back)")
                continue
            (i, pi), (j, pj) = conns
            first, second = (self.draft.doc["connections"][k]["from"] for k in (i, j))
            if self._unit(first) in _FLOW_UNITS and self._unit(second) not in _FLOW_UNITS:
                first, second, pi = second, first, pj
            b = len(out)
            out.append({"name": name, "effort": first, "flow": second})
            self.draft.origin(jsonpath("bonds", b), f"{pi}/@powerBond")
        if out:
            self.draft.doc["bonds"] = out


def read_osp(path: str | Path, overrides: Overrides | None = None) -> Draft:
    """The :class:`~cosim.engine.formats.import_common.Draft` of an OspSystemStructure.xml (or its folder);
    ``overrides`` give the stop time (and algorithm) where the file has none."""
    p = Path(path)
    if p.is_dir():
        p = p / CONFIG_NAME
    if not p.is_file():
        raise _fatal(str(path), "$", "file not found",
                     f"give an {CONFIG_NAME} or the folder holding it")
    return _Reader(p).read(overrides if overrides is not None else Overrides())


def load_osp(path: str | Path, overrides: Overrides | None = None, **given) -> System:
    """Read an OspSystemStructure.xml and validate it like a topology.json.

    Parameters
    ----------
    path : str or Path
        The XML file, or the folder holding ``OspSystemStructure.xml``.
    overrides : Overrides, optional
        :class:`~cosim.engine.structure.overrides.Overrides`: ``stop`` (or
        ``duration``) replaces EndTime and is required without one; ``step``
        rescales every simulator's step (ratios kept); ``algorithm`` is
        ``"jacobi"`` (default for ``fixedStep``) or ``"gauss-seidel"``;
        ``energy`` the side file (default ``<stem>.energy.json`` beside the
        XML if it exists); the others as for a topology.json.
    **given
        Fields of :class:`Overrides` by keyword.

    Raises
    ------
    TopologyError
        Every problem, naming the file and the element (XPath-like).
    """
    ov = Overrides.of(overrides, **given)
    return resolve(read_osp(path, ov), ov)
