"""Friction compensator (eq. 10 discrete form, eq. 26, eq. 28) against analytic results."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest

from teleop_models.compensator import (
    CallableSpring, CompensatorElement, FrictionCompensator, FrictionCompensatorParams,
    LinearCompensatorParams, LinearSpring, TableSpring, eq28_compensator, eq28_params, slide,
)

L = 4e-3  # triangle stroke (m), > every Delta_i below


def triangle(n_half: int, cycles: int, stroke: float = L) -> np.ndarray:
    """q from -L/2 to +L/2 and back, n_half samples per half cycle, turning points sampled exactly.

    Starts at 0 and rises (so the first cycle carries the start-up transient).
    """
    up = [float(Fraction(j, n_half)) * stroke - stroke / 2 for j in range(n_half + 1)]
    cycle = up[1:] + up[-2::-1]            # -L/2 -> +L/2 -> -L/2 without repeats
    start = [v for v in up if v > 0.0]     # 0 -> +L/2 (rising)
    first_down = up[-2::-1]                # back to -L/2
    return np.array([0.0] + start + first_down + cycle[:] * (cycles - 1))


def drive(comp: FrictionCompensator, q: np.ndarray, dt: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """Feed q sample by sample (set input, read, step); return f_comp and E at each sample."""
    f, e = np.empty(q.size), np.empty(q.size)
    for k, qk in enumerate(q):
        comp.set_input("q", qk)
        f[k], e[k] = comp.f_comp, comp.E
        comp.step(dt)
    return f, e


def cycle_ends(q: np.ndarray) -> np.ndarray:
    """Indices of the samples at q = -L/2 (ends of each full cycle)."""
    return np.flatnonzero(q == -L / 2)


THREE = (CompensatorElement.linear(10000.0, 1e-4, "1"), CompensatorElement.linear(1000.0, 8e-4, "2"),
         CompensatorElement.from_f_cc(0.3, 2.5e-3, "3"))


@pytest.mark.parametrize("n_half", [4, 7, 400])          # 1 mm, 0.57 mm, 10 um per sample
@pytest.mark.parametrize("elements", [THREE[:2], THREE], ids=["eq28", "three"])
def test_triangle_work_per_cycle_and_force_bound(n_half, elements):
    comp = FrictionCompensator(FrictionCompensatorParams(elements, initial_extension=0.0))
    q = triangle(n_half, cycles=5)
    f, e = drive(comp, q)
    expected = sum(2 * el.f_cc * (L - el.delta) for el in elements)
    ends = cycle_ends(q)
    assert len(ends) == 5
    per_cycle = np.diff(e[ends])                 # cycles 2..5, after the first one
    np.testing.assert_allclose(per_cycle, expected, rtol=1e-9, atol=0)
    bound = sum(el.f_cc for el in elements)
    assert np.max(np.abs(f)) <= bound * (1 + 1e-12)
    assert np.max(np.abs(f)) == pytest.approx(bound, rel=1e-12)      # saturated at the ends


def test_eq28_loop_is_the_piecewise_linear_loop_of_fig8():
    """Fine triangle, eq. 28: after a reversal the force falls with slope k_c1 + k_c2 for
    Delta_1 of travel, then with slope k_c2 until Delta_2, then stays at -0.9 N (and mirror)."""
    comp = eq28_compensator(initial_extension=0.0)
    n_half = 4000                                # 1 um per sample
    q = triangle(n_half, cycles=3)
    f, _ = drive(comp, q)
    turns_top = np.flatnonzero(q == L / 2)[1:]
    turns_bot = cycle_ends(q)[:-1]

    def branch(u: np.ndarray) -> np.ndarray:      # force drop after a reversal, travel u (m)
        return np.where(u <= 1e-4, 11000.0 * u, np.where(u <= 8e-4, 1.1 + 1000.0 * (u - 1e-4), 1.8))

    u = np.arange(n_half + 1) * (L / n_half)
    for i in turns_top:                          # descending branch: f = 0.9 - drop(u)
        np.testing.assert_allclose(f[i:i + n_half + 1], 0.9 - branch(u), atol=1e-12)
    for i in turns_bot:                          # ascending branch: f = -0.9 + drop(u)
        np.testing.assert_allclose(f[i:i + n_half + 1], -0.9 + branch(u), atol=1e-12)
    # named corners of the loop
    i = turns_top[0]
    k1, k2 = int(round(1e-4 / L * n_half)), int(round(8e-4 / L * n_half))
    assert f[i] == pytest.approx(0.9, abs=1e-12)
    assert f[i + k1] == pytest.approx(-0.2, abs=1e-12)
    assert f[i + k2] == pytest.approx(-0.9, abs=1e-12)


def test_energy_is_exact_work_along_straight_segments():
    """E over coarse random samples equals int f dq along the straight path, integrated
    independently by a 2000x refined trapezoid rule (error <= k h^2 per kink, ~1e-11 J)."""
    rng = np.random.default_rng(2)
    q = np.concatenate(([0.0], np.cumsum(rng.normal(0.0, 4e-4, 60))))
    coarse = eq28_compensator(initial_extension=0.3)
    _, e = drive(coarse, q)
    fine_q = np.concatenate([np.linspace(a, b, 2000, endpoint=False) for a, b in zip(q[:-1], q[1:])] + [q[-1:]])
    fine = eq28_compensator(initial_extension=0.3)
    f_fine, _ = drive(fine, fine_q)
    work = np.concatenate(([0.0], np.cumsum(0.5 * (f_fine[1:] + f_fine[:-1]) * np.diff(fine_q))))
    np.testing.assert_allclose(e, work[::2000], atol=2e-9)
    assert abs(e[-1]) > 1e-4                      # the path did real work


def test_energy_split_obeys_eq16_and_eq17():
    """E = sum f_CCi D(p_i) + spring energy change (eq. 16); from the minimum extension the
    spring term is <= 0 for all time (eq. 17)."""
    rng = np.random.default_rng(5)
    q = np.cumsum(rng.normal(0.0, 2e-4, 3000))
    comp = eq28_compensator()                      # s = -1
    d_p = np.zeros(2)
    p_prev = np.array(comp.slider_positions)
    for qk in q:
        comp.step(1e-3, q=qk)
        p = np.array(comp.slider_positions)
        d_p += np.abs(p - p_prev)
        p_prev = p
        spring_change = comp.E - comp.slide_work
        assert spring_change <= 1e-15
    f_cc = np.array([el.f_cc for el in comp.elements])
    assert comp.slide_work == pytest.approx(float(f_cc @ d_p), rel=1e-12)


@pytest.mark.parametrize("spring", [
    TableSpring((0.0, 1e-4, 2e-4, 4e-4), (0.0, 0.3, 0.38, 0.4)),          # stiff then soft
    CallableSpring(lambda x: 0.4 * math.tanh(x / 1e-4) / math.tanh(4.0), 4e-4),
], ids=["table", "callable"])
def test_nonlinear_spring_loop_work(spring):
    """A nonlinear spring is conservative: the loop work is still 2 f_CC (L - Delta)."""
    el = CompensatorElement(spring, 8e-4)
    assert el.f_cc == pytest.approx(0.4, rel=1e-12)
    comp = FrictionCompensator(FrictionCompensatorParams((el,), initial_extension=0.0))
    q = triangle(9, cycles=4)
    f, e = drive(comp, q)
    np.testing.assert_allclose(np.diff(e[cycle_ends(q)]), 2 * 0.4 * (L - 8e-4), rtol=1e-9)
    assert np.max(np.abs(f)) <= 0.4 * (1 + 1e-12)


def test_spring_energies_are_exact():
    table = TableSpring((0.0, 1e-4, 3e-4), (0.0, 0.2, 0.3))
    # 0..1e-4: triangle 0.2*1e-4/2; 1e-4..2e-4: trapezoid (0.2 + 0.25)/2 * 1e-4
    assert table.energy(2e-4) == pytest.approx(1e-5 + 2.25e-5, rel=1e-14)
    assert table.energy(-2e-4) == table.energy(2e-4)
    assert table.force(-2e-4) == pytest.approx(-0.25, rel=1e-14)
    a, x0 = 0.4, 1e-4
    cs = CallableSpring(lambda x: a * math.tanh(x / x0), 5e-4)
    for x in (3.3e-5, 1.7e-4, 5e-4):
        assert cs.energy(x) == pytest.approx(a * x0 * math.log(math.cosh(x / x0)), rel=1e-12)
    assert LinearSpring(1000.0).energy(-3e-4) == pytest.approx(4.5e-5, rel=1e-15)


def test_direct_feed_through_and_commit():
    comp = eq28_compensator(initial_extension=0.0)
    comp.set_input("q", 3e-4)                     # element 1 saturates, element 2 elastic
    f_before, e_before, p_before = comp.f_comp, comp.E, comp.slider_positions
    assert f_before == pytest.approx(0.5 + 1000.0 * 3e-4, abs=1e-12)
    assert p_before[0] == pytest.approx(3e-4 - 5e-5, abs=1e-18)
    comp.step(1e-3)
    assert (comp.f_comp, comp.E, comp.slider_positions) == (f_before, e_before, p_before)
    comp.set_input("q", 2.5e-4)                   # reverse by 0.05 mm: element 1 back to 0 N
    assert comp.f_comp == pytest.approx(0.0 + 1000.0 * 2.5e-4, abs=1e-12)
    comp.set_input("q", 3e-4)                     # previewing never commits
    assert comp.f_comp == f_before


def test_rate_independent():
    q = triangle(5, 3)
    f1, e1 = drive(eq28_compensator(), q, dt=1e-3)
    f2, e2 = drive(eq28_compensator(), q, dt=0.37)
    assert np.array_equal(f1, f2) and np.array_equal(e1, e2)


def test_initial_extension():
    assert eq28_compensator().f_comp == pytest.approx(-0.9, abs=1e-15)           # Theorem I
    assert eq28_compensator(initial_extension=1.0).f_comp == pytest.approx(0.9, abs=1e-15)
    assert eq28_compensator(initial_extension=0.0).f_comp == 0.0
    half = eq28_compensator(initial_extension=0.5, q0=0.02)
    assert half.f_comp == pytest.approx(0.45, abs=1e-15)
    assert half.slider_positions == pytest.approx((0.02 - 2.5e-5, 0.02 - 2e-4), abs=1e-18)
    assert half.E == 0.0


def test_off_elements_are_exactly_zero():
    comp = FrictionCompensator(LinearCompensatorParams(0.0, 1e-3, 1000.0, 0.0, 0, 0, 0, 0))
    assert comp.elements == ()
    f, e = drive(comp, triangle(6, 2))
    assert not f.any() and not e.any()
    assert len(FrictionCompensator(LinearCompensatorParams()).elements) == 2    # defaults: eq. 28


def test_eq28_parameters():
    els = eq28_params().to_params().elements
    assert [el.f_cc for el in els[:2]] == pytest.approx([0.5, 0.4], rel=1e-15)
    assert [el.delta for el in els[:2]] == [1e-4, 8e-4]
    assert not els[2].active and not els[3].active


@pytest.mark.parametrize("make, name", [
    (lambda: LinearCompensatorParams(k_c1=-1.0), "k_c1"),
    (lambda: LinearCompensatorParams(delta_c2=-1e-4), "delta_c2"),
    (lambda: CompensatorElement.linear(-5.0, 1e-3), "k"),
    (lambda: CompensatorElement.linear(5.0, -1e-3), "delta"),
    (lambda: LinearSpring(-1.0), "k"),
    (lambda: FrictionCompensatorParams((), initial_extension=1.5), "initial_extension"),
    (lambda: TableSpring((0.0, 1e-4), (0.0, -0.1)), "f"),
    (lambda: TableSpring((0.0, 1e-4), (0.0, 0.1)) and CompensatorElement(TableSpring((0.0, 1e-4), (0.0, 0.1)), 1e-3),
     "delta"),
    (lambda: CallableSpring(lambda x: x * x, 1e-3), "func"),
])
def test_bad_parameters_name_the_parameter(make, name):
    with pytest.raises(ValueError, match=rf"parameter {name}\b"):
        make()


def test_state_round_trip_is_bit_identical():
    rng = np.random.default_rng(9)
    q = np.cumsum(rng.normal(0.0, 3e-4, 400))
    comp = eq28_compensator()
    drive(comp, q[:150])
    snap = comp.get_state()
    f_a, e_a = drive(comp, q[150:])
    comp.set_state(snap)
    f_b, e_b = drive(comp, q[150:])
    assert np.array_equal(f_a, f_b) and np.array_equal(e_a, e_b)
    snap["_p"][0] = 123.0                         # a deep copy: mutating it changes nothing
    comp.set_state(comp.get_state())
    assert comp.slider_positions[0] != 123.0


def test_port_metadata():
    assert set(FrictionCompensator.port_info) == {"q", "f_comp", "E"}
    assert FrictionCompensator.port_info["f_comp"][0] == "N"
    from dataclasses import fields
    for f in fields(LinearCompensatorParams):
        assert {"unit", "description"} <= set(f.metadata), f.name


def test_slide_on_arrays_equals_slide_on_floats_bit_for_bit():
    """eq. 10's one update, ``slide``, gives the same bits with numpy arrays as with floats,
    ties ``|q - p| = Delta/2`` and NaN included (numpy's minimum/maximum/where vs the built-ins)."""
    rng = np.random.default_rng(4)
    half = rng.uniform(1e-6, 1e-3, 400)
    p = rng.uniform(-1e-3, 1e-3, 400)
    q = p + rng.uniform(-2.0, 2.0, 400) * half
    q[:100] = p[:100] + half[:100] * rng.choice([-1.0, 1.0], 100)     # rounded ties
    q[100:110] = math.nan
    pa, ea = slide(q, p, half, np)
    for k in range(q.size):
        pk, ek = slide(float(q[k]), float(p[k]), float(half[k]))
        assert [np.float64(pk).tobytes(), np.float64(ek).tobytes()] == [pa[k].tobytes(), ea[k].tobytes()], k

