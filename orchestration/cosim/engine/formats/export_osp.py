"""Export a :class:`~cosim.engine.structure.system.System` as an OSP-IS ``OspSystemStructure.xml``.

The file runs in libcosim (``cosim-cli``, ``libcosimpy``) with its
``fixedStep`` algorithm; the schema is the OSP system-structure schema 0.1
embedded in libcosim (``http://opensimulationplatform.com/MSMI/OSPSystemStructure``).

Mapping (topology.json -> OSP)
------------------------------
* component -> ``<Simulator name source stepSize>``; ``source`` is the FMU
  copied next to the XML (relative file name) or, with ``copy_fmus=False``,
  its absolute ``file:`` URI. ``stepSize`` is the component's step (s).
* parameters -> ``<InitialValues>``, typed by the FMU's modelDescription
  (Real, Integer/Enumeration as ``Integer``, Boolean, String).
* ``{"from": "a.y", "to": "b.u"}`` -> ``<VariableConnection>``.
* a list in ``from`` (``u = sum(y_i)``) -> a ``<Sum inputCount=n>`` function
  with signals ``in[i]`` and ``out``.
* ``gain``/``offset`` on a single source (``u = gain*y + offset``) -> a
  ``<LinearTransformation factor offset>`` with signals ``in`` and ``out``.
  OSP cannot chain functions (a ``SignalConnection`` joins a variable and a
  signal, never two signals), so a *summed* connection with a gain or offset
  other than (1, 0) cannot be expressed: :class:`OspExportError`.
* bond -> ``powerBond`` attribute (with ``causality``) on the two
  ``VariableConnection`` elements that carry its effort and its flow, which
  is how libcosim's ECCO algorithm finds power bonds. A bond whose effort or
  flow does not travel over a plain ``VariableConnection`` (through a Sum, or
  not exchanged at all) cannot be a power bond in OSP: it is left out with an
  :class:`OspExportWarning` and an XML comment naming it.

What OSP cannot hold: ``passivity`` entries, bond side energies,
``outputs`` (what to record) and the master algorithm's name are not part of
OspSystemStructure; the algorithm is always ``fixedStep`` (libcosim's
Jacobi-type, multirate master).
"""

from __future__ import annotations

import json
import shutil
import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Mapping

from cosim.engine.errors import ConfigurationError
from cosim.engine.structure.system import Bond, Connection, System, VarRef

__all__ = ["OSP_NAMESPACE", "OspExportError", "OspExportWarning", "BondMapping",
           "EccoConfiguration", "export_osp", "osp_document", "bond_mappings"]

OSP_NAMESPACE = "http://opensimulationplatform.com/MSMI/OSPSystemStructure"
CONFIG_NAME = "OspSystemStructure.xml"


class OspExportError(ConfigurationError):
    """The system uses something OSP's system structure cannot express."""


class OspExportWarning(UserWarning):
    """Something of the system was left out of the OSP export (named in the message)."""


@dataclass(frozen=True)
class BondMapping:
    """Where a bond travels in OSP: the indices of its effort and flow connections.

    ``effort_index`` / ``flow_index`` index ``System.connections``; ``None``
    with ``reason`` when the bond cannot be an OSP power bond.
    """
    bond: Bond
    effort_index: int | None
    flow_index: int | None
    reason: str = ""

    @property
    def ok(self) -> bool:
        """Both signals travel over plain variable connections."""
        return self.effort_index is not None and self.flow_index is not None


@dataclass(frozen=True)
class EccoConfiguration:
    """libcosim's ECCO (energy-conservation-based co-simulation) step control.

    Written as ``<EccoConfiguration>`` with ``<Algorithm>ecco</Algorithm>``;
    ECCO adapts the macro step from the energy residual of the power bonds
    (Sadjina et al. 2017), so the system needs at least one exported power
    bond. Times in s; gains and rates dimensionless; ``absolute_tolerance``
    on the bond power residual (W, as libcosim uses it).
    """
    step_size: float = 1e-3
    minimum_step_size: float = 1e-4
    maximum_step_size: float = 1e-2
    safety_factor: float = 0.8
    minimum_change_rate: float = 0.2
    maximum_change_rate: float = 1.5
    proportional_gain: float = 0.2
    integral_gain: float = 0.15
    relative_tolerance: float = 1e-6
    absolute_tolerance: float = 1e-6

    def __post_init__(self):
        if not 0 < self.minimum_step_size <= self.step_size <= self.maximum_step_size:
            raise OspExportError(
                f"EccoConfiguration: need 0 < minimum_step_size ({self.minimum_step_size}) <= "
                f"step_size ({self.step_size}) <= maximum_step_size ({self.maximum_step_size})")

    def element(self) -> ET.Element:
        """The ``<EccoConfiguration>`` element."""
        el = ET.Element("EccoConfiguration")
        for f in fields(self):
            tag = "".join(w.capitalize() for w in f.name.split("_"))
            ET.SubElement(el, tag).text = _g(getattr(self, f.name))
        return el


# --------------------------------------------------------------------------- helpers
def _g(x: float) -> str:
    """A float written so that it reads back bit-identical (``repr``)."""
    return repr(float(x))


def _is_plain(c: Connection) -> bool:
    return len(c.sources) == 1 and c.gain == 1.0 and c.offset == 0.0


def _carrier(system: System, signal: VarRef, other: str) -> tuple[int | None, str]:
    """Index of the plain connection from ``signal`` into component ``other``."""
    hits = [i for i, c in enumerate(system.connections)
            if signal in c.sources and c.target.component == other]
    plain = [i for i in hits if _is_plain(system.connections[i])]
    if plain:
        return plain[0], ""
    if hits:
        return None, f"{signal} reaches {other} through a Sum or LinearTransformation function"
    return None, f"{signal} is not connected to any input of {other}"


def bond_mappings(system: System) -> list[BondMapping]:
    """For each bond, the connections carrying its effort (to the flow side) and flow back."""
    out = []
    for b in system.bonds:
        e, why_e = _carrier(system, b.effort, b.flow.component)
        f, why_f = _carrier(system, b.flow, b.effort.component)
        out.append(BondMapping(b, e, f, "; ".join(w for w in (why_e, why_f) if w)))
    return out


def _variables(fmu: Path) -> dict:
    """Name -> variable with the engine's type (an FMI 3.0 Float64 is Real, :mod:`cosim.engine.fmi.importer`)."""
    from fmpy import read_model_description
    from cosim.engine.fmi.importer import engine_variables
    return engine_variables(read_model_description(str(fmu)))


def _initial_value(parent: ET.Element, comp: str, name: str, value, variables: dict) -> None:
    var = variables.get(name)
    if var is None:
        raise OspExportError(f"components.{comp}.parameters.{name}: the FMU has no variable "
                             f"{name!r}; check the spelling with 'cosim inspect'")
    kind = {"Enumeration": "Integer"}.get(var.type, var.type)
    if kind == "Real":
        text = _g(value)
    elif kind == "Integer":
        text = str(int(value))
    elif kind == "Boolean":
        text = "true" if (value if isinstance(value, bool) else str(value).lower()
                          in ("1", "true")) else "false"
    else:
        text = str(value)
    iv = ET.SubElement(parent, "InitialValue", variable=name)
    ET.SubElement(iv, kind, value=text)


def _fmu_sources(system: System, out_dir: Path, copy_fmus: bool) -> dict[str, str]:
    """``source`` attribute per component; copies each distinct FMU file once."""
    sources, names = {}, {}
    for name, comp in system.components.items():
        path = Path(comp.fmu)
        if not path.is_file():
            raise OspExportError(f"components.{name}.fmu: file {str(path)!r} does not exist; "
                                 f"build the built-in FMUs with 'cosim build'")
        if not copy_fmus:
            sources[name] = path.resolve().as_uri()
            continue
        key = path.resolve()
        if key not in names:
            fname = path.name
            while fname in names.values():
                fname = f"{Path(fname).stem}_{len(names)}.fmu"
            names[key] = fname
            shutil.copyfile(path, out_dir / fname)
        sources[name] = names[key]
    return sources


# --------------------------------------------------------------------------- document
def _simulators(root: ET.Element, system: System, sources: Mapping[str, str]) -> None:
    sims = ET.SubElement(root, "Simulators")
    for name, comp in system.components.items():
        step = comp.step if comp.step is not None else system.experiment.step
        sim = ET.SubElement(sims, "Simulator", name=name, source=sources[name], stepSize=_g(step))
        if comp.parameters:
            ivs = ET.SubElement(sim, "InitialValues")
            variables = _variables(Path(comp.fmu))
            for var, value in comp.parameters.items():
                _initial_value(ivs, name, var, value, variables)


def _var(parent: ET.Element, ref: VarRef, causality: str | None = None) -> ET.Element:
    attrs = {"simulator": ref.component, "name": ref.variable}
    if causality:
        attrs["causality"] = causality
    return ET.SubElement(parent, "Variable", attrs)


def _signal_in(conns: ET.Element, src: VarRef, function: str, signal: str) -> None:
    sc = ET.SubElement(conns, "SignalConnection")
    _var(sc, src)
    ET.SubElement(sc, "Signal", function=function, name=signal)


def _signal_out(conns: ET.Element, function: str, target: VarRef) -> None:
    sc = ET.SubElement(conns, "SignalConnection")
    ET.SubElement(sc, "Signal", function=function, name="out")
    _var(sc, target)


def _function_name(target: VarRef, prefix: str) -> str:
    return f"{prefix}_{target.component}_{target.variable}"


def _connections(root: ET.Element, system: System) -> None:
    linear, sums = [], []
    bonds = {}
    for m in bond_mappings(system):
        if m.ok:
            bonds[m.effort_index] = m.bond.name
            bonds[m.flow_index] = m.bond.name
    conns = ET.Element("Connections")
    for i, c in enumerate(system.connections):
        where = f"connections[{i}] (to {c.target})"
        if _is_plain(c):
            vc = ET.SubElement(conns, "VariableConnection")
            if i in bonds:
                vc.set("powerBond", bonds[i])
            _var(vc, c.sources[0], "output" if i in bonds else None)
            _var(vc, c.target, "input" if i in bonds else None)
        elif len(c.sources) == 1:
            fn = _function_name(c.target, "lt")
            linear.append((fn, c))
            _signal_in(conns, c.sources[0], fn, "in")
            _signal_out(conns, fn, c.target)
        elif c.gain == 1.0 and c.offset == 0.0:
            fn = _function_name(c.target, "sum")
            sums.append((fn, c))
            for k, src in enumerate(c.sources):
                _signal_in(conns, src, fn, f"in[{k}]")
            _signal_out(conns, fn, c.target)
        else:
            raise OspExportError(
                f"{where}: a sum with gain {c.gain} and offset {c.offset} cannot be expressed in "
                f"OSP (functions cannot feed functions); put the gain into the sources' FMUs or "
                f"use gain 1 and offset 0")
    if linear or sums:
        funcs = ET.SubElement(root, "Functions")      # schema order: LinearTransformation, Sum
        for fn, c in linear:
            ET.SubElement(funcs, "LinearTransformation", name=fn, factor=_g(c.gain),
                          offset=_g(c.offset))
        for fn, c in sums:
            ET.SubElement(funcs, "Sum", name=fn, inputCount=str(len(c.sources)))
    if len(conns):
        root.append(conns)


def _skipped_bonds(root: ET.Element, system: System) -> list[str]:
    skipped = []
    for m in bond_mappings(system):
        if not m.ok:
            skipped.append(f"bond {m.bond.name!r} is not an OSP power bond: {m.reason}")
    for text in skipped:
        root.append(ET.Comment(" " + text.replace("--", "- -") + " "))
    return skipped


def osp_document(system: System, sources: Mapping[str, str],
                 ecco: EccoConfiguration | None = None,
                 step_note: str | None = None) -> tuple[str, list[str]]:
    """The OspSystemStructure.xml text and the list of bonds left out (messages).

    Parameters
    ----------
    system : System
    sources : mapping of str to str
        The ``source`` attribute (file name relative to the XML, or URI) per component.
    ecco : EccoConfiguration, optional
        Use libcosim's ECCO algorithm instead of ``fixedStep``.
    step_note : str, optional
        How the base step was found (:mod:`.export_step`), written as a comment after it.
    """
    ex = system.experiment
    root = ET.Element("OspSystemStructure", xmlns=OSP_NAMESPACE, version="0.1")
    ET.SubElement(root, "StartTime").text = _g(ex.start)
    ET.SubElement(root, "EndTime").text = _g(ex.stop)
    ET.SubElement(root, "BaseStepSize").text = _g(ex.step)
    if step_note:
        root.append(ET.Comment(" " + step_note.replace("--", "- -") + " "))
    ET.SubElement(root, "Algorithm").text = "fixedStep" if ecco is None else "ecco"
    _simulators(root, system, sources)
    _connections(root, system)
    if ecco is not None:
        if not any(m.ok for m in bond_mappings(system)):
            raise OspExportError("ECCO needs at least one power bond, and no bond of the system "
                                 "travels over plain variable connections (see 'bonds')")
        root.append(ecco.element())
    skipped = _skipped_bonds(root, system)
    ET.indent(root, space="  ")
    text = '<?xml version="1.0" encoding="utf-8"?>\n' + ET.tostring(root, encoding="unicode")
    return text + "\n", skipped


def export_osp(system: System, out_dir: str | Path, *, copy_fmus: bool = True,
               ecco: EccoConfiguration | None = None, step_note: str | None = None) -> Path:
    """Write ``out_dir/OspSystemStructure.xml`` (and the FMUs beside it).

    Parameters
    ----------
    system : System
        A resolved system (:func:`cosim.engine.structure.topology.load_topology`).
    out_dir : str or Path
        Folder to write (created).
    copy_fmus : bool
        Copy each FMU next to the XML and reference it by file name (a
        self-contained, relocatable folder); ``False`` references the FMUs
        where they are by absolute ``file:`` URI.
    ecco : EccoConfiguration, optional
        Write ``<Algorithm>ecco</Algorithm>`` and this step control instead
        of libcosim's ``fixedStep`` master.
    step_note : str, optional
        How the base step was found, written as a comment after ``BaseStepSize``.

    Returns
    -------
    Path
        The written ``OspSystemStructure.xml``; beside it
        ``OspSystemStructure.energy.json`` holds the bonds, passivity checks and
        outputs (what OSP cannot say), which ``cosim run DIR`` reads back.

    Raises
    ------
    OspExportError
        A missing FMU or parameter variable, or a summed connection with a
        gain/offset (not expressible in OSP).

    Warns
    -----
    OspExportWarning
        For each bond that cannot be an OSP power bond (see module docstring).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    sources = _fmu_sources(system, out, copy_fmus)
    text, skipped = osp_document(system, sources, ecco, step_note)
    for msg in skipped:
        warnings.warn(OspExportWarning(msg), stacklevel=2)
    path = out / CONFIG_NAME
    path.write_text(text, encoding="utf-8")
    from cosim.engine.formats.export_ssp import energy_document
    energy = energy_document(system)
    if energy:       # what OSP cannot say; `cosim run DIR` reads it back (cosim.engine.formats.import_common)
        side = out / (Path(CONFIG_NAME).stem + ".energy.json")
        side.write_text(json.dumps(energy, indent=2) + "\n", encoding="utf-8")
    return path
