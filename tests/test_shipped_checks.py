"""The verdicts and coupling residuals of the shipped networks over a shortened run.

The full-length runs (4 s at the shipped steps) are tests/test_system.py's (marked ``slow``);
these are the same judgements over the first part of the run, cheap enough for every test run.
"""

import pytest

import cosim

pytestmark = pytest.mark.fmu


@pytest.mark.parametrize("name", ["teleop_foam", "teleop_foam_nocomp"])
def test_the_foam_networks_are_passive_over_their_first_second(builtin_dir, name):
    """The compensated network and its uncompensated twin (e0 = 0) are proven passive: exit 0."""
    c = cosim.check(name, stop=1.0)
    assert c.verdicts == {"figure5": "passive"} and c.exit_code == 0, c.passivity


def test_the_broken_network_is_active_by_2s_and_its_repair_passive(builtin_dir):
    """Condition 2 broken (delta_c2 below the tendon lag) is active once the probe has reversed;
    eq. 28's delta_c2 restores passivity over the same run."""
    broken = cosim.check("theorem1_broken", stop=2.0)
    assert broken.verdicts == {"figure5": "active"} and broken.exit_code == 1
    repaired = cosim.check("theorem1_broken", stop=2.0,
                           set={"compensator.delta_c2": 0.0008, "compensator.k_c2": 1000.0})
    assert repaired.verdicts == {"figure5": "passive"} and repaired.exit_code == 0


@pytest.mark.slow
def test_bond_residuals_are_first_order_in_the_step_over_1s(builtin_dir):
    """Cutting every step 4x cuts the energy each ZOH coupling makes at least 3x: at 1 s the
    residuals of hand, master, slave and compensator exceed 1e-5 J (measured: ratios 4.0, 4.0,
    4.0 and 3.9); the environment's, below it, stays below it."""
    coarse = cosim.check("teleop_foam", stop=1.0).summary["bonds"]
    fine = cosim.check("teleop_foam", stop=1.0, step=0.00025).summary["bonds"]
    significant = {n for n, b in coarse.items() if abs(b["residual"]) > 1e-5}
    assert significant == {"hand", "master", "slave", "compensator"}, coarse
    for name in significant:
        assert abs(coarse[name]["residual"]) >= 3.0 * abs(fine[name]["residual"]), name
    for name in set(coarse) - significant:
        assert abs(fine[name]["residual"]) < 1e-5, (name, fine[name])
