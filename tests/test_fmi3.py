"""FMI 3.0 co-simulation FMUs under ``cosim run`` and ``cosim inspect``, alone and next to FMI 2.0 ones.

The FMI 3.0 FMU is ``tests/foreign/fmi3/lag3.c`` (a first-order lag with Float64, Float32, Int32,
Int64, Boolean, String and array variables), compiled with ``cc`` against fmpy's FMI 3.0 headers;
the FMI 2.0 FMUs are the hand-written C FMUs of ``tests/cfmu``. Checks:

* alone, every recorded column equals ``fmpy.simulate_fmu`` bit for bit (a step of 2**-6 s, so
  fmpy's communication points ``(n + 1) h`` and step sizes equal the engine's);
* in a network with FMI 2.0 FMUs (Real, Integer and Boolean links across versions), every value
  equals a hand-coupled loop over fmpy's ``FMU2Slave`` / ``FMU3Slave`` in Gauss-Seidel order, and
  the lag-gain loop follows its closed form to 1e-12;
* a stop request (``terminateSimulation``) ends the run normally at the last complete point, as fmpy does;
* bad input (model exchange only, arrays, out-of-range Int64, FMI 1.0) is exit 2 naming the JSON path;
  an FMU error is exit 3 with the FMU's own message and the component's name;
* an FMI 3.0 FMU made with PythonFMU3 (``tests/foreign/fmi3/PyLag3.py``) runs next to FMI 2.0 FMUs.
"""

from __future__ import annotations

import csv
import importlib.util
import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from cosim.cli import main

HERE = Path(__file__).parent
H = 2.0 ** -6            # communication step (s): n h and (n + 1) h - n h are exact


def _load(name: str, path: Path):
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="session")
def fmus(tmp_path_factory) -> dict[str, Path]:
    """Lag3.fmu (FMI 3.0) and the FMI 2.0 C FMUs Decay and Gain."""
    lag3 = _load("lag3_build", HERE / "foreign" / "fmi3" / "build.py")
    if lag3.compiler() is None or shutil.which("gcc") is None:
        pytest.skip("no C compiler (cc and gcc) on PATH to build the test FMUs")
    out = tmp_path_factory.mktemp("fmi3")
    cfmu = _load("cfmu_build_fmi3", HERE / "cfmu" / "build.py")
    made = {n: cfmu.build_fmu(n, out) for n in ("Decay", "Gain")}
    made["Lag3"] = lag3.build_fmu(out)
    made["_builder"] = lag3
    made["_dir"] = out
    return made


def run_cli(capsys, *argv) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def write_topology(folder: Path, doc: dict) -> Path:
    path = folder / "topology.json"
    path.write_text(json.dumps(doc))
    return path


def read_results(folder: Path) -> dict[str, list[float]]:
    with open(folder / "results.csv", newline="") as f:
        rows = list(csv.reader(f))
    return {name: [float(r[j]) for r in rows[1:]] for j, name in enumerate(rows[0])}


LAG_PARAMS = {"x0": 1.5, "T": 0.3, "k": 2.0, "threshold": 0.7, "offset": 5_000_000_000,
              "label": "probe"}
RECORDED = ("x", "y32", "steps", "total", "above")


# --------------------------------------------------------------------------- alone
@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_fmi3_fmu_alone_equals_fmpy_bit_for_bit(fmus, tmp_path, capsys, algorithm):
    """Float64, Float32 (as float), Int32, Int64 beyond 2**32 and Boolean outputs equal fmpy's."""
    import fmpy
    doc = {"name": "lag3", "components": {"lag": {"fmu": str(fmus["Lag3"]), "parameters": LAG_PARAMS}},
           "experiment": {"start": 0.0, "stop": 2.0, "step": H, "algorithm": algorithm},
           "outputs": {"variables": [f"lag.{v}" for v in RECORDED]}}
    code, _, err = run_cli(capsys, "run", write_topology(tmp_path, doc), "-o", tmp_path / "out")
    assert code == 0, err
    got = read_results(tmp_path / "out")
    ref = fmpy.simulate_fmu(str(fmus["Lag3"]), start_time=0.0, stop_time=2.0, output_interval=H,
                            start_values=LAG_PARAMS, output=list(RECORDED))
    assert len(got["time"]) == len(ref) == 129
    assert got["time"] == [float(t) for t in ref["time"]]
    for v in RECORDED:
        assert got[f"lag.{v}"] == [float(x) for x in ref[v]], v
    assert got["lag.total"][-1] == 5_000_000_128 and 0 < sum(got["lag.above"]) < 129
    assert got["lag.y32"] != got["lag.x"]          # Float32 really is single precision


def test_fmi3_start_values_of_every_type_reach_the_fmu(fmus):
    """String, Boolean, Int64 and Float64 start values by name, read back through the slave."""
    from cosim.engine.fmi.importer import open_slave
    s = open_slave("lag", fmus["Lag3"])
    try:
        s.instantiate(logging_on=True)
        s.setup_experiment(0.0, 1.0)
        s.set_start_values({"label": "hello", "stop_discard": True, "offset": -7, "T": 2})
        s.enter_initialization()
        s.exit_initialization()
        assert (s.get_value("label"), s.get_value("stop_discard"), s.get_value("offset"),
                s.get_value("T"), s.get_value("x")) == ("hello", True, -7, 2.0, 0.0)
        assert {n: s.variables[n].type for n in ("x", "y32", "steps", "total", "above", "label", "vec")} \
            == {"x": "Real", "y32": "Real", "steps": "Integer", "total": "Integer",
                "above": "Boolean", "label": "String", "vec": "Float64 array"}
        assert s.feedthrough["x"] == frozenset() and s.can_get_set_state
        state = s.get_state()
        s.do_step(0.0, 0.5)
        s.set_state(state)
        assert s.get_value("steps") == 0
        s.free_state(state)
    finally:
        s.terminate()
        s.free()


# --------------------------------------------------------------------------- network
def _hand_coupled(fmus, n_steps: int, lag_a: dict, lag_b: dict, gain: dict, decay: dict):
    """The network of ``test_network_...`` stepped by hand with fmpy, in Gauss-Seidel order
    (decay, lag_a, gain, lag_b: state-like components first, then the feed-through gain)."""
    import fmpy
    from fmpy.fmi2 import FMU2Slave
    from fmpy.fmi3 import FMU3Slave
    slaves, mds = {}, {}
    for name, kind in (("decay", "Decay"), ("gain", "Gain"), ("lag_a", "Lag3"), ("lag_b", "Lag3")):
        md = fmpy.read_model_description(str(fmus[kind]))
        cls = FMU3Slave if kind == "Lag3" else FMU2Slave
        s = cls(guid=md.guid, unzipDirectory=fmpy.extract(str(fmus[kind])),
                modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        s.instantiate()
        slaves[name], mds[name] = s, {v.name: v.valueReference for v in md.modelVariables}
    vr = lambda c, v: [mds[c][v]]   # noqa: E731
    d, g, a, b = (slaves[n] for n in ("decay", "gain", "lag_a", "lag_b"))
    for name, s, params in (("decay", d, decay), ("gain", g, gain)):
        s.setupExperiment(startTime=0.0, stopTime=n_steps * H)
        for k, v in params.items():
            s.setReal(vr(name, k), [v])
        s.enterInitializationMode()
    for name, s, params in (("lag_a", a, lag_a), ("lag_b", b, lag_b)):
        for k, v in params.items():
            s.setFloat64(vr(name, k), [v])
        s.enterInitializationMode(startTime=0.0, stopTime=n_steps * H)
    for s in (d, g, a, b):
        s.exitInitializationMode()

    def publish_inputs_of_lag_b():
        b.setFloat64(vr("lag_b", "u"), d.getReal(vr("decay", "x")))
        b.setInt32(vr("lag_b", "bias"), d.getInteger(vr("decay", "steps")))
        b.setBoolean(vr("lag_b", "hold"), a.getBoolean(vr("lag_a", "above")))

    g.setReal(vr("gain", "u"), a.getFloat64(vr("lag_a", "x")))
    a.setFloat64(vr("lag_a", "u"), g.getReal(vr("gain", "y")))
    publish_inputs_of_lag_b()
    rows = []

    def sample(t):
        rows.append((t, a.getFloat64(vr("lag_a", "x"))[0], g.getReal(vr("gain", "y"))[0],
                     b.getFloat64(vr("lag_b", "x"))[0], b.getInt32(vr("lag_b", "steps"))[0],
                     float(b.getBoolean(vr("lag_b", "hold"))[0])))
    sample(0.0)
    for n in range(n_steps):
        t = n * H
        d.doStep(t, H)
        a.setFloat64(vr("lag_a", "u"), g.getReal(vr("gain", "y")))
        a.doStep(t, H)
        g.setReal(vr("gain", "u"), a.getFloat64(vr("lag_a", "x")))
        g.doStep(t, H)
        publish_inputs_of_lag_b()
        b.doStep(t, H)
        sample((n + 1) * H)
    for s in (d, g, a, b):
        s.terminate()
        s.freeInstance()
    return rows


def test_network_of_fmi2_and_fmi3_fmus_equals_a_hand_coupled_loop(fmus, tmp_path, capsys):
    """FMI 2.0 Real -> FMI 3.0 Float64, FMI 2.0 Integer -> FMI 3.0 Int32, FMI 3.0 Boolean ->
    FMI 3.0 Boolean and a loop FMI 3.0 -> FMI 2.0 -> FMI 3.0. The lag-gain loop
    T x' = k (kg x + c) - x has the exact step x_{n+1} = r x_n + (1 - a) k c,
    a = e^{-h/T}, r = a + (1 - a) k kg, so x_n = x* + (x0 - x*) r^n, x* = k c / (1 - k kg)."""
    T, k, kg, c, x0 = 0.5, 1.0, 0.5, 1.0, 0.0
    lag_a = {"T": T, "k": k, "x0": x0, "threshold": 1.0}
    lag_b = {"T": 0.2, "k": 0.25, "x0": 0.1}
    gain, decay = {"k": kg, "c": c}, {"a": 1.0, "x0": 2.0}
    comps = {"decay": ("Decay", decay), "gain": ("Gain", gain), "lag_a": ("Lag3", lag_a),
             "lag_b": ("Lag3", lag_b)}
    doc = {"name": "mixed",
           "components": {n: {"fmu": str(fmus[kind]), "parameters": p} for n, (kind, p) in comps.items()},
           "connections": [{"from": "lag_a.x", "to": "gain.u"}, {"from": "gain.y", "to": "lag_a.u"},
                           {"from": "decay.x", "to": "lag_b.u"},
                           {"from": "decay.steps", "to": "lag_b.bias"},
                           {"from": "lag_a.above", "to": "lag_b.hold"}],
           "experiment": {"start": 0.0, "stop": 2.0, "step": H},
           "outputs": {"variables": ["lag_a.x", "gain.y", "lag_b.x", "lag_b.steps", "lag_b.hold"]}}
    code, _, err = run_cli(capsys, "run", write_topology(tmp_path, doc), "-o", tmp_path / "out")
    assert code == 0, err
    got = read_results(tmp_path / "out")
    ref = _hand_coupled(fmus, 128, lag_a, lag_b, gain, decay)
    cols = ("time", "lag_a.x", "gain.y", "lag_b.x", "lag_b.steps", "lag_b.hold")
    for j, col in enumerate(cols):
        assert got[col] == [r[j] for r in ref], col
    a = math.exp(-H / T)
    r = a + (1 - a) * k * kg
    xs = k * c / (1 - k * kg)
    closed = [xs + (x0 - xs) * r ** n for n in range(129)]
    assert max(abs(x - y) for x, y in zip(got["lag_a.x"], closed)) < 1e-12
    hold = got["lag_b.hold"]
    assert hold[0] == 0.0 and hold[-1] == 1.0       # lag_a.x crossed 1.0: lag_b froze
    i = hold.index(1.0)
    assert got["lag_b.x"][i:] == [got["lag_b.x"][i]] * (129 - i)


# --------------------------------------------------------------------------- stop requests
def test_stop_request_ends_the_run_normally_where_fmpy_stops(fmus, tmp_path, capsys):
    """terminateSimulation at t = 0.5 s (fmi3OK): exit 0, the last row is t = 0.5 s as in fmpy,
    summary.json says who asked and when."""
    import fmpy
    params = {**LAG_PARAMS, "stop_time": 0.5}
    doc = {"name": "stop", "components": {"lag": {"fmu": str(fmus["Lag3"]), "parameters": params}},
           "experiment": {"start": 0.0, "stop": 2.0, "step": H},
           "outputs": {"interval": 4 * H, "variables": ["lag.x", "lag.steps"]}}
    code, out, err = run_cli(capsys, "run", write_topology(tmp_path, doc), "-o", tmp_path / "out")
    assert code == 0, err
    assert "ended at t = 0.5 s: stop requested by FMU ('lag')" in out
    got = read_results(tmp_path / "out")
    ref = fmpy.simulate_fmu(str(fmus["Lag3"]), stop_time=2.0, output_interval=H, start_values=params,
                            output=["x", "steps"])
    assert got["time"][-1] == ref["time"][-1] == 0.5 and got["lag.steps"][-1] == 32
    assert got["lag.x"][-1] == ref["x"][-1]
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert (summary["status"], summary["t_end"], summary["error"]) == ("ok", 0.5, None)
    assert {k: summary["ended_by"][k] for k in ("reason", "component", "function", "time")} == \
        {"reason": "stop requested by FMU", "component": "lag", "function": "fmi3DoStep", "time": 0.5}


def test_stop_request_with_discard_ends_at_the_last_step_made(fmus, tmp_path, capsys):
    """terminateSimulation with fmi3Discard: the step to 0.5 s is not made, the run ends at 0.5 - h."""
    params = {"x0": 1.0, "stop_time": 0.5, "stop_discard": True}
    doc = {"name": "stop", "components": {"a": {"fmu": str(fmus["Lag3"]), "parameters": params},
                                          "b": {"fmu": str(fmus["Lag3"])}},
           "connections": [{"from": "a.x", "to": "b.u"}],
           "experiment": {"start": 0.0, "stop": 2.0, "step": H, "algorithm": "jacobi"}}
    code, _, err = run_cli(capsys, "run", write_topology(tmp_path, doc), "-o", tmp_path / "out")
    assert code == 0, err
    assert "[fmi3Warning]: stop_time = 0.5 reached" in err
    got = read_results(tmp_path / "out")
    assert got["time"][-1] == 0.5 - H and got["b.steps"][-1] == 31
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert (summary["status"], summary["t_end"], summary["ended_by"]["time"]) == ("ok", 0.5 - H, 0.5 - H)


# --------------------------------------------------------------------------- failures and bad input
def test_fmu_error_is_exit_3_with_the_fmus_message(fmus, tmp_path, capsys):
    doc = {"name": "fail", "components": {"lag": {"fmu": str(fmus["Lag3"]),
                                                  "parameters": {"fail_time": 0.25}}},
           "experiment": {"start": 0.0, "stop": 1.0, "step": H}}
    code, _, err = run_cli(capsys, "run", write_topology(tmp_path, doc), "-o", tmp_path / "out")
    assert code == 3
    assert "component 'lag' [fmi3Error]: fail_time = 0.25 reached at t = 0.25" in err
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["status"] == "failed" and summary["t_end"] == 0.25
    assert (summary["error"]["function"], summary["error"]["status"]) == ("fmi3DoStep", "fmi3Error")
    assert read_results(tmp_path / "out")["time"][-1] == 0.25


def _variant(fmus, name: str, edit) -> Path:
    """Lag3 with its modelDescription.xml edited by ``edit(text) -> text``."""
    b = fmus["_builder"]
    return b.build_fmu(fmus["_dir"] / name, edit(b.model_description()))


FMI1_DESCRIPTION = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="1.0" modelName="Lag3" modelIdentifier="Lag3"
  guid="{6a1c2f3e-0b7d-4c1e-9a53-3f0d5e8b2a71}" numberOfContinuousStates="0" numberOfEventIndicators="0">
  <ModelVariables/>
  <Implementation><CoSimulation_StandAlone><Capabilities/></CoSimulation_StandAlone></Implementation>
</fmiModelDescription>
"""


@pytest.mark.parametrize("case, fragments", [
    ("model_exchange", ["$.components.lag.fmu", "Lag3.fmu is an FMI 3.0 FMU without co-simulation "
                        "(model exchange only)"]),
    ("fmi1", ["$.components.lag.fmu", "is FMI 1.0; cosim runs FMI 2.0 and FMI 3.0"]),
    ("array_link", ["$.connections[0].from", "lag.vec is a Float64 array variable"]),
    ("array_record", ["$.outputs.variables[0]", "lag.vec is a Float64 array variable"]),
    ("int64_range", ["$.components.lag.parameters.offset", "outside the range",
                     "of an FMI Int64"]),
])
def test_bad_fmi3_input_is_exit_2_naming_the_path(fmus, tmp_path, capsys, case, fragments):
    fmu = fmus["Lag3"]
    doc = {"name": "bad", "components": {"lag": {"fmu": str(fmu)}, "other": {"fmu": str(fmu)}},
           "experiment": {"start": 0.0, "stop": 1.0, "step": H}}
    if case == "model_exchange":
        doc["components"]["lag"]["fmu"] = str(_variant(fmus, case, lambda t: t.replace(
            "<CoSimulation ", "<ModelExchange ")))
    elif case == "fmi1":
        doc["components"]["lag"]["fmu"] = str(_variant(fmus, case, lambda t: FMI1_DESCRIPTION))
    elif case == "array_link":
        doc["connections"] = [{"from": "lag.vec", "to": "other.u"}]
    elif case == "array_record":
        doc["outputs"] = {"variables": ["lag.vec"]}
    else:
        doc["components"]["lag"]["parameters"] = {"offset": 2 ** 63}
    code, _, err = run_cli(capsys, "run", write_topology(tmp_path, doc), "-o", tmp_path / "out")
    assert code == 2, err
    for f in fragments:
        assert f in err
    assert "Traceback" not in err and not (tmp_path / "out").exists()


# --------------------------------------------------------------------------- inspect
def test_inspect_shows_fmi3_types_dimensions_and_what_cosim_does(fmus, capsys):
    code, out, _ = run_cli(capsys, "inspect", fmus["Lag3"])
    assert code == 0
    assert "Lag3  (FMI 3.0, cosim tests (hand-written C))" in out
    assert "canGetAndSetFMUState=true" in out and "cosim: runs it as FMI 3.0 co-simulation" in out
    rows = {line.split()[0]: line.split() for line in out.splitlines()[6:] if line.strip()}
    assert rows["vec"][3] == "Float64[2]" and rows["offset"][3] == "Int64"
    assert rows["label"][3:5] == ["String", "lag"] and rows["time"][1] == "independent"
    me = _variant(fmus, "me_inspect", lambda t: t.replace("<CoSimulation ", "<ModelExchange "))
    code, out, _ = run_cli(capsys, "inspect", me)
    assert code == 0 and "cosim: cannot run it: Lag3.fmu is an FMI 3.0 FMU without co-simulation" in out


# --------------------------------------------------------------------------- PythonFMU3
@pytest.fixture(scope="module")
def pylag3(tmp_path_factory) -> Path:
    """PyLag3.fmu, built with PythonFMU3 (skipped when it is not installed)."""
    pytest.importorskip("pythonfmu3")
    out = tmp_path_factory.mktemp("pyfmu3")
    subprocess.run([sys.executable, "-m", "pythonfmu3", "build", "-f",
                    str(HERE / "foreign" / "fmi3" / "PyLag3.py"), "-d", str(out)],
                   check=True, capture_output=True, text=True, timeout=300)
    return out / "PyLag3.fmu"


def test_pythonfmu3_fmu_next_to_fmi2_fmus_in_a_fresh_process(pylag3, fmus, tmp_path):
    """A PythonFMU3 FMU feeding an FMI 2.0 Gain, run by ``python -m cosim run`` in its own
    process: exit 0, PyLag3's columns equal fmpy's alone (it has no input here) and
    gain.y = kg x + c at every row."""
    import fmpy
    doc = {"name": "py3", "components": {"p": {"fmu": str(pylag3), "parameters": {"T": 0.3}},
                                         "gain": {"fmu": str(fmus["Gain"]),
                                                  "parameters": {"k": 0.5, "c": 1.0}}},
           "connections": [{"from": "p.x", "to": "gain.u"}],
           "experiment": {"start": 0.0, "stop": 1.0, "step": H}}
    proc = subprocess.run([sys.executable, "-m", "cosim", "run", str(write_topology(tmp_path, doc)),
                           "-o", str(tmp_path / "out")], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    got = read_results(tmp_path / "out")
    ref = fmpy.simulate_fmu(str(pylag3), stop_time=1.0, output_interval=H, start_values={"T": 0.3})
    for v in ("x", "steps", "above"):
        assert got[f"p.{v}"] == [float(x) for x in ref[v]], v
    assert got["gain.y"] == [0.5 * x + 1.0 for x in got["p.x"]]


# --------------------------------------------------------------------------- export
def test_osp_and_ssp_exports_of_fmi3_components_run_back_identically(fmus, tmp_path, capsys):
    """OSP and SSP write FMI 3.0 parameters as typed Real/Integer values; running the export
    gives the topology's results byte for byte (OSP couples as Jacobi). The network FMU takes
    FMI 2.0 members only: exit 2 naming the component."""
    doc = {"name": "mixed", "components": {"a": {"fmu": str(fmus["Lag3"]),
                                                 "parameters": {"x0": 1.0, "offset": 3}},
                                           "b": {"fmu": str(fmus["Lag3"])}},
           "connections": [{"from": "a.x", "to": "b.u"}],
           "experiment": {"start": 0.0, "stop": 1.0, "step": H, "algorithm": "jacobi"}}
    topo = write_topology(tmp_path, doc)
    assert run_cli(capsys, "run", topo, "-o", tmp_path / "ref")[0] == 0
    want = (tmp_path / "ref" / "results.csv").read_bytes()
    for fmt, target, runnable in (("osp", tmp_path / "osp", tmp_path / "osp" / "OspSystemStructure.xml"),
                                  ("ssp", tmp_path / "net.ssp", tmp_path / "net.ssp")):
        code, _, err = run_cli(capsys, "export", topo, "--format", fmt, "-o", target)
        assert code == 0, err
        code, _, err = run_cli(capsys, "run", runnable, "-o", tmp_path / f"run_{fmt}")
        assert code == 0, err
        assert (tmp_path / f"run_{fmt}" / "results.csv").read_bytes() == want, fmt
    code, _, err = run_cli(capsys, "export", topo, "--format", "fmu", "-o", tmp_path / "net.fmu")
    assert code == 2 and "components.a.fmu: Lag3.fmu is FMI 3.0; the network FMU takes FMI 2.0" in err
