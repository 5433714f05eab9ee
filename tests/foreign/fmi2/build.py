"""Build the foreign FMI 2.0 test FMUs (``stopper.c``, ``counter.c``, ``ports.c``) into ``.fmu`` archives.

Each model is ``shell.c`` (the FMI 2.0 functions) with the model file
included, compiled with ``cc`` against the FMI 2.0 headers fmpy ships
(``fmpy/c-code``) and zipped with the modelDescription.xml written here.
"""

from __future__ import annotations

import importlib.util
import shutil
from pathlib import Path
from xml.sax.saxutils import quoteattr

__all__ = ["MODELS", "build_fmu", "compiler"]

HERE = Path(__file__).parent
_spec = importlib.util.spec_from_file_location("cfmu_build_shared", HERE.parents[1] / "cfmu" / "build.py")
_cfmu = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_cfmu)       # the modelDescription template and the packaging

_MODE = ('  <TypeDefinitions>\n    <SimpleType name="Mode">\n      <Enumeration>\n'
         '        <Item name="off" value="1"/>\n        <Item name="slow" value="2"/>\n'
         '        <Item name="fast" value="3"/>\n      </Enumeration>\n    </SimpleType>\n'
         '  </TypeDefinitions>\n')

# model -> (source, type definitions, experiment, variables); a variable is
# (name, type, vr, causality, variability, start); outputs declare no input dependencies.
MODELS = {
    "Stopper": ("stopper.c", "", (1.0, 0.01), [
        ("x", "Real", 0, "output", "continuous", None),
        ("a", "Real", 1, "parameter", "fixed", 1.0),
        ("x0", "Real", 2, "parameter", "fixed", 1.0),
        ("t_stop", "Real", 3, "parameter", "fixed", 0.37),
        ("steps", "Integer", 0, "output", "discrete", None),
        ("as_error", "Boolean", 0, "parameter", "fixed", False),
    ]),
    "Counter": ("counter.c", "", (10.0, 0.2), [
        ("x", "Real", 0, "output", "continuous", None),
        ("counter", "Integer", 0, "output", "discrete", None),
        ("limit", "Integer", 1, "parameter", "fixed", 10),
    ]),
    "Ports": ("ports.c", _MODE, (0.5, 0.1), [
        ("r_in", "Real", 0, "input", "continuous", 0.5),
        ("r_out", "Real", 1, "output", "continuous", None),
        ("i_in", "Integer", 0, "input", "discrete", 2),
        ("i_out", "Integer", 1, "output", "discrete", None),
        ("b_in", "Boolean", 0, "input", "discrete", False),
        ("b_out", "Boolean", 1, "output", "discrete", None),
        ("e_in", "Enumeration", 2, "input", "discrete", 1),
        ("e_out", "Enumeration", 3, "output", "discrete", None),
        ("s_in", "String", 0, "input", "discrete", "hello"),
        ("s_out", "String", 1, "output", "discrete", None),
    ]),
}


def _element(typ: str, start) -> str:
    attrs = ' declaredType="Mode"' if typ == "Enumeration" else ""
    if start is not None:
        text = ("true" if start else "false") if typ == "Boolean" else str(start)
        attrs += f" start={quoteattr(text)}"
    return f"<{typ}{attrs}/>"


def model_description(name: str) -> str:
    """modelDescription.xml of model ``name``."""
    _, types, (stop, step), variables = MODELS[name]
    rows, outputs = [], []
    for k, (vname, typ, vr, caus, var, start) in enumerate(variables, 1):
        initial = ' initial="exact"' if caus == "parameter" else ""
        rows.append(f'    <ScalarVariable name="{vname}" valueReference="{vr}" causality="{caus}" '
                    f'variability="{var}"{initial}>\n      {_element(typ, start)}\n'
                    f'    </ScalarVariable>')
        if caus == "output":
            outputs.append(f'      <Unknown index="{k}" dependencies=""/>')
    experiment = f'  <DefaultExperiment startTime="0" stopTime="{stop}" stepSize="{step}"/>\n'
    return _cfmu.description_xml(name, "foreign/" + name, rows, outputs, types + experiment)


def compiler() -> str | None:
    """The C compiler (``cc``) or None."""
    return shutil.which("cc")


def build_fmu(name: str, out_dir) -> Path:
    """Compile model ``name`` and package it as ``out_dir/<name>.fmu``."""
    cc = [compiler() or "cc", "-shared", "-fPIC", "-O2", "-std=c99", "-Wall",
          f"-DMODEL_FILE=\"{MODELS[name][0]}\"", f"-I{HERE}", str(HERE / "shell.c")]
    return _cfmu.package(name, out_dir, cc, model_description(name))
