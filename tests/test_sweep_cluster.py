"""Sweeps on workers that share nothing with the client but the scheduler.

The shared-nothing cluster is a ``dask scheduler`` and a ``dask worker``
(2 processes) started in their own mount namespace (``unshare -m``, root
only), with empty tmpfs mounted over the test's folder, the FMU cache
folders and the client's temporary folder: the workers see none of the
client's files, only the installed cosim. The study is a user topology in
the test's folder: a hand-written C FMU (``tests/cfmu``) given by a relative
path, a second one that fails on purpose, and a built-in FMU. Its sweep.csv
must equal, cell for cell except the timing columns, the same sweep on a
``LocalCluster`` and serially in this process.

Then, on a 1-worker ``LocalCluster``: a worker of another cosim version is
refused (exit 2), and a point whose FMU ends its worker process is retried
once (``allowed-failures = 1``) and recorded as failed with Dask's reason. A
scheduler that cannot import cosim is refused too.
"""

from __future__ import annotations

import csv
import glob
import importlib.util
import json
import os
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import dask
import pytest
from dask.distributed import Client   # also loads distributed's config defaults

import cosim
from cosim.cli import main
from cosim.cli.sweep import DEFAULT_METRICS
from cosim.engine.packing import file_sha256, local_fmus
from cosim.engine.sweep import SweepSpec, parse_grid, read_sweep, run_sweep

pytestmark = pytest.mark.slow   # a cluster of its own per test

HERE = Path(__file__).parent
TIMING = {"wall_time", "setup_time", "rtf", "point_time"}

#: the probe: a C point mass (F = -f_e) against a built-in Kelvin-Voigt wall; an unconnected
#: C decay that fails (fmi2Error) at t >= fail_time when fail_time >= 0
STUDY = {
    "name": "bounce",
    "experiment": {"start": 0.0, "stop": 0.2, "step": 0.001, "algorithm": "gauss-seidel"},
    "components": {
        "mass": {"fmu": "fmus/Mass.fmu", "parameters": {"m": 0.1, "x0": 0.0, "v0": 0.2}},
        "wall": {"fmu": "Environment", "parameters": {"model": "kelvin_voigt", "x_wall": 0.01,
                                                       "k": 1000.0, "b": 1.0}},
        "decay": {"fmu": "fmus/Decay.fmu"},
    },
    "connections": [
        {"from": "mass.x", "to": "wall.x"},
        {"from": "mass.v", "to": "wall.v"},
        {"from": "wall.f_e", "to": "mass.F", "gain": -1.0},
    ],
    "bonds": [{"name": "contact", "effort": "wall.f_e", "flow": "mass.v", "flow_energy": None}],
    "passivity": [{"name": "wall", "ports": [{"effort": "wall.f_e", "flow": "mass.v"}]}],
}
GRID = ["mass.m=0.05,0.1,heavy", "decay.fail_time=-1,0.1"]


def _cfmu_builder():
    spec = importlib.util.spec_from_file_location("cfmu_build", HERE / "cfmu" / "build.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture()
def study(tmp_path) -> Path:
    """The user's folder: t.json and fmus/{Mass,Decay}.fmu (paths relative to the topology)."""
    if shutil.which("gcc") is None:
        pytest.skip("gcc not available to build the C FMUs")
    folder = tmp_path / "study"
    build = _cfmu_builder()
    for name in ("Mass", "Decay"):
        build.build_fmu(name, folder / "fmus")
    (folder / "t.json").write_text(json.dumps(STUDY, indent=2))
    return folder / "t.json"


# --------------------------------------------------------------------------- the hidden cluster
def _unshare_refusal(probe: Path) -> str | None:
    """Why a mount namespace with a tmpfs cannot be made here (None: it can)."""
    if shutil.which("unshare") is None:
        return "no unshare command (util-linux)"
    if os.geteuid() != 0:
        return "unshare -m and mount need root"
    r = subprocess.run(["unshare", "-m", "--propagation", "private", "sh", "-c",
                        f"mount -t tmpfs tmpfs {shlex.quote(str(probe))}"],
                       capture_output=True, text=True, timeout=20)
    return None if r.returncode == 0 else f"unshare -m/mount not permitted: {r.stderr.strip()}"


def _hidden(tmp_path: Path) -> list[str]:
    """Folders the workers must not see: the test's, the FMU caches, the client's temp folder (last)."""
    from cosim.teleop.builtin import default_build_dir
    xdg = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "cosim" / "fmus"
    temp = str(Path(tempfile.gettempdir()).resolve())
    found = dict.fromkeys(str(p.resolve()) for p in (tmp_path, default_build_dir(), xdg) if p.is_dir())
    # deepest first: a folder is mounted over before an ancestor hides it
    return [*sorted(found.keys() - {temp}, key=lambda p: -p.count(os.sep)), temp]


def _kept(hidden: list[str]) -> list[tuple[int, str]]:
    """``(file descriptor, folder)`` of the installed environment's folders (the Python's
    prefix, the cosim packages' folders) that lie in a hidden folder: the namespace opens
    each before the tmpfs mounts and binds it back over the tmpfs after them, so a venv in
    the temporary folder (as in many CI clones) serves the workers and nothing else does."""
    found = subprocess.run(      # where a fresh interpreter (as a worker) finds the packages
        [sys.executable, "-c", "import cosim, teleop_models, teleop_fmus\n"
         "for m in (cosim, teleop_models, teleop_fmus): print(m.__file__)"],
        cwd="/", capture_output=True, text=True, check=True).stdout.split()
    roots = [Path(sys.prefix), *(Path(f).resolve().parent for f in found)]
    inside = [str(r.resolve()) for r in roots
              if any(Path(h) == r.resolve() or Path(h) in r.resolve().parents for h in hidden)]
    folders = [f for f in dict.fromkeys(inside)
               if not any(Path(o) in Path(f).parents for o in inside)]   # outermost only
    return list(enumerate(folders, start=3))


def _dask_cli() -> str:
    cli = Path(sys.executable).parent / "dask"
    return str(cli) if cli.is_file() else shutil.which("dask") or "dask"


def _stop(proc: subprocess.Popen) -> None:
    """End the namespace's process group (scheduler, nannies, workers), SIGKILL after 10 s."""
    if proc.poll() is not None:
        return
    for sig, wait in ((signal.SIGTERM, 10), (signal.SIGKILL, 10)):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        try:
            proc.wait(wait)
            return
        except subprocess.TimeoutExpired:
            continue


def _scheduler_address(proc: subprocess.Popen, log_path: Path, timeout: float = 30) -> str:
    """The address a ``dask scheduler`` process logs (``Scheduler at: tcp://...``); fails the test if none."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        for line in log_path.read_text().splitlines():
            if "Scheduler at:" in line:
                return line.split("Scheduler at:")[1].strip()
        time.sleep(0.1)
    pytest.fail(f"the scheduler did not start:\n{log_path.read_text()[-3000:]}")


@pytest.fixture()
def hidden_cluster(tmp_path, builtin_dir):
    """``(address, hidden folders)`` of a 2-worker cluster that sees none of the client's files.

    The scheduler and the workers are one process group, ended (TERM, then KILL) at teardown
    whatever the test did.
    """
    probe = tmp_path / "probe"
    probe.mkdir()
    reason = _unshare_refusal(probe)
    if reason:
        pytest.skip(reason)
    hidden = _hidden(tmp_path)
    kept = _kept(hidden)
    dask_cli = _dask_cli()
    file = shlex.quote(str(Path(tempfile.gettempdir()) / "cosim-scheduler.json"))   # on the tmpfs
    lines = ["set -e", *(f"exec {fd}< {shlex.quote(p)}" for fd, p in kept),
             *(f"mount -t tmpfs tmpfs {shlex.quote(p)}" for p in hidden),
             # the installed environment stays visible where a hidden folder holds it
             *(f"mkdir -p {shlex.quote(p)} && mount --no-canonicalize --bind /proc/self/fd/{fd} "
               f"{shlex.quote(p)}" for fd, p in kept),
             f"{dask_cli} scheduler --host 127.0.0.1 --port 0 --no-dashboard --scheduler-file {file} &",
             f"{dask_cli} worker --scheduler-file {file} --nworkers 2 --nthreads 1 "
             "--host 127.0.0.1 --no-dashboard --memory-limit 0 &",
             "wait"]
    log_path = tmp_path / "cluster.log"    # the namespace writes it through the inherited fd
    with open(log_path, "w") as log:
        proc = subprocess.Popen(["unshare", "-m", "--propagation", "private", "sh", "-c", "\n".join(lines)],
                                stdout=log, stderr=subprocess.STDOUT, cwd="/", start_new_session=True)
    try:
        yield _scheduler_address(proc, log_path), hidden
    finally:
        _stop(proc)


@pytest.fixture(scope="module")
def local_cluster():
    """``(client, address)`` of a 1-worker LocalCluster; its scheduler retries a task once after
    its worker died (the dying-worker test runs last)."""
    with dask.config.set({"distributed.scheduler.allowed-failures": 1}):
        from dask.distributed import Client, LocalCluster
        cluster = LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None,
                               host="127.0.0.1")
        client = Client(cluster)
    try:
        yield client, cluster.scheduler_address
    finally:
        client.close()
        cluster.close()


def _rows_without_timing(path: Path) -> tuple[list[str], list[list[str]]]:
    """sweep.csv's header and its cells as text, rows by id, timing columns dropped."""
    with open(path, newline="") as f:
        header, *rows = list(csv.reader(f))
    keep = [i for i, c in enumerate(header) if c not in TIMING]
    return [header[i] for i in keep], sorted([r[i] for i in keep] for r in rows)


# --------------------------------------------------------------------------- the test
def test_user_topology_with_foreign_fmus_on_workers_that_share_no_files(hidden_cluster, local_cluster, study,
                                                                       tmp_path):
    address, hidden = hidden_cluster
    fmu_cache = os.environ["COSIM_FMU_DIR"]       # the session's built-in FMUs (hidden)
    with Client(address, timeout=20) as client:
        client.wait_for_workers(2, timeout=30)
        # the isolation is real: no worker sees the study, nor anything in the test folder and
        # the FMU caches (absent, or an empty tmpfs)
        assert set(client.run(os.path.exists, str(study)).values()) == {False}
        for folder in (tmp_path, fmu_cache, *hidden[:-1]):
            assert list(client.run(glob.glob, f"{folder}/*").values()) == [[], []], folder
        # the temporary folder holds the namespace's own files only (and the installed
        # environment when it lies there)
        env = {Path(f).relative_to(hidden[-1]).parts[0] for _, f in _kept(hidden)
               if Path(hidden[-1]) in Path(f).parents}
        for names in client.run(os.listdir, hidden[-1]).values():
            assert set(names) <= {"cosim-scheduler.json", "dask-scratch-space", *env}, names

        spec = SweepSpec(str(study), parse_grid(GRID), tmp_path / "remote", sets=("mass.v0=0.3",),
                         keep_runs=True, metrics=DEFAULT_METRICS, scheduler=address)
        remote = run_sweep(spec)
        held = client.run(local_fmus)
        # no worker built a built-in FMU for itself
        assert list(client.run(glob.glob, f"{fmu_cache}/*").values()) == [[], []]

    # 2 C FMUs and the built-in Environment, each sent once, to both workers, kept by sha256
    fmus = {"Mass.fmu": study.parent / "fmus" / "Mass.fmu", "Decay.fmu": study.parent / "fmus" / "Decay.fmu",
            "Environment.fmu": Path(fmu_cache) / "Environment.fmu"}
    assert (remote.shipped.fmus, remote.shipped.workers) == (3, 2)
    assert remote.shipped.bytes == sum(p.stat().st_size for p in fmus.values())
    assert len(held) == 2
    for files in held.values():
        assert {Path(p).name: sha for sha, p in files.items()} == {n: file_sha256(p) for n, p in fmus.items()}
        assert all(Path(p).parent.name == sha for sha, p in files.items())

    local = run_sweep(replace(spec, out_dir=tmp_path / "local", scheduler=None), client=local_cluster[0])
    serial = run_sweep(replace(spec, out_dir=tmp_path / "serial", scheduler=None, workers=0))
    assert local.shipped.workers == 1 and serial.shipped is None

    # rows: 2 ok, 2 FMU failures (decay at t = 0.1 s), 2 rejected by the loader
    rows = {(r["mass.m"], r["decay.fail_time"]): r for r in remote.rows}
    assert [rows[(m, -1)]["status"] for m in (0.05, 0.1, "heavy")] == ["ok", "ok", "bad_input"]
    fail = rows[(0.05, 0.1)]
    assert (fail["status"], fail["error_component"], fail["error_function"]) == ("failed", "decay",
                                                                               "fmi2DoStep")
    assert abs(fail["error_time"] - 0.1) <= 1e-3 and fail["t_end"] < 0.101
    assert "parameter mass.m must be a finite number (Real), got 'heavy'" in rows[("heavy", -1)]["error"]
    assert rows[(0.1, -1)]["t_end"] == 0.2

    # sweep.csv: the same cells on the hidden workers, a LocalCluster and in this process
    for other in (local, serial):
        assert _rows_without_timing(remote.path) == _rows_without_timing(other.path)
    # kept runs came back as bytes: identical files, summary.json names the client's folder
    for r in remote.rows:
        if r["status"] == "ok":
            for name in ("results.csv", "energy.csv"):
                assert (tmp_path / "remote" / "points" / r["id"] / name).read_bytes() == \
                    (tmp_path / "local" / "points" / r["id"] / name).read_bytes()
            summary = json.loads((tmp_path / "remote" / "points" / r["id"] / "summary.json").read_text())
            assert summary["files"]["results"] == str(tmp_path / "remote" / "points" / r["id"] / "results.csv")

    # resume on the warm hidden cluster: the 4 points that are not ok run again, nothing is shipped
    again = run_sweep(spec)
    assert (again.n_run, again.n_skipped, again.shipped.fmus) == (4, 2, 0)
    assert _rows_without_timing(again.path) == _rows_without_timing(remote.path)


# --------------------------------------------------------------------------- version, dying worker
def test_worker_of_another_cosim_version_is_refused(builtin_dir, local_cluster, tmp_path, monkeypatch, capsys):
    """Refused before anything runs: a failed row to retry stays as it was."""
    _, address = local_cluster
    out = tmp_path / "sw"
    argv = ["sweep", "teleop_foam", "--stop", "0.1", "--grid", "joint.m1=-1", "-o", str(out)]
    assert main([*argv, "--workers", "0"]) == 3           # joint.m1 = -1 kg: the FMU refuses it
    before = (out / "sweep.csv").read_bytes()
    theirs = cosim.__version__
    monkeypatch.setattr(cosim, "__version__", "0.0.1+client")
    capsys.readouterr()
    assert main([*argv, "--scheduler", address]) == 2
    err = capsys.readouterr().err
    assert f"--scheduler {address}: worker tcp://127.0.0.1:" in err
    assert f"runs cosim {theirs}, this client cosim 0.0.1+client" in err
    assert (out / "sweep.csv").read_bytes() == before


CRASH = '''
import os

from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Real


class Crash(Fmi2Slave):
    """x = t (s); ends its process (exit status 3) in the first step when crash > 0."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.x = 0.0
        self.crash = 0.0
        self.register_variable(Real("x", causality=Fmi2Causality.output, initial=Fmi2Initial.exact))
        self.register_variable(Real("crash", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed))

    def do_step(self, current_time, step_size):
        if self.crash > 0:
            os._exit(3)
        self.x = current_time + step_size
        return True
'''


def test_point_whose_worker_dies_is_retried_then_recorded_failed(local_cluster, tmp_path):
    """allowed-failures = 1: the crashing point kills a worker twice, then its row says why."""
    folder = tmp_path / "crash"
    folder.mkdir()
    (folder / "Crash.py").write_text(CRASH)
    subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f", "Crash.py", "-d", ".",
                    "--no-external-tool"], cwd=folder, check=True, capture_output=True)
    topo = folder / "crash.json"
    topo.write_text(json.dumps({"experiment": {"start": 0.0, "stop": 0.01, "step": 0.001},
                                "components": {"c": {"fmu": "Crash.fmu"}}}))
    client, _ = local_cluster
    result = run_sweep(SweepSpec(str(topo), parse_grid(["c.crash=0,1"]), tmp_path / "sw"), client=client)
    rows = {r["c.crash"]: r for r in read_sweep(result.path)}
    assert rows[0]["status"] == "ok" and rows[0]["t_end"] == 0.01
    assert rows[1]["status"] == "failed"
    assert rows[1]["error"].startswith("worker: KilledWorker: Attempted to run task")
    assert "on 2 different workers, but all those workers died" in rows[1]["error"]


NO_COSIM = """
import sys
sys.modules["cosim"] = None     # this scheduler cannot import cosim
from distributed.cli.dask_scheduler import main
sys.argv[0] = "dask-scheduler"
main()
"""


def test_scheduler_without_cosim_is_refused(builtin_dir, tmp_path, capsys):
    """Dask unpickles the task graph on the scheduler: one without cosim would fail every point."""
    log_path = tmp_path / "scheduler.log"
    with open(log_path, "w") as log:
        proc = subprocess.Popen([sys.executable, "-c", NO_COSIM, "--host", "127.0.0.1", "--port", "0",
                                 "--no-dashboard"], stdout=log, stderr=subprocess.STDOUT,
                                start_new_session=True)
    try:
        address = _scheduler_address(proc, log_path)
        out = tmp_path / "sw"
        code = main(["sweep", "teleop_foam", "--stop", "0.1", "--grid", "joint.k_t=1e4",
                     "--scheduler", address, "-o", str(out)])
        err = capsys.readouterr().err
    finally:
        _stop(proc)
    assert code == 2
    assert f"--scheduler {address}: the scheduler cannot run cosim: ModuleNotFoundError" in err
    assert "install cosim" in err and not (out / "sweep.csv").exists()
