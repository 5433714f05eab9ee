"""Time options of ``cosim run`` / ``cosim check`` (cosim-cli's ``-b``, ``-d``, ``--interval``,
``--step``, ``--real-time``) and the one ``Overrides`` value behind them and the Python API."""

from __future__ import annotations

import csv
import dataclasses
import json
from pathlib import Path

import pytest

import cosim
from cosim.cli.main import main
from cosim.engine.pacing import SPIN, Pacer


def cli(capsys, *argv) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def checked(capsys, folder: Path, name: str, *argv) -> Path:
    """``cosim check NAME ARGV -o FOLDER`` (the files of a run, without plots): its run folder."""
    code, _, err = cli(capsys, "check", name, *argv, "-o", folder, "--no-progress")
    assert code in (0, 4), err
    return folder / name


def times(folder: Path) -> list[float]:
    with open(folder / "results.csv", newline="") as f:
        return [float(r[0]) for r in list(csv.reader(f))[1:]]


# --------------------------------------------------------------------------- Overrides
def test_overrides_is_one_frozen_value_the_keywords_build(builtin_dir):
    ov = cosim.Overrides(stop=0.02, step=0.0005, sets=("joint.k_t=2e4",))
    with pytest.raises(dataclasses.FrozenInstanceError):
        ov.stop = 1.0                                       # type: ignore[misc]
    by_value = cosim.load_system("teleop_foam", ov)
    by_keywords = cosim.load_system("teleop_foam", stop=0.02, step=0.0005, set={"joint.k_t": 2e4})
    assert by_value == by_keywords
    assert by_value.experiment.stop == 0.02 and by_value.components["joint"].parameters["k_t"] == 2e4
    a = cosim.run("teleop_foam", ov)
    b = cosim.run("teleop_foam", stop=0.02, step=0.0005, set=["joint.k_t=2e4"])
    assert a.results.tobytes() == b.results.tobytes() and len(a.results) == 21   # 1 ms rows kept
    with pytest.raises(TypeError, match="unknown override stpo"):
        cosim.run("teleop_foam", stpo=1.0)
    with pytest.raises(TypeError, match="a System is run as loaded; give stop"):
        cosim.run(by_value, stop=0.01)


def test_api_begin_duration_interval(builtin_dir):
    r = cosim.run("teleop_foam", begin=1.0, duration=0.02, interval=0.005)
    assert [float(t) for t in r.results["time"]] == [1.0, 1.005, 1.01, 1.015, 1.02]
    assert r.run_result.steps == 20 and r.summary["t_end"] == pytest.approx(1.02)


# --------------------------------------------------------------------------- -b, -d
@pytest.mark.slow
def test_duration_equals_stop_and_begin_moves_t0(builtin_dir, tmp_path, capsys):
    s = checked(capsys, tmp_path / "s", "teleop_foam", "--stop", "0.03")
    d = checked(capsys, tmp_path / "d", "teleop_foam", "-d", "0.03")
    assert (s / "results.csv").read_bytes() == (d / "results.csv").read_bytes()
    assert (s / "energy.csv").read_bytes() == (d / "energy.csv").read_bytes()
    b = checked(capsys, tmp_path / "b", "teleop_foam", "-b", "2", "--duration", "0.03", "--stop", "2.03")
    t = times(b)
    assert t[0] == 2.0 and t[-1] == 2.03 and len(t) == 31
    summary = json.loads((b / "summary.json").read_text())
    assert summary["steps"] == 30 and summary["t_end"] == pytest.approx(2.03)


@pytest.mark.parametrize("argv, fragments", [
    (["--stop", "0.5", "-d", "0.3"], ["--duration: --duration 0.3 s from the start 0 s",
                                      "ends at 0.3 s, but --stop says 0.5 s", "not both"]),
    (["-b", "1", "--stop", "0.5"], ["--stop: stop = 0.5 s (--stop) must be greater than start = 1 s (--begin)"]),
    (["-d", "0"], ["--duration: the duration must be > 0 s and finite, got 0.0"]),
    (["--stop", "0.2005"], ["--stop: the run from 0 s to 0.2005 s",
                            "not a whole number of base steps of 0.001 s", "end at 0.2 or 0.201 s"]),
    (["--interval", "0.0015", "--stop", "0.1"],
     ["--interval: --interval 0.0015 s is not an integer multiple of the base step 0.001 s",
      "use 0.001 or 0.002"]),
    (["--interval", "-1", "--stop", "0.1"], ["--interval: the interval must be > 0 s"]),
])
def test_time_option_mistakes_are_exit_2_naming_the_option(builtin_dir, tmp_path, capsys, argv,
                                                           fragments):
    for command in ("run", "check"):
        extra = ["-o", tmp_path / command] if command == "run" else []
        code, out, err = cli(capsys, command, "teleop_foam", *argv, *extra, "--no-progress")
        assert code == 2, (command, err)
        assert "command line: " in err and "Traceback" not in err
        assert "site-packages" not in err and "topologies" not in err
        for fragment in fragments:
            assert fragment in err, (command, err)
    assert not (tmp_path / "run").exists()


# --------------------------------------------------------------------------- --step, --interval
@pytest.mark.parametrize("name, step, interval", [
    ("teleop_foam", "0.002", 0.002),        # 1 ms interval / 1 ms step: the ratio 1 is kept
    ("teleop_foam", "0.0005", 0.001),       # 1 ms is a multiple of 0.5 ms: kept
    ("figure5", "0.004", 0.004),            # base step 2 ms (joint 0.5 ms x 4): 1 ms x 4
    ("figure5", "0.002", 0.001),            # base step 1 ms: kept
])
def test_step_keeps_every_shipped_topology_runnable(builtin_dir, tmp_path, capsys, name, step,
                                                    interval):
    t = times(checked(capsys, tmp_path, name, "--step", step, "--stop", "0.04"))
    assert t == [round(k * interval, 12) for k in range(len(t))] and t[-1] == 0.04


@pytest.mark.slow
def test_interval_sets_the_rows_of_results_only(builtin_dir, tmp_path, capsys):
    a = checked(capsys, tmp_path / "a", "figure5", "-b", "0.5", "-d", "0.05")
    b = checked(capsys, tmp_path / "b", "figure5", "-b", "0.5", "-d", "0.05", "--interval", "0.01")
    every = list(csv.reader(open(a / "results.csv")))
    sparse = list(csv.reader(open(b / "results.csv")))
    assert [r[0] for r in sparse[1:]] == ["0.5", "0.51", "0.52", "0.53", "0.54", "0.55"]
    assert sparse == [every[0]] + [r for r in every[1:] if r[0] in {row[0] for row in sparse[1:]}]
    first = json.loads((a / "summary.json").read_text())["passivity"]["figure5"]
    second = json.loads((b / "summary.json").read_text())["passivity"]["figure5"]
    assert first["min_margin"] == second["min_margin"]      # the books run every base step


# --------------------------------------------------------------------------- --real-time
@pytest.mark.slow
def test_real_time_paces_the_run_and_reports_its_lateness(builtin_dir, tmp_path, capsys):
    free_dir = checked(capsys, tmp_path / "free", "teleop_foam", "--stop", "0.1")
    code, out, _ = cli(capsys, "run", "teleop_foam", "--stop", "0.1", "--real-time", "-o",
                       tmp_path / "paced", "--no-progress")
    assert code == 0 and "real time: " in out
    for name in ("results.csv", "energy.csv"):
        assert (free_dir / name).read_bytes() == (tmp_path / "paced" / name).read_bytes()
    free = json.loads((free_dir / "summary.json").read_text())
    paced = json.loads((tmp_path / "paced" / "summary.json").read_text())
    assert "real_time" not in free
    rt = paced["real_time"]
    assert rt["steps"] == paced["steps"] == 100 and rt["step"] == 0.001
    assert paced["wall_time"] >= 0.1                   # the last deadline is w0 + 0.1 s
    assert 0 <= rt["late_steps"] <= 100
    assert 0 <= rt["lateness_median"] <= rt["lateness_p99"] <= rt["lateness_max"]


class FakeClock:
    """A wall clock that advances by the work each step takes, by sleeping, and by 1 us per
    reading (the cost of polling it)."""

    def __init__(self, work):
        self.now, self.work, self.slept = 0.0, list(work), []

    def clock(self):
        self.now += 1e-6
        return self.now

    def sleep(self, s):
        self.slept.append(s)
        self.now += s

    def step(self):
        self.now += self.work.pop(0)


def test_pacer_waits_for_each_deadline_and_books_late_steps():
    # steps of 1 ms; the third takes 2.5 ms: it is 1.5 ms late, the fourth catches up
    fake = FakeClock([0.0003, 0.0004, 0.0025, 0.0001, 0.0002])
    p = Pacer(0.001, clock=fake.clock, sleep=fake.sleep)
    p.begin()
    for n in range(1, 6):
        fake.step()
        p(n, n * 0.001)
    lateness = list(p.lateness)
    assert lateness[2] == pytest.approx(0.0015, abs=1e-5)
    assert lateness[3] == pytest.approx(0.0006, abs=1e-5)
    assert all(0 <= x <= 1e-6 for i, x in enumerate(lateness) if i not in (2, 3))
    assert fake.now == pytest.approx(0.005, abs=2e-6)   # released at the last deadline
    # slept when early by more than SPIN (steps 1, 2); step 5, 0.2 ms early, only polls
    assert fake.slept == [pytest.approx(0.001 - 0.0003 - 2e-6 - SPIN, abs=3e-6),
                          pytest.approx(0.001 - 0.0004 - 2e-6 - SPIN, abs=3e-6)]
    s = p.summary()
    assert (s["steps"], s["late_steps"]) == (5, 2)
    assert s["lateness_max"] == pytest.approx(0.0015, abs=1e-5) == s["lateness_p99"]
    assert s["lateness_median"] <= 1e-6


# --------------------------------------------------------------------------- SSP and OSP inputs
DATA = Path(__file__).resolve().parent / "data"
SSP_FMUS = {"Operator", "TeleopController", "FrictionCompensator", "SignalSum", "TendonJoint",
            "Environment"}


def _ssp_without_stop(tmp: Path, fmus: dict) -> Path:
    """The foreign SSP of the import tests with its DefaultExperiment's stopTime removed."""
    import shutil
    dest = tmp / "ssp"
    shutil.copytree(DATA / "foreign_ssp", dest)
    for name in SSP_FMUS:
        shutil.copy(fmus[name], dest / "resources" / f"{name}.fmu")
    ssd = dest / "SystemStructure.ssd"
    text = ssd.read_text()
    assert ' stopTime="0.3"' in text
    ssd.write_text(text.replace(' stopTime="0.3"', "", 1))
    return dest


def test_an_ssp_without_stop_time_takes_duration_or_stop(builtin_fmus, builtin_dir, tmp_path, capsys):
    folder = _ssp_without_stop(tmp_path, builtin_fmus)
    code, _, err = cli(capsys, "check", folder)
    assert code == 2 and "no stop time in the SSP (pass --stop T or --duration T (s))" in err
    d = cosim.load_system(folder, cosim.Overrides(begin=0.1, duration=0.02))
    assert (d.experiment.start, d.experiment.stop) == (0.1, pytest.approx(0.12))
    s = cosim.load_system(folder, stop=0.12, begin=0.1).experiment
    assert (s.start, s.stop, s.step) == (0.1, 0.12, d.experiment.step)   # 0.1 + 0.02 != 0.12 in binary
    code, _, err = cli(capsys, "check", folder, "-b", "0.1", "-d", "0.02", "--stop", "0.2")
    assert code == 2 and "--duration" in err and "but --stop says 0.2 s" in err
    checked(capsys, tmp_path / "out", str(folder), "-b", "0.1", "-d", "0.02", "--interval", "0.005")
    assert times(tmp_path / "out" / d.name) == [0.1, 0.105, 0.11, 0.115, 0.12]
