"""``cosim identify``: the eq. 10/26 model loop, the constrained fit, and the command line.

The model loop of :mod:`cosim.teleop.identify` is held against the FrictionCompensator FMU on the same
paths (1e-9 N); the fit must recover eq. 28 from a noisy FMU loop and the tendon joint's own
friction from a co-simulated identification run, inside the passivity constraints.
"""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from cosim.cli import main
from cosim.teleop.identify import (compensator_force_fmu, fit_loop, loop_work, model_extensions, model_force,
                                   parameter_overrides, read_loop, reversals, IdentifyError)
from cosim.teleop.reproduction.fig8 import QUICK_STOP, multi_amplitude_path

EQ28 = {"k_c1": 10000.0, "delta_c1": 1e-4, "k_c2": 1000.0, "delta_c2": 8e-4}


def _random_path(n: int, seed: int) -> np.ndarray:
    """Random walk (m) with dwells (repeated samples), steps up to 20 um."""
    rng = np.random.default_rng(seed)
    steps = rng.normal(0.0, 8e-6, n) * (rng.random(n) > 0.2)
    return np.cumsum(steps)


@pytest.mark.parametrize("params", [
    EQ28,
    {**EQ28, "initial_extension": 0.0},
    {"k_c1": 20000.0, "delta_c1": 5e-5, "k_c2": 3000.0, "delta_c2": 3e-4, "k_c3": 500.0, "delta_c3": 1.2e-3,
     "initial_extension": 0.5},
])
def test_model_loop_matches_fmu(builtin_fmus, params):
    """numpy eq. 10/26 == the FMU's f_comp on random and multi-amplitude paths, to 1e-9 N.

    Both call the model's one update (``teleop_models.compensator.slide``): the FMU sample by
    sample, identify on whole monotone runs from the run's first state, which may round ``q - p``
    differently; the measured difference is 0 N here (bit-equal); 1e-9 N is the contract.
    """
    for q in (_random_path(3000, 1), 1e-3 + multi_amplitude_path(resolution=1e-5)):
        f_fmu = compensator_force_fmu(q, params, fmu=builtin_fmus["FrictionCompensator"])
        k = [params.get(f"k_c{i}", 0.0) for i in range(1, 5)]
        d = [params.get(f"delta_c{i}", 0.0) for i in range(1, 5)]
        f_np = model_force(q, k, d, params.get("initial_extension", -1.0))
        assert np.max(np.abs(f_np - f_fmu)) <= 1e-9


def test_identify_model_is_the_block_stepped_sample_by_sample():
    """``model_extensions`` (the model's slide on whole monotone runs) equals the block's extensions
    sample by sample, bit for bit, on the multi-amplitude loop with a fit grid of 6 breakaway
    distances from 1 um to 1 mm; the path meets exact ties |q - p| = Delta/2 (a copy of eq. 10 that
    compared q - Delta/2 >= p instead differed there by 1.1e-19 m)."""
    from teleop_models.compensator import CompensatorElement, FrictionCompensator, FrictionCompensatorParams
    q = multi_amplitude_path()
    deltas = np.exp(np.linspace(np.log(1e-6), np.log(1e-3), 6))
    comp = FrictionCompensator(FrictionCompensatorParams(
        tuple(CompensatorElement.linear(1.0, float(d)) for d in deltas), -1.0, float(q[0])))
    block = np.empty((q.size, deltas.size))
    for k, qk in enumerate(q):
        comp.set_input("q", float(qk))
        block[k] = comp.extensions
        comp.step(1e-3)
    assert model_extensions(q, deltas, -1.0).tobytes() == block.tobytes()


def test_loop_work_is_the_analytic_area():
    """One play element on a triangle wave of peak-to-peak L: work per cycle = 2 f_CC (L - Delta)."""
    L, delta, k = 2e-3, 4e-4, 5000.0
    q = np.tile(np.concatenate([np.linspace(0, L, 401)[:-1], np.linspace(L, 0, 401)[:-1]]), 3)
    f = model_force(q, [k], [delta])
    rev = reversals(q)
    a, b = rev[0], rev[2]                       # one full cycle, max to max
    assert loop_work(q[a:b + 1], f[a:b + 1]) == pytest.approx(2 * (k * delta / 2) * (L - delta), rel=1e-12)


def test_reversals_of_a_multi_amplitude_path():
    turns_mm = (0.0, 2.0, -1.5, 1.0, -2.0, 0.6)
    q = multi_amplitude_path(turns_mm)
    rev = reversals(q)
    assert np.allclose(q[rev], np.array(turns_mm[1:-1]) * 1e-3, atol=1e-12)


def test_recovers_eq28_from_noisy_fmu_loop(builtin_fmus):
    """The reproduction's claim: eq. 28 loop from the FMU + N(0, 0.02^2) N noise, seed fixed; --elements 2 gives each
    k_ci, Delta_ci, f_CCi within 10 % (measured: within 0.3 %) under both constraints."""
    q = multi_amplitude_path()
    f = compensator_force_fmu(q, EQ28, fmu=builtin_fmus["FrictionCompensator"])
    f = f + np.random.default_rng(20070601).normal(0.0, 0.02, q.size)
    r = fit_loop(q, f, 2)
    truth = [(10000.0, 1e-4, 0.5), (1000.0, 8e-4, 0.4)]
    for el, (k, d, fcc) in zip(r.elements, truth):
        assert el.k == pytest.approx(k, rel=0.10)
        assert el.delta == pytest.approx(d, rel=0.10)
        assert el.f_cc == pytest.approx(fcc, rel=0.10)
    assert r.f_cc_total <= r.friction[0] + 1e-9
    assert r.area_model <= r.area_measured
    assert r.rms == pytest.approx(0.02, rel=0.05)       # the residual is the noise


def test_area_constraint_binds():
    """A loop with negative damping -b dq/ds (less area than its play part): the unconstrained best
    fit would exceed the measured area, so the fit must sit on the constraint (ratio in [0.999, 1])."""
    q = multi_amplitude_path()
    f = model_force(q, [10000.0, 1000.0], [1e-4, 8e-4]) - 0.15 * np.sign(np.gradient(q))
    r = fit_loop(q, f, 2, friction=[2.0])
    assert 0.999 <= r.area_ratio <= 1.0


def test_per_surface_friction_bounds():
    """--friction F1,F2: each f_CCi <= its own level (here below the true 0.5 N, so it binds)."""
    q = multi_amplitude_path()
    f = model_force(q, [10000.0, 1000.0], [1e-4, 8e-4])
    r = fit_loop(q, f, 2, friction=[0.45, 0.45])
    assert all(el.f_cc <= 0.45 + 1e-9 for el in r.elements)
    assert max(el.f_cc for el in r.elements) == pytest.approx(0.45, abs=1e-6)


@pytest.fixture(scope="module")
def identification_csv(tmp_path_factory):
    """results.csv of a quick run of the shipped identification topology (one closed loop)."""
    from cosim.engine.execution import RunOptions, simulate
    from cosim.engine.structure.topology import load_topology
    out = tmp_path_factory.mktemp("ident")
    result = simulate(load_topology("identification", stop=QUICK_STOP), RunOptions(out_dir=out))
    assert result.ok
    return result.results_csv


@pytest.mark.slow
def test_tendon_joint_loop(identification_csv):
    """The co-simulated tendon joint (f_c1 = 0.55 N actuator, f_c2 = 0.45 N joint through k_t =
    10000 N/m) is itself a two-element play: f_a = f_c1 sgn(v1) + play(k_t, Delta = 2 f_c2 / k_t =
    0.09 mm). identify recovers it within 5 % and keeps sum f_CC <= f_c1 + f_c2 and area <= measured."""
    loop = read_loop(identification_csv)
    r = fit_loop(loop.q, loop.f, 2)
    stiff, tendon = r.elements
    assert r.f_cc_total <= 0.55 + 0.45
    assert r.area_model <= r.area_measured
    assert r.area_ratio > 0.99
    assert stiff.f_cc == pytest.approx(0.55, rel=0.05)
    assert tendon.f_cc == pytest.approx(0.45, rel=0.05)
    assert tendon.delta == pytest.approx(2 * 0.45 / 10000.0, rel=0.10)
    assert tendon.k == pytest.approx(10000.0, rel=0.05)


def test_cli_writes_overrides_that_run_uses(identification_csv, tmp_path, capsys):
    out = tmp_path / "params.json"
    assert main(["identify", str(identification_csv), "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "k_c (N/m)" in text and "loop area" in text and "--set compensator.k_c1=" in text
    overrides = json.loads(out.read_text())
    assert set(overrides) == {"compensator"}
    assert set(overrides["compensator"]) == {f"{p}{i}" for p in ("k_c", "delta_c") for i in range(1, 5)}
    from cosim.engine.structure.topology import load_topology
    sets = [f"compensator.{k}={v!r}" for k, v in overrides["compensator"].items()]
    system = load_topology("teleop_foam", stop=0.01, sets=sets)
    assert system.components["compensator"].parameters["k_c2"] == overrides["compensator"]["k_c2"]


def _write_csv(path, rows, header=("time", "joint.q1", "controller.f_s")):
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(rows)
    return path


@pytest.mark.parametrize("args, needle", [
    (["missing.csv"], "missing.csv: no such file"),
    (["LOOP", "--x-column", "joint.q3"], "no column 'joint.q3' (--x-column)"),
    (["LOOP", "--f-column", "controler.f_s"], "did you mean controller.f_s"),
    (["LOOP", "--elements", "0"], "--elements 0"),
    (["LOOP", "--elements", "5"], "--elements 5"),
    (["FEW"], "1 reversal(s); at least 3"),
    (["LOOP", "--friction", "abc"], "--friction 'abc'"),
])
def test_cli_bad_input_exits_2(tmp_path, capsys, monkeypatch, args, needle):
    monkeypatch.chdir(tmp_path)
    q = multi_amplitude_path(resolution=2e-5)
    _write_csv(tmp_path / "LOOP", [(i, x, 0.0) for i, x in enumerate(q)])
    _write_csv(tmp_path / "FEW", [(i, x, 0.0) for i, x in enumerate(multi_amplitude_path((0, 1, -1)))])
    assert main(["identify", *args]) == 2
    err = capsys.readouterr().err
    assert needle in err
    assert err.startswith(f"error: {args[0]}:")       # names the file


def test_read_loop_rejects_non_numbers(tmp_path):
    path = _write_csv(tmp_path / "bad.csv", [(0, 0.0, 1.0), (1, "x", 2.0), (2, 0.0, 1.0), (3, 1.0, 1.0)])
    with pytest.raises(IdentifyError, match="line 3"):
        read_loop(path)


def test_parameter_overrides_switch_unused_elements_off():
    q = multi_amplitude_path()
    r = fit_loop(q, model_force(q, [5000.0], [4e-4]), 1)
    o = parameter_overrides(r)["compensator"]
    assert o["k_c1"] == pytest.approx(5000.0, rel=1e-3) and o["delta_c1"] == pytest.approx(4e-4, rel=1e-3)
    assert o["k_c2"] == o["delta_c2"] == o["k_c4"] == 0.0
