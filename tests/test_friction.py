"""Friction laws: set-valued Coulomb/Stribeck step laws and exact-exponential LuGre."""

from __future__ import annotations

import math
import random

import pytest

from teleop_models.friction import (CoulombViscous, FrictionLaw, LuGre, implicit_velocity,
                                    stribeck_level, substep_count)

H = 5e-4          # s, the joint's communication step
SIGMA0 = 1e5      # N/m, stiff bristles


def _lugre(**kw) -> LuGre:
    args = dict(sigma0=SIGMA0, sigma1=200.0, sigma2=0.4, f_c=0.5, f_s=0.7, v_s=2e-3)
    args.update(kw)
    return LuGre(**args)


def _drive(law: FrictionLaw, z: float, v_prev: float, v: float, h: float) -> tuple[float, float]:
    """Step a surface kinematically at velocity ``v``: (new state, mean force)."""
    f0, c, r = law.step_law(z, v_prev, h)
    assert r == 0.0 or v != 0.0
    return law.new_state(z, v_prev, v, h), f0 + c * v + math.copysign(r, v)


# -- set-valued Coulomb --------------------------------------------------------
def test_soft_threshold_sticks_exactly_and_solves_the_inclusion():
    rng = random.Random(3)
    for _ in range(2000):
        a, hr = rng.uniform(0.01, 1.0), rng.uniform(0.0, 1e-3)
        y = rng.uniform(-2e-3, 2e-3)
        v = implicit_velocity(a, y, hr)
        if abs(y) <= hr:
            assert v == 0.0 and math.copysign(1.0, v) == 1.0   # exact +0.0, no drift
        else:   # a v + hr sgn(v) = y, with sgn(v) = sgn(y)
            assert v * y > 0.0
            assert abs(a * v + math.copysign(hr, v) - y) <= 1e-15


def test_coulomb_step_law_is_constant_level_without_stribeck():
    law = CoulombViscous(0.55, c=0.3)
    for v_prev in (0.0, 1e-9, -0.2, 5.0):
        assert law.step_law(0.0, v_prev, H) == (0.0, 0.3, 0.55)
    assert law.stored_energy(0.0) == 0.0 and law.stiffness == 0.0


def test_stribeck_level_static_when_stuck_kinetic_when_sliding():
    law = CoulombViscous(0.4, f_s=0.6, v_s=1e-3)
    assert law.step_law(0.0, 0.0, H)[2] == 0.6                    # stuck: static level
    assert law.step_law(0.0, 1e-3, H)[2] == pytest.approx(0.4 + 0.2 * math.exp(-1.0), rel=1e-15)
    assert law.step_law(0.0, -0.1, H)[2] == pytest.approx(0.4, rel=1e-15)   # g -> f_c
    assert stribeck_level(-2e-3, 0.4, 0.6, 1e-3) == stribeck_level(2e-3, 0.4, 0.6, 1e-3)


@pytest.mark.parametrize("kw, name", [
    (dict(f_c=-0.1), "f_c"), (dict(f_c=0.1, c=-1.0), "c"),
    (dict(f_c=0.5, f_s=0.4), "f_s"), (dict(f_c=0.5, f_s=0.6, v_s=0.0), "v_s"),
    (dict(f_c=float("nan")), "f_c"),
])
def test_coulomb_validation_names_the_parameter(kw, name):
    with pytest.raises(ValueError, match=rf"\b{name}\b"):
        CoulombViscous(**kw)


@pytest.mark.parametrize("kw, name", [
    (dict(sigma0=-1.0), "sigma0"), (dict(sigma1=-1.0), "sigma1"), (dict(sigma2=-0.1), "sigma2"),
    (dict(f_c=0.0), "f_c"), (dict(f_s=0.1), "f_s"), (dict(v_s=-1e-3), "v_s"),
])
def test_lugre_validation_names_the_parameter(kw, name):
    with pytest.raises(ValueError, match=rf"\b{name}\b"):
        _lugre(**kw)


def test_substep_count_meets_both_bounds():
    # omega h <= 0.02 and h <= max_substep, fewest such n
    assert substep_count(5e-4, 365.15, 0.02, 1e-4) == 10      # 5e-4*365.15/0.02 = 9.13
    assert substep_count(1e-3, 0.0, 0.02, 1e-3) == 1
    assert substep_count(1e-3, 0.0, 0.02, 3e-4) == 4
    for dt in (1e-4, 5e-4, 1e-3, 3.3e-3):
        n = substep_count(dt, 1000.0, 0.05, 2e-4)
        assert 1000.0 * dt / n <= 0.05 * (1 + 1e-12) and dt / n <= 2e-4 * (1 + 1e-12)
        assert n == 1 or 1000.0 * dt / (n - 1) > 0.05 or dt / (n - 1) > 2e-4


# -- LuGre -------------------------------------------------------------------
@pytest.mark.parametrize("v", [1e-4, 2e-3, 0.05, -0.5, -3e-3])
def test_lugre_steady_state_is_g_of_v_plus_viscous(v):
    """Driven at constant v with 0.5 ms steps, F -> g(v) sgn(v) + sigma2 v (rel 1e-12)."""
    law = _lugre()
    z, F = 0.0, 0.0
    for _ in range(4000):                                  # 2 s
        z, F = _drive(law, z, v, v, H)
    expected = math.copysign(law.level(v), v) + law.sigma2 * v
    assert F == pytest.approx(expected, rel=1e-12)
    assert law.steady_force(v) == pytest.approx(expected, rel=1e-15)
    assert z == pytest.approx(math.copysign(law.level(v), v) / SIGMA0, rel=1e-12)


def test_lugre_exponential_step_matches_fine_integration():
    """Step state and mean force vs RK4 of dz/dt = v - a z (a = sigma0|v_prev|/g(v_prev)),
    2000 sub-steps: agreement to 1e-10 relative."""
    law = _lugre()
    rng = random.Random(7)
    z, v_prev = 2e-6, 0.01
    for _ in range(20):
        v = rng.uniform(-0.01, 0.01)
        z_new, F = _drive(law, z, v_prev, v, H)
        a = SIGMA0 * abs(v_prev) / law.level(v_prev)
        zz, n = z, 2000
        dt = H / n
        w = [zz]
        for _ in range(n):
            k1 = v - a * zz
            k2 = v - a * (zz + 0.5 * dt * k1)
            k3 = v - a * (zz + 0.5 * dt * k2)
            k4 = v - a * (zz + dt * k3)
            zz += dt * (k1 + 2 * k2 + 2 * k3 + k4) / 6
            w.append(zz)
        z_mean = sum(0.5 * (p + q) for p, q in zip(w, w[1:])) / n   # trapezoid, O(dt^2)
        F_ref = SIGMA0 * z_mean + law.sigma1 * (zz - z) / H + law.sigma2 * v
        assert z_new == pytest.approx(zz, rel=1e-10, abs=1e-18)
        assert F == pytest.approx(F_ref, rel=1e-7, abs=1e-9)
        z, v_prev = z_new, v


def test_lugre_energy_books_without_bristle_damping():
    """sigma1 = 0: dissipation per step = work - bristle energy change >= 0 for a random
    velocity sequence (the sigma0 part dissipates int sigma0 a z^2 dt exactly)."""
    law = _lugre(sigma1=0.0, sigma2=0.0)
    rng = random.Random(11)
    z, v_prev, total = 0.0, 0.0, 0.0
    for _ in range(5000):
        v = rng.choice((0.0, rng.gauss(0.0, 5e-3)))
        z_new, F = _drive(law, z, v_prev, v, H)
        diss = F * v * H - (law.stored_energy(z_new) - law.stored_energy(z))
        assert diss >= -1e-18
        total += diss
        z, v_prev = z_new, v
    assert total > 0.0
