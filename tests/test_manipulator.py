"""Master manipulator: exact Coulomb sticking, analytic sliding, energy books."""

from __future__ import annotations

import math
import random

import pytest

from teleop_models.friction import CoulombViscous, LuGre
from teleop_models.manipulator import Manipulator, ManipulatorParams

DT = 1e-3   # s


@pytest.mark.parametrize("f", [0.019, -0.019, 0.02, -0.02, 0.0])
def test_force_below_coulomb_level_never_moves(f):
    """|f| <= f_c = 0.02 N for 10 s at 1 ms steps: x and v stay 0.0 exactly (no drift)."""
    m = Manipulator(x0=0.0)
    for _ in range(10_000):
        m.step(DT, f=f)
        assert m.x == 0.0 and m.v == 0.0
    assert m.E == 0.0 and m.E_diss == 0.0


def test_above_coulomb_level_accelerates_at_f_minus_fc_over_m():
    """c = 0, f = 0.05 N > f_c: v(t) = (f - f_c) t / m to 1e-12 relative; x(t) = a t^2/2
    up to backward Euler's O(h) lag, which is exactly a h t / 2 (checked to 1e-9 rel)."""
    p = ManipulatorParams(m=0.1, c=0.0, f_c=0.02)
    m, f = Manipulator(p), 0.05
    acc = (f - p.f_c) / p.m
    for n in range(1, 2001):
        m.step(DT, f=f)
        t = n * DT
        assert m.v == pytest.approx(acc * t, rel=1e-12)
        assert m.x - 0.5 * acc * t * t == pytest.approx(0.5 * acc * DT * t, rel=1e-9)
    assert m.x == pytest.approx(0.5 * acc * 2.0 ** 2, rel=1e-3)      # 0.6 m after 2 s


def test_sliding_with_damping_follows_exponential_approach():
    """m v' = f - f_c - c v: v = v_inf (1 - exp(-c t/m)); backward Euler at 1 ms is within
    0.2 % (its error is about c h/(2 m) = 0.1 %)."""
    p = ManipulatorParams()                      # m 0.1, c 0.2, f_c 0.02
    m, f = Manipulator(p), 0.22
    v_inf = (f - p.f_c) / p.c                    # 1 m/s
    for n in range(1, 3001):
        m.step(DT, f=f)
        t = n * DT
        assert m.v == pytest.approx(v_inf * (1 - math.exp(-p.c * t / p.m)), rel=2e-3)


def test_stops_exactly_and_sticks_after_force_removed():
    """Sliding at 0.1 m/s, f = 0: decelerates at f_c/m and stops in m v0/f_c = 0.5 s
    (c = 0), travelling m v0^2/(2 f_c) = 25 mm; then v == 0.0 exactly and x frozen."""
    p = ManipulatorParams(c=0.0)
    m = Manipulator(p)
    while m.v < 0.1 - 1e-12:                     # 0.1 m/s after exactly 0.5 s at 0.02 N net
        m.step(DT, f=0.04)
    x_start, v0, steps = m.x, m.v, 0
    while m.v != 0.0:
        m.step(DT, f=0.0)
        steps += 1
    assert steps * DT == pytest.approx(p.m * v0 / p.f_c, abs=DT)
    assert m.x - x_start == pytest.approx(p.m * v0 ** 2 / (2 * p.f_c), abs=v0 * DT)
    x_stop = m.x
    for _ in range(1000):
        m.step(DT, f=0.015)
        assert m.v == 0.0 and m.x == x_stop


def test_stribeck_breakaway_hysteresis():
    """f_s = 0.03 N > f_c = 0.02 N: 0.025 N cannot break the mass loose, but once sliding
    (after a 0.04 N push) 0.025 N keeps it sliding and accelerating."""
    m = Manipulator(ManipulatorParams(c=0.0), friction=CoulombViscous(0.02, f_s=0.03, v_s=1e-3))
    for _ in range(2000):
        m.step(DT, f=0.025)
        assert m.x == 0.0 and m.v == 0.0
    for _ in range(20):
        m.step(DT, f=0.04)
    v_push = m.v
    assert v_push > 0.0
    for _ in range(500):
        m.step(DT, f=0.025)
    assert m.v > v_push                                   # kinetic level ~f_c < 0.025 N
    assert m.v - v_push == pytest.approx((0.025 - 0.02) / 0.1 * 0.5, rel=1e-3)


def test_energy_books_close_and_dissipation_grows():
    """Random force: E = int f v dt = E_stored + E_diss to 1e-12 J each step; E_diss,
    E_num never decrease."""
    rng = random.Random(5)
    m = Manipulator()
    prev_diss = prev_num = 0.0
    worst = 0.0
    for _ in range(5000):
        m.step(DT, f=rng.uniform(-0.5, 0.5))
        worst = max(worst, abs(m.E - m.E_stored - m.E_diss))
        assert m.E_diss >= prev_diss and m.E_num >= prev_num
        prev_diss, prev_num = m.E_diss, m.E_num
    print(f"manipulator energy residual max {worst:.2e} J, E_diss {m.E_diss:.4f} J")
    assert worst <= 1e-12
    assert m.E_kin == pytest.approx(0.5 * 0.1 * m.v ** 2, rel=1e-15)


def test_lugre_guide_is_stable_at_half_millisecond_step():
    """LuGre with sigma0 = 1e5 N/m on m = 0.1 kg (sqrt(sigma0/m) h = 0.5) in ONE implicit
    step per 0.5 ms. Below breakaway (0.3 N) the bristles carry the force: the bristle
    energy -> f^2/(2 sigma0) (rel 1e-6) and the velocity dies out; above it (1 N) the
    velocity rises monotonically to g(v) + sigma2 v = f, i.e. ~1 m/s."""
    s0, h = 1e5, 5e-4
    lugre = LuGre(sigma0=s0, sigma1=2 * math.sqrt(s0 * 0.1), sigma2=0.5, f_c=0.5, f_s=0.7,
                  v_s=1e-3)
    p = ManipulatorParams(c=0.0, f_c=0.0, max_substep=h, omega_h=1e3)
    m = Manipulator(p, friction=lugre)
    assert m.substeps(h) == 1
    for _ in range(2000):
        m.step(h, f=0.3)
        assert abs(m.x) < 1e-4
    assert abs(m.v) < 1e-9
    assert m.E_stored - m.E_kin == pytest.approx(0.3 ** 2 / (2 * s0), rel=1e-6)
    m = Manipulator(p, friction=lugre)
    vs = []
    for _ in range(8000):                        # 4 s, time constant m/sigma2 = 0.2 s
        m.step(h, f=1.0)
        vs.append(m.v)
    assert all(b >= a for a, b in zip(vs, vs[1:]))
    v = vs[-1]
    assert lugre.level(v) + lugre.sigma2 * v == pytest.approx(1.0, rel=1e-8)   # e^-20 left
    assert abs(m.E - m.E_stored - m.E_diss) <= 1e-12 * m.E


@pytest.mark.parametrize("name", ["m", "c", "f_c", "max_substep"])
def test_validation_names_the_parameter(name):
    with pytest.raises(ValueError, match=rf"\b{name}\b"):
        ManipulatorParams(**{name: -0.1})
    with pytest.raises(TypeError, match="friction"):
        Manipulator(friction=0.02)


def test_state_roundtrip_is_bit_identical():
    rng = random.Random(9)
    forces = [rng.uniform(-0.3, 0.3) for _ in range(300)]
    m = Manipulator(friction=CoulombViscous(0.02, f_s=0.03))
    for f in forces[:100]:
        m.step(DT, f=f)
    saved = m.get_state()
    for f in forces[100:]:
        m.step(DT, f=f)
    first = m.outputs()
    m.set_state(saved)
    for f in forces[100:]:
        m.step(DT, f=f)
    assert m.outputs() == first
