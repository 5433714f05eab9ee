"""Controller (eq. 2), environments and operator: closed forms and contracts."""

import math

import pytest

from teleop_models.controller import ControllerParams, TeleopController
from teleop_models.environment import Environment, EnvironmentParams
from teleop_models.operator import TAP_FRACTION, Operator, OperatorParams, reference, reference_integral


def test_controller_is_eq2_and_action_reaction():
    c = TeleopController(ControllerParams(K=10000.0, B=20.0))
    c.set_input("x_m", 0.003); c.set_input("x_s", 0.001)
    c.set_input("v_m", 0.02); c.set_input("v_s", -0.01)
    assert c.f_m == pytest.approx(-10000.0 * 0.002 - 20.0 * 0.03, rel=1e-15)
    assert c.f_s == -c.f_m
    assert c.E_spring == pytest.approx(0.5 * 10000.0 * 0.002 ** 2)


def test_controller_energy_equals_minus_spring_energy_change():
    """Undamped: the controller's delivered energy is minus its spring's energy change (exact in the limit h->0)."""
    c = TeleopController(ControllerParams(K=5000.0))
    h, n = 1e-5, 20000
    for k in range(n + 1):
        t = k * h
        x_m, v_m = 0.01 * math.sin(3 * t), 0.03 * math.cos(3 * t)
        c.set_input("x_m", x_m); c.set_input("v_m", v_m)
        if k < n:
            c.step(h)
    delivered = c.E_m + c.E_s
    assert delivered == pytest.approx(-c.E_spring, rel=1e-3)


@pytest.mark.parametrize("model", ["kelvin_voigt", "hunt_crossley"])
def test_environment_never_pulls_and_is_zero_outside(model):
    e = Environment(EnvironmentParams(model=model, x_wall=0.01, k=1000.0, b=50.0))
    assert e.force(0.0099, -5.0) == 0.0 and e.force(0.0099, 5.0) == 0.0
    assert e.force(0.02, -100.0) == 0.0          # fast withdrawal: clamp, never pull
    assert e.force(0.02, 0.0) > 0.0


def test_hunt_crossley_foam_level():
    e = Environment()   # reference foam
    assert e.force(0.01 + 0.026, 0.0) == pytest.approx(1000.0 * 0.026 ** 1.5, rel=1e-12)
    assert 3.5 < e.force(0.01 + 0.024, 0.0) < 4.2


def test_environment_energy_is_exact_potential_when_elastic():
    """b = 0: E is the elastic potential k d^(n+1)/(n+1), whatever the sampling."""
    e = Environment(EnvironmentParams(model="hunt_crossley", b=0.0))
    for k in range(101):
        x = 0.01 + 0.02 * k / 100
        e.set_input("x", x); e.set_input("v", 0.02)
        e.step(0.01)
    assert e.E == pytest.approx(1000.0 * 0.02 ** 2.5 / 2.5, rel=1e-12)


def test_environment_dissipation_is_b_d_n_v2():
    e = Environment(EnvironmentParams(model="kelvin_voigt", k=0.0, b=50.0))
    e.set_input("x", 0.02); e.set_input("v", 0.1)
    e.step(0.5)
    assert e.E == pytest.approx(50.0 * 0.1 * 0.1 * 0.5, rel=1e-12)


def test_operator_probe_reference_and_impedance():
    p = OperatorParams(depth=0.036, period=4.0, k_h=3000.0, b_h=30.0)
    assert reference(p, 0.0) == (0.0, 0.0)
    assert reference(p, 2.0)[0] == pytest.approx(0.036, abs=1e-15)
    o = Operator(p)
    for _ in range(1000):
        o.step(1e-3)
    assert o.time == 1.0     # integer step counting, exactly
    x_ref, v_ref = reference(p, 1.0)
    o.set_input("x", 0.01); o.set_input("v", 0.0)
    assert o.f_u == pytest.approx(3000.0 * (x_ref - 0.01) + 30.0 * v_ref, rel=1e-14)


def test_operator_tap_strokes_then_dwells():
    """``tap``: a raised-cosine stroke of ``depth`` in the first tenth of every period (peak at
    a twentieth), at rest at ``offset`` for the rest; position and velocity continuous; the
    exact integral equals a quadrature; the operator's energy over 200 steps with the inputs
    held is ``v int f_u dt`` from that integral."""
    from scipy.integrate import quad
    p = OperatorParams(trajectory="tap", depth=0.016, period=1.0, offset=-0.002)
    assert TAP_FRACTION == 0.1
    for k in (0, 1, 3):
        assert reference(p, k + 0.0) == pytest.approx((-0.002, 0.0), abs=1e-15)
        assert reference(p, k + 0.05) == pytest.approx((0.014, 0.0), abs=1e-13)
        for tau in (0.1, 0.3, 0.999):
            assert reference(p, k + tau) == pytest.approx((-0.002, 0.0), abs=1e-13)
        x, v = reference(p, k + 0.025)
        assert x == pytest.approx(0.006, abs=1e-13) and v == pytest.approx(0.008 * 2 * math.pi / 0.1)
    for t0, t1 in ((0.0, 0.04), (0.02, 0.5), (0.7, 2.06), (-0.3, 0.08)):
        want = quad(lambda t: reference(p, t)[0], t0, t1, points=[0.0, 0.1, 1.0, 1.1, 2.0],
                    epsabs=1e-14, limit=200)[0]
        assert reference_integral(p, t0, t1) == pytest.approx(want, abs=1e-13)
    o = Operator(p)
    o.set_input("x", 0.001); o.set_input("v", 0.02)
    for _ in range(200):
        o.step(1e-3)
    # E = v int f_u dt exactly for held inputs: v [k_h (int x_ref - x h) + b_h (dx_ref - v h)]
    want = 0.02 * (3000.0 * (reference_integral(p, 0.0, 0.2) - 0.001 * 0.2)
                   + 30.0 * (reference(p, 0.2)[0] - reference(p, 0.0)[0] - 0.02 * 0.2))
    assert o.E == pytest.approx(want, rel=1e-12)


def test_operator_time_is_exact_after_many_steps():
    o = Operator(t0=0.0)
    for _ in range(4000):
        o.step(0.001)
    assert o.time == 4000 * 0.001


@pytest.mark.parametrize("cls,kwargs,name", [
    (ControllerParams, {"K": -1.0}, "K"),
    (EnvironmentParams, {"k": -1.0}, "k"),
    (EnvironmentParams, {"model": "hunt_crosley"}, "hunt_crossley"),
    (OperatorParams, {"period": 0.0}, "period"),
    (OperatorParams, {"k_h": float("nan")}, "k_h"),
])
def test_invalid_parameters_name_themselves(cls, kwargs, name):
    with pytest.raises(ValueError, match=name):
        cls(**kwargs)


def test_nan_input_is_refused():
    e = Environment()
    with pytest.raises(ValueError, match="x"):
        e.set_input("x", float("nan"))


@pytest.mark.parametrize("trajectory", ["probe", "sine"])
def test_operator_energy_is_exact_for_held_inputs(trajectory):
    """One long step with x, v held: E equals a fine quadrature of f_u(t) v."""
    from teleop_models.operator import reference_integral
    p = OperatorParams(trajectory=trajectory, amplitude=0.01, period=2.0)
    o = Operator(p)
    o.set_input("x", 0.004); o.set_input("v", 0.02)
    o.step(0.3)
    ts = [0.3 * (k + 0.5) / 20000 for k in range(20000)]
    quad = sum(p.k_h * (reference(p, t)[0] - 0.004) + p.b_h * (reference(p, t)[1] - 0.02) for t in ts) * 0.3 / 20000 * 0.02
    assert o.E == pytest.approx(quad, rel=1e-7)
    assert reference_integral(p, 0.0, 0.3) == pytest.approx(sum(reference(p, t)[0] for t in ts) * 0.3 / 20000, rel=1e-8)
