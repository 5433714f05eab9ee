"""Tests of the co-simulation engine: slave adapter, master algorithms, observers, execution.

Two kinds of slaves:
* ``MockSlave``: a pure-Python object with the adapter interface, to test the
  algorithms exactly (ordering, multirate, time grid, algebraic loops);
* hand-written C FMUs (``tests/cfmu/cfmu.c``) compiled here with gcc against
  the FMI 2.0 headers fmpy ships: "a topology of FMUs nobody here wrote".
"""

from __future__ import annotations

import csv
import importlib.util
import json
import math
import shutil
import time
from pathlib import Path

import numpy as np
import pytest

from cosim.engine.algorithm.algorithms import AlgebraicLoopWarning, Bus, make_algorithm
from cosim.engine.errors import AlgebraicLoopError, ConfigurationError, ConvergenceError, FMUError
from cosim.engine.execution import RunOptions, simulate
from cosim.engine.fmi.slave import FMUSlave, VariableInfo
from cosim.engine.structure.system import (Bond, Component, Connection, Experiment, OutputSpec, PassivitySpec,
                          Port, System, VarRef)

HERE = Path(__file__).parent


def V(text: str) -> VarRef:
    return VarRef.parse(text)


# =========================================================================== mock slaves
class MockSlave:
    """Pure-Python slave with the :class:`cosim.engine.fmi.slave.SlaveLike` interface.

    ``step(values, t, h)`` advances the state; ``output(values, t)`` sets the
    outputs from state and inputs (direct feed-through); ``feedthrough`` as in
    the adapter (``None``: undeclared).
    """

    def __init__(self, name, inputs=(), outputs=(), params=None, feedthrough=None,
                 step=None, output=None, can_state=True):
        self.name = name
        self.values = {v: 0.0 for v in (*inputs, *outputs)}
        self.values.update(params or {})
        self.variables = {}
        for k, v in enumerate(self.values):
            caus = "input" if v in inputs else "output" if v in outputs else "parameter"
            self.variables[v] = VariableInfo(v, k, "Real", caus, "continuous")
        self.feedthrough = {o: (feedthrough or {}).get(o, frozenset()) for o in outputs}
        if feedthrough:
            self.feedthrough.update(feedthrough)
        self._step, self._output = step, output
        self.can_get_set_state = can_state
        self.time = 0.0
        self.calls: list[tuple[float, float]] = []
        self.state_restores = 0

    # life cycle
    def instantiate(self, logging_on=False): pass
    def setup_experiment(self, start, stop=None, tolerance=None): self.time = start
    def set_start_values(self, values): self.values.update(values)
    def enter_initialization(self): self._out()
    def exit_initialization(self): self._out()
    def terminate(self): pass
    def free(self, failed_status=None): pass
    def enable_rollback(self, on=True): pass
    def get_value(self, name): return self.values[name]

    def _out(self):
        if self._output:
            self._output(self.values, self.time)

    # hot path
    def bind(self, inputs, u_index, U, reads, y_index, Y):
        self._in, self._rd, self.U, self.Y = list(zip(inputs, u_index)), list(zip(reads, y_index)), U, Y

    def set_inputs(self):
        for v, i in self._in:
            self.values[v] = self.U[i]
        self._out()

    def do_step(self, t, h):
        self.calls.append((t, h))
        if self._step:
            self._step(self.values, t, h)
        self.time = t + h
        self._out()

    def get_outputs(self):
        for v, i in self._rd:
            self.Y[i] = self.values[v]

    def get_state(self, state=None):
        return (dict(self.values), self.time, len(self.calls))

    def set_state(self, state):
        self.values, self.time = dict(state[0]), state[1]
        del self.calls[state[2]:]
        self.state_restores += 1

    def free_state(self, state): pass


def delay_slave(name):
    """``y(t_{n+1}) = u(t_n)``: a unit delay, no feed-through."""
    def step(v, t, h):
        v["y"] = v["u"]
    return MockSlave(name, ["u"], ["y"], step=step)


def clock_slave(name):
    """``y`` = its own time after each step (no inputs)."""
    def step(v, t, h):
        v["y"] = t + h
    return MockSlave(name, [], ["y"], step=step)


def affine_slave(name, a, b_of_t, feedthrough=True):
    """Algebraic ``y = a u + b(t)`` (direct feed-through declared or undeclared)."""
    def output(v, t):
        v["y"] = a * v["u"] + b_of_t(t)
    ft = {"y": frozenset({"u"}) if feedthrough else None}
    return MockSlave(name, ["u"], ["y"], feedthrough=ft, output=output)


def mock_system(components, connections, stop=1.0, step=0.1, algorithm="gauss-seidel",
                record=(), interval=None, max_iterations=0, tolerance=None, steps=None,
                passivity=(), bonds=()):
    comps = {n: Component(n, Path(f"{n}.fmu"), step=(steps or {}).get(n)) for n in components}
    conns = tuple(Connection(tuple(V(s) for s in (src if isinstance(src, (list, tuple)) else [src])),
                             V(dst), *rest) for src, dst, *rest in connections)
    return System("mock", Experiment(0.0, stop, step, algorithm, tolerance, max_iterations),
                  comps, conns, tuple(bonds), tuple(passivity),
                  OutputSpec(interval, tuple(V(r) for r in record)))


def run_mock(system, slaves, tmp_path, **opts):
    return simulate(system, RunOptions(tmp_path, **opts), slave_factory=lambda n, c: slaves[n])


def read_csv(path):
    with open(path) as f:
        rows = list(csv.reader(f))
    return rows[0], np.array([[float(x) for x in r] for r in rows[1:]])


# =========================================================================== algorithms
@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_chain_ordering_jacobi_vs_gauss_seidel(tmp_path, algorithm):
    """Chain clock -> delay B -> delay C, declared backwards (C, B, A).

    Gauss-Seidel steps A, B, C (topological order), so C sees A's value of
    the same macro step: C.y(t_n) = t_n exactly. Jacobi delays every
    connection one step: B.y(t_n) = t_{n-1}, C.y(t_n) = t_{n-2}.
    """
    slaves = {"C": delay_slave("C"), "B": delay_slave("B"), "A": clock_slave("A")}
    sy = mock_system(["C", "B", "A"], [("A.y", "B.u"), ("B.y", "C.u")], stop=1.0, step=0.1,
                     algorithm=algorithm, record=["A.y", "B.y", "C.y"])
    res = run_mock(sy, slaves, tmp_path)
    assert res.ok and res.algorithm == algorithm
    _, data = read_csv(res.results_csv)
    t = data[:, 0]
    n = np.arange(len(t))
    tn = lambda k: np.where(k >= 0, 0.1 * np.maximum(k, 0), 0.0)  # noqa: E731
    assert np.allclose(data[:, 1], t, atol=1e-15, rtol=0)
    if algorithm == "gauss-seidel":
        assert list(make_algorithm(sy, slaves, _bound_bus(sy, slaves)).order) == ["A", "B", "C"]
        assert np.allclose(data[:, 3], t, atol=1e-15, rtol=0)
    else:
        assert np.allclose(data[:, 2], tn(n - 1), atol=1e-15, rtol=0)
        assert np.allclose(data[:, 3], tn(n - 2), atol=1e-15, rtol=0)


def _bound_bus(sy, slaves):
    bus = Bus(sy, slaves)
    bus.bind(slaves)
    return bus


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_multirate_step_counts_sizes_and_integer_time_grid(tmp_path, algorithm):
    """Base step h = 0.1 s over [0, 1]: N = 10. A component with step 3h steps at
    n = 0, 3, 6, 9 with sizes 3h, 3h, 3h and h (cut at stop); every communication
    point is exactly start + n*h (bit-equal), never an accumulated sum.
    Jacobi publishes the slow outputs when the base clock reaches the end of
    the slow step; Gauss-Seidel right after the step (look-ahead)."""
    fast, slow = clock_slave("fast"), clock_slave("slow")
    sy = mock_system(["fast", "slow"], [], stop=1.0, step=0.1, steps={"slow": 0.3},
                     record=["fast.y", "slow.y"], algorithm=algorithm)
    res = run_mock(sy, {"fast": fast, "slow": slow}, tmp_path)
    assert res.ok and res.steps == 10 and res.t_end == 0.0 + 10 * 0.1
    assert [t for t, _ in fast.calls] == [0.0 + n * 0.1 for n in range(10)]
    assert all(h == 0.1 for _, h in fast.calls)
    assert [t for t, _ in slow.calls] == [0.0 + n * 0.1 for n in (0, 3, 6, 9)]
    assert [h for _, h in slow.calls] == [3 * 0.1, 3 * 0.1, 3 * 0.1, 1 * 0.1]
    acc, accumulated = 0.0, []
    for _ in range(10):
        accumulated.append(acc)
        acc += 0.1
    assert accumulated != [t for t, _ in fast.calls]    # the test can tell t += h apart
    _, data = read_csv(res.results_csv)
    if algorithm == "jacobi":
        expect_slow = [0.0, 0.0, 0.0, 0.3, 0.3, 0.3, 0.6, 0.6, 0.6, 0.9, 1.0]
    else:
        expect_slow = [0.0, 0.3, 0.3, 0.3, 0.6, 0.6, 0.6, 0.9, 0.9, 0.9, 1.0]
    assert np.allclose(data[:, 2], expect_slow, atol=1e-15, rtol=0)
    assert np.allclose(data[:, 0], np.arange(11) * 0.1, atol=1e-15, rtol=0)


def test_step_not_a_multiple_is_reported(tmp_path):
    sy = mock_system(["a"], [], step=0.1, steps={"a": 0.25})
    with pytest.raises(ConfigurationError, match=r"components\.a\.step = 0\.25 s is not an integer multiple"):
        run_mock(sy, {"a": clock_slave("a")}, tmp_path)


def test_connection_gain_offset_and_summed_sources(tmp_path):
    """target = gain * (a.y + b.y) + offset, read by a delay slave one step later."""
    a, b, d = clock_slave("a"), clock_slave("b"), delay_slave("d")
    sy = mock_system(["a", "b", "d"], [(["a.y", "b.y"], "d.u", -2.0, 0.5)], stop=0.5, step=0.1,
                     algorithm="jacobi", record=["d.y"])
    res = run_mock(sy, {"a": a, "b": b, "d": d}, tmp_path)
    _, data = read_csv(res.results_csv)
    t = data[:, 0]
    expect = np.where(t > 0, -2.0 * 2 * (t - 0.1).clip(0) + 0.5, 0.0)
    assert np.allclose(data[:, 1], expect, atol=1e-14, rtol=0)


def test_algebraic_loop_detected_and_listed(tmp_path):
    """Two affine slaves feeding each other with declared feed-through: a certain loop."""
    slaves = {"g1": affine_slave("g1", 0.5, lambda t: 1.0), "g2": affine_slave("g2", 0.5, lambda t: 0.0)}
    sy = mock_system(["g1", "g2"], [("g1.y", "g2.u"), ("g2.y", "g1.u")])
    with pytest.raises(AlgebraicLoopError) as info:
        run_mock(sy, slaves, tmp_path)
    assert info.value.cycles == [["g1.y", "g2.u", "g2.y", "g1.u", "g1.y"]]
    assert "algebraic loop: g1.y -> g2.u -> g2.y -> g1.u -> g1.y" in str(info.value)
    assert "max_iterations" in str(info.value)


def test_undeclared_feedthrough_loop_only_warns(tmp_path):
    """Without ModelStructure dependencies a loop is only assumed: warned, run with a delay."""
    slaves = {"g1": affine_slave("g1", 0.5, lambda t: 1.0, feedthrough=False),
              "g2": affine_slave("g2", 0.5, lambda t: 0.0, feedthrough=False)}
    sy = mock_system(["g1", "g2"], [("g1.y", "g2.u"), ("g2.y", "g1.u")], stop=0.2)
    with pytest.warns(AlgebraicLoopWarning, match=r"possible algebraic loop g1\.y -> g2\.u"):
        res = run_mock(sy, slaves, tmp_path)
    assert res.ok and res.algebraic_loops[0]["certain"] is False


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_fixed_point_iteration_solves_linear_loop(tmp_path, algorithm):
    """y1 = a u1 + t, y2 = c u2 + d, u2 = y1, u1 = y2: u1 = (c t + d) / (1 - a c).

    Iterated with rollback at every macro step (and at t_0 in initialisation);
    the recorded values equal the closed form to 1e-12 at every point, and the
    restored states leave exactly one accepted doStep per macro step.
    """
    a, c, d = 0.5, -0.5, 2.0
    g1 = affine_slave("g1", a, lambda t: t)
    g2 = affine_slave("g2", c, lambda t: d)
    sy = mock_system(["g1", "g2"], [("g1.y", "g2.u"), ("g2.y", "g1.u")], stop=1.0, step=0.1,
                     algorithm=algorithm, record=["g1.u", "g1.y", "g2.y"], max_iterations=100,
                     tolerance=1e-14)
    res = run_mock(sy, {"g1": g1, "g2": g2}, tmp_path)
    assert res.ok, res.error
    _, data = read_csv(res.results_csv)
    t = data[:, 0]
    u1 = (c * t + d) / (1 - a * c)
    assert np.max(np.abs(data[:, 1] - u1)) < 1e-12
    assert np.max(np.abs(data[:, 2] - (a * u1 + t))) < 1e-12
    assert len(g1.calls) == 10 and [tt for tt, _ in g1.calls] == [n * 0.1 for n in range(10)]
    assert g1.state_restores > 10          # it did iterate (contraction |a c| = 0.25)
    assert res.algebraic_loops == [{"cycle": ["g1.y", "g2.u", "g2.y", "g1.u", "g1.y"],
                                    "certain": True, "iterated": True}]


def test_fixed_point_iteration_divergence_fails_the_run(tmp_path):
    """|a c| = 4 > 1: the iteration diverges; the run fails naming the loop and time."""
    g1, g2 = affine_slave("g1", 2.0, lambda t: 1.0), affine_slave("g2", 2.0, lambda t: 0.0)
    sy = mock_system(["g1", "g2"], [("g1.y", "g2.u"), ("g2.y", "g1.u")], max_iterations=20)
    with pytest.raises(ConvergenceError):  # already at t_0, during initialisation
        raise_if_failed(run_mock(sy, {"g1": g1, "g2": g2}, tmp_path))
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["status"] == "failed" and summary["error"]["time"] == 0.0
    assert "g1, g2" in summary["error"]["component"]


def raise_if_failed(res):
    if res.error is not None:
        raise res.error
    return res


def test_loop_without_state_support_cannot_be_iterated(tmp_path):
    g1 = affine_slave("g1", 0.5, lambda t: 1.0)
    g2 = affine_slave("g2", 0.5, lambda t: 0.0)
    g2.can_get_set_state = False
    sy = mock_system(["g1", "g2"], [("g1.y", "g2.u"), ("g2.y", "g1.u")], max_iterations=10)
    with pytest.raises(AlgebraicLoopError, match="g2 cannot get/set its FMU state"):
        run_mock(sy, {"g1": g1, "g2": g2}, tmp_path)


# =========================================================================== C FMUs
def _load_builder():
    spec = importlib.util.spec_from_file_location("cfmu_build", HERE / "cfmu" / "build.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def cfmus(tmp_path_factory):
    if shutil.which("gcc") is None:
        pytest.skip("gcc not available")
    out = tmp_path_factory.mktemp("cfmu")
    build = _load_builder()
    return {n: build.build_fmu(n, out) for n in ("Decay", "Gain", "Force", "Mass")}


def fmu_system(cfmus, components, connections, stop, step, algorithm="gauss-seidel",
               record=(), bonds=(), passivity=(), interval=None):
    comps = {n: Component(n, cfmus[kind], params) for n, (kind, params) in components.items()}
    conns = tuple(Connection(tuple(V(s) for s in ([src] if isinstance(src, str) else src)), V(dst), *rest)
                  for src, dst, *rest in connections)
    return System("cfmu", Experiment(0.0, stop, step, algorithm), comps, conns, tuple(bonds),
                  tuple(passivity), OutputSpec(interval, tuple(V(r) for r in record)))


def test_slave_adapter_start_values_of_every_type(cfmus):
    s = FMUSlave("decay", cfmus["Decay"])
    try:
        s.instantiate()
        s.setup_experiment(0.0, 1.0)
        s.set_start_values({"a": 2, "x0": 3.5, "offset_steps": 7.0, "frozen": True, "label": "probe"})
        s.enter_initialization()
        s.exit_initialization()
        assert (s.get_value("a"), s.get_value("x"), s.get_value("steps"), s.get_value("frozen"),
                s.get_value("label")) == (2.0, 3.5, 7, True, "probe")
        with pytest.raises(ConfigurationError, match=r"has no parameter 'aa'; did you mean 'a'"):
            s.set_start_values({"aa": 1.0})
        with pytest.raises(ConfigurationError, match=r"'offset_steps' \(Integer\): cannot set it to 1.5"):
            s.set_start_values({"offset_steps": 1.5})
        with pytest.raises(ConfigurationError, match="'x' is a output variable"):
            s.set_start_values({"x": 1.0})
        assert s.feedthrough == {"x": frozenset(), "steps": frozenset()} and s.can_get_set_state
    finally:
        s.terminate()
        s.free()


def test_decay_fmu_matches_closed_form(cfmus, tmp_path):
    """x' = -a x + b u with u = c (a Gain FMU, k = 0): x = x* + (x0 - x*) e^{-a t},
    x* = b c / a. Exact integration in the FMU and a constant input: agreement
    to 1e-12 at every recorded point; the Integer output counts the steps."""
    a, x0, b, c = 2.0, 1.5, 0.5, 3.0
    sy = fmu_system(cfmus, {"decay": ("Decay", {"a": a, "x0": x0, "b": b}),
                            "src": ("Gain", {"k": 0.0, "c": c})},
                    [("src.y", "decay.u")], stop=2.0, step=0.01, record=["decay.x", "decay.steps"],
                    interval=0.05)
    res = simulate(sy, RunOptions(tmp_path))
    assert res.ok, res.error
    header, data = read_csv(res.results_csv)
    assert header == ["time", "decay.x", "decay.steps"]
    t = data[:, 0]
    assert np.allclose(t, np.arange(41) * 0.05, atol=1e-12, rtol=0)
    xs = b * c / a
    assert np.max(np.abs(data[:, 1] - (xs + (x0 - xs) * np.exp(-a * t)))) < 1e-12
    assert np.array_equal(data[:, 2], np.round(t / 0.01))
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["status"] == "ok" and summary["sim_time"] == pytest.approx(2.0)
    assert summary["rtf"] > 0 and summary["wall_time"] > 0


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_decay_gain_feedback_matches_discrete_closed_form(cfmus, tmp_path, algorithm):
    """Decay.x -> Gain (u -> k u + c) -> Decay.u: ZOH coupling is exactly a linear recursion.

    With e = e^{-a h}, q = b (1 - e) / a:
    Gauss-Seidel (Decay first, it has no feed-through): x_{n+1} = e x_n + q (k x_n + c);
    Jacobi (Gain's output one step late): x_{n+1} = e x_n + q (k x_{n-1} + c), x_{-1} = x_0.
    """
    a, b, k, c, x0, h = 1.0, 1.0, -3.0, 1.0, 2.0, 0.05
    sy = fmu_system(cfmus, {"gain": ("Gain", {"k": k, "c": c}), "decay": ("Decay", {"a": a, "b": b, "x0": x0})},
                    [("decay.x", "gain.u"), ("gain.y", "decay.u")], stop=1.0, step=h,
                    algorithm=algorithm, record=["decay.x", "gain.y"])
    res = simulate(sy, RunOptions(tmp_path))
    assert res.ok, res.error
    _, data = read_csv(res.results_csv)
    e, q = math.exp(-a * h), b * (1 - math.exp(-a * h)) / a
    x = [x0]
    prev = x0
    for _ in range(20):
        held = x[-1] if algorithm == "gauss-seidel" else prev
        prev = x[-1]
        x.append(e * x[-1] + q * (k * held + c))
    assert np.max(np.abs(data[:, 1] - np.array(x))) < 1e-12
    # the two couplings differ by far more than the tolerance: the test tells them apart
    assert res.algebraic_loops == []


def test_fmu_failure_mid_run_keeps_results_and_names_component(cfmus, tmp_path):
    """Decay returns fmi2Error from doStep once t >= 0.5 s: the run stops, results.csv
    keeps every finished step (t = 0 .. 0.5 s), summary.json names component, function,
    status and time."""
    a, x0 = 1.0, 1.0
    sy = fmu_system(cfmus, {"decay": ("Decay", {"a": a, "x0": x0, "fail_time": 0.5}),
                            "src": ("Gain", {"k": 0.0, "c": 0.0})},
                    [("src.y", "decay.u")], stop=1.0, step=0.1, record=["decay.x"])
    res = simulate(sy, RunOptions(tmp_path))
    assert res.status == "failed"
    err = res.error
    assert isinstance(err, FMUError)
    assert (err.component, err.function, err.status_name, err.time) == ("decay", "fmi2DoStep", "fmi2Error", 0.5)
    assert "failing on purpose at t = 0.5" in str(err)
    _, data = read_csv(tmp_path / "results.csv")
    assert np.allclose(data[:, 0], np.arange(6) * 0.1, atol=1e-12, rtol=0)
    assert np.max(np.abs(data[:, 1] - x0 * np.exp(-a * data[:, 0]))) < 1e-12
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["status"] == "failed"
    assert {k: summary["error"][k] for k in ("component", "function", "status", "time")} == \
        {"component": "decay", "function": "fmi2DoStep", "status": "fmi2Error", "time": 0.5}
    assert summary["t_end"] == pytest.approx(0.5)


def test_unknown_variable_in_connection_is_a_configuration_error(cfmus, tmp_path):
    sy = fmu_system(cfmus, {"decay": ("Decay", {}), "src": ("Gain", {})},
                    [("src.yy", "decay.u")], stop=1.0, step=0.1)
    with pytest.raises(ConfigurationError, match=r"component 'src' has no variable 'yy'; did you mean 'y'"):
        simulate(sy, RunOptions(tmp_path))


def _force_mass(cfmus, tmp_path, h, algorithm, F, m, v0, e0=None):
    passivity = ()
    if e0 is not None:
        passivity = (PassivitySpec("mass_port", (Port(V("force.F"), V("mass.v")),), e0),)
    sy = fmu_system(cfmus, {"force": ("Force", {"F0": F}), "mass": ("Mass", {"m": m, "v0": v0})},
                    [("force.F", "mass.F"), ("mass.v", "force.v")], stop=1.0, step=h,
                    algorithm=algorithm, record=["mass.x", "mass.v"],
                    bonds=[Bond("push", V("force.F"), V("mass.v"), V("force.E"), V("mass.E"))], passivity=passivity)
    return simulate(sy, RunOptions(tmp_path))


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_bond_energy_and_first_order_residual(cfmus, tmp_path, algorithm):
    """Constant force F on a mass m from v0 over T = 1 s.

    The mass's own E is the exact work F (v0 T + F T^2 / (2m)); the force source
    and the bond (ZOH at step start) both give F (v0 T + F T (T - h) / (2m)).
    The bond residual (flow side - effort side) is F^2 T h / (2m): first order,
    halving h halves it (ratio 2 to 1e-9).
    """
    F, m, v0, T = 2.0, 0.5, 0.3, 1.0
    out = {}
    for h in (0.01, 0.005):
        res = _force_mass(cfmus, tmp_path / f"h{h}", h, algorithm, F, m, v0)
        assert res.ok, res.error
        bond = res.bonds["push"]
        exact = F * (v0 * T + F * T ** 2 / (2 * m))
        zoh = F * (v0 * T + F * T * (T - h) / (2 * m))
        assert bond["flow_energy"] == pytest.approx(exact, rel=1e-12)
        assert bond["effort_energy"] == pytest.approx(zoh, rel=1e-12)
        assert bond["energy"] == pytest.approx(zoh, rel=1e-12)
        assert bond["residual"] == pytest.approx(F ** 2 * T * h / (2 * m), rel=1e-9)
        assert bond["effort_energy_variable"] == "force.E" and bond["flow_energy_variable"] == "mass.E"
        out[h] = bond["residual"]
        header, data = read_csv(res.energy_csv)
        assert header[:5] == ["time", "push.energy", "push.effort_energy", "push.flow_energy", "push.residual"]
        t = data[:, 0]
        assert np.allclose(data[:, 3], F * (v0 * t + F * t ** 2 / (2 * m)), rtol=0, atol=1e-12)
    assert out[0.01] / out[0.005] == pytest.approx(2.0, rel=1e-9)


def test_passivity_margin_with_e0_expression(cfmus, tmp_path):
    """A mass thrown against a constant force (v0 < 0 < F) gives back its kinetic
    energy before taking work: with e0 = m v0^2 / 2 (an expression over FMU
    variables) the margin E_n + e0 dips to the discrete minimum of
    E_n = F (v0 n h + F h^2 n (n-1) / (2m)), found here in closed form."""
    F, m, v0, h = 2.0, 0.5, -1.2, 0.01
    res = _force_mass(cfmus, tmp_path, h, "jacobi", F, m, v0, e0="0.5 * mass.m * mass.v0 * mass.v0")
    assert res.ok, res.error
    p = res.passivity["mass_port"]
    n = np.arange(101)
    E = F * (v0 * n * h + F * h ** 2 * n * (n - 1) / (2 * m))
    e0 = 0.5 * m * v0 ** 2
    k = int(np.argmin(E))
    assert p["e0"] == pytest.approx(e0, rel=1e-15)
    assert p["min_margin"] == pytest.approx(E[k] + e0, abs=1e-12)
    assert p["t_min"] == pytest.approx(k * h, abs=1e-12)
    assert p["passed"] is bool(E[k] + e0 >= -1e-9)
    assert p["passed"] is False and -0.02 < p["min_margin"] < 0   # ZOH makes it dip just below 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert set(summary) >= {"passivity", "bonds", "sim_time", "wall_time", "rtf", "status"}
    assert summary["passivity"]["mass_port"]["t_min"] == pytest.approx(k * h, abs=1e-12)


def test_progress_callback_and_bar(tmp_path):
    """The progress callback sees increasing times ending at stop (about 200 calls)."""
    seen = []
    sy = mock_system(["a"], [], stop=1.0, step=0.001, record=["a.y"], interval=0.01)
    res = run_mock(sy, {"a": clock_slave("a")}, tmp_path, progress=True,
                   progress_callback=lambda t, stop: seen.append((t, stop)))
    assert res.ok and len(seen) == 200 and seen[-1] == (pytest.approx(1.0, abs=1e-12), 1.0)
    assert all(b[0] > a[0] for a, b in zip(seen, seen[1:]))
    _, data = read_csv(res.results_csv)
    assert len(data) == 101 and data[-1, 1] == pytest.approx(1.0, abs=1e-12)


def test_recording_failure_mid_run_fails_the_run_and_keeps_earlier_rows(tmp_path, formatter_children):
    """The formatter child dying mid-run is a failed run (RecordingError), not a lost file.

    10 s at 1 ms is 10001 rows, several hand-offs of a batch; at t = 5 s, once the formatter
    has written rows, the slave's step kills the child (SIGKILL); the next hand-off meets it dead."""
    from cosim.engine.errors import RecordingError
    sy = mock_system(["clk"], [], stop=10.0, step=0.001, record=["clk.y"])
    results = tmp_path / "results.csv"

    def step_then_kill(v, t, h):
        v["y"] = t + h
        if t < 5.0 <= t + h:
            deadline = time.monotonic() + 30.0
            while results.read_text().count("\n") < 101 and time.monotonic() < deadline:
                time.sleep(0.01)
            for pid in formatter_children.pids():
                formatter_children.kill(pid)

    with pytest.warns(UserWarning, match="could not finish the file"):
        res = run_mock(sy, {"clk": MockSlave("clk", [], ["y"], step=step_then_kill)}, tmp_path,
                       format_child=True)
    assert res.status == "failed" and isinstance(res.error, RecordingError)
    assert 5.0 <= res.error.time < 10.0 and res.error.path.endswith("results.csv")
    header, data = read_csv(tmp_path / "results.csv")
    assert header == ["time", "clk.y"] and len(data) >= 100
    np.testing.assert_allclose(data[:, 1], data[:, 0], rtol=0, atol=1e-15)   # kept rows are right
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["status"] == "failed" and summary["error"]["type"] == "RecordingError"
