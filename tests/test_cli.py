"""The ``cosim`` command: exit codes, messages, files, JUnit, graph, inspect, schema.

End-to-end runs use the built-in FMUs (the session's ``builtin_fmus``) and
short stop times; the passivity verdicts are the shipped topologies' own
(Theorem I respected: exit 0; broken on purpose: exit 1).
"""

from __future__ import annotations

import csv
import json
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from cosim import __version__
from cosim.cli import main
from cosim.engine.structure.topology import load_schema

from helpers import MASS, SPRING, good_doc, make_fmu, write


@pytest.fixture(scope="module")
def md_fmus(tmp_path_factory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("md_fmus")
    return {"Mass": make_fmu(folder, "Mass", MASS), "Spring": make_fmu(folder, "Spring", SPRING)}


def run_cli(capsys, *argv) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


# --------------------------------------------------------------------------- basics
def test_version_and_help(capsys):
    code, out, _ = run_cli(capsys, "--version")
    assert (code, out.strip()) == (0, f"cosim {__version__}")
    code, out, _ = run_cli(capsys, "--help")
    assert code == 0 and "figure5" in out and "theorem1_broken" in out


def test_usage_error_is_exit_2(capsys):
    code, _, err = run_cli(capsys, "run", "--stop", "soon")
    assert code == 2 and "invalid float value: 'soon'" in err
    assert run_cli(capsys, "frobnicate")[0] == 2


def test_schema_prints_the_json_schema(capsys):
    code, out, _ = run_cli(capsys, "schema")
    assert code == 0 and json.loads(out) == load_schema()


# --------------------------------------------------------------------------- bad input: exit 2
@pytest.mark.parametrize("edit, extra, fragments", [
    (lambda d: d["connections"][0].update(to="spring.xx"), [],
     ["$.connections[0].to", "unknown variable 'spring.xx'", "did you mean spring.x"]),
    (lambda d: d["connections"].append({"from": "mass.E", "to": "spring.x"}), [],
     ["$.connections[4].to", "fed twice"]),
    (lambda d: d["connections"].append({"from": "mass.x", "to": "spring.xmm"}), [],
     ["$.connections[4].from", "unit mismatch: mass.x is in m but spring.xmm is in mm"]),
    (lambda d: d["components"]["mass"].update(fmu="gone.fmu"), [],
     ["$.components.mass.fmu", "FMU file not found"]),
    (lambda d: d["components"]["mass"].update(step=0.0015), [],
     ["$.experiment.step", "not an integer multiple of the base step 0.0015 s"]),
    (lambda d: d["experiment"].update(stop=-1), [], ["$.experiment.stop", "must be greater than start"]),
    (lambda d: d["components"]["spring"]["parameters"].update(kk=1), [],
     ["$.components.spring.parameters.kk", "unknown parameter spring.kk", "did you mean spring.k?"]),
    (lambda d: d["passivity"][0].update(e0="2 * mass.mass"), [],
     ["$.passivity[0].e0", "unknown variable 'mass.mass'"]),
    (lambda d: None, ["--set", "spring.kk=3"], ["--set spring.kk=3", "did you mean spring.k?"]),
    (lambda d: None, ["--algorithm", "jacobbi"], ["--algorithm", "did you mean jacobi?"]),
    (lambda d: None, ["--step", "0"], ["--step", "the step must be > 0 s"]),
])
@pytest.mark.parametrize("command", ["run", "check"])
def test_bad_input_exit_2_names_the_path(tmp_path, capsys, md_fmus, edit, extra, fragments, command):
    doc = good_doc(md_fmus)
    edit(doc)
    path = write(tmp_path, doc)
    code, out, err = run_cli(capsys, command, path, "-o", tmp_path / "out", *extra)
    assert code == 2
    assert "Traceback" not in err + out
    for fragment in fragments:
        assert fragment in err
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").rglob("*.csv"))


def test_json_syntax_error_and_missing_topology(tmp_path, capsys):
    path = write(tmp_path, '{"experiment": {"stop": 1, "step": 0.1},}')
    code, _, err = run_cli(capsys, "run", path)
    assert code == 2 and f"{path}: $: invalid JSON at line 1, column 41" in err
    code, _, err = run_cli(capsys, "run", "figure_5")
    assert code == 2 and "did you mean figure5" in err


def test_all_problems_printed_one_per_line(tmp_path, capsys, md_fmus):
    doc = good_doc(md_fmus)
    doc["connections"][0]["to"] = "spring.q"
    doc["bonds"][0]["effort"] = "sprong.f"
    code, _, err = run_cli(capsys, "run", write(tmp_path, doc), "--set", "mass.mm=1")
    lines = err.strip().splitlines()
    assert code == 2 and lines[0] == "error: 3 problems in the input:"
    assert any(l.strip().startswith(f"{tmp_path / 'topo.json'}: $.connections[0].to: ") for l in lines)
    assert any("$.bonds[0].effort: unknown component 'sprong'" in l and "did you mean spring?" in l
               for l in lines)
    assert any(l.strip().startswith("command line: --set mass.mm=1: unknown parameter") for l in lines)


# --------------------------------------------------------------------------- run
def test_run_writes_results_energy_summary(tmp_path, capsys, builtin_dir):
    out_dir = tmp_path / "f5"
    code, out, err = run_cli(capsys, "run", "figure5", "-o", out_dir, "--stop", "0.5")
    assert code == 0, err
    with open(out_dir / "results.csv") as f:
        rows = list(csv.reader(f))
    assert rows[0] == ["time", "operator.x_ref", "controller.f_s", "compensator.f_comp",
                       "joint.q1", "joint.q2", "joint.f_t", "foam.f_e"]
    assert len(rows) == 1 + 501                      # t = 0, 1 ms, ..., 0.5 s
    assert float(rows[-1][0]) == pytest.approx(0.5, abs=1e-12)
    summary = json.loads((out_dir / "summary.json").read_text())
    assert summary["sim_time"] == pytest.approx(0.5, abs=1e-12)
    assert summary["passivity"]["figure5"]["passed"] is True
    assert set(summary["bonds"]) == {"slave", "compensator", "environment"}
    assert not list(out_dir.glob("*.png"))           # plots only with --plots (test_cli_messages.py)
    # the summary table
    assert "figure5: ok, 0.5 s simulated" in out and "RTF" in out
    assert "passivity" in out and "environment" in out and "Traceback" not in err
    p = summary["passivity"]["figure5"]
    row = next(l.split() for l in out.splitlines() if l.startswith("figure5 "))
    assert row[:4] == ["figure5", "passive", f"{p['min_margin']:.4e}", f"{p['residual_bound']:.4e}"]
    assert "coupling error <= (J)" in out


def test_run_without_topology_is_the_teleop_foam_scenario(tmp_path, capsys, builtin_dir):
    code, out, err = run_cli(capsys, "run", "-o", tmp_path, "--stop", "0.1")
    assert code == 0, err
    assert json.loads((tmp_path / "summary.json").read_text())["name"] == "teleop_foam"
    header = (tmp_path / "results.csv").read_text().splitlines()[0]
    assert header.startswith("time,operator.x_ref,operator.f_u,master.x")


def test_fmu_failing_mid_run_exit_3_keeps_partial_results(tmp_path, capsys, failing_fmu):
    doc = {"experiment": {"stop": 0.2, "step": 0.01},
           "components": {"ramp": {"fmu": str(failing_fmu), "parameters": {"t_fail": 0.05}}}}
    code, out, err = run_cli(capsys, "run", write(tmp_path, doc), "-o", tmp_path / "out")
    assert code == 3
    assert "component 'ramp'" in err and "fmi2DoStep" in err and "t = 0.05 s" in err
    assert "Traceback" not in err
    rows = list(csv.reader(open(tmp_path / "out" / "results.csv")))
    assert rows[0] == ["time", "ramp.x"]
    # every step before the failure: t = 0, 0.01, ..., 0.05 s, each with x = t
    assert [float(r[0]) for r in rows[1:]] == pytest.approx([0.0, 0.01, 0.02, 0.03, 0.04, 0.05])
    assert all(float(r[1]) == pytest.approx(float(r[0]), abs=1e-15) for r in rows[1:])
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["status"] == "failed" and summary["error"]["component"] == "ramp"


# --------------------------------------------------------------------------- check
def test_check_passes_theorem1_and_fails_the_broken_network(tmp_path, capsys, builtin_dir):
    junit = tmp_path / "report.xml"
    code, out, err = run_cli(capsys, "check", "figure5", "figure5_nocomp", "theorem1_broken",
                             "--junit", junit)
    assert code == 1, err          # active outranks passive (exit 0)
    lines = [l for l in out.splitlines() if l.startswith(("PASS", "FAIL", "INCONCLUSIVE"))]
    assert [l.split()[0:2] for l in lines] == [["PASS", "figure5.figure5:"],
                                               ["PASS", "figure5_nocomp.figure5:"],
                                               ["FAIL", "theorem1_broken.figure5:"]]
    root = ET.parse(junit).getroot()
    assert (root.get("tests"), root.get("failures"), root.get("errors")) == ("3", "1", "0")
    cases = {(c.get("classname"), c.get("name")): c for c in root.iter("testcase")}
    broken = cases[("cosim.theorem1_broken", "figure5")]
    props = {p.get("name"): float(p.get("value")) for p in broken.iter("property")
             if p.get("name") not in ("verdict", "dominant_bond")}
    assert props["min_margin"] < 0 and 0 < props["t_min"] <= 4.0
    assert props["e0"] == pytest.approx(2 * (0.55 * 1e-4 + 0.45 * 2e-5), rel=1e-12)  # J
    assert broken.find("failure") is not None
    ok = cases[("cosim.figure5", "figure5")]
    assert ok.find("failure") is None and float(
        {p.get("name"): p.get("value") for p in ok.iter("property")}["min_margin"]) >= 0


def test_broken_network_passes_with_a_theorem1_delta(tmp_path, capsys, builtin_dir):
    """Only Delta_comp differs: delta_c2 = 0.8 mm >= tendon lag restores passivity (exit 0)."""
    code, out, err = run_cli(capsys, "check", "theorem1_broken", "--set", "compensator.delta_c2=8e-4",
                             "--set", "compensator.k_c2=1000", "-o", tmp_path)
    assert code == 0, err
    assert out.startswith("PASS  theorem1_broken.figure5")
    assert (tmp_path / "theorem1_broken" / "summary.json").is_file()


def test_check_exit_codes_combine_bad_input_first(tmp_path, capsys, builtin_dir, md_fmus):
    doc = good_doc(md_fmus)
    doc["connections"][0]["to"] = "spring.nope"
    junit = tmp_path / "r.xml"
    code, out, err = run_cli(capsys, "check", write(tmp_path, doc), "figure5",
                             "--stop", "0.2", "--junit", junit)
    assert code == 2 and "spring.nope" in err
    root = ET.parse(junit).getroot()
    assert (root.get("tests"), root.get("failures"), root.get("errors")) == ("2", "0", "1")


def test_check_failed_run_is_exit_3(tmp_path, capsys, failing_fmu):
    doc = {"experiment": {"stop": 0.2, "step": 0.01},
           "components": {"ramp": {"fmu": str(failing_fmu)}}}
    junit = tmp_path / "r.xml"
    code, _, err = run_cli(capsys, "check", write(tmp_path, doc), "--junit", junit, "--allow-empty")
    assert code == 3 and "component 'ramp'" in err
    assert ET.parse(junit).getroot().get("errors") == "1"
    code, _, err = run_cli(capsys, "check", write(tmp_path, doc), "--junit", junit)
    assert code == 2 and "nothing to check" in err          # nothing checked is no run at all


# --------------------------------------------------------------------------- inspect / graph / build
def test_inspect_builtin_fmu_and_topology(capsys, builtin_dir):
    code, out, _ = run_cli(capsys, "inspect", "TendonJoint")
    assert code == 0 and "f_c2" in out and "input" in out
    code, out, _ = run_cli(capsys, "inspect", "teleop_foam")
    assert code == 0
    assert "component joint:" in out and "(step 0.001 s)" in out
    assert "controller.f_s + compensator.f_comp -> joint.f_a" in out
    assert "hunt_crossley (set)" in out
    assert "figure5: int(controller.f_s*joint.v1 + -foam.f_e*joint.v2) dt + e0 >= 0" in out


def test_inspect_missing_fmu_is_exit_2(tmp_path, capsys):
    code, _, err = run_cli(capsys, "inspect", tmp_path / "none.fmu")
    assert code == 2 and "FMU file not found" in err


def test_graph_dot_and_png(tmp_path, capsys, builtin_dir):
    code, out, _ = run_cli(capsys, "graph", "figure5")
    assert code == 0 and out.startswith('digraph "figure5" {')
    assert '"joint" -> "foam" [label="q2 -> x\\nv2 -> v"];' in out
    assert '"compensator" -> "joint" [label="f_comp -> f_a (sum)"];' in out
    code, out, _ = run_cli(capsys, "graph", "figure5", "-o", tmp_path / "net.png")
    assert code == 0
    assert (tmp_path / "net.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (tmp_path / "net.dot").read_text().startswith('digraph "figure5"')


def test_build_lists_every_builtin_fmu(capsys, builtin_dir):
    code, out, _ = run_cli(capsys, "build", "-o", builtin_dir)
    assert code == 0
    for name in ("FrictionCompensator", "TendonJoint", "TeleopController", "Environment",
                 "Manipulator", "Operator"):
        assert f"{name}" in out and str(builtin_dir / f"{name}.fmu") in out


def test_plots_read_partial_csv(tmp_path):
    """A crash mid-write leaves a short last line: it is skipped, the rest is plotted."""
    from cosim.engine.view.plots import plot_energy, plot_results, read_csv
    (tmp_path / "results.csv").write_text("time,a.x,a.v,b.f\n0,0,1,2\n0.1,0.5,1,2\n0.2,1.0,1")
    header, data = read_csv(tmp_path / "results.csv")
    assert header == ["time", "a.x", "a.v", "b.f"] and data.shape == (2, 4)
    assert data[1].tolist() == [0.1, 0.5, 1.0, 2.0]
    png = plot_results(tmp_path / "results.csv", tmp_path / "r.png", units={"a.x": "m"})
    assert png.read_bytes()[:4] == b"\x89PNG"
    (tmp_path / "energy.csv").write_text(
        "time,b.energy,b.effort_energy,b.flow_energy,b.residual,p.E,p.margin\n"
        "0,0,0,nan,0,0,1e-3\n0.1,1e-3,9e-4,nan,1e-4,-2e-4,8e-4\n")
    assert plot_energy(tmp_path / "energy.csv", tmp_path / "e.png").is_file()
    (tmp_path / "empty.csv").write_text("time,a.x\n")
    assert plot_results(tmp_path / "empty.csv", tmp_path / "n.png") is None
