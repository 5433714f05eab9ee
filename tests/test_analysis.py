"""Tests of ``cosim analyze``: the linear teleoperator, its two-port and Llewellyn's criterion.

Physics checked against closed forms (ideal transparency, series stiffness,
the ZOH delay's passivity boundary) and against co-simulations of the same
topology with friction off (step response; instability when B = 0).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from cosim.teleop.analysis.analyze import AnalysisConfig, analyze
from cosim.teleop.analysis.inputs import equilibrium_depth, load_model
from cosim.teleop.analysis.model import (FrictionLevels, Impedance, TeleopParams, closed_loop_growth_rate,
                                         closed_loop_ss, describing_function_damping,
                                         hunt_crossley_linearised, pick_destabilising_terminations,
                                         step_response, teleoperator_ss, with_describing_function)
from cosim.teleop.analysis.twoport import (IDEAL_HYBRID, failure_bands, hybrid_matrix, llewellyn,
                                           transmitted_impedance, z_width)
from cosim.teleop.analysis.inputs import EnvironmentSpec
from cosim.teleop.analysis.report import CSV_COLUMNS
from cosim.cli.analyze import add_parser, command

TWO_PI = 2.0 * math.pi


# --------------------------------------------------------------------------- helpers
def _series(*k: float) -> float:
    return 1.0 / sum(1.0 / x for x in k)


def _topology(tmp_path: Path, name: str, *, step: float, stop: float, B: float,
              hand=(3000.0, 30.0), env=(1000.0, 50.0), x_wall: float = 0.0,
              offset: float = 1e-3, outputs=("master.x", "joint.q1", "joint.q2", "joint.v1",
                                              "wall.f_e", "operator.f_u")) -> Path:
    """A teleoperator with friction off: hand stepped to ``offset``, Kelvin-Voigt wall, no compensator."""
    doc = {
        "name": name,
        "experiment": {"start": 0.0, "stop": stop, "step": step, "algorithm": "gauss-seidel"},
        "components": {
            "operator": {"fmu": "Operator", "parameters": {
                "k_h": hand[0], "b_h": hand[1], "depth": 0.0, "offset": offset}},
            "master": {"fmu": "Manipulator", "parameters": {"f_c": 0.0}},
            "controller": {"fmu": "TeleopController", "parameters": {"K": 10000.0, "B": B}},
            "joint": {"fmu": "TendonJoint", "parameters": {"f_c1": 0.0, "f_c2": 0.0}},
            "wall": {"fmu": "Environment", "parameters": {
                "model": "kelvin_voigt", "k": env[0], "b": env[1], "x_wall": x_wall}},
        },
        "connections": [
            {"from": "master.x", "to": "operator.x"}, {"from": "master.v", "to": "operator.v"},
            {"from": ["operator.f_u", "controller.f_m"], "to": "master.f"},
            {"from": "master.x", "to": "controller.x_m"}, {"from": "master.v", "to": "controller.v_m"},
            {"from": "joint.q1", "to": "controller.x_s"}, {"from": "joint.v1", "to": "controller.v_s"},
            {"from": "controller.f_s", "to": "joint.f_a"},
            {"from": "wall.f_e", "to": "joint.f_e"},
            {"from": "joint.q2", "to": "wall.x"}, {"from": "joint.v2", "to": "wall.v"},
        ],
        "outputs": {"variables": list(outputs)},
    }
    path = tmp_path / f"{name}.json"
    path.write_text(json.dumps(doc))
    return path


def _engine():
    """The co-simulation engine's loader, runner and options."""
    from cosim.engine.execution import RunOptions, simulate
    from cosim.engine.structure.topology import load_topology
    return load_topology, simulate, RunOptions


def _cosimulate(path: Path, out: Path) -> dict[str, np.ndarray]:
    load_topology, simulate, RunOptions = _engine()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")   # the hand-master feed-through loop warning
        result = simulate(load_topology(path), RunOptions(out_dir=out))
    assert result.status == "ok"
    data = np.genfromtxt(out / "results.csv", delimiter=",", names=True, deletechars="")
    return {name: data[name] for name in data.dtype.names}


def _envelope(t: np.ndarray, v: np.ndarray, start: float, width: float) -> float:
    m = (t >= start) & (t < start + width)
    return float(np.max(np.abs(v[m] - np.mean(v[m]))))


# --------------------------------------------------------------------------- closed forms
def test_hybrid_matrix_tends_to_ideal_for_rigid_massless_joint():
    """m, m1, m2 = eps kg and 1/K = 1/k_t = eps m/N: max |H - [[0,1],[-1,0]]| <= 1e-3 at eps = 1e-6,
    and the error falls tenfold per tenfold eps (it is O(w eps): h11 ~ jw 3 eps, h22 ~ jw 2 eps)."""
    w = TWO_PI * np.logspace(-1, 1, 21)            # 0.1 .. 10 Hz
    errors = []
    for eps in (1e-4, 1e-5, 1e-6):
        p = TeleopParams(m=eps, m1=eps, m2=eps, c=0.0, c1=0.0, c2=0.0, K=1 / eps, k_t=1 / eps, B=0.0)
        errors.append(float(np.max(np.abs(hybrid_matrix(p, w) - IDEAL_HYBRID))))
    assert errors[-1] <= 1e-3
    for coarse, fine in zip(errors, errors[1:]):
        assert 9.0 <= coarse / fine <= 11.0
    # closed form of the leading terms at eps = 1e-6, w = 10 Hz
    assert errors[-1] == pytest.approx(3e-6 * w[-1], rel=0.02)


@pytest.mark.parametrize("k_e", [100.0, 1000.0, 1e4, 1e5])
@pytest.mark.parametrize("K,k_t", [(1e4, 1e4), (3e3, 3e4)])
def test_low_frequency_transmitted_stiffness_is_series_combination(k_e, K, k_t):
    """Re(jw Z_t) at 0.01 Hz against a spring k_e equals 1/(1/k_e + 1/K + 1/k_t) to 1 %."""
    p = TeleopParams(K=K, k_t=k_t, B=10.0, T=1e-3)
    w = np.array([TWO_PI * 0.01])
    Z_t = transmitted_impedance(hybrid_matrix(p, w), k_e / (1j * w))
    assert np.real(1j * w * Z_t)[0] == pytest.approx(_series(k_e, K, k_t), rel=0.01)


def test_z_width_bounds_are_the_rigid_wall_spring_and_the_free_mass():
    """Z_wall -> series(K, k_t)/s and Z_free -> s (m + m1 + m2) at 0.01 Hz, to 1 %."""
    p = TeleopParams(B=10.0, T=1e-3)
    w = np.array([TWO_PI * 0.01])
    free, wall = z_width(hybrid_matrix(p, w))
    assert np.real(1j * w * wall)[0] == pytest.approx(_series(p.K, p.k_t), rel=0.01)
    assert np.imag(free)[0] / w[0] == pytest.approx(p.m + p.m1 + p.m2, rel=0.01)


def test_transmitted_impedance_formula_matches_direct_network_solution():
    """(h11 + det H Z_e)/(1 + h22 Z_e) equals F_h/V_h of the network with Z_e shunting the joint,
    solved independently (nodal matrix written out here), to 1e-9."""
    p = TeleopParams(B=10.0, T=1e-3)
    w = TWO_PI * np.logspace(-1, 2.5, 50)
    env = Impedance(1000.0, 50.0)
    Z_t = transmitted_impedance(hybrid_matrix(p, w), env(1j * w))
    s = 1j * w
    pade = np.array([complex(x) for x in _pade(p, w)])
    zc = (p.B + p.K / s) * pade
    zt = p.k_t / s
    direct = []
    for i in range(w.size):
        Z = np.array([[s[i] * p.m + p.c + zc[i], -zc[i], 0],
                      [-zc[i], s[i] * p.m1 + p.c1 + zc[i] + zt[i], -zt[i]],
                      [0, -zt[i], s[i] * p.m2 + p.c2 + zt[i] + env(s[i])]])
        direct.append(1.0 / np.linalg.inv(Z)[0, 0])
    assert np.max(np.abs(Z_t - direct) / np.abs(direct)) < 1e-9


def _pade(p: TeleopParams, w: np.ndarray):
    import control
    num, den = control.pade(p.T / 2.0, p.pade_order)
    return np.polyval(num, 1j * w) / np.polyval(den, 1j * w)


def test_frequency_and_state_space_models_are_the_same_system():
    """H from nodal analysis equals H converted from teleoperator_ss's admittance (v = Y F) to 1e-9."""
    p = TeleopParams(B=10.0, T=1e-3)
    w = TWO_PI * np.logspace(-0.5, 2.5, 13)
    sys = teleoperator_ss(p)
    Y = np.array([sys(1j * x) for x in w])[:, [1, 5], :]          # outputs v_m, v2
    y11, y12, y21, y22 = Y[:, 0, 0], Y[:, 0, 1], Y[:, 1, 0], Y[:, 1, 1]
    H = np.stack([np.stack([1 / y11, -y12 / y11], -1),
                  np.stack([-y21 / y11, -(y11 * y22 - y12 * y21) / y11], -1)], -2)
    assert np.max(np.abs(hybrid_matrix(p, w) - H) / np.abs(H)) < 1e-9


def test_describing_function_is_first_harmonic_of_coulomb():
    """4 f_c/(pi V) equals the in-phase Fourier coefficient of f_c sgn(V sin) over V, to 1e-4."""
    f_c, V = 0.45, 0.02
    t = np.linspace(0.0, 1.0, 200001)[:-1]
    first = 2.0 * np.mean(f_c * np.sign(np.sin(TWO_PI * t)) * np.sin(TWO_PI * t))
    assert describing_function_damping(f_c, V) == pytest.approx(first / V, rel=1e-4)
    p = with_describing_function(TeleopParams(), FrictionLevels(0.02, 0.55, 0.45, 0.9), V)
    c_eq = 4.0 / (math.pi * V)
    assert (p.c, p.c1, p.c2) == pytest.approx((0.2 + 0.02 * c_eq, 0.5 - 0.35 * c_eq, 0.5 + 0.45 * c_eq))


def test_hunt_crossley_linearisation_and_equilibrium_depth():
    """Tangent of k d^n + b d^n v is (n k d^(n-1), b d^n) (finite difference, 1e-6); the reference
    probe (chain 1/(1/3000 + 2/10000) N/m, command 36 mm, wall at 10 mm) balances at about 3.7 N."""
    k, b, n, d = 1000.0, 50.0, 1.5, 0.024
    z = hunt_crossley_linearised(k, b, n, d)
    h = 1e-7
    assert z.k == pytest.approx((k * (d + h) ** n - k * (d - h) ** n) / (2 * h), rel=1e-6)
    assert z.b == pytest.approx(b * d ** n)
    env = EnvironmentSpec("hunt_crossley", k, b, n, 0.01)
    chain = _series(3000.0, 1e4, 1e4)
    depth = equilibrium_depth(env, chain, 0.036)
    assert chain * (0.026 - depth) == pytest.approx(k * depth ** n, rel=1e-9)
    assert k * depth ** n == pytest.approx(3.7, abs=0.1)


# --------------------------------------------------------------------------- Llewellyn
def _delay_root(B: float, K: float, T: float) -> float:
    """omega (rad/s) where Re[(B + K/(jw)) e^{-jwT/2}] = B cos(wT/2) - K sin(wT/2)/w changes sign."""
    r = 2.0 * B / (K * T)                      # tan(x)/x = r, x = w T / 2 in (0, pi/2)
    lo, hi = 1e-9, math.pi / 2 - 1e-12
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if math.tan(mid) / mid < r else (lo, mid)
    return 2.0 * lo / T


@pytest.mark.parametrize("T", [5e-4, 1e-3, 1.5e-3])
def test_llewellyn_boundary_is_the_zoh_delay_passivity_root(T):
    """Without physical damping the network is lossless but for Z_c = (B + K/s) e^{-sT/2}: absolute
    stability is lost exactly where Re Z_c(jw) turns negative (closed form above), to 1 %."""
    p = TeleopParams(B=10.0, T=T, c=0.0, c1=0.0, c2=0.0, pade_order=6)
    w = TWO_PI * np.logspace(-1, math.log10(0.5 / T), 600)
    bands = failure_bands(w, llewellyn(hybrid_matrix(p, w)).stable, p)
    assert len(bands) == 1
    assert bands[0][0] == pytest.approx(_delay_root(p.B, p.K, T), rel=0.01)
    assert bands[0][1] == pytest.approx(w[-1])          # fails up to Nyquist


def _lowest_failure_hz(p: TeleopParams) -> float | None:
    w = TWO_PI * np.logspace(-1, math.log10(0.5 / p.T), 500)
    bands = failure_bands(w, llewellyn(hybrid_matrix(p, w)).stable, p)
    return bands[0][0] / TWO_PI if bands else None


def test_llewellyn_flags_removed_damping_and_growing_sample_period():
    """Reference plant, K = 10000 N/m. B = 10 N s/m at T = 1 ms is absolutely stable up to ~379 Hz
    (only the band near Nyquist fails); B = 0 fails from the lowest frequency (0.1 Hz). With B = 10,
    the failing band reaches lower as T grows, and reaches 0.1 Hz once K T / 2 > B + c + c1 (T = 3 ms)."""
    ref = TeleopParams(B=10.0, T=1e-3)
    assert _lowest_failure_hz(ref) == pytest.approx(378.7, rel=0.01)
    assert _lowest_failure_hz(replace(ref, B=0.0)) == pytest.approx(0.1, rel=1e-6)
    lows = [_lowest_failure_hz(replace(ref, T=T)) for T in (2.5e-4, 5e-4, 1e-3, 2e-3, 3e-3)]
    assert all(a > b for a, b in zip(lows, lows[1:]))
    assert lows[-1] == pytest.approx(0.1, rel=1e-6)
    # with B = 0 even a fast controller fails inside the structural band (~59 Hz at T = 0.1 ms)
    assert _lowest_failure_hz(TeleopParams(B=0.0, T=1e-4)) < 100.0


# --------------------------------------------------------------------------- against co-simulation
@pytest.mark.fmu
def test_step_response_matches_cosimulation(tmp_path):
    """Friction off, hand reference stepped by 1 mm, Kelvin-Voigt wall at 0: the linear model built
    from the same topology tracks x_m, q1, q2 of the co-simulation (T = 0.1 ms) to 2 % of their final
    values (measured 0.3-0.4 %), the hand and wall forces to 2 % of their peaks (measured 0.5 %,
    1.1 %), and both settle at the series-spring equilibrium."""
    path = _topology(tmp_path, "step", step=1e-4, stop=0.3, B=10.0)
    model = load_model(path)
    assert model.params.T == pytest.approx(1e-4)
    cs = _cosimulate(path, tmp_path / "out")
    t = cs["time"]
    env = Impedance(model.environment.k, model.environment.b)
    lin = step_response(model.params, model.hand.impedance, env, t, x_ref=1e-3)
    assert np.min(lin["f_e"]) >= 0.0             # the bilateral linear contact never pulls
    force = 1e-3 * _series(3000.0, 1e4, 1e4, 1000.0)
    for col, key in (("master.x", "x_m"), ("joint.q1", "q1"), ("joint.q2", "q2")):
        final = lin[key][-1]
        assert np.max(np.abs(cs[col] - lin[key])) <= 0.02 * abs(final), col
    for col, key in (("operator.f_u", "f_u"), ("wall.f_e", "f_e")):
        assert np.max(np.abs(cs[col] - lin[key])) <= 0.02 * np.max(np.abs(lin[key])), col
    assert lin["q2"][-1] == pytest.approx(force / 1000.0, rel=1e-3)
    assert cs["joint.q2"][-1] == pytest.approx(force / 1000.0, rel=1e-3)


@pytest.mark.fmu
def test_analysis_picks_a_passive_pair_that_destabilises_the_undamped_cosimulation(tmp_path):
    """T = 1 ms, friction off. The analysis picks the passive hand/environment pair that makes B = 0
    unstable fastest while B = 10 stays stable; the co-simulation with that pair oscillates and grows
    (> 1000x in 0.8 s) at the predicted frequency (within 5 %), and with B = 10 it decays (< 1e-3x)."""
    base = load_model(_topology(tmp_path, "probe", step=1e-3, stop=1.0, B=0.0))
    unstable, stable = base.params, replace(base.params, B=10.0)
    assert not llewellyn(hybrid_matrix(unstable, TWO_PI * np.array([1.0, 10.0, 80.0]))).stable.any()
    pick = pick_destabilising_terminations(unstable, reference=stable)
    assert pick.growth_rate > 0.0 > pick.reference_growth_rate
    poles = np.linalg.eigvals(closed_loop_ss(unstable, pick.hand, pick.env).A)
    f_pred = abs(poles[np.argmax(poles.real)].imag) / TWO_PI
    runs = {}
    for B in (0.0, 10.0):
        path = _topology(tmp_path, f"pick_B{B:g}", step=1e-3, stop=1.0, B=B,
                         hand=(pick.hand.k, pick.hand.b), env=(pick.env.k, pick.env.b),
                         x_wall=-0.01, outputs=("joint.v1",))
        cs = _cosimulate(path, tmp_path / f"out_B{B:g}")
        t, v = cs["time"], cs["joint.v1"]
        runs[B] = _envelope(t, v, 0.9, 0.1) / _envelope(t, v, 0.1, 0.1)
        if B == 0.0:
            m = (t > 0.2) & (t < 0.6)
            x = v[m] - np.mean(v[m])
            zc = np.flatnonzero(np.diff(np.sign(x)) != 0)
            f_cs = (len(zc) - 1) / (2.0 * (t[m][zc[-1]] - t[m][zc[0]]))
            assert f_cs == pytest.approx(f_pred, rel=0.05)
    assert runs[0.0] > 1e3
    assert runs[10.0] < 1e-3


# --------------------------------------------------------------------------- CLI
def _args(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="cosim")
    add_parser(parser.add_subparsers(dest="command"))
    return parser.parse_args(["analyze", *argv])


@pytest.mark.slow
@pytest.mark.fmu
def test_cli_writes_table_plots_and_summary(tmp_path, capsys):
    """Exit 0; CSV header and rows; the low-frequency stiffness equals the series closed form (1 %)."""
    path = _topology(tmp_path, "cli", step=1e-3, stop=1.0, B=10.0)
    out = tmp_path / "ana"
    args = _args(str(path), "--env", "foam", "-o", str(out))
    assert args.func is command
    assert command(args) == 0
    for name in ("analysis.csv", "analysis.txt", "analysis.json", "hybrid.png", "impedance.png",
                 "llewellyn.png"):
        assert (out / name).stat().st_size > 0, name
    with open(out / "analysis.csv") as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == CSV_COLUMNS and len(rows) > 100
    summary = json.loads((out / "analysis.json").read_text())
    assert summary["low_frequency_stiffness_N_m"] == pytest.approx(_series(1000.0, 1e4, 1e4), rel=0.01)
    assert summary["closed_loop_growth_rate_1_s"] < 0.0
    assert "Llewellyn" in capsys.readouterr().out
    assert command(_args(str(path), "--env", "wall", "-o", str(tmp_path / "w"))) == 0
    wall = json.loads((tmp_path / "w" / "analysis.json").read_text())
    assert wall["low_frequency_stiffness_N_m"] == pytest.approx(_series(1e4, 1e4), rel=0.01)


@pytest.mark.fmu
@pytest.mark.parametrize("argv,needle", [
    (["--set", "joint.m1=-1"], "joint.m1"),
    (["--df-velocity", "0"], "df_velocity"),
    (["--fmin", "600"], "f_min"),
])
def test_cli_bad_input_exits_2_naming_the_parameter(tmp_path, capsys, argv, needle):
    path = _topology(tmp_path, "bad", step=1e-3, stop=1.0, B=10.0)
    assert command(_args(str(path), "-o", str(tmp_path / "o"), *argv)) == 2
    assert needle in capsys.readouterr().err


@pytest.mark.fmu
def test_cli_missing_component_or_file_exits_2(tmp_path, capsys):
    path = _topology(tmp_path, "nojoint", step=1e-3, stop=1.0, B=10.0)
    doc = json.loads(path.read_text())
    del doc["components"]["joint"]
    doc["connections"] = [c for c in doc["connections"] if "joint" not in json.dumps(c)]
    doc["outputs"]["variables"] = ["master.x"]
    path.write_text(json.dumps(doc))
    assert command(_args(str(path), "-o", str(tmp_path / "o"))) == 2
    message = capsys.readouterr().err
    assert "TendonJoint" in message and message.count(path.name) == 1     # the file named once
    assert command(_args(str(tmp_path / "missing.json"), "-o", str(tmp_path / "o"))) == 2
    assert "missing.json" in capsys.readouterr().err


@pytest.mark.fmu
def test_analyze_growth_rate_agrees_with_llewellyn_regimes(tmp_path):
    """The topology's own hand and wall: stable closed loop with B = 10, unstable with B = 0 (T = 1 ms)."""
    path = _topology(tmp_path, "regimes", step=1e-3, stop=1.0, B=10.0)
    model = load_model(path)
    damped = analyze(model, AnalysisConfig(env="foam"))
    undamped = analyze(replace(model, params=replace(model.params, B=0.0)), AnalysisConfig(env="foam"))
    assert damped.growth_rate < 0.0 < undamped.growth_rate
    assert min(a for a, _ in damped.bands) / TWO_PI > 300.0
    assert undamped.bands[0][0] / TWO_PI == pytest.approx(0.1, rel=1e-6)
    assert closed_loop_growth_rate(model.params, model.hand.impedance,
                                   Impedance(1000.0, 50.0)) == pytest.approx(damped.growth_rate)


def test_llewellynsymlog_ticks_never_crowd_the_zero_line():
    from cosim.teleop.analysis.report import symlog_ticks
    y = np.concatenate([np.logspace(-7, 3, 50), -np.logspace(-6, -5, 5)])
    ticks = symlog_ticks(y, linthresh=1e-7)
    assert 0.0 in ticks
    decades = sorted(np.log10(np.abs([t for t in ticks if t])))
    assert min(decades) >= -6                                  # none inside 10 linthresh of 0
    for sign in (1, -1):
        side = sorted(np.log10([abs(t) for t in ticks if t * sign > 0]))
        assert 1 <= len(side) <= 3 and np.all(np.diff(side) >= 2)
