"""Foreign FMI 2.0 FMUs under ``cosim run``, value for value against fmpy.

The FMUs are written in C here (``tests/foreign/fmi2``: ``Stopper`` asks to
end the run at t = 0.37 s, refusing the step from there; ``Counter`` makes the
step to t = 9 s and then asks to stop; ``Ports`` has an input and an output of
every type), compiled with ``cc`` once per test session.
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from helpers import read_rows, run_cli as run

HERE = Path(__file__).parent


def _builder():
    spec = importlib.util.spec_from_file_location("foreign_fmi2_build",
                                                  HERE / "foreign" / "fmi2" / "build.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="session")
def foreign(tmp_path_factory) -> dict[str, Path]:
    build = _builder()
    if build.compiler() is None:
        pytest.skip("no C compiler 'cc' on PATH: the foreign test FMUs cannot be built")
    out = tmp_path_factory.mktemp("foreign_fmi2")
    return {name: build.build_fmu(name, out) for name in build.MODELS}


def fmpy_rows(result) -> list[tuple]:
    """fmpy's rows without the repeated last row it samples at a stop request."""
    rows = [tuple(r) for r in result.tolist()]
    while len(rows) > 1 and rows[-1] == rows[-2]:
        rows.pop()
    return rows


def assert_columns_equal(header, rows, result, prefix):
    """Every column fmpy recorded equals ours exactly (as text-read numbers)."""
    expected = fmpy_rows(result)
    assert len(rows) == len(expected)
    col = {name: k for k, name in enumerate(header)}
    for j, name in enumerate(result.dtype.names):
        k = col["time" if name == "time" else f"{prefix}.{name}"]
        ours = [float(r[k]) for r in rows]
        theirs = [float(e[j]) for e in expected]
        if name == "time":      # written with %.15g: the grid t0 + n h without round-off noise
            assert ours == pytest.approx(theirs, rel=0, abs=1e-12)
        elif result.dtype[name].kind == "f":
            # a single FMU steps by t_(n+1) - t_n as fmpy does: the same doubles to the last bit
            assert ours == theirs, name
        else:                   # Integer, Enumeration, Boolean: exactly, written as integers
            assert ours == theirs and all(r[k].lstrip("-").isdigit() for r in rows), name


def test_stop_request_ends_the_run_normally_as_fmpy(foreign, tmp_path, capsys):
    from fmpy import simulate_fmu
    code, out, err = run(capsys, "run", foreign["Stopper"], "-o", tmp_path / "o", "--no-progress")
    assert code == 0, err
    assert "ended at t = 0.37 s: stop requested by FMU ('Stopper')" in out
    header, rows = read_rows(tmp_path / "o" / "results.csv")
    assert header == ["time", "Stopper.x", "Stopper.steps"]
    assert len(rows) == 38 and rows[-1][0] == "0.37"           # every row up to and including 0.37 s
    assert [r[2] for r in rows] == [str(k) for k in range(38)]  # an Integer written as an integer
    assert_columns_equal(header, rows, simulate_fmu(str(foreign["Stopper"])), "Stopper")
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["status"] == "ok" and summary["t_end"] == pytest.approx(0.37, abs=1e-15)
    assert {k: v for k, v in summary["ended_by"].items() if k != "message"} == {
        "component": "Stopper", "function": "fmi2DoStep", "time": summary["t_end"],
        "last_successful_time": summary["t_end"], "reason": "stop requested by FMU"}


def test_stop_request_after_a_completed_step_keeps_its_row_as_fmpy(foreign, tmp_path, capsys):
    """fmi2Discard + fmi2Terminated with fmi2LastSuccessfulTime the step's end (Counter, as the
    Reference FMUs' Stair): the step's row is the last, at t = 9 s with counter = 10."""
    from fmpy import simulate_fmu
    code, out, err = run(capsys, "run", foreign["Counter"], "-o", tmp_path / "o", "--no-progress")
    assert code == 0, err
    assert "ended at t = 9 s: stop requested by FMU ('Counter')" in out
    header, rows = read_rows(tmp_path / "o" / "results.csv")
    assert rows[-1] == ["9", "9.0", "10"] and len(rows) == 46
    assert_columns_equal(header, rows, simulate_fmu(str(foreign["Counter"])), "Counter")
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["status"] == "ok" and summary["t_end"] == pytest.approx(9.0, abs=1e-12)
    ended = summary["ended_by"]
    assert (ended["component"], ended["function"]) == ("Counter", "fmi2DoStep")
    assert ended["time"] == pytest.approx(9.0, abs=1e-12) == ended["last_successful_time"]


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_completed_stop_in_a_network_off_the_output_interval(foreign, tmp_path, capsys, algorithm):
    """The other components make the same step; the row at the stop is written although
    outputs.interval (0.4 s) skips 9 s."""
    topo = {"name": "pair", "experiment": {"start": 0.0, "stop": 10.0, "step": 0.2,
                                           "algorithm": algorithm},
            "components": {"c": {"fmu": str(foreign["Counter"])}, "p": {"fmu": str(foreign["Ports"])}},
            "connections": [{"from": "c.x", "to": "p.r_in"}],
            "outputs": {"interval": 0.4, "variables": ["c.counter", "p.r_out"]}}
    path = tmp_path / "pair.json"
    path.write_text(json.dumps(topo))
    code, out, err = run(capsys, "run", path, "-o", tmp_path / "o", "--no-progress")
    assert code == 0, err
    header, rows = read_rows(tmp_path / "o" / "results.csv")
    assert [r[0] for r in rows[-2:]] == ["8.8", "9"] and rows[-1][1] == "10"
    lag = 0.2 if algorithm == "jacobi" else 0.0          # p.r_in = c.x at t_(n+1) or t_n
    assert float(rows[-1][2]) == pytest.approx(2 * (9.0 - lag) + 45)   # r_out = 2 r_in + n
    assert len((tmp_path / "o" / "energy.csv").read_text().splitlines()) == len(rows) + 1


def test_refusal_with_an_error_logged_is_a_failure(foreign, tmp_path, capsys):
    """fmi2Discard + fmi2Terminated after the FMU logged fmi2Error in that step: exit 3
    (PythonFMU reports fmi2Terminated after every refused step)."""
    code, _, err = run(capsys, "run", foreign["Stopper"], "--set", "Stopper.as_error=true",
                       "-o", tmp_path / "o", "--no-progress")
    assert code == 3
    assert "fmi2DoStep returned fmi2Discard at t = 0.37 s" in err and "[fmi2Error] stop requested" in err
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["status"] == "failed" and "ended_by" not in summary
    assert len(read_rows(tmp_path / "o" / "results.csv")[1]) == 38


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_stop_request_in_a_network_and_string_connection(foreign, tmp_path, capsys, algorithm):
    topo = {"name": "pair", "experiment": {"start": 0.0, "stop": 1.0, "step": 0.01,
                                           "algorithm": algorithm},
            "components": {"s": {"fmu": str(foreign["Stopper"])},
                           "a": {"fmu": str(foreign["Ports"]), "parameters": {}},
                           "b": {"fmu": str(foreign["Ports"])}},
            "connections": [{"from": "a.s_out", "to": "b.s_in"}, {"from": "a.i_out", "to": "b.i_in"},
                            {"from": "a.e_out", "to": "b.e_in"}, {"from": "a.b_out", "to": "b.b_in"}],
            "outputs": {"variables": ["s.x", "a.s_out", "b.s_out", "b.i_out", "b.b_out", "b.e_out"]}}
    path = tmp_path / "pair.json"
    path.write_text(json.dumps(topo))
    code, out, err = run(capsys, "run", path, "-o", tmp_path / "o", "--no-progress")
    assert code == 0, err
    header, rows = read_rows(tmp_path / "o" / "results.csv")
    assert rows[-1][0] == "0.37" and len(rows) == 38
    # b's String input is a's String output: at t_n b has stepped n times on a's texts
    a_s = [r[header.index("a.s_out")] for r in rows]
    assert a_s == [f'"hello", n={n}' for n in range(38)]
    lag = 0 if algorithm == "gauss-seidel" else 1
    for n, r in enumerate(rows):
        src = a_s[0] if n == 0 else a_s[n - lag]    # t_0: set in initialisation mode
        assert r[header.index("b.s_out")] == f'"{src}", n={n}'
    assert all(r[header.index("b.b_out")] == "0" for r in rows)   # not (not b_in): a Boolean as 0/1
    assert all(r[header.index("b.e_out")] in ("1", "2", "3") for r in rows)
    raw = (tmp_path / "o" / "results.csv").read_text().splitlines()[1]
    assert '"""hello"", n=0"' in raw                               # RFC 4180 quoting
    assert json.loads((tmp_path / "o" / "summary.json").read_text())["ended_by"]["component"] == "s"


def test_ports_alone_matches_fmpy_every_type(foreign, tmp_path, capsys):
    from fmpy import simulate_fmu
    from fmpy.fmi2 import FMU2Slave
    from fmpy import read_model_description, extract
    fmu = str(foreign["Ports"])
    code, _, err = run(capsys, "run", fmu, "-o", tmp_path / "o", "--no-progress")
    assert code == 0, err
    header, rows = read_rows(tmp_path / "o" / "results.csv")
    assert header == ["time", "Ports.r_out", "Ports.i_out", "Ports.b_out", "Ports.e_out",
                      "Ports.s_out"]
    assert [r[0] for r in rows] == ["0", "0.1", "0.2", "0.3", "0.4", "0.5"]   # DefaultExperiment
    assert_columns_equal(header, rows, simulate_fmu(fmu), "Ports")
    assert rows[2][2] == "8" and rows[2][3] == "1" and rows[2][4] == "2"   # integers, not 8.0
    # fmpy records no String; its FMU2Slave read after each step gives the same texts
    md = read_model_description(fmu)
    slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(fmu),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="p")
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    texts = [slave.getString([1])[0].decode()]
    for n in range(5):
        slave.doStep(n * 0.1, 0.1)
        texts.append(slave.getString([1])[0].decode())
    slave.terminate()
    slave.freeInstance()
    assert [r[5] for r in rows] == texts


def test_input_csv_matches_fmpy(foreign, tmp_path, capsys):
    from fmpy import simulate_fmu
    from fmpy.util import read_csv
    table = tmp_path / "in.csv"
    # a ramp with a jump at 0.2 s (repeated time) and discrete inputs changing on the grid
    # (fmpy adds a communication point at a discrete change between grid points)
    table.write_text("time,r_in,i_in,b_in,e_in\n0,0,1,0,1\n0.2,1,1,0,1\n0.2,2,5,1,3\n"
                     "0.3,2.5,6,1,3\n0.45,2.7,6,1,3\n0.5,3,7,1,2\n")
    fmu = str(foreign["Ports"])
    code, _, err = run(capsys, "run", fmu, "--input", table, "-o", tmp_path / "o",
                       "--no-progress")
    assert code == 0, err
    header, rows = read_rows(tmp_path / "o" / "results.csv")
    ref = simulate_fmu(fmu, input=read_csv(str(table)))
    assert_columns_equal(header, rows, ref, "Ports")
    assert len(set(float(r[1]) for r in rows)) == len(rows)      # the input did change r_out


def test_builtin_fmu_alone_with_input_matches_fmpy(builtin_fmus, tmp_path, capsys):
    from fmpy import simulate_fmu
    from fmpy.util import read_csv
    fmu = str(builtin_fmus["Environment"])
    table = tmp_path / "probe.csv"
    table.write_text("time,x,v\n0,0,0.05\n0.2,0.01,0.05\n0.4,0.02,0.05\n0.4,0.02,0\n")
    code, _, err = run(capsys, "run", fmu, "--input", table, "--stop", "0.5", "--step", "0.01",
                       "--set", "Environment.model=kelvin_voigt", "-o", tmp_path / "o",
                       "--no-progress")
    assert code == 0, err
    header, rows = read_rows(tmp_path / "o" / "results.csv")
    ref = simulate_fmu(fmu, input=read_csv(str(table)), stop_time=0.5, output_interval=0.01,
                       start_values={"model": "kelvin_voigt"})
    name = header[1].split(".")[0]
    assert_columns_equal(header, rows, ref, name)
    assert max(float(r[header.index(f"{name}.f_e")]) for r in rows) > 0   # it was in contact


def test_exported_network_fmu_runs_alone(builtin_dir, tmp_path, capsys):
    net = tmp_path / "Net.fmu"
    code, _, err = run(capsys, "export", "teleop_foam", "--format", "fmu", "-o", net,
                       "--stop", "0.05")
    assert code == 0, err
    code, out, err = run(capsys, "run", net, "-o", tmp_path / "o", "--no-progress")
    assert code == 0, err
    header, rows = read_rows(tmp_path / "o" / "results.csv")
    assert len(rows) == 51 and rows[-1][0] == "0.05"
    assert all(np.isfinite([float(x) for x in r]).all() for r in rows)


@pytest.mark.parametrize("src, dst, types", [("a.s_out", "b.r_in", ("String", "Real")),
                                             ("a.i_out", "b.s_in", ("Integer", "String"))])
def test_string_to_other_type_connection_is_refused(foreign, tmp_path, capsys, src, dst, types):
    topo = {"name": "bad", "experiment": {"start": 0.0, "stop": 0.1, "step": 0.1},
            "components": {"a": {"fmu": str(foreign["Ports"])}, "b": {"fmu": str(foreign["Ports"])}},
            "connections": [{"from": "a.r_out", "to": "b.r_in"}, {"from": src, "to": dst}]}
    topo["connections"] = topo["connections"][1:]
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(topo))
    code, _, err = run(capsys, "run", path, "-o", tmp_path / "o", "--no-progress")
    assert code == 2
    assert f"$.connections[0].from: type mismatch: {src} is {types[0]} but {dst} is {types[1]}" in err
    assert "Traceback" not in err and not (tmp_path / "o").exists()


def test_string_connection_refused_by_the_engine_too(foreign):
    """A System built without the loader (Python API) gets the same refusal from the bus."""
    from cosim.engine.errors import ConfigurationError
    from cosim.engine.execution import RunOptions, simulate
    from cosim.engine.structure.system import (Component, Connection, Experiment, OutputSpec,
                                               System, VarRef)
    sy = System("bad", Experiment(0.0, 0.1, 0.1, "gauss-seidel"),
                {n: Component(n, foreign["Ports"], {}) for n in "ab"},
                (Connection((VarRef("a", "s_out"),), VarRef("b", "r_in")),), (), (),
                OutputSpec(None, ()))
    with pytest.raises(ConfigurationError, match=r"connections\[0\]: cannot connect a.s_out "
                                                 r"\(String\) to b.r_in \(Real\)"):
        simulate(sy, RunOptions(None))


@pytest.mark.parametrize("text, where", [
    ("time,r_in\n0,1\n0.1,zz\n", "row 3, column 'r_in': 'zz' is not a number"),
    ("time,r_inn\n0,1\n", "row 1, column 'r_inn': not an input of the FMU; did you mean 'r_in'"),
    ("t,r_in\n0,1\n", "row 1, column 't': the first column must be 'time'"),
    ("time,r_in\n0.2,1\n0.1,2\n", "row 3, column 'time': time 0.1 s is before the row above"),
    ("time,r_in\n0,1,2\n", "row 2: 3 values, the header has 2"),
    ("time,s_in\n0,1\n", "row 1, column 's_in': a String input cannot be read"),
    ("time,r_in\n0,nan\n", "row 2, column 'r_in': 'nan' is not a finite number"),
])
def test_bad_input_file_exit_2_names_file_row_column(foreign, tmp_path, capsys, text, where):
    table = tmp_path / "in.csv"
    table.write_text(text)
    code, _, err = run(capsys, "run", foreign["Ports"], "--input", table, "-o", tmp_path / "o")
    assert code == 2
    assert f"--input: {table}, {where}" in err
    assert "Traceback" not in err


@pytest.mark.parametrize("memory", [True, False])
def test_python_api_gives_integers_and_texts(foreign, tmp_path, memory):
    import cosim
    from cosim.api import simulate
    system = cosim.load_system(str(foreign["Ports"]))
    res = simulate(system, out=tmp_path / "o", memory=memory, plots=False)
    table = res.results
    assert table.dtype["Ports.i_out"].kind == "i" and table.dtype["Ports.s_out"].kind == "O"
    assert table["Ports.i_out"].tolist() == [6, 7, 8, 9, 10, 11]
    assert table["Ports.b_out"].tolist() == [1] * 6
    assert table["Ports.s_out"].tolist() == [f'"hello", n={n}' for n in range(6)]
    assert table["Ports.r_out"].tolist() == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]


def edited(fmu: Path, out: Path, pattern: bytes, replacement: bytes) -> Path:
    """A copy of ``fmu`` at ``out`` whose modelDescription.xml has ``pattern`` replaced."""
    import re
    import zipfile
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(out, "w") as dst:
        for item in src.infolist():
            data = src.read(item.filename)
            if item.filename == "modelDescription.xml":
                data, n = re.subn(pattern, replacement, data)
                assert n == 1
            dst.writestr(item, data)
    return out


def test_without_default_experiment_the_grid_is_fmpys(foreign, tmp_path, capsys):
    from fmpy import simulate_fmu
    bare = edited(foreign["Ports"], tmp_path / "Bare.fmu", rb"\s*<DefaultExperiment[^>]*/>", b"")
    code, _, err = run(capsys, "run", bare, "-o", tmp_path / "o", "--no-progress")
    assert code == 0, err
    header, rows = read_rows(tmp_path / "o" / "results.csv")
    assert len(rows) == 501 and rows[-1][0] == "1"        # stop 1 s, fmpy's auto_interval 2 ms
    assert_columns_equal(header, rows, simulate_fmu(str(bare)), "Ports")


def test_the_fmus_step_is_doubled_to_at_most_1000_steps_as_fmpy(foreign, tmp_path, capsys):
    from fmpy import simulate_fmu
    long = edited(foreign["Counter"], tmp_path / "Long.fmu", rb'stopTime="10.0" stepSize="0.2"',
                  b'stopTime="100" stepSize="0.01"')
    code, out, err = run(capsys, "run", long, "-o", tmp_path / "o", "--no-progress")
    assert code == 0, err
    assert "base step 0.16 s" in out                       # 0.01 doubled four times: 625 steps
    header, rows = read_rows(tmp_path / "o" / "results.csv")
    # the stop request's row: t_57 = 57 h on fmpy's grid, x = t, counter = 1 + floor(t)
    assert rows[-1] == [format(57 * 0.16, ".15g"), repr(57 * 0.16), "10"]
    assert_columns_equal(header, rows, simulate_fmu(str(long)), "Counter")
    code, out, err = run(capsys, "run", long, "--step", "0.01", "-o", tmp_path / "p",
                         "--no-progress")                  # a step given is kept, as in fmpy
    assert code == 0 and "base step 0.01 s" in out


def test_a_stop_off_the_grid_shortens_the_last_step_as_fmpy(foreign, tmp_path, capsys):
    from fmpy import simulate_fmu
    code, out, err = run(capsys, "run", foreign["Counter"], "--stop", "1", "--step", "0.3",
                         "-o", tmp_path / "o", "--no-progress")
    assert code == 0, err
    header, rows = read_rows(tmp_path / "o" / "results.csv")
    assert [r[0] for r in rows] == ["0", "0.3", "0.6", "0.9", "1"]
    assert_columns_equal(header, rows, simulate_fmu(str(foreign["Counter"]), stop_time=1,
                                                    output_interval=0.3), "Counter")
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["t_end"] == 1.0 and summary["steps"] == 4 and "ended_by" not in summary


def test_a_stop_off_the_grid_of_a_fixed_step_fmu_ends_before_it_as_fmpy(foreign, tmp_path, capsys):
    from fmpy import simulate_fmu
    fixed = edited(foreign["Counter"], tmp_path / "Fixed.fmu",
                   rb'canHandleVariableCommunicationStepSize="true"',
                   b'canHandleVariableCommunicationStepSize="false"')
    code, out, err = run(capsys, "run", fixed, "--stop", "1", "--step", "0.3", "-o", tmp_path / "o",
                         "--no-progress")
    assert code == 0, err
    assert "the run ends at 0.9" in err and "canHandleVariableCommunicationStepSize is false" in err
    header, rows = read_rows(tmp_path / "o" / "results.csv")
    assert rows[-1][0] == "0.9"
    assert_columns_equal(header, rows, simulate_fmu(str(fixed), stop_time=1, output_interval=0.3),
                         "Counter")


@pytest.mark.parametrize("experiment, where", [
    (b'stopTime="10.0" stepSize="-0.2"', "Bad.fmu: DefaultExperiment stepSize: -0.2 must be > 0"),
    (b'startTime="20" stopTime="10.0" stepSize="0.2"', "Bad.fmu: DefaultExperiment stopTime: "),
])
def test_a_bad_default_experiment_names_the_fmus_attribute(foreign, tmp_path, capsys, experiment,
                                                           where):
    bad = edited(foreign["Counter"], tmp_path / "Bad.fmu", rb'startTime="0" stopTime="10.0" '
                 rb'stepSize="0.2"', b'startTime="0" ' + experiment if b"startTime" not in experiment
                 else experiment)
    code, _, err = run(capsys, "run", bad, "-o", tmp_path / "o", "--no-progress")
    assert code == 2 and where in err, err
    assert "$." not in err and "Traceback" not in err


def test_a_slower_component_that_stops_is_waited_for(foreign, tmp_path, capsys):
    """Counter at 1 s steps (five base steps): its step to 9 s asks to stop, the faster
    component steps on to 9 s, where the run ends."""
    topo = {"name": "pair", "experiment": {"start": 0.0, "stop": 10.0, "step": 0.2},
            "components": {"c": {"fmu": str(foreign["Counter"]), "step": 1.0},
                           "p": {"fmu": str(foreign["Ports"])}},
            "outputs": {"variables": ["c.counter", "p.r_out"]}}
    path = tmp_path / "pair.json"
    path.write_text(json.dumps(topo))
    code, out, err = run(capsys, "run", path, "-o", tmp_path / "o", "--no-progress")
    assert code == 0, err
    header, rows = read_rows(tmp_path / "o" / "results.csv")
    assert rows[-1][:2] == ["9", "10"] and len(rows) == 46
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["t_end"] == pytest.approx(9.0) == summary["ended_by"]["time"]
