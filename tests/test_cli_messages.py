"""The command line's time to result and messages: plots on request, build progress,
relative build folders, FMU messages and ``--log-level``, String parameters' allowed values."""

from __future__ import annotations

import csv
import json
import re
import shutil
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import pytest

from cosim.cli.main import main
from cosim.engine.fmi.choices import allowed_values, parse_description

ENV_MODELS = ("free", "kelvin_voigt", "hunt_crossley")


def run_cli(capsys, *argv) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


# --------------------------------------------------------------------------- plots
def test_plots_only_on_request_and_never_stale(tmp_path, capsys, builtin_dir):
    out = tmp_path / "run"
    code, text, err = run_cli(capsys, "run", "figure5", "-o", out, "--stop", "0.05", "--plots")
    assert code == 0, err
    for png in ("results.png", "energy.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "energy.png" in text.splitlines()[-1]
    code, text, err = run_cli(capsys, "run", "figure5", "-o", out, "--stop", "0.05")
    assert code == 0, err
    assert not (out / "results.png").exists() and not (out / "energy.png").exists()
    assert text.splitlines()[-1] == f"wrote {out}/: energy.csv, results.csv, summary.json"
    with open(out / "results.csv") as f:
        assert len(list(csv.reader(f))) == 1 + 51


# --------------------------------------------------------------------------- builds
def _partial_cache(builtin_fmus, folder: Path, missing: str) -> None:
    """``folder`` holds every built-in FMU (copied, so up to date) except ``missing``."""
    folder.mkdir()
    for name, path in builtin_fmus.items():
        if name != missing:
            shutil.copy2(path, folder / path.name)


def test_build_into_a_relative_folder_says_what_it_builds(tmp_path, capsys, builtin_fmus,
                                                          monkeypatch):
    monkeypatch.chdir(tmp_path)
    _partial_cache(builtin_fmus, tmp_path / "rel", "SignalSum")
    code, out, err = run_cli(capsys, "build", "-o", "rel")
    assert code == 0, err
    assert "Traceback" not in err
    lines = err.splitlines()
    assert lines[0] == "building FMU SignalSum (1/1)..."
    assert lines[1].startswith("built FMU SignalSum in ") and lines[1].endswith(" s")
    paths = dict(line.split() for line in out.splitlines())
    assert paths["SignalSum"] == str(tmp_path / "rel" / "SignalSum.fmu")
    assert zipfile.ZipFile(paths["SignalSum"]).testzip() is None
    assert not [p.name for p in (tmp_path / "rel").iterdir() if p.name.endswith(".lock")]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rel"]     # nothing built beside it


def test_relative_fmu_cache_builds_and_runs(tmp_path, capsys, builtin_fmus, monkeypatch):
    monkeypatch.chdir(tmp_path)
    _partial_cache(builtin_fmus, tmp_path / "relcache", "Environment")
    (tmp_path / "relcache" / "SignalSum.fmu").unlink()          # missing too, but not used
    monkeypatch.setenv("COSIM_FMU_DIR", "relcache")
    code, out, err = run_cli(capsys, "run", "teleop_foam", "-o", "out", "--stop", "0.01")
    assert code == 0, err
    # counted over what the topology uses: 1/1, not 1/2 with SignalSum never built
    assert "building FMU Environment (1/1)..." in err and "built FMU Environment in " in err
    assert "SignalSum" not in err
    assert (tmp_path / "relcache" / "Environment.fmu").is_file()
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["status"] == "ok" and summary["sim_time"] == pytest.approx(0.01, abs=1e-12)
    assert not [p.name for p in (tmp_path / "relcache").iterdir() if p.name.endswith(".lock")]


def test_log_level_error_hides_build_progress(tmp_path, capsys, builtin_fmus, monkeypatch):
    monkeypatch.chdir(tmp_path)
    _partial_cache(builtin_fmus, tmp_path / "c", "SignalSum")
    monkeypatch.setenv("COSIM_FMU_DIR", "c")
    topo = tmp_path / "sum.json"
    topo.write_text(json.dumps({"components": {"s": {"fmu": "SignalSum"}},
                                "experiment": {"stop": 0.01, "step": 0.001}}))
    code, _, err = run_cli(capsys, "run", topo, "-o", "out", "--log-level", "error")
    assert code == 0, err
    assert (tmp_path / "c" / "SignalSum.fmu").is_file() and "building" not in err


# --------------------------------------------------------------------------- FMU messages
BAD_K = "parameter k = -1.0 must be >= 0"


@pytest.mark.parametrize("command", ["run", "check"])
def test_fmu_errors_reach_the_user_with_the_component_name(tmp_path, capsys, builtin_dir, command):
    code, _, err = run_cli(capsys, command, "teleop_foam", "-o", tmp_path, "--set", "foam.k=-1")
    assert code == 3
    fmu_lines = [line for line in err.splitlines() if line.startswith("fmu ")]
    assert any(line.startswith("fmu error: component 'foam' [fmi2Error]: ") and BAD_K in line
               for line in fmu_lines), err
    assert not any(line.startswith("fmu info:") for line in fmu_lines)   # default level: warning
    code, _, err = run_cli(capsys, command, "teleop_foam", "-o", tmp_path, "--set", "foam.k=-1",
                           "--log-level", "error")
    assert code == 3 and any(line.startswith("fmu error: component 'foam'") for line in err.splitlines())


def test_log_level_info_turns_fmu_logging_on(tmp_path, capsys, builtin_dir):
    code, _, err = run_cli(capsys, "run", "figure5", "-o", tmp_path, "--stop", "0.01",
                           "--log-level", "info")
    assert code == 0, err
    from cosim.api import load
    info = [line for line in err.splitlines() if line.startswith("fmu info: component ")]
    names = {line.split("'")[1] for line in info}
    assert names and names <= set(load("figure5")["components"])
    assert all("[fmi2OK]" in line for line in info)
    assert any(re.fullmatch(r"cosim info: figure5: 5 components set up in [\d.]+ s, 20 steps in "
                            r"[\d.]+ s, ok", line) for line in err.splitlines()), err
    assert not any(line.startswith("cosim debug:") for line in err.splitlines())
    code, _, err = run_cli(capsys, "run", "figure5", "-o", tmp_path, "--stop", "0.002",
                           "--log-level", "debug")
    assert code == 0, err
    debug = [line for line in err.splitlines() if line.startswith("cosim debug: component ")]
    assert len(debug) == 5 and any("'foam': Environment.fmu instantiated" in line for line in debug)


def test_log_level_is_one_of_cosim_clis_levels(capsys):
    code, _, err = run_cli(capsys, "run", "teleop_foam", "--log-level", "verbose")
    assert code == 2 and "error, warning, info, debug, trace" in err.replace("'", "")


# --------------------------------------------------------------------------- allowed values
def test_fmus_declare_the_allowed_string_values(builtin_fmus):
    with zipfile.ZipFile(builtin_fmus["Environment"]) as zf:
        root = ElementTree.fromstring(zf.read("modelDescription.xml"))
    tool = root.find("VendorAnnotations/Tool[@name='cosim']")
    entry = tool.find("AllowedValues[@variable='model']")
    assert tuple(v.text for v in entry.iterfind("Value")) == ENV_MODELS
    sv = root.find("ModelVariables/ScalarVariable[@name='model']")
    assert sv.get("description").endswith("(one of: free, kelvin_voigt, hunt_crossley)")
    assert allowed_values(builtin_fmus["Environment"]) == {"model": ENV_MODELS}
    assert allowed_values(builtin_fmus["Operator"]) == {"trajectory": ("probe", "sine", "tap")}
    assert allowed_values(builtin_fmus["TendonJoint"]) == {}


def test_description_form_is_read_alone():
    assert parse_description("integration method (one of: euler, heun, rk4)") == ("euler", "heun", "rk4")
    assert parse_description("one of the masses") == ()
    assert parse_description(None) == ()


def test_a_value_outside_the_set_is_refused_at_load(tmp_path, capsys, builtin_dir):
    code, out, err = run_cli(capsys, "run", "teleop_foam", "-o", tmp_path / "o",
                             "--set", "foam.model=kelvin")
    assert code == 2 and out == ""
    assert ("command line: --set foam.model=kelvin: parameter foam.model = 'kelvin' is not one of "
            "the values Environment.fmu allows: free, kelvin_voigt, hunt_crossley "
            "(did you mean kelvin_voigt?)") in err
    assert not (tmp_path / "o").exists()                           # refused before any FMU ran


def test_a_topology_value_outside_the_set_names_its_json_path(tmp_path, capsys, builtin_dir):
    from cosim.api import load
    doc = load("teleop_foam")
    doc["components"]["operator"].setdefault("parameters", {})["trajectory"] = "Sine"
    topo = tmp_path / "t.json"
    topo.write_text(json.dumps(doc))
    code, _, err = run_cli(capsys, "check", topo)
    assert code == 2
    assert (f"{topo}: $.components.operator.parameters.trajectory: parameter operator.trajectory = "
            "'Sine' is not one of the values Operator.fmu allows: probe, sine, tap (did you mean sine?)") in err
    code, _, err = run_cli(capsys, "run", "teleop_foam", "-o", tmp_path / "k", "--stop", "0.01",
                           "--set", "foam.model=kelvin_voigt")
    assert code == 0, err


def test_the_fmu_reference_shows_the_allowed_values():
    page = (Path(__file__).resolve().parents[1] / "docs" / "fmu-reference.md").read_text()
    row = next(line for line in page.splitlines() if line.startswith("| `model` |"))
    assert "(one of: free, kelvin_voigt, hunt_crossley)" in row


@pytest.mark.slow
def test_sweep_workers_show_fmu_messages_at_the_clients_level(tmp_path, capfd, builtin_dir):
    code = main(["sweep", "teleop_foam", "--grid", "foam.k=-1", "--stop", "0.01", "--workers", "1",
                 "-o", str(tmp_path / "sw"), "--log-level", "info"])
    err = capfd.readouterr().err
    assert code == 3, err                       # its one point failed
    lines = err.splitlines()
    assert any(line.startswith("fmu error: component 'foam' [fmi2Error]: ") and BAD_K in line
               for line in lines), err
    assert any(line.startswith("fmu info: component ") for line in lines)
