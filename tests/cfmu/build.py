"""Compile the hand-written C FMUs of ``cfmu.c`` into ``.fmu`` archives.

Each model is compiled with gcc against the FMI 2.0 headers fmpy ships
(``fmpy/c-code``) and zipped with a modelDescription.xml written here, with
ModelStructure output dependencies declared (so feed-through is known).
"""

from __future__ import annotations

import subprocess
import uuid
import zipfile
from pathlib import Path
from xml.sax.saxutils import quoteattr

import fmpy

__all__ = ["MODELS", "build_fmu", "description_xml", "package"]

HERE = Path(__file__).parent

# name -> list of (name, type, vr, causality, variability, start, depends-on or None)
# depends-on: for outputs, the names of inputs it depends on ("" = none).
MODELS = {
    "Decay": [
        ("x", "Real", 0, "output", "continuous", None, ""),
        ("u", "Real", 1, "input", "continuous", 0.0, None),
        ("a", "Real", 2, "parameter", "fixed", 1.0, None),
        ("x0", "Real", 3, "parameter", "fixed", 1.0, None),
        ("b", "Real", 4, "parameter", "fixed", 1.0, None),
        ("fail_time", "Real", 5, "parameter", "fixed", -1.0, None),
        ("steps", "Integer", 0, "output", "discrete", None, ""),
        ("offset_steps", "Integer", 1, "parameter", "fixed", 0, None),
        ("frozen", "Boolean", 0, "parameter", "fixed", False, None),
        ("label", "String", 0, "parameter", "fixed", "none", None),
    ],
    "Gain": [
        ("u", "Real", 0, "input", "continuous", 0.0, None),
        ("y", "Real", 1, "output", "continuous", None, "u"),
        ("k", "Real", 2, "parameter", "fixed", 1.0, None),
        ("c", "Real", 3, "parameter", "fixed", 0.0, None),
    ],
    "Force": [
        ("F", "Real", 0, "output", "continuous", None, ""),
        ("v", "Real", 1, "input", "continuous", 0.0, None),
        ("E", "Real", 2, "output", "continuous", None, ""),
        ("F0", "Real", 3, "parameter", "fixed", 1.0, None),
    ],
    "Mass": [
        ("F", "Real", 0, "input", "continuous", 0.0, None),
        ("x", "Real", 1, "output", "continuous", None, ""),
        ("v", "Real", 2, "output", "continuous", None, ""),
        ("E", "Real", 3, "output", "continuous", None, ""),
        ("m", "Real", 4, "parameter", "fixed", 1.0, None),
        ("x0", "Real", 5, "parameter", "fixed", 0.0, None),
        ("v0", "Real", 6, "parameter", "fixed", 0.0, None),
    ],
}


def _start(typ, value):
    if value is None:
        return ""
    if typ == "Boolean":
        return f" start={quoteattr('true' if value else 'false')}"
    return f" start={quoteattr(str(value))}"


def model_description(name: str, declare_dependencies: bool = True) -> str:
    """modelDescription.xml of model ``name``."""
    variables = MODELS[name]
    index = {v[0]: i + 1 for i, v in enumerate(variables)}
    rows, outputs = [], []
    for (vname, typ, vr, caus, var, start, deps) in variables:
        initial = ' initial="exact"' if caus == "parameter" else ""
        rows.append(f'    <ScalarVariable name="{vname}" valueReference="{vr}" causality="{caus}" '
                    f'variability="{var}"{initial}>\n      <{typ}{_start(typ, start)}/>\n'
                    f'    </ScalarVariable>')
        if caus == "output":
            dep = ""
            if declare_dependencies:
                dep = ' dependencies="%s"' % " ".join(str(index[d]) for d in deps.split()) 
            outputs.append(f'      <Unknown index="{index[vname]}"{dep}/>')
    return description_xml(name, name, rows, outputs)


def description_xml(name: str, guid_key: str, rows, outputs, before_variables: str = "") -> str:
    """An FMI 2.0 co-simulation modelDescription.xml of hand-written C model ``name``:
    ``rows`` its ScalarVariable elements, ``outputs`` its ModelStructure Unknowns,
    ``before_variables`` TypeDefinitions / DefaultExperiment text; the guid from ``guid_key``."""
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="{name}" guid="{{{uuid.uuid5(uuid.NAMESPACE_URL, guid_key)}}}"
  generationTool="cosim tests (hand-written C)" variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="{name}" canHandleVariableCommunicationStepSize="true"
    canGetAndSetFMUstate="true" canNotUseMemoryManagementFunctions="true"/>
{before_variables}  <ModelVariables>
{chr(10).join(rows)}
  </ModelVariables>
  <ModelStructure>
    <Outputs>
{chr(10).join(outputs)}
    </Outputs>
  </ModelStructure>
</fmiModelDescription>
"""


def package(name: str, out_dir: Path, cc: list, description: str, fmu_name: str | None = None) -> Path:
    """Compile with ``cc`` (the compiler and its arguments; ``-o`` added) against fmpy's FMI
    headers into ``out_dir/<name>.so`` and zip it with ``description`` as
    ``out_dir/<fmu_name or name>.fmu``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    so = out_dir / f"{name}.so"
    headers = Path(fmpy.__file__).parent / "c-code"
    subprocess.run([*cc, f"-I{headers}", "-o", str(so), "-lm"], check=True, capture_output=True,
                   text=True)
    fmu = out_dir / f"{fmu_name or name}.fmu"
    with zipfile.ZipFile(fmu, "w") as z:
        z.writestr("modelDescription.xml", description)
        z.write(so, f"binaries/linux64/{name}.so")
    return fmu


def build_fmu(name: str, out_dir: Path, declare_dependencies: bool = True) -> Path:
    """Compile model ``name`` and package it as ``out_dir/<name>.fmu``."""
    cc = ["gcc", "-shared", "-fPIC", "-O2", "-std=c99", f"-DMODEL_{name.upper()}", str(HERE / "cfmu.c")]
    suffix = "" if declare_dependencies else "_nodeps"
    return package(name, out_dir, cc, model_description(name, declare_dependencies), name + suffix)
