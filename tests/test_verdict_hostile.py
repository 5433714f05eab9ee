"""A verdict no input can fool: overflowing books, a unit slip, nothing checked, a run too
coarse, a closed stdout; one headline (verdict and signed interval) in console, summary.json and
JUnit. Each case through the CLI and through ``cosim.check``."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

import cosim
from cosim.cli import main
from cosim.exit_codes import EXIT_ACTIVE, EXIT_BAD_INPUT, EXIT_INCONCLUSIVE, EXIT_OK

from helpers import UNIT_REAL, build_script_fmu
from helpers import write


def run_cli(capsys, *argv) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


# --------------------------------------------------------------------------- overflowing books
OVERFLOW = '''
from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Real

''' + UNIT_REAL + '''

class Overflow(Fmi2Slave):
    """A port delivering 1 W: effort e = -1 N, flow f = 1 m/s, its own energy E = -t (J).
    From t_bad (s): e = f = big for one step, then e = big, f = -big (every value finite, the
    products overflow when big > 1.3e154)."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.e, self.f, self.E = -1.0, 1.0, 0.0
        self.t_bad, self.big = 0.2, 1e200
        for name, unit in (("e", "N"), ("f", "m/s"), ("E", "J")):
            self.register_variable(Unit(name, unit, causality=Fmi2Causality.output,
                                        initial=Fmi2Initial.exact))
        for name in ("t_bad", "big"):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter,
                                        variability=Fmi2Variability.tunable))

    def do_step(self, current_time, step_size):
        t = current_time + step_size
        self.E = -t
        if t < self.t_bad - 1e-9:
            self.e, self.f = -1.0, 1.0
        elif t < self.t_bad + step_size - 1e-9:
            self.e, self.f = self.big, self.big
        else:
            self.e, self.f = self.big, -self.big
        return True
'''


@pytest.fixture(scope="module")
def overflow_fmu(tmp_path_factory) -> Path:
    return build_script_fmu(tmp_path_factory.mktemp("overflow"), "Overflow", OVERFLOW)


def overflow_doc(fmu: Path, t_bad: float = 0.2, stop: float = 2.0, step: float = 0.01,
                 big: float = 1e200) -> dict:
    return {"name": "overflow", "experiment": {"stop": stop, "step": step},
            "components": {"src": {"fmu": str(fmu), "parameters": {"t_bad": t_bad, "big": big}}},
            "bonds": [{"name": "port", "effort": "src.e", "flow": "src.f", "effort_energy": "src.E",
                       "flow_energy": None}],
            "passivity": [{"name": "src_port", "e0": 0.5,
                           "ports": [{"effort": "src.e", "flow": "src.f"}]}]}


def test_overflowing_products_are_never_passive(tmp_path, capsys, overflow_fmu):
    """Every value finite, the products e * f overflow at t = 0.2 s: the books go non-finite
    there; the entry is inconclusive (exit 4), naming the bond, the variables and the time."""
    path = write(tmp_path, overflow_doc(overflow_fmu))
    code, out, err = run_cli(capsys, "check", path, "-o", tmp_path / "out", "--junit",
                             tmp_path / "j.xml")
    assert code == EXIT_INCONCLUSIVE and "PASS" not in out and "Traceback" not in err
    assert "bond 'port': power src.e x src.f" in out and "t = 0.2 s" in out
    summary = json.loads((tmp_path / "out" / "overflow" / "summary.json").read_text())
    p = summary["passivity"]["src_port"]
    assert summary["verdict"] == "inconclusive" and p["verdict"] == "inconclusive"
    assert p["non_finite"]["bond"] == "port" and p["non_finite"]["variable"] == "src.e x src.f"
    assert p["non_finite"]["time"] == pytest.approx(0.2)
    case = next(ET.parse(tmp_path / "j.xml").getroot().iter("testcase"))
    assert case.find("failure").get("type") == "PassivityInconclusive"
    c = cosim.check(overflow_doc(overflow_fmu))           # the Python API: the same verdict
    assert c.verdicts == {"src_port": "inconclusive"} and c.exit_code == EXIT_INCONCLUSIVE
    assert c.summary["verdict"] == c.verdict == "inconclusive"


def test_without_the_overflow_the_same_port_is_active(overflow_fmu):
    c = cosim.check(overflow_doc(overflow_fmu, t_bad=5.0))
    assert c.verdicts == {"src_port": "active"} and c.exit_code == EXIT_ACTIVE
    p = c.passivity["src_port"]
    assert p["margin_upper"] == pytest.approx(-1.5) and p["non_finite"] is None
    assert c.summary["verdict"] == c.verdict == "active"


# --------------------------------------------------------------------------- nothing checked
def test_nothing_to_check_is_not_a_pass(tmp_path, capsys, overflow_fmu):
    doc = overflow_doc(overflow_fmu, t_bad=5.0)
    del doc["passivity"]
    path, junit = write(tmp_path, doc), tmp_path / "j.xml"
    code, out, err = run_cli(capsys, "check", path, "--junit", junit)
    assert code == EXIT_BAD_INPUT and "nothing to check" in err and "--allow-empty" in err
    root = ET.parse(junit).getroot()
    assert root.get("errors") == "1" and "nothing to check" in next(root.iter("error")).get("message")
    with pytest.raises(cosim.ConfigurationError, match="nothing to check"):
        cosim.check(doc)
    code, out, err = run_cli(capsys, "check", path, "--junit", junit, "--allow-empty")
    assert code == EXIT_OK and "nothing to check" in out
    root = ET.parse(junit).getroot()
    assert (root.get("skipped"), root.get("failures"), root.get("errors")) == ("1", "0", "0")
    c = cosim.check(doc, allow_empty=True)
    assert (c.verdicts, c.exit_code, c.summary["verdict"], c.verdict) == ({}, EXIT_OK, None, None)


# --------------------------------------------------------------------------- a run too coarse
@pytest.mark.slow
def test_theorem1_broken_at_a_four_second_step_is_not_passive(capsys, builtin_dir):
    code, out, err = run_cli(capsys, "check", "theorem1_broken", "--step", 4)
    assert code == EXIT_INCONCLUSIVE and "PASS" not in out and "too coarse" in out
    c = cosim.check("theorem1_broken", step=4)
    assert c.verdicts == {"figure5": "inconclusive"} and c.passivity["figure5"]["steps_coarsest"] == 1
    assert c.passivity["figure5"]["suggested_step"] == pytest.approx(4 / 128)


# --------------------------------------------------------------------------- a closed stdout
def test_closed_stdout_changes_neither_exit_code_nor_junit(tmp_path, builtin_dir):
    """``cosim check A B --junit j.xml | head -0``: the reader is gone before anything is
    printed; the checks finish, exit 0, and the JUnit report records two passes."""
    junit = tmp_path / "j.xml"
    proc = subprocess.Popen([sys.executable, "-m", "cosim", "check", "teleop_foam", "figure5",
                             "--stop", "0.2", "--junit", str(junit)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=os.environ.copy())
    proc.stdout.close()                             # | head -0
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == EXIT_OK, err
    assert "BrokenPipe" not in err and "Traceback" not in err
    root = ET.parse(junit).getroot()
    assert (root.get("tests"), root.get("failures"), root.get("errors")) == ("2", "0", "0")


# --------------------------------------------------------------------------- one headline
def test_one_headline_in_console_summary_and_junit(tmp_path, capsys, builtin_dir):
    junit = tmp_path / "j.xml"
    code, out, err = run_cli(capsys, "check", "theorem1_broken", "--stop", 0.5, "-o", tmp_path,
                             "--junit", junit)
    summary = json.loads((tmp_path / "theorem1_broken" / "summary.json").read_text())
    p = summary["passivity"]["figure5"]
    assert summary["verdict"] == p["verdict"] == "passive" and code == EXIT_OK
    head = (f"PASS  theorem1_broken.figure5: passive: least margin in [{p['margin_lower']:+.4e}, "
            f"{p['margin_upper']:+.4e}] J (signed")
    assert out.splitlines()[0].startswith(head)
    assert f"at t = {p['t_min']:.6g} s (t_min)" in out              # one time of the least margin
    assert f"t = {p['t_lower']:.6g} s, t_lower" in out and "least at" not in out
    props = {e.get("name"): e.get("value") for e in ET.parse(junit).getroot().iter("property")}
    assert list(props)[:3] == ["verdict", "margin_lower", "margin_upper"]
    assert float(props["margin_lower"]) == p["margin_lower"] and props["t_min"] == str(p["t_min"])


# --------------------------------------------------------------------------- units at load
def shipped(name: str) -> dict:
    from cosim.engine.structure.topology import resolve_topology
    return json.loads(resolve_topology(name).read_text())


def test_energy_output_in_metres_is_bad_input(tmp_path, capsys, builtin_dir):
    """A bond's flow_energy naming a position (joint.q2, m): exit 2 at its JSON path, with the
    variable, its unit, the unit wanted and the joint's outputs in J."""
    doc = shipped("figure5")
    doc["bonds"][2]["flow_energy"] = "joint.q2"
    code, out, err = run_cli(capsys, "check", write(tmp_path, doc))
    assert code == EXIT_BAD_INPUT and "PASS" not in out and "Traceback" not in err
    assert "$.bonds[2].flow_energy" in err and "joint.q2 is in m" in err and "must be in J" in err
    assert "joint.E_e" in err and "joint.E_a" in err                 # the candidates
    from cosim.engine.structure.topology import TopologyError
    with pytest.raises(TopologyError) as info:
        cosim.check(doc)
    (problem,) = info.value.problems
    assert problem.path == "$.bonds[2].flow_energy"


def test_effort_times_flow_must_be_a_power(tmp_path, capsys, builtin_dir):
    doc = shipped("figure5")
    doc["passivity"][0]["ports"][0]["flow"] = "joint.q1"              # N x m: an energy
    code, out, err = run_cli(capsys, "check", write(tmp_path, doc))
    assert code == EXIT_BAD_INPUT and "$.passivity[0].ports[0]" in err
    assert "controller.f_s in N x flow joint.q1 in m is in kg.m2/s2, not a power" in err


@pytest.mark.slow
def test_unconnected_input_warns_and_strict_refuses(tmp_path, capsys, builtin_dir):
    """The foam's force left off the joint: a warning naming joint.f_e; --strict: exit 2."""
    doc = shipped("figure5")
    doc["connections"] = [c for c in doc["connections"] if c["to"] != "joint.f_e"]
    path = write(tmp_path, doc)
    code, out, err = run_cli(capsys, "check", path, "--stop", 0.2)
    assert "warning: input joint.f_e (N) is not connected" in err and code != EXIT_BAD_INPUT
    code, out, err = run_cli(capsys, "check", path, "--stop", 0.2, "--strict")
    assert code == EXIT_BAD_INPUT and "joint.f_e" in err and "PASS" not in out
    assert cosim.check(doc, stop=0.2).warnings[0].startswith("input joint.f_e (N)")
    with pytest.raises(cosim.ConfigurationError, match="joint.f_e"):
        cosim.check(doc, stop=0.2, strict=True)
    for name in ("figure5", "teleop_foam"):                      # shipped: nothing forgotten
        assert cosim.check(name, stop=0.2).warnings == (), name


def test_bond_without_energy_output_hint_names_the_outputs_in_joules(tmp_path, capsys, builtin_dir):
    doc = shipped("figure5")
    doc["bonds"][0]["effort_energy"] = None                           # slave: no side declared
    code, out, err = run_cli(capsys, "check", write(tmp_path, doc), "--stop", 0.2)
    assert code == EXIT_INCONCLUSIVE
    assert "give bond slave an effort_energy or flow_energy output" in out
    assert "controller.E_s" in out and "joint.E_a" in out
