"""Our FMUs in FMI hosts that are not Python processes (``cosim.teleop.fmu_loader``).

Every built FMU's ``binaries/linux64/<id>.so`` is the loader compiled from
``teleop_fmus/loader/fmu_loader.c``; it starts a Python itself when the host
has none. Checked here with two C programs of our own (``tests/chost``),
compiled with ``cc`` and run in a clean environment (``env -i
PATH=/usr/bin:/bin HOME=<tmp>``), so no Python is loaded and nothing points
at one:

* ``fmi2_host`` (dlopen + the FMI 2.0 calls) runs each of the seven FMUs for
  4 s at 1 ms with time-varying inputs; every output at every step equals
  fmpy's for the same calls bit for bit (compared as IEEE bit patterns,
  max |diff| = 0), and a state saved, serialised, restored and stepped again
  repeats the run exactly. The FMUs' interpreter has no site-packages, so
  numpy cannot be imported there: the runs prove that no FMU imports it (an
  FMU made to import numpy fails to instantiate, naming it);
* runs that skip ``fmi2FreeInstance`` and never call
  ``finalizePythonInterpreter`` exit 0 (pythonfmu 0.7's exit-time double
  release is handled by the loader);
* failures are clean: no Python, a Python too old, a broken bundle each make
  ``fmi2Instantiate`` return NULL with a logged reason naming the fix (never
  an abort);
* ``osp_host`` runs the exported OSP system (and SSP archive) through
  libcosim's C API (``libcosimc`` from the libcosimpy wheel): equal to
  ``cosim run --algorithm jacobi`` within the interoperability tolerance
  (``max_t |y_c - y_cosim| <= 1e-9 max_t |y_cosim|``, see test_interop.py);
* the network FMU (``cosim export --format fmu``, fmpy's container binary
  around our FMUs) runs in ``fmi2_host`` bit for bit as in fmpy.

Skipped where no C compiler exists (the FMUs then keep pythonfmu's binary).
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
import warnings
import zipfile
from pathlib import Path

import numpy as np
import pytest

from cosim.teleop import fmu_loader
from cosim.teleop.builtin import BUILTIN_FMUS, fmu_path
from cosim.engine.execution import RunOptions, simulate
from cosim.engine.structure.topology import load_topology

pytestmark = pytest.mark.fmu
#: Tests of the loader and the C hosts.
needs_cc = pytest.mark.skipif(
    not sys.platform.startswith("linux") or fmu_loader.find_compiler() is None,
    reason="needs Linux and a C compiler (cc, gcc or clang on PATH): without one the FMUs keep "
           "pythonfmu's binary and the C hosts cannot be built")

CHOST = Path(__file__).parent / "chost"
H = 1e-3                 # s, communication step
STEPS = 4000             # 4 s
REL_TOL = 1e-9           # libcosim vs cosim run (test_interop.py)


# --------------------------------------------------------------------------- helpers
@pytest.fixture(scope="module")
def hosts(tmp_path_factory) -> dict[str, Path]:
    """The C programs of tests/chost, compiled with the system compiler."""
    out = tmp_path_factory.mktemp("chost")
    cc = fmu_loader.find_compiler()
    built = {}
    for name, extra in (("fmi2_host", ["-ldl"]), ("osp_host", ["-ldl"]),
                        ("fake_python39", ["-shared", "-fPIC"])):
        target = out / (f"lib{name}.so" if name.startswith("fake") else name)
        proc = subprocess.run([cc, "-O2", "-Wall", "-o", str(target), str(CHOST / f"{name}.c"),
                               *extra], capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr
        built[name] = target
    return built


def clean_env(home: Path, **extra: str) -> dict[str, str]:
    """A clean shell's environment: no PYTHON*, no LD_*, nothing from the test process."""
    return {"PATH": "/usr/bin:/bin", "HOME": str(home), **extra}


def unzip(fmu: Path, where: Path) -> Path:
    where.mkdir(parents=True)
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(where)
    return where


def signal(unit: str | None, j: int, t: float) -> float:
    """Input j at time t (s): a smooth signal of the unit's usual size (deterministic)."""
    amplitude = {"m": 2e-3, "m/s": 2e-2, "N": 1.5}.get(unit or "", 0.3)
    return amplitude * math.sin(2 * math.pi * (0.7 + 0.3 * j) * t + 0.4 * j)


class Case:
    """One FMU run: its description, Real inputs (rows) and Real outputs."""

    def __init__(self, name: str, folder: Path, steps: int = STEPS, params=()):
        from fmpy import read_model_description
        self.name, self.folder, self.steps = name, folder, steps
        self.md = read_model_description(str(folder / "modelDescription.xml"))
        self.id = self.md.coSimulation.modelIdentifier
        real = [v for v in self.md.modelVariables if v.type == "Real"]
        self.inputs = [v for v in real if v.causality == "input"]
        self.outputs = [v for v in real if v.causality == "output"]
        self.params = list(params)
        self.rows = [[signal(v.unit, j, k * H) for j, v in enumerate(self.inputs)]
                     for k in range(steps)]

    def write_spec(self, path: Path) -> Path:
        lines = [f"model {self.id}", f"guid {self.md.guid}", f"step {H.hex()}",
                 f"steps {self.steps}",
                 "inputs " + " ".join(str(v.valueReference) for v in self.inputs),
                 "outputs " + " ".join(str(v.valueReference) for v in self.outputs)]
        lines += [f"param {vr} {value.hex()}" for vr, value in self.params]
        lines += ["row " + " ".join(u.hex() for u in row) for row in self.rows]
        path.write_text("\n".join(lines) + "\n")
        return path

    def run_fmpy(self) -> list[list[str]]:
        """The same calls as fmi2_host, through fmpy in this (Python) process."""
        from fmpy.fmi2 import FMU2Slave
        fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=str(self.folder),
                        modelIdentifier=self.id, instanceName=self.id)
        fmu.instantiate(loggingOn=False)
        fmu.setupExperiment(startTime=0.0)
        if self.params:
            fmu.setReal([vr for vr, _ in self.params], [v for _, v in self.params])
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        outs = [v.valueReference for v in self.outputs]
        ins = [v.valueReference for v in self.inputs]
        rows = [[float(y).hex() for y in fmu.getReal(outs)]]
        for k in range(self.steps):
            if ins:
                fmu.setReal(ins, self.rows[k])
            fmu.doStep(currentCommunicationPoint=k * H, communicationStepSize=H)
            rows.append([float(y).hex() for y in fmu.getReal(outs)])
        fmu.terminate()
        fmu.freeInstance()
        fmu.freeLibrary()
        return rows


def run_host(hosts, folder: Path, spec: Path, env: dict, *args: str):
    return subprocess.run([str(hosts["fmi2_host"]), str(folder), str(spec), *args],
                          capture_output=True, text=True, env=env, timeout=300)


def parse_rows(stdout: str, tag: str = "") -> dict[int, list[str]]:
    """fmi2_host rows {k: [float.hex of each value]} (bit patterns, -0.0 kept)."""
    rows = {}
    for line in stdout.splitlines():
        parts = line.split()
        if tag:
            if parts[:1] != [tag]:
                continue
            parts = parts[1:]
        elif not parts or not parts[0].isdigit():
            continue
        rows[int(parts[0])] = [float.fromhex(x).hex() for x in parts[1:]]
    return rows


@pytest.fixture(scope="module")
def extracted(builtin_fmus, tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("fmus")
    return {name: unzip(path, root / name) for name, path in builtin_fmus.items()}


# --------------------------------------------------------------------------- the binary
@needs_cc
def test_built_fmus_carry_the_loader_and_the_recorded_python(builtin_fmus):
    """binaries/linux64/<id>.so is the loader, pythonfmu's library sits next to it, and
    resources/cosim_python.json names this interpreter's shared libpython."""
    assert set(builtin_fmus) == set(BUILTIN_FMUS)
    for name, path in builtin_fmus.items():
        with zipfile.ZipFile(path) as zf:
            names = set(zf.namelist())
            record = json.loads(zf.read(f"resources/{fmu_loader.PYTHON_RECORD}"))
            stamp = json.loads(zf.read("resources/cosim_build.json"))
            loader = zf.read(f"binaries/linux64/{name}.so")
        assert f"binaries/linux64/{name}.pythonfmu.so" in names
        assert b"cosimFmuLoaderPython" in loader and stamp["loader"] is True
        assert record == fmu_loader.python_runtime()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the loader is built on Linux only")
def test_without_a_compiler_the_fmu_keeps_pythonfmus_binary_with_a_warning(tmp_path, monkeypatch):
    """No C compiler: a LoaderWarning names what is missing; the FMU is pythonfmu's as before."""
    empty = tmp_path / "empty"
    empty.mkdir()
    monkeypatch.setenv("PATH", str(empty))
    monkeypatch.delenv("CC", raising=False)
    with pytest.warns(fmu_loader.LoaderWarning, match="no C compiler found"):
        fmu = fmu_path("SignalSum", tmp_path / "build")
    with zipfile.ZipFile(fmu) as zf:
        names = set(zf.namelist())
        main = zf.read("binaries/linux64/SignalSum.so")
        stamp = json.loads(zf.read("resources/cosim_build.json"))
    assert "binaries/linux64/SignalSum.pythonfmu.so" not in names
    assert b"cosimFmuLoaderPython" not in main and b"finalizePythonInterpreter" in main
    assert stamp["loader"] is False


@needs_cc
def test_in_a_python_host_the_loader_uses_the_running_interpreter(extracted):
    """In this process (Python already running) the loader loads no second libpython."""
    import ctypes
    case = Case("SignalSum", extracted["SignalSum"], steps=3)
    case.run_fmpy()
    lib = ctypes.CDLL(str(case.folder / "binaries/linux64/SignalSum.so"))
    lib.cosimFmuLoaderPython.restype = ctypes.c_char_p
    lib.fmi2GetVersion.restype = ctypes.c_char_p
    # the library was reloaded: a fresh loader has not started anything yet
    assert lib.cosimFmuLoaderPython() == b"" and lib.fmi2GetVersion() == b"2.0"
    from fmpy.fmi2 import FMU2Slave
    fmu = FMU2Slave(guid=case.md.guid, unzipDirectory=str(case.folder),
                    modelIdentifier="SignalSum", instanceName="s")
    fmu.instantiate()
    assert lib.cosimFmuLoaderPython() == b"the Python already running in the host process"
    fmu.terminate()
    fmu.freeInstance()
    fmu.freeLibrary()
    maps = Path("/proc/self/maps").read_text()
    libs = {line.split()[-1] for line in maps.splitlines() if "libpython" in line}
    assert len(libs) <= 1, libs              # none (static python) or the interpreter's own


NO_NUMPY = """
import importlib.abc, sys, xml.etree.ElementTree as ET
class NoNumpy(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("numpy", "scipy"):
            raise ImportError(f"{name} is blocked: FMU code must use the standard library only")
sys.meta_path.insert(0, NoNumpy())
folder = sys.argv[1]
sys.path.insert(0, folder + "/resources")
md = ET.parse(folder + "/modelDescription.xml").getroot()
real = [v for v in md.iter("ScalarVariable") if v.find("Real") is not None]
ins = [int(v.get("valueReference")) for v in real if v.get("causality") == "input"]
outs = [int(v.get("valueReference")) for v in real if v.get("causality") == "output"]
name = open(folder + "/resources/slavemodule.txt").read().strip()
slave = getattr(__import__(name), name)(instance_name="t", resources=folder + "/resources")
slave.enter_initialization_mode()
slave.exit_initialization_mode()
for k in range(10):
    slave.set_real(ins, [1e-4 * (k + 1)] * len(ins))
    assert slave.do_step(k * 1e-3, 1e-3)
    slave.get_real(outs)
print(sorted(m for m in sys.modules if m.split(".")[0] in ("numpy", "scipy")))
"""


def test_fmu_code_runs_where_numpy_cannot_be_imported(extracted, tmp_path):
    """Every FMU's bundled code (script, teleop_fmus, teleop_models, pythonfmu) imports,
    initialises and steps in an isolated interpreter in which importing numpy or scipy raises
    (no compiler needed: this holds for the FMUs with pythonfmu's binary too)."""
    script = tmp_path / "no_numpy.py"
    script.write_text(NO_NUMPY)
    for name, folder in extracted.items():
        proc = subprocess.run([sys.executable, "-I", "-S", str(script), str(folder)],
                              capture_output=True, text=True, cwd=tmp_path)
        assert proc.returncode == 0 and proc.stdout.strip() == "[]", (name, proc.stderr[-2000:])


# --------------------------------------------------------------------------- bit for bit
@needs_cc
@pytest.mark.parametrize("name", BUILTIN_FMUS)
def test_c_host_in_a_clean_environment_equals_fmpy_bit_for_bit(name, extracted, hosts, tmp_path):
    params = [(9, 2.0), (17, -0.25)] if name == "SignalSum" else []   # k1, offset
    case = Case(name, extracted[name], params=params)
    spec = case.write_spec(tmp_path / "spec.txt")
    proc = run_host(hosts, case.folder, spec, clean_env(tmp_path), "--state", str(STEPS // 2))
    assert proc.returncode == 0, proc.stderr[-3000:]
    c_rows = parse_rows(proc.stdout)
    py_rows = case.run_fmpy()
    assert len(c_rows) == STEPS + 1 and case.outputs
    differing = [k for k in range(STEPS + 1) if c_rows[k] != py_rows[k]]
    assert not differing, (name, differing[:5], c_rows[differing[0]], py_rows[differing[0]])
    replay = parse_rows(proc.stdout, "replay")
    assert replay and all(replay[k] == c_rows[k] for k in replay), "state round trip not exact"
    assert any(len(set(col)) > 1 for col in zip(*c_rows.values())), "outputs never changed"


# --------------------------------------------------------------------------- exit
@needs_cc
@pytest.mark.parametrize("free", [True, False], ids=["freed", "never-freed"])
def test_c_host_that_never_calls_finalize_exits_cleanly(free, extracted, hosts, tmp_path):
    """pythonfmu's exit-time double release does not abort a host that knows nothing of it:
    5 of 5 runs exit 0 (20 of 20 measured by hand, docs/fmus.md)."""
    case = Case("FrictionCompensator", extracted["FrictionCompensator"], steps=200)
    spec = case.write_spec(tmp_path / "spec.txt")
    args = () if free else ("--no-free",)
    codes = [run_host(hosts, case.folder, spec, clean_env(tmp_path), *args) for _ in range(5)]
    assert [p.returncode for p in codes] == [0] * 5, [p.stderr[-500:] for p in codes]


@pytest.mark.slow
@needs_cc
@pytest.mark.skipif(shutil.which("valgrind") is None, reason="valgrind not installed")
def test_c_host_exit_has_no_invalid_access_under_valgrind(extracted, hosts, tmp_path):
    """Under valgrind, a C host that never frees its instance nor calls finalizePythonInterpreter:
    no invalid read, write or free (pythonfmu's binary alone shows one in
    finalizePythonInterpreter at exit, test_pythonfmu_runtime.py). Measured: 0 errors."""
    case = Case("FrictionCompensator", extracted["FrictionCompensator"], steps=3)
    spec = case.write_spec(tmp_path / "spec.txt")
    proc = subprocess.run([shutil.which("valgrind"), "--error-limit=no", str(hosts["fmi2_host"]),
                           str(case.folder), str(spec), "--no-free"], capture_output=True,
                          text=True, env=clean_env(tmp_path), timeout=900)
    assert proc.returncode == 0 and len(parse_rows(proc.stdout)) == 4, proc.stderr[-3000:]
    for error in ("Invalid read", "Invalid write", "Invalid free", "finalizePythonInterpreter"):
        assert error not in proc.stderr, proc.stderr[-3000:]


# --------------------------------------------------------------------------- clean failures
def _fail(hosts, folder: Path, spec: Path, env: dict) -> str:
    proc = run_host(hosts, folder, spec, env)
    assert proc.returncode == 3, (proc.returncode, proc.stderr[-3000:])   # NULL instance
    assert "fmi2Instantiate returned NULL" in proc.stderr
    return proc.stderr


@pytest.fixture
def signal_sum(builtin_fmus, tmp_path) -> tuple[Path, Path]:
    folder = unzip(builtin_fmus["SignalSum"], tmp_path / "SignalSum")
    return folder, Case("SignalSum", folder, steps=2).write_spec(tmp_path / "spec.txt")


@needs_cc
def test_override_naming_no_python_fails_cleanly(signal_sum, hosts, tmp_path):
    folder, spec = signal_sum
    err = _fail(hosts, folder, spec, clean_env(tmp_path, COSIM_FMU_PYTHON="/nowhere/python3"))
    assert "COSIM_FMU_PYTHON=/nowhere/python3: no such executable file" in err
    assert "only it was tried" in err and "docs/fmus.md" in err


@needs_cc
def test_python_too_old_fails_cleanly(signal_sum, hosts, tmp_path):
    folder, spec = signal_sum
    lib = tmp_path / "libpython3.9.so.1.0"
    shutil.copy(hosts["fake_python39"], lib)
    err = _fail(hosts, folder, spec, clean_env(tmp_path, COSIM_FMU_PYTHON=str(lib)))
    assert f"{lib} is Python 3.9, too old (the FMU needs CPython 3.10 or newer)" in err
    assert "COSIM_FMU_PYTHON" in err


@needs_cc
def test_missing_pythonfmu_library_fails_cleanly(signal_sum, hosts, tmp_path):
    folder, spec = signal_sum
    (folder / "binaries/linux64/SignalSum.pythonfmu.so").unlink()
    err = _fail(hosts, folder, spec, clean_env(tmp_path))
    assert "broken FMU: pythonfmu's library" in err and "SignalSum.pythonfmu.so is missing" in err


@needs_cc
def test_missing_resources_fail_cleanly(signal_sum, hosts, tmp_path):
    folder, spec = signal_sum
    shutil.rmtree(folder / "resources")
    err = _fail(hosts, folder, spec, clean_env(tmp_path))
    assert "broken FMU:" in err and "slavemodule.txt is missing" in err


@needs_cc
def test_an_fmu_importing_numpy_fails_naming_it(builtin_fmus, hosts, tmp_path):
    """The FMUs' interpreter cannot import numpy (no site-packages, PYTHONPATH ignored), so the
    bit-for-bit runs above prove that no FMU imports it; with numpy on PYTHONPATH too."""
    folder = unzip(builtin_fmus["FrictionCompensator"], tmp_path / "fc")
    module = folder / "resources/teleop_models/compensator.py"
    source = module.read_text()
    assert "from __future__ import annotations\n" in source
    module.write_text(source.replace("from __future__ import annotations\n",
                                     "from __future__ import annotations\nimport numpy\n", 1))
    spec = Case("FrictionCompensator", folder, steps=2).write_spec(tmp_path / "spec.txt")
    numpy_dir = str(Path(np.__file__).parent.parent)
    err = _fail(hosts, folder, spec, clean_env(tmp_path, PYTHONPATH=numpy_dir))
    assert "No module named 'numpy'" in err
    assert "pythonfmu could not create the instance" in err


def _path_python_has_libpython() -> bool:
    """Whether a python3 on /usr/bin:/bin has a shared libpython 3.10+ (the loader's fallback)."""
    exe = shutil.which("python3", path="/usr/bin:/bin")
    if exe is None:
        return False
    code = ("import sys,sysconfig as s,os;g=s.get_config_var;"
            "print(sys.version_info>=(3,10) and bool(g('Py_ENABLE_SHARED')) and any("
            "os.path.isfile(os.path.join(d,g('INSTSONAME') or '')) for d in "
            "(g('LIBDIR') or '',os.path.join(g('LIBDIR') or '',g('MULTIARCH') or ''))))")
    out = subprocess.run([exe, "-I", "-S", "-c", code], capture_output=True, text=True)
    return out.stdout.strip() == "True"


@needs_cc
def test_recorded_python_gone_falls_back_to_python3_on_path(signal_sum, hosts, tmp_path):
    """The recorded libpython removed: the loader asks python3 on PATH (or standard places);
    where none of them has a shared libpython, it fails cleanly listing what it tried."""
    folder, spec = signal_sum
    record = folder / "resources" / fmu_loader.PYTHON_RECORD
    record.write_text(json.dumps({**json.loads(record.read_text()),
                                  "library": str(tmp_path / "gone/libpython3.11.so.1.0")}))
    proc = run_host(hosts, folder, spec, clean_env(tmp_path, COSIM_FMU_DEBUG="1"))
    assert f"{tmp_path}/gone/libpython3.11.so.1.0 does not exist" in proc.stderr
    if _path_python_has_libpython():
        assert proc.returncode == 0, proc.stderr[-2000:]
        assert "python3 on PATH (/usr/bin/python3)" in proc.stderr and ": used" in proc.stderr
        assert parse_rows(proc.stdout)[2] == Case("SignalSum", folder, steps=2).run_fmpy()[2]
    else:
        assert proc.returncode == 3 and "no usable CPython 3.10+ shared library" in proc.stderr


# --------------------------------------------------------------------------- exports
def _libcosimc() -> Path:
    libcosimpy = pytest.importorskip("libcosimpy")
    lib = Path(libcosimpy.__file__).parent / "libcosimc" / "libcosimc.so"
    if not lib.is_file():
        pytest.skip(f"libcosimc not found in the libcosimpy wheel ({lib})")
    return lib


def _cosim_jacobi(system, out: Path) -> np.ndarray:
    result = simulate(system, RunOptions(out_dir=out, write_summary=False))
    assert result.ok, result.error
    data = np.genfromtxt(result.results_csv, delimiter=",", names=True)
    return np.array([list(r) for r in data])[1:, 1:]        # after t0, time column dropped


def _osp_host(hosts, config: Path, names: list[str], n: int, home: Path) -> np.ndarray:
    proc = subprocess.run([str(hosts["osp_host"]), str(_libcosimc()), str(config), str(n), "1",
                           *names], capture_output=True, text=True, env=clean_env(home),
                          timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return np.array([[float.fromhex(x) for x in line.split()[1:]]
                     for line in proc.stdout.splitlines() if line])


@needs_cc
def test_exported_osp_system_runs_in_libcosims_c_api_like_cosim_jacobi(hosts, tmp_path):
    from cosim.engine.formats.export_osp import export_osp
    system = load_topology("teleop_foam", stop=0.5, algorithm="jacobi")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")                     # bonds OSP cannot express
        config = export_osp(system, tmp_path / "osp")
    names = [str(v) for v in system.outputs.variables]
    n = round(system.experiment.stop / system.experiment.step)
    c = _osp_host(hosts, config, names, n, tmp_path)
    ref = _cosim_jacobi(system, tmp_path / "cosim")
    assert c.shape == ref.shape
    scale = np.maximum(np.abs(ref).max(axis=0), 1e-300)
    worst = dict(zip(names, np.abs(c - ref).max(axis=0) / scale))
    assert max(worst.values()) <= REL_TOL, worst


@needs_cc
def test_exported_ssp_runs_in_libcosims_c_api_as_in_libcosimpy(hosts, tmp_path):
    """The SSP archive (SignalSum members for the sums) in a process without Python gives
    libcosimpy's numbers bit for bit."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from cosim.engine.formats.export_ssp import export_ssp
    system = load_topology("teleop_foam", stop=0.2, algorithm="jacobi")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ssp = export_ssp(system, tmp_path / "system.ssp")
    names = [str(v) for v in system.outputs.variables]
    n = round(system.experiment.stop / system.experiment.step)
    c = _osp_host(hosts, ssp, names, n, tmp_path)
    log_output_level(CosimLogLevel.ERROR)
    execution = CosimExecution.from_ssp_file(str(ssp))
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    refs = []
    for v in system.outputs.variables:
        i = execution.slave_index_from_instance_name(v.component)
        refs.append((i, {x.name.decode(): x.reference for x in execution.slave_variables(i)}[v.variable]))
    rows = []
    for _ in range(n):
        assert execution.step()
        rows.append([observer.last_real_values(i, [vr])[0] for i, vr in refs])
    execution.stop()
    assert np.array_equal(c, np.array(rows))


@pytest.mark.slow
@needs_cc
def test_network_fmu_runs_in_the_c_host_as_in_fmpy(hosts, tmp_path):
    """fmpy's container binary with our FMUs inside loads in a process without Python."""
    from cosim.engine.formats.export_fmu import export_fmu
    system = load_topology("teleop_foam", stop=0.3, algorithm="jacobi")
    fmu = export_fmu(system, tmp_path / "Network.fmu")
    case = Case("Network", unzip(fmu, tmp_path / "net"), steps=300)
    spec = case.write_spec(tmp_path / "spec.txt")
    proc = run_host(hosts, case.folder, spec, clean_env(tmp_path))
    assert proc.returncode == 0, proc.stderr[-3000:]
    c_rows = parse_rows(proc.stdout)
    assert [c_rows[k] for k in sorted(c_rows)] == case.run_fmpy()


@needs_cc
def test_network_fmu_passes_on_a_member_that_cannot_start(hosts, tmp_path):
    """A member that cannot start Python fails cleanly (NULL and its reason in the host's log,
    through the container's logger); fmpy 0.3's container then aborts the host (a Rust panic
    in its member-instantiation error path, exit status 134): documented in docs/fmus.md."""
    from cosim.engine.formats.export_fmu import export_fmu
    system = load_topology("teleop_foam", stop=0.01, algorithm="jacobi")
    fmu = export_fmu(system, tmp_path / "Network.fmu")
    case = Case("Network", unzip(fmu, tmp_path / "net"), steps=2)
    spec = case.write_spec(tmp_path / "spec.txt")
    proc = run_host(hosts, case.folder, spec, clean_env(tmp_path, COSIM_FMU_PYTHON="/nowhere/python3"))
    assert "cannot start Python for this FMU" in proc.stderr, proc.stderr[-3000:]
    assert "COSIM_FMU_PYTHON=/nowhere/python3: no such executable file" in proc.stderr
    assert proc.returncode in (3, -6, 134), proc.returncode      # NULL instance, or fmpy's abort
