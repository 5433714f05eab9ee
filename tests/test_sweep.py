"""``cosim sweep``: grids, rows equal to single runs, resume, failures, Dask, scenario metrics.

Simulations use the session's built-in FMUs (``builtin_fmus``). The Theorem I
grid runs the shipped ``theorem1_broken`` network (Fig. 5 pressing a stiff
wall) for its full 4 s, since its active minimum is near t = 3.6 s; the
failure tests run ``teleop_foam`` for 0.3 s.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from cosim.engine import sweep
from cosim.cli import main
from cosim.engine.execution import RunOptions, simulate
from cosim.teleop.metrics import scenario_metrics
from cosim.engine.sweep import SweepSpec, grid_points, parse_grid, point_id, read_sweep, run_sweep
from cosim.engine.structure.topology import TopologyError, load_topology
from cosim.engine import execution
from cosim.cli.sweep import DEFAULT_METRICS


def _direct(topology: str, point: dict, tmp: Path, stop=None, sets=()):
    """The same point as one plain ``simulate`` call (``cosim run``), fresh FMU extraction."""
    texts = [f"{name}={float(value)!r}" for name, value in point.items()]   # exact float text for --set
    system = load_topology(topology, stop=stop, sets=[*sets, *texts])
    return simulate(system, RunOptions(out_dir=tmp / f"direct_{point_id(point)}"))


# --------------------------------------------------------------------------- grid
def test_parse_grid_values_ranges_and_cartesian_order():
    grid = parse_grid(["a.x=1,2.5,kelvin_voigt", "b.y=0:1:3"])
    assert grid == (("a.x", (1, 2.5, "kelvin_voigt")), ("b.y", (0.0, 0.5, 1.0)))
    assert [type(v) for v in grid[0][1]] == [int, float, str]
    points = grid_points(grid)
    assert len(points) == 9
    assert [(p["a.x"], p["b.y"]) for p in points[:4]] == [(1, 0.0), (1, 0.5), (1, 1.0), (2.5, 0.0)]
    assert points[-1] == {"a.x": "kelvin_voigt", "b.y": 1.0}
    # single-point range keeps START; endpoints of a range are exact
    assert parse_grid(["a.x=2e-5:8e-4:1"]) == (("a.x", (2e-5,)),)
    assert parse_grid(["a.x=2e-5:8e-4:5"])[0][1][-1] == 8e-4


def test_point_id_is_a_stable_key_of_the_values():
    a = point_id({"c.k": 1000, "c.d": 2e-5})
    assert a == point_id({"c.d": 2e-5, "c.k": 1000.0}) == point_id({"c.k": 1e3, "c.d": 0.00002})
    assert len(a) == 12 and int(a, 16) >= 0
    assert a != point_id({"c.k": 1000, "c.d": float(np.nextafter(2e-5, 1.0))})   # one ulp apart
    assert point_id({"m.model": "free"}) != point_id({"m.model": "kelvin_voigt"})


@pytest.mark.parametrize("text, fragment", [
    ("compensator.k_c1", "no values"),
    ("compensator.k_c1=", "no values"),
    ("k_c1=1,2", "not of the form 'component.variable'"),
    ("compensator.k_c1=1,,2", "empty value"),
    ("compensator.k_c1=1,1.0", "listed twice"),
    ("compensator.k_c1=1:2", "not a range START:STOP:N"),
    ("compensator.k_c1=1:2:0", "not a range START:STOP:N"),
    ("compensator.k_c1=a:2:3", "not a range START:STOP:N"),
])
def test_malformed_grid_text_exits_2_naming_it(text, fragment, capsys):
    with pytest.raises(TopologyError) as exc:
        parse_grid([text])
    assert fragment in str(exc.value) and f"--grid {text}" in str(exc.value)
    assert main(["sweep", "teleop_foam", "--grid", text, "--workers", "0"]) == 2
    err = capsys.readouterr().err
    assert f"--grid {text}" in err and fragment in err


def test_same_parameter_on_two_axes_is_bad_input():
    with pytest.raises(TopologyError, match="compensator.k_c1 has two grid axes"):
        parse_grid(["compensator.k_c1=1,2", "compensator.k_c1=3"])


@pytest.mark.parametrize("grid, message, hint", [
    ("joint.kt=1e4,2e4", "unknown parameter joint.kt", "did you mean joint.k_t?"),
    ("jiont.k_t=1e4", "unknown component 'jiont'", "did you mean joint?"),
    ("joint.q2=0.1", "joint.q2 is not a settable parameter", None),
])
def test_grid_name_that_is_not_a_parameter_exits_2_with_did_you_mean(builtin_dir, tmp_path, capsys,
                                                                    grid, message, hint):
    out = tmp_path / "sw"
    assert main(["sweep", "teleop_foam", "--grid", grid, "--workers", "0", "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert message in err and (hint is None or hint in err)
    assert not (out / "sweep.csv").exists()


def test_unknown_topology_and_bad_set_exit_2(builtin_dir, tmp_path, capsys):
    assert main(["sweep", "teleop_fom", "--grid", "joint.k_t=1e4", "-o", str(tmp_path)]) == 2
    assert "did you mean teleop_foam or teleop_foam_nocomp?" in capsys.readouterr().err
    assert main(["sweep", "teleop_foam", "--grid", "joint.k_t=1e4", "--set", "joint.kt=1",
                 "--workers", "0", "-o", str(tmp_path)]) == 2
    assert "did you mean joint.k_t?" in capsys.readouterr().err


# --------------------------------------------------------------------------- sweeps
THEOREM_GRID = (("compensator.k_c2", (40000.0, 1000.0)), ("compensator.delta_c2", (2e-5, 8e-4)))


@pytest.mark.slow
def test_theorem1_grid_on_a_two_worker_dask_cluster_equals_single_runs(builtin_dir, tmp_path, monkeypatch,
                                                              capsys):
    """Fig. 5 network at a stiff wall: f_CC2 = k_c2 delta_c2 / 2 and Delta_comp = delta_c2.

    (40000, 0.02 mm): f_CC2 = 0.4 N <= f_cb2 = 0.45 N but Delta_comp < tendon lag: active.
    (40000, 0.8 mm): f_CC2 = 16 N > f_cb2 (condition 1 broken): active.
    (1000, 0.8 mm): eq. 28's element, both conditions hold: passive.
    (1000, 0.02 mm): f_CC2 = 0.01 N, Delta_comp < lag: passive (Theorem I is only sufficient).
    """
    out = tmp_path / "sw"
    from dask.distributed import Client, LocalCluster   # a cluster of its own, reached by --scheduler
    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                           host="127.0.0.1")
    client = Client(cluster)
    try:
        assert len(client.scheduler_info()["workers"]) == 2
        result = run_sweep(SweepSpec("theorem1_broken", THEOREM_GRID, out, metrics=DEFAULT_METRICS,
                                     scheduler=cluster.scheduler_address))
    finally:
        client.close()
        cluster.close()
    assert (result.n_run, result.n_skipped, result.n_failed) == (4, 0, 0)
    rows = result.rows
    assert [(r["compensator.k_c2"], r["compensator.delta_c2"]) for r in rows] == [
        (40000.0, 2e-5), (40000.0, 8e-4), (1000.0, 2e-5), (1000.0, 8e-4)]
    assert [r["passivity.figure5.passed"] for r in rows] == [False, False, True, True]
    assert rows[0]["passivity.figure5.min_margin"] < -1e-4          # about -2.7e-4 J
    for r in rows:
        point = {k: r[k] for k, _ in THEOREM_GRID}
        ref = _direct("theorem1_broken", point, tmp_path)
        assert r["id"] == point_id(point) and r["status"] == "ok" and r["t_end"] == 4.0
        p = ref.passivity["figure5"]
        assert abs(r["passivity.figure5.min_margin"] - p["min_margin"]) <= 1e-12   # J
        assert r["passivity.figure5.passed"] == p["passed"]
        for name, b in ref.bonds.items():   # relative: the f_CC2 = 16 N point diverges
            assert math.isclose(r[f"bond.{name}.residual"], b["residual"], rel_tol=1e-12, abs_tol=1e-15)
    # the file holds the same rows (floats round-trip exactly) in a stable column order
    stored = {r["id"]: r for r in read_sweep(result.path)}
    assert [stored[r["id"]] == {k: r.get(k) for k in stored[r["id"]]} for r in rows] == [True] * 4
    header = next(csv.reader(open(result.path)))
    assert header[:4] == ["id", "compensator.k_c2", "compensator.delta_c2", "status"]
    assert header.index("passivity.figure5.min_margin") < header.index("bond.slave.residual")
    assert not (out / "points").exists()     # run folders removed (keep_runs=False)

    # resume: same command, nothing is simulated, the file is byte for byte unchanged
    before = result.path.read_bytes()
    monkeypatch.setattr(execution, "simulate", lambda *a, **k: pytest.fail("a done point was run again"))
    again = run_sweep(SweepSpec("theorem1_broken", THEOREM_GRID, out, metrics=DEFAULT_METRICS, workers=0))
    assert (again.n_run, again.n_skipped, again.n_failed) == (0, 4, 0)
    assert again.rows == [stored[r["id"]] for r in rows]
    argv = ["sweep", "theorem1_broken", "--grid", "compensator.k_c2=40000,1000",
            "--grid", "compensator.delta_c2=2e-5,8e-4", "--workers", "0", "-o", str(out)]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "4 points: 0 run, 4 skipped, 0 failed" in text
    assert [ln.split() for ln in text.splitlines() if ln.startswith("figure5")] == [["figure5", "2", "2", "0", "0"]]
    assert result.path.read_bytes() == before
    # other shared settings into the same folder: refused
    assert main(argv + ["--stop", "1.0"]) == 2
    assert "other shared settings: stop None (now 1.0)" in capsys.readouterr().err


def test_failed_point_is_recorded_and_retried_on_rerun(builtin_dir, tmp_path, capsys):
    """joint.m1 = -1 kg: the TendonJoint FMU refuses it (fmi2Error at fmi2ExitInitializationMode);
    joint.m1 = heavy: not a number, the loader rejects it (bad_input, never simulated)."""
    out = tmp_path / "sw"
    argv = ["sweep", "teleop_foam", "--stop", "0.3", "--grid", "joint.m1=-1,0.1,heavy",
            "--workers", "0", "-o", str(out)]
    assert main(argv) == 3
    err = capsys.readouterr().err
    rows = {r["joint.m1"]: r for r in read_sweep(out / "sweep.csv")}
    assert list(rows) == [-1, 0.1, "heavy"]
    bad = rows[-1]
    assert bad["status"] == "failed"
    assert (bad["error_component"], bad["error_function"]) == ("joint", "fmi2ExitInitializationMode")
    assert "component 'joint'" in bad["error"] and "fmi2Error" in bad["error"]
    assert f"point {bad['id']} failed" in err
    text = rows["heavy"]
    assert text["status"] == "bad_input" and text["t_end"] is None
    assert "parameter joint.m1 must be a finite number (Real), got 'heavy'" in text["error"]
    good = rows[0.1]
    assert good["status"] == "ok" and good["t_end"] == 0.3
    # the point after the failed one ran in the same process: still equal to a fresh run
    ref = _direct("teleop_foam", {"joint.m1": 0.1}, tmp_path, stop=0.3)
    assert abs(good["passivity.figure5.min_margin"] - ref.passivity["figure5"]["min_margin"]) <= 1e-12
    # the failed rows lack the metric columns the ok row brought: the header is the union
    assert good["metric.peak_foam_force"] == 0.0 and bad["metric.peak_foam_force"] is None

    # rerun: the ok point is skipped, the two others run again, still one row per id
    again = run_sweep(SweepSpec("teleop_foam", parse_grid(["joint.m1=-1,0.1,heavy"]), out, stop=0.3,
                                metrics=DEFAULT_METRICS, workers=0))
    assert (again.n_run, again.n_skipped, again.n_failed) == (2, 1, 2)
    assert [r["status"] for r in again.rows] == ["failed", "ok", "bad_input"]
    ids = [r["id"] for r in read_sweep(out / "sweep.csv")]
    assert sorted(ids) == sorted(r["id"] for r in rows.values())


def test_another_grid_in_the_same_folder_widens_the_header(builtin_dir, tmp_path):
    """Rows of an earlier grid stay; the new parameter column is added (file rewritten once)."""
    out = tmp_path / "sw"
    first = run_sweep(SweepSpec("teleop_foam", (("joint.k_t", (10000,)),), out, stop=0.1, workers=0))
    second = run_sweep(SweepSpec("teleop_foam", (("joint.c1", (0.5,)), ("joint.k_t", (10000,))), out,
                                 stop=0.1, workers=0))
    assert first.n_run == second.n_run == 1 and first.ok and second.ok
    rows = read_sweep(out / "sweep.csv")
    header = next(csv.reader(open(out / "sweep.csv")))
    assert header[:4] == ["id", "joint.k_t", "joint.c1", "status"]
    assert [(r["joint.k_t"], r["joint.c1"]) for r in rows] == [(10000, None), (10000, 0.5)]
    assert all(len(line.split(",")) == len(header) for line in (out / "sweep.csv").read_text().splitlines())


# --------------------------------------------------------------------------- time options
TIME_OPTIONS = ["-b", "0.5", "-d", "0.05", "--interval", "0.01"]


@pytest.mark.slow
def test_time_options_run_each_point_as_cosim_run(builtin_dir, tmp_path, capsys):
    """``-b/-d/--interval`` reach every point: its files are those of ``cosim run`` with the
    same options and ``--set``, byte for byte; sweep.json keeps them for the resume check."""
    out = tmp_path / "sw"
    argv = ["sweep", "figure5", "--grid", "joint.k_t=10000,20000", *TIME_OPTIONS, "--workers", "0",
            "--keep-runs", "--metrics", "none", "-o", str(out)]
    assert main(argv) == 0
    rows = read_sweep(out / "sweep.csv")
    assert [r["joint.k_t"] for r in rows] == [10000, 20000] and {r["t_end"] for r in rows} == {0.55}
    for r in rows:
        run = tmp_path / f"run{r['joint.k_t']}"
        assert main(["run", "figure5", *TIME_OPTIONS, "--set", f"joint.k_t={r['joint.k_t']}",
                     "-o", str(run), "--no-progress"]) == 0
        point = out / "points" / r["id"]
        times = [line.split(",")[0] for line in (run / "results.csv").read_text().splitlines()[1:]]
        assert times == ["0.5", "0.51", "0.52", "0.53", "0.54", "0.55"]
        for name in ("results.csv", "energy.csv"):
            assert (point / name).read_bytes() == (run / name).read_bytes(), name
        summary = json.loads((run / "summary.json").read_text())
        assert r["passivity.figure5.min_margin"] == summary["passivity"]["figure5"]["min_margin"]
    assert json.loads((out / "sweep.json").read_text())["duration"] == 0.05
    capsys.readouterr()
    # the same stop time by --stop is another shared setting: refused, naming both
    assert main([*argv[:4], "-b", "0.5", "--stop", "0.55", "--interval", "0.01", *argv[10:]]) == 2
    assert "other shared settings: stop None (now 0.55), duration 0.05 (now None)" in capsys.readouterr().err

def test_coupling_and_feedthrough_reach_every_point(builtin_dir, tmp_path, capsys):
    """``--algorithm jacobi --coupling passive --feedthrough resolved``: each kept point's files
    are those of ``cosim run`` with the same options, byte for byte (with the correction's
    columns), and sweep.json holds both settings."""
    opts = ["--algorithm", "jacobi", "--coupling", "passive", "--feedthrough", "resolved",
            "--stop", "0.05"]
    out = tmp_path / "sw"
    assert main(["sweep", "teleop_foam", "--grid", "joint.k_t=10000,20000", *opts, "--workers", "0",
                 "--keep-runs", "--metrics", "none", "-o", str(out)]) == 0
    for r in read_sweep(out / "sweep.csv"):
        run = tmp_path / f"run{r['joint.k_t']}"
        assert main(["run", "teleop_foam", *opts, "--set", f"joint.k_t={r['joint.k_t']}",
                     "-o", str(run), "--no-progress"]) == 0
        for name in ("results.csv", "energy.csv"):
            assert (out / "points" / r["id"] / name).read_bytes() == (run / name).read_bytes(), name
        assert "hand.correction_energy" in (run / "energy.csv").read_text().splitlines()[0]
    shared = json.loads((out / "sweep.json").read_text())
    assert (shared["coupling"], shared["feedthrough"]) == ("passive", "resolved")
    capsys.readouterr()


@pytest.mark.parametrize("argv, fragment", [
    (["--stop", "0.5", "-d", "0.3"], "--duration: --duration 0.3 s from the start 0 s"),
    (["-b", "1", "--stop", "0.5"], "--stop: stop = 0.5 s (--stop) must be greater than start = 1 s (--begin)"),
    (["--interval", "0.0015", "--stop", "0.1"],
     "--interval: --interval 0.0015 s is not an integer multiple of the base step 0.001 s"),
])
def test_time_option_mistakes_exit_2_naming_the_option(builtin_dir, tmp_path, capsys, argv, fragment):
    out = tmp_path / "sw"
    assert main(["sweep", "teleop_foam", "--grid", "joint.k_t=1e4", *argv, "--workers", "0",
                 "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"command line: {fragment}" in err and "Traceback" not in err
    assert not (out / "sweep.csv").exists()


# --------------------------------------------------------------------------- metrics
def _write_results(path: Path, columns: dict[str, np.ndarray]) -> None:
    path.mkdir(parents=True, exist_ok=True)
    with open(path / "results.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["time", *columns])
        for row in zip(*columns.values()):
            w.writerow([0.0, *map(repr, map(float, row))])


@pytest.mark.slow
def test_metrics_equal_the_monolithic_definition_and_numbers(builtin_dir, tmp_path):
    """Fig. 9 transparency, with (eq. 28) and without compensation.

    1. The monolithic run's own signals written as a results.csv give its own numbers to 1e-12 N:
       the contact definition is the same.
    2. The co-simulation (run_points, serial) is within 0.1 % of the monolithic run (measured:
       0.17203 vs 0.17201 N, 1.00524 vs 1.00515 N; the coupling delay of one macro step), and the
       compensation removes at least 75 % of the error (-82.9 %).
    """
    from teleop_models.scenario import ScenarioConfig, simulate_reference
    spec = SweepSpec("teleop_foam", (), tmp_path / "cosim", metrics=DEFAULT_METRICS, workers=0)
    comp, nocomp = sweep.run_points(spec, [{}, {"compensator.k_c1": 0.0, "compensator.k_c2": 0.0}])
    for cfg, row in ((ScenarioConfig(), comp), (ScenarioConfig().without_compensation(), nocomp)):
        ref = simulate_reference(cfg)
        folder = tmp_path / f"mono_{row['id']}"
        _write_results(folder, {"operator.f_u": ref["f_u"], "foam.f_e": ref["f_e"], "joint.q2": ref["q2"]})
        m = scenario_metrics(folder, {"parameters": {"foam.x_wall": cfg.environment.x_wall}})
        assert abs(m["force_error_mean"] - ref.force_error_in_contact) <= 1e-12
        assert abs(m["force_error_max"] - ref.max_force_error_in_contact) <= 1e-12
        assert abs(m["peak_foam_force"] - ref.peak_foam_force) <= 1e-12
        assert row["status"] == "ok"
        assert math.isclose(row["metric.force_error_mean"], ref.force_error_in_contact, rel_tol=1e-3)
        assert math.isclose(row["metric.peak_foam_force"], ref.peak_foam_force, rel_tol=1e-3)
        assert row["metric.force_error_max"] >= row["metric.force_error_mean"]
    assert comp["metric.force_error_mean"] <= 0.25 * nocomp["metric.force_error_mean"]


def test_metrics_absent_columns_give_nothing(tmp_path):
    assert scenario_metrics(tmp_path, {}) == {}
    _write_results(tmp_path, {"operator.f_u": np.zeros(3), "joint.q2": np.zeros(3)})
    assert scenario_metrics(tmp_path, {}) == {}
    _write_results(tmp_path, {"operator.f_u": np.array([1.0, 2.0, 4.0]), "foam.f_e": np.array([0.0, 1.5, 3.0]),
                              "master.x": np.array([0.0, 0.0115, 0.0125])})
    # master.x stands in for q2; default x_wall 0.01 m: only the last sample is > 2 mm deep
    m = scenario_metrics(tmp_path, {})
    assert m == {"force_error_mean": 1.0, "force_error_max": 1.0, "peak_foam_force": 3.0}


# --------------------------------------------------------------------------- small grids, console, metric notes
def test_where_the_points_run_is_the_documented_rule():
    """Without workers and scheduler: in process while points x (stop - start) <= 20 s."""
    from cosim.engine.sweep import IN_PROCESS_SECONDS, runs_in_process
    system = load_topology("figure5")                    # 4 s
    spec = SweepSpec("figure5", (), Path("."))
    assert IN_PROCESS_SECONDS == 20.0
    assert runs_in_process(spec, 5, system) and not runs_in_process(spec, 6, system)
    assert runs_in_process(replace(spec, workers=0), 1000, system)
    assert not runs_in_process(replace(spec, workers=1), 1, system)
    assert not runs_in_process(replace(spec, scheduler="tcp://127.0.0.1:1"), 1, system)


def test_small_sweep_runs_in_process_and_lists_each_points_verdict(builtin_dir, tmp_path, capsys):
    """2 points of 0.1 s: no cluster; one console line per point with its verdict and bound;
    the default metrics say they need what figure5 does not record (operator.f_u)."""
    out = tmp_path / "s"
    assert main(["sweep", "figure5", "--grid", "joint.k_t=10000,20000", "--stop", "0.1",
                 "--no-progress", "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "2 points: 2 run, 0 skipped, 0 failed (" in text and " s wall, in this process)" in text
    rows = read_sweep(out / "sweep.csv")
    for r in rows:
        line = next(l for l in text.splitlines() if l.strip().startswith(r["id"]))
        assert f"joint.k_t={r['joint.k_t']:g}" in line and "  ok  figure5: passive (min margin" in line
        assert f"coupling error <= {r['passivity.figure5.residual_bound']:.4g} J" in line
        assert not any(k.startswith("metric.") for k in r)
    note = next(l for l in text.splitlines() if l.startswith("note: metrics "))
    assert "records no operator.f_u," in note and "--metrics none" in note


def test_default_metrics_apply_to_the_teleoperator_without_a_note(builtin_dir, tmp_path):
    result = run_sweep(SweepSpec("teleop_foam", (("joint.k_t", (20000.0,)),), tmp_path, stop=0.1,
                                 metrics=DEFAULT_METRICS))
    assert result.where == "in this process" and result.notes == [] and result.shipped is None
    assert "metric.peak_foam_force" in result.rows[0]


@pytest.mark.slow
def test_one_worker_cluster_gives_the_rows_of_the_in_process_run(builtin_dir, tmp_path):
    """The Dask path (a 1-worker LocalCluster: version check, FMUs shipped, points as tasks)
    on two short points: the rows equal those run in this process, timing columns aside
    (the 2-worker study and the shared-nothing cluster are the slow tests')."""
    grid = (("joint.k_t", (10000.0, 20000.0)),)
    timing = {"wall_time", "setup_time", "rtf", "point_time"}
    rows = {}
    for workers in (0, 1):
        result = run_sweep(SweepSpec("figure5", grid, tmp_path / str(workers), stop=0.02,
                                     workers=workers, metrics=DEFAULT_METRICS))
        assert result.ok
        rows[workers] = [{k: v for k, v in r.items() if k not in timing} for r in result.rows]
    assert result.where == "on a LocalCluster of 1 worker" and result.shipped.fmus == 5   # figure5
    assert rows[1] == rows[0]
