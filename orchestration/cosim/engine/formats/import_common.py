"""Shared machinery of the SSP and OSP importers: a draft topology, the energy side file.

An importer (:mod:`cosim.engine.formats.import_ssp`, :mod:`cosim.engine.formats.import_osp`) translates a
foreign system description into a :class:`Draft`: a ``topology.json``
document (``doc``, same schema) plus, for every part of it, where it came
from (:class:`Origin`: the file and an XPath-like path to the element or
attribute). :func:`resolve` then runs the *same* validation as a
``topology.json`` (:func:`cosim.engine.structure.topology.load_topology`: JSON Schema, FMU
variables, causalities, types, units, did-you-mean suggestions) and maps
every problem back to the foreign file and element, e.g.::

    sys.ssd: /ssd:SystemStructureDescription/ssd:System/ssd:Connections/ssd:Connection[3]/@endConnector:
        unknown variable 'plant.x3': the FMU Plant.fmu has no variable 'x3' (did you mean plant.x2?)

Energy side file
----------------
SSP and OSP cannot say what cosim's energy accounting needs, so bonds,
passivity checks and recorded outputs come from a JSON file holding the
``bonds``, ``passivity`` and ``outputs`` sections of a topology.json (same
schema, validated by the same code): ``--energy FILE.json``, or
``<name>.energy.json`` beside the ``.ssp`` / ``.ssd`` / ``.xml`` if present
(:func:`energy_path_for`). Its sections replace the draft's own (an OSP
file's power bonds).
"""

from __future__ import annotations

import json
import tempfile
from dataclasses import dataclass, field, replace
from pathlib import Path

from cosim.engine.structure.overrides import Overrides
from cosim.engine.structure.system import System
from cosim.engine.structure.topology import (Problem, TopologyError, did_you_mean, load_topology,
                                             parse_json)

__all__ = ["Origin", "Draft", "ENERGY_SECTIONS", "ENERGY_SUFFIX", "energy_path_for",
           "read_energy_file", "resolve", "jsonpath"]

#: The topology.json sections an energy side file may hold.
ENERGY_SECTIONS: tuple[str, ...] = ("bonds", "passivity", "outputs")
#: Suffix of the automatic side file: ``figure5.ssp`` -> ``figure5.energy.json``.
ENERGY_SUFFIX = ".energy.json"
_ENERGY_EXTRA_KEYS = ("$schema", "description")


@dataclass(frozen=True)
class Origin:
    """Where a part of a draft came from: ``file`` and an XPath-like ``path``."""
    file: str
    path: str


@dataclass
class Draft:
    """A topology.json document translated from a foreign file.

    Attributes
    ----------
    doc : dict
        The topology document (``experiment``, ``components`` with absolute
        FMU paths, ``connections``, optionally ``bonds``).
    file : Path
        The file read (``SystemStructure.ssd`` or ``OspSystemStructure.xml``).
    label : str
        How messages name the input (the ``.ssp`` archive, the folder or the file).
    origins : dict of str to Origin
        JSON path (``$.connections[2].to``) -> origin; a problem is mapped to
        the origin of its path or of the nearest enclosing path.
    problems : list of Problem
        Problems found while reading (before validation); any of them stops
        :func:`resolve` with a :class:`TopologyError`.
    step_from_file : bool
        False when ``experiment.step`` was taken from ``--step`` because the
        file has no step size (the override must then not rescale it again).
    stop_from_file : bool
        False when ``experiment.stop`` was taken from ``--stop`` (or ``--duration``).
    """
    doc: dict
    file: Path
    label: str
    origins: dict[str, Origin] = field(default_factory=dict)
    problems: list[Problem] = field(default_factory=list)
    step_from_file: bool = True
    stop_from_file: bool = True

    def origin(self, json_path: str, xpath: str) -> None:
        """Record that ``json_path`` comes from ``xpath`` of :attr:`file`."""
        self.origins[json_path] = Origin(self.label, xpath)

    def problem(self, xpath: str, message: str, suggestion: str | None = None) -> None:
        """A problem of the foreign file itself (found while reading it)."""
        self.problems.append(Problem(xpath, message, self.label, suggestion))


def given_stop(ov: Overrides, file_start: float) -> float | None:
    """The stop time (s) the overrides give a file without one: ``stop``, else
    ``begin`` (or ``file_start``) + ``duration``; None when they give none (or a
    non-finite one)."""
    import math
    if ov.stop is not None:
        return ov.stop
    begin = ov.begin if ov.begin is not None else file_start
    if ov.duration is None or not all(isinstance(x, (int, float)) and math.isfinite(x)
                                      for x in (begin, ov.duration)):
        return None
    return begin + ov.duration


def jsonpath(*parts: str | int) -> str:
    """``jsonpath("components", "joint", "fmu")`` -> ``$.components.joint.fmu``
    (the notation of :class:`cosim.engine.structure.topology.Problem` paths)."""
    out = "$"
    for part in parts:
        if isinstance(part, int):
            out += f"[{part}]"
        elif part.isidentifier():
            out += f".{part}"
        else:
            out += f"[{json.dumps(part)}]"
    return out


def energy_path_for(path: str | Path) -> Path:
    """The automatic side file of a system file: ``<stem>.energy.json`` beside it.

    ``figure5.ssp`` -> ``figure5.energy.json``; ``OspSystemStructure.xml`` ->
    ``OspSystemStructure.energy.json``; an unzipped SSP folder ``D`` ->
    ``D/SystemStructure.energy.json`` (beside its ``SystemStructure.ssd``).
    """
    p = Path(path)
    if p.is_dir():
        return p / f"SystemStructure{ENERGY_SUFFIX}"
    return p.with_name(p.stem + ENERGY_SUFFIX)


def read_energy_file(path: str | Path) -> dict:
    """The ``bonds`` / ``passivity`` / ``outputs`` sections of an energy side file.

    Raises
    ------
    TopologyError
        Unreadable file, invalid JSON (line and column), not an object, or a
        key other than the three sections (with a did-you-mean).
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise TopologyError([Problem("--energy", f"cannot read the energy file {str(p)[:200]!r}: "
                                     f"{getattr(exc, 'strerror', None) or exc}", None,
                                     "give a JSON file with 'bonds', 'passivity' and "
                                     "'outputs' sections")]) from None
    doc = parse_json(text, str(p))
    if not isinstance(doc, dict):
        raise TopologyError([Problem("$", "an energy file is a JSON object with 'bonds', "
                                     f"'passivity' and 'outputs', got {type(doc).__name__}",
                                     str(p))])
    allowed = (*ENERGY_SECTIONS, *_ENERGY_EXTRA_KEYS)
    bad = [Problem(jsonpath(k), f"unknown key {k!r} in an energy file (it holds only "
                   f"{', '.join(ENERGY_SECTIONS)})", str(p), did_you_mean(k, allowed))
           for k in doc if k not in allowed]
    if bad:
        raise TopologyError(bad)
    return {k: doc[k] for k in ENERGY_SECTIONS if k in doc}


def _parents(path: str):
    """``$.a.b[2].c`` -> ``$.a.b[2].c``, ``$.a.b[2]``, ``$.a.b``, ``$.a``, ``$``."""
    while True:
        yield path
        if path == "$":
            return
        if path.endswith("]"):
            path = path[:path.rindex("[")]
        else:
            path = path[:path.rindex(".")]


def _remap(problem: Problem, draft: Draft, energy_file: str | None) -> Problem:
    if problem.file is None:                      # command line (--set, --step, --stop)
        return problem
    if energy_file and problem.path.startswith(tuple(f"$.{s}" for s in ENERGY_SECTIONS)):
        return replace(problem, file=energy_file)
    for parent in _parents(problem.path):
        origin = draft.origins.get(parent)
        if origin is not None:
            return Problem(origin.path, problem.message, origin.file, problem.suggestion)
    return replace(problem, file=draft.label)


def resolve(draft: Draft, overrides: Overrides | None = None) -> System:
    """Validate a draft like a topology.json and return the :class:`System`.

    Parameters
    ----------
    draft : Draft
    overrides : Overrides, optional
        As for :func:`cosim.engine.structure.topology.load_topology`
        (``--stop``, ``--step``, ``--set``, ...); ``energy`` is the energy side
        file (``--energy``; default :func:`energy_path_for` of the input if
        that file exists). ``step`` rescales every component step (ratios
        kept) unless the file had no step at all; a ``stop`` or ``step`` the
        reader already put in place of a missing one is not applied twice
        (a ``stop`` given with ``duration`` is, so that the two are compared).

    Raises
    ------
    TopologyError
        Every problem, each naming the foreign file and element (or the
        energy file and its JSON path, or the command-line option).
    """
    ov = overrides if overrides is not None else Overrides()
    energy = ov.energy
    if draft.problems:
        raise TopologyError(draft.problems)
    doc = dict(draft.doc)
    energy_file = None
    if energy is not None:
        energy_file = str(energy)
    else:
        auto = energy_path_for(Path(draft.label))
        if auto.is_file():
            energy_file = str(auto)
    if energy_file is not None:
        doc.update(read_energy_file(energy_file))
    with tempfile.TemporaryDirectory(prefix="cosim_import_") as tmp:
        tmp_file = Path(tmp) / "topology.json"
        tmp_file.write_text(json.dumps(doc, indent=1), encoding="utf-8")
        try:
            system = load_topology(tmp_file, replace(
                ov, stop=ov.stop if draft.stop_from_file or ov.duration is not None else None,
                step=ov.step if draft.step_from_file else None))
        except TopologyError as exc:
            raise TopologyError([_remap(p, draft, energy_file) for p in exc.problems]) from None
    return replace(system, source=draft.file)
