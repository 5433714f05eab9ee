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

from test_cli import build_script_fmu
from test_topology import write


def run_cli(capsys, *argv) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


# --------------------------------------------------------------------------- overflowing books
OVERFLOW = '''
from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Real


class Unit(Real):
    def __init__(self, name, unit, **kwargs):
        super().__init__(name, **kwargs)
        self.unit = unit

    def to_xml(self):
        node = super().to_xml()
        node.find("Real").set("unit", self.unit)
        return node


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
    assert c.summary["verdict"] == "inconclusive"


def test_without_the_overflow_the_same_port_is_active(overflow_fmu):
    c = cosim.check(overflow_doc(overflow_fmu, t_bad=5.0))
    assert c.verdicts == {"src_port": "active"} and c.exit_code == EXIT_ACTIVE
    p = c.passivity["src_port"]
    assert p["margin_upper"] == pytest.approx(-1.5) and p["non_finite"] is None
    assert c.summary["verdict"] == "active"
