"""Energy-aware coupling (``experiment.coupling``, docs/coupling.md): plain unchanged, passive
and nepce through ``cosim run``, the books of the correction, refused combinations (exit 2).

Short runs (stop <= 1 s) of the built-in FMUs; the stiff teleoperator is ``tests/data/teleop_stiff.json``.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from cosim.cli import main

STIFF = Path(__file__).parent / "data" / "teleop_stiff.json"
BONDS = ("hand", "master", "slave", "compensator", "environment")


@pytest.fixture()
def builtin_dir(builtin_fmus, monkeypatch) -> Path:
    folder = next(iter(builtin_fmus.values())).parent
    monkeypatch.setenv("COSIM_FMU_DIR", str(folder))
    return folder


def cosim(capsys, *argv) -> tuple[int, str]:
    code = main([str(a) for a in argv])
    return code, capsys.readouterr().err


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


@pytest.mark.parametrize("algorithm, share", [("jacobi", 0.01), ("gauss-seidel", 0.5)])
def test_passive_books_and_damper(builtin_dir, tmp_path, capsys, algorithm, share):
    """The damper's books add up; the positive residual left (what the sides create before the
    one-step-late damper acts) is at most 2 uJ or a small share of the plain coupling's largest
    (measured on teleop_foam, 1 s, Jacobi: hand bond 0.93 uJ against plain's 602 uJ, the rest
    below 1.4 uJ; Gauss-Seidel: hand bond 82 uJ against 577 uJ, master bond 6.8 uJ against
    21 uJ)."""
    runs = {}
    for c in ("plain", "passive"):
        assert cosim(capsys, "run", "teleop_foam", "--algorithm", algorithm, "--stop", "1",
                     "--coupling", c, "-o", tmp_path / c)[0] == 0
        runs[c] = energy(tmp_path / c)
    rows = runs["passive"]
    summary = json.loads((tmp_path / "passive" / "summary.json").read_text())["bonds"]
    for b in BONDS:
        before = [r[f"{b}.residual_before"] - r[f"{b}.correction_energy"] for r in rows]
        assert before == pytest.approx(residuals(rows, b), abs=1e-15)
        assert summary[b]["correction_energy"] == rows[-1][f"{b}.correction_energy"]
        plain_pos = max(residuals(runs["plain"], b))
        pos = max(residuals(rows, b))
        assert pos <= max(2e-6, share * plain_pos), (b, pos, plain_pos)
        assert rows[-1][f"{b}.residual"] <= 1e-9
    assert rows[-1]["hand.correction_energy"] > 1e-4      # the hand bond's residual was dissipated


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


def test_nepce_pays_the_residual_back(builtin_dir, tmp_path, capsys):
    """Summed |residual| at the end over the bonds: plain / nepce >= 20 (Jacobi, 1 ms, stable)."""
    total = {}
    for c in ("plain", "nepce"):
        assert cosim(capsys, "run", "teleop_foam", "--algorithm", "jacobi", "--stop", "1",
                     "--coupling", c, "-o", tmp_path / c)[0] == 0
        last = energy(tmp_path / c)[-1]
        total[c] = sum(abs(last[f"{b}.residual"]) for b in BONDS)
    assert total["plain"] / total["nepce"] >= 20, total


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
                      "-o", tmp_path / "c")
    assert code == 2 and "bonds[3] ('compensator')" in err and "energy output" in err
    bad = _variant(tmp_path, lambda d: d["experiment"].update(coupling="energy"))
    code, err = cosim(capsys, "run", bad, "-o", tmp_path / "d")
    assert code == 2 and "$.experiment.coupling" in err
    code, err = cosim(capsys, "export", _variant(tmp_path, lambda d: d["experiment"].update(
        coupling="passive")), "-o", tmp_path / "osp")
    assert code == 2 and "cannot be exported" in err
