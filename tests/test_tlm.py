"""Transmission-line (TLM) ends at the master and the joint (``teleop_models.line``).

The controller's spring ``K`` as a line of ``Z = K h`` between a Manipulator and a TendonJoint
exchanged by a plain Jacobi host (each side's wave copied to the other's input once per step):
stable at steps where the same spring exchanged as forces diverges, the line never creates
energy, each side's energy books close with the line's energy, and a measured transparency
bound against a fine-step run of the spring. The FMU-level run (``cosim run`` of a held-out
teleoperator with the line, ``benchmarks/bench_tlm.py``) is marked slow.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from teleop_models.line import end_loss, impedance_for_spring, parasitic_mass, wave_energy
from teleop_models.manipulator import Manipulator, ManipulatorParams
from teleop_models.tendon_joint import TendonJoint, TendonJointParams

ROOT = Path(__file__).resolve().parent.parent
K = 10000.0


def _force(t: float) -> float:
    """A push and a pull on the master (N)."""
    return 5.0 if t < 0.5 else -2.0


def _run(h: float, line: bool, T: float = 1.0) -> dict:
    """Master and joint exchanged by Jacobi at ``h`` s: through the line, or with the spring
    ``-K (x_m - q1)`` evaluated from the held positions. Returns the final positions, the
    largest energy the line created, and the books' largest residuals (J)."""
    Z = impedance_for_spring(K, h) if line else 0.0
    m, j = Manipulator(ManipulatorParams(Z_line=Z)), TendonJoint(TendonJointParams(Z_line=Z))
    created = books = 0.0
    for i in range(int(round(T / h))):
        if line:
            c_m, c_s = j.w_line, m.w_line            # the host copies each wave to the other side
            m.step(h, f=_force(i * h), c_line=c_m)
            j.step(h, f_a=0.0, f_e=0.0, c_line=c_s)
            created = max(created, m.E_line + j.E_line + m.E_wave + j.E_wave)
        else:
            f_m = -K * (m.x - j.q1)
            m.step(h, f=_force(i * h) + f_m)
            j.step(h, f_a=-f_m, f_e=0.0)
        books = max(books, abs(m.E + m.E_line - m.E_stored - m.E_diss),
                    abs(j.E_a + j.E_line - j.E_e - j.E_stored - j.E_diss))
        if not math.isfinite(m.x) or abs(m.x) > 1e3:
            return {"x": math.inf, "q1": math.inf, "created": created, "books": books}
    return {"x": m.x, "q1": j.q1, "created": created, "books": books}


@pytest.fixture(scope="module")
def fine() -> dict:
    return _run(1e-5, line=False)


@pytest.mark.parametrize("h", [5e-4, 1e-3, 2e-3])
def test_line_is_stable_passive_and_transparent_where_the_spring_is_not(h, fine):
    spring, tlm = _run(h, line=False), _run(h, line=True)
    if h > 5e-4:
        assert not math.isfinite(spring["x"]), "the spring exchanged as forces was expected to diverge"
    assert math.isfinite(tlm["x"])
    assert tlm["created"] <= 1e-15                # the line dissipates, never creates (J)
    assert tlm["books"] < 1e-11                   # E + E_line = E_stored + E_diss on each side
    # measured x / x_fine - 1: +0.0045 % (0.5 ms), -0.51 % (1 ms), -2.5 % (2 ms), q1 alike: the
    # parasitic mass K h^2 (2.5, 10, 40 g) on the 0.5 kg of moving masses lags them
    bound = {5e-4: 2e-4, 1e-3: 1e-2, 2e-3: 4e-2}[h]
    assert abs(tlm["x"] / fine["x"] - 1.0) < bound
    assert abs(tlm["q1"] / fine["q1"] - 1.0) < bound


def test_line_law_energy_terms():
    # a wave's energy, the end's loss (>= 0 by Jensen) and the spring's impedance and mass
    assert wave_energy(2.0, 10.0, 1e-3) == pytest.approx(4.0 * 1e-3 / 40.0)
    assert wave_energy(2.0, 0.0, 1e-3) == 0.0
    assert end_loss(10.0, 2 * (1.0 ** 2 * 5e-4), 1e-3, 1e-3) == pytest.approx(0.0, abs=1e-15)
    assert end_loss(10.0, 2.0 ** 2 * 5e-4, 1e-3, 1e-3) > 0.0     # v = 2, 0 over two half steps
    assert impedance_for_spring(K, 1e-3) == 10.0 and parasitic_mass(10.0, 1e-3) == 0.01


def test_line_input_without_impedance_is_a_force_and_off_by_default():
    a, b = Manipulator(), Manipulator()
    for _ in range(50):
        a.step(1e-3, f=0.3)
        b.step(1e-3, f=0.0, c_line=0.3)
    assert a.x == b.x and a.v == b.v and b.E_line == pytest.approx(a.E)
    assert a.w_line == a.E_line == a.E_wave == 0.0
    j = TendonJoint()
    j.step(1e-3, f_a=1.0)
    assert j.w_line == j.E_line == j.E_wave == 0.0


@pytest.mark.parametrize("cls, params", [(ManipulatorParams, "ManipulatorParams"),
                                         (TendonJointParams, "TendonJointParams")])
def test_negative_impedance_is_refused(cls, params):
    with pytest.raises(ValueError, match=f"{params}.*Z_line"):
        cls(Z_line=-1.0)


@pytest.mark.slow
@pytest.mark.fmu
def test_held_out_teleoperator_with_the_line_under_plain_jacobi(tmp_path, monkeypatch):
    """stiff_hand (K = 10000 N/m, B = 0), 1.5 s: plain Jacobi at 1 ms with the spring is 7x off
    the reference's in-contact error; with the line within 2 % (measured -0.11 %), and the line
    created no energy."""
    monkeypatch.syspath_prepend(str(ROOT / "benchmarks"))
    from bench_tlm import measure, run, tlm_topology
    path = ROOT / "benchmarks" / "heldout" / "stiff_hand.json"
    ref = measure(run(path, tmp_path / "ref", "gauss-seidel", 1e-4, "plain", "held", 1.5))
    spring = measure(run(path, tmp_path / "spring", "jacobi", 1e-3, "plain", "held", 1.5))
    tlm_path = tmp_path / "tlm.json"
    tlm_path.write_text(json.dumps(tlm_topology(json.loads(path.read_text()), 1e-3)))
    tlm = measure(run(tlm_path, tmp_path / "tlm", "jacobi", 1e-3, "plain", "held", 1.5))
    assert ref["rc"] == spring["rc"] == tlm["rc"] == 0
    assert spring["mean"] / ref["mean"] - 1.0 > 1.0
    assert abs(tlm["mean"] / ref["mean"] - 1.0) < 0.02
    assert abs(tlm["peak"] / ref["peak"] - 1.0) < 0.002
    assert tlm["created"] <= 1e-12


@pytest.mark.slow
@pytest.mark.fmu
def test_line_ports_of_the_fmus_hold_where_the_spring_diverges(tmp_path, monkeypatch):
    """sine (K = 7000 N/m, B = 2 N s/m) under plain Jacobi at 1 ms, 0.8 s: the spring exchanged
    as forces diverges (measured at 0.644 s, exit 3); with the FMUs' line ports it runs to the
    end and the line never created energy (its books from the FMUs' E_line and E_wave)."""
    monkeypatch.syspath_prepend(str(ROOT / "benchmarks"))
    from bench_tlm import measure, run, tlm_topology
    path = ROOT / "benchmarks" / "heldout" / "sine.json"
    spring = run(path, tmp_path / "spring", "jacobi", 1e-3, "plain", "held", 0.8)
    tlm_path = tmp_path / "tlm.json"
    tlm_path.write_text(json.dumps(tlm_topology(json.loads(path.read_text()), 1e-3)))
    tlm = measure(run(tlm_path, tmp_path / "tlm", "jacobi", 1e-3, "plain", "held", 0.8))
    assert spring["rc"] == 3, spring["stderr"][-300:]
    assert tlm["rc"] == 0 and tlm["t_end"] == pytest.approx(0.8)
    assert tlm["created"] <= 1e-12 and tlm["dissipated"] > 0.0


@pytest.mark.slow
@pytest.mark.fmu
def test_line_with_the_hand_damping_in_the_master_holds_teleop_foam_at_2_ms(tmp_path, monkeypatch):
    """teleop_foam under plain Jacobi at 2 ms, 1.5 s: with the line alone it diverges (measured
    at 1.18 s: the hand's damping b_h = 30 N s/m one step late); with b_h applied inside the
    master as well it runs to the end, the line creating no energy."""
    monkeypatch.syspath_prepend(str(ROOT / "benchmarks"))
    from bench_tlm import SHIPPED, hand_damping_in_master, measure, run, tlm_topology
    topo = json.loads((SHIPPED / "teleop_foam.json").read_text())
    results = {}
    for name, hand in (("line", False), ("hand", True)):
        t = tlm_topology(topo, 2e-3)
        if hand:
            assert hand_damping_in_master(t) == 30.0
        (tmp_path / f"{name}.json").write_text(json.dumps(t))
        results[name] = measure(run(tmp_path / f"{name}.json", tmp_path / name, "jacobi", 2e-3,
                                    "plain", "held", 1.5))
    assert results["line"]["rc"] == 3
    assert results["hand"]["rc"] == 0 and results["hand"]["t_end"] == pytest.approx(1.5)
    assert results["hand"]["created"] <= 1e-12
