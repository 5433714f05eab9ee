"""Tendon joint (eq. 6): exact sticking, analytic sliding and oscillation, energy books."""

from __future__ import annotations

import math
import random

import pytest

from teleop_models.compensator import LinearSpring, TableSpring
from teleop_models.friction import CoulombViscous, LuGre
from teleop_models.tendon_joint import (CallableTendon, LinearTendon, TableTendon, TendonJoint,
                                        TendonJointParams)

DT = 5e-4   # s, the joint's communication step in the reference topology
P = TendonJointParams()
NO_FRICTION = CoulombViscous(0.0)


def _random_inputs(seed: int, n: int, f_a_max: float = 3.0, f_e_max: float = 2.0,
                   hold: int = 20) -> list[tuple[float, float]]:
    """Piecewise-constant random (f_a, f_e), a new pair every ``hold`` steps."""
    rng = random.Random(seed)
    out = []
    while len(out) < n:
        pair = (rng.uniform(-f_a_max, f_a_max), rng.uniform(-f_e_max, f_e_max))
        out.extend([pair] * rng.randint(1, hold))
    return out[:n]


def _check_books(joint: TendonJoint, inputs, dt: float = DT) -> float:
    """Step through ``inputs``; assert E_diss and E_num never decrease; return the
    largest |E_a - E_e - (E_stored + E_diss)| (J)."""
    worst, diss, num = 0.0, 0.0, 0.0
    for f_a, f_e in inputs:
        joint.step(dt, f_a=f_a, f_e=f_e)
        worst = max(worst, abs(joint.E_a - joint.E_e - joint.E_stored - joint.E_diss))
        assert joint.E_diss >= diss and joint.E_num >= num
        diss, num = joint.E_diss, joint.E_num
    return worst


# -- energy books ----------------------------------------------------------
def test_energy_books_close_under_random_forces():
    """3 s of seeded random f_a (+-3 N), f_e (+-2 N): books close to 1e-6 J (in fact
    ~1e-15 J, asserted <= 1e-12 J); E_diss never decreases."""
    joint = TendonJoint()
    worst = _check_books(joint, _random_inputs(1, 6000))
    print(f"tendon joint energy residual max {worst:.2e} J; E_a {joint.E_a:.4f} J, "
          f"E_diss {joint.E_diss:.4f} J (E_num {joint.E_num:.2e} J)")
    assert worst <= 1e-6
    assert worst <= 1e-12
    assert joint.E_fric > 0.0 and joint.E_damp > 0.0 and joint.E_num > 0.0
    assert joint.E_fric == joint.E_fric1 + joint.E_fric2


@pytest.mark.parametrize("tendon", [
    TableTendon((-1e-3, 0.0, 2e-4, 1e-3), (0.0, 0.0, 1.0, 12.0)),          # slack + stiffening
    LinearTendon(10000.0, slack=True),
    CallableTendon(lambda s: 5e3 * s + 2e10 * s ** 3, lambda s: 2.5e3 * s * s + 5e9 * s ** 4,
                   k_ref=5e4, stiffness_fn=lambda s: 5e3 + 6e10 * s * s),
], ids=["table", "slack", "cubic"])
def test_energy_books_close_with_nonlinear_tendon(tendon):
    """Newton-solved nonlinear tendon: same books, residual <= 1e-12 J, E_diss monotone."""
    joint = TendonJoint(tendon=tendon)
    worst = _check_books(joint, _random_inputs(2, 3000))
    assert worst <= 1e-12


def test_energy_books_with_lugre_surfaces():
    """LuGre surfaces (sigma1 = 0, passive): bristle energy is stored, books close."""
    lugre = LuGre(sigma0=1e5, sigma1=0.0, sigma2=0.01, f_c=0.5, f_s=0.6, v_s=1e-3)
    joint = TendonJoint(friction1=lugre, friction2=lugre)
    worst = _check_books(joint, _random_inputs(3, 3000))
    assert worst <= 1e-12


# -- sticking ----------------------------------------------------------------
@pytest.mark.parametrize("f_a", [0.5, -0.5, 0.55])
def test_actuator_force_below_its_friction_keeps_joint_exactly_still(f_a):
    """|f_a| <= f_c1 = 0.55 N, f_e = 0, 10 s: q1, q2, v1, v2 are 0.0 exactly."""
    joint = TendonJoint()
    for _ in range(20_000):
        joint.step(DT, f_a=f_a, f_e=0.0)
        assert joint.q1 == 0.0 and joint.q2 == 0.0 and joint.v1 == 0.0 and joint.v2 == 0.0
    assert joint.E_a == 0.0 and joint.E_diss == 0.0


def test_actuator_slides_while_joint_sticks():
    """f_a = 0.7 N: the actuator slides (net 0.15 N) and stretches the tendon; the peak
    tendon force (<= 2 x 0.15 = 0.3 N < f_c2) never frees the joint, so q2 == 0.0 exactly;
    the actuator comes to rest and sticks with |f_a - f_t| <= f_c1."""
    joint = TendonJoint()
    peak = 0.0
    for _ in range(4000):
        joint.step(DT, f_a=0.7, f_e=0.0)
        assert joint.q2 == 0.0 and joint.v2 == 0.0
        peak = max(peak, joint.f_t)
    assert joint.v1 == 0.0 and joint.q1 > 0.0
    assert 0.0 < peak <= 2 * (0.7 - P.f_c1) * (1 + 1e-9)
    assert abs(0.7 - joint.f_t) <= P.f_c1
    q1 = joint.q1
    for _ in range(100):
        joint.step(DT, f_a=0.7, f_e=0.0)
        assert joint.q1 == q1


def test_environment_force_sign():
    """f_e > 0 pushes the joint toward -x (eq. 6: m2 q2'' = f_t - f_e - ...)."""
    joint = TendonJoint()
    for _ in range(200):
        joint.step(DT, f_a=0.0, f_e=2.0)
    assert joint.v2 < 0.0 and joint.q2 < 0.0 and joint.stretch > 0.0
    assert joint.E_e < 0.0                 # the environment delivered energy to the joint


# -- analytic motions ----------------------------------------------------------
def test_steady_sliding_velocity_and_stretch():
    """f_a = 3 N, f_e = 0, 10 s: v -> (f_a - f_c1 - f_c2)/(c1 + c2) = 2 m/s and stretch
    -> (f_a - f_c1 - c1 v)/k_t = 0.145 mm, both to 1e-9 relative (transient e^-25 left)."""
    joint = TendonJoint()
    for _ in range(20_000):
        joint.step(DT, f_a=3.0, f_e=0.0)
    v = (3.0 - P.f_c1 - P.f_c2) / (P.c1 + P.c2)
    assert joint.v1 == pytest.approx(v, rel=1e-9) and joint.v2 == pytest.approx(v, rel=1e-9)
    assert joint.stretch == pytest.approx((3.0 - P.f_c1 - P.c1 * v) / P.k_t, rel=1e-9)
    assert joint.f_t == pytest.approx(P.f_c2 + P.c2 * v, rel=1e-9)


def test_free_tendon_oscillation_frequency():
    """No friction, no damping, f_a = 1 N step: the stretch oscillates about
    f_a m2/((m1+m2) k_t) at omega = sqrt(k_t (1/m1 + 1/m2)) = 365.1 rad/s (within 1 %;
    backward Euler at omega h = 0.018 is off by ~1e-4). Books: E_a = E_stored + E_num."""
    p = TendonJointParams(c1=0.0, c2=0.0)
    joint = TendonJoint(p, friction1=NO_FRICTION, friction2=NO_FRICTION)
    mean = 1.0 * p.m2 / ((p.m1 + p.m2) * p.k_t)
    t, prev, crossings = 0.0, -mean, []
    for n in range(1, 2001):                     # 1 s, ~58 periods
        joint.step(DT, f_a=1.0, f_e=0.0)
        t, cur = n * DT, joint.stretch - mean
        if prev < 0.0 <= cur:                    # upward crossing, linear interpolation
            crossings.append(t - DT * cur / (cur - prev))
        prev = cur
    period = (crossings[-1] - crossings[0]) / (len(crossings) - 1)
    omega = math.sqrt(p.k_t * (1 / p.m1 + 1 / p.m2))
    print(f"free oscillation: {2 * math.pi / period:.3f} rad/s vs {omega:.3f} rad/s")
    assert 2 * math.pi / period == pytest.approx(omega, rel=1e-2)
    assert 2 * math.pi / period == pytest.approx(omega, rel=1e-3)
    assert joint.E_a == pytest.approx(joint.E_stored + joint.E_num, abs=1e-12)
    assert joint.E_damp == 0.0 and joint.E_fric == 0.0


def test_lugre_steady_sliding_in_joint():
    """LuGre on both surfaces: steady v with f_a = g1(v) + g2(v) + (c1 + c2 + sigma2_1 +
    sigma2_2) v; with v >> v_s, g = f_c: v = (3 - 1)/(1 + 0.2) to 1e-8 relative."""
    lugre = LuGre(sigma0=1e5, sigma1=100.0, sigma2=0.1, f_c=0.5, f_s=0.6, v_s=1e-3)
    joint = TendonJoint(friction1=lugre, friction2=lugre)
    for _ in range(20_000):
        joint.step(DT, f_a=3.0, f_e=0.0)
    v = (3.0 - 2 * 0.5) / (P.c1 + P.c2 + 0.2)
    assert joint.v2 == pytest.approx(v, rel=1e-8) and joint.v1 == pytest.approx(v, rel=1e-8)


def test_slack_tendon_cannot_push():
    """A slack tendon pulled negative (f_a = -2 N) carries no force: the joint stays
    exactly at 0 while the actuator moves away."""
    joint = TendonJoint(tendon=LinearTendon(P.k_t, slack=True))
    for _ in range(1000):
        joint.step(DT, f_a=-2.0, f_e=0.0)
        assert joint.q2 == 0.0 and joint.f_t == 0.0
    assert joint.q1 < -0.01


def test_table_tendon_equal_to_linear_matches_exact_linear_solver():
    """A two-point table k_t s runs the Newton path; it agrees with the exact linear path
    to 1e-12 m over 1 s of random input."""
    a, b = TendonJoint(), TendonJoint(tendon=TableTendon((-1.0, 1.0), (-P.k_t, P.k_t)))
    for f_a, f_e in _random_inputs(4, 2000):
        a.step(DT, f_a=f_a, f_e=f_e)
        b.step(DT, f_a=f_a, f_e=f_e)
        assert abs(a.q1 - b.q1) <= 1e-12 and abs(a.q2 - b.q2) <= 1e-12
    assert abs(a.E_diss - b.E_diss) <= 1e-12


def test_every_substep_solves_the_implicit_equations_from_any_previous_regime():
    """One sub-step per step (h = 0.1 ms): after every step the new state satisfies
    backward Euler's eq. 6 with exact Coulomb inclusions, relative 1e-9 (the tendon force
    F = k_t(q1+ - q2+), each mass m (v+ - v) + h (c v+ + f_c sgn v+) = h f_net, a stuck
    mass |m v + h f_net| <= h f_c with v+ = 0.0 exactly, q+ = q + h v+ to the bit); the
    random forces make all 9 combinations of the previous velocities' signs (the regimes
    the linear solver warm-starts from) occur, and changes of regime (a missed warm start)."""
    p = TendonJointParams(f_c1=0.3, f_c2=0.2)
    joint, h = TendonJoint(p), 1e-4
    assert joint.substeps(h) == 1
    sign = lambda v: (v > 0.0) - (v < 0.0)   # noqa: E731
    seen, changes = set(), 0
    for f_a, f_e in _random_inputs(8, 8000, f_a_max=1.0, f_e_max=0.6, hold=20):
        q1, q2, v1, v2 = joint.q1, joint.q2, joint.v1, joint.v2
        joint.step(h, f_a=f_a, f_e=f_e)
        F = joint.f_t
        assert F == p.k_t * (joint.q1 - joint.q2)
        assert joint.q1 == q1 + h * joint.v1 and joint.q2 == q2 + h * joint.v2
        for m, c, f_c, v, v_new, f_net in ((p.m1, p.c1, p.f_c1, v1, joint.v1, f_a - F),
                                           (p.m2, p.c2, p.f_c2, v2, joint.v2, F - f_e)):
            y = m * v + h * f_net
            if v_new == 0.0:
                assert abs(y) <= h * f_c * (1 + 1e-9)
            else:
                lhs = (m + h * c) * v_new + h * f_c * sign(v_new)
                assert abs(lhs - y) <= 1e-9 * (abs(y) + h * f_c)
        seen.add((sign(v1), sign(v2)))
        changes += (sign(v1), sign(v2)) != (sign(joint.v1), sign(joint.v2))
    assert len(seen) == 9 and changes > 300


def test_substeps_follow_tendon_frequency():
    joint = TendonJoint()
    assert joint.omega == pytest.approx(math.sqrt(1e4 * (1 / 0.1 + 1 / 0.3)), rel=1e-15)
    # omega h <= 0.04 allows h = 1.096e-4 s, so max_substep = 1e-4 s decides: 5 per 0.5 ms, 10 per 1 ms
    assert joint.substeps(5e-4) == 5 and joint.substeps(1e-3) == 10
    finer = TendonJoint(TendonJointParams(omega_h=0.02))          # now omega decides: 365 rad/s x h <= 0.02
    assert finer.substeps(5e-4) == 10 and finer.substeps(1e-3) == 19
    stiff = TendonJoint(friction1=LuGre(sigma0=1e6, sigma1=0.0, sigma2=0.0, f_c=0.5))
    assert stiff.omega == pytest.approx(math.sqrt(1e6 / 0.1), rel=1e-15)


# -- contract ----------------------------------------------------------------
@pytest.mark.parametrize("name", ["m1", "m2", "k_t", "c1", "f_c1", "f_c2", "max_substep"])
def test_validation_names_the_parameter(name):
    with pytest.raises(ValueError, match=rf"\b{name}\b"):
        TendonJointParams(**{name: -1.0})


def test_bad_tendon_and_friction_are_rejected():
    with pytest.raises(ValueError, match="nondecreasing"):
        TableTendon((0.0, 1e-3, 2e-3), (0.0, 5.0, 4.0))
    with pytest.raises(ValueError, match=r"\(0.0, 0.0\)"):
        TableTendon((1e-3, 2e-3), (1.0, 5.0))
    with pytest.raises(ValueError, match="energy_fn"):
        CallableTendon(lambda s: s, lambda s: 1.0 + s * s, k_ref=1.0)
    with pytest.raises(ValueError, match="k_t"):
        LinearTendon(-5.0)
    with pytest.raises(TypeError, match="friction2"):
        TendonJoint(friction2=0.45)


def test_table_tendon_energy_is_the_integral_of_its_force():
    t = TableTendon((-1e-3, 0.0, 2e-4, 1e-3), (0.0, 0.0, 1.0, 12.0))
    for s in (-3e-3, -1e-4, 0.0, 1e-4, 2e-4, 7e-4, 1.5e-3):
        n = 4000
        ref = sum(t.force(s * (i + 0.5) / n) for i in range(n)) * s / n   # midpoint rule
        assert t.energy(s) == pytest.approx(ref, rel=1e-6, abs=1e-15)


def test_ports_are_declared_with_units():
    for name in TendonJoint.input_names + TendonJoint.output_names:
        unit, description = TendonJoint.port_info[name]
        assert unit in ("m", "m/s", "N", "J") and description


def test_state_roundtrip_is_bit_identical():
    inputs = _random_inputs(6, 600)
    joint = TendonJoint(friction2=CoulombViscous(0.45, f_s=0.5))
    for f_a, f_e in inputs[:200]:
        joint.step(DT, f_a=f_a, f_e=f_e)
    saved = joint.get_state()
    for f_a, f_e in inputs[200:]:
        joint.step(DT, f_a=f_a, f_e=f_e)
    first = joint.outputs()
    joint.set_state(saved)
    for f_a, f_e in inputs[200:]:
        joint.step(DT, f_a=f_a, f_e=f_e)
    assert joint.outputs() == first


def test_tables_and_hooke_laws_of_tendons_and_springs_agree():
    """A tendon and a compensator spring through the same table (stretch >= 0) give the same
    force and energy to the bit, the energy being the exact integral of the interpolant (the
    trapezoids of the nodes plus the partial segment); so do a linear tendon and spring. Bad
    tables name the parameter and the offending entry for both."""
    nodes, forces = (0.0, 1e-3, 2.5e-3, 4e-3), (0.0, 5.0, 9.5, 30.0)
    tendon, spring = TableTendon(nodes, forces), TableSpring(nodes, forces)
    for s in (0.0, 3e-4, 1e-3, 1.7e-3, 2.5e-3, 3.9e-3, 4e-3, 5e-3):
        assert tendon.force(s).hex() == spring.force(s).hex()
        assert tendon.energy(s).hex() == spring.energy(s).hex()
        assert (-spring.force(-s)).hex() == spring.force(s).hex()          # odd spring
    exact = 0.5 * 5.0 * 1e-3 + 0.5 * (5.0 + 9.5) * 1.5e-3 + 9.5 * 1e-3 + 0.5 * (20.5 / 1.5e-3) * 1e-6
    assert tendon.energy(3.5e-3) == pytest.approx(exact, rel=1e-15)
    assert tendon.k_ref == pytest.approx(20.5 / 1.5e-3, rel=1e-15)
    linear_t, linear_s = LinearTendon(2500.0), LinearSpring(2500.0)
    for s in (-2e-3, -0.0, 7e-4):
        assert linear_t.force(s).hex() == linear_s.force(s).hex()
        assert linear_t.energy(s).hex() == linear_s.energy(s).hex()
    with pytest.raises(ValueError, match=r"TableTendon: parameter stretch must be strictly increasing, "
                                         r"but stretch\[2\] = 0.001 <= stretch\[1\] = 0.001"):
        TableTendon((0.0, 1e-3, 1e-3), (0.0, 1.0, 2.0))
    with pytest.raises(ValueError, match=r"TableSpring: parameter f must be nondecreasing .*f\[2\]"):
        TableSpring((0.0, 1e-3, 2e-3), (0.0, 2.0, 1.0))
    with pytest.raises(ValueError, match=r"TableSpring: parameters x and f need the same length"):
        TableSpring((0.0, 1e-3), (0.0,))
