"""``experiment.algorithm: "ecco"`` (docs/coupling.md): variable macro steps from the bonds'
residual energy, rows on the output grid, summary fields, refusals (exit 2).

Short runs (stop <= 0.5 s) of the stiff teleoperator ``tests/data/teleop_stiff.json``, and
1 s of the tapping teleoperator ``tests/data/teleop_tap.json``.
"""

from __future__ import annotations

import csv
import json
import zipfile
from pathlib import Path

import pytest

from cosim.cli import main

STIFF = Path(__file__).parent / "data" / "teleop_stiff.json"


def cosim(capsys, *argv) -> tuple[int, str]:
    code = main([str(a) for a in argv])
    return code, capsys.readouterr().err


def variant(tmp_path, name, change=None, stop=0.5, interval=0.005) -> Path:
    doc = json.loads(STIFF.read_text())
    doc["experiment"]["stop"] = stop
    doc["outputs"]["interval"] = interval
    if change is not None:
        change(doc)
    path = tmp_path / f"{name}.json"
    path.write_text(json.dumps(doc))
    return path


def ecco(**settings):
    def change(doc):
        doc["experiment"]["algorithm"] = "ecco"
        doc["experiment"]["ecco"] = settings
    return change


def column(out: Path, file: str, name: str) -> list[float]:
    with open(out / file, newline="") as f:
        return [float(r[name]) for r in csv.DictReader(f)]


def max_residual(out: Path) -> float:
    with open(out / "energy.csv", newline="") as f:
        return max(abs(float(v)) for r in csv.DictReader(f) for k, v in r.items()
                   if k.endswith(".residual"))


def test_steps_vary_rows_stay_on_the_grid(builtin_dir, tmp_path, capsys):
    """Steps from 10 us up to the 5 ms output interval; every row at t0 + j * 5 ms exactly (the
    same time text as a fixed-step run), the summary's step counts and extremes."""
    fixed = tmp_path / "fixed"
    assert cosim(capsys, "run", variant(tmp_path, "fixed"), "-o", fixed)[0] == 0
    out = tmp_path / "ecco"
    path = variant(tmp_path, "ecco", ecco(rtol=1e-7, atol=1e-7, min_step=1e-5, max_step=0.005))
    assert cosim(capsys, "run", path, "-o", out)[0] == 0
    times = [line.split(",", 1)[0] for line in (out / "results.csv").read_text().splitlines()]
    assert times == [line.split(",", 1)[0] for line in (fixed / "results.csv").read_text().splitlines()]
    assert len(times) == 1 + 1 + 100          # the header, t0 and 100 intervals
    assert column(out, "energy.csv", "time") == column(out, "results.csv", "time")
    s = json.loads((out / "summary.json").read_text())
    e = s["ecco"]
    assert s["algorithm"] == "ecco" and s["status"] == "ok" and s["t_end"] == 0.5
    assert s["steps"] == e["macro_steps"]
    assert 1e-5 <= e["min_step_taken"] < e["max_step_taken"] <= 0.005 + 1e-15
    assert e["macro_steps"] > 100            # smaller steps than the output interval somewhere
    assert e["macro_steps"] != 500           # not the fixed 1 ms grid
    assert (e["rtol"], e["atol"], e["min_step"], e["max_step"]) == (1e-7, 1e-7, 1e-5, 0.005)


def test_tighter_tolerance_less_residual_more_steps(builtin_dir, tmp_path, capsys):
    """The controller trades steps for residual energy: at rtol = atol = 1e-8 the largest
    |residual| (all bonds, J) is below that at 1e-6, with more macro steps."""
    runs = {}
    for tol in (1e-6, 1e-8):
        out = tmp_path / f"t{tol}"
        path = variant(tmp_path, f"t{tol}", ecco(rtol=tol, atol=tol, min_step=1e-5), stop=0.3)
        assert cosim(capsys, "run", path, "-o", out)[0] == 0
        runs[tol] = (max_residual(out), json.loads((out / "summary.json").read_text())["steps"])
    assert runs[1e-8][0] < 0.7 * runs[1e-6][0], runs
    assert runs[1e-8][1] > runs[1e-6][1], runs


def test_fixed_step_limits_give_gauss_seidel_to_the_byte(builtin_dir, tmp_path, capsys):
    """min_step = max_step = experiment.step with the output interval at that step: every step
    lands on the grid, so ecco is Gauss-Seidel's exchange and books, byte for byte."""
    gs = tmp_path / "gs"
    assert cosim(capsys, "run", variant(tmp_path, "gs", stop=0.2, interval=0.001), "-o", gs)[0] == 0
    out = tmp_path / "ecco"
    path = variant(tmp_path, "e", ecco(min_step=0.001, max_step=0.001), stop=0.2, interval=0.001)
    assert cosim(capsys, "run", path, "-o", out)[0] == 0
    for f in ("results.csv", "energy.csv"):
        assert (out / f).read_bytes() == (gs / f).read_bytes()
    assert json.loads((out / "summary.json").read_text())["steps"] == 200


@pytest.mark.parametrize("settings, where, words", [
    ({"min_step": 0.01, "max_step": 0.001}, "$.experiment.ecco.max_step", "must be >= min_step"),
    ({"rtol": 0, "atol": 0}, "$.experiment.ecco.atol", "not both 0"),
    ({"safety": 1.5}, "$.experiment.ecco.safety", ""),
    ({"exchange": "sequential"}, "$.experiment.ecco.exchange", ""),
    ({"rtl": 1e-3}, "$.experiment.ecco", "rtl"),
    ({"min_step": -1}, "$.experiment.ecco.min_step", ""),
])
def test_invalid_settings_exit_2(builtin_dir, tmp_path, capsys, settings, where, words):
    code, err = cosim(capsys, "run", variant(tmp_path, "bad", ecco(**settings)), "-o", tmp_path / "o")
    assert code == 2, err
    assert where in err and words in err and "Traceback" not in err
    assert not (tmp_path / "o" / "results.csv").exists()


def test_refused_combinations_exit_2(builtin_dir, tmp_path, capsys):
    slow = variant(tmp_path, "slow", lambda d: (ecco()(d), d["components"]["joint"].update(step=0.002)))
    code, err = cosim(capsys, "run", slow, "-o", tmp_path / "a")
    assert code == 2 and "components.joint.step" in err and "multi-rate" in err
    code, err = cosim(capsys, "run", variant(tmp_path, "c", ecco()), "--coupling", "nepce",
                      "-o", tmp_path / "b")
    assert code == 2 and "plain coupling only" in err
    assert "Traceback" not in err


def _fixed_step_copy(src: Path, dst: Path) -> Path:
    """``src`` with ``canHandleVariableCommunicationStepSize="false"`` in its modelDescription."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                text = data.decode()
                assert 'canHandleVariableCommunicationStepSize="true"' in text
                data = text.replace('canHandleVariableCommunicationStepSize="true"',
                                    'canHandleVariableCommunicationStepSize="false"').encode()
            zout.writestr(item, data)
    return dst


def test_fmu_without_variable_steps_is_refused(builtin_fmus, builtin_dir, tmp_path, capsys):
    """Every built-in FMU declares variable steps; one that does not is refused by ecco (exit 2,
    naming the component and the attribute) and still runs under gauss-seidel."""
    for name, fmu in builtin_fmus.items():
        with zipfile.ZipFile(fmu) as z:
            assert 'canHandleVariableCommunicationStepSize="true"' in z.read(
                "modelDescription.xml").decode(), name
    fixed = _fixed_step_copy(builtin_fmus["Environment"], tmp_path / "FixedFoam.fmu")

    def use(doc):
        doc["components"]["foam"]["fmu"] = str(fixed)
    path = variant(tmp_path, "fixedfoam", use, stop=0.05)
    code, err = cosim(capsys, "run", path, "--algorithm", "ecco", "-o", tmp_path / "a")
    assert code == 2 and "components.foam" in err
    assert 'canHandleVariableCommunicationStepSize="false"' in err and "Traceback" not in err
    assert cosim(capsys, "run", path, "-o", tmp_path / "b")[0] == 0


def test_real_time_paces_variable_macro_steps(builtin_dir, tmp_path, capsys):
    """``--real-time`` with ecco: every macro step waits for ``w0 + (t - t0)``, so the stepping
    takes at least the simulated 0.1 s of wall time, and the lateness is reported per macro step."""
    out = tmp_path / "rt"
    path = variant(tmp_path, "rt", ecco(rtol=1e-6, atol=1e-6), stop=0.1)
    assert cosim(capsys, "run", path, "-o", out, "--real-time")[0] == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["real_time"]["steps"] == s["ecco"]["macro_steps"] == s["steps"]
    assert s["wall_time"] >= 0.1


TAP = Path(__file__).parent / "data" / "teleop_tap.json"


def test_taps_pay_off_half_the_steps_for_the_residual_of_fixed_quarter_ms(builtin_dir, tmp_path, capsys):
    """Where the residual is made in bursts (``tests/data/teleop_tap.json``: one 0.1 s tap into
    the foam, then the hand dwells; 1 s, output interval 1 ms), ecco at rtol = atol = 1e-4
    reaches a largest |residual| (all bonds, J) no larger than fixed-step Gauss-Seidel at
    0.25 ms with at most half its macro steps (docs/coupling.md; measured here: 1677 of 4000
    steps, 0.73 of the residual). Fixed 0.5 ms, with more steps than ecco, has about twice the
    residual: the saving is where ecco puts its steps, not how many it takes."""
    runs = {}
    for name, change, step in (("fixed", None, 2.5e-4), ("half", None, 5e-4),
                               ("ecco", ecco(rtol=1e-4, atol=1e-4, min_step=1e-5, max_step=0.01), None)):
        doc = json.loads(TAP.read_text())
        doc["experiment"]["stop"] = 1.0
        if change is not None:
            change(doc)
        path = tmp_path / f"{name}.json"
        path.write_text(json.dumps(doc))
        out = tmp_path / name
        extra = ["--step", step] if step else []
        assert cosim(capsys, "run", path, "-o", out, *extra)[0] == 0
        runs[name] = (max_residual(out), json.loads((out / "summary.json").read_text())["steps"])
    assert runs["fixed"][1] == 4000 and runs["half"][1] == 2000
    assert runs["ecco"][0] <= runs["fixed"][0], runs
    assert runs["ecco"][1] <= 0.5 * runs["fixed"][1], runs
    assert runs["half"][1] > runs["ecco"][1] and runs["half"][0] > 1.5 * runs["ecco"][0], runs


def test_a_step_without_residual_keeps_the_step():
    """``eps = 0`` (no residual made: at rest, a contact bond out of contact) keeps the step
    (libcosim's rule; growing it instead lets the Jacobi exchange of the stiff case diverge,
    docs/coupling.md); so does the first step with a residual after it (no previous error for
    the P term); then the PI law ``h safety eps^-(0.35) eps_prev^0.2`` (module docstring)."""
    from cosim.engine.algorithm.ecco import EccoSettings, StepController
    c = StepController(EccoSettings(min_step=1e-5, max_step=4e-3), 1e-3)
    assert [c.update(c.h, 0.0) for _ in range(3)] == [1e-3] * 3
    assert c.update(1e-3, 2.0) == 1e-3
    h = c.update(1e-3, 2.0)
    assert h == pytest.approx(1e-3 * 0.8 * 2.0 ** -0.35 * 2.0 ** 0.2, rel=1e-15)
    assert c.update(h, 0.0) == h


def test_a_step_that_never_changed_says_why(builtin_dir, tmp_path, capsys):
    """With the output interval at the first step and every error within the default tolerances,
    the step cannot change: summary.json's ecco.note and stderr say so and name the limit; a run
    whose step varied has no note."""
    out = tmp_path / "same"
    code, err = cosim(capsys, "run", variant(tmp_path, "same", ecco(), stop=0.1, interval=0.001),
                      "-o", out)
    e = json.loads((out / "summary.json").read_text())["ecco"]
    assert code == 0 and e["min_step_taken"] == pytest.approx(e["max_step_taken"], rel=1e-9)
    assert "never changed" in e["note"] and "output interval" in e["note"] and e["note"] in err
    assert 0.0 < e["error_max"] <= 1.0
    out = tmp_path / "varied"
    path = variant(tmp_path, "varied", ecco(rtol=1e-7, atol=1e-7, min_step=1e-5), stop=0.1)
    code, err = cosim(capsys, "run", path, "-o", out)
    e = json.loads((out / "summary.json").read_text())["ecco"]
    assert code == 0 and "note" not in e and "never changed" not in err
