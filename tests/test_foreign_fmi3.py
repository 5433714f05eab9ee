"""A foreign FMI 3.0 FMU with an output of every type under ``cosim run``, against fmpy.

``Types3`` (``tests/foreign/fmi3/types3.c``) is written in C here and compiled
with ``cc`` once per test session: String, Binary, a Float64 array, Float32,
Int8 ... UInt64, Boolean and Enumeration outputs, a String, an array and a
Float32 input, and a parameter that makes it request the stop.
"""

from __future__ import annotations

import csv
import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from cosim.cli.main import main

HERE = Path(__file__).parent


@pytest.fixture(scope="session")
def types3(tmp_path_factory) -> Path:
    spec = importlib.util.spec_from_file_location("foreign_fmi3_build",
                                                  HERE / "foreign" / "fmi3" / "build.py")
    build = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(build)
    if build.compiler() is None:
        pytest.skip("no C compiler 'cc' on PATH: the foreign test FMUs cannot be built")
    return build.build_fmu(tmp_path_factory.mktemp("foreign_fmi3"), model="Types3")


def run(capsys, *argv) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def read_rows(path: Path) -> tuple[list[str], list[list[str]]]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], rows[1:]


def fmpy_run(fmu: Path, **kwargs):
    """fmpy's result and the texts of ``s_out`` its slave gives after each step."""
    from fmpy import simulate_fmu
    texts = []

    def after_step(time, recorder):
        texts.append(recorder.fmu.getString([1])[0])
        return True
    return simulate_fmu(str(fmu), step_finished=after_step, **kwargs), texts


def assert_as_fmpy(header, rows, result, prefix="Types3"):
    """Every value fmpy recorded equals ours: same rows, arrays element by element."""
    col = {name: k for k, name in enumerate(header)}
    assert len(rows) == len(result)
    assert [float(r[0]) for r in rows] == pytest.approx(result["time"].tolist(), rel=0, abs=1e-12)
    for name in result.dtype.names[1:]:
        values = result[name]
        if values.ndim == 2:       # an array: our columns y[1], y[2], ...
            for j in range(values.shape[1]):
                ours = [float(r[col[f"{prefix}.{name}[{j + 1}]"]]) for r in rows]
                assert ours == values[:, j].tolist(), f"{name}[{j + 1}]"
        elif values.dtype.kind == "f":
            assert [float(r[col[f"{prefix}.{name}"]]) for r in rows] == values.tolist(), name
        else:                      # Int8 ... UInt64, Enumeration, Boolean: written as integers
            ours = [r[col[f"{prefix}.{name}"]] for r in rows]
            assert ours == [str(int(v)) for v in values.tolist()], name


def test_every_fmi3_type_recorded_as_fmpy(types3, tmp_path, capsys):
    code, out, err = run(capsys, "run", types3, "-o", tmp_path / "o", "--no-progress")
    assert code == 0, err
    assert "not recorded: bin (Binary)" in err and "Traceback" not in err
    header, rows = read_rows(tmp_path / "o" / "results.csv")
    assert header == ["time", "Types3.s_out", "Types3.vec[1]", "Types3.vec[2]", "Types3.vec[3]",
                      "Types3.f32", "Types3.i8", "Types3.u8", "Types3.i16", "Types3.u16",
                      "Types3.i32", "Types3.u32", "Types3.i64", "Types3.u64", "Types3.b",
                      "Types3.e"]
    result, texts = fmpy_run(types3)
    assert_as_fmpy(header, rows, result)
    assert rows[1][5] == "0.4333333373069763"           # the Float32 value, exactly as a double
    # fmpy records no String; its slave's texts after each step are ours
    assert [r[1] for r in rows[1:]] == texts and rows[0][1] == '"hi", n=0'


def test_fmi3_stop_request_keeps_the_row_of_its_step(types3, tmp_path, capsys):
    code, out, err = run(capsys, "run", types3, "--set", "Types3.stop_n=4", "-o", tmp_path / "o",
                         "--no-progress")
    assert code == 0, err
    assert "ended at t = 0.4 s: stop requested by FMU ('Types3')" in out
    header, rows = read_rows(tmp_path / "o" / "results.csv")
    result, _ = fmpy_run(types3, start_values={"stop_n": 4})
    assert rows[-1][0] == "0.4" and len(rows) == 5
    assert_as_fmpy(header, rows, result)
    ended = json.loads((tmp_path / "o" / "summary.json").read_text())["ended_by"]
    assert ended["component"] == "Types3" and ended["function"] == "fmi3DoStep"
    assert ended["time"] == pytest.approx(0.4, abs=1e-15)


def test_fmi3_strings_and_array_elements_connect(types3, tmp_path, capsys):
    topo = {"name": "pair3", "experiment": {"start": 0, "stop": 0.3, "step": 0.1},
            "components": {"a": {"fmu": str(types3)}, "b": {"fmu": str(types3)}},
            "connections": [{"from": "a.vec[1]", "to": "b.u2[2]"}, {"from": "a.s_out", "to": "b.s_in"},
                            {"from": "a.f32", "to": "b.f32_in"}],
            "outputs": {"variables": ["a.vec[1]", "b.vec[1]", "b.vec[2]", "b.s_out", "a.f32", "b.f32"]}}
    path = tmp_path / "pair3.json"
    path.write_text(json.dumps(topo))
    code, _, err = run(capsys, "run", path, "-o", tmp_path / "o", "--no-progress")
    assert code == 0, err
    header, rows = read_rows(tmp_path / "o" / "results.csv")
    for n, r in enumerate(rows):     # Gauss-Seidel: b steps on a's values at t_(n+1)
        a_vec1, b_vec1, b_vec2, b_s, a_f32, b_f32 = r[1:]
        assert float(b_vec1) == 1.0 + n                       # u2[1] kept its start value 1
        assert float(b_vec2) == 2 * float(a_vec1)             # u2[2] = a.vec[1]
        assert b_s == f'""hi", n={n}", n={n}'                  # s_in = a.s_out
        assert float(b_f32) == float(np.float32(float(a_f32) + n / 3.0))   # f32_in = a.f32


def test_fmi3_array_whole_or_binary_named_in_a_topology_is_refused(types3, tmp_path, capsys):
    topo = {"name": "bad", "experiment": {"start": 0, "stop": 0.1, "step": 0.1},
            "components": {"a": {"fmu": str(types3)}},
            "outputs": {"variables": ["a.vec", "a.bin"]}}
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(topo))
    code, _, err = run(capsys, "run", path, "-o", tmp_path / "o", "--no-progress")
    assert code == 2 and "Traceback" not in err
    assert "a.vec is a Float64 array variable" in err and "give its elements, a.vec[1], ..." in err
    assert "a.bin is a Binary variable" in err and "docs/foreign-fmus.md#value-types" in err
