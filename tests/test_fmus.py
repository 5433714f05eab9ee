"""Integration tests of the six built-in FMUs.

The FMUs are built once per session (``builtin_fmus`` fixture, conftest.py)
and driven through fmpy's ``FMU2Slave`` (in this process), ``simulate_fmu``
(in a fresh venv holding only numpy and fmpy) and libcosim (libcosimpy).
Tolerances are stated where a comparison is not exact (==).
"""

from __future__ import annotations

import ctypes
import json
import math
import os
import random
import subprocess
import sys
import textwrap
import threading
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
import fmpy
from fmpy.validation import validate_fmu

from cosim.teleop import builtin
from cosim.engine.fmi.describe import describe_fmu
from teleop_models.compensator import FrictionCompensator, LinearCompensatorParams
from teleop_models.controller import TeleopController
from teleop_models.environment import Environment
from teleop_models.manipulator import Manipulator
from teleop_models.operator import Operator
from teleop_models.tendon_joint import TendonJoint

pytestmark = pytest.mark.fmu

LIBRARY = {"FrictionCompensator": FrictionCompensator, "TendonJoint": TendonJoint,
           "TeleopController": TeleopController, "Environment": Environment,
           "Manipulator": Manipulator, "Operator": Operator}

#: The FMU contract (docs/fmu-reference.md): inputs, outputs, parameter defaults (names never renamed).
CONTRACT = {
    "FrictionCompensator": (("q",), ("f_comp", "E"),
                            {"k_c1": 10000.0, "delta_c1": 1e-4, "k_c2": 1000.0, "delta_c2": 8e-4,
                             "k_c3": 0.0, "delta_c3": 0.0, "k_c4": 0.0, "delta_c4": 0.0}),
    "TendonJoint": (("f_a", "f_e"),
                    ("q1", "v1", "q2", "v2", "f_t", "E_a", "E_e", "E_stored", "E_diss"),
                    {"m1": 0.1, "m2": 0.3, "c1": 0.5, "c2": 0.5, "k_t": 10000.0,
                     "f_c1": 0.55, "f_c2": 0.45}),
    "TeleopController": (("x_m", "v_m", "x_s", "v_s"), ("f_m", "f_s"), {"K": 10000.0, "B": 0.0}),
    "Environment": (("x", "v"), ("f_e", "E"),
                    {"model": "hunt_crossley", "x_wall": 0.01, "k": 1000.0, "b": 50.0, "n": 1.5}),
    "Manipulator": (("f",), ("x", "v", "E"), {"m": 0.1, "c": 0.2, "f_c": 0.02}),
    "Operator": (("x", "v"), ("f_u", "x_ref", "v_ref"),
                 {"k_h": 3000.0, "b_h": 30.0, "trajectory": "probe", "depth": 0.036, "period": 4.0}),
}


# ---------------------------------------------------------------------------
# helpers: an FMU2Slave with a capturing logger
# ---------------------------------------------------------------------------
class Instance:
    """One FMU instance driven by name through fmpy's FMU2Slave, its log captured."""

    _extracted: dict[Path, tuple] = {}

    def __init__(self, path: Path, name: str = "inst", params: dict | None = None,
                 start: float = 0.0, init: bool = True) -> None:
        if path not in self._extracted:
            self._extracted[path] = (read_model_description(str(path)), extract(str(path)))
        md, unzipdir = self._extracted[path]
        self.md = md
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.types = {v.name: v.type for v in md.modelVariables}
        self.log: list[tuple[int, str]] = []
        self._cb = self._callbacks()
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipdir,
                             modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        self.fmu.instantiate(callbacks=self._cb, loggingOn=True)
        self.fmu.setupExperiment(startTime=start)
        self.fmu.enterInitializationMode()
        for key, value in (params or {}).items():
            self.set(key, value)
        if init:
            self.fmu.exitInitializationMode()

    def _callbacks(self) -> fmi2CallbackFunctions:
        from fmpy.logging import addLoggerProxy

        def logger(env, instance, status, category, message):
            self.log.append((status, message.decode()))

        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(logger)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(fmpy.calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(fmpy.free)
        addLoggerProxy(ctypes.byref(cb))
        return cb

    def set(self, name: str, value) -> None:
        if self.types[name] == "String":
            self.fmu.setString([self.vr[name]], [value])
        else:
            self.fmu.setReal([self.vr[name]], [float(value)])

    def get(self, *names: str) -> list[float]:
        return self.fmu.getReal([self.vr[n] for n in names])

    def free(self) -> None:
        self.fmu.terminate()
        self.fmu.freeInstance()


def drive(inst: Instance, model, inputs: list[dict[str, float]], h: float, t0: float = 0.0):
    """Step an FMU instance and a library model with the same inputs; return both output traces."""
    outs = model.output_names
    fmu_trace, lib_trace = [], []
    for k, u in enumerate(inputs):
        for name, value in u.items():
            inst.set(name, value)
            model.set_input(name, value)
        fmu_trace.append(inst.get(*outs))
        lib_trace.append([float(getattr(model, n)) for n in outs])
        inst.fmu.doStep(currentCommunicationPoint=t0 + k * h, communicationStepSize=h)
        model.step(h)
    fmu_trace.append(inst.get(*outs))
    lib_trace.append([float(getattr(model, n)) for n in outs])
    return fmu_trace, lib_trace


def random_inputs(model_cls, n: int, seed: int, scale: dict[str, float]) -> list[dict[str, float]]:
    rng = random.Random(seed)
    return [{name: rng.uniform(-1.0, 1.0) * scale.get(name, 1.0) for name in model_cls.input_names}
            for _ in range(n)]


SCALES = {"FrictionCompensator": {"q": 2e-3}, "TendonJoint": {"f_a": 3.0, "f_e": 1.0},
          "TeleopController": {"x_m": 0.01, "v_m": 0.1, "x_s": 0.01, "v_s": 0.1},
          "Environment": {"x": 0.04, "v": 0.1}, "Manipulator": {"f": 1.0},
          "Operator": {"x": 0.02, "v": 0.05}}


# ---------------------------------------------------------------------------
# build, cache, contract, validation, inspect
# ---------------------------------------------------------------------------
def test_all_six_validate_with_zero_problems(builtin_fmus):
    assert set(builtin_fmus) == set(builtin.BUILTIN_FMUS)
    for name, path in builtin_fmus.items():
        assert path.name == f"{name}.fmu"
        assert validate_fmu(str(path)) == [], name


def test_model_descriptions_follow_the_design_contract(builtin_fmus):
    for name, (inputs, outputs, defaults) in CONTRACT.items():
        md = read_model_description(str(builtin_fmus[name]))
        by_name = {v.name: v for v in md.modelVariables}
        assert md.coSimulation.modelIdentifier == name
        assert md.coSimulation.canGetAndSetFMUstate and not md.coSimulation.needsExecutionTool
        for port in inputs:
            assert by_name[port].causality == "input", (name, port)
        for port in outputs:
            assert by_name[port].causality == "output", (name, port)
        for port in inputs + outputs:
            assert by_name[port].unit, f"{name}.{port} declares no unit"
        for param, default in defaults.items():
            v = by_name[param]
            assert v.causality == "parameter", (name, param)
            start = v.start if v.type == "String" else float(v.start)
            assert start == default, (name, param, v.start)


def test_describe_fmu_lists_causality_units_and_starts(builtin_fmus):
    text = describe_fmu(builtin_fmus["TendonJoint"])
    lines = {line.split()[0]: line.split() for line in text.splitlines()[4:] if line.strip()}
    assert lines["f_a"][:5] == ["f_a", "input", "continuous", "Real", "N"]
    assert lines["E_diss"][:5] == ["E_diss", "output", "continuous", "Real", "J"]
    assert lines["m2"][:6] == ["m2", "parameter", "fixed", "Real", "kg", "0.3"]
    env = describe_fmu(builtin_fmus["Environment"])
    assert any(line.split()[:5] == ["model", "parameter", "fixed", "String", "hunt_crossley"]
               for line in env.splitlines())
    with pytest.raises(FileNotFoundError, match="cosim build"):
        describe_fmu(builtin_fmus["Environment"].with_name("Nope.fmu"))


def test_cache_rebuilds_only_missing_or_stale(builtin_fmus, tmp_path, monkeypatch):
    monkeypatch.setenv("COSIM_FMU_DIR", str(tmp_path / "cache"))
    assert builtin.default_build_dir() == tmp_path / "cache"
    path = builtin.fmu_path("Environment")                      # missing: built
    assert path == tmp_path / "cache" / "Environment.fmu" and validate_fmu(str(path)) == []
    stamp = path.stat().st_mtime_ns
    assert builtin.fmu_path("Environment") == path and path.stat().st_mtime_ns == stamp  # fresh: kept
    with zipfile.ZipFile(path) as zf:                            # stale: hash differs
        entries = {i: zf.read(i) for i in zf.namelist()}
    entries["resources/cosim_build.json"] = json.dumps({"source_hash": "0" * 64}).encode()
    with zipfile.ZipFile(path, "w") as zf:
        for entry, data in entries.items():
            zf.writestr(entry, data)
    builtin.fmu_path("Environment")
    with zipfile.ZipFile(path) as zf:
        names = zf.namelist()
        assert json.loads(zf.read("resources/cosim_build.json"))["source_hash"] == \
            builtin.source_hash("Environment")
    assert names.count("resources/cosim_build.json") == 1
    with pytest.raises(KeyError, match="did you mean 'Environment'"):
        builtin.fmu_path("Enviroment")


@pytest.mark.slow
def test_concurrent_builds_are_safe(tmp_path):
    errors: list[BaseException] = []

    def build():
        try:
            builtin.fmu_path("TeleopController", tmp_path, force=True)
        except BaseException as exc:  # pragma: no cover - reported below
            errors.append(exc)

    threads = [threading.Thread(target=build) for _ in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    assert validate_fmu(str(tmp_path / "TeleopController.fmu")) == []
    assert sorted(p.name for p in tmp_path.iterdir() if not p.name.startswith(".")) == ["TeleopController.fmu"]


def test_cosim_never_imports_the_models():
    code = ("import sys, cosim.teleop.builtin, cosim.engine.fmi.describe; "
            "cosim.teleop.builtin.source_hash('TendonJoint'); "
            "bad = [m for m in sys.modules if m.split('.')[0] in ('teleop_models', 'teleop_fmus')]; "
            "assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True)


# ---------------------------------------------------------------------------
# a fresh venv with only numpy and fmpy
# ---------------------------------------------------------------------------
FRESH_SCRIPT = textwrap.dedent("""
    import importlib.util, json, sys
    import numpy as np
    import fmpy
    for pkg in ("teleop_models", "teleop_fmus", "pythonfmu", "cosim"):
        assert importlib.util.find_spec(pkg) is None, pkg + " must not be installed here"
    spec = json.loads(sys.argv[1])
    out = {}
    for name, (path, inputs) in spec.items():
        signal = None
        if inputs:
            t = np.linspace(0.0, 0.2, 21)
            cols = [("time", float)] + [(k, float) for k in inputs]
            signal = np.array([tuple([ti] + [a * np.sin(20.0 * ti) for a in inputs.values()])
                               for ti in t], dtype=cols)
        res = fmpy.simulate_fmu(path, stop_time=0.2, step_size=1e-3, output_interval=1e-3,
                                input=signal)
        out[name] = {k: [float(res[k][-1]), float(np.abs(res[k]).max())] for k in res.dtype.names}
    print(json.dumps(out))
""")

FRESH_INPUTS = {"FrictionCompensator": {"q": 1e-3}, "TendonJoint": {"f_a": 2.0, "f_e": 0.2},
                "TeleopController": {"x_m": 1e-3, "x_s": -1e-3}, "Environment": {"x": 0.03, "v": 0.1},
                "Manipulator": {"f": 0.5}, "Operator": {"x": 1e-3}, "SignalSum": {"u1": 1.0, "u2": 0.5}}


@pytest.fixture(scope="session")
def fresh_python(request, tmp_path_factory) -> Path:
    """Python of a venv holding only numpy and fmpy (made once, kept in pytest's cache)."""
    cache = getattr(request.config, "cache", None)
    root = Path(cache.mkdir("fmu-fresh-venv")) if cache else tmp_path_factory.mktemp("fresh-venv")
    py = root / "venv" / ("Scripts/python.exe" if os.name == "nt" else "bin/python")
    ok = root / "ready"
    if not ok.exists():
        subprocess.run([sys.executable, "-m", "venv", "--clear", str(root / "venv")], check=True)
        subprocess.run([str(py), "-m", "pip", "install", "-q", "numpy", "fmpy"], check=True,
                       timeout=600)
        ok.write_text("numpy fmpy")
    return py


@pytest.mark.slow
def test_each_fmu_simulates_alone_in_a_fresh_venv(builtin_fmus, fresh_python, tmp_path):
    spec = {n: (str(p), FRESH_INPUTS[n]) for n, p in builtin_fmus.items()}
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    proc = subprocess.run([str(fresh_python), "-c", FRESH_SCRIPT, json.dumps(spec)], cwd=tmp_path,
                          capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    fresh = json.loads(proc.stdout.strip().splitlines()[-1])
    # the same runs in this process (teleop_models installed) give the same numbers
    here = json.loads(subprocess.run([sys.executable, "-c", FRESH_SCRIPT.replace(
        "assert importlib.util.find_spec(pkg) is None", "pass  #"), json.dumps(spec)],
        cwd=tmp_path, capture_output=True, text=True, check=True).stdout.strip().splitlines()[-1])
    assert fresh == here
    assert set(fresh) == set(builtin.BUILTIN_FMUS)
    # (last, max |.|) per variable: the runs really did something
    assert fresh["Manipulator"]["x"][1] > 1e-4 and fresh["Environment"]["f_e"][1] > 1.0
    assert fresh["TendonJoint"]["q2"][1] > 1e-4 and fresh["FrictionCompensator"]["f_comp"][1] == \
        pytest.approx(0.9, abs=1e-12)
    assert fresh["Operator"]["x_ref"][0] > 0.0
    assert 19.0 < fresh["TeleopController"]["f_s"][1] <= 20.0   # K (x_m - x_s) <= 1e4 * 2 mm
    assert fresh["SignalSum"]["y"][1] == pytest.approx(1.5, rel=2e-3)   # max |u1 + u2| = 1.5


# ---------------------------------------------------------------------------
# exactness against the library, isolation of instances
# ---------------------------------------------------------------------------
def test_compensator_triangle_wave_reproduces_the_library_loop_exactly(builtin_fmus):
    h, amp, n_quarter = 1e-3, 1e-3, 50                 # 1 mm amplitude, 0.2 s period
    ramp = [amp * i / n_quarter for i in range(n_quarter)]
    cycle = ramp + [amp - r for r in ramp] + [-r for r in ramp] + [-amp + r for r in ramp]
    wave = [{"q": q} for q in cycle * 3] + [{"q": 0.0}]
    inst = Instance(builtin_fmus["FrictionCompensator"], "tri")
    fmu, lib = drive(inst, FrictionCompensator(LinearCompensatorParams()), wave, h)
    inst.free()
    assert fmu == lib                                        # same numbers, bit for bit
    f = np.array(fmu)[:, 0]
    assert np.max(np.abs(f)) == pytest.approx(0.9, abs=1e-12)    # |f_comp| <= f_CC1 + f_CC2
    # energy per cycle (2nd and 3rd) = sum_i f_CCi * 2 (2A - Delta_i) (eq. 12, 16): the loop area
    E = np.array(fmu)[:, 1]
    per_cycle = 0.5 * 2 * (2 * amp - 1e-4) + 0.4 * 2 * (2 * amp - 8e-4)
    n = len(cycle)
    assert E[2 * n] - E[n] == pytest.approx(per_cycle, abs=1e-12)
    assert E[3 * n] - E[2 * n] == pytest.approx(per_cycle, abs=1e-12)


def test_tendon_joint_energy_books_close(builtin_fmus):
    inst = Instance(builtin_fmus["TendonJoint"], "books")
    rng = random.Random(3)
    worst = 0.0
    E_diss_prev = 0.0
    for k in range(800):
        inst.set("f_a", rng.uniform(-3.0, 3.0))
        inst.set("f_e", rng.uniform(0.0, 1.0))
        inst.fmu.doStep(currentCommunicationPoint=k * 5e-4, communicationStepSize=5e-4)
        E_a, E_e, E_stored, E_diss = inst.get("E_a", "E_e", "E_stored", "E_diss")
        worst = max(worst, abs(E_a - E_e - E_stored - E_diss))
        assert E_diss >= E_diss_prev - 1e-15               # dissipation never decreases
        E_diss_prev = E_diss
    q1, = inst.get("q1")
    inst.free()
    assert worst <= 1e-6 and E_diss_prev > 1e-4 and q1 != 0.0


def test_two_instances_of_one_fmu_do_not_interfere(builtin_fmus):
    params = [{"k_c1": 10000.0}, {"k_c1": 5000.0, "delta_c2": 4e-4}]
    waves = [random_inputs(FrictionCompensator, 300, seed, SCALES["FrictionCompensator"])
             for seed in (1, 2)]
    alone = []
    for i in range(2):
        inst = Instance(builtin_fmus["FrictionCompensator"], f"alone{i}", params[i])
        alone.append(drive(inst, FrictionCompensator(LinearCompensatorParams(**params[i])),
                           waves[i], 1e-3)[0])
        inst.free()
    pair = [Instance(builtin_fmus["FrictionCompensator"], f"pair{i}", params[i]) for i in range(2)]
    together = [[], []]
    for k in range(300):                                  # interleaved
        for i in (0, 1):
            pair[i].set("q", waves[i][k]["q"])
            together[i].append(pair[i].get("f_comp", "E"))
            pair[i].fmu.doStep(currentCommunicationPoint=k * 1e-3, communicationStepSize=1e-3)
    for i in (0, 1):
        together[i].append(pair[i].get("f_comp", "E"))
        pair[i].free()
    assert together == alone and alone[0] != alone[1]


def test_all_six_kinds_in_one_process_match_the_library_exactly(builtin_fmus):
    insts = {n: Instance(p, f"six_{n}") for n, p in builtin_fmus.items()
             if n in LIBRARY}                              # the six model FMUs, all alive at once
    h = 5e-4
    waves = {n: random_inputs(LIBRARY[n], 200, i, SCALES[n]) for i, n in enumerate(insts)}
    models = {n: LIBRARY[n]() for n in insts}
    traces = {n: ([], []) for n in insts}
    for k in range(200):                                   # interleave the six kinds step by step
        for n, inst in insts.items():
            fmu, lib = drive_one(inst, models[n], waves[n][k], h, k)
            traces[n][0].append(fmu)
            traces[n][1].append(lib)
    for n, inst in insts.items():
        inst.free()
        assert traces[n][0] == traces[n][1], n


def drive_one(inst: Instance, model, u: dict[str, float], h: float, k: int):
    for name, value in u.items():
        inst.set(name, value)
        model.set_input(name, value)
    inst.fmu.doStep(currentCommunicationPoint=k * h, communicationStepSize=h)
    model.step(h)
    return inst.get(*model.output_names), [float(getattr(model, o)) for o in model.output_names]


# ---------------------------------------------------------------------------
# FMU state, bad parameters, bad inputs
# ---------------------------------------------------------------------------
def test_state_save_restore_is_bit_identical(builtin_fmus):
    for name, path in ((n, p) for n, p in builtin_fmus.items() if n in LIBRARY):
        inst = Instance(path, f"state_{name}")
        outs = LIBRARY[name].output_names
        wave = random_inputs(LIBRARY[name], 60, 7, SCALES[name])

        def run(steps, k0):
            trace = []
            for k in steps:
                for key, value in wave[k].items():
                    inst.set(key, value)
                inst.fmu.doStep(currentCommunicationPoint=(k0 + k) * 1e-3, communicationStepSize=1e-3)
                trace.append(inst.get(*outs))
            return trace

        run(range(0, 20), 0)
        saved = inst.fmu.getFMUstate()
        first = run(range(20, 60), 0)
        inst.fmu.setFMUstate(saved)
        second = run(range(20, 60), 0)
        blob = inst.fmu.serializeFMUstate(saved)
        inst.fmu.setFMUstate(inst.fmu.deSerializeFMUstate(blob))
        third = run(range(20, 60), 0)
        inst.fmu.freeFMUstate(saved)
        inst.free()
        assert first == second == third, name
        assert first[0] != first[-1], name                  # the state really evolved


def test_invalid_parameter_fails_initialisation_naming_it(builtin_fmus):
    # fmi2Error (the FMU logs the reason; no exception reaches pythonfmu), and every later step
    # is refused; the instance is freed as after any error.
    inst = Instance(builtin_fmus["FrictionCompensator"], "badk", {"k_c1": -5.0}, init=False)
    with pytest.raises(FMICallException, match="fmi2ExitInitializationMode failed with status 3"):
        inst.fmu.exitInitializationMode()
    errors = [m for s, m in inst.log if s >= 3]
    assert any("k_c1 = -5.0 must be >= 0" in m for m in errors), inst.log
    with pytest.raises(FMICallException, match="fmi2DoStep failed with status 3"):
        inst.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=1e-3)
    inst.fmu.freeInstance()           # FMI 2.0 after an error: fmi2FreeInstance (or fmi2Reset)
    env = Instance(builtin_fmus["Environment"], "badmodel", {"model": "hunt-crossley"}, init=False)
    with pytest.raises(FMICallException):
        env.fmu.exitInitializationMode()
    assert any("parameter model = 'hunt-crossley'" in m and "did you mean 'hunt_crossley'" in m
               for s, m in env.log if s >= 3), env.log


def test_nan_input_fails_the_step_with_a_message_and_no_nan_output(builtin_fmus):
    inst = Instance(builtin_fmus["TeleopController"], "nan")
    inst.set("x_m", 1e-3)
    before = inst.get("f_m", "f_s")
    good = inst.fmu.getFMUstate()
    inst.set("x_s", float("nan"))
    assert inst.get("f_m", "f_s") == before                 # the NaN never reaches an output
    with pytest.raises(FMICallException, match="discard"):
        inst.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=1e-3)
    assert any("input x_s = nan is not finite" in m for s, m in inst.log if s >= 3), inst.log
    # FMI 2.0 after a failed step: no fmi2SetReal (refused, fmi2Error) until a state is restored
    with pytest.raises(FMICallException, match="fmi2SetReal failed with status 3"):
        inst.set("x_s", 0.0)
    assert any("fmi2SetReal refused" in m for s, m in inst.log if s >= 3), inst.log
    inst.fmu.setFMUstate(good)
    inst.fmu.freeFMUstate(good)
    inst.set("x_s", 0.0)
    inst.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=1e-3)
    assert all(math.isfinite(v) for v in inst.get("f_m", "f_s", "E_m", "E_s"))
    inst.free()


# ---------------------------------------------------------------------------
# a second importer: libcosim (libcosimpy)
# ---------------------------------------------------------------------------
NETWORK_OUTPUTS = {"joint": ("q1", "v1", "q2", "v2", "f_t"), "comp": ("f_comp", "E"),
                   "ctrl": ("f_m", "f_s")}
CONSTANT_INPUTS = {("ctrl", "x_m"): 1.5e-3, ("joint", "f_e"): 0.2}
H, N_STEPS = 1e-4, 3000


def osp_config(fmus: dict[str, Path], folder: Path) -> Path:
    """OspSystemStructure.xml of the compensator + tendon joint + controller network."""
    sims = {"joint": "TendonJoint", "comp": "FrictionCompensator", "ctrl": "TeleopController"}
    simulators = "\n".join(
        f'    <Simulator name="{s}" source="{fmus[f].resolve().as_uri()}" stepSize="{H}">'
        + "".join(f'<InitialValues><InitialValue variable="{v}"><Real value="{x!r}"/></InitialValue>'
                  f'</InitialValues>' for (ss, v), x in CONSTANT_INPUTS.items() if ss == s)
        + "</Simulator>" for s, f in sims.items())
    var = '<VariableConnection><Variable simulator="{0}" name="{1}"/><Variable simulator="{2}" name="{3}"/></VariableConnection>'
    sig_in = '<SignalConnection><Variable simulator="{0}" name="{1}"/><Signal function="f_a" name="{2}"/></SignalConnection>'
    connections = [var.format("joint", "q1", "comp", "q"), var.format("joint", "q1", "ctrl", "x_s"),
                   var.format("joint", "v1", "ctrl", "v_s"),
                   sig_in.format("ctrl", "f_s", "in[0]"), sig_in.format("comp", "f_comp", "in[1]"),
                   '<SignalConnection><Signal function="f_a" name="out"/>'
                   '<Variable simulator="joint" name="f_a"/></SignalConnection>']
    xml = (f'<?xml version="1.0" encoding="utf-8"?>\n<OspSystemStructure '
           f'xmlns="http://opensimulationplatform.com/MSMI/OSPSystemStructure" version="0.1">\n'
           f'  <StartTime>0.0</StartTime>\n  <BaseStepSize>{H}</BaseStepSize>\n'
           f'  <Algorithm>fixedStep</Algorithm>\n  <Simulators>\n{simulators}\n  </Simulators>\n'
           f'  <Functions><Sum name="f_a" inputCount="2"/></Functions>\n'
           f'  <Connections>\n    ' + "\n    ".join(connections) + '\n  </Connections>\n'
           '</OspSystemStructure>\n')
    path = folder / "OspSystemStructure.xml"
    path.write_text(xml)
    return path


def run_libcosim(config: Path) -> dict[str, np.ndarray]:
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimObserver import CosimObserver

    execution = CosimExecution.from_osp_config_file(str(config))
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    index = {s: execution.slave_index_from_instance_name(s) for s in NETWORK_OUTPUTS}
    vrs = {s: {v.name.decode(): v.reference for v in execution.slave_variables(i)}
           for s, i in index.items()}
    rows = []
    for _ in range(N_STEPS):
        assert execution.step(), "libcosim step failed"
        rows.append([x for s, outs in NETWORK_OUTPUTS.items()
                     for x in observer.last_real_values(index[s], [vrs[s][o] for o in outs])])
    execution.stop()
    return np.array(rows)


def run_fmpy_jacobi(fmus: dict[str, Path]) -> np.ndarray:
    """The same network stepped with FMU2Slave in libcosim's fixed-step (Jacobi) order.

    Initialisation: as libcosim, passes of (read outputs, sum, set inputs) in
    initialisation mode until the values are propagated. Each macro step:
    every FMU steps with the inputs set after the previous step; then outputs
    are read and the sum and connections are applied. Time as libcosim keeps
    it: integer nanoseconds, t_k = k h_ns / 1e9 s, and the step handed to
    fmi2DoStep is t_(k+1) - t_k in double (``cosim::to_double_duration``), which
    differs from h by an ulp at some k.
    """
    sims = {"joint": Instance(fmus["TendonJoint"], "j", init=False),
            "comp": Instance(fmus["FrictionCompensator"], "c", init=False),
            "ctrl": Instance(fmus["TeleopController"], "k", init=False)}
    for (s, v), x in CONSTANT_INPUTS.items():
        sims[s].set(v, x)

    def transfer():
        q1, v1 = sims["joint"].get("q1", "v1")
        f_s, = sims["ctrl"].get("f_s")
        f_comp, = sims["comp"].get("f_comp")
        sims["comp"].set("q", q1)
        sims["ctrl"].set("x_s", q1)
        sims["ctrl"].set("v_s", v1)
        sims["joint"].set("f_a", f_s + f_comp)

    for _ in range(4):
        transfer()
    for inst in sims.values():
        inst.fmu.exitInitializationMode()
    h_ns = round(H * 1e9)

    def t(k: int) -> float:
        return (k * h_ns) / 1e9

    rows = []
    for k in range(N_STEPS):
        for inst in sims.values():
            inst.fmu.doStep(currentCommunicationPoint=t(k), communicationStepSize=t(k + 1) - t(k))
        rows.append([x for s, outs in NETWORK_OUTPUTS.items() for x in sims[s].get(*outs)])
        transfer()
    for inst in sims.values():
        inst.free()
    return np.array(rows)


def test_libcosim_and_fmpy_give_the_same_trajectories(builtin_fmus, tmp_path):
    pytest.importorskip("libcosimpy")
    cosim_rows = run_libcosim(osp_config(builtin_fmus, tmp_path))
    fmpy_rows = run_fmpy_jacobi(builtin_fmus)
    assert cosim_rows.shape == fmpy_rows.shape == (N_STEPS, 9)
    # same FMUs, same inputs, same step sizes: the trajectories agree to the bit
    differ = np.argwhere(cosim_rows != fmpy_rows)
    assert differ.size == 0, f"first difference at (step, column) {differ[0]}"
    q1, q2 = fmpy_rows[:, 0], fmpy_rows[:, 2]
    # a meaningful, stable run: the actuator follows x_m = 1.5 mm, the joint moves, nothing diverges
    assert 5e-4 < q1.max() < 5e-3 and q2.max() > 1e-4 and np.abs(fmpy_rows[:, 4]).max() < 100.0
