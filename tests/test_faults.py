"""Faults: stop signals, a full disk, two runs into one folder, a killed run, bad FMU parameters.

The fault tests drive a real ``cosim`` process (``python -c "... cosim.cli.main()"``
in its own session, so a signal to its process group reaches the CSV
formatter child too, as a terminal's Ctrl-C does) and check its exit code and
the state of its output folder (:func:`folder_state`): ``results.csv`` and
``energy.csv`` hold whole lines only, their times strictly increase, both end
at the same time, which is ``summary.json``'s ``t_end``; ``summary.json`` is
valid JSON or absent; the temporary folder (``TMPDIR``) is left empty.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cosim.cli import main
from cosim.engine.errors import RecordingError
from cosim.engine.execution import RunOptions, simulate
from cosim.engine.outlock import LOCK_NAME
from cosim.engine.structure.topology import load_topology

COSIM = [sys.executable, "-c", "import sys; from cosim.cli import main; sys.exit(main())"]
H = 0.001          # teleop_foam's step (s)

SLOW = '''
import time

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class Slow(Fmi2Slave):
    """x = t (s); sleeps setup_time (s) when leaving initialisation, step_time (s) per step."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.x = 0.0
        self.setup_time = 0.0
        self.step_time = 0.0
        self.register_variable(Real("x", causality=Fmi2Causality.output))
        for name in ("setup_time", "step_time"):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter,
                                        variability=Fmi2Variability.tunable))

    def exit_initialization_mode(self):
        time.sleep(self.setup_time)

    def do_step(self, current_time, step_size):
        time.sleep(self.step_time)
        self.x = current_time + step_size
        return True
'''


# --------------------------------------------------------------------------- fixtures, helpers
@pytest.fixture()
def env(builtin_fmus, tmp_path) -> dict:
    """The child's environment: the session's FMUs, a private (checked) TMPDIR."""
    tmp = tmp_path / "tmpdir"
    tmp.mkdir()
    folder = next(iter(builtin_fmus.values())).parent
    return {**os.environ, "COSIM_FMU_DIR": str(folder), "TMPDIR": str(tmp)}


@pytest.fixture(scope="module")
def slow_topology(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("slow")
    (folder / "Slow.py").write_text(SLOW)
    subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f", "Slow.py", "-d", ".",
                    "--no-external-tool"], cwd=folder, check=True, capture_output=True)
    doc = {"name": "slow", "experiment": {"start": 0.0, "stop": 100.0, "step": 0.1},
           "components": {"slow": {"fmu": str(folder / "Slow.fmu")}},
           "outputs": {"variables": ["slow.x"]}}
    path = folder / "slow.json"
    path.write_text(json.dumps(doc))
    return path


@pytest.fixture()
def small_fs(tmp_path):
    """A 2 MB tmpfs (skipped where mounting is not permitted); unmounted afterwards."""
    mnt = tmp_path / "small"
    mnt.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2M", "tmpfs", str(mnt)],
                          capture_output=True, text=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a 2 MB tmpfs here: {done.stderr.strip() or done.returncode}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def start(args, env) -> subprocess.Popen:
    return subprocess.Popen(COSIM + [str(a) for a in args], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)


def finish(proc: subprocess.Popen, timeout: float = 120) -> tuple[int, str]:
    _, err = proc.communicate(timeout=timeout)
    assert "Traceback" not in err, err
    return proc.returncode, err


def wait_for(condition, timeout: float = 120, what: str = "") -> None:
    t0 = time.monotonic()
    while not condition():
        if time.monotonic() - t0 > timeout:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.02)


def lines(path: Path) -> int:
    try:
        with open(path, "rb") as f:
            return sum(1 for _ in f)
    except FileNotFoundError:
        return 0


def csv_state(path: Path) -> dict:
    """Rows, whole lines, increasing times and the last time of one CSV file."""
    data = path.read_bytes()
    text = data.decode()
    rows = text.splitlines()
    width = len(rows[0].split(",")) if rows else 0
    times = [float(r.split(",", 1)[0]) for r in rows[1:]]
    return {"bytes": len(data), "rows": len(rows) - 1,
            "whole": data.endswith(b"\n") and all(len(r.split(",")) == width for r in rows),
            "increasing": all(b > a for a, b in zip(times, times[1:])),
            "first_t": times[0] if times else None, "last_t": times[-1] if times else None}


def folder_state(out: Path) -> dict:
    """The state of a run's folder (printed, so ``pytest -s`` shows it)."""
    state = {name: csv_state(out / name) if (out / name).is_file() else None
             for name in ("results.csv", "energy.csv")}
    summary = out / "summary.json"
    state["summary.json"] = json.loads(summary.read_text()) if summary.is_file() else None
    state["lock"] = (out / LOCK_NAME).exists()
    shown = {k: (v if k != "summary.json" or v is None else
                 {x: v.get(x) for x in ("status", "t_end", "steps", "signal")})
             for k, v in state.items()}
    print(f"{out}: {shown}")
    return state


def assert_consistent(state: dict, t_end: float | None = None) -> float:
    """Both CSV files whole, increasing, ending at the same time (= t_end if given)."""
    res, en = state["results.csv"], state["energy.csv"]
    assert res["whole"] and en["whole"], state
    assert res["increasing"] and en["increasing"]
    assert res["rows"] == en["rows"] and res["last_t"] == en["last_t"], state
    if t_end is not None:
        assert res["last_t"] == pytest.approx(t_end, abs=1e-12)
    return res["last_t"]


def assert_tmp_clean(env: dict) -> None:
    assert os.listdir(env["TMPDIR"]) == [], os.listdir(env["TMPDIR"])


# --------------------------------------------------------------------------- signals
@pytest.mark.parametrize("sig, group, code", [(signal.SIGINT, True, 130),
                                              (signal.SIGTERM, False, 143)])
def test_stop_signal_mid_run_keeps_every_row(env, tmp_path, sig, group, code):
    """Ctrl-C (SIGINT to the process group) / kill (SIGTERM to the process): the run stops
    between two steps, every stepped row in both files, summary.json says interrupted."""
    out = tmp_path / "out"
    proc = start(["run", "teleop_foam", "-o", out, "--stop", "600"], env)
    wait_for(lambda: lines(out / "results.csv") > 300, what="rows")
    (os.killpg if group else os.kill)(proc.pid, sig)
    rc, err = finish(proc)
    state = folder_state(out)
    assert rc == code, err
    summary = state["summary.json"]
    assert summary["status"] == "interrupted" and summary["signal"] == signal.Signals(sig).name
    last = assert_consistent(state, summary["t_end"])
    assert state["results.csv"]["rows"] == summary["steps"] + 1      # t_0 and every step
    assert math.isclose(last, summary["steps"] * H, abs_tol=1e-12)
    assert f"interrupted by {signal.Signals(sig).name}" in err
    assert "fmi2" not in err and "formatter" not in err and "failed" not in err
    assert not state["lock"]
    assert_tmp_clean(env)


@pytest.mark.parametrize("sig, group", [(signal.SIGINT, True), (signal.SIGTERM, False)])
def test_signal_after_the_last_file_is_written(env, tmp_path, sig, group):
    """A signal in the milliseconds after summary.json is written (while the process
    ends: atexit, the formatter child) gives exit 0 with status ok, or 130/143 with the
    files complete; never a traceback, never death by the signal."""
    out = tmp_path / "out"
    proc = start(["run", "teleop_foam", "-o", out, "--stop", "0.05"], env)
    wait_for(lambda: (out / "summary.json").exists() or proc.poll() is not None, what="summary")
    try:
        (os.killpg if group else os.kill)(proc.pid, sig)
    except ProcessLookupError:
        pass                                # it had ended already
    rc, err = finish(proc)
    assert "Exception ignored" not in err and "KeyboardInterrupt" not in err, err
    summary = json.loads((out / "summary.json").read_text())
    assert (rc, summary["status"]) in ((0, "ok"), (128 + sig, "ok"), (128 + sig, "interrupted")), err
    assert_consistent(folder_state(out), summary["t_end"])


@pytest.mark.slow
def test_ctrl_c_to_a_sweep_on_a_local_cluster(env, tmp_path):
    """Ctrl-C (to the process group) during a sweep on two worker processes: the workers
    stay quiet, the client says so once and exits 130."""
    out = tmp_path / "sweep"
    proc = start(["sweep", "teleop_foam", "--workers", "2", "--stop", "30", "--metrics", "none",
                  "--grid", "compensator.delta_c1=1e-4:2e-4:4", "-o", out], env)
    scratch = Path(env["TMPDIR"])             # the workers' local folders (a point runs there)
    wait_for(lambda: any(scratch.rglob("cosim_point_*/results.csv")), what="a point running")
    os.killpg(proc.pid, signal.SIGINT)
    rc, err = finish(proc)
    assert rc == 130, err
    assert err.count("interrupted by SIGINT") == 1, err
    for word in ("Traceback", "KeyboardInterrupt", "CancelledError"):
        assert word not in err, err


@pytest.mark.slow
def test_stop_signal_during_setup(env, tmp_path, slow_topology):
    """SIGINT while the FMUs initialise (an FMU that takes 2 s to leave initialisation):
    exit 130 once it has, no traceback, no FMU failure, no results."""
    out = tmp_path / "out"
    proc = start(["run", slow_topology, "-o", out, "--set", "slow.setup_time=2"], env)
    wait_for(lambda: (out / LOCK_NAME).exists(), what="the run to start")
    time.sleep(0.3)
    os.killpg(proc.pid, signal.SIGINT)
    rc, err = finish(proc)
    state = folder_state(out)
    assert rc == 130, err
    assert state["summary.json"]["status"] == "interrupted"
    assert state["summary.json"]["steps"] == 0 and state["results.csv"] is None
    assert "fmi2" not in err and "no results written" in err
    assert_tmp_clean(env)


@pytest.mark.slow
def test_second_sigint_aborts_at_once(env, tmp_path, slow_topology):
    """The first SIGINT waits for the step in progress (20 s); the second exits at once: well
    before that step could end, whatever the machine's load."""
    out = tmp_path / "out"
    step_time = 20.0
    proc = start(["run", slow_topology, "-o", out, "--set", f"slow.step_time={step_time}"], env)
    wait_for(lambda: (out / LOCK_NAME).exists(), what="the run to start")
    time.sleep(1.0)
    os.killpg(proc.pid, signal.SIGINT)
    time.sleep(0.3)
    t0 = time.monotonic()
    os.killpg(proc.pid, signal.SIGINT)
    rc, err = finish(proc)
    elapsed = time.monotonic() - t0
    print(f"exit {rc} {elapsed:.2f} s after the second SIGINT")
    assert rc == 130 and "SIGINT again: aborted" in err, err
    assert elapsed < step_time / 2
    state = folder_state(out)
    for name in ("results.csv", "energy.csv"):
        assert state[name] is None or state[name]["whole"]
    assert_tmp_clean(env)


# --------------------------------------------------------------------------- disk full
def test_disk_full_stops_the_run_with_whole_lines(env, small_fs):
    out = small_fs / "out"
    proc = start(["run", "teleop_foam", "-o", out, "--stop", "20"], env)
    rc, err = finish(proc)
    state = folder_state(out)
    assert rc == 3, err
    assert "No space left on device" in err
    assert f"{out / 'results.csv'}: recording failed" in err or \
        f"{out / 'energy.csv'}: recording failed" in err
    last = assert_consistent(state)
    assert 0 < last < 20
    summary = state["summary.json"]                     # valid JSON (it fitted) or absent
    assert summary is None or (summary["status"] == "failed"
                               and summary["error"]["type"] == "RecordingError")
    assert not any(p.name.endswith(".tmp") for p in out.iterdir())
    assert_tmp_clean(env)


@pytest.mark.parametrize("child", [True, False], ids=["formatter-child", "inline"])
def test_disk_full_in_both_writers(builtin_fmus, small_fs, monkeypatch, child):
    """The same guarantee whether the text is made by the formatter child or inline."""
    monkeypatch.setenv("COSIM_FMU_DIR", str(next(iter(builtin_fmus.values())).parent))
    system = load_topology("teleop_foam", stop=20.0)
    out = small_fs / "out"
    result = simulate(system, RunOptions(out_dir=out, format_child=child))
    state = folder_state(out)
    assert result.status == "failed" and isinstance(result.error, RecordingError)
    assert Path(result.error.path).name in ("results.csv", "energy.csv")
    assert "the file ends with the row at t = " in result.error.reason
    last = assert_consistent(state)
    assert f"t = {last:.15g} s" in result.error.reason


INLINE = ("import sys; from cosim.engine.execution import RunOptions, simulate; "
          "from cosim.engine.structure.topology import load_topology; "
          "r = simulate(load_topology('teleop_foam', stop=20.0), "
          "RunOptions(out_dir=sys.argv[1], format_child=False)); "
          "print(r.status, r.error, file=sys.stderr); sys.exit(3 if r.status == 'failed' else 0)")


def _file_size_limit():      # in the child, before exec: files may not grow past 1 MB
    import resource
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)          # EFBIG instead of a kill
    resource.setrlimit(resource.RLIMIT_FSIZE, (1 << 20, 1 << 20))


@pytest.mark.parametrize("writer", ["cosim run", "inline"])
def test_file_size_limit_stops_the_run_with_whole_lines(env, tmp_path, writer):
    """The same guarantee under a file-size limit (RLIMIT_FSIZE, no root needed): a write
    past 1 MB fails with EFBIG, whichever writer makes the text."""
    out = tmp_path / "out"
    args = (COSIM + ["run", "teleop_foam", "-o", str(out), "--stop", "20"] if writer == "cosim run"
            else [sys.executable, "-c", INLINE, str(out)])
    done = subprocess.run(args, env=env, capture_output=True, text=True, timeout=300,
                          preexec_fn=_file_size_limit)
    assert "Traceback" not in done.stderr, done.stderr
    state = folder_state(out)
    assert done.returncode == 3, done.stderr
    assert "File too large" in done.stderr and "energy.csv" in done.stderr
    last = assert_consistent(state)
    assert 0 < last < 20 and state["energy.csv"]["bytes"] <= 1 << 20
    assert_tmp_clean(env)


def test_formatter_child_survives_a_file_it_cannot_open(tmp_path):
    """A stream the formatter cannot open is answered at once with the reason; the child
    goes on serving the other streams and exits 0 at the end of its input."""
    from array import array
    from cosim.engine.observer import _csvformat as fmt
    good = tmp_path / "good.csv"
    good.write_text("time,y\n")
    frames = b""
    for sid, path in ((1, tmp_path / "missing" / "x.csv"), (2, good)):
        spec = json.dumps({"path": str(path), "width": 2, "plan": None, "group": None}).encode()
        frames += fmt.FRAME.pack(sid, 0, len(spec)) + spec
    rows = array("d", [0.0, 1.5, 0.1, 2.5]).tobytes()
    for sid in (1, 2):
        frames += fmt.FRAME.pack(sid, 1, len(rows)) + rows + fmt.FRAME.pack(sid, 2, 0)
    done = subprocess.run([sys.executable, "-I", "-S", fmt.__file__], input=frames,
                          capture_output=True, timeout=60)
    assert done.returncode == 0 and done.stderr == b""
    answers, out = {}, done.stdout
    while out:
        sid, code, n = fmt.ACK.unpack_from(out)
        answers[sid] = (code, out[fmt.ACK.size:fmt.ACK.size + n].decode())
        out = out[fmt.ACK.size + n:]
    assert answers[1][0] == 2 and "No such file or directory" in answers[1][1]   # ENOENT
    assert answers[2] == (0, "")
    assert good.read_text() == "time,y\n0,1.5\n0.1,2.5\n"


def test_relative_output_after_a_change_of_folder(builtin_fmus, tmp_path, monkeypatch):
    """The formatter child outlives a run and keeps the working folder it started in: a
    relative output folder of a later run, after ``chdir``, is still that run's own."""
    monkeypatch.setenv("COSIM_FMU_DIR", str(next(iter(builtin_fmus.values())).parent))
    system = load_topology("teleop_foam", stop=0.2)
    for folder in ("first", "second"):
        (tmp_path / folder).mkdir()
        monkeypatch.chdir(tmp_path / folder)
        assert simulate(system, RunOptions(out_dir=Path("out"), format_child=True)).ok
    for folder in ("first", "second"):
        state = folder_state(tmp_path / folder / "out")
        assert_consistent(state, 0.2)
        assert state["results.csv"]["rows"] == 201     # t_0 and 200 steps, in each folder


# --------------------------------------------------------------------------- one writer per folder
@pytest.mark.slow
def test_second_run_into_a_busy_folder_is_refused(env, tmp_path):
    out = tmp_path / "out"
    first = start(["run", "teleop_foam", "-o", out, "--stop", "600"], env)
    wait_for(lambda: lines(out / "results.csv") > 100, what="rows")
    second = start(["run", "teleop_foam", "-o", out, "--stop", "0.05"], env)
    rc2, err2 = finish(second)
    assert rc2 == 2, err2
    assert f"is being written by another cosim run (PID {first.pid})" in err2
    first.send_signal(signal.SIGTERM)
    rc1, _ = finish(first)
    state = folder_state(out)
    assert rc1 == 143
    assert_consistent(state, state["summary.json"]["t_end"])   # the first run's rows only
    assert state["results.csv"]["first_t"] == 0.0 and state["results.csv"]["rows"] > 100


@pytest.mark.slow
def test_stale_lock_of_a_killed_run_is_taken_over(env, tmp_path):
    out = tmp_path / "out"
    killed = start(["run", "teleop_foam", "-o", out, "--stop", "600"], env)
    wait_for(lambda: lines(out / "results.csv") > 100, what="rows")
    os.killpg(killed.pid, signal.SIGKILL)
    killed.communicate(timeout=60)
    assert (out / LOCK_NAME).read_text().strip() == str(killed.pid)
    rc, err = finish(start(["run", "teleop_foam", "-o", out, "--stop", "0.05"], env))
    state = folder_state(out)
    assert rc == 0, err
    assert f"took over the lock of PID {killed.pid}" in err
    assert_consistent(state, 0.05)
    assert state["results.csv"]["rows"] == 51 and state["summary.json"]["status"] == "ok"
    assert not state["lock"]


# --------------------------------------------------------------------------- FMU parameters
@pytest.mark.parametrize("setting, component, reason", [
    ("master.m=-1", "master", "parameter m = -1.0 must be > 0"),
    ("master.m=0", "master", "parameter m = 0.0 must be > 0"),
    ("joint.k_t=-1", "joint", "parameter k_t = -1.0 must be > 0"),
    ("operator.period=0", "operator", "parameter period = 0.0 must be > 0"),
])
def test_invalid_fmu_parameters_print_the_fmus_reason(builtin_fmus, tmp_path, capsys, monkeypatch,
                                                      setting, component, reason):
    monkeypatch.setenv("COSIM_FMU_DIR", str(next(iter(builtin_fmus.values())).parent))
    out = tmp_path / "out"
    code = main(["run", "teleop_foam", "-o", str(out), "--stop", "0.01", "--set", setting])
    _, err = capsys.readouterr()
    assert code == 3
    assert f"fmu error: component {component!r} [fmi2Error]:" in err and reason in err
    assert f"simulation failed at t = 0 s: component {component!r}" in err
    assert "partial results kept" not in err and "no results written" in err
    assert sorted(p.name for p in out.iterdir()) == ["summary.json"]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "failed" and reason in summary["error"]["message"]
