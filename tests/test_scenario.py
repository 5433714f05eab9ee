"""The monolithic reference scenario (foundation issue): friction compensation restores transparency."""

from dataclasses import replace

import numpy as np
import pytest

from teleop_models.scenario import ScenarioConfig, simulate_reference


@pytest.fixture(scope="module")
def runs():
    cfg = ScenarioConfig()
    return simulate_reference(cfg), simulate_reference(cfg.without_compensation())


def test_compensation_cuts_transparency_error_by_75_percent(runs):
    comp, nocomp = runs
    e_c, e_n = comp.force_error_in_contact, nocomp.force_error_in_contact
    print(f"\nmean |f_u - f_e| in contact (> 2 mm): without compensation {e_n:.4f} N, "
          f"with eq. 28 compensation {e_c:.4f} N, reduction {100 * (1 - e_c / e_n):.1f} %")
    assert e_c <= 0.25 * e_n
    # without compensation the error is about the total Coulomb friction (f_c1 + f_c2 = 1.0 N)
    assert 0.9 < e_n < 1.2


def test_reference_probe_reaches_the_designed_foam_force(runs):
    comp, _ = runs
    assert 3.4 < comp.peak_foam_force < 4.0          # the reference plant: about 3.7 N
    assert comp.in_contact.sum() > 1000              # > 1 s of the 4 s probe in contact


def test_reference_respects_theorem1_lag_condition(runs):
    """Tendon lag (max |q1 - q2|) stays below Delta_comp2 = 0.8 mm (Theorem I, condition 2)."""
    comp, _ = runs
    lag = np.max(np.abs(comp["q1"] - comp["q2"]))
    assert lag <= comp.config.compensator.delta_c2
    # and equals the tendon force over k_t within the friction/damping band
    assert lag == pytest.approx((comp.peak_foam_force + comp.config.joint.f_c2) / comp.config.joint.k_t, rel=0.1)


def test_plant_coupling_is_converged():
    """Halving the plant coupling step changes the transparency error by < 2 %."""
    cfg = replace(ScenarioConfig(), stop=2.5)
    a = simulate_reference(cfg).force_error_in_contact
    b = simulate_reference(replace(cfg, plant_substeps=20)).force_error_in_contact
    assert b == pytest.approx(a, rel=0.02)


def test_time_grid_is_integer_counted(runs):
    comp, _ = runs
    t = comp["t"]
    assert t[-1] == 4.0 and np.array_equal(t, np.arange(t.size) * 1e-3)


def _ripple(result) -> float:
    """RMS of the sample-to-sample change of the joint velocity in contact (m/s)."""
    return float(np.sqrt(np.mean(np.diff(result["v2"][result.in_contact]) ** 2)))


def test_undamped_sampled_controller_leaves_a_limit_cycle():
    """B = 0 < K T/2: the ZOH's negative damping beats c1 and a limit cycle appears; B = 10 removes it."""
    from teleop_models.controller import ControllerParams
    cfg = replace(ScenarioConfig(), stop=2.0)
    damped = simulate_reference(cfg)
    undamped = simulate_reference(replace(cfg, controller=ControllerParams(B=0.0), plant_substeps=40))
    print(f"\nvelocity ripple: B = 10: {_ripple(damped):.2e} m/s, B = 0: {_ripple(undamped):.2e} m/s")
    assert _ripple(undamped) > 5 * _ripple(damped)
