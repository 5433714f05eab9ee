"""Helpers several test modules share (fixtures are conftest.py's).

* tiny FMUs for the loader: :func:`make_fmu` (a modelDescription.xml only), the variable
  lists :data:`MASS` and :data:`SPRING`, a valid topology of them (:func:`good_doc`) and
  :func:`write`;
* a pythonfmu FMU from a script (:func:`build_script_fmu`), :data:`FAILING`'s source;
* the ``cosim`` command's exit code and stderr (:func:`cosim`);
* our engine against libcosim (:func:`run_cosim`, :func:`run_libcosim`,
  :func:`relative_differences` within :data:`REL_TOL`) on :func:`figure5_contact`.
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys
import uuid
import zipfile
from dataclasses import replace
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from cosim.cli import main
from cosim.engine.execution import RunOptions, simulate
from cosim.engine.structure.system import System
from cosim.engine.structure.topology import load_topology

#: libcosim against ``cosim run`` (Jacobi): relative to each variable's range (test_interop.py).
REL_TOL = 1e-9


def make_fmu(folder: Path, model: str, variables, *, cosim: bool = True, fmi: str = "2.0") -> Path:
    """An .fmu holding only a modelDescription.xml (enough for the loader).

    ``variables``: (name, type, causality, variability, unit, start, extra attributes).
    """
    rows, outputs = [], []
    for i, (name, typ, caus, varia, unit, start, extra) in enumerate(variables, 1):
        attrs = f" unit={quoteattr(unit)}" if unit else ""
        attrs += f" start={quoteattr(str(start))}" if start is not None else ""
        attrs += "".join(f" {k}={quoteattr(str(v))}" for k, v in (extra or {}).items())
        attrs += ' declaredType="ModelType"' if typ == "Enumeration" else ""
        initial = ' initial="exact"' if caus == "parameter" else ""
        rows.append(f'<ScalarVariable name={quoteattr(name)} valueReference="{i}" causality="{caus}" '
                    f'variability="{varia}"{initial}><{typ}{attrs}/></ScalarVariable>')
        if caus == "output":
            outputs.append(f'<Unknown index="{i}"/>')
    kind = "CoSimulation" if cosim else "ModelExchange"
    xml = (f'<?xml version="1.0" encoding="UTF-8"?>\n<fmiModelDescription fmiVersion="{fmi}" '
           f'modelName="{model}" guid="{{{uuid.uuid4()}}}"><{kind} modelIdentifier="{model}"/>'
           '<TypeDefinitions><SimpleType name="ModelType"><Enumeration>'
           '<Item name="free" value="1"/><Item name="kelvin_voigt" value="2"/>'
           '</Enumeration></SimpleType></TypeDefinitions>'
           f'<ModelVariables>{"".join(rows)}</ModelVariables><ModelStructure><Outputs>'
           f'{"".join(outputs)}</Outputs></ModelStructure></fmiModelDescription>')
    path = folder / f"{model}.fmu"
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("modelDescription.xml", xml)
    return path


MASS = [("f", "Real", "input", "continuous", "N", 0.0, None),
        ("x", "Real", "output", "continuous", "m", None, None),
        ("v", "Real", "output", "continuous", "m/s", None, None),
        ("E", "Real", "output", "continuous", "J", None, None),
        ("count", "Integer", "output", "discrete", None, None, None),
        ("a", "Real", "local", "continuous", "m/s2", None, None),
        ("w", "Real", "calculatedParameter", "fixed", "rad/s", None, None),
        ("m", "Real", "parameter", "fixed", "kg", 1.0, {"min": 0}),
        ("c", "Real", "parameter", "tunable", "N.s/m", 0.0, None),
        ("n", "Integer", "parameter", "fixed", None, 1, None),
        ("flag", "Boolean", "parameter", "fixed", None, "false", None),
        ("mode", "String", "parameter", "fixed", None, "a", None),
        ("model", "Enumeration", "parameter", "fixed", None, 1, None)]
SPRING = [("x", "Real", "input", "continuous", "m", 0.0, None),
          ("v", "Real", "input", "continuous", "m/s", 0.0, None),
          ("xmm", "Real", "input", "continuous", "mm", 0.0, None),
          ("n_in", "Integer", "input", "discrete", None, 0, None),
          ("f", "Real", "output", "continuous", "N", None, None),
          ("E", "Real", "output", "continuous", "J", None, None),
          ("k", "Real", "parameter", "fixed", "N/m", 100.0, None)]


def good_doc(fmus) -> dict:
    """A valid mass-spring topology (paths absolute, so the file may live anywhere)."""
    return {
        "name": "mass_spring",
        "experiment": {"start": 0.0, "stop": 1.0, "step": 0.002, "algorithm": "jacobi"},
        "components": {"mass": {"fmu": str(fmus["Mass"]), "step": 0.001,
                                "parameters": {"m": 2, "n": 3, "flag": True, "mode": "b",
                                               "model": "kelvin_voigt", "c": 0.5}},
                       "spring": {"fmu": str(fmus["Spring"]), "parameters": {"k": 400.0}}},
        "connections": [{"from": "mass.x", "to": "spring.x"},
                        {"from": "mass.v", "to": "spring.v"},
                        {"from": ["spring.f", "spring.f"], "to": "mass.f", "gain": -0.5, "offset": 0.1},
                        {"from": "mass.count", "to": "spring.n_in"}],
        "bonds": [{"name": "spring", "effort": "spring.f", "flow": "mass.v"},
                  {"name": "explicit", "effort": "spring.f", "flow": "mass.v",
                   "effort_energy": None, "flow_energy": "mass.E"}],
        "passivity": [{"name": "net", "ports": [{"effort": "spring.f", "flow": "mass.v", "sign": -1}],
                       "e0": "2 * mass.m * (spring.k + 1) ** 0.5"},
                      {"name": "plain", "ports": [{"effort": "spring.f", "flow": "mass.v"}],
                       "e0": "1e-3 * 2"}],
        "outputs": {"interval": 0.004, "variables": ["mass.x", "spring.f"]},
    }


def write(tmp_path: Path, doc: dict | str, name: str = "topo.json") -> Path:
    path = tmp_path / name
    path.write_text(doc if isinstance(doc, str) else json.dumps(doc, indent=2))
    return path


FAILING = '''
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class Failing(Fmi2Slave):
    """x = t (s); fails (an exception: fmi2Error) every step that would end after t_fail (s).

    (Returning False would be fmi2Discard with fmi2Terminated true: a stop request.)
    """

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.x = 0.0
        self.t_fail = 0.05
        self.register_variable(Real("x", causality=Fmi2Causality.output))
        self.register_variable(Real("t_fail", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.tunable))

    def do_step(self, current_time, step_size):
        if current_time + step_size > self.t_fail + 1e-12:
            raise RuntimeError(f"step to {current_time + step_size} s is after t_fail")
        self.x = current_time + step_size
        return True
'''


#: Source of a pythonfmu ``Real`` that declares its unit (for scripts of :func:`build_script_fmu`).
UNIT_REAL = '''
class Unit(Real):
    def __init__(self, name, unit, **kwargs):
        super().__init__(name, **kwargs)
        self.unit = unit

    def to_xml(self):
        node = super().to_xml()
        node.find("Real").set("unit", self.unit)
        return node
'''


def run_cli(capsys, *argv) -> tuple[int, str, str]:
    """``cosim ARGV...`` in this process: the exit code, stdout and stderr."""
    code = main([str(a) for a in argv])
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def read_rows(path: Path) -> tuple[list[str], list[list[str]]]:
    """A CSV file's header and its rows, as text."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], rows[1:]


def build_script_fmu(folder: Path, name: str, source: str) -> Path:
    """``folder/NAME.fmu`` built by pythonfmu from the slave script ``source`` (class ``NAME``)."""
    (folder / f"{name}.py").write_text(source)
    subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f", f"{name}.py", "-d", ".",
                    "--no-external-tool"], cwd=folder, check=True, capture_output=True)
    return folder / f"{name}.fmu"


def cosim(capsys, *argv) -> tuple[int, str]:
    code = main([str(a) for a in argv])
    return code, capsys.readouterr().err


def quiet_libcosim() -> None:
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    log_output_level(CosimLogLevel.ERROR)


def with_offset(system: System, target: str, offset: float) -> System:
    """The system with ``offset`` (m) added on the connection into ``target``."""
    conns = tuple(replace(c, offset=offset) if str(c.target) == target else c
                  for c in system.connections)
    return replace(system, connections=conns)


def run_cosim(system: System, out: Path) -> np.ndarray:
    """Our engine: results.csv rows after t0, time column dropped (columns = outputs.variables).

    Checks the time column is the grid ``k * outputs.interval``, k = 0..N.
    """
    result = simulate(system, RunOptions(out_dir=out, write_summary=False))
    assert result.ok, result.error
    data = np.genfromtxt(result.results_csv, delimiter=",", names=True)
    header = [str(v) for v in system.outputs.variables]
    with open(result.results_csv) as f:
        assert f.readline().strip().split(",") == ["time"] + header
    rows = np.array([list(r) for r in data])
    n = round((system.experiment.stop - system.experiment.start) / system.outputs.interval)
    np.testing.assert_allclose(rows[:, 0], np.arange(n + 1) * system.outputs.interval,
                               rtol=0, atol=1e-12)
    return rows[1:, 1:]                           # drop t0 (libcosim observes after steps)


def run_libcosim(config: Path, system: System) -> np.ndarray:
    """libcosim (``fixedStep``): the recorded variables every ``outputs.interval``.

    ``config`` is an OspSystemStructure.xml or an ``.ssp`` archive.
    """
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimObserver import CosimObserver
    quiet_libcosim()
    if config.suffix == ".ssp":
        execution = CosimExecution.from_ssp_file(str(config))
    else:
        execution = CosimExecution.from_osp_config_file(str(config))
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    refs = []
    for v in system.outputs.variables:
        i = execution.slave_index_from_instance_name(v.component)
        vrs = {x.name.decode(): x.reference for x in execution.slave_variables(i)}
        refs.append((i, vrs[v.variable]))
    ex = system.experiment
    every = round(system.outputs.interval / ex.step)
    n_steps = round((ex.stop - ex.start) / ex.step)
    rows = []
    for n in range(1, n_steps + 1):
        assert execution.step(), f"libcosim step {n} failed"
        if n % every == 0:
            rows.append([observer.last_real_values(i, [vr])[0] for i, vr in refs])
    execution.stop()
    return np.array(rows)


def relative_differences(a: np.ndarray, b: np.ndarray, system: System) -> dict[str, float]:
    """``max|a-b| / max|b|`` per recorded variable."""
    scale = np.maximum(np.abs(b).max(axis=0), 1e-300)
    return {str(v): float(d) for v, d in zip(system.outputs.variables,
                                             np.abs(a - b).max(axis=0) / scale)}


def figure5_contact() -> System:
    """figure5, 0.5 s, Jacobi; foam.x = q2 + 8 mm (a LinearTransformation) so the
    joint reaches the foam (wall at 10 mm) within the short run."""
    system = load_topology("figure5", stop=0.5, algorithm="jacobi")
    return with_offset(system, "foam.x", 0.008)
