"""Theorem I map (cosim.teleop.reproduction.theorem_map): the co-simulated boundary of Theorem I.

One quick map (3 x 3 points straddling both conditions, 2 strokes each, plus the section III.D
cases) is co-simulated once per session; the tests judge its numbers. Every run is a co-simulation
of the built-in FMUs (Operator, TeleopController, FrictionCompensator, TendonJoint, Environment).
"""

from __future__ import annotations

import math

import pytest

from cosim.teleop.reproduction import theorem_map as tm
from cosim.engine.structure.topology import load_topology


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    """``reproduce(quick=True)``: the result dict and its output folder."""
    out = tmp_path_factory.mktemp("theorem1")
    return tm.reproduce(out, quick=True), out


@pytest.fixture(scope="module")
def plant():
    return tm.plant_of(load_topology(tm.TOPOLOGY))


def _point(result, rf, rd):
    return next(p for p in result["points"] if p["f_ratio"] == rf and p["delta_ratio"] == rd)


def test_map_parameters_follow_eq10(plant):
    """The map's conversion: f_CC = k_c Delta / 2 (eq. 10) and Delta_tendon = 2 f_cb2 / k_t."""
    assert plant.f_c1 == 0.0 and plant.f_cb2 == 0.45 and plant.k_t == 1e4
    assert plant.lag == pytest.approx(9e-5, rel=1e-12)
    (meta, point), *_ = tm.map_cases(plant, tm.MapConfig(f_ratios=(1.25,), delta_ratios=(0.75,),
                                                         stuck_scales=(1.0,), large_strokes=()))
    k, d = point["compensator.k_c2"], point["compensator.delta_c2"]
    assert d == pytest.approx(0.75 * 9e-5, rel=1e-12)
    assert k * d / 2 == pytest.approx(1.25 * 0.45, rel=1e-12)
    # stuck-joint stroke: K (A - lag/2) + f_CC = f_cb2
    assert plant.K * (meta["amplitude"] - plant.lag / 2) + 1.25 * 0.45 == pytest.approx(0.45, rel=1e-12)


@pytest.mark.slow
def test_inside_points_passive(quick):
    """Every point of Theorem I's region (f_CC <= f_cb2, Delta_comp >= Delta_tendon) is passive."""
    result, _ = quick
    inside = [p for p in result["points"] if p["inside"]]
    assert len(inside) == result["n_inside"] == 4
    assert all(p["passive"] and p["min_margin"] > 0 for p in inside)
    # not marginally: the minimum is the start-up transient (initial spring energy f_CC Delta / 4,
    # about 0.13 e0 at most), never a drift over the strokes
    assert result["inside_min_margin_over_e0"] > 0.8
    assert not result["failed_runs"]
    # proven: the coupling error bound of every stroke stays below the margin at every time
    assert all(p["verdict"] == "passive" and 0 < p["residual_bound"] < 0.1 * p["min_margin"]
               and 0 < p["margin_lower"] <= p["min_margin"] <= p["margin_upper"] for p in inside)
    assert result["n_inside_proven"] == 4


def test_active_outside_on_both_sides(quick):
    """Outside the region, active points on the f_CC side and on the Delta side."""
    result, _ = quick
    assert result["n_active_fcc_side"] == result["n_fcc_side"] == 2
    assert result["n_active_delta_side"] == result["n_delta_side"] == 2
    assert result["agrees"] and result["map_agrees"]
    # every point of the quick map is decided by its bound at the map's step
    assert result["n_decided"] == result["n_points"] == 9 and not result["undecided"]
    outside = [p for p in result["points"] if not p["inside"]]
    assert all(p["verdict"] == "active" and p["margin_upper"] < 0 for p in outside)
    assert "9/9 points" in result["claims"][0]["measured"]


def test_active_points_gain_energy_per_stroke_as_predicted(quick):
    """Outside the region the network delivers energy at every stroke: the measured mean gain
    per stroke matches the quasi-static f_CC D(p) - f_cb2 D(q2) of eq. 19 (within 25 %: damping,
    inertia and the start-up transient are neglected by the estimate)."""
    result, _ = quick
    for rf, rd in ((1.0, 0.75), (0.75, 0.75), (1.25, 1.0), (1.25, 1.5)):
        p = _point(result, rf, rd)
        assert p["gain_per_stroke"] > 0
        assert p["gain_per_stroke"] == pytest.approx(p["predicted_gain_per_stroke"], rel=0.25), (rf, rd)


def test_boundary_margin_flat(quick):
    """On the boundary the margin stays about e0 minus the start-up transient: the energy at the
    stop time is back near e0 (no drift), unlike just outside."""
    result, _ = quick
    b = result["boundary"]
    assert b["n_points"] == 3
    lo, hi = b["margin_over_e0_range"]
    assert 0.8 < lo <= hi < 1.0
    for p in b["points"]:
        assert p["end_margin"] > 0.9 * p["e0"]
        assert p["gain_per_stroke"] < 0.1 * p["e0"] / 16   # less than 0.1 e0 over the 16 strokes


def test_multi_element_conditions_predict_passivity(quick):
    """Section III.D: the per-pair conditions predict the co-simulated verdict."""
    result, _ = quick
    rows = {r["label"]: r for r in result["multi"]["rows"]}
    for label in ("eq. 28", "pairs at their limits"):
        assert rows[label]["predicted_passive"] and rows[label]["passive"], label
    for label in ("Delta_2 < lag", "f_CC2 > f_cb2", "f_CC1 > f_c1"):
        assert len(rows[label]["violations"]) == 1 and not rows[label]["passive"], label
    assert result["multi"]["agrees"]


def test_figure_written(quick):
    result, out = quick
    png = out / "theorem1_map.png"
    assert png.is_file() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert result["figure"] == str(png)


def test_multi_conditions_name_the_failing_pair(plant):
    multi_plant = tm.plant_of(load_topology(tm.TOPOLOGY_MULTI))
    assert multi_plant.f_c1 == 0.55
    case = tm.MultiCase("x", 0.6, 1e-4, 0.45, 4e-5)
    bad = tm.multi_conditions(case, multi_plant)
    assert len(bad) == 2
    assert bad[0].startswith("element 1: f_CC = 0.6 N exceeds f_c1 = 0.55 N")
    assert bad[1].startswith("element 2: Delta_tendon = 0.09 mm exceeds Delta_comp = 0.04 mm")


def test_bad_config_named():
    with pytest.raises(ValueError, match="delta_ratios"):
        tm.MapConfig(delta_ratios=(0.0, 1.0))
    with pytest.raises(ValueError, match="f_cc"):
        tm.element_parameters(0.0, 1e-4)
    assert math.isclose(tm.stuck_amplitude(tm.Plant(0.45, 0.0, 1e4, 1e4), 10.0), 0.1 * 9e-5)
