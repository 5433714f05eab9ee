"""Our FMUs fail safe in a plain C host: a status, never a crash (FMI 2.0 state machine).

``tests/chost/fail_host.c`` drives one FMU through a script of FMI calls, from one or several
threads, and prints each call's status. After a failure (a value that overflows, a NaN input,
an invalid parameter, an FMU state that is not one) the loader answers as FMI 2.0 says: the
failing call returns fmi2Error or fmi2Discard, later calls that the standard does not allow
return fmi2Error without running the FMU's Python code, fmi2Reset brings the instance back,
and the host process exits 0.
"""

from __future__ import annotations

import math
import re
import subprocess
import zipfile
from pathlib import Path

import pytest
from fmpy import read_model_description

from cosim.teleop import fmu_loader

CHOST = Path(__file__).parent / "chost"
OK, DISCARD, ERROR = 0, 2, 3
needs_cc = pytest.mark.skipif(fmu_loader.find_compiler() is None, reason="no C compiler")


@pytest.fixture(scope="module")
def fail_host(tmp_path_factory) -> Path:
    target = tmp_path_factory.mktemp("chost") / "fail_host"
    proc = subprocess.run([fmu_loader.find_compiler(), "-O2", "-Wall", "-o", str(target),
                           str(CHOST / "fail_host.c"), "-ldl", "-lpthread"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return target


class Fmu:
    """An extracted FMU: its folder, identifier, GUID and value references by name."""

    def __init__(self, fmu: Path, where: Path) -> None:
        where.mkdir(parents=True, exist_ok=True)
        with zipfile.ZipFile(fmu) as zf:
            zf.extractall(where)
        md = read_model_description(str(fmu))
        self.folder, self.model, self.guid = where, md.coSimulation.modelIdentifier, md.guid
        self.vr = {v.name: v.valueReference for v in md.modelVariables}


@pytest.fixture(scope="module")
def fmus(builtin_fmus, tmp_path_factory) -> dict[str, Fmu]:
    root = tmp_path_factory.mktemp("failfmus")
    return {name: Fmu(path, root / name) for name, path in builtin_fmus.items()}


def run(fail_host: Path, fmu: Fmu, script: str, tmp_path: Path) -> tuple[list[tuple], str]:
    """Run the script; ``([(line, status, values)], stderr + stdout)``; asserts the host exited
    0 (a ``parallel`` line's statuses are in the text, ``slot K status S``)."""
    path = tmp_path / "script.txt"
    path.write_text(script)
    proc = subprocess.run([str(fail_host), str(fmu.folder), fmu.model, fmu.guid, str(path)],
                          capture_output=True, text=True, timeout=120,
                          env={"PATH": "/usr/bin:/bin", "HOME": str(tmp_path)})
    assert proc.returncode == 0, (proc.returncode, proc.stdout[-2000:], proc.stderr[-2000:])
    rows = []
    for line in proc.stdout.splitlines():
        m = re.match(r"(.*?) -> status (-?\d+)(.*)", line)
        if m:
            rows.append((m[1], int(m[2]), [float(x) for x in m[3].split()]))
    return rows, proc.stderr + proc.stdout


START = "instantiate a\nsetup\nenter\nexit\n"


@needs_cc
def test_an_output_that_overflows_is_an_error_and_later_calls_are_refused(fail_host, fmus, tmp_path):
    env = fmus["Environment"]
    x, v, outs = env.vr["x"], env.vr["v"], " ".join(str(env.vr[n]) for n in ("f_e", "E", "d"))
    rows, err = run(fail_host, env, START + f"set {x} 1e-3 {v} 0\nstep 0 1e-3\nget {outs}\n"
                    f"set {x} 1e170\nget {outs}\nrepeat 500 get {outs}\nrepeat 500 set {x} 1e-3\n"
                    f"repeat 500 step 1e-3 1e-3\nreset\n" + START.split("\n", 1)[1] +
                    f"set {x} 1e-3 {v} 0\nstep 0 1e-3\nget {outs}\nfree\n", tmp_path)
    status = [s for _, s, _ in rows]
    assert status == [OK] * 8 + [ERROR] * 4 + [OK] * 8, rows
    first, overflow, after = rows[6][2], rows[8][2], rows[18][2]
    assert all(map(math.isfinite, first)) and first == after        # reset: as new
    assert all(math.isnan(y) for y in overflow)                     # fmi2Error: values unusable
    assert "get_real failed: OverflowError" in err
    assert "fmi2SetReal refused (fmi2Error): after fmi2GetReal" in err
    assert "further errors of this instance are not logged" in err  # 500 reads, 11 messages
    assert err.count("get_real failed") <= 11                       # the failure + 10 repeats


@needs_cc
def test_a_nan_input_discards_the_step_then_fmi2_allows_only_reads_and_a_restored_state(
        fail_host, fmus, tmp_path):
    ctrl = fmus["TeleopController"]
    x_s, f_m = ctrl.vr["x_s"], ctrl.vr["f_m"]
    rows, err = run(fail_host, ctrl, START + f"set {x_s} 1e-3\nstep 0 1e-3\ngetstate\n"
                    f"get {f_m}\nset {x_s} nan\nstep 1e-3 1e-3\nget {f_m}\nstep 1e-3 1e-3\n"
                    f"set {x_s} 1e-3\nsetstate\nget {f_m}\nstep 1e-3 1e-3\nfree\n", tmp_path)
    by_call = [(line, s) for line, s, _ in rows]
    assert by_call[8:] == [(f"set {x_s} nan", OK), ("step 1e-3 1e-3", DISCARD), (f"get {f_m}", OK),
                           ("step 1e-3 1e-3", ERROR), (f"set {x_s} 1e-3", ERROR),
                           ("setstate", OK), (f"get {f_m}", OK), ("step 1e-3 1e-3", OK),
                           ("free", OK)], rows
    assert rows[7][2] == rows[10][2] == rows[14][2]                  # the NaN reached no output
    assert "input x_s = nan is not finite" in err
    assert "fmi2DoStep refused (fmi2Error): after fmi2DoStep, the step failed (fmi2Discard)" in err


@needs_cc
def test_an_invalid_parameter_is_an_error_not_fatal_and_the_instance_can_be_freed(
        fail_host, fmus, tmp_path):
    comp = fmus["FrictionCompensator"]
    rows, err = run(fail_host, comp, f"instantiate a\nsetup\nset {comp.vr['k_c1']} -5\nenter\n"
                    "exit\nstep 0 1e-3\nfree\n", tmp_path)
    assert [s for _, s, _ in rows] == [OK, OK, OK, OK, ERROR, ERROR, OK], rows
    assert "k_c1 = -5.0 must be >= 0" in err


@needs_cc
def test_a_python_exception_inside_pythonfmu_breaks_only_that_instance(fail_host, fmus, tmp_path):
    """fmi2DeSerializeFMUstate of foreign bytes raises inside pythonfmu (fmi2Fatal there): the
    host gets fmi2Error, the instance is never called again, fmi2Reset makes a new one."""
    joint = fmus["TendonJoint"]
    q1 = joint.vr["q1"]
    rows, err = run(fail_host, joint, START + "badstate\nstep 0 1e-3\n"
                    f"repeat 100 get {q1}\nreset\n" + START.split("\n", 1)[1] +
                    f"step 0 1e-3\nget {q1}\nfree\n", tmp_path)
    assert [s for _, s, _ in rows] == [OK] * 4 + [ERROR, ERROR, ERROR, OK, OK, OK, OK, OK, OK,
                                                  OK], rows
    assert "this instance is not called again (fmi2Reset makes a new one)" in err
    assert math.isfinite(rows[-2][2][0])


@needs_cc
def test_calls_from_a_second_thread_and_instances_stepping_in_parallel(fail_host, fmus, tmp_path):
    """Python is started from the main thread; later calls come from other threads, four
    instances step at once from four threads: same numbers as one after the other."""
    joint = fmus["TendonJoint"]
    f_a, q1 = joint.vr["f_a"], joint.vr["q1"]
    start = "".join(f"use {k}\ninstantiate j{k}\nsetup\nenter\nexit\n" for k in range(4))
    reads = "".join(f"use {k}\nget {q1}\n" for k in range(4))
    rows, text = run(fail_host, joint, start + f"parallel 300 1e-4 {f_a} 20\n" + reads +
                     f"use 0\nthread set {f_a} 20\nthread step 0.03 1e-4\nthread get {q1}\n",
                     tmp_path)
    assert all(s == OK for _, s, _ in rows), rows
    assert re.search(r"-> slot 0 status 0 slot 1 status 0 slot 2 status 0 slot 3 status 0\n",
                     text), text
    finals = [vals[0] for line, _, vals in rows if line == f"get {q1}"]
    assert len(finals) == 4 and len(set(finals)) == 1 and finals[0] != 0   # all alike, moved
    seq, _ = run(fail_host, joint, START + "".join(
        f"set {f_a} 20\nstep {k * 1e-4!r} 1e-4\n" + (f"get {q1}\n" if k == 299 else "")
        for k in range(301)) + f"get {q1}\n", tmp_path)
    gets = [vals[0] for line, _, vals in seq if line.startswith("get")]
    assert gets == [finals[0], rows[-1][2][0]]                      # bit for bit
