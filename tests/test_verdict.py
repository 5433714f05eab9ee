"""Passivity verdicts a CI can trust: the coupling error bound, exit codes, --refine, no non-finite number.

The bound (cosim.engine.observer.verdict) is recomputed here from energy.csv written at every step;
the shipped topologies' verdicts are checked through ``cosim check`` with short stop times where the
verdict allows (the full-length numbers are in docs/passivity.md); non-finite numbers are refused
in the topology (exit 2, JSON path) and stop a run when an FMU emits one (exit 3, rows before kept).
"""

from __future__ import annotations

import csv
import json
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from bounds import deviations, interval
from cosim.cli import main
from cosim.engine.errors import ConfigurationError
from cosim.engine.execution import evaluate_e0
from cosim.engine.observer.verdict import MAX_HALVINGS, Coverage, Envelope, coverage, decide
from cosim.engine.structure.system import Bond, PassivitySpec, Port, VarRef
from cosim.engine.structure.topology import TopologyError, load_topology, resolve_topology
from cosim.exit_codes import (EXIT_ACTIVE, EXIT_BAD_INPUT, EXIT_FAILED, EXIT_INCONCLUSIVE, EXIT_OK,
                              most_severe)

from helpers import build_script_fmu
from helpers import good_doc, make_fmu, MASS, SPRING, write


def run_cli(capsys, *argv) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def shipped(name: str) -> dict:
    return json.loads(resolve_topology(name).read_text())


def read_energy(path: Path) -> tuple[list[str], list[list[float]]]:
    rows = list(csv.reader(open(path)))
    return rows[0], [[float(x) for x in r] for r in rows[1:]]


# --------------------------------------------------------------------------- the pure decision
R = lambda *s: tuple(VarRef.parse(x) for x in s)  # noqa: E731


def _spec(*ports) -> PassivitySpec:
    return PassivitySpec("p", tuple(Port(*R(e, f), sign) for e, f, sign in ports), 0.0)


def test_coverage_touched_bonds_and_what_is_missing():
    bonds = (Bond("slave", *R("c.f_s", "j.v1"), VarRef("c", "E_s"), None),
             Bond("comp", *R("k.f", "j.v1"), VarRef("k", "E"), None),     # pushes on the port's flow
             Bond("hand", *R("o.f", "m.v"), VarRef("o", "E"), None),      # elsewhere
             Bond("blind", *R("e.f", "j.v2")))                            # no side energy
    cover = coverage(_spec(("c.f_s", "j.v1", 1), ("e.f", "j.v2", -1)), bonds)
    assert cover.names == ("slave", "comp", "blind") and cover.bonds == (0, 1, 3)
    assert cover.unmeasured == ("blind",) and not cover.unbonded_ports and not cover.bounded
    cover = coverage(_spec(("c.f_s", "j.v1", 1), ("x.f", "j.v2", -1)), bonds[:3])
    assert cover.unbonded_ports == ("x.f x j.v2",) and not cover.bounded


def _env(lo, up, bound, at_lo, at_up):
    return Envelope(lo, 1.0, up, 2.0, bound, 1.5, at_lo, at_up, {k: bound for k in at_lo})


BOUNDED = Coverage((0, 1), ("a", "b"))


@pytest.mark.parametrize("lo, up, m_min, verdict", [
    (1e-4, 3e-4, 2e-4, "passive"),          # margin - error >= 0 at every time
    (-5e-10, 1e-4, 5e-5, "passive"),        # within the 1e-9 J round-off tolerance
    (-3e-4, -1e-4, -2e-4, "active"),        # margin + error < 0 somewhere
    (-1e-4, 1e-4, 5e-5, "inconclusive"),    # the error could flip it
    (-3e-4, 1e-5, -1e-4, "inconclusive"),
])
def test_decide_passive_only_when_the_bound_cannot_flip_the_sign(lo, up, m_min, verdict):
    v = decide(m_min, 1.0, 1e-3, BOUNDED, _env(lo, up, 2e-4, {"a": 1e-4, "b": 3e-5},
                                                   {"a": 1e-4, "b": 3e-5}), 1e-3)
    assert v.verdict == verdict and v.passed is (verdict == "passive")
    assert v.residual_bound == 2e-4 and v.margin_lower == lo and v.margin_upper == up
    d = v.to_dict()
    assert d["passed"] is (verdict == "passive") and d["verdict"] == verdict
    if verdict == "inconclusive":
        assert v.dominant_bond == "a" and "bond 'a'" in v.reason
        assert v.suggested_step is not None and v.suggested_step < 1e-3


def test_decide_suggests_the_halvings_a_first_order_error_needs():
    # at t_lower: margin 1e-4 J, error 3.5e-4 J -> 2 halvings (8.75e-5 < 1e-4), from --step 2 ms
    v = decide(5e-5, 1.0, 1e-3, BOUNDED, _env(-2.5e-4, 1e-4, 4e-4, {"a": 3e-4, "b": 5e-5},
                                              {"a": 0.0, "b": 0.0}), 1e-3, default_step=2e-3)
    assert v.verdict == "inconclusive" and v.suggested_step == pytest.approx(5e-4)
    assert "--step 0.0005" in v.reason and "halved 2 times" in v.reason


def test_decide_unbounded_and_incomplete_runs_never_pass():
    unbounded = Coverage((0,), ("a",), unbonded_ports=("x.f x y.v",))
    v = decide(1e-3, 0.0, 1e-3, unbounded, None, 1e-3)
    assert (v.verdict, v.residual_bound, v.margin_alone, v.passed) == ("inconclusive", None,
                                                                       "passive", False)
    assert "no bond is declared on port x.f x y.v" in v.reason
    env = _env(1e-4, 3e-4, 1e-5, {"a": 0.0, "b": 0.0}, {"a": 0.0, "b": 0.0})
    assert decide(2e-4, 1.0, 1e-3, BOUNDED, env, 1e-3, complete=False).verdict == "inconclusive"
    active = _env(-3e-4, -1e-4, 1e-5, {"a": 0.0, "b": 0.0}, {"a": 0.0, "b": 0.0})
    assert decide(-2e-4, 1.0, 1e-3, BOUNDED, active, 1e-3, complete=False).verdict == "active"
    assert decide(math.inf, math.nan, 0.0, BOUNDED, env, 1e-3).verdict == "inconclusive"


def test_exit_code_severity():
    assert most_severe([EXIT_OK, EXIT_INCONCLUSIVE]) == EXIT_INCONCLUSIVE
    assert most_severe([EXIT_INCONCLUSIVE, EXIT_ACTIVE]) == EXIT_ACTIVE
    assert most_severe([EXIT_ACTIVE, EXIT_FAILED]) == EXIT_FAILED
    assert most_severe([EXIT_FAILED, EXIT_BAD_INPUT, EXIT_OK]) == EXIT_BAD_INPUT
    assert (EXIT_INCONCLUSIVE, most_severe([])) == (4, EXIT_OK)


# --------------------------------------------------------------------------- the bound, recomputed
def test_bound_is_the_coupling_error_of_the_touched_bonds_at_every_step(tmp_path, capsys, builtin_dir):
    """teleop_foam records energy.csv at every (1 ms) step: from its columns, over the bonds
    touching the port set (slave and environment on its ports, signs +1 and -1; compensator
    inside; not hand or master), b_lo(t) and b_up(t) are the sums of what each bond's accounts can
    move the margin down and up by (docs/passivity.md); margin_lower = min(m - b_lo), margin_upper =
    min(m + b_up), residual_bound = max(b_lo, b_up) and bond_errors = max |side - bus|, bit for bit.
    The interval is narrower than the sign-blind m -+ sum |side - bus|."""
    code, out, err = run_cli(capsys, "check", "teleop_foam", "--stop", "0.5", "-o", tmp_path)
    assert code == 0, err
    p = json.loads((tmp_path / "teleop_foam" / "summary.json").read_text())["passivity"]["figure5"]
    header, rows = read_energy(tmp_path / "teleop_foam" / "energy.csv")
    assert len(rows) == 501
    named = [dict(zip(header, r)) for r in rows]
    want = interval(named, {"slave": 1.0, "compensator": None, "environment": -1.0}, "figure5.margin")
    assert {k: p[k] for k in want} == want
    assert set(want["bond_errors"]) == {"slave", "compensator", "environment"}
    # one-sided bonds: the error is |residual|
    assert want["bond_errors"]["slave"] == max(abs(r["slave.residual"]) for r in named)
    blind = min(r["figure5.margin"] - sum(sum(abs(v) for v in deviations(r, b).values())
                                          for b in ("slave", "compensator", "environment"))
                for r in named)
    blind_upper = min(r["figure5.margin"] + sum(sum(abs(v) for v in deviations(r, b).values())
                                                for b in ("slave", "compensator", "environment"))
                      for r in named)
    assert blind <= p["margin_lower"] <= p["min_margin"] <= p["margin_upper"] < blind_upper
    assert p["verdict"] == "passive" and p["passed"] is True
    assert 0 < p["residual_bound"] < p["min_margin"]
    assert f"coupling error <= {p['residual_bound']:.4e} J" in out


# --------------------------------------------------------------------------- shipped topologies
@pytest.mark.slow
def test_shipped_verdicts_with_their_bounds(tmp_path, capsys, builtin_dir):
    """teleop_foam and figure5 passive at their shipped steps (the minimum margin is at t < 0.01 s,
    the bound stays below it; 1 s runs), theorem1_broken active (2 s: the first violation is at
    1.59 s). Exit 1: an active entry outranks the passive ones."""
    junit = tmp_path / "r.xml"
    code, out, err = run_cli(capsys, "check", "teleop_foam", "figure5", "theorem1_broken",
                             "--stop", "2", "--junit", junit, "-o", tmp_path)
    assert code == EXIT_ACTIVE, err
    lines = [l for l in out.splitlines() if not l.startswith(" ")]
    assert [l.split()[:3] for l in lines] == [["PASS", "teleop_foam.figure5:", "passive:"],
                                              ["PASS", "figure5.figure5:", "passive:"],
                                              ["FAIL", "theorem1_broken.figure5:", "active:"]]
    for name, verdict in (("teleop_foam", "passive"), ("figure5", "passive"),
                          ("theorem1_broken", "active")):
        p = json.loads((tmp_path / name / "summary.json").read_text())["passivity"]["figure5"]
        assert p["verdict"] == verdict and p["passed"] is (verdict == "passive")
        assert p["residual_bound"] > 0 and p["margin_lower"] <= p["min_margin"] <= p["margin_upper"]
        assert (p["margin_lower"] >= 0) if verdict == "passive" else (p["margin_upper"] < 0)
    cases = {c.get("classname"): c for c in ET.parse(junit).getroot().iter("testcase")}
    props = {q.get("name"): q.get("value") for q in cases["cosim.theorem1_broken"].iter("property")}
    assert props["verdict"] == "active" and float(props["residual_bound"]) > 0
    assert cases["cosim.theorem1_broken"].find("failure").get("type") == "PassivityViolation"
    assert cases["cosim.figure5"].find("failure") is None


@pytest.mark.parametrize("name, stop, h", [("figure5_nocomp", 0.1, 5e-4),
                                           ("teleop_foam_nocomp", 0.2, 1e-3)])
def test_nocomp_twins_are_decided_by_the_sign_of_the_coupling_error(tmp_path, capsys, builtin_dir,
                                                                     name, stop, h):
    """e0 = 0: when the joint starts to move the margin is about 1e-7 J and the slave bond's
    coupling error twice that, but every account of the touched bonds puts the margin above the
    bus's there (the controller's own account of the slave port, the joint's of the foam port,
    the energy the coupling made at the compensator): passive at the shipped step, where the
    sign-blind interval m -+ sum |side - bus| could not decide (energy.csv recorded at every base
    step ``h``, as the verdict observes)."""
    code, out, err = run_cli(capsys, "check", name, "--stop", stop, "--interval", h, "-o", tmp_path)
    assert code == EXIT_OK, out + err
    assert out.startswith(f"PASS  {name}.figure5: passive:")
    p = json.loads((tmp_path / name / "summary.json").read_text())["passivity"]["figure5"]
    header, rows = read_energy(tmp_path / name / "energy.csv")
    named = [dict(zip(header, r)) for r in rows]
    touched = [b for b in ("slave", "compensator", "environment") if f"{b}.energy" in header]
    blind = min(r["figure5.margin"] - sum(sum(abs(v) for v in deviations(r, b).values())
                                          for b in touched) for r in named)
    assert p["e0"] == 0.0 and blind < -1e-9 <= p["margin_lower"]


@pytest.mark.slow
def test_refine_halves_the_step_until_the_bound_decides(tmp_path, capsys, builtin_dir):
    """A Theorem I map point (large stroke) under Jacobi at 1 ms, 2 s: the slave bond's coupling
    error exceeds the margin at t = 1.85 s (exit 4, inconclusive, the bond named and a step
    suggested); --refine halves every step until the bound falls below the margin: passive at
    0.5 ms."""
    point = ["--set", "compensator.k_c2=10000.0", "--set", "compensator.delta_c2=6.75e-05",
             "--set", "operator.amplitude=0.00045", "--set", "operator.period=1.0"]
    junit = tmp_path / "r.xml"
    code, out, err = run_cli(capsys, "check", "theorem1_map", "--algorithm", "jacobi", "--stop", 2,
                             *point, "--junit", junit, "-o", tmp_path / "a")
    assert code == EXIT_INCONCLUSIVE, err
    assert out.startswith("INCONCLUSIVE  theorem1_map.theorem1: inconclusive:")
    assert "mostly bond 'slave'" in out and "cosim check --refine" in out
    p = json.loads((tmp_path / "a" / "theorem1_map" / "summary.json").read_text())["passivity"]["theorem1"]
    assert p["passed"] is False and p["dominant_bond"] == "slave" and p["suggested_step"] == 5e-4
    assert p["margin_lower"] < 0 < p["min_margin"]
    failure = next(ET.parse(junit).getroot().iter("failure"))
    assert failure.get("type") == "PassivityInconclusive"
    code, out, err = run_cli(capsys, "check", "theorem1_map", "--algorithm", "jacobi", "--stop", 2,
                             *point, "--refine", "-o", tmp_path / "b")
    assert code == EXIT_OK, out + err
    assert "theorem1_map: --refine: --step 0.0005 s" in out and "PASS  theorem1_map.theorem1: passive" in out
    assert "decided at --step 0.0005 s" in out and "1 halving" in out
    refined = tmp_path / "b" / "theorem1_map" / "refine-1" / "summary.json"
    p = json.loads(refined.read_text())["passivity"]["theorem1"]
    assert p["verdict"] == "passive" and p["margin_lower"] >= -1e-9
    assert 1 <= MAX_HALVINGS


def test_ten_second_step_case_is_too_coarse_to_carry_a_verdict(tmp_path, capsys, builtin_dir):
    """teleop_foam with experiment.step = 10 s, stop 4 s and the joint at 0.5 ms: every other
    component takes one 4 s step. The operator's reference is 0 at both of its samples (t = 0 and 4 s,
    probe period 4 s), so nothing drives the port set but the compensator's held -0.9 N; the
    coupling makes 0.22 mJ at the slave and compensator bonds (vs 1.6 uJ of bond energy), the bound
    says so and stays below the 0.83 mJ margin, yet one step of the slowest components is fewer
    than MIN_STEPS: inconclusive, "too coarse", not a PASS of an experiment that was not run."""
    doc = shipped("teleop_foam")
    doc["experiment"].update(step=10.0, stop=4.0)
    doc["components"]["joint"]["step"] = 5e-4
    del doc["outputs"]
    path = write(tmp_path, doc, "step10.json")
    code, out, err = run_cli(capsys, "check", path, "-o", tmp_path)
    assert code == EXIT_INCONCLUSIVE, err
    assert "too coarse: the slowest component makes 1 step over the run" in out
    p = json.loads((tmp_path / "teleop_foam" / "summary.json").read_text())["passivity"]["figure5"]
    bonds = json.loads((tmp_path / "teleop_foam" / "summary.json").read_text())["bonds"]
    assert p["step"] == 5e-4 and p["verdict"] == "inconclusive" and p["steps_coarsest"] == 1
    # the bound holds the slave and compensator residuals (one-sided bonds: |residual| at the end)
    for b in ("slave", "compensator"):
        assert p["bond_errors"][b] >= abs(bonds[b]["residual"])
    assert p["residual_bound"] >= max(abs(bonds[b]["residual"]) for b in ("slave", "compensator"))
    assert 1e-4 < p["residual_bound"] < 0.5 * p["min_margin"]
    assert abs(bonds["slave"]["residual"]) > 50 * abs(bonds["slave"]["energy"])
    assert p["margin_lower"] > 0.5 * p["e0"]


# --------------------------------------------------------------------------- ports without a bond
def test_port_without_a_bond_is_unbounded_with_a_hint(tmp_path, capsys, builtin_dir):
    doc = shipped("figure5")
    doc["bonds"] = [b for b in doc["bonds"] if b["name"] != "environment"]
    code, out, err = run_cli(capsys, "check", write(tmp_path, doc), "--stop", "0.2", "-o", tmp_path)
    assert code == EXIT_INCONCLUSIVE, err
    assert "coupling error unbounded" in out and "the margin alone says passive" in out
    hints = [l.strip() for l in out.splitlines() if "hint:" in l]
    assert hints == ["hint: declare a bond on port foam.f_e x joint.v2 (\"bonds\": effort, flow and "
                     "each side's energy output) to bound the coupling error there"]
    p = json.loads((tmp_path / "figure5" / "summary.json").read_text())["passivity"]["figure5"]
    assert (p["verdict"], p["residual_bound"], p["passed"]) == ("inconclusive", None, False)
    assert p["unbonded_ports"] == ["foam.f_e x joint.v2"]
    import cosim                          # the Python API gives cosim check's exit code
    assert cosim.check(doc, stop=0.2).exit_code == EXIT_INCONCLUSIVE


# --------------------------------------------------------------------------- non-finite input: exit 2
@pytest.fixture(scope="module")
def md_fmus(tmp_path_factory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("md_fmus")
    return {"Mass": make_fmu(folder, "Mass", MASS), "Spring": make_fmu(folder, "Spring", SPRING)}


@pytest.mark.parametrize("literal", ["NaN", "Infinity", "-Infinity", "1e309", "1" + "0" * 400])
@pytest.mark.parametrize("where, path", [
    ('"e0": "1e-3 * 2"', "$.passivity[1].e0"),
    ('"gain": -0.5', "$.connections[2].gain"),
    ('"offset": 0.1', "$.connections[2].offset"),
    ('"stop": 1.0', "$.experiment.stop"),
    ('"step": 0.001', "$.components.mass.step"),
])
def test_non_finite_numbers_refused_at_their_json_path(tmp_path, capsys, md_fmus, literal, where, path):
    text = json.dumps(good_doc(md_fmus), indent=1)
    assert where in text
    key = where.split(":")[0]
    bad = write(tmp_path, text.replace(where, f"{key}: {literal}"))
    with pytest.raises(TopologyError) as info:
        load_topology(bad)
    assert [p.path for p in info.value.problems] == [path]
    assert "is not a finite number" in info.value.problems[0].message
    code, out, err = run_cli(capsys, "check", bad)
    assert code == EXIT_BAD_INPUT and path in err and "Traceback" not in err


@pytest.mark.parametrize("e0, message", [("1e308 * 10", "finite"),
                                         ("1e999", "too large for a double")])
def test_non_finite_e0_expression_refused(tmp_path, md_fmus, e0, message):
    doc = good_doc(md_fmus)
    doc["passivity"][1]["e0"] = e0
    with pytest.raises(TopologyError) as info:
        load_topology(write(tmp_path, doc))
    (problem,) = info.value.problems
    assert problem.path == "$.passivity[1].e0" and message in problem.message


def test_e0_expression_reading_nan_is_bad_input():
    class Slave:
        def get_value(self, name):
            return {"m": 2.0, "k": math.nan}[name]

    spec = PassivitySpec("net", (Port(*R("s.f", "m.v")),), "2 * s.m + s.k")
    with pytest.raises(ConfigurationError, match=r"\$\.passivity\[3\]\.e0: passivity 'net'"):
        evaluate_e0(spec, {"s": Slave()}, 3)
    spec = PassivitySpec("one", (Port(*R("s.f", "m.v")),), "s.k")
    with pytest.raises(ConfigurationError, match="nan is not a finite number"):
        evaluate_e0(spec, {"s": Slave()})


# --------------------------------------------------------------------------- non-finite FMU output: exit 3
BAD_SOURCE = '''
from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer, Real


class BadSource(Fmi2Slave):
    """A port of its own: force f = 1 N, velocity v = t (m/s), energy E = t**2 / 2 (J); from
    t_bad (s) on, v is NaN (kind 0), +inf (1) or -inf (2)."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.f, self.v, self.E = 1.0, 0.0, 0.0
        self.t_bad, self.kind = 0.05, 0
        for name in ("f", "v", "E"):
            self.register_variable(Real(name, causality=Fmi2Causality.output,
                                        initial=Fmi2Initial.exact))
        self.register_variable(Real("t_bad", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.tunable))
        self.register_variable(Integer("kind", causality=Fmi2Causality.parameter,
                                       variability=Fmi2Variability.tunable))

    def do_step(self, current_time, step_size):
        t = current_time + step_size
        self.E = 0.5 * t * t
        self.v = t if t < self.t_bad - 1e-12 else (float("nan"), float("inf"), -float("inf"))[self.kind]
        return True
'''


@pytest.fixture(scope="module")
def bad_source(tmp_path_factory) -> Path:
    return build_script_fmu(tmp_path_factory.mktemp("bad_source"), "BadSource", BAD_SOURCE)


@pytest.mark.parametrize("kind, shown", [(0, "nan"), (2, "-inf")])
def test_fmu_emitting_non_finite_stops_the_run_exit_3(tmp_path, capsys, bad_source, kind, shown):
    doc = {"experiment": {"stop": 0.2, "step": 0.01},
           "components": {"src": {"fmu": str(bad_source), "parameters": {"kind": kind}}},
           "bonds": [{"name": "port", "effort": "src.f", "flow": "src.v"}],
           "passivity": [{"name": "src_port", "ports": [{"effort": "src.f", "flow": "src.v"}]}]}
    path = write(tmp_path, doc)
    code, out, err = run_cli(capsys, "check", path, "-o", tmp_path)
    assert code == EXIT_FAILED and "Traceback" not in err and "PASS" not in out
    assert f"component 'src': output 'v' = {shown} at t = 0.05 s" in err
    rows = list(csv.reader(open(tmp_path / "topo" / "results.csv")))
    assert rows[0] == ["time", "src.f", "src.v", "src.E"]
    times = [float(r[0]) for r in rows[1:]]
    assert times == pytest.approx([0.0, 0.01, 0.02, 0.03, 0.04])      # every row before t = 0.05 s
    assert all(math.isfinite(float(x)) for r in rows[1:] for x in r)
    energy = list(csv.reader(open(tmp_path / "topo" / "energy.csv")))
    assert len(energy) == 1 + 5 and all(math.isfinite(float(x)) for x in energy[-1][:2])
    summary = json.loads((tmp_path / "topo" / "summary.json").read_text())
    assert summary["status"] == "failed" and summary["t_end"] == pytest.approx(0.04)
    assert (summary["error"]["component"], summary["error"]["variable"]) == ("src", "v")
    assert summary["error"]["time"] == pytest.approx(0.05) and summary["error"]["value"] == shown
    p = summary["passivity"]["src_port"]
    assert p["passed"] is False and p["verdict"] == "inconclusive"
    if kind == 0:                                  # cosim run: the same exit and message
        code, out, err = run_cli(capsys, "run", path, "-o", tmp_path / "run")
        assert code == EXIT_FAILED and "output 'v' = nan at t = 0.05 s" in err


def test_check_crash_is_exit_3_never_1(tmp_path, capsys, builtin_dir, monkeypatch):
    """An unexpected exception while checking a topology is a failed run (3), not 'active' (1)."""
    import cosim.api

    def boom(system, **options):
        raise RuntimeError("disk on fire")

    monkeypatch.setattr(cosim.api, "check", boom)
    junit = tmp_path / "r.xml"
    code, out, err = run_cli(capsys, "check", "figure5", "--junit", junit)
    assert code == EXIT_FAILED and "RuntimeError: disk on fire" in err and "Traceback" not in err
    assert next(ET.parse(junit).getroot().iter("error")).get("message") == "RuntimeError: disk on fire"
