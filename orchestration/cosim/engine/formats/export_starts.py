"""FMU copies whose start values are a component's parameters, for exported systems.

A host may run an exported SSP or OSP system without applying its parameter bindings (ecos
applies an SSP parameter set only when named on its command line; FMI 2.0 lets any host rely
on the start values). So that every host runs each component with the topology's parameters,
the export writes, per component with parameters (of an FMI 2.0 FMU), a copy of its FMU whose
``modelDescription.xml`` has those values as the parameters' ``start`` (and a GUID of its own,
derived from the original's and the values): one copy per distinct (FMU, parameter values),
shared by the components that have the same. FMUs that read their own start values at
instantiation (the built-in FMUs do) then need no binding at all;
the export's parameter bindings stay, with the same values, for hosts that apply them.
"""

from __future__ import annotations

import json
import re
import uuid
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path
from typing import Any, Mapping

__all__ = ["PARAMETER_SET", "start_value_text", "with_start_values", "copy_name"]

#: The name of every parameter set an export writes (``ecos simulate --parameterSet parameters``).
PARAMETER_SET = "parameters"


def start_value_text(value: Any, tag: str = "Real") -> str:
    """A value as the text of an FMI 2.0 ``tag`` variable's start or an SSP/container
    parameter: a Real as ``repr`` (exact), an Integer or Enumeration as an int, a Boolean
    as ``true``/``false`` (from a bool, or the text ``1``/``true`` in any case), else the text."""
    if tag == "Real":
        return repr(float(value))
    if tag in ("Integer", "Enumeration"):
        return str(int(value))
    if tag == "Boolean":
        on = value if isinstance(value, bool) else str(value).lower() in ("1", "true")
        return "true" if on else "false"
    return str(value)


def copy_name(fmu: Path, component: str) -> str:
    """The archive name of a component's copy: ``<FMU stem>_<component>.fmu``."""
    return f"{fmu.stem}_{re.sub(r'[^A-Za-z0-9_.-]', '_', component)}.fmu"


def _description(text: bytes, values: Mapping[str, Any]) -> bytes | None:
    """The description with ``values`` as start values; None when it is not FMI 2.0 or none of
    ``values`` is one of its parameters (the copy would be the FMU itself)."""
    root = ET.fromstring(text)
    if root.get("fmiVersion") != "2.0":
        return None
    found = 0
    for sv in root.iter("ScalarVariable"):
        name = sv.get("name")
        if name in values and sv.get("causality") == "parameter":
            typed = next(iter(sv), None)
            if typed is not None:
                typed.set("start", start_value_text(values[name], typed.tag))
                found += 1
    if not found:
        return None
    old = root.get("guid", "")
    try:
        space = uuid.UUID(old.strip("{}"))
    except ValueError:
        space = uuid.NAMESPACE_URL
    digest = json.dumps({k: str(v) for k, v in sorted(values.items())})
    root.set("guid", "{" + str(uuid.uuid5(space, digest)) + "}")
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8",
                                                                     xml_declaration=False)


def with_start_values(fmu: Path, values: Mapping[str, Any], out: Path) -> Path | None:
    """Write ``out``: ``fmu`` with ``values`` as its parameters' start values.

    Parameters
    ----------
    fmu : Path
        The FMU archive to copy.
    values : mapping
        Variable name -> value (numbers or strings); only FMI 2.0 ``causality="parameter"``
        variables are changed (the others stay with the export's parameter bindings).

    out : Path
        The copy to write.

    Returns
    -------
    Path or None
        ``out``; None (nothing written) for an FMU that is not FMI 2.0 or has none of
        ``values`` as a parameter.
    """
    with zipfile.ZipFile(fmu) as src:
        description = _description(src.read("modelDescription.xml"), values)
        if description is None:
            return None
        with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as dst:
            for info in src.infolist():
                data = description if info.filename == "modelDescription.xml" else src.read(info)
                dst.writestr(info, data)
    return out
