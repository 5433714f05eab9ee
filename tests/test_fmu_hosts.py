"""Our exported systems in a third-party host: ecos (the C++ engine of PyPI ``ecospy``).

ecos is run as a user would, with no option but the path, the step and the stop time:
``ecos simulate --path X.ssp --stepSize H --stopTime T`` (``--noParallel`` and its default
parallel mode), H the step ``cosim export`` declared. Checked:

* it runs to the end, in both modes with the same numbers, and never crashes, even at a step at
  which the network diverges (the FMUs then return fmi2Discard/fmi2Error; docs/fmus.md);
* every parameter of the topology shows its value in ecos's CSV (no ``--parameterSet``);
* the outputs without direct feed-through (positions, states) equal ``cosim run X.ssp
  --algorithm jacobi`` (the exported structure under the same exchange) within the CSV's six
  decimals, and ``cosim run`` of the topology itself (Gauss-Seidel, same step) within 1 % of
  their range in root mean square (the export's step tolerance) and 5 % at every point.
  Outputs with feed-through (forces) are left out of the comparison: ecos records them after it
  has set the next inputs, so they show the values of the next exchange.

Also: each FMU's DefaultExperiment step is accurate for the FMU alone.
"""

from __future__ import annotations

import csv
import importlib.util
import math
import os
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu

import cosim
from cosim.cli import main
from cosim.engine.structure.topology import load_topology

ECOSPY = importlib.util.find_spec("ecospy")   # not imported: its library needs libtbb at import
TBB = Path(sys.prefix) / "lib"
CSV_HALF_DIGIT = 5e-7          # ecos writes six decimals
GS_TOLERANCE = 0.01            # of each output's range, against cosim run (Gauss-Seidel)


@pytest.fixture(scope="module")
def ecos(tmp_path_factory) -> Path:
    """ecospy's ``ecos`` binary, made executable in a private copy (the wheel installs it
    without the executable bit)."""
    if ECOSPY is None:
        pytest.skip("ecos is in the [test] extra (pip install ecospy tbb)")
    shipped = Path(ECOSPY.origin).parent / "binaries" / "ecos"
    if not shipped.is_file() or not (TBB / "libtbb.so.12").is_file():
        pytest.skip("ecospy's ecos binary or tbb's libtbb.so.12 is missing")
    exe = tmp_path_factory.mktemp("ecos") / "ecos"
    shutil.copy(shipped, exe)
    exe.chmod(0o755)
    return exe


def run_ecos(ecos: Path, ssp: Path, step: float, stop: float, *extra: str) -> Path:
    """Run ecos in the archive's folder; its CSV (``<stem>.csv``) moved aside per mode."""
    env = dict(os.environ, LD_LIBRARY_PATH=str(TBB))
    proc = subprocess.run([str(ecos), "simulate", "--path", ssp.name, "--stepSize", repr(step),
                           "--stopTime", repr(stop), *extra], cwd=ssp.parent, env=env,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, (proc.returncode, proc.stdout[-3000:], proc.stderr[-3000:])
    out = ssp.with_name(f"{ssp.stem}{'-'.join(extra)}.ecos.csv")
    ssp.with_suffix(".csv").replace(out)
    return out


def read_ecos(path: Path) -> tuple[np.ndarray, dict[str, list[str]]]:
    """ecos's CSV: times and ``{"comp.var": [text per row]}``."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    head = [h.strip() for h in rows[0]]
    columns = {}
    for j, name in enumerate(head[2:], start=2):
        base = name.rsplit("[", 1)[0].replace("::", ".")
        columns[base] = [r[j].strip() for r in rows[1:]]
    return np.array([float(r[1]) for r in rows[1:]]), columns


def no_feedthrough_outputs(ssp: Path) -> set[str]:
    """``comp.var`` of every output without direct feed-through, from each FMU in the archive."""
    import xml.etree.ElementTree as ET
    names = set()
    with zipfile.ZipFile(ssp) as zf:
        ssd = ET.fromstring(zf.read("SystemStructure.ssd"))
        for comp in ssd.iter("{http://ssp-standard.org/SSP1/SystemStructureDescription}Component"):
            md = ET.fromstring(zipfile.ZipFile(zf.open(comp.get("source"))).read(
                "modelDescription.xml"))
            variables = md.find("ModelVariables").findall("ScalarVariable")
            for unknown in md.find("ModelStructure/Outputs"):
                if not unknown.get("dependencies", "x").strip():
                    names.add(f"{comp.get('name')}.{variables[int(unknown.get('index')) - 1].get('name')}")
    return names


def compare(ours, columns, times, names) -> tuple[float, float, float]:
    """ecos against ``ours`` over ``names`` at the common recorded times: the largest absolute
    difference, the largest per range, the largest root mean square per range."""
    index = {round(t * 1e9): i for i, t in enumerate(times)}
    pairs = [(index[round(t * 1e9)], i) for i, t in enumerate(ours["time"]) if round(t * 1e9) in index]
    assert len(pairs) > 100
    ie, io = np.array([p[0] for p in pairs]), np.array([p[1] for p in pairs])
    worst = [0.0, 0.0, 0.0]
    for name in sorted(names & set(ours.dtype.names)):
        diff = np.array([float(x) for x in columns[name]])[ie] - ours[name][io]
        assert np.isfinite(diff).all(), f"{name}: not finite in ecos's or cosim's results"
        span = float(np.ptp(ours[name][io]))
        found = (float(np.max(np.abs(diff))), float(np.max(np.abs(diff))) / span,
                 float(np.sqrt(np.mean(diff ** 2))) / span)
        print(f"{name}: largest difference {found[0]:.3g} ({found[1]:.2%} of its range; root "
              f"mean square {found[2]:.2%})")
        worst = [max(a, b) for a, b in zip(worst, found)]
    return tuple(worst)


def wall_topology(tmp_path: Path) -> Path:
    """teleop_foam against a stiff Kelvin-Voigt wall (k = 20000 N/m, b = 10 N.s/m)."""
    import json
    doc = cosim.load("teleop_foam")
    doc["name"] = "teleop_wall"
    doc["components"]["foam"]["parameters"] = {"model": "kelvin_voigt", "k": 20000.0, "b": 10.0}
    path = tmp_path / "wall.json"
    path.write_text(json.dumps(doc))
    return path


def declared_step(ssp: Path) -> float:
    import xml.etree.ElementTree as ET
    with zipfile.ZipFile(ssp) as zf:
        text = zf.read("SystemStructure.ssd").decode()
    node = ET.fromstring(text).find(".//{urn:teleop-cosim:ssp-annotations}CommunicationStep")
    assert node is not None and "Jacobi exchange" in node.text, text[-2000:]
    return float(node.get("value"))


@pytest.mark.slow
@pytest.mark.parametrize("which", ["teleop_foam", "wall"])
def test_exported_system_runs_in_ecos_at_the_declared_step_like_cosim_run(
        which, ecos, builtin_dir, tmp_path, capsys):
    topology = "teleop_foam" if which == "teleop_foam" else str(wall_topology(tmp_path))
    ssp, stop = tmp_path / f"{which}.ssp", 2.0
    assert main(["export", topology, "--format", "ssp", "-o", str(ssp), "--stop", "2"]) == 0
    err = capsys.readouterr().err
    step = declared_step(ssp)
    assert f"communication step {step:g} s" in err and step < 1e-3      # 1 ms diverges
    serial = run_ecos(ecos, ssp, step, stop, "--noParallel")
    parallel = run_ecos(ecos, ssp, step, stop)
    times, columns = read_ecos(serial)
    assert read_ecos(parallel)[1] == columns                           # same text, both modes
    assert times[-1] >= stop - 1.5 * step                              # ran to the end
    # every parameter of the topology, as ecos shows it
    system = load_topology(topology, stop=stop)
    for name, comp in system.components.items():
        for var, value in comp.parameters.items():
            shown = columns[f"{name}.{var}"]
            if isinstance(value, str):
                assert set(shown) == {value}, (name, var)
            else:
                assert all(abs(float(x) - value) <= CSV_HALF_DIGIT * max(1.0, abs(value))
                           for x in shown), (name, var, shown[:3])
    states = no_feedthrough_outputs(ssp)
    assert {"joint.q1", "joint.q2", "master.x"} <= states
    jacobi = cosim.run(str(ssp), algorithm="jacobi").results
    gauss = cosim.run(topology, stop=stop, step=step).results
    same_exchange, _, _ = compare(jacobi, columns, times, states)
    _, largest, rms = compare(gauss, columns, times, states)
    assert same_exchange <= CSV_HALF_DIGIT + 1e-12                     # measured: 5.0e-7
    assert rms <= GS_TOLERANCE                                         # the export's tolerance
    assert largest <= 5 * GS_TOLERANCE                                 # measured: 2.1 %


@pytest.fixture(scope="module")
def unsearched(builtin_fmus, tmp_path_factory) -> dict[str, Path]:
    """teleop_foam and the stiff wall exported at their own step (1 ms, --no-step-search), and
    teleop_foam as exported by default (step hints 0.5 ms), for 1 s."""
    folder = tmp_path_factory.mktemp("unsearched")
    old = os.environ.get("COSIM_FMU_DIR")
    os.environ["COSIM_FMU_DIR"] = str(next(iter(builtin_fmus.values())).parent)
    try:
        out = {}
        for name, topology, extra in (("foam", "teleop_foam", ["--no-step-search"]),
                                      ("wall", str(wall_topology(folder)), ["--no-step-search"]),
                                      ("searched", "teleop_foam", [])):
            out[name] = folder / name / f"{name}.ssp"
            out[name].parent.mkdir()
            assert main(["export", topology, "--format", "ssp", "-o", str(out[name]),
                         "--stop", "1", *extra]) == 0
    finally:
        if old is None:
            os.environ.pop("COSIM_FMU_DIR")
        else:
            os.environ["COSIM_FMU_DIR"] = old
    return out


@pytest.mark.slow
@pytest.mark.parametrize("which", ["foam", "wall", "searched"])
@pytest.mark.parametrize("step", [1e-3, 5e-4])
@pytest.mark.parametrize("mode", [(), ("--noParallel",)])
def test_ecos_never_crashes_whatever_the_network_does(which, step, mode, ecos, unsearched):
    """At 1 ms the exported teleop_foam diverges under ecos's exchange at about 0.35 s: the FMUs
    refuse the step and later calls, ecos finishes, exit 0 (also at 0.5 ms, for the stiff wall,
    and for the file exported with its measured step, run at another step)."""
    times, columns = read_ecos(run_ecos(ecos, unsearched[which], step, 1.0, *mode))
    assert times[-1] >= 1.0 - 1.5 * step
    if which == "foam" and step == 1e-3:            # it did diverge: failed FMUs read NaN
        assert any("nan" in x for x in columns["joint.E_num"]), columns["joint.E_num"][-3:]


def _signal(j: int, t: np.ndarray, unit: str) -> np.ndarray:
    amplitude = {"m": 2e-3, "m/s": 2e-2, "N": 1.5}.get(unit, 0.3)
    return amplitude * np.sin(2 * math.pi * (0.7 + 0.3 * j) * t + 0.4 * j)


@pytest.mark.slow
def test_each_fmu_is_accurate_alone_at_its_default_experiment_step(builtin_fmus):
    """DefaultExperiment's step: the FMU alone, fed smooth inputs, within 1 % (root mean
    square, of each output's range) of itself at an eighth of the step (measured at 1 ms: at
    most 0.57 %, the friction compensator's switching force)."""
    for name, fmu in builtin_fmus.items():
        md = read_model_description(str(fmu))
        h = md.defaultExperiment.stepSize
        assert h is not None, name
        h = float(h)
        inputs = [v for v in md.modelVariables if v.causality == "input"]
        # E_num is the integrator's own energy error (it vanishes with the step: no reference)
        outputs = [v.name for v in md.modelVariables if v.causality == "output"
                   and v.name != "E_num"]
        stop = 1.0
        t = np.arange(0.0, stop + h / 16, h / 8)
        signals = np.zeros(len(t), dtype=[("time", float)] + [(v.name, float) for v in inputs])
        signals["time"] = t
        for j, v in enumerate(inputs):
            signals[v.name] = _signal(j, t, v.unit or "")
        # fmpy steps a co-simulation FMU at its output interval
        coarse = simulate_fmu(str(fmu), stop_time=stop, output_interval=h, input=signals,
                              output=outputs)
        fine = simulate_fmu(str(fmu), stop_time=stop, output_interval=h / 8, input=signals,
                            output=outputs)[::8]
        assert len(coarse) == len(fine) and np.allclose(coarse["time"], fine["time"]), name
        for out in outputs:
            span = np.ptp(fine[out])
            if span > 0:
                rms = float(np.sqrt(np.mean((coarse[out] - fine[out]) ** 2))) / span
                assert rms <= 0.01, (name, out, rms)


@pytest.mark.slow
def test_export_declares_the_measured_step_in_the_osp_config_and_refuses_a_bad_tolerance(
        builtin_dir, tmp_path, capsys):
    import xml.etree.ElementTree as ET
    out = tmp_path / "osp"
    assert main(["export", "teleop_foam", "--format", "osp", "-o", str(out), "--stop", "0.5"]) == 0
    err = capsys.readouterr().err
    found = re.search(r"1 ms: error ([0-9.]+)%; 0\.5 ms: error ([0-9.]+)%", err)
    assert found and "fmu error" not in err, err
    coarse, fine = map(float, found.groups())          # halved until within the 1 % tolerance
    assert fine <= 1.0 < coarse, (coarse, fine)
    text = (out / "OspSystemStructure.xml").read_text()
    ns = {"osp": "http://opensimulationplatform.com/MSMI/OSPSystemStructure"}
    root = ET.fromstring(text)
    step = float(root.find("osp:BaseStepSize", ns).text)
    assert step == 5e-4 and f"communication step {step:g} s" in text    # the comment
    assert {float(s.get("stepSize")) for s in root.iter(f"{{{ns['osp']}}}Simulator")} == {step}
    assert main(["export", "teleop_foam", "--format", "osp", "-o", str(tmp_path / "b"),
                 "--step-tolerance", "0"]) == 2
    assert "--step-tolerance 0.0: must be > 0" in capsys.readouterr().err
