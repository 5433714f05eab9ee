"""Topology loading: the JSON Schema, the semantic checks and the safe e0 expressions.

The loader only reads model descriptions, so most tests use small FMUs made
here from a hand-written ``modelDescription.xml`` (declared units, types,
causalities, bounds and an enumeration fully under the test's control). The
shipped topologies are loaded against the built-in FMUs.
"""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema
import pytest

from cosim.engine.structure import expr
from cosim.engine.structure.system import Bond, Connection, PassivitySpec, Port, VarRef
from cosim.engine.structure.topology import (Problem, TopologyError, load_schema, load_topology,
                            resolve_topology, shipped_topologies)

from helpers import MASS, SPRING, good_doc, make_fmu, write


@pytest.fixture(scope="module")
def fmus(tmp_path_factory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("fmus")
    return {"Mass": make_fmu(folder, "Mass", MASS), "Spring": make_fmu(folder, "Spring", SPRING),
            "MEOnly": make_fmu(folder, "MEOnly", MASS[:2], cosim=False)}


def problems_of(path: Path, **kw) -> list[Problem]:
    with pytest.raises(TopologyError) as info:
        load_topology(path, **kw)
    return info.value.problems


def only(problems: list[Problem], path: str) -> Problem:
    hits = [p for p in problems if p.path == path]
    assert len(hits) == 1, f"expected one problem at {path}, got {problems}"
    return hits[0]


def broken(tmp_path, fmus, edit, **kw) -> list[Problem]:
    doc = good_doc(fmus)
    edit(doc)
    return problems_of(write(tmp_path, doc), **kw)


# --------------------------------------------------------------------------- expressions
@pytest.mark.parametrize("text, value", [
    ("2 + 3 * 4", 14.0), ("(2 + 3) * 4", 20.0), ("-2 ** 2", -4.0), ("2 ** 3 ** 2", 512.0),
    ("1 / 4 * 2", 0.5), ("2 * -3", -6.0), ("+1.5e-3 - -1", 1.0015), ("10 - 4 - 3", 3.0),
    ("2 ** -1", 0.5), ("((1))", 1.0)])
def test_expression_precedence(text, value):
    assert expr.evaluate(text, lambda ref: pytest.fail("no variables")) == pytest.approx(value, rel=1e-15)


def test_expression_variables_and_theorem1_e0():
    e = expr.parse("2 * joint.f_c2 * compensator.delta_c2")
    assert e.variables == {VarRef("joint", "f_c2"), VarRef("compensator", "delta_c2")}
    values = {VarRef("joint", "f_c2"): 0.45, VarRef("compensator", "delta_c2"): 8e-4}
    assert e.evaluate(values.__getitem__) == pytest.approx(7.2e-4, rel=1e-15)   # J


def test_expression_structured_name_is_one_variable():
    e = expr.parse("bus.a.b + 1")
    assert e.variables == {VarRef("bus", "a.b")}
    assert e.evaluate(lambda ref: 2.0) == 3.0


@pytest.mark.parametrize("text, token, reason", [
    ("max(a.b, 1)", "max(a.b, 1)", "function calls"),
    ("__import__('os').system('x')", "__import__('os').system('x')", "function calls"),
    ("(1).real", "(1).real", "attribute access"),
    ("a.b[0]", "a.b[0]", "subscripts"),
    ("lambda: 1", "lambda: 1", "lambda"),
    ("x + 1", "x", "bare name"),
    ("a.b < 1", "a.b < 1", "comparisons"),
    ("'text'", "'text'", "only numbers"),
    ("True", "True", "only numbers"),
    ("1j", "1j", "only numbers"),
    ("7 // 2", "//", "operator '//'"),
    ("7 % 2", "%", "operator '%'"),
    ("a.b and 1", "a.b and 1", "boolean operators"),
    ("~1", "~1", "operator '~'"),
    ("1 +", "+", "incomplete"),
    ("(1 + 2", "(1", "never closed"),
    ("1 $ 2", "$", "invalid syntax"),
    ("", None, "empty"),
])
def test_expression_rejections_name_the_token(text, token, reason):
    with pytest.raises(expr.ExpressionError) as info:
        expr.parse(text)
    assert info.value.token == token
    assert reason in str(info.value)


@pytest.mark.parametrize("text, reason", [
    ("1 / (a.b - 1)", "division by zero"), ("10.0 ** 400", "arithmetic error"),
    ("(0 - 8) ** (1 / 3)", "arithmetic error")])
def test_expression_arithmetic_errors(text, reason):
    with pytest.raises(expr.ExpressionError, match=reason):
        expr.evaluate(text, lambda ref: 1.0)


def test_expression_lookup_errors_propagate():
    with pytest.raises(KeyError):
        expr.evaluate("a.b", {}.__getitem__)


# --------------------------------------------------------------------------- schema
def test_schema_is_valid_draft_2020_12_and_accepts_a_full_example_and_the_shipped_files(fmus):
    schema = load_schema()
    jsonschema.Draft202012Validator.check_schema(schema)
    jsonschema.validate(good_doc(fmus), schema)
    for path in shipped_topologies().values():
        jsonschema.validate(json.loads(path.read_text()), schema)


def test_json_syntax_error_gives_line_and_column(tmp_path):
    path = write(tmp_path, '{\n  "experiment": {"stop": 1,, "step": 0.1}\n}')
    (p,) = problems_of(path)
    assert p.path == "$" and p.file == str(path)
    assert "line 2, column 28" in p.message   # the second comma


def test_schema_violations_all_reported_with_paths(tmp_path, fmus):
    def edit(d):
        d["experiment"]["step"] = -1
        d["components"]["mass"]["paramters"] = {}
        d["connections"][0]["to"] = "nodot"
        d["bonds"][0].pop("flow")
        d["passivity"][0]["ports"][0]["sign"] = 2
    probs = broken(tmp_path, fmus, edit)
    assert "exclusiveMinimum" not in only(probs, "$.experiment.step").message
    assert only(probs, "$.experiment.step").message == "-1 must be > 0"
    assert only(probs, "$.components.mass.paramters").suggestion == "did you mean parameters?"
    assert "component.variable" in only(probs, "$.connections[0].to").message
    assert "'flow' is a required property" in only(probs, "$.bonds[0]").message
    assert only(probs, "$.passivity[0].ports[0].sign").message == "2 must be one of 1, -1"


# --------------------------------------------------------------------------- a good topology
def test_good_topology_resolves_everything(tmp_path, fmus):
    system = load_topology(write(tmp_path, good_doc(fmus)))
    assert system.name == "mass_spring"
    exp = system.experiment
    assert (exp.start, exp.stop, exp.step, exp.algorithm) == (0.0, 1.0, 0.001, "jacobi")
    assert system.components["mass"].step == 0.001 and system.components["spring"].step == 0.002
    assert system.components["mass"].parameters == {"m": 2.0, "n": 3, "flag": True, "mode": "b",
                                                   "model": 2, "c": 0.5}
    assert isinstance(system.components["mass"].parameters["m"], float)
    assert system.components["spring"].fmu == fmus["Spring"]
    assert system.connections[2] == Connection((VarRef("spring", "f"),) * 2, VarRef("mass", "f"),
                                               -0.5, 0.1)
    assert system.bonds == (
        Bond("spring", VarRef("spring", "f"), VarRef("mass", "v"), VarRef("spring", "E"),
             VarRef("mass", "E")),
        Bond("explicit", VarRef("spring", "f"), VarRef("mass", "v"), None, VarRef("mass", "E")))
    assert system.passivity[0] == PassivitySpec(
        "net", (Port(VarRef("spring", "f"), VarRef("mass", "v"), -1.0),),
        "2 * mass.m * (spring.k + 1) ** 0.5")
    assert system.passivity[1].e0 == pytest.approx(2e-3, rel=1e-15)   # constant folded to J
    assert system.outputs.interval == 0.004
    assert system.outputs.variables == (VarRef("mass", "x"), VarRef("spring", "f"))


def test_overrides_stop_step_algorithm_and_sets(tmp_path, fmus):
    system = load_topology(write(tmp_path, good_doc(fmus)), stop=3.0, step=0.0005,
                           algorithm="gauss-seidel",
                           sets=["mass.m=4.5", "mass.n=7", "mass.flag=false", "mass.model=free",
                                 "mass.mode=hello world", "spring.k=1e3"])
    assert system.experiment.stop == 3.0 and system.experiment.algorithm == "gauss-seidel"
    # --step rescales every component step by 0.0005/0.002 = 1/4, keeping the 1:2 ratio
    assert system.components["spring"].step == pytest.approx(0.0005, rel=1e-12)
    assert system.components["mass"].step == pytest.approx(0.00025, rel=1e-12)
    assert system.experiment.step == pytest.approx(0.00025, rel=1e-12)
    assert system.components["mass"].parameters | {} == {"m": 4.5, "n": 7, "flag": False,
                                                        "mode": "hello world", "model": 1, "c": 0.5}
    assert system.components["spring"].parameters == {"k": 1000.0}


def test_default_output_interval_is_the_experiment_step(tmp_path, fmus):
    doc = good_doc(fmus)
    del doc["outputs"]
    system = load_topology(write(tmp_path, doc))
    assert system.outputs.interval == 0.002 and system.outputs.variables == ()


def test_relative_fmu_path_is_relative_to_the_topology_file(tmp_path, fmus):
    doc = good_doc(fmus)
    sub = tmp_path / "models"
    sub.mkdir()
    (sub / "Spring.fmu").write_bytes(fmus["Spring"].read_bytes())
    doc["components"]["spring"]["fmu"] = "models/Spring.fmu"
    system = load_topology(write(tmp_path, doc))
    assert system.components["spring"].fmu == (sub / "Spring.fmu")


# --------------------------------------------------------------------------- semantic errors
def test_unknown_component_and_variable_with_did_you_mean(tmp_path, fmus):
    def edit(d):
        d["connections"][0]["from"] = "mas.x"
        d["connections"][1]["from"] = "mass.V"
        d["connections"][2]["from"][1] = "spring.ff"
    probs = broken(tmp_path, fmus, edit)
    p = only(probs, "$.connections[0].from")
    assert "unknown component 'mas'" in p.message and p.suggestion == "did you mean mass?"
    assert only(probs, "$.connections[1].from").suggestion == "did you mean mass.v?"
    p = only(probs, "$.connections[2].from[1]")
    assert "unknown variable 'spring.ff'" in p.message and p.suggestion.startswith("did you mean spring.f")


def test_input_fed_twice(tmp_path, fmus):
    probs = broken(tmp_path, fmus, lambda d: d["connections"].append({"from": "mass.E", "to": "spring.x"}))
    p = only(probs, "$.connections[4].to")
    assert "spring.x is fed twice" in p.message and "$.connections[0]" in p.message


def test_to_must_be_an_input_and_from_an_output(tmp_path, fmus):
    def edit(d):
        d["connections"][0] = {"from": "spring.x", "to": "mass.x"}
        d["connections"][1] = {"from": "mass.m", "to": "spring.k"}
    probs = broken(tmp_path, fmus, edit)
    to = only(probs, "$.connections[0].to")
    assert "mass.x has causality output" in to.message and "swap" in to.suggestion
    assert "must be an output" in only(probs, "$.connections[0].from").message
    assert "parameters" in only(probs, "$.connections[1].to").suggestion
    assert "mass.m has causality parameter" in only(probs, "$.connections[1].from").message


def test_unit_and_type_mismatch(tmp_path, fmus):
    def edit(d):
        d["connections"].append({"from": "mass.x", "to": "spring.xmm"})
        d["connections"][3] = {"from": "mass.x", "to": "spring.n_in"}
    probs = broken(tmp_path, fmus, edit)
    assert only(probs, "$.connections[4].from").message == \
        "unit mismatch: mass.x is in m but spring.xmm is in mm"
    assert "type mismatch: mass.x is Real but spring.n_in is Integer" in \
        only(probs, "$.connections[3].from").message


def test_unit_check_can_be_waived_for_a_converting_gain(tmp_path, fmus):
    doc = good_doc(fmus)
    doc["connections"].append({"from": "mass.x", "to": "spring.xmm", "gain": 1000,
                               "check_units": False})
    assert load_topology(write(tmp_path, doc)).connections[-1].gain == 1000.0


def test_integer_connections_take_no_gain_or_sum(tmp_path, fmus):
    probs = broken(tmp_path, fmus, lambda d: d["connections"][3].update(gain=2))
    assert "only allowed between Real" in only(probs, "$.connections[3]").message


def test_missing_fmu_file_and_unknown_builtin(tmp_path, fmus):
    def edit(d):
        d["components"]["mass"]["fmu"] = "nowhere/Mass.fmu"
        d["components"]["spring"]["fmu"] = "TendonJiont"
    probs = broken(tmp_path, fmus, edit)
    p = only(probs, "$.components.mass.fmu")
    assert "FMU file not found" in p.message and str(tmp_path / "nowhere" / "Mass.fmu") in p.message
    p = only(probs, "$.components.spring.fmu")
    assert "neither a built-in FMU nor an .fmu file" in p.message
    assert p.suggestion == "did you mean TendonJoint?"
    # nothing else is reported about the unloadable components' variables
    assert len(probs) == 2


def test_model_exchange_only_fmu_is_rejected(tmp_path, fmus):
    probs = broken(tmp_path, fmus, lambda d: d["components"]["mass"].update(fmu=str(fmus["MEOnly"])))
    assert "does not support co-simulation" in only(probs, "$.components.mass.fmu").message


@pytest.mark.parametrize("name, value, fragment, suggestion", [
    ("mm", 1.0, "unknown parameter mass.mm", "did you mean mass.m?"),
    ("x", 1.0, "mass.x is not a settable parameter (causality output", None),
    ("w", 1.0, "mass.w is not a settable parameter (causality calculatedParameter", None),
    ("f", 1.0, "mass.f is not a settable parameter (causality input", "connect inputs instead"),
    ("m", "heavy", "parameter mass.m must be a finite number (Real)", None),
    ("m", True, "parameter mass.m must be a finite number (Real)", None),
    ("m", -1.0, "parameter mass.m = -1.0 is outside the declared range [0, inf]", None),
    ("n", 1.5, "parameter mass.n must be an integer (Integer)", None),
    ("flag", 1, "parameter mass.flag must be true or false (Boolean)", None),
    ("mode", 3, "parameter mass.mode must be a string (String)", None),
    ("model", "hunt_crossley", "must be one of free, kelvin_voigt (Enumeration)", None),
])
def test_bad_parameters(tmp_path, fmus, name, value, fragment, suggestion):
    probs = broken(tmp_path, fmus, lambda d: d["components"]["mass"]["parameters"].update({name: value}))
    p = only(probs, f"$.components.mass.parameters.{name}")
    assert fragment in p.message
    assert p.suggestion == suggestion


@pytest.mark.parametrize("text, fragment, suggestion", [
    ("mass.mm=1", "unknown parameter mass.mm", "did you mean mass.m?"),
    ("mas.m=1", "unknown component 'mas'", "did you mean mass?"),
    ("mass.m", "not of the form component.variable=value", "e.g. --set joint.k_t=20000"),
    ("mass.m=abc", "parameter mass.m must be a finite number", None),
    ("mass.flag=maybe", "must be true or false", None),
    ("mass.x=1", "not a settable parameter", None),
])
def test_bad_set_overrides(tmp_path, fmus, text, fragment, suggestion):
    probs = problems_of(write(tmp_path, good_doc(fmus)), sets=[text])
    p = only(probs, f"--set {text}")
    assert fragment in p.message and p.suggestion == suggestion and p.file is None
    assert str(p).startswith(f"command line: --set {text}: ")


def test_step_sizes(tmp_path, fmus):
    def edit(d):
        d["components"]["mass"]["step"] = 0.0015   # base 0.0015; the default 0.002 is no multiple
        d["outputs"]["interval"] = 0.0025
    probs = broken(tmp_path, fmus, edit)
    p = only(probs, "$.experiment.step")
    assert "component 'spring': step 0.002 s is not an integer multiple of the base step 0.0015 s" \
        in p.message
    assert p.suggestion == "use 0.0015 or 0.003"
    probs = broken(tmp_path, fmus, lambda d: d["outputs"].update(interval=0.0025))
    assert "output interval 0.0025 s is not an integer multiple of the base step 0.001 s" in \
        only(probs, "$.outputs.interval").message
    probs = broken(tmp_path, fmus, lambda d: d["components"]["spring"].update(step=0))
    assert only(probs, "$.components.spring.step").message == "0 must be > 0"
    probs = problems_of(write(tmp_path, good_doc(fmus)), step=-1e-3)
    assert "the step must be > 0 s" in only(probs, "--step").message


def test_stop_not_after_start(tmp_path, fmus):
    probs = broken(tmp_path, fmus, lambda d: d["experiment"].update(start=2.0))
    assert "stop = 1 s must be greater than start = 2 s" in only(probs, "$.experiment.stop").message
    probs = problems_of(write(tmp_path, good_doc(fmus)), stop=0.0)
    assert "must be greater than start" in only(probs, "--stop").message


def test_unknown_algorithm(tmp_path, fmus):
    probs = broken(tmp_path, fmus, lambda d: d["experiment"].update(algorithm="gauss_seidel"))
    p = only(probs, "$.experiment.algorithm")
    assert "unknown algorithm 'gauss_seidel'" in p.message and p.suggestion == "did you mean gauss-seidel?"
    p = only(problems_of(write(tmp_path, good_doc(fmus)), algorithm="jacoby"), "--algorithm")
    assert p.suggestion == "did you mean jacobi?"


def test_bond_passivity_and_output_variables(tmp_path, fmus):
    def edit(d):
        d["bonds"][0]["flow"] = "mass.vv"
        d["bonds"][1]["flow_energy"] = "mass.EE"
        d["bonds"][1]["effort"] = "mass.count"
        d["passivity"][0]["ports"][0]["effort"] = "spring.F"
        d["passivity"][1]["name"] = "net"
        d["outputs"]["variables"].append("spring.fx")
    probs = broken(tmp_path, fmus, edit)
    assert only(probs, "$.bonds[0].flow").suggestion == "did you mean mass.v?"
    assert only(probs, "$.bonds[1].flow_energy").suggestion == "did you mean mass.E?"
    assert "bond effort mass.count is of type Integer" in only(probs, "$.bonds[1].effort").message
    assert only(probs, "$.passivity[0].ports[0].effort").suggestion == "did you mean spring.f?"
    assert "duplicate passivity name 'net'" in only(probs, "$.passivity[1].name").message
    assert only(probs, "$.outputs.variables[2]").suggestion.startswith("did you mean spring.")


def test_e0_expressions(tmp_path, fmus):
    probs = broken(tmp_path, fmus, lambda d: d["passivity"][0].update(e0="2 * mass.mm * spring.k"))
    p = only(probs, "$.passivity[0].e0")
    assert "unknown variable 'mass.mm'" in p.message and p.suggestion == "did you mean mass.m?"
    probs = broken(tmp_path, fmus, lambda d: d["passivity"][0].update(e0="abs(spring.k)"))
    p = only(probs, "$.passivity[0].e0")
    assert "does not parse" in p.message and "'abs(spring.k)'" in p.message


def test_every_problem_reported_at_once(tmp_path, fmus):
    def edit(d):
        d["experiment"]["algorithm"] = "rk4"
        d["components"]["mass"]["parameters"]["mm"] = 1
        d["connections"][0]["to"] = "spring.q"
        d["connections"][1]["to"] = "spring.x"
        d["bonds"][0]["effort"] = "sprong.f"
        d["passivity"][0]["e0"] = "1 +"
    probs = broken(tmp_path, fmus, edit, sets=["spring.kk=1"])
    assert {p.path for p in probs} == {
        "$.experiment.algorithm", "$.components.mass.parameters.mm", "$.connections[0].to",
        "$.connections[1].from", "$.bonds[0].effort", "$.passivity[0].e0", "--set spring.kk=1"}
    # the unit check of connections[1] (m/s -> m) and the unknown-variable check are both there
    assert "unit mismatch" in only(probs, "$.connections[1].from").message
    text = str(TopologyError(probs))
    assert text.startswith("7 problems in topology:")
    assert all(str(p) in text for p in probs)


def test_topology_name_resolution(tmp_path):
    shipped = shipped_topologies()
    assert {"teleop_foam", "teleop_foam_nocomp", "figure5", "figure5_nocomp",
            "theorem1_broken"} <= set(shipped)
    assert resolve_topology("figure5") == shipped["figure5"]
    assert resolve_topology("figure5.json") == shipped["figure5"]
    with pytest.raises(TopologyError) as info:
        resolve_topology("figure6")
    assert info.value.problems[0].suggestion.startswith("did you mean figure5")


# --------------------------------------------------------------------------- shipped topologies
SHIPPED = ["teleop_foam", "teleop_foam_nocomp", "figure5", "figure5_nocomp", "theorem1_broken"]


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_topologies_load_against_the_builtin_fmus(name, builtin_dir):
    system = load_topology(name)
    assert all(c.fmu.parent == builtin_dir for c in system.components.values())
    joint_step = 5e-4 if name.startswith(("figure5", "theorem1")) else 1e-3   # multi-rate or not
    assert system.experiment.step == pytest.approx(joint_step, rel=1e-12)   # the joint's step
    assert system.experiment.algorithm == "gauss-seidel"
    assert system.components["joint"].step == pytest.approx(joint_step, rel=1e-12)
    assert system.components["controller"].step == pytest.approx(1e-3, rel=1e-12)
    assert system.outputs.interval == pytest.approx(1e-3, rel=1e-12)
    passivity = {p.name: p for p in system.passivity}
    assert "figure5" in passivity
    ports = passivity["figure5"].ports
    assert ports[0] == Port(VarRef("controller", "f_s"), VarRef("joint", "v1"), 1.0)
    assert ports[1] == Port(VarRef("foam", "f_e"), VarRef("joint", "v2"), -1.0)


def test_full_scenario_wiring(builtin_dir):
    system = load_topology("teleop_foam")
    wiring = {str(c.target): sorted(map(str, c.sources)) for c in system.connections}
    assert wiring == {
        "operator.x": ["master.x"], "operator.v": ["master.v"],
        "master.f": ["controller.f_m", "operator.f_u"],
        "controller.x_m": ["master.x"], "controller.v_m": ["master.v"],
        "controller.x_s": ["joint.q1"], "controller.v_s": ["joint.v1"],
        "joint.f_a": ["compensator.f_comp", "controller.f_s"],
        "compensator.q": ["joint.q1"], "joint.f_e": ["foam.f_e"],
        "foam.x": ["joint.q2"], "foam.v": ["joint.v2"]}
    assert system.experiment.stop == 4.0
    e0 = system.passivity[0].e0
    # Theorem I per element: e0 = 2 (f_c1 Delta_c1 + f_c2 Delta_c2) = 2 (0.55 * 1e-4 + 0.45 * 8e-4) J
    values = {VarRef("joint", "f_c1"): 0.55, VarRef("compensator", "delta_c1"): 1e-4,
              VarRef("joint", "f_c2"): 0.45, VarRef("compensator", "delta_c2"): 8e-4}
    assert expr.parse(e0).evaluate(values.__getitem__) == pytest.approx(8.3e-4, rel=1e-12)
