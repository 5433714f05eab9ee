"""A foreign FMI 3.0 FMU with an output of every type under ``cosim run``, against fmpy.

``Types3`` (``tests/foreign/fmi3/types3.c``) is written in C here and compiled
with ``cc`` once per test session: String, Binary, a Float64 array, Float32,
Int8 ... UInt64, Boolean and Enumeration outputs, a String, an array and a
Float32 input, and a parameter that makes it request the stop.
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from helpers import read_rows, run_cli as run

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
    # the Float32 value after step 1, (float)(f32_in + 1/3) with f32_in's start 0.1, as a double
    assert rows[1][5] == repr(float(np.float32(np.float32(0.1) + 1 / 3.0)))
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


def _fmi3_table() -> list[dict]:
    """The FMI 3.0 table of docs/foreign-fmus.md: one dict per row, keyed by its header."""
    text = (HERE.parent / "docs" / "foreign-fmus.md").read_text(encoding="utf-8")
    lines = text[text.index("| FMI 3.0 type |"):].splitlines()
    header = [c.strip() for c in lines[0].strip("|").split("|")]
    rows = []
    for line in lines[2:]:
        if not line.startswith("|"):
            break
        rows.append(dict(zip(header, (c.strip() for c in line.strip("|").split("|")))))
    return rows


def test_the_fmi3_table_of_the_docs_is_what_cosim_does(types3, tmp_path, capsys):
    """Each row's "seen as", "recorded by default", "connects" and "fmpy records it" against
    Types3 (one output per FMI 3.0 type; Clock is not in it)."""
    import re
    import cosim
    from fmpy import read_model_description
    from cosim.engine.fmi.v3 import ENGINE_TYPES
    from cosim.engine.structure.topology import TopologyError
    code, _, err = run(capsys, "run", types3, "-o", tmp_path / "o", "--no-progress")
    assert code == 0, err
    header, _ = read_rows(tmp_path / "o" / "results.csv")
    fmpy_names, _ = fmpy_run(types3)
    fmpy_names = fmpy_names.dtype.names
    outputs = [v for v in read_model_description(str(types3)).modelVariables
               if v.causality == "output"]
    checked = set()
    for row in _fmi3_table():
        kinds = re.findall(r"`(\w+)`", row["FMI 3.0 type"])
        is_array = row["FMI 3.0 type"].startswith("an array")
        for v in outputs:
            if bool(v.dimensions) != is_array or (not is_array and v.type not in kinds):
                continue
            checked.add(v.name)
            if not is_array:
                assert row["seen as"] == ENGINE_TYPES.get(v.type, "none"), v.type
            names = [f"Types3.{v.name}[{k}]" for k in (1, 2, 3)] if is_array else [f"Types3.{v.name}"]
            assert all(n in header for n in names) == row["recorded by default"].startswith("yes")
            assert (v.name in fmpy_names) == row["fmpy records it"].startswith("yes"), v.name
            source = f"a.{v.name}[1]" if is_array else f"a.{v.name}"
            target = {"String": "b.s_in", "Boolean": "b.b_in", "Enumeration": "b.e_in"}.get(
                v.type, "b.f32_in" if v.type.startswith("Float") else "b.i_in")
            topo = {"name": "t", "experiment": {"start": 0, "stop": 0.1, "step": 0.1},
                    "components": {"a": {"fmu": str(types3)}, "b": {"fmu": str(types3)}},
                    "connections": [{"from": source, "to": target}]}
            try:
                cosim.load_system(topo)
                connects = True
            except TopologyError:
                connects = False
            assert connects == row["connects"].startswith("yes"), v.name
    assert checked == {v.name for v in outputs}      # every output of Types3 has its row


def test_an_array_parameter_element_set_as_fmpy_sets_the_array(types3, tmp_path, capsys):
    code, _, err = run(capsys, "run", types3, "--set", "Types3.gains[2]=3", "-o", tmp_path / "o",
                       "--no-progress")
    assert code == 0, err
    header, rows = read_rows(tmp_path / "o" / "results.csv")
    result, _ = fmpy_run(types3, start_values={"gains": [1.0, 3.0]})
    assert_as_fmpy(header, rows, result)
    assert rows[0][header.index("Types3.vec[2]")] == "12.0"       # 2 u2[2] gains[2] = 2 * 2 * 3


def test_fmi3_inputs_from_a_table_as_fmpy(types3, tmp_path, capsys):
    """A continuous Float32 input interpolated, an Int32 input held, as fmpy.simulation.Input."""
    from fmpy.util import read_csv
    table = tmp_path / "in.csv"
    table.write_text("time,f32_in,i_in\n0,0,1\n0.3,0.7,1\n0.3,1.5,4\n1,2,5\n")   # jump on the grid
    code, _, err = run(capsys, "run", types3, "--input", table, "-o", tmp_path / "o",
                       "--no-progress")
    assert code == 0, err
    header, rows = read_rows(tmp_path / "o" / "results.csv")
    result, _ = fmpy_run(types3, input=read_csv(str(table)))
    assert_as_fmpy(header, rows, result)
    bad = tmp_path / "bad.csv"
    bad.write_text("time,u2\n0,1\n")
    code, _, err = run(capsys, "run", types3, "--input", bad, "-o", tmp_path / "p")
    assert code == 2 and "column 'u2': an array input cannot be read from an input file" in err
