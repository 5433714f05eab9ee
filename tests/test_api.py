"""The Python API (``cosim.run``, ``check``, ``load``, ``sweep``): the CLI's numbers, no files, its errors.

Runs use the session's built-in FMUs and short stop times. "The same numbers"
is checked on the text the CSV files hold: each value formatted the way
results.csv formats it (``%.15g`` for the time, ``repr`` for every value)
must be the file's line, byte for byte, and the parsed file must equal the
arrays exactly.
"""

from __future__ import annotations

import csv
import json
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

import cosim
from cosim.cli import main
from cosim.engine.structure.topology import TopologyError


DOCS = Path(__file__).resolve().parents[1] / "docs" / "api.md"


def csv_text(arr: np.ndarray) -> str:
    """A structured array as results.csv / energy.csv text (engine/observer/_csvformat.py)."""
    lines = [",".join(arr.dtype.names)]
    for row in arr.tolist():
        lines.append(",".join(["%.15g" % row[0]] + ["%r" % v for v in row[1:]]))
    return "\n".join(lines) + "\n"


def parsed(path: Path) -> tuple[list[str], np.ndarray]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], np.array([[float(x) for x in r] for r in rows[1:]])


@pytest.fixture(scope="module")
def cli_foam(tmp_path_factory, builtin_fmus) -> Path:
    """``cosim run teleop_foam --stop 1.0 -o DIR --plots``: the reference files (those of ``cosim.run(out=...)``)."""
    folder = tmp_path_factory.mktemp("cli_foam")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("COSIM_FMU_DIR", str(next(iter(builtin_fmus.values())).parent))
        assert main(["run", "teleop_foam", "--stop", "1.0", "-o", str(folder), "--no-progress",
                     "--plots"]) == 0
    return folder


@pytest.fixture()
def clean_dirs(tmp_path, monkeypatch):
    """An empty current directory and an empty temporary folder (TMPDIR) to watch."""
    cwd, tmp = tmp_path / "cwd", tmp_path / "tmp"
    cwd.mkdir()
    tmp.mkdir()
    monkeypatch.chdir(cwd)
    monkeypatch.setattr(tempfile, "tempdir", str(tmp))
    return cwd, tmp


# --------------------------------------------------------------------------- run
def test_run_gives_the_cli_numbers_and_writes_nothing(cli_foam, builtin_dir, clean_dirs, capfd):
    capfd.readouterr()
    r = cosim.run("teleop_foam", stop=1.0)
    cwd, tmp = clean_dirs
    assert list(cwd.iterdir()) == [] and list(tmp.iterdir()) == []
    assert capfd.readouterr() == ("", "")                    # nothing printed
    assert r.ok and r.out is None and r.summary["files"] is None            # docs/api.md
    for table, name in ((r.results, "results.csv"), (r.energy, "energy.csv")):
        text = (cli_foam / name).read_text()
        assert csv_text(table) == text                         # byte for byte
        header, values = parsed(cli_foam / name)
        assert list(table.dtype.names) == header
        got = np.column_stack([table[h] for h in header])
        assert np.array_equal(got, values, equal_nan=True)     # the parsed floats, exactly
    assert len(r.results) == 1001 and r.results["time"][-1] == 1.0
    assert r.results["time"][9] == 0.009 != 9 * 0.001         # the file's time, not t_0 + 9 h
    summary = json.loads((cli_foam / "summary.json").read_text())
    for key in ("passivity", "bonds", "t_end", "steps", "status", "algorithm", "name"):
        assert r.summary[key] == summary[key], key
    assert r.verdicts == {"figure5": "passive"}
    # the energy column the passivity margin is made of: E + e0, to the bit
    e0 = r.summary["passivity"]["figure5"]["e0"]
    assert np.array_equal(r.energy["figure5.margin"], r.energy["figure5.E"] + e0)
    assert r.energy["figure5.margin"].min() == r.summary["passivity"]["figure5"]["min_margin"]


def test_run_with_out_writes_the_files_of_cosim_run(cli_foam, builtin_dir, tmp_path):
    """``out`` alone: the CSV files and summary.json of ``cosim run``; ``plots=True`` adds the
    PNGs of ``cosim run --plots``; ``plots=False`` is the default."""
    r = cosim.run("teleop_foam", stop=1.0, out=tmp_path / "o", plots=True)
    assert sorted(p.name for p in (tmp_path / "o").iterdir()) == sorted(
        p.name for p in cli_foam.iterdir())
    for plots in ({}, {"plots": False}):
        plain = cosim.run("figure5", stop=0.05, out=tmp_path / f"p{len(plots)}", **plots)
        assert sorted(p.name for p in plain.out.iterdir()) == ["energy.csv", "results.csv",
                                                               "summary.json"]
    for name in ("results.csv", "energy.csv"):
        assert (tmp_path / "o" / name).read_bytes() == (cli_foam / name).read_bytes()
    assert csv_text(r.results) == (cli_foam / "results.csv").read_text()
    written = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert written == r.summary


def test_overrides_as_python_values(builtin_dir):
    """``set`` takes typed values (numpy scalars too); the same run as the ``--set`` text."""
    a = cosim.run("figure5", stop=0.2, set={"compensator.delta_c2": np.float64(4e-4),
                                            "operator.trajectory": "probe"})
    b = cosim.run("figure5", stop=0.2, set=["compensator.delta_c2=0.0004"])
    assert csv_text(a.results) == csv_text(b.results)
    assert a.summary["passivity"]["figure5"]["e0"] == pytest.approx(2 * (0.55 * 1e-4 + 0.45 * 4e-4))


# --------------------------------------------------------------------------- dicts and load
def test_load_gives_an_editable_dict_that_runs(builtin_dir, tmp_path, monkeypatch):
    doc = cosim.load("figure5")
    assert doc["name"] == "figure5" and doc["components"]["joint"]["fmu"] == "TendonJoint"
    doc["experiment"]["stop"] = 0.2
    doc["components"]["compensator"].setdefault("parameters", {})["delta_c2"] = 4e-4
    a = cosim.run(doc)
    b = cosim.run("figure5", stop=0.2, set={"compensator.delta_c2": 4e-4})
    assert a.name == "figure5" and csv_text(a.energy) == csv_text(b.energy)
    assert cosim.load("figure5") != doc                        # a copy, not the shipped file


def test_dict_with_relative_fmu_paths_resolves_against_base_dir(builtin_fmus, builtin_dir, tmp_path,
                                                                monkeypatch):
    project = tmp_path / "project"
    (project / "fmus").mkdir(parents=True)
    doc = cosim.load("figure5")
    for comp in doc["components"].values():
        shutil.copy(builtin_fmus[comp["fmu"]], project / "fmus" / f"{comp['fmu']}.fmu")
        comp["fmu"] = f"fmus/{comp['fmu']}.fmu"
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    with pytest.raises(TopologyError) as info:
        cosim.run(doc, stop=0.1)                               # relative to the cwd: not there
    p = next(p for p in info.value.problems if p.path == "$.components.joint.fmu")
    assert "base_dir" in p.suggestion and p.file is None
    r = cosim.run(doc, stop=0.1, base_dir=project)
    assert csv_text(r.results) == csv_text(cosim.run("figure5", stop=0.1).results)
    # load() of a file makes its relative paths absolute: the dict runs from anywhere
    (project / "topo.json").write_text(json.dumps({k: v for k, v in doc.items() if k != "name"}))
    loaded = cosim.load(project / "topo.json")
    assert loaded["name"] == "topo" and Path(loaded["components"]["joint"]["fmu"]).is_absolute()
    assert csv_text(cosim.run(loaded, stop=0.1).results) == csv_text(r.results)


# --------------------------------------------------------------------------- errors
def test_bad_input_raises_topology_error_with_the_json_path(builtin_dir):
    doc = cosim.load("teleop_foam")
    doc["connections"][0]["to"] = "operator.xx"
    doc["components"]["controller"]["parameters"]["K"] = object()
    with pytest.raises(cosim.TopologyError) as info:
        cosim.run(doc)
    assert [p.path for p in info.value.problems] == ["$.components.controller.parameters.K"]
    del doc["components"]["controller"]["parameters"]["K"]
    with pytest.raises(cosim.TopologyError) as info:
        cosim.run(doc, set={"compensator.deltac1": 1e-4, "joint.k_t": "stiff"})
    by_path = {p.path: p for p in info.value.problems}
    assert set(by_path) == {"$.connections[0].to", "set['compensator.deltac1']", "set['joint.k_t']"}
    assert by_path["$.connections[0].to"].suggestion == "did you mean operator.x?"
    assert by_path["set['compensator.deltac1']"].suggestion.startswith("did you mean compensator.delta_c1")
    assert "must be a finite number (Real), got 'stiff'" in by_path["set['joint.k_t']"].message
    # the CLI's text: JSON path, message and suggestion, one line each
    assert ("$.connections[0].to: unknown variable 'operator.xx': the FMU Operator.fmu has no "
            "variable 'xx' (did you mean operator.x?)") in str(info.value)
    with pytest.raises(cosim.TopologyError, match="did you mean teleop_foam"):
        cosim.run("teleop_fom")
    with pytest.raises(cosim.TopologyError, match=r"\$.experiment.stop"):
        cosim.load_system({**doc, "experiment": {"stop": -1.0, "step": 0.001}})


def test_a_failed_run_returns_its_rows_and_error(failing_fmu, tmp_path):
    doc = {"experiment": {"stop": 0.2, "step": 0.01},
           "components": {"ramp": {"fmu": str(failing_fmu), "parameters": {"t_fail": 0.05}}}}
    r = cosim.run(doc)
    assert r.status == "failed" and not r.ok
    assert r.error.component == "ramp" and r.error.function == "fmi2DoStep"
    assert r.results["time"].tolist() == pytest.approx([0.0, 0.01, 0.02, 0.03, 0.04, 0.05])
    assert np.array_equal(r.results["ramp.x"], r.results["time"])
    code = main(["run", str(_write(tmp_path, doc)), "-o", str(tmp_path / "cli")])
    assert code == 3 and csv_text(r.results) == (tmp_path / "cli" / "results.csv").read_text()


def _write(folder: Path, doc: dict) -> Path:
    path = folder / "topo.json"
    path.write_text(json.dumps(doc))
    return path


# --------------------------------------------------------------------------- check, verdicts
def test_check_gives_the_verdicts_of_cosim_check(builtin_dir, clean_dirs, capsys):
    broken = cosim.check("theorem1_broken")
    assert broken.verdicts == {"figure5": "active"} and broken.exit_code == 1 and not broken.passed
    assert broken.passivity["figure5"]["min_margin"] < 0
    fixed = cosim.check("theorem1_broken", set={"compensator.delta_c2": 8e-4, "compensator.k_c2": 1000})
    assert fixed.verdicts == {"figure5": "passive"} and fixed.exit_code == 0 and fixed.passed
    cwd, tmp = clean_dirs
    assert list(cwd.iterdir()) == [] and list(tmp.iterdir()) == []
    assert capsys.readouterr() == ("", "")
    code = main(["check", "theorem1_broken"])
    assert code == broken.exit_code
    assert f"{broken.passivity['figure5']['min_margin']:.4e}" in capsys.readouterr().out


def test_check_without_recording_gives_the_numbers_of_a_recorded_run(builtin_dir):
    c = cosim.check("figure5_nocomp", stop=0.5)
    r = cosim.run("figure5_nocomp", stop=0.5)
    assert c.passivity == r.run_result.passivity and c.summary["bonds"] == r.summary["bonds"]
    assert c.summary["files"] is None


def test_check_of_a_failed_run(failing_fmu):
    doc = {"experiment": {"stop": 0.2, "step": 0.01},
           "components": {"ramp": {"fmu": str(failing_fmu)}},
           "passivity": [{"name": "p", "ports": [{"effort": "ramp.x", "flow": "ramp.x"}]}]}
    c = cosim.check(doc)
    assert c.status == "failed" and c.verdicts == {"p": "failed"} and c.exit_code == 3


def test_verdict_of_prefers_the_verdict_field():
    assert cosim.verdict_of({"passed": True, "min_margin": 1e-3}) == "passive"
    assert cosim.verdict_of({"passed": False, "min_margin": -1e-3}) == "active"
    assert cosim.verdict_of({"passed": False, "verdict": "inconclusive"}) == "inconclusive"


def test_to_pandas_or_a_clear_import_error(builtin_dir, monkeypatch):
    r = cosim.run("figure5", stop=0.05)
    frame = r.to_pandas("energy")                  # pandas is in [test]
    assert list(frame.columns) == list(r.energy.dtype.names)
    assert np.array_equal(frame["figure5.margin"].to_numpy(), r.energy["figure5.margin"])
    monkeypatch.setitem(sys.modules, "pandas", None)        # as if not installed
    with pytest.raises(ImportError, match="pip install pandas"):
        r.to_pandas()


def test_one_spelling_per_keyword(builtin_dir):
    """``set=`` is the keyword; ``sets=`` (Overrides' field) is refused naming ``set=``; an
    unknown keyword names the keywords there are."""
    for call in (cosim.run, cosim.check, cosim.load_system):
        with pytest.raises(TypeError, match=r"keyword of cosim.run, check, sweep and load_system is set="):
            call("figure5", stop=0.01, sets=["joint.k_t=2e4"])
    with pytest.raises(TypeError, match="is set="):
        cosim.sweep("figure5", {"joint.k_t": [2e4]}, sets=["joint.k_t=2e4"])
    with pytest.raises(TypeError, match="unknown override plot; the override keywords are .*, set, "):
        cosim.run("figure5", plot=True)


# --------------------------------------------------------------------------- sweep
@pytest.mark.slow
def test_sweep_rows_are_the_runs_of_their_points(builtin_dir, clean_dirs):
    grid = {"compensator.k_c2": [40000, 1000], "compensator.delta_c2": np.array([2e-5, 8e-4])}
    rows = cosim.sweep("theorem1_broken", grid, stop=0.5, workers=0, metrics=None)
    cwd, tmp = clean_dirs
    assert list(cwd.iterdir()) == []
    # a serial sweep leaves only this process's extracted FMUs (removed at exit, cosim.engine.sweep)
    assert all(p.name.startswith("cosim_sweep_fmus_") for p in tmp.iterdir())
    assert len(rows) == 4 and rows.dtype["passivity.figure5.passed"] == np.bool_
    assert rows["compensator.k_c2"].tolist() == [40000, 40000, 1000, 1000]   # first axis slowest
    assert rows["status"].tolist() == ["ok"] * 4
    for row in rows[[0, 3]]:
        point = {"compensator.k_c2": row["compensator.k_c2"],
                 "compensator.delta_c2": row["compensator.delta_c2"]}
        p = cosim.run("theorem1_broken", stop=0.5, set=point).summary["passivity"]["figure5"]
        assert row["passivity.figure5.min_margin"] == p["min_margin"]       # exactly
        assert row["passivity.figure5.passed"] == p["passed"]
    with pytest.raises(cosim.TopologyError, match="did you mean compensator.k_c2"):
        cosim.sweep("theorem1_broken", {"compensator.k_cc2": [1.0]}, workers=0)


# --------------------------------------------------------------------------- light import, docs
def test_import_cosim_stays_light():
    code = ("import sys, cosim; f = cosim.run; e = cosim.TopologyError; "
            "print(sorted(m for m in ('fmpy', 'numpy', 'dask', 'scipy', 'control', 'matplotlib') "
            "if m in sys.modules)); print('run' in dir(cosim))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["[]", "True"]


@pytest.mark.slow
def test_the_worked_study_in_docs_api_md_runs(builtin_dir, tmp_path, monkeypatch):
    """Every python block of docs/api.md, in order, with a short stop time; the sweep serial
    (a LocalCluster's start-up is tests/test_sweep.py's; the points are the same)."""
    blocks = re.findall(r"```python\n(.*?)```", DOCS.read_text(), re.S)
    code = "\n".join(blocks)
    assert "STOP = 4.0" in code and "delta_c1" in code and "workers=2" in code
    code = code.replace("STOP = 4.0", "STOP = 0.5").replace("workers=2", "workers=0")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MPLBACKEND", "Agg")
    env: dict = {}
    exec(compile(code, str(DOCS), "exec"), env)  # noqa: S102 - the documentation's own code
    import matplotlib.pyplot as plt
    plt.close("all")
    assert (tmp_path / "margin_vs_delta_c1.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    margins = np.asarray(env["margins"])
    assert len(margins) == len(env["deltas"]) and np.isfinite(margins).all()
    # small delta_c1: the margin is e0 (the network stays passive); the largest one turns active
    assert margins[0] > 0 and margins[-1] < 0
    # the sweep's rows are the same runs: the same margins, to the bit
    assert env["rows"]["passivity.figure5.min_margin"].tolist() == margins.tolist()


# --------------------------------------------------------------------------- the in-memory recording
def test_memory_recording_with_an_output_interval_equals_the_files(builtin_dir, tmp_path):
    """Every 3rd base step and the last point (200 steps: not a multiple of 3), both sinks at once."""
    from cosim.engine.execution import RunOptions, simulate
    doc = cosim.load("figure5")
    doc["outputs"]["interval"] = 0.0015
    system = cosim.load_system(doc, stop=0.1)
    r = simulate(system, RunOptions(out_dir=tmp_path, memory=True))
    results, energy = r.recording.results(), r.recording.energy()
    assert len(results) == 200 // 3 + 2 and results["time"][-1] == 0.1
    assert csv_text(results) == (tmp_path / "results.csv").read_text()
    assert csv_text(energy) == (tmp_path / "energy.csv").read_text()


def test_memory_recording_grows_without_a_step_count():
    """Without ``steps`` the tables grow past their first 1024 rows, keeping every row."""
    from array import array
    from types import SimpleNamespace
    from cosim.engine.observer.books import EnergyBooks
    from cosim.engine.observer.memory import MemoryRecording
    from cosim.engine.structure.system import VarRef
    a, b = VarRef("c", "a"), VarRef("c", "b")
    bus = SimpleNamespace(Y=array("d", [0.0, 0.0]), y_slot={a: 0, b: 1})
    rec = MemoryRecording(bus, [b], EnergyBooks(bus, [], h=0.1))
    for n in range(3000):
        bus.Y[0], bus.Y[1] = n * 0.5, n * 0.1
        rec.observe(n, n * 0.1)
    rec.close()
    table = rec.results()
    assert table.dtype.names == ("time", "c.b") and len(table) == rec.rows == 3000
    assert table["c.b"].tolist() == [n * 0.1 for n in range(3000)]
    assert table["time"].tolist() == [float("%.15g" % (n * 0.1)) for n in range(3000)]


def test_the_readme_library_use_runs(builtin_dir, clean_dirs, capsys):
    """The README's Python lines, as written: they print the verdicts and write nothing."""
    readme = (DOCS.parents[1] / "README.md").read_text()
    (code,) = re.findall(r"```python\n(.*?)```", readme.split("## The `cosim` command")[0], re.S)
    assert len(code.strip().splitlines()) == 3
    exec(compile(code, "README.md", "exec"), {})  # noqa: S102 - the README's own code
    out = capsys.readouterr().out
    assert out.startswith("{'figure5': 'passive'} ")
    cwd, tmp = clean_dirs
    assert list(cwd.iterdir()) == [] and list(tmp.iterdir()) == []


def test_files_only_run_reads_its_results_back(builtin_dir, tmp_path):
    """``simulate(..., memory=False)`` streams the files only (as ``cosim run``); ``results`` reads them."""
    r = cosim.simulate(cosim.load_system("figure5", stop=0.1), out=tmp_path, memory=False, plots=False)
    assert r.run_result.recording is None
    assert sorted(p.name for p in tmp_path.iterdir()) == ["energy.csv", "results.csv", "summary.json"]
    assert csv_text(r.results) == (tmp_path / "results.csv").read_text()
    assert csv_text(r.energy) == (tmp_path / "energy.csv").read_text()
    assert csv_text(r.results) == csv_text(cosim.run("figure5", stop=0.1).results)
