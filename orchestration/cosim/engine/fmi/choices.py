"""Allowed values of an FMU's String variables and its optional inputs, as the FMU declares them.

FMI 2.0 has no enumeration of String values, so an FMU states a String
parameter's fixed set of values (e.g. a choice of method) in one of two forms,
both read here from ``modelDescription.xml`` (docs/fmus.md):

* a ``VendorAnnotations`` entry of the tool :data:`TOOL` (machine-readable;
  the first form looked at)::

      <VendorAnnotations>
        <Tool name="cosim">
          <AllowedValues variable="method">
            <Value>euler</Value><Value>heun</Value><Value>rk4</Value>
          </AllowedValues>
        </Tool>
      </VendorAnnotations>

* the variable's ``description`` ending in ``(one of: euler, heun, rk4)``
  (values separated by a comma and a space), which every FMU browser shows.

The topology loader refuses a start value outside the set before any FMU is
instantiated (:mod:`cosim.engine.structure.topology`).

The same tool's ``<OptionalInput variable="c_line"/>`` entries name inputs whose
start value leaves the model as without the port (:func:`optional_inputs`): left
unconnected they change nothing, so ``cosim check`` does not warn of them.
"""

from __future__ import annotations

import re
import zipfile
from functools import lru_cache
from pathlib import Path
from xml.etree import ElementTree

__all__ = ["TOOL", "allowed_values", "optional_inputs", "parse_description"]

#: The ``VendorAnnotations`` tool name whose ``AllowedValues`` entries are read.
TOOL = "cosim"

_ONE_OF = re.compile(r"\(one of: ([^()]+)\)\s*$")


def parse_description(text: str | None) -> tuple[str, ...]:
    """The values of a description ending in ``(one of: a, b, c)``; ``()`` otherwise."""
    match = _ONE_OF.search(text or "")
    if not match:
        return ()
    return tuple(v.strip() for v in match.group(1).split(", ") if v.strip())


def _xml(path: Path) -> bytes:
    if path.is_dir():
        return (path / "modelDescription.xml").read_bytes()
    with zipfile.ZipFile(path) as zf:
        return zf.read("modelDescription.xml")


@lru_cache(maxsize=64)
def _read(path: str, mtime_ns: int, size: int) -> dict[str, tuple[str, ...]]:
    root = ElementTree.fromstring(_xml(Path(path)))
    found: dict[str, tuple[str, ...]] = {}
    for sv in root.iterfind("ModelVariables/ScalarVariable"):
        if sv.find("String") is not None:
            values = parse_description(sv.get("description"))
            if values:
                found[sv.get("name", "")] = values
    for tool in root.iterfind("VendorAnnotations/Tool"):
        if tool.get("name") != TOOL:
            continue
        for entry in tool.iterfind("AllowedValues"):
            values = tuple(v.text or "" for v in entry.iterfind("Value"))
            if entry.get("variable") and values:
                found[entry.get("variable")] = values
    return found


def allowed_values(fmu: str | Path) -> dict[str, tuple[str, ...]]:
    """``{variable name: allowed values}`` of the String variables of an ``.fmu`` (or
    extracted folder) that declare a fixed set; the annotation wins over the description.

    Raises
    ------
    OSError, zipfile.BadZipFile, KeyError, xml.etree.ElementTree.ParseError
        The FMU cannot be read (the caller has usually read it already).
    """
    p = Path(fmu).resolve()
    st = p.stat()
    return dict(_read(str(p), st.st_mtime_ns, st.st_size))


@lru_cache(maxsize=64)
def _read_optional(path: str, mtime_ns: int, size: int) -> frozenset[str]:
    root = ElementTree.fromstring(_xml(Path(path)))
    return frozenset(entry.get("variable", "") for tool in root.iterfind("VendorAnnotations/Tool")
                     if tool.get("name") == TOOL for entry in tool.iterfind("OptionalInput"))


def optional_inputs(fmu: str | Path) -> frozenset[str]:
    """The inputs an ``.fmu`` (or extracted folder) declares optional in its ``cosim``
    annotations: at their start value the model behaves as without the port."""
    path = Path(fmu)
    st = path.stat()
    return _read_optional(str(path.resolve()), st.st_mtime_ns, st.st_size)
