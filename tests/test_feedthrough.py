"""``experiment.feedthrough`` (``--feedthrough``): direct feed-through outputs held as the step
left them (default) or resolved from the new inputs at every communication point
(:mod:`cosim.engine.algorithm.feedthrough`, docs/coupling.md).

Short runs of the built-in FMUs; the stiff teleoperator is ``tests/data/teleop_stiff.json``.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from cosim.teleop.metrics import scenario_metrics
from helpers import cosim

STIFF = Path(__file__).parent / "data" / "teleop_stiff.json"


def rows(path: Path) -> list[dict[str, float]]:
    with open(path, newline="") as f:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]


def transparency(out: Path) -> float:
    """Mean in-contact ``|f_u - f_e|`` (N) of a run folder."""
    return scenario_metrics(out, json.loads((out / "summary.json").read_text()))["force_error_mean"]


@pytest.mark.slow
def test_resolved_jacobi_exchanges_what_gauss_seidel_does_on_figure5(builtin_dir, tmp_path, capsys):
    """Figure 5's feed-through components (hand, controller, compensator, foam) are algebraic
    in the states of the master and the joint, which have no feed-through. Under Gauss-Seidel
    the state-like components step first and the others publish outputs of their new states;
    under Jacobi with resolved feed-through every feed-through output at ``t_n`` is recomputed
    from the states at ``t_n``. So both give the master and the joint the same inputs at every
    step, and every exchanged signal is the same to the bit; only the feed-through components'
    own energy integrals differ (Jacobi steps them on the inputs of ``t_n``, Gauss-Seidel on
    those of ``t_{n+1}``). Held Jacobi has one more step of delay on each feed-through path."""
    runs = {"gs": ["--algorithm", "gauss-seidel"],
            "resolved": ["--algorithm", "jacobi", "--feedthrough", "resolved"],
            "held": ["--algorithm", "jacobi"]}
    for name, extra in runs.items():
        assert cosim(capsys, "run", "teleop_foam", "--stop", "0.5", "-o", tmp_path / name,
                     *extra)[0] == 0
    gs, resolved = tmp_path / "gs", tmp_path / "resolved"
    assert (gs / "results.csv").read_bytes() == (resolved / "results.csv").read_bytes()
    assert (gs / "results.csv").read_bytes() != (tmp_path / "held" / "results.csv").read_bytes()
    e_gs, e_res = rows(gs / "energy.csv"), rows(resolved / "energy.csv")
    bus = [k for k in e_gs[0] if k.endswith(".energy") or k.endswith(".E") or k.endswith(".margin")]
    assert bus and all(a[k] == b[k] for a, b in zip(e_gs, e_res) for k in bus)
    assert any(a["hand.effort_energy"] != b["hand.effort_energy"] for a, b in zip(e_gs, e_res))
    summary = json.loads((resolved / "summary.json").read_text())
    assert summary["feedthrough"] == "resolved"
    assert json.loads((gs / "summary.json").read_text())["feedthrough"] == "held"


def test_a_slower_component_is_resolved_when_its_step_ends(builtin_dir, tmp_path, capsys):
    """The controller (eq. 2, ``B = 0``: ``f_m = -K (x_m - x_s)``) at a 2 ms step under a 1 ms base
    step, Jacobi: resolved, at every communication point where its step ends its output is eq. 2
    of the recorded positions at that instant; held, it is eq. 2 of those one controller step
    earlier; in between it holds its value either way."""
    doc = json.loads((Path(__file__).parents[1] / "orchestration" / "cosim" / "teleop" / "topologies"
                      / "teleop_foam.json").read_text())
    doc["components"]["controller"]["step"] = 0.002
    doc["components"]["controller"].setdefault("parameters", {})["B"] = 0.0
    topo = tmp_path / "multirate.json"
    topo.write_text(json.dumps(doc))
    K = 10000.0
    for mode in ("resolved", "held"):
        assert cosim(capsys, "run", topo, "--algorithm", "jacobi", "--feedthrough", mode,
                     "--stop", "0.3", "-o", tmp_path / mode)[0] == 0
    res, held = rows(tmp_path / "resolved" / "results.csv"), rows(tmp_path / "held" / "results.csv")
    ends = [i for i in range(2, len(res), 2)]

    def law(r):
        return -K * (r["master.x"] - r["joint.q1"])

    moving = [i for i in ends if abs(law(res[i])) > 1e-3]
    assert len(moving) > 50
    for i in ends:
        assert res[i]["controller.f_m"] == pytest.approx(law(res[i]), rel=1e-12, abs=1e-12)
        assert res[i + 1 if i + 1 < len(res) else i]["controller.f_m"] == res[i]["controller.f_m"]
    assert max(abs(held[i]["controller.f_m"] - law(held[i])) for i in moving) > 1e-3
    assert all(held[i]["controller.f_m"] == pytest.approx(law(held[i - 2]), rel=1e-12, abs=1e-12)
               for i in ends)


@pytest.mark.slow
def test_stiff_case_resolved_jacobi_is_within_15_percent_of_the_reference(builtin_dir, tmp_path,
                                                                           capsys):
    """The stiff teleoperator under Jacobi at 1 ms: held, plain diverges; resolved, ``nepce`` and
    ``passive`` run and their in-contact transparency error is within 15 % of Gauss-Seidel at
    0.1 ms (measured over 2 s, contact from 0.71 s: ``passive`` within 1 %, ``nepce`` +10.8 %;
    docs/coupling.md); ``passive`` keeps every residual <= 0."""
    assert cosim(capsys, "run", STIFF, "--step", "1e-4", "--stop", "2", "-o", tmp_path / "ref")[0] == 0
    ref = transparency(tmp_path / "ref")
    assert cosim(capsys, "run", STIFF, "--algorithm", "jacobi", "--stop", "2",
                 "-o", tmp_path / "held")[0] == 3
    for c in ("nepce", "passive"):
        out = tmp_path / c
        assert cosim(capsys, "run", STIFF, "--algorithm", "jacobi", "--feedthrough", "resolved",
                     "--coupling", c, "--stop", "2", "-o", out)[0] == 0
        assert abs(transparency(out) / ref - 1.0) <= 0.15, c
    worst = max(v for r in rows(tmp_path / "passive" / "energy.csv") for k, v in r.items()
                if k.endswith(".residual"))
    assert worst <= 0.0


@pytest.mark.slow
def test_unknown_feedthrough_and_export_are_refused(builtin_dir, tmp_path, capsys):
    code, err = cosim(capsys, "run", "teleop_foam", "--feedthrough", "resolve", "-o", tmp_path / "a")
    assert code == 2 and "--feedthrough" in err and "did you mean resolved" in err
    doc = json.loads((Path(__file__).parents[1] / "orchestration" / "cosim" / "teleop" / "topologies"
                      / "teleop_foam.json").read_text())
    doc["experiment"]["feedthrough"] = "resolvd"
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    code, err = cosim(capsys, "run", bad, "-o", tmp_path / "b")
    assert code == 2 and "$.experiment.feedthrough" in err and "bad.json" in err
    doc["experiment"]["feedthrough"] = "resolved"
    bad.write_text(json.dumps(doc))
    code, err = cosim(capsys, "export", bad, "-o", tmp_path / "x.fmu")
    assert code == 2 and "feedthrough" in err and "'held'" in err


def test_nepce_with_resolved_feedthrough_cuts_the_largest_residual(builtin_dir, tmp_path, capsys):
    """teleop_foam under Jacobi at 1 ms, 1 s, resolved: the sum over the bonds of
    ``max_t |residual|`` falls at least 20x from ``plain`` to ``nepce`` (measured 120x; with the
    outputs held it does not fall: 0.9x over 4 s, docs/coupling.md)."""
    sums = {}
    for c in ("plain", "nepce"):
        out = tmp_path / c
        assert cosim(capsys, "run", "teleop_foam", "--algorithm", "jacobi", "--feedthrough",
                     "resolved", "--coupling", c, "--stop", "1", "-o", out)[0] == 0
        e = rows(out / "energy.csv")
        sums[c] = sum(max(abs(r[k]) for r in e) for k in e[0] if k.endswith(".residual"))
    assert sums["plain"] >= 20.0 * sums["nepce"] > 0.0


def test_extrapolated_holds_are_refused_with_resolved_feedthrough(builtin_dir, tmp_path, capsys):
    for c in ("passive-foh", "nepce-foh"):
        code, err = cosim(capsys, "run", "teleop_foam", "--algorithm", "jacobi", "--feedthrough",
                          "resolved", "--coupling", c, "-o", tmp_path / c)
        assert code == 2 and "resolved" in err and repr(c.split("-")[0]) in err
