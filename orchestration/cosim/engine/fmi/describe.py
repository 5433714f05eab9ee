"""Human-readable description of an FMU's interface (``cosim inspect X.fmu``).

Works for any FMU fmpy reads (FMI 1.0, 2.0, 3.0): it only reads
``modelDescription.xml`` with :func:`fmpy.read_model_description`. An FMI 3.0
array variable's type shows its dimensions (``Float64[2]``, or ``Float64[n]``
for a size held by the structural parameter ``n``); a line ``cosim: ...``
says whether and how ``cosim run`` can use the FMU
(:mod:`cosim.engine.fmi.importer`).
"""

from __future__ import annotations

import os
from typing import Iterable, Sequence

from fmpy import read_model_description

from cosim.engine.fmi.importer import interface_problem, major_version

__all__ = ["describe_fmu", "variable_rows"]

_COLUMNS = ("name", "causality", "variability", "type", "unit", "start", "description")
_ORDER = {"parameter": 0, "calculatedParameter": 1, "input": 2, "output": 3, "local": 4,
          "independent": 5}


def _unit(variable) -> str:
    if variable.unit:
        return variable.unit
    declared = getattr(variable, "declaredType", None)
    return getattr(declared, "unit", None) or ""


def _type(variable) -> str:
    dims = getattr(variable, "dimensions", None) or []
    return variable.type + "".join(
        f"[{d.start if d.start is not None else getattr(d.variable, 'name', '?')}]" for d in dims)


def _usability(md, file_name: str) -> str:
    problem = interface_problem(md, file_name)
    if problem:
        return f"cosim: cannot run it: {problem}"
    if major_version(md) == "3":
        return ("cosim: runs it as FMI 3.0 co-simulation (Float64, Float32 as Real; Int8...UInt64 as "
                "Integer; an array element by element, y[1], ...); Binary and Clock variables "
                "cannot be set, connected or recorded")
    return f"cosim: runs it as FMI {md.fmiVersion} co-simulation"


def variable_rows(path: str | os.PathLike) -> list[tuple[str, ...]]:
    """The FMU's variables as rows of :data:`_COLUMNS` strings.

    Sorted by causality (parameters, inputs, outputs, locals), then by value
    reference.
    """
    md = read_model_description(os.fspath(path))
    variables = sorted(md.modelVariables,
                       key=lambda v: (_ORDER.get(v.causality, 9), v.valueReference))
    return [(v.name, v.causality or "", v.variability or "", _type(v), _unit(v),
             "" if v.start is None else str(v.start), v.description or "") for v in variables]


def _table(header: Sequence[str], rows: Iterable[Sequence[str]]) -> str:
    rows = [tuple(header)] + [tuple(r) for r in rows]
    widths = [max(len(r[i]) for r in rows) for i in range(len(header))]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(r, widths)).rstrip() for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def describe_fmu(path: str | os.PathLike) -> str:
    """A text table of the FMU's variables, with a short header.

    Parameters
    ----------
    path : path-like
        ``.fmu`` file (or extracted FMU folder).

    Returns
    -------
    str
        Model name, FMI version, description and co-simulation capabilities,
        then one line per variable: name, causality, variability, type,
        unit, start value, description.

    Raises
    ------
    FileNotFoundError
        ``path`` does not exist.
    """
    if not os.path.exists(path):
        raise FileNotFoundError(f"FMU {os.fspath(path)!r} not found; build the built-in ones "
                                f"with `cosim build` or give the path to a .fmu file")
    md = read_model_description(os.fspath(path))
    head = [f"{md.modelName}  (FMI {md.fmiVersion}, {md.generationTool or 'unknown tool'})"]
    if md.description:
        head.append(md.description)
    cs = md.coSimulation
    if cs is not None:
        state = "State" if major_version(md) == "3" else "state"   # the file's spelling
        flags = [f"modelIdentifier={cs.modelIdentifier}",
                 f"canGetAndSetFMU{state}={str(bool(cs.canGetAndSetFMUstate)).lower()}",
                 f"canSerializeFMU{state}={str(bool(cs.canSerializeFMUstate)).lower()}",
                 f"needsExecutionTool={str(bool(cs.needsExecutionTool)).lower()}"]
        head.append("co-simulation: " + ", ".join(flags))
    if md.defaultExperiment is not None:
        de = md.defaultExperiment
        head.append(f"default experiment: start={de.startTime} stop={de.stopTime} step={de.stepSize}")
    head.append(_usability(md, os.path.basename(os.fspath(path))))
    return "\n".join(head) + "\n\n" + _table(_COLUMNS, variable_rows(path))
