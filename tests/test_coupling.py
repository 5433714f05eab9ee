"""Energy-aware coupling (``experiment.coupling``, docs/coupling.md): plain unchanged, passive
and nepce through ``cosim run``, the books of the correction, refused combinations (exit 2).

Short runs (stop <= 1 s) of the built-in FMUs; the stiff teleoperator is ``tests/data/teleop_stiff.json``.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from bounds import interval, shifts
from cosim.cli import main
from helpers import cosim

STIFF = Path(__file__).parent / "data" / "teleop_stiff.json"
BONDS = ("hand", "master", "slave", "compensator", "environment")


def energy(out: Path) -> list[dict[str, float]]:
    with open(out / "energy.csv", newline="") as f:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]


def residuals(rows, bond) -> list[float]:
    return [r[f"{bond}.residual"] for r in rows]


def test_plain_is_the_default_to_the_byte(builtin_dir, tmp_path, capsys):
    for name, extra in (("default", []), ("plain", ["--coupling", "plain"])):
        assert cosim(capsys, "run", "teleop_foam", "--algorithm", "jacobi", "--stop", "0.3",
                     "-o", tmp_path / name, *extra)[0] == 0
    for f in ("results.csv", "energy.csv"):
        assert (tmp_path / "default" / f).read_bytes() == (tmp_path / "plain" / f).read_bytes()
    assert "residual_before" not in (tmp_path / "plain" / "energy.csv").read_text().splitlines()[0]


def _sides(summary_bonds, bond) -> tuple[bool, bool]:
    """(effort side has an energy output, flow side has one)."""
    b = summary_bonds[bond]
    return b["effort_energy_variable"] is not None, b["flow_energy_variable"] is not None


def assert_passive_books(out: Path) -> list[dict[str, float]]:
    """At every bond and every step the coupling's energy is <= 0 (exactly: the controller lands
    1e-6 of the excess, at least 1e-15 J, below 0, and the books' round-off is far smaller), and
    the energy balance with the damper's energy D included holds to 1e-12 J; D_min <= D <= D_max
    at every row."""
    rows = energy(out)
    summary = json.loads((out / "summary.json").read_text())
    bonds = summary["bonds"]
    for b in bonds:
        assert max(residuals(rows, b)) <= 0.0, b
        effort, flow = _sides(bonds, b)
        for r in rows:
            E, D, R = r[f"{b}.energy"], r[f"{b}.correction_energy"], r[f"{b}.residual"]
            assert r[f"{b}.residual_before"] - D == pytest.approx(R, abs=1e-15)
            if effort and flow:
                balance = r[f"{b}.flow_energy"] - r[f"{b}.effort_energy"]
            elif effort:      # the corrected flow side receives E - D
                balance = E - D - r[f"{b}.effort_energy"]
            else:             # the corrected flow side books its own energy
                balance = r[f"{b}.flow_energy"] - E
            assert balance == pytest.approx(R, abs=1e-12), (b, r["time"])
            # per step the smaller and the larger of the left value (D's own) and the right one
            assert r[f"{b}.correction_energy_min"] <= D <= r[f"{b}.correction_energy_max"], b
        for key in ("correction_energy", "correction_energy_min", "correction_energy_max"):
            assert summary["bonds"][b][key] == rows[-1][f"{b}.{key}"]
    return rows


def test_passive_keeps_the_coupling_energy_nonpositive_at_every_step(builtin_dir, tmp_path, capsys):
    """teleop_foam under Jacobi at 1 ms: plain creates up to 2.2 mJ at the hand bond; passive none."""
    for c in ("plain", "passive"):
        assert cosim(capsys, "run", "teleop_foam", "--algorithm", "jacobi", "--stop", "1",
                     "--coupling", c, "-o", tmp_path / c)[0] == 0
    assert max(residuals(energy(tmp_path / "plain"), "hand")) > 1e-4
    rows = assert_passive_books(tmp_path / "passive")
    summary = json.loads((tmp_path / "passive" / "summary.json").read_text())
    assert summary["coupling_redos"]["steps"] > 0
    assert rows[-1]["hand.correction_energy"] > 1e-4      # the hand bond's excess was dissipated
    # the damper acts where the flow changes within the step: the right value differs from the left
    assert rows[-1]["hand.correction_energy_max"] - rows[-1]["hand.correction_energy_min"] > 1e-7
    # the verdict's bound counts the damper's energy at the bonds whose corrected side has no
    # energy output of its own (here the slave bond, corrected at the joint's force input)
    p = summary["passivity"]["figure5"]
    assert p["residual_bound"] >= abs(rows[-1]["slave.correction_energy"])


def test_stiff_case_plain_jacobi_diverges_passive_and_nepce_run(builtin_dir, tmp_path, capsys):
    code, err = cosim(capsys, "run", STIFF, "--algorithm", "jacobi", "--stop", "1",
                      "-o", tmp_path / "plain")
    assert code == 3 and "failed" in err
    for c in ("passive", "nepce"):
        assert cosim(capsys, "run", STIFF, "--algorithm", "jacobi", "--stop", "1",
                     "--coupling", c, "-o", tmp_path / c)[0] == 0
        rows = energy(tmp_path / c)
        assert rows[-1]["time"] == 1.0
        for b in BONDS:
            assert max(abs(v) for v in residuals(rows, b)) < 0.05    # J; plain reaches ~1e179
    assert_passive_books(tmp_path / "passive")


MAP_POINTS = (   # (k_c2 N/m, delta_c2 m, amplitude m, period s): an active and a passive point
    (10000.0, 6.75e-05, 5.625e-05, 0.25),
    (5000.0, 0.000135, 5.625e-05, 0.25),
)


@pytest.mark.parametrize("point", MAP_POINTS)
def test_passive_on_theorem_map_points_keeps_the_verdict(builtin_dir, tmp_path, capsys, point):
    """The map's own verdict (Gauss-Seidel, plain) is the verdict under Jacobi with passive, and
    the coupling's energy stays <= 0 at every bond and step."""
    k, d, a, period = point
    sets = ["--set", f"compensator.k_c2={k}", "--set", f"compensator.delta_c2={d}",
            "--set", f"operator.amplitude={a}", "--set", f"operator.period={period}"]
    verdicts = {}
    for label, extra in (("map", []), ("passive", ["--algorithm", "jacobi", "--coupling", "passive"])):
        cosim(capsys, "run", "theorem1_map", "--stop", "1", *sets, *extra, "-o", tmp_path / label)
        summary = json.loads((tmp_path / label / "summary.json").read_text())
        assert summary["status"] == "ok"
        verdicts[label] = summary["passivity"]["theorem1"]["verdict"]
    assert verdicts["passive"] == verdicts["map"] != "inconclusive", verdicts
    assert_passive_books(tmp_path / "passive")


#: The map point (quick map, f_CC = 1.25 f_cb2, Delta_comp = 0.75 Delta_tendon, stuck-joint stroke)
#: that ``passive`` leaves inconclusive (docs/coupling.md, the map under passive).
STUCK_POINT = {"compensator.k_c2": 16666.666666666668, "compensator.delta_c2": 6.75e-05,
               "operator.amplitude": 3.375000000000001e-05, "operator.period": 0.25}


def test_damper_energy_widens_each_end_by_its_own_bound(builtin_dir, tmp_path, capsys):
    """The correction's true energy lies in [D_min, D_max] and moves the margin of an account by
    -D or 0, never +D (docs/passivity.md): recomputed from energy.csv (every 1 ms step), with
    each bond's account shifts (slave and environment on the ports, compensator inside),
    margin_lower = min(m - sum(lo_k + max(D_max_k, 0))), margin_upper = min(m + sum(up_k +
    max(-D_min_k, 0))) and residual_bound over the bonds whose corrected side (the joint) has no
    energy output, bit for bit. The damper's left value D is >= 0 at every row (it only removes
    energy by the books' rule), and the upper end is lower than with D counted at both ends."""
    sets = [a for k, v in STUCK_POINT.items() for a in ("--set", f"{k}={v!r}")]
    out = tmp_path / "q"
    cosim(capsys, "run", "theorem1_map", "--stop", "1", *sets, "--algorithm", "jacobi",
          "--coupling", "passive", "-o", out)
    summary = json.loads((out / "summary.json").read_text())
    p = summary["passivity"]["theorem1"]
    rows = energy(out)
    touched = {"slave": 1.0, "compensator": None, "environment": -1.0}
    unseen = [b for b in touched if not _sides(summary["bonds"], b)[1]]   # corrected at the joint
    assert unseen == ["slave", "compensator"]
    assert all(r[f"{b}.correction_energy"] >= 0.0 for r in rows for b in unseen)
    want = interval(rows, touched, "theorem1.margin", damped=unseen)
    assert {k: p[k] for k in want} == want
    both_ends = min(r["theorem1.margin"] + sum(max(0.0, *shifts(r, b, sg)) for b, sg in touched.items())
                    + sum(max(r[f"{b}.correction_energy_max"], 0.0) for b in unseen) for r in rows)
    assert p["margin_upper"] < both_ends and p["margin_lower"] <= p["min_margin"] <= p["margin_upper"]
    assert max(r["slave.correction_energy"] for r in rows) > 1e-5     # the damper acted


def test_nepce_pays_the_residual_back(builtin_dir, tmp_path, capsys):
    """Stiff case, Jacobi at 0.5 ms (plain is stable there), 1 s: summed over the bonds, the
    largest |residual| is >= 5x lower with nepce, the one left at the end >= 20x."""
    sums = {}
    for c in ("plain", "nepce"):
        assert cosim(capsys, "run", STIFF, "--algorithm", "jacobi", "--step", "5e-4", "--stop", "1",
                     "--coupling", c, "-o", tmp_path / c)[0] == 0
        rows = energy(tmp_path / c)
        sums[c] = (sum(max(abs(v) for v in residuals(rows, b)) for b in BONDS),
                   sum(abs(rows[-1][f"{b}.residual"]) for b in BONDS))
    assert sums["plain"][0] / sums["nepce"][0] >= 5, sums
    assert sums["plain"][1] / sums["nepce"][1] >= 20, sums


def test_nepce_cuts_the_time_mean_residual_on_teleop_foam(builtin_dir, tmp_path, capsys):
    """teleop_foam, Jacobi at 1 ms, 1 s: the time-summed |bond residual| (sum over bonds of the
    mean over the rows of |R_k(t)|) is >= 5x lower with nepce and with nepce-foh than plain."""
    mean = {}
    for c in ("plain", "nepce", "nepce-foh"):
        assert cosim(capsys, "run", "teleop_foam", "--algorithm", "jacobi", "--stop", "1",
                     "--coupling", c, "-o", tmp_path / c)[0] == 0
        rows = energy(tmp_path / c)
        mean[c] = sum(sum(abs(v) for v in residuals(rows, b)) / len(rows) for b in BONDS)
    assert mean["plain"] / mean["nepce"] >= 5, mean
    assert mean["plain"] / mean["nepce-foh"] >= 5, mean


def test_passive_foh_on_the_stiff_case_keeps_the_bound(builtin_dir, tmp_path, capsys):
    """Stiff case, Jacobi at 1 ms, 1 s (plain diverges): passive-foh, on the quadratically
    extrapolated bond inputs, runs to the end with every residual <= 0 at every step."""
    assert cosim(capsys, "run", STIFF, "--algorithm", "jacobi", "--stop", "1",
                 "--coupling", "passive-foh", "-o", tmp_path / "pf")[0] == 0
    rows = assert_passive_books(tmp_path / "pf")
    assert rows[-1]["time"] == 1.0
    assert rows[-1]["hand.correction_energy"] > 0.0       # the damper dissipated the excess


def _variant(tmp_path, change) -> Path:
    doc = json.loads((Path(__file__).parents[1] / "orchestration" / "cosim" / "teleop"
                      / "topologies" / "teleop_foam.json").read_text())
    change(doc)
    doc["experiment"]["stop"] = 0.01
    path = tmp_path / "variant.json"
    path.write_text(json.dumps(doc))
    return path


def test_refused_combinations_exit_2(builtin_dir, tmp_path, capsys):
    code, err = cosim(capsys, "run", "teleop_foam", "--coupling", "pasive", "-o", tmp_path / "a")
    assert code == 2 and "--coupling" in err and "did you mean passive" in err
    slow = _variant(tmp_path, lambda d: d["components"]["joint"].update(step=0.002))
    code, err = cosim(capsys, "run", slow, "--coupling", "nepce", "-o", tmp_path / "b")
    assert code == 2 and "bonds[2] ('slave')" in err and "'joint' steps every 2 base steps" in err
    assert "Traceback" not in err

    def no_energy(d):
        d["bonds"][3].update(effort_energy=None, flow_energy=None)
    code, err = cosim(capsys, "run", _variant(tmp_path, no_energy), "--coupling", "passive",
                      "--algorithm", "jacobi", "-o", tmp_path / "c")
    assert code == 2 and "bonds[3] ('compensator')" in err and "energy output" in err
    bad = _variant(tmp_path, lambda d: d["experiment"].update(coupling="energy"))
    code, err = cosim(capsys, "run", bad, "-o", tmp_path / "d")
    assert code == 2 and "$.experiment.coupling" in err
    slow = _variant(tmp_path, lambda d: d["components"]["joint"].update(step=0.002))
    code, err = cosim(capsys, "run", slow, "--coupling", "passive", "--algorithm", "jacobi",
                      "-o", tmp_path / "e")
    assert code == 2 and "'joint' steps every 2 base steps" in err
    code, err = cosim(capsys, "run", _variant(tmp_path, lambda d: None), "--coupling", "passive",
                      "-o", tmp_path / "f")                  # the topology's gauss-seidel
    assert code == 2 and "--algorithm jacobi" in err and "Traceback" not in err
    assert not (tmp_path / "f" / "results.csv").exists()
    code, err = cosim(capsys, "export", _variant(tmp_path, lambda d: d["experiment"].update(
        coupling="passive")), "-o", tmp_path / "osp")
    assert code == 2 and "cannot be exported" in err


def test_bond_in_an_iterated_loop_is_refused(builtin_dir):
    """A bond side inside an iterated algebraic loop block: refused, naming the bond and the fix
    (the loop block's own fixed-point iteration owns that step)."""
    from types import SimpleNamespace

    from cosim.engine.algorithm.coupling import plan_corrections
    from cosim.engine.errors import ConfigurationError
    from cosim.engine.structure.topology import load_topology

    for coupling in ("passive", "nepce"):
        system = load_topology("teleop_foam", algorithm="jacobi", coupling=coupling)
        refs = sorted({r for c in system.connections for r in (c.target, *c.sources)}
                      | {r for b in system.bonds for r in (b.effort, b.flow)}, key=str)
        bus = SimpleNamespace(sources={c.target: c.sources for c in system.connections},
                              u_slot={r: i for i, r in enumerate(refs)},
                              y_slot={r: i for i, r in enumerate(refs)})
        multiples = {n: 1 for n in system.components}
        with pytest.raises(ConfigurationError, match=r"bonds\[0\] \('hand'\).*iterated algebraic "
                                                     r"loop of 'operator'.*max_iterations to 0"):
            plan_corrections(system, bus, multiples, {"operator", "master"})
        assert len(plan_corrections(system, bus, multiples, set())) == len(system.bonds)


def test_a_coupling_with_no_bond_to_act_on_is_refused(builtin_dir, tmp_path, capsys):
    """No silent no-op: a coupling other than plain on a topology without bonds is exit 2, naming
    the output pairs exchanged both ways that could be declared; plain runs as before."""
    def no_bonds(d):
        d.pop("bonds")
        d.pop("passivity", None)
    path = _variant(tmp_path, no_bonds)
    for coupling in ("nepce", "passive", "nepce-foh"):
        code, err = cosim(capsys, "run", path, "--coupling", coupling, "--algorithm", "jacobi",
                          "--stop", "0.01", "-o", tmp_path / coupling)
        assert code == 2 and "declares none" in err and '"bonds"' in err, err
        assert "operator (operator.f_u)" in err and "foam (foam.f_e) <-> joint" in err, err
        assert "Traceback" not in err and not (tmp_path / coupling / "results.csv").exists()
    assert cosim(capsys, "run", path, "--stop", "0.01", "-o", tmp_path / "plain")[0] == 0


def test_each_coupling_reports_its_transparency_cost(builtin_dir, tmp_path, capsys):
    """summary.json's coupling_cost: per bond the books' correction energy D and the energy
    through the port G = sum |e_n f_n| h, share = sum |D| / sum G, flagged above the limit; the
    console says it. plain has none."""
    for coupling in ("nepce", "passive"):
        out = tmp_path / coupling
        code = main(["run", "teleop_foam", "--algorithm", "jacobi", "--coupling", coupling,
                     "--stop", "0.5", "-o", str(out)])
        text = capsys.readouterr().out
        assert code == 0
        s = json.loads((out / "summary.json").read_text())
        cost = s["coupling_cost"]
        assert set(cost["bonds"]) == set(BONDS)
        for name, b in cost["bonds"].items():
            assert b["correction_energy"] == s["bonds"][name]["correction_energy"]
            assert b["port_energy"] >= 0.0         # the environment's: 0 before contact
        assert cost["bonds"]["hand"]["port_energy"] > 0.0
        total = sum(abs(b["correction_energy"]) for b in cost["bonds"].values())
        assert cost["share"] == pytest.approx(total / cost["port_energy"], rel=1e-12)
        assert cost["exceeded"] == (cost["share"] > cost["limit"]) and cost["limit"] == 0.05
        assert f"coupling {coupling!r}: the correction removed" in text
        assert ("the coupling, not the physics, decided this run" in text) == cost["exceeded"]
        if coupling == "passive":
            assert all(b["correction_energy"] >= 0.0 for b in cost["bonds"].values())
    main(["run", "teleop_foam", "--algorithm", "jacobi", "--stop", "0.1", "-o", str(tmp_path / "p")])
    assert "coupling_cost" not in json.loads((tmp_path / "p" / "summary.json").read_text())


@pytest.mark.slow
def test_heldout_teleoperators_resolved_couplings_track_the_reference(builtin_dir, tmp_path, capsys):
    """Two held-out teleoperators (benchmarks/heldout: the stiff hand with B = 0, the soft hand on a
    Kelvin-Voigt wall) under Jacobi at 1 ms with resolved feed-through: nepce and passive stay
    within 15 % of Gauss-Seidel at 0.1 ms in in-contact transparency and the slave reaches the
    environment; passive's verdict is never active (the stiff hand's is inconclusive: its damper
    acts at a break-away, docs/coupling.md; measured over 3 s: nepce +6.3 % and +6.0 %, passive
    +0.2 % and +0.3 %)."""
    from cosim.teleop.metrics import scenario_metrics
    heldout = Path(__file__).parents[1] / "benchmarks" / "heldout"

    def measure(out):
        s = json.loads((out / "summary.json").read_text())
        with open(out / "results.csv", newline="") as f:
            reach = max(float(r["joint.q2"]) for r in csv.DictReader(f)) - 0.01
        return scenario_metrics(out, s)["force_error_mean"], reach, s

    for case in ("stiff_hand", "wall"):
        ref = tmp_path / f"{case}_ref"
        assert main(["run", str(heldout / f"{case}.json"), "--step", "1e-4", "-o", str(ref)]) == 0
        f_ref = measure(ref)[0]
        for c in ("nepce", "passive"):
            out = tmp_path / f"{case}_{c}"
            assert main(["run", str(heldout / f"{case}.json"), "--algorithm", "jacobi",
                         "--feedthrough", "resolved", "--coupling", c, "-o", str(out)]) == 0
            f, reach, s = measure(out)
            assert abs(f / f_ref - 1.0) <= 0.15 and reach > 1e-3, (case, c, f, f_ref, reach)
            if c == "passive":
                assert [p["verdict"] for p in s["passivity"].values()] != ["active"], s["passivity"]
    capsys.readouterr()
