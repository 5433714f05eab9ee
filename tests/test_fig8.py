"""Fig. 8 reproduction (section IV.B): the identification run, the measured and eq. 28 loops.

One quick run (``quick=True``: one closed loop, 12 s simulated) feeds every test.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from cosim.teleop.identify import reversals
from cosim.teleop.reproduction import fig8


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    out = tmp_path_factory.mktemp("fig8")
    r = fig8.reproduce(out, quick=True, keep_run=True)
    r["_out"] = out
    return r


@pytest.mark.slow
def test_figure_written(result):
    png = result["_out"] / "fig8.png"
    assert result["figure"] == str(png)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    json.dumps({k: v for k, v in result.items() if k != "_out"})     # JSON-able for cosim report


def test_eq28_parameters_come_from_the_fmu(result):
    """f_CCi = k_ci delta_ci / 2 with the FMU's shipped defaults: 0.5 N and 0.4 N (eq. 28)."""
    assert result["friction"]["eq28_f_cc"] == pytest.approx([0.5, 0.4], rel=1e-12)
    assert result["friction"]["joint_total"] == pytest.approx(1.0, rel=1e-12)


def test_compensator_loop_inside_measured(result):
    """Fig. 8b: the eq. 28 loop lies inside the measured one (area ratio < 1, force gap >= 0 at every
    moving sample), and its area is the play-operator value sum_i 2 f_CCi (L - Delta_i) per cycle."""
    loop = result["loop"]
    assert loop["inside_fraction"] == 1.0 and loop["inside_margin"] > 0.05
    assert loop["area_ratio"] < 1.0
    data = np.genfromtxt(result["_out"] / "identification" / "results.csv", delimiter=",", names=True)
    q = data["jointq1"]
    rev = reversals(q)
    assert list(rev[[0, -1]]) == loop["window"]
    L = q[rev[0]] - q[rev[1]]                                  # peak-to-peak of the one cycle (m)
    assert q[rev[2]] == pytest.approx(q[rev[0]], abs=1e-9)     # the cycle closes
    analytic = sum(2 * e["f_cc"] * (L - e["delta_c"]) for e in result["friction"]["eq28_elements"])
    assert loop["n_reversals"] == 3
    # The FMU's force is piecewise linear in q, so the trapezoidal work is exact but for the two
    # kinks per element and stroke falling between samples (< k dq^2 each): 1e-6 relative.
    assert loop["area_compensator"] == pytest.approx(analytic, rel=1e-6)
    # The joint's own loop: f_c1 sgn(v1) + play(k_t, f_c2): 2 f_c1 L + 2 f_c2 (L - 2 f_c2 / k_t); the
    # viscous, inertial and breakaway-overshoot terms add under 1 % (measured: +0.13 %).
    plant = 2 * 0.55 * L + 2 * 0.45 * (L - 2 * 0.45 / 10000.0)
    assert loop["area_measured"] == pytest.approx(plant, rel=0.01)
    assert loop["area_measured"] > plant


def test_shadow_compensator_equals_model(result):
    """The shadow FMU in the run and cosim.teleop.identify's eq. 10 on the recorded q1 agree to 1e-9 N."""
    assert result["model_vs_fmu_max_abs"] <= 1e-9


def test_slow_enough_for_coulomb_to_dominate(result):
    """Viscous force under 1 % and inertial force under 5 % of the 1 N Coulomb friction."""
    s = result["slowness"]
    assert s["peak_velocity"] < 3e-3
    assert s["viscous_max"] < 0.01 and s["inertial_max"] < 0.05


def test_identify_claims(result):
    """The claim key for cosim report, and the tendon-joint fit under its constraints."""
    assert result["identify"]["max_relative_error"] <= 0.10
    fit = result["measured_fit"]
    assert fit["f_cc_total"] <= result["friction"]["joint_total"]
    assert fit["area_model"] <= fit["area_measured"]
    assert all(c["passed"] for c in result["claims"])
