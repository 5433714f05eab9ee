"""The whole network as one co-simulation FMU (``cosim export --format fmu``).

Reference: ``cosim run`` with the Jacobi algorithm, which is how fmpy's
container FMU couples its members (every member steps, then every connection
is applied). Tolerance: for every exposed output, ``max_t |y_fmu - y_cosim|
<= 1e-9 * max_t |y_cosim|``. Measured: 0 (bit-identical) on teleop_foam with
its summed inputs (SignalSum members), its 0.5 ms joint (an inner container)
and its feed-through outputs (probes), in fmpy and in libcosim; the tolerance
leaves room for other platforms' libm. The shipped topologies themselves are
Gauss-Seidel; the network FMU then differs in kind, which the exporter warns
about and the last test measures.
"""

from __future__ import annotations

import argparse
import json
import warnings
import zipfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from cosim.engine.execution import RunOptions, simulate
from cosim.engine.formats.export_fmu import (FmuExportError, FmuExportWarning, order_links, export_fmu,
                              plan_network)
from cosim.cli.export import add_parser as add_export_parser, command as run_export
from cosim.engine.structure.system import Connection, System, VarRef
from cosim.engine.structure.topology import load_topology

REL_TOL = 1e-9
STOP = 1.5                       # s: the probe reaches the foam (wall 10 mm) at about 1.1 s


# --------------------------------------------------------------------------- helpers
def run_cosim(system: System, out: Path) -> np.ndarray:
    """Our engine's results.csv: structured array, columns ``time`` + outputs.variables."""
    result = simulate(system, RunOptions(out_dir=out, write_summary=False))
    assert result.ok, result.error
    return np.genfromtxt(result.results_csv, delimiter=",", names=True, deletechars="")


def run_fmpy(fmu: Path, system: System) -> np.ndarray:
    """fmpy alone steps the network FMU at its own step over the system's time span."""
    from fmpy import read_model_description, simulate_fmu
    md = read_model_description(str(fmu))
    h = float(md.defaultExperiment.stepSize)
    return simulate_fmu(str(fmu), start_time=system.experiment.start,
                        stop_time=system.experiment.stop, output_interval=h,
                        output=[str(v) for v in system.outputs.variables])


def worst_relative(fmu_rows: np.ndarray, cosim_rows: np.ndarray, system: System) -> dict:
    """``max|a - b| / max|b|`` per recorded variable, on the common time grid."""
    np.testing.assert_allclose(fmu_rows["time"], cosim_rows["time"], rtol=0, atol=1e-12)
    out = {}
    for v in map(str, system.outputs.variables):
        b = cosim_rows[v]
        out[v] = float(np.abs(fmu_rows[v] - b).max() / max(np.abs(b).max(), 1e-300))
    return out


def multirate_teleop(**overrides) -> System:
    """teleop_foam (1 ms) with the joint at 0.5 ms: the multi-rate case (an inner container)."""
    system = load_topology("teleop_foam", algorithm="jacobi", **overrides)
    comps = {n: replace(c, step=5e-4 if n == "joint" else c.step)
             for n, c in system.components.items()}
    return replace(system, components=comps, experiment=replace(system.experiment, step=5e-4))


@pytest.fixture(scope="module")
def teleop(tmp_path_factory):
    """teleop_foam (sums, 0.5 ms joint, feed-through outputs), Jacobi, exported and run."""
    tmp = tmp_path_factory.mktemp("teleop")
    system = multirate_teleop(stop=STOP)
    fmu = export_fmu(system, tmp / "Network.fmu")
    return system, fmu, run_cosim(system, tmp / "cosim")


# --------------------------------------------------------------------------- contract
def test_network_fmu_passes_fmpy_validation(teleop):
    from fmpy.validation import validate_fmu
    _, fmu, _ = teleop
    assert validate_fmu(str(fmu)) == []


def test_network_fmu_in_fmpy_reproduces_cosim_jacobi(teleop):
    """Sums (SignalSum, no extra delay), the 0.5 ms joint in an inner container, probes."""
    system, fmu, ref = teleop
    rows = run_fmpy(fmu, system)
    assert len(rows) == len(ref) == round(STOP / 1e-3) + 1
    worst = worst_relative(rows, ref, system)
    assert max(worst.values()) <= REL_TOL, worst
    assert ref["foam.f_e"].max() > 0.1           # the run reaches the foam: contact is tested


def test_network_fmu_layout_and_parameters(teleop):
    """Step = largest component step; joint stepped at 0.5 ms inside; topology values as starts."""
    from fmpy import read_model_description
    system, fmu, _ = teleop
    md = read_model_description(str(fmu))
    assert float(md.defaultExperiment.stepSize) == 1e-3
    assert md.coSimulation.modelIdentifier == "container_fmu"
    by_name = {v.name: v for v in md.modelVariables}
    assert by_name["controller.B"].causality == "parameter"
    assert float(by_name["controller.B"].start) == 10.0          # from the topology
    assert by_name["foam.model"].start == "hunt_crossley"
    assert float(by_name["joint.k_t"].start) == 10000.0         # FMU default, inner container
    outputs = {v.name for v in md.modelVariables if v.causality == "output"}
    assert outputs == {str(v) for v in system.outputs.variables}
    with zipfile.ZipFile(fmu) as zf:
        config = json.loads(zf.read("resources/container.json"))
        inner_dir = next(c["path"] for c in config["components"] if c["name"] == "rate_2")
        inner = json.loads(zf.read(f"resources/{inner_dir}/resources/container.json"))
    assert config["fixedStepSize"] == 1e-3 and inner["fixedStepSize"] == 5e-4
    assert {c["name"] for c in inner["components"]} == {"joint"}


def test_changed_parameter_start_value_acts_like_set(teleop, tmp_path):
    """Setting a network parameter in fmpy == ``--set`` in cosim (here controller.B = 20)."""
    from fmpy import simulate_fmu
    system, fmu, _ = teleop
    changed = multirate_teleop(stop=0.3, sets=["controller.B=20"])
    ref = run_cosim(changed, tmp_path / "cosim")
    rows = simulate_fmu(str(fmu), stop_time=0.3, output_interval=1e-3,
                        start_values={"controller.B": 20.0},
                        output=[str(v) for v in system.outputs.variables])
    worst = worst_relative(rows, ref, changed)
    assert max(worst.values()) <= REL_TOL, worst


def _hand_and_master(tmp_path: Path, gain: float = 1.0, offset: float = 0.0) -> System:
    """Operator hand on a free master (uniform 1 ms): plain connections, optionally a gain."""
    base = load_topology("teleop_foam", stop=0.5, algorithm="jacobi")
    comps = {n: replace(base.components[n], step=1e-3) for n in ("operator", "master")}
    conns = (Connection((VarRef("master", "x"),), VarRef("operator", "x"), gain, offset),
             Connection((VarRef("master", "v"),), VarRef("operator", "v")),
             Connection((VarRef("operator", "f_u"),), VarRef("master", "f")))
    outputs = replace(base.outputs, variables=(VarRef("operator", "f_u"), VarRef("master", "x"),
                                               VarRef("master", "v")))
    return System("hand_and_master", replace(base.experiment, step=1e-3), comps, conns,
                  outputs=outputs)


@pytest.mark.parametrize("gain", [1.0, 0.5])
def test_uniform_topology_with_and_without_linear_transformation(tmp_path, gain):
    """No sums (plain connections) and a gain (a SignalSum with k1 = gain)."""
    system = _hand_and_master(tmp_path, gain)
    with warnings.catch_warnings():
        warnings.simplefilter("error", FmuExportWarning)          # Jacobi, consistent start
        fmu = export_fmu(system, tmp_path / "Hand.fmu")
    ref = run_cosim(system, tmp_path / "cosim")
    worst = worst_relative(run_fmpy(fmu, system), ref, system)
    assert max(worst.values()) <= REL_TOL, worst
    assert ref["master.x"].max() > 1e-3           # the hand moves the master: 5 mm by 0.5 s


@pytest.mark.slow
def test_network_fmu_runs_as_one_libcosim_component(teleop):
    """libcosim (libcosimpy) loads the network FMU as a single slave and matches cosim."""
    pytest.importorskip("libcosimpy")
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave
    system, fmu, ref = teleop
    log_output_level(CosimLogLevel.ERROR)
    ex = CosimExecution.from_step_size(step_size=1_000_000)             # 1 ms in ns
    i = ex.add_local_slave(CosimLocalSlave(fmu_path=str(fmu), instance_name="network"))
    observer = CosimObserver.create_last_value()
    ex.add_observer(observer)
    vrs = {v.name.decode(): v.reference for v in ex.slave_variables(i)}
    names = [str(v) for v in system.outputs.variables]
    rows = []
    for _ in range(round(STOP / 1e-3)):
        assert ex.step()
        rows.append(observer.last_real_values(i, [vrs[n] for n in names]))
    ex.stop()
    rows = np.array(rows)
    for k, n in enumerate(names):
        b = ref[n][1:]
        assert np.abs(rows[:, k] - b).max() <= REL_TOL * max(np.abs(b).max(), 1e-300), n


# --------------------------------------------------------------------------- transfer order
def test_transfer_order_reads_feedthrough_outputs_before_their_inputs_change():
    """b.z depends on b.u: the link reading b.z must precede the one setting b.u;
    a sum's inputs precede its output; ties keep declaration order."""
    r = VarRef.parse
    links = [(r("a.y"), r("b.u")), (r("b.z"), r("c.w")), (r("c.q"), r("s.u1")),
             (r("s.y"), r("a.x")), (r("a.y"), r("s.u2"))]
    feed = {"b": {"z": frozenset({"u"})}, "a": {"y": frozenset()}, "c": {"q": None}}
    order, broken = order_links(links, feed, ["s"])
    pos = {link: k for k, link in enumerate(order)}
    assert pos[links[1]] < pos[links[0]]                 # read b.z before setting b.u
    assert pos[links[2]] < pos[links[3]] and pos[links[4]] < pos[links[3]]
    assert broken == [] and sorted(order, key=str) == sorted(links, key=str)
    loop = [(r("a.y"), r("b.u")), (r("b.z"), r("a.x"))]
    _, broken = order_links(loop, {"a": {"y": None}, "b": {"z": None}}, [])
    assert len(broken) == 1 and "algebraic loop" in broken[0]


# --------------------------------------------------------------------------- bad input
def _with_steps(system: System, **steps: float) -> System:
    comps = {n: replace(c, step=steps.get(n, c.step)) for n, c in system.components.items()}
    return replace(system, components=comps)


def test_step_that_does_not_divide_the_network_step_is_refused():
    system = _with_steps(load_topology("teleop_foam", algorithm="jacobi"), joint=0.0004)
    with pytest.raises(FmuExportError, match=r"components\.joint\.step = 0\.0004 s does not "
                                             r"divide .* 0\.001 s"):
        plan_network(system, Path("SignalSum.fmu"))


def test_connection_between_two_faster_rates_is_refused():
    """foam at 0.25 ms, joint at 0.5 ms, rest 1 ms: foam.f_e -> joint.f_e crosses."""
    system = _with_steps(load_topology("teleop_foam", algorithm="jacobi"), foam=0.00025,
                         joint=0.0005)
    with pytest.raises(FmuExportError, match=r"foam\.f_e -> joint\.f_e .*Give both the "
                                             r"same step"):
        plan_network(system, Path("SignalSum.fmu"))


def test_sum_of_sources_on_both_sides_of_a_rate_boundary_is_refused():
    """joint.f_a = controller.f_s + compensator.f_comp with the compensator at the joint's 0.5 ms."""
    system = _with_steps(multirate_teleop(), compensator=0.0005)
    with pytest.raises(FmuExportError, match=r"connections\[7\] \(to joint\.f_a.*sums sources "
                                             r"of different steps"):
        plan_network(system, Path("SignalSum.fmu"))


def test_offset_that_breaks_the_initial_values_warns_naming_the_connection(tmp_path):
    """operator.x = master.x + 2 mm starts at 2 mm, operator.x starts at 0 and f_u depends
    on it: the container's one Jacobi initialisation transfer gives f_u(0) = 0, cosim -6 N."""
    system = _hand_and_master(tmp_path, 1.0, 0.002)
    with pytest.warns(FmuExportWarning, match=r"connections\[0\] \(to operator\.x\): starts "
                                              r"at 0\.002 .*operator\.f_u depends on it"):
        export_fmu(system, tmp_path / "Hand.fmu")


def test_gauss_seidel_topology_warns_naming_the_algorithm(tmp_path):
    system = load_topology("figure5", stop=0.01)
    with pytest.warns(FmuExportWarning, match=r"experiment\.algorithm = 'gauss-seidel'.*"
                                              r"--algorithm jacobi"):
        export_fmu(system, tmp_path / "F5.fmu")


@pytest.mark.slow
def test_cli_exports_and_reports_bad_output_name(tmp_path, capsys):
    parser = argparse.ArgumentParser()
    add_export_parser(parser.add_subparsers(dest="command"))
    ok = parser.parse_args(["export", "figure5", "--format", "fmu", "-o", str(tmp_path / "N.fmu"),
                            "--stop", "0.01"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FmuExportWarning)
        assert run_export(ok) == 0
    assert (tmp_path / "N.fmu").is_file()
    bad = parser.parse_args(["export", "figure5", "--format", "fmu", "-o", str(tmp_path / "N.zip")])
    assert run_export(bad) == 2
    assert "must end in '.fmu'" in capsys.readouterr().err
    more = parser.parse_args(["export", "figure5", "--format", "fmu", "-o", str(tmp_path / "E.fmu"),
                              "--stop", "0.01", "--expose", "joint.E_diss"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FmuExportWarning)
        assert run_export(more) == 0
    from fmpy import read_model_description
    outputs = {v.name for v in read_model_description(str(tmp_path / "E.fmu")).modelVariables
               if v.causality == "output"}
    assert "joint.E_diss" in outputs and "joint.E_diss" not in {
        v.name for v in read_model_description(str(tmp_path / "N.fmu")).modelVariables}
    typo = parser.parse_args(["export", "figure5", "--format", "fmu", "-o", str(tmp_path / "T.fmu"),
                              "--expose", "joint.E_dis"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FmuExportWarning)
        assert run_export(typo) == 2
    assert "did you mean 'E_diss'" in capsys.readouterr().err


# --------------------------------------------------------------------------- semantics gap
def test_difference_to_the_gauss_seidel_original_is_small_in_position(teleop, tmp_path):
    """What the export changes: Jacobi instead of Gauss-Seidel coupling (one step of delay).

    Positions agree to 0.2 % of their range and the peak foam force to 1 %; forces
    chatter differently (up to several % of their range), which is why the
    network FMU is compared with ``--algorithm jacobi`` above.
    """
    system, fmu, _ = teleop
    gs = run_cosim(replace(system, experiment=replace(system.experiment,
                                                      algorithm="gauss-seidel")),
                   tmp_path / "gs")
    rows = run_fmpy(fmu, system)
    worst = worst_relative(rows, gs, system)
    assert worst["joint.q2"] <= 2e-3 and worst["master.x"] <= 2e-3, worst
    assert abs(rows["foam.f_e"].max() / gs["foam.f_e"].max() - 1) <= 1e-2
    assert max(worst.values()) > REL_TOL          # it is a different coupling, not identical
