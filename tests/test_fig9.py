"""Fig. 9 reproduced by co-simulation (the reproduction's claim): the transparency error with and without eq. 28's
compensation, and the displacement after the probe's reversal over which compensation is incomplete."""


import numpy as np
import pytest

from cosim.teleop.reproduction import fig9
from cosim.engine.structure.topology import load_topology

pytestmark = pytest.mark.fmu


@pytest.fixture(scope="module")
def full(tmp_path_factory):
    """The full 4 s runs of both shipped topologies (about 2 s of wall time), files kept."""
    base = tmp_path_factory.mktemp("fig9")
    result = fig9.reproduce(base / "out", runs_dir=base / "runs")
    runs = {name: fig9.read_probe(load_topology(name), base / "runs" / name / "results.csv")
            for name in ("teleop_foam", "teleop_foam_nocomp")}
    return result, runs, base


@pytest.mark.slow
def test_compensation_cuts_the_contact_error_by_more_than_75_percent(full):
    """The claim: mean |f_u - f_e| in contact drops >= 75 %; the co-simulation tracks the monolithic
    reference (1.0052 N and 0.1720 N, -82.9 %; tests/test_system.py holds it to 10 %) to 2 %."""
    err = full[0]["force_error"]
    assert err["reduction"] <= -0.75
    assert err["with_compensation"]["mean_N"] == pytest.approx(0.1720, rel=0.02)
    assert err["without_compensation"]["mean_N"] == pytest.approx(1.0052, rel=0.02)
    assert err["with_compensation"]["samples"] > 2000     # about 2.4 s of the 4 s are in contact


def test_uncompensated_error_is_the_coulomb_friction_with_the_sign_of_the_motion(full):
    """Forces positive into the foam: without compensation the operator pushes f_c1 + f_c2 = 1.0 N
    more than the foam needs on the way in and 1.0 N less on the way out (plus the master's 0.02 N
    Coulomb friction and viscous terms: 10 % tolerance)."""
    run = full[1]["teleop_foam_nocomp"]
    mask, t = fig9.contact_mask(run, 0.002), run["time"]
    diff = run["operator.f_u"] - run["foam.f_e"]
    friction = run.parameters["joint.f_c1"] + run.parameters["joint.f_c2"]
    assert np.mean(diff[mask & (t < 1.9)]) == pytest.approx(friction, rel=0.10)
    assert np.mean(diff[mask & (t > 2.3)]) == pytest.approx(-friction, rel=0.10)


def test_one_reversal_with_an_incomplete_zone_in_range(full):
    """The probe (x_ref = d/2 (1 - cos 2 pi t / 4 s)) turns once, at t = 2 s; the zone is 0.5-1.2 mm."""
    zones = full[0]["incomplete_zone"]["reversals"]
    assert len(zones) == 1
    z = zones[0]
    assert z["t_reversal"] == pytest.approx(2.0, abs=0.02) and z["direction"] == -1
    assert 0.5e-3 <= z["master_travel"] <= 1.2e-3
    assert fig9.incomplete_zones(full[1]["teleop_foam_nocomp"], 0.01, 5e-5) == []   # compensator off


def test_zone_matches_the_quasi_static_estimate_from_eq_27_and_28(full):
    """Master travel = Delta_comp2 + 2 (f_c1 + f_c2 - F) / K + foam unloading / K (analytic_zone).

    Tolerance 0.04 mm: one 1 ms sample of the master (about 0.017 mm), the compensator reading the
    actuator 0.5 ms late (about 0.009 mm) and the neglected damping B (v_m - v1) / K (< 0.01 mm).
    The estimate's parts, the 0.11 mm stick phase and the -0.18 mm compensator hand-back, are each
    several times larger, so a wrong sign in the derivation fails."""
    result, runs, _ = full
    a = result["incomplete_zone"]["analytic"]
    assert a["paper_m"] == pytest.approx(0.8e-3) and a["estimate_m"] == pytest.approx(0.82e-3)
    z = result["incomplete_zone"]["reversals"][0]
    K = runs["teleop_foam"].parameters["controller.K"]
    assert z["master_travel"] == pytest.approx(a["estimate_m"] + z["foam_force_drop"] / K, abs=4e-5)


def test_actuator_travels_the_largest_breakaway_distance(full):
    """In the actuator's coordinate the zone is delta_c2 = 0.8 mm less the tolerance's share
    (2 tol F / k_c2 = 0.018 mm at tol 1 %), plus the compensator's 0.5 ms reading lag (<= 0.015 mm)."""
    result, runs, _ = full
    p, tol = runs["teleop_foam"].parameters, result["incomplete_zone"]["tolerance"]
    expected = p["compensator.delta_c2"] - 2 * tol * fig9.saturation(p) / p["compensator.k_c2"]
    assert result["incomplete_zone"]["reversals"][0]["actuator_travel"] == pytest.approx(expected, abs=1.5e-5)


def test_figure_is_written(full):
    png = full[2] / "out" / full[0]["figure"]
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000


@pytest.mark.slow
def test_quick_run_keeps_the_physics(tmp_path, full):
    """quick stops at 2.6 s: the first 2.6 s are the same co-simulation, so the reversal's zone is
    identical to the full run's and the contact error still drops by more than 75 %."""
    quick = fig9.reproduce(tmp_path, quick=True)
    assert quick["quick"] and quick["stop_s"] == pytest.approx(2.6)
    assert quick["force_error"]["reduction"] <= -0.75
    assert quick["incomplete_zone"]["reversals"] == full[0]["incomplete_zone"]["reversals"]


def test_turning_points_ignore_jitter_below_the_hysteresis():
    t = np.linspace(0.0, 3.0, 3001)
    x = 1e-3 * (1.0 - np.abs(((t + 0.5) % 2.0) - 1.0))   # triangle, maxima at t = 0.5, 2.5; min at 1.5
    x = x + 1e-5 * np.sin(2 * np.pi * 200 * t)           # 0.01 mm jitter
    points = fig9.turning_points(x, hysteresis=5e-5)
    assert [d for _, d in points] == [-1, +1, -1]
    assert np.allclose([t[i] for i, _ in points], [0.5, 1.5, 2.5], atol=0.01)
