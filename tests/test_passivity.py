"""Passivity math (eq. 11-13, D operator eq. 12) and Theorem I against simulations of Fig. 5."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from teleop_models.compensator import CompensatorElement, FrictionCompensator, FrictionCompensatorParams
from teleop_models.passivity import (
    ElementPairing, check_multiple_elements, check_theorem1, distance_traveled, lag_range,
    max_lag, passivity_margin, port_energy, tendon_lag, work_from_positions,
)
from teleop_models.tendon_joint import TendonJoint, TendonJointParams


# ----------------------------------------------------------------------------
# sampled-signal operators
# ----------------------------------------------------------------------------
def test_distance_traveled_exact_for_piecewise_linear():
    x = np.array([0.0, 1.0, 3.0, 2.0, 2.0, -1.5])
    assert distance_traveled(x) == 1 + 2 + 1 + 0 + 3.5
    np.testing.assert_array_equal(distance_traveled(x, cumulative=True), [0, 1, 3, 4, 4, 7.5])
    t = np.linspace(0.0, 3.0, 3001)               # 1.5 periods of a sine: D = 6 A exactly at peaks
    assert distance_traveled(0.2 * np.sin(np.pi * t)) == pytest.approx(6 * 0.2, rel=1e-12)


def test_port_energy_rules():
    dt = 1e-3
    t = np.arange(1001) * dt
    f, v = 2.0 + 0.0 * t, 3.0 * t                 # power 6 t: int_0^1 = 3 J
    assert port_energy(f, v, dt, method="trapezoid") == pytest.approx(3.0, rel=1e-12)
    assert port_energy(f, v, dt) == pytest.approx(3.0 - 6 * dt / 2, rel=1e-12)   # left rectangle
    x = 1.5 * t ** 2                              # position whose derivative is v
    # ZOH effort: work from positions is exact; rectangle on v is not
    assert work_from_positions(f, x) == pytest.approx(2.0 * 1.5, rel=1e-12)
    w = np.sin(2 * np.pi * t)
    e_cum = port_energy(w, w, dt, method="trapezoid", cumulative=True)
    assert e_cum[0] == 0.0 and e_cum[-1] == pytest.approx(0.5, rel=1e-6)
    with pytest.raises(ValueError, match="method"):
        port_energy(f, v, dt, method="simpson")
    with pytest.raises(ValueError, match="same number of samples"):
        port_energy(f, v[:-1], dt)
    with pytest.raises(ValueError, match="dt"):
        port_energy(f, v, 0.0)


def test_passivity_margin():
    e = np.array([0.0, -0.1, -0.3, -0.2, 0.4])
    m = passivity_margin(e, 0.25, dt=0.5)
    assert (m.min_margin, m.index, m.t_min, m.passed) == (pytest.approx(-0.05), 2, 1.0, False)
    p = passivity_margin(np.array([-1.0, -1.0, 2.0, 0.0]), 0.015, kind="power", dt=0.01)
    assert p.min_margin == pytest.approx(-0.005) and p.index == 2 and not p.passed
    assert passivity_margin(e, 0.3).passed
    with pytest.raises(ValueError, match="dt"):
        passivity_margin(e, kind="power")


# ----------------------------------------------------------------------------
# the checker alone
# ----------------------------------------------------------------------------
def test_checker_reference_plant_with_eq28():
    """The reference plant (f_c1 = 0.55, f_c2 = 0.45 N, k_t = 10 kN/m, foam up to 3.7 N) with eq. 28."""
    lag = tendon_lag(10000.0, 3.7, 0.45)
    assert lag == pytest.approx(0.46e-3, rel=1e-12)            # (3.7 + 2*0.45)/k_t
    assert tendon_lag(10000.0, 3.7, 0.45, peak_to_peak=False) == pytest.approx(0.415e-3, rel=1e-12)
    res = check_multiple_elements([
        ElementPairing(0.5, 1e-4, 0.55, 0.0, "1", "f_c1", "actuator lag"),
        ElementPairing(0.4, 8e-4, 0.45, lag, "2", "f_c2", "Delta_tendon")])
    assert res.passed and not res.failures
    assert res.e0 == pytest.approx(2 * 0.55 * 1e-4 + 2 * 0.45 * 8e-4, rel=1e-12)
    swapped = check_multiple_elements([                        # element 1 against a 0.45 N surface
        ElementPairing(0.5, 1e-4, 0.45, 0.0, "1", "f_c1"), ElementPairing(0.4, 8e-4, 0.45, lag, "2")])
    assert not swapped.passed
    (fail,) = swapped.failures
    assert (fail.element, fail.condition) == ("1", 1) and fail.excess == pytest.approx(0.05)
    assert "f_CC = 0.5 N exceeds f_c1 = 0.45 N by 0.05 N" in swapped.summary()


def test_checker_single_element_messages_and_e0():
    ok = check_theorem1(0.45, 8e-4, 0.45, 8e-4)                  # both on the boundary
    assert ok.passed and ok.e0 == pytest.approx(2 * 0.45 * 8e-4) and ok.e0_spring == 0.0
    bad = check_theorem1(0.5, 8e-4, 0.45, 9e-4)
    assert [c.condition for c in bad.failures] == [1, 2]
    assert "f_CC = 0.5 N exceeds f_cb2 = 0.45 N by 0.05 N" in str(bad)
    assert "Delta_tendon = 0.9 mm exceeds Delta_comp = 0.8 mm by 0.1 mm" in str(bad)
    relaxed = check_theorem1(0.4, 8e-4, 0.45, 5e-4, initial_extension=0.0)
    assert relaxed.e0_spring == pytest.approx(0.5 * 1000.0 * (4e-4) ** 2)   # U(Delta/2)
    off = check_theorem1(0.0, 1e-3, 0.45, 5e-3)                 # an element that is off
    assert off.passed and off.e0 == 0.0
    with pytest.raises(ValueError, match="f_cc"):
        check_theorem1(-0.1, 1e-3, 0.45, 1e-4)


# ----------------------------------------------------------------------------
# Theorem I against simulations of the network of Fig. 5
# ----------------------------------------------------------------------------
K, B = 10000.0, 20.0          # actuator position tracking (f_c = K (x_ref - q1) + B (v_ref - v1))
F_CB2, K_T = 0.45, 2000.0     # joint Coulomb level (N), tendon (N/m): quasi-static lag swing 0.45 mm
R0 = 2 * F_CB2 / K_T
DT = 1e-3


@dataclass(frozen=True)
class Run:
    min_margin: float          # min_t int (f_c q1' - f_e q2') dt + e0 (J), eq. 13
    min_margin_no_num: float   # same with the integrator's own dissipation E_num removed
    lag_pp: float              # peak-to-peak lag max(q1-q2) - min(q1-q2) (m)
    lag_max: float             # max |q1 - q2| (m)
    e0: float


def simulate(f_cc: float, delta: float, amplitudes: list[float], cycles: int, f_e: float = 0.0,
             f_c1: float = 0.0, extra: tuple[CompensatorElement, ...] = (), e0: float | None = None) -> Run:
    """Fig. 5 with f_fric1 = 0 (eq. 7): position-tracking drive + one-element compensator + joint.

    The reference is a train of 1 s sine strokes of the given amplitudes (m); the environment
    force is a constant f_e ramped in over 0.5 s. All port forces are held over each step (ZOH),
    so the port work sum f_k (x_{k+1} - x_k) is exact. ``f_c1``, ``extra`` elements and ``e0``
    set up the multiple-element case (eq. 26); by default e0 = 2 f_cb2 Delta_comp.
    """
    joint = TendonJoint(TendonJointParams(m1=0.1, m2=0.3, c1=0.05, c2=0.05, k_t=K_T, f_c1=f_c1,
                                          f_c2=F_CB2, omega_h=0.2))
    comp = FrictionCompensator(FrictionCompensatorParams(
        extra + (CompensatorElement.from_f_cc(f_cc, delta),)))
    t = np.arange(int(round(cycles / DT))) * DT        # 1 s strokes
    x_ref = np.concatenate([a * np.sin(2 * np.pi * t) for a in amplitudes] + [np.zeros(1)])
    v_ref = np.gradient(x_ref, DT)
    n = x_ref.size
    q1, q2, fc, fe, e_num = (np.empty(n) for _ in range(5))
    for k in range(n):
        q1[k], q2[k], e_num[k] = joint.q1, joint.q2, joint.E_num
        comp.set_input("q", q1[k])
        fc[k] = K * (x_ref[k] - q1[k]) + B * (v_ref[k] - joint.v1)
        fe[k] = f_e * min(1.0, k * DT / 0.5)
        if k < n - 1:
            joint.step(DT, f_a=fc[k] + comp.f_comp, f_e=fe[k])
        comp.step(DT)
    work = work_from_positions(fc, q1, cumulative=True) - work_from_positions(fe, q2, cumulative=True)
    e0 = 2 * F_CB2 * delta if e0 is None else e0
    return Run(passivity_margin(work, e0, dt=DT).min_margin, float(np.min(work - e_num) + e0),
               lag_range(q1, q2), max_lag(q1, q2), e0)


STROKES = [a * R0 for a in (0.3, 0.5, 0.75, 1.0, 1.25, 1.5, 2.0, 3.0)]   # around lag and Delta
BIG = [10 * R0]                                                             # long strokes


def judge(run: Run, f_cc: float, delta: float, lag: float | None = None):
    """Checker verdict with the simulated (peak-to-peak) lag; returns (result, simulation passive)."""
    res = check_theorem1(f_cc, delta, F_CB2, run.lag_pp if lag is None else lag)
    assert res.e0 == pytest.approx(run.e0, rel=1e-15)
    return res, run.min_margin >= 0.0


@pytest.mark.parametrize("f_cc, expect_passive", [(0.45, True), (0.60, False)],
                         ids=["f_CC=f_cb2", "f_CC>f_cb2"])
def test_theorem1_boundary_friction_level(f_cc, expect_passive):
    """Condition 1: Delta_comp = 3 x lag swing, long strokes. At f_CC = f_cb2 the network is
    passive; at f_CC = 0.6 N > 0.45 N it is active, and only condition 1 fails."""
    delta = 3 * R0
    run = simulate(f_cc, delta, BIG, cycles=3)
    res, passive = judge(run, f_cc, delta)
    print(f"f_CC={f_cc}: min margin {run.min_margin * 1e3:.4f} mJ (e0 {run.e0 * 1e3:.4f} mJ), "
          f"lag swing {run.lag_pp * 1e3:.3f} mm; {res}")
    assert passive is expect_passive and res.passed is expect_passive
    if expect_passive:
        assert run.min_margin_no_num >= 0.0            # not owed to the integrator's dissipation
    else:
        assert [(c.condition, round(c.excess, 12)) for c in res.failures] == [(1, 0.15)]
        assert run.min_margin < -run.e0                 # clearly active: lost more than e0


@pytest.mark.parametrize("ratio, expect_passive", [(2.0, True), (0.5, False)],
                         ids=["Delta>lag", "Delta<lag"])
def test_theorem1_boundary_breakaway_distance(ratio, expect_passive):
    """Condition 2, f_CC = f_cb2: strokes of amplitude 0.3..3 x the lag swing. Delta_comp above
    the simulated peak-to-peak lag is passive; well below it the slider cycles while the joint
    sticks and the network is active, and only condition 2 fails."""
    delta = ratio * R0
    run = simulate(F_CB2, delta, STROKES, cycles=2)
    res, passive = judge(run, F_CB2, delta)
    print(f"Delta={delta * 1e3:.3f} mm: min margin {run.min_margin * 1e3:.4f} mJ "
          f"(e0 {run.e0 * 1e3:.4f} mJ), lag swing {run.lag_pp * 1e3:.3f} mm; {res}")
    assert passive is expect_passive and res.passed is expect_passive
    if expect_passive:
        assert run.min_margin_no_num >= 0.0
    else:
        assert [c.condition for c in res.failures] == [2]
        assert run.min_margin < -run.e0


@pytest.mark.parametrize("expect_passive", [True, False], ids=["Delta>lag", "Delta<lag"])
def test_theorem1_with_constant_environment_force(expect_passive):
    """A 1 N environment force holds the tendon stretched (one-signed lag). Delta_comp above
    the quasi-static swing estimate (f_e + 2 f_cb2)/k_t: passive; half the stick band: active."""
    estimate = tendon_lag(K_T, 1.0, F_CB2)
    delta = 1.3 * estimate if expect_passive else 0.5 * R0
    run = simulate(F_CB2, delta, STROKES, cycles=2, f_e=1.0)
    res, passive = judge(run, F_CB2, delta)
    print(f"f_e=1 N, Delta={delta * 1e3:.3f} mm: min margin {run.min_margin * 1e3:.4f} mJ, "
          f"lag swing {run.lag_pp * 1e3:.3f} mm (estimate {estimate * 1e3:.3f}); {res}")
    assert run.lag_pp <= estimate                       # the estimate bounds this slow run
    assert passive is expect_passive and res.passed is expect_passive
    if expect_passive:
        assert run.min_margin_no_num >= 0.0


def test_paper_max_lag_reading_is_not_sufficient():
    """Free joint (f_e = 0): the lag swings over about +-f_cb2/k_t, so max|q1 - q2| is about
    half the peak-to-peak lag. With max|lag| < Delta_comp < peak-to-peak lag the paper's
    reading of condition 2 says 'passive', but the network is active: the checker uses the
    peak-to-peak lag and says 'fails'."""
    delta = 0.75 * R0
    run = simulate(F_CB2, delta, STROKES, cycles=2)
    assert run.lag_max < delta < run.lag_pp
    assert check_theorem1(F_CB2, delta, F_CB2, run.lag_max).passed        # paper's reading
    res, passive = judge(run, F_CB2, delta)
    print(f"max|lag| {run.lag_max * 1e3:.3f} mm < Delta {delta * 1e3:.3f} mm < swing "
          f"{run.lag_pp * 1e3:.3f} mm: min margin {run.min_margin * 1e3:.4f} mJ")
    assert not passive and not res.passed
    assert run.min_margin < -run.e0


@pytest.mark.parametrize("f_cc1, expect_passive", [(0.5, True), (0.9, False)], ids=["f_CC1<f_c1", "f_CC1>f_c1"])
def test_multiple_elements_against_simulation(f_cc1, expect_passive):
    """Section III.D, eq. 26: actuator friction f_c1 = 0.55 N cancelled by element 1
    (Delta_1 = 0.2 mm, lag 0: it sits on the compensator input), joint friction by element 2
    (f_CC2 = 0.4 N, Delta_2 = 3 x the quasi-static lag swing). e0 = 2 (f_c1 Delta_1 + f_cb2 Delta_2). With
    f_CC1 = 0.9 N > f_c1 the network is active and only element 1's condition 1 fails."""
    f_c1, d1, d2 = 0.55, 2e-4, 3 * R0
    el1 = CompensatorElement.from_f_cc(f_cc1, d1, "1")
    e0 = 2 * (f_c1 * d1 + F_CB2 * d2)
    run = simulate(0.4, d2, BIG, cycles=3, f_c1=f_c1, extra=(el1,), e0=e0)
    res = check_multiple_elements([ElementPairing(f_cc1, d1, f_c1, 0.0, "1", "f_c1", "actuator lag"),
                                   ElementPairing(0.4, d2, F_CB2, run.lag_pp, "2", "f_cb2")])
    print(f"f_CC1={f_cc1}: min margin {run.min_margin * 1e3:.4f} mJ (e0 {e0 * 1e3:.4f} mJ), "
          f"lag swing {run.lag_pp * 1e3:.3f} mm; {res}")
    assert res.e0 == pytest.approx(e0, rel=1e-15)
    assert (run.min_margin >= 0.0) is expect_passive and res.passed is expect_passive
    if expect_passive:
        assert run.min_margin_no_num >= 0.0
    else:
        assert [(c.element, c.condition) for c in res.failures] == [("1", 1)]
        assert run.min_margin < -run.e0
