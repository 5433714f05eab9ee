"""A property of the verdict: random port sets, signs, units and FMU misbehaviour (NaN, inf,
overflowing products, huge steps) never give ``passive`` where a run ten times finer says
``active``, and never exit 0 with a non-finite number in the books.

Each port is one ``Source`` FMU (pythonfmu, built here): effort ``e = p(t)`` (N), flow
``f = 1`` (m/s), its own energy ``E = int p dt`` (J, exact), the power ``p`` switching from
``p1`` to ``p2`` at ``t_s``. ``t_s`` lies on the coarse run's grid, so both runs resolve the
source (what the verdict cannot see between two communication points is docs/passivity.md's
business, not this property's). From ``t_bad`` on it misbehaves: ``e`` NaN, ``e`` infinite, or
``e = f = 1e200`` for one step then ``e = 1e200, f = -1e200`` (finite values, overflowing
products). A second build declares ``E`` in metres: the unit slip, exit 2.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

import cosim
from cosim.cli import main
from cosim.engine.structure.topology import TopologyError
from cosim.exit_codes import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_OK

from helpers import UNIT_REAL, build_script_fmu
from helpers import write

SOURCE = '''
from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer, Real

UNITS = {"e": "N", "f": "m/s", "E": "ENERGY_UNIT"}

''' + UNIT_REAL + '''

class NAME(Fmi2Slave):
    """Effort p(t) (N), flow 1 (m/s), own energy int p dt (J); misbehaves from t_bad (s)."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.p1, self.p2, self.t_s, self.t_bad, self.bad = 1.0, 1.0, 0.0, 1e9, 0
        self.e, self.f, self.E = 1.0, 1.0, 0.0
        for name in ("e", "f", "E"):
            self.register_variable(Unit(name, UNITS[name], causality=Fmi2Causality.output,
                                        initial=Fmi2Initial.exact))
        for name in ("p1", "p2", "t_s", "t_bad"):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter,
                                        variability=Fmi2Variability.tunable))
        self.register_variable(Integer("bad", causality=Fmi2Causality.parameter,
                                       variability=Fmi2Variability.tunable))

    def exit_initialization_mode(self):
        self.e = self.p1 if self.t_s > 0 else self.p2

    def do_step(self, current_time, step_size):
        t = current_time + step_size
        self.E = self.p1 * min(t, self.t_s) + self.p2 * max(0.0, t - self.t_s)
        self.e, self.f = (self.p1 if t < self.t_s - 1e-9 else self.p2), 1.0
        if t >= self.t_bad - 1e-9 and self.bad:
            if self.bad == 1:
                self.e = float("nan")
            elif self.bad == 2:
                self.e = float("inf")
            elif t < self.t_bad + step_size - 1e-9:
                self.e, self.f = 1e200, 1e200
            else:
                self.e, self.f = 1e200, -1e200
        return True
'''

STOP = 0.4
STEPS = (0.4, 0.1, 0.04, 0.02, 0.004)        # 1, 4, 10, 20 (too coarse) and 100 steps


@pytest.fixture(scope="module")
def sources(tmp_path_factory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("sources")
    return {kind: build_script_fmu(folder, name,
                                   SOURCE.replace("NAME", name).replace("ENERGY_UNIT", unit))
            for kind, name, unit in (("good", "Source", "J"), ("slip", "SlipSource", "m"))}


def doc_of(fmus: dict, ports: list[dict], e0: float, step: float) -> dict:
    components, bonds, entry = {}, [], []
    for i, port in enumerate(ports):
        name = f"src{i}"
        components[name] = {"fmu": str(fmus[port["fmu"]]), "parameters": port["parameters"]}
        bonds.append({"name": f"port{i}", "effort": f"{name}.e", "flow": f"{name}.f",
                      "effort_energy": f"{name}.E", "flow_energy": None})
        entry.append({"effort": f"{name}.e", "flow": f"{name}.f", "sign": port["sign"]})
    return {"name": "sources", "experiment": {"stop": STOP, "step": step},
            "components": components, "bonds": bonds,
            "passivity": [{"name": "set", "e0": e0, "ports": entry}]}


@st.composite
def scenarios(draw):
    step = draw(st.sampled_from(STEPS))
    n = round(STOP / step)
    ports = []
    for _ in range(draw(st.integers(1, 3))):
        bad = draw(st.sampled_from([0, 0, 0, 1, 2, 3]))
        ports.append({"fmu": draw(st.sampled_from(["good"] * 9 + ["slip"])),
                      "sign": draw(st.sampled_from([1, -1])),
                      "parameters": {
                          "p1": draw(st.floats(-2, 2, allow_nan=False)),
                          "p2": draw(st.floats(-2, 2, allow_nan=False)),
                          "t_s": draw(st.integers(0, n)) * step,           # on the coarse grid
                          "bad": bad,
                          "t_bad": draw(st.floats(0.01, 2 * STOP)) if bad else 1e9}})
    return step, ports, draw(st.floats(0.0, 1.0))


def _misbehaves(ports: list[dict]) -> bool:
    return any(p["parameters"]["bad"] and p["parameters"]["t_bad"] <= STOP for p in ports)


@settings(max_examples=int(10 * float(os.environ.get("COSIM_FUZZ_SCALE", "1"))), deadline=None,
          database=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                HealthCheck.too_slow])
@given(scenario=scenarios())
def test_verdict_is_never_fooled(tmp_path_factory, sources, scenario):
    step, ports, e0 = scenario
    doc = doc_of(sources, ports, e0, step)
    if any(p["fmu"] == "slip" for p in ports):              # the unit slip: refused at load
        with pytest.raises(TopologyError, match="not an energy"):
            cosim.check(doc)
        assert main(["check", str(write(tmp_path_factory.mktemp("slip"), doc))]) == EXIT_BAD_INPUT
        return
    coarse = cosim.check(doc)
    p = coarse.passivity["set"]
    if coarse.exit_code == EXIT_OK:                          # a pass: every number finite
        assert coarse.verdicts == {"set": "passive"} and p["non_finite"] is None
        assert all(math.isfinite(p[k]) for k in ("min_margin", "margin_lower", "margin_upper",
                                                 "residual_bound"))
        assert p["steps_coarsest"] >= 100
    if _misbehaves(ports):
        assert coarse.verdicts["set"] != "passive" and coarse.exit_code != EXIT_OK
        if any(q["parameters"]["bad"] in (1, 2) and q["parameters"]["t_bad"] <= STOP
               for q in ports):
            assert coarse.exit_code == EXIT_FAILED          # a NaN or inf read from an FMU
        return
    if coarse.verdicts["set"] == "passive":                  # a run ten times finer agrees
        fine = cosim.check(doc, step=step / 10)
        assert fine.verdicts["set"] != "active", (p, fine.passivity["set"])
