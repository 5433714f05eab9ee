"""Interoperability: exported systems run in libcosim and match ``cosim run`` (Jacobi).

The reference is our own engine with the Jacobi algorithm (every connection
delayed one base step; a slower component's outputs published when the base
clock reaches the end of its step), which is what libcosim's ``fixedStep``
master does (``calculate_and_transfer`` after every base step, transfers only
when ``step_counter % lcm(decimation_source, decimation_target) == 0``).

Tolerance: for every recorded variable, ``max_t |y_libcosim - y_cosim| <=
1e-9 * max_t |y_cosim|`` (relative to the variable's range over the run).
What remains is round-off, not coupling: libcosim keeps time as integer
nanoseconds and hands each FMU the step ``t(k+1) - t(k)`` computed in double
(``cosim::to_double_duration``), which differs from ``h`` by an ulp at some
``k``; measured differences are about 1e-13 relative (full 4 s runs of
figure5 and teleop_foam: <= 9e-13).
"""

from __future__ import annotations

import argparse
import xml.etree.ElementTree as ET
from dataclasses import replace
from pathlib import Path

import pytest

from cosim.engine.formats.export_osp import (OSP_NAMESPACE, EccoConfiguration, OspExportError, OspExportWarning,
                              bond_mappings, export_osp)
from cosim.cli.export import add_parser as add_export_parser, command as run_export
from cosim.engine.formats.export_ssp import SspExportError, export_ssp
from cosim.engine.structure.system import Connection, System, VarRef
from cosim.engine.structure.topology import load_topology

from helpers import (REL_TOL, figure5_contact, quiet_libcosim as _quiet_libcosim, relative_differences,
                     run_cosim, run_libcosim)

libcosimpy = pytest.importorskip("libcosimpy")

NS = {"osp": OSP_NAMESPACE}


def _export(system: System, out: Path, **kw) -> Path:
    with pytest.warns(OspExportWarning):            # figure5's slave/compensator bonds
        return export_osp(system, out, **kw)


# --------------------------------------------------------------------------- systems
def teleop_foam_contact() -> System:
    """teleop_foam with the joint at 0.5 ms (multi-rate), 1.5 s, Jacobi: the slave reaches the
    foam at about 0.75 s."""
    system = load_topology("teleop_foam", stop=1.5, algorithm="jacobi")
    comps = {n: replace(c, step=5e-4 if n == "joint" else c.step)
             for n, c in system.components.items()}
    return replace(system, components=comps, experiment=replace(system.experiment, step=5e-4))


def figure5_without_sum() -> System:
    """figure5_contact without the compensator: joint.f_a = controller.f_s (no Sum),
    so SSP 1.0 can express every connection; foam.x keeps its LinearTransformation."""
    system = figure5_contact()
    conns = tuple(Connection((VarRef("controller", "f_s"),), c.target)
                  if str(c.target) == "joint.f_a" else c
                  for c in system.connections if c.target.component != "compensator")
    outputs = replace(system.outputs, variables=tuple(
        v for v in system.outputs.variables if v.component != "compensator"))
    return replace(system, components={k: v for k, v in system.components.items()
                                       if k != "compensator"},
                   connections=conns, bonds=(), passivity=(), outputs=outputs)


# --------------------------------------------------------------------------- tests
@pytest.mark.parametrize("make", [figure5_contact, teleop_foam_contact],
                         ids=["figure5", "teleop_foam"])
def test_exported_osp_runs_in_libcosim_like_cosim_jacobi(make, tmp_path):
    system = make()
    assert system.experiment.step == 0.0005            # joint at the base step, the rest at 2x
    assert {c.step for c in system.components.values()} == {0.0005, 0.001}
    ours = run_cosim(system, tmp_path / "cosim")
    theirs = run_libcosim(_export(system, tmp_path / "osp"), system)
    assert theirs.shape == ours.shape == (round(system.experiment.stop / 0.001),
                                          len(system.outputs.variables))
    rel = relative_differences(theirs, ours, system)
    bad = {k: v for k, v in rel.items() if not v <= REL_TOL}
    assert not bad, f"relative max differences above {REL_TOL}: {bad}"
    # a non-trivial run: the joint pressed the foam (f_e > 0.1 N) and the compensator saturated
    cols = [str(v) for v in system.outputs.variables]
    assert ours[:, cols.index("foam.f_e")].max() > 0.1
    assert ours[:, cols.index("compensator.f_comp")].max() > 0.5


def test_osp_document_maps_every_construct(tmp_path):
    system = figure5_contact()
    root = ET.parse(_export(system, tmp_path)).getroot()
    sims = {s.get("name"): s for s in root.find("osp:Simulators", NS)}
    assert set(sims) == set(system.components)
    assert float(sims["joint"].get("stepSize")) == 0.0005
    assert float(sims["foam"].get("stepSize")) == 0.001
    for name, sim in sims.items():                      # copied FMUs, referenced relatively
        assert (tmp_path / sim.get("source")).is_file()
    model = sims["foam"].find("osp:InitialValues/osp:InitialValue[@variable='model']/osp:String",
                              NS)
    assert model.get("value") == "hunt_crossley"
    assert float(sims["controller"].find(
        "osp:InitialValues/osp:InitialValue[@variable='B']/osp:Real", NS).get("value")) == 10.0
    funcs = root.find("osp:Functions", NS)
    assert [(f.tag.split("}")[1], f.get("name")) for f in funcs] == [
        ("LinearTransformation", "lt_foam_x"), ("Sum", "sum_joint_f_a")]
    assert funcs[0].get("offset") == "0.008" and funcs[0].get("factor") == "1.0"
    assert funcs[1].get("inputCount") == "2"
    bonds = [(c.get("powerBond"), [(v.get("simulator"), v.get("name"), v.get("causality"))
                                   for v in c]) for c in root.iter(f"{{{OSP_NAMESPACE}}}"
                                                                  "VariableConnection")
             if c.get("powerBond")]
    assert bonds == [("environment", [("foam", "f_e", "output"), ("joint", "f_e", "input")]),
                     ("environment", [("joint", "v2", "output"), ("foam", "v", "input")])]
    skipped = {m.bond.name: m.reason for m in bond_mappings(system) if not m.ok}
    assert set(skipped) == {"slave", "compensator"}
    assert "Sum" in skipped["slave"]


def test_summed_connection_with_gain_is_refused_by_name(tmp_path):
    system = load_topology("figure5", stop=0.1)
    conns = tuple(replace(c, gain=2.0) if str(c.target) == "joint.f_a" else c
                  for c in system.connections)
    with pytest.raises(OspExportError, match=r"connections\[4\] \(to joint.f_a\).*gain 2.0"):
        export_osp(replace(system, connections=conns), tmp_path)


def test_ecco_uses_the_exported_power_bond(tmp_path):
    """libcosim's ECCO accepts the bond (it refuses systems without power bonds)
    and follows the fixed-step trajectory to its own step-size error."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimObserver import CosimObserver
    system = figure5_contact()
    config = _export(system, tmp_path, ecco=EccoConfiguration(step_size=5e-4,
                                                              minimum_step_size=5e-4,
                                                              maximum_step_size=5e-4))
    assert ET.parse(config).getroot().find("osp:Algorithm", NS).text == "ecco"
    _quiet_libcosim()
    execution = CosimExecution.from_osp_config_file(str(config))
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    assert execution.simulate_until(int(round(system.experiment.stop * 1e9)))
    assert execution.status().current_time == 500_000_000
    i = execution.slave_index_from_instance_name("joint")
    vr = {x.name.decode(): x.reference for x in execution.slave_variables(i)}
    q2_ecco = observer.last_real_values(i, [vr["q2"]])[0]
    ours = run_cosim(system, tmp_path / "cosim")
    q2_fixed = ours[-1, [str(v) for v in system.outputs.variables].index("joint.q2")]
    assert abs(q2_ecco - q2_fixed) <= 0.02 * abs(q2_fixed)


@pytest.mark.slow
def test_export_cli_writes_a_loadable_folder(tmp_path, capsys):
    parser = argparse.ArgumentParser()
    add_export_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["export", "figure5", "--format", "osp", "-o", str(tmp_path / "x"),
                              "--stop", "0.2"])
    with pytest.warns(OspExportWarning):
        assert args.func(args) == 0
    config = tmp_path / "x" / "OspSystemStructure.xml"
    assert capsys.readouterr().out.strip() == str(config)
    assert float(ET.parse(config).getroot().find("osp:EndTime", NS).text) == 0.2
    bad = parser.parse_args(["export", "no_such_topology", "-o", str(tmp_path / "y")])
    assert run_export(bad) == 2
    assert "no_such_topology" in capsys.readouterr().err
    summed = parser.parse_args(["export", "figure5", "--format", "ssp", "-o",
                                str(tmp_path / "f.ssp")])
    assert run_export(summed) == 0                       # the sum becomes a SignalSum component
    assert (tmp_path / "f.ssp").exists() and (tmp_path / "f.energy.json").exists()


def test_exported_ssp_validates_and_runs_in_libcosim_like_cosim_jacobi(tmp_path):
    from fmpy.ssp.ssd import read_ssd
    system = figure5_without_sum()
    archive = export_ssp(system, tmp_path / "figure5.ssp")
    ssd = read_ssd(str(archive))                 # validates against the SSP 1.0 schema
    assert {c.name for c in ssd.system.elements} == set(system.components)
    ours = run_cosim(system, tmp_path / "cosim")
    theirs = run_libcosim(archive, system)
    assert theirs.shape == ours.shape == (500, len(system.outputs.variables))
    rel = relative_differences(theirs, ours, system)
    assert all(v <= REL_TOL for v in rel.values()), rel
    cols = [str(v) for v in system.outputs.variables]
    assert ours[:, cols.index("foam.f_e")].max() > 0.1       # the foam was reached




def test_ssp_export_refuses_more_sources_than_the_summing_fmu_has_by_name(tmp_path):
    system = load_topology("figure5", stop=0.1)
    k = next(i for i, c in enumerate(system.connections) if len(c.sources) == 2)
    wide = replace(system.connections[k], sources=system.connections[k].sources * 5)   # 10 sources
    system = replace(system, connections=system.connections[:k] + (wide,) + system.connections[k + 1:])
    with pytest.raises(SspExportError, match=rf"connections\[{k}\] \(to joint.f_a\) sums 10 sources"):
        export_ssp(system, tmp_path / "x.ssp")
    assert not (tmp_path / "x.ssp").exists()
