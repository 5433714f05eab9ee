"""SSP / OSP systems run here: the summing FMU, the importers, and foreign-convention fixtures.

Reference runs are libcosim's (libcosimpy, ``fixedStep``), driven by the
helpers of ``tests/test_interop.py``. Tolerance, as there: for every
recorded variable ``max_t |y_libcosim - y_cosim| <= 1e-9 * max_t |y_cosim|``;
what remains is libcosim's integer-nanosecond clock (about 1e-13 measured).

Fixtures (``tests/data``) are written by hand, by the SSP 1.0 standard and
libcosim's reading of it (``foreign_ssp``: parameters in .ssv files bound by
``ParameterBindings/@source``, ``ssc:Real`` connector types, OSP step-size
annotations, a summing FMU as a component) and by libcosim's
OspSystemStructure format (``foreign_osp``: input-first
VariableConnections, a Sum function, a LinearTransformation, a power bond).
The FMUs are copied in at test time.
"""

from __future__ import annotations

import json
import shutil
import zipfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from cosim.cli import main
from cosim.engine.execution import RunOptions, simulate
from cosim.engine.formats.export_osp import export_osp
from cosim.engine.formats.export_ssp import expand_sums, export_ssp
from cosim.engine.formats.import_osp import load_osp
from cosim.engine.formats.import_ssp import load_ssp
from cosim.engine.structure.system import OutputSpec, VarRef
from cosim.engine.structure.topology import TopologyError

pytest.importorskip("libcosimpy")
from helpers import (REL_TOL, figure5_contact, relative_differences,  # noqa: E402
                     run_cosim, run_libcosim)

DATA = Path(__file__).parent / "data"
SSP_FMUS = {"Operator", "TeleopController", "FrictionCompensator", "SignalSum", "TendonJoint",
            "Environment"}


# --------------------------------------------------------------------------- helpers
def _fixture(name: str, tmp: Path, fmus: dict[str, Path], fmu_dir: str = "") -> Path:
    """Copy ``tests/data/<name>`` to ``tmp`` and the built-in FMUs into ``fmu_dir`` there."""
    dest = tmp / name
    shutil.copytree(DATA / name, dest)
    for n, path in fmus.items():
        if n in SSP_FMUS:
            shutil.copy(path, dest / fmu_dir / f"{n}.fmu")
    return dest


def _pack(folder: Path, archive: Path) -> Path:
    with zipfile.ZipFile(archive, "w", zipfile.ZIP_DEFLATED) as zf:
        for f in sorted(folder.rglob("*")):
            if f.is_file() and not f.name.endswith(".energy.json"):
                zf.write(f, f.relative_to(folder).as_posix())
    return archive


def _columns(system) -> list[str]:
    return [str(v) for v in system.outputs.variables]


def _summary(system, out: Path) -> dict:
    result = simulate(system, RunOptions(out_dir=out))
    assert result.ok, result.error
    return json.loads((out / "summary.json").read_text())


# --------------------------------------------------------------------------- summing FMU
def test_signal_sum_validates_and_feeds_through(builtin_fmus):
    """Zero validation problems; y = sum k_i u_i + offset, read right after fmi2SetReal."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    from fmpy.validation import validate_fmu
    path = builtin_fmus["SignalSum"]
    assert validate_fmu(str(path)) == []
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    (y,) = md.outputs
    assert sorted(d.name for d in y.dependencies) == [f"u{i}" for i in range(1, 9)]
    assert y.variable.initial == "exact" and float(y.variable.start) == 0.0
    slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path)),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="s")
    slave.instantiate()
    try:
        slave.setupExperiment(startTime=0.0)
        slave.setReal([vr["k2"], vr["offset"]], [-3.0, 0.25])
        slave.enterInitializationMode()
        slave.setReal([vr["u1"], vr["u2"]], [1.5, 2.0])
        assert slave.getReal([vr["y"]]) == [1.5 - 6.0 + 0.25]        # before any step
        slave.exitInitializationMode()
        slave.setReal([vr["u8"]], [0.125])
        assert slave.getReal([vr["y"]]) == [1.5 - 6.0 + 0.25 + 0.125]
        slave.doStep(0.0, 1e-3)
        assert slave.getReal([vr["y"]]) == [1.5 - 6.0 + 0.25 + 0.125]
        slave.terminate()
    finally:
        slave.freeInstance()


# --------------------------------------------------------------------------- exported SSP with a sum
@pytest.mark.slow
def test_exported_ssp_with_summing_fmu_matches_libcosim_and_costs_one_step(tmp_path):
    """Must-show: the exported SSP (summed joint.f_a replaced by SignalSum) runs in
    libcosim like ``cosim run exported.ssp --algorithm jacobi`` (<= 1e-9 relative).
    Against the original topology: Gauss-Seidel is bit-identical (the sum sits
    between its sources and the joint, no delay); Jacobi delays joint.f_a one
    more base step, exactly: f_a(t_n) = f_s(t_{n-2}) + f_comp(t_{n-2})."""
    original = figure5_contact()                              # 0.5 s, Jacobi, foam reached
    archive = export_ssp(original, tmp_path / "figure5.ssp")
    assert (tmp_path / "figure5.energy.json").is_file()
    imported = load_ssp(archive, algorithm="jacobi")
    assert "sum_joint_f_a" in imported.components
    assert imported.bonds == original.bonds and imported.passivity == original.passivity
    ours = run_cosim(imported, tmp_path / "cosim")
    theirs = run_libcosim(archive, imported)
    rel = relative_differences(theirs, ours, imported)
    assert all(v <= REL_TOL for v in rel.values()), rel
    assert ours[:, _columns(imported).index("foam.f_e")].max() > 0.1

    # the delay, exactly, at the base step (0.5 ms): joint.f_a is an input we can read
    probe = OutputSpec(0.0005, tuple(VarRef.parse(v) for v in (
        "controller.f_s", "compensator.f_comp", "joint.f_a")))
    rows = {}
    for label, system in (("direct", original), ("sum", expand_sums(original))):
        rows[label] = run_cosim(replace(system, outputs=probe), tmp_path / f"probe_{label}")
    for label, lag in (("direct", 1), ("sum", 2)):
        f_s, f_c, f_a = rows[label].T                         # rows from t_1 on
        np.testing.assert_array_equal(f_a[lag:], f_s[:-lag] + f_c[:-lag])

    # energy the extra delay creates at the bonds (summary.json residuals), for the report
    gs = {k: _summary(replace(s, experiment=replace(s.experiment, algorithm="gauss-seidel")),
                      tmp_path / f"gs_{k}")["bonds"]
          for k, s in (("direct", original), ("sum", imported))}
    assert gs["direct"] == gs["sum"]
    jac = {k: _summary(s, tmp_path / f"jac_{k}")["bonds"]
           for k, s in (("direct", original), ("sum", imported))}
    extra = {b: jac["sum"][b]["residual"] - jac["direct"][b]["residual"] for b in jac["sum"]}
    print("\nJacobi bond residuals (J), direct sum vs SignalSum:",
          {b: (jac["direct"][b]["residual"], jac["sum"][b]["residual"]) for b in jac["sum"]},
          "extra:", extra, "max rel. trajectory difference:",
          max(relative_differences(run_cosim(original, tmp_path / "o"), ours, original).values()))
    assert abs(extra["slave"]) > 1e-6                         # the delay is visible in energy


# --------------------------------------------------------------------------- foreign SSP fixture
def test_foreign_ssp_fixture_runs_here_like_in_libcosim(builtin_fmus, tmp_path, capsys):
    """The hand-written SSP: libcosim's run == ``cosim run fixture.ssp --algorithm jacobi``."""
    folder = _fixture("foreign_ssp", tmp_path, builtin_fmus, "resources")
    archive = _pack(folder, tmp_path / "foreign.ssp")
    energy = folder / "SystemStructure.energy.json"
    out = tmp_path / "run"
    assert main(["run", str(archive), "--algorithm", "jacobi", "--energy", str(energy),
                 "-o", str(out), "--no-progress"]) == 0
    assert "slave_two_port" in capsys.readouterr().out
    system = load_ssp(folder)                     # the folder; energy file found beside the .ssd
    assert system.experiment.algorithm == "jacobi" and system.experiment.step == 0.0005
    assert system.components["Hand"].step == 0.001
    assert system.components["PD_Controller"].parameters == {"K": 2000.0, "B": 10.0}
    assert system.components["Foam"].parameters == {"model": "hunt_crossley", "x_wall": 0.01}
    ours = np.genfromtxt(out / "results.csv", delimiter=",", skip_header=2)[:, 1:]
    header = (out / "results.csv").read_text().splitlines()[0].split(",")[1:]
    assert header == _columns(system)
    theirs = run_libcosim(archive, system)
    assert theirs.shape == ours.shape == (300, 8)
    rel = relative_differences(theirs, ours, system)
    assert all(v <= REL_TOL for v in rel.values()), rel
    cols = _columns(system)
    assert ours[:, cols.index("Foam.f_e")].max() > 0.1                 # contact happened
    assert np.abs(ours[:, cols.index("FrictionComp.f_comp")]).max() == pytest.approx(0.9)
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["bonds"]) == {"environment"} and "slave_two_port" in summary["passivity"]


def test_foreign_osp_fixture_runs_here_like_in_libcosim(builtin_fmus, tmp_path):
    folder = _fixture("foreign_osp", tmp_path, builtin_fmus)
    config = folder / "OspSystemStructure.xml"
    system = load_osp(config)
    sums = [c for c in system.connections if len(c.sources) == 2]
    assert [str(c.target) for c in sums] == ["joint.f_a"]
    assert [(str(c.target), c.offset) for c in system.connections if c.offset] == [("foam.x", 0.004)]
    assert [(b.name, str(b.effort), str(b.flow)) for b in system.bonds] == [
        ("contact", "foam.f_e", "joint.v2")]                           # from powerBond
    assert system.components["hand"].parameters["trajectory"] == "sine"
    ours = run_cosim(system, tmp_path / "cosim")
    theirs = run_libcosim(config, system)
    rel = relative_differences(theirs, ours, system)
    assert all(v <= REL_TOL for v in rel.values()), rel
    assert ours[:, _columns(system).index("foam.f_e")].max() > 0.1


def test_osp_export_reads_back_as_the_same_system(tmp_path):
    """export_osp -> load_osp: same components, parameters, steps, connections; every bond and
    the passivity check come back (the power bond from the XML, the rest from the energy file)."""
    import warnings
    system = figure5_contact()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        config = export_osp(system, tmp_path)
    back = load_osp(config)
    assert back.experiment == system.experiment
    assert {n: (c.parameters, c.step) for n, c in back.components.items()} == \
        {n: (c.parameters, c.step) for n, c in system.components.items()}
    assert sorted(map(repr, back.connections)) == sorted(map(repr, system.connections))
    assert sorted((b.name, b.effort, b.flow) for b in back.bonds) == sorted(
        (b.name, b.effort, b.flow) for b in system.bonds)
    assert [(p.name, p.ports, p.e0) for p in back.passivity] == [
        (p.name, p.ports, p.e0) for p in system.passivity]
    (tmp_path / "OspSystemStructure.energy.json").unlink()       # the XML alone: the power bond
    assert [b.name for b in load_osp(config).bonds] == ["environment"]


# --------------------------------------------------------------------------- bad input
def _broken_ssd(tmp_path: Path, builtin_fmus, old: str, new: str) -> Path:
    folder = _fixture("foreign_ssp", tmp_path, builtin_fmus, "resources")
    ssd = folder / "SystemStructure.ssd"
    text = ssd.read_text()
    assert old in text
    ssd.write_text(text.replace(old, new, 1))
    return folder


def test_unknown_connector_names_file_element_and_fix(builtin_fmus, tmp_path, capsys):
    folder = _broken_ssd(tmp_path, builtin_fmus, 'startConnector="q2" endElement="Foam"',
                         'startConnector="q3" endElement="Foam"')
    with pytest.raises(TopologyError) as info:
        load_ssp(folder)
    (p,) = info.value.problems
    assert p.file.endswith("SystemStructure.ssd")
    assert p.path == ("/ssd:SystemStructureDescription/ssd:System/ssd:Connections/"
                      "ssd:Connection[10]/@startElement,@startConnector")
    assert "SlaveJoint.q3" in p.message and p.suggestion.startswith("did you mean SlaveJoint.q2")
    assert main(["check", str(folder)]) == 2
    assert "did you mean SlaveJoint.q2" in capsys.readouterr().err


def test_missing_step_asks_for_step_and_energy_file_is_checked(builtin_fmus, tmp_path):
    """No baseStepSize and not every component with a StepSizeHint: --step is required
    and becomes the step of the components without a hint (Hand keeps its 1 ms)."""
    folder = _broken_ssd(tmp_path, builtin_fmus, 'baseStepSize="0.0005"', "")
    ssd = folder / "SystemStructure.ssd"
    ssd.write_text(ssd.read_text().replace('<osp:StepSizeHint value="0.0005"/>', ""))
    with pytest.raises(TopologyError, match=r"no step size.*pass --step H"):
        load_ssp(folder)
    system = load_ssp(folder, step=0.002)
    assert system.experiment.step == 0.001                    # the smallest step: Hand's hint
    assert {c.step for n, c in system.components.items() if n != "Hand"} == {0.002}
    bad = tmp_path / "bad.energy.json"
    bad.write_text(json.dumps({"bond": [], "outputs": {"variables": ["Foam.fe"]}}))
    with pytest.raises(TopologyError) as info:
        load_ssp(folder, step=0.001, energy=bad)
    assert [(p.path, p.suggestion) for p in info.value.problems] == [("$.bond", "did you mean bonds?")]
    bad.write_text(json.dumps({"outputs": {"variables": ["Foam.fe"]}}))
    with pytest.raises(TopologyError) as info:
        load_ssp(folder, step=0.001, energy=bad)
    (p,) = info.value.problems
    assert (p.file, p.path, p.suggestion) == (str(bad), "$.outputs.variables[0]",
                                              "did you mean Foam.f_e?")


@pytest.mark.slow
def test_exported_ssp_runs_here_exactly_like_its_topology(tmp_path):
    """`cosim export --format ssp` then `cosim run x.ssp`: the org.teleop-cosim annotation keeps the
    topology's Gauss-Seidel coupling, the SignalSum adds no delay under it, and the energy side file
    brings the bonds and the passivity check back: results.csv is byte-identical, margins equal."""
    topo_out, ssp_out = tmp_path / "topology", tmp_path / "ssp"
    assert main(["run", "teleop_foam", "--stop", "0.3", "-o", str(topo_out), "--no-progress"]) == 0
    assert main(["export", "teleop_foam", "--format", "ssp", "--stop", "0.3", "--no-step-search",
                 "-o", str(tmp_path / "tf.ssp")]) == 0
    with zipfile.ZipFile(tmp_path / "tf.ssp") as zf:
        assert 'cosim:MasterAlgorithm name="gauss-seidel"' in zf.read("SystemStructure.ssd").decode()
    assert main(["run", str(tmp_path / "tf.ssp"), "-o", str(ssp_out), "--no-progress"]) == 0
    assert (ssp_out / "results.csv").read_bytes() == (topo_out / "results.csv").read_bytes()
    a, b = (json.loads((d / "summary.json").read_text()) for d in (topo_out, ssp_out))
    assert b["algorithm"] == "gauss-seidel"
    assert b["passivity"]["figure5"]["min_margin"] == a["passivity"]["figure5"]["min_margin"]


def test_exported_osp_folder_runs_here_with_its_passivity_check(tmp_path):
    """`cosim export --format osp` writes OspSystemStructure.energy.json; `cosim run DIR` reads it
    back: the same passivity entry and bonds, run with Jacobi (libcosim's fixedStep), which equals
    `cosim run teleop_foam --algorithm jacobi` byte for byte."""
    osp, jac = tmp_path / "osp", tmp_path / "jacobi"
    assert main(["export", "teleop_foam", "--format", "osp", "--stop", "0.3", "--no-step-search",
                 "-o", str(osp)]) == 0
    assert (osp / "OspSystemStructure.energy.json").is_file()
    assert main(["run", str(osp), "-o", str(tmp_path / "run"), "--no-progress"]) == 0
    assert main(["run", "teleop_foam", "--stop", "0.3", "--algorithm", "jacobi", "-o", str(jac),
                 "--no-progress"]) == 0
    a, b = (json.loads((d / "summary.json").read_text()) for d in (jac, tmp_path / "run"))
    assert b["algorithm"] == "jacobi" and set(b["bonds"]) == set(a["bonds"])
    assert b["passivity"]["figure5"]["min_margin"] == a["passivity"]["figure5"]["min_margin"]
    assert (tmp_path / "run" / "results.csv").read_bytes() == (jac / "results.csv").read_bytes()
