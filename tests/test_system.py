"""System tests of the orchestrator issue: the co-simulated FMUs against the monolithic ground truth,
Theorem I judged by `cosim check`, and the energy the coupling itself makes."""

from pathlib import Path

import numpy as np
import pytest

from cosim.cli import main as cosim
from cosim.engine.execution import RunOptions, simulate
from cosim.engine.view.plots import read_csv
from cosim.engine.structure.topology import load_topology
from teleop_models.scenario import ScenarioConfig, simulate_reference

pytestmark = [pytest.mark.fmu, pytest.mark.slow]   # full-length runs (fast twins: test_shipped_checks.py)


def _run(name: str, out: Path, **overrides):
    result = simulate(load_topology(name, **overrides), RunOptions(out_dir=out))
    assert result.status == "ok", result.error
    header, data = read_csv(out / "results.csv")
    return result, {h: data[:, i] for i, h in enumerate(header)}


def _transparency(col, x_wall=0.01, depth=0.002):
    mask = col["joint.q2"] - x_wall > depth
    return float(np.mean(np.abs(col["operator.f_u"][mask] - col["foam.f_e"][mask]))), float(np.max(col["foam.f_e"]))


@pytest.mark.parametrize("name,compensated", [("teleop_foam", True), ("teleop_foam_nocomp", False)])
def test_cosimulation_matches_the_monolithic_reference(tmp_path, name, compensated):
    """1 ms co-simulation vs the monolithic loop (controller sampled at 1 kHz, plant coupled at 0.1 ms)."""
    _, col = _run(name, tmp_path)
    err, peak = _transparency(col)
    cfg = ScenarioConfig() if compensated else ScenarioConfig().without_compensation()
    ref = simulate_reference(cfg)
    print(f"\n{name}: mean |f_u - f_e| in contact co-sim {err:.5f} N vs monolithic {ref.force_error_in_contact:.5f} N; "
          f"peak f_e {peak:.5f} N vs {ref.peak_foam_force:.5f} N")
    assert peak == pytest.approx(ref.peak_foam_force, rel=0.02)
    assert err == pytest.approx(ref.force_error_in_contact, rel=0.10)


def test_cosimulated_compensation_cuts_the_transparency_error(tmp_path):
    (_, with_comp), (_, without) = _run("teleop_foam", tmp_path / "a"), _run("teleop_foam_nocomp", tmp_path / "b")
    assert _transparency(with_comp)[0] <= 0.25 * _transparency(without)[0]


def test_check_verdicts_of_the_theorem_respecting_topologies(tmp_path):
    """Full 4 s runs at the shipped steps: the compensated networks are proven passive (exit 0),
    and so are the uncompensated twins (e0 = 0: a joint with friction and no compensator); the
    sign of each account's shift decides them (tests/test_verdict.py)."""
    junit = tmp_path / "check.xml"
    assert cosim(["check", "figure5", "teleop_foam", "--junit", str(junit), "--no-progress"]) == 0
    assert junit.read_text().count("<testcase") == 2 and "<failure" not in junit.read_text()
    assert cosim(["check", "figure5_nocomp", "teleop_foam_nocomp", "--junit", str(junit),
                  "--no-progress"]) == 0
    assert junit.read_text().count("<testcase") == 2 and "<failure" not in junit.read_text()


def test_check_fails_the_theorem_breaking_topology_and_its_repair_passes():
    """Condition 2 broken (delta_c2 below the tendon lag) is active; eq. 28's delta_c2 restores passivity."""
    assert cosim(["check", "theorem1_broken", "--no-progress"]) == 1
    assert cosim(["check", "theorem1_broken", "--no-progress",
                  "--set", "compensator.delta_c2=0.0008", "--set", "compensator.k_c2=1000"]) == 0


def test_bond_residual_is_first_order_in_the_step(tmp_path):
    """Cutting every step 4x cuts the energy each ZOH coupling makes at least 3x (first order).

    Bonds whose residual is below 1e-5 J (1 % of the run's e0 = 0.89 mJ) at 1 ms are only required
    to stay below it at 0.25 ms too: there the residual is the sum of O(h) stick-slip events of both
    signs (compensator: -3.0e-6 J at 1 ms, +6.5e-7 at 0.5 ms, +1.3e-6 at 0.25 ms, +1.1e-6 at 0.125 ms)
    and is not monotone in h."""
    coarse, _ = _run("teleop_foam", tmp_path / "h")
    fine, _ = _run("teleop_foam", tmp_path / "h4", step=0.00025)
    significant = {n: b for n, b in coarse.bonds.items() if abs(b["residual"]) > 1e-5}
    assert set(significant) == {"hand", "environment"}, coarse.bonds
    for name in set(coarse.bonds) - set(significant):
        assert abs(fine.bonds[name]["residual"]) < 1e-5, (name, fine.bonds[name])
    for name, bond in significant.items():
        ratio = abs(bond["residual"]) / abs(fine.bonds[name]["residual"])
        print(f"\nbond {name}: residual {bond['residual']:.3e} J at 1 ms, "
              f"{fine.bonds[name]['residual']:.3e} J at 0.25 ms, ratio {ratio:.2f}")
        assert ratio >= 3.0
