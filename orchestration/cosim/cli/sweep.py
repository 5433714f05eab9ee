"""``cosim sweep TOPOLOGY --grid comp.var=v1,v2 ...``: a parameter grid on dask.distributed."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from cosim.cli.common import (add_algorithm, add_exchange_options, add_log_level, add_max_steps, add_time_options,
                              check_outputs, default_output, err, overrides, positive_int, progress_wanted,
                              report_problems)
from cosim.exit_codes import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_OK

__all__ = ["add_parser", "command", "DEFAULT_METRICS"]

#: ``--metrics`` default: the teleoperator's transparency metrics (the engine names none).
DEFAULT_METRICS = "cosim.metrics:scenario_metrics"


def add_parser(subparsers):
    """Add ``cosim sweep TOPOLOGY --grid comp.var=v1,v2,...`` to a subparsers object."""
    p = subparsers.add_parser(
        "sweep", help="run the cartesian product of parameter grids (Dask)",
        description="Run every point of the grid as a full co-simulation, each as 'cosim run' "
                    "with the same time options and --set values would run it, and write "
                    "sweep.csv (margins, verdicts, residuals, metrics; one row per point as it "
                    "finishes) and sweep.json into DIR. A small grid runs in this process; a "
                    "larger one on a dask.distributed LocalCluster (--workers) or an existing "
                    "cluster (--scheduler): the rule is in docs/sweep.md. A rerun into the same "
                    "folder resumes; failed points are recorded, never abort the sweep.")
    p.add_argument("topology", metavar="TOPOLOGY", help="topology.json or a shipped name")
    p.add_argument("--grid", action="append", required=True, metavar="COMP.VAR=V1,V2,...",
                   help="a parameter axis (repeatable; first axis slowest): a comma list (values "
                        "read as int, else float, else text: an enumeration or String item), or "
                        "START:STOP:N for N evenly spaced floats, both ends included "
                        "(numpy.linspace); a list and a range cannot be mixed in one axis")
    p.add_argument("--set", action="append", default=[], metavar="COMP.VAR=VALUE",
                   help="fixed parameter override of every point (repeatable), applied before the "
                        "point's grid values (a grid value wins)")
    add_time_options(p)                  # -b, --stop, -d, --step, --interval: as cosim run
    add_algorithm(p)
    add_exchange_options(p)              # --coupling, --feedthrough: as cosim run
    p.add_argument("--workers", type=int, metavar="N",
                   help="LocalCluster worker processes; 0: one after another in this process, no "
                        "Dask (default: a grid of at most 20 simulated seconds in all in this "
                        "process, a larger one on one worker per CPU; docs/sweep.md)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="an existing Dask scheduler (tcp://host:port); its workers need only cosim "
                        "installed, in this version: the topology and its FMUs travel from this "
                        "client, the rows come back to it (docs/sweep.md)")
    p.add_argument("--keep-runs", action="store_true",
                   help="keep each point's run folder OUT/points/ID (results.csv, energy.csv, "
                        "summary.json); by default it is removed once its metrics are taken")
    p.add_argument("--record", action=argparse.BooleanOptionalAction, default=True,
                   help="write each point's results.csv/energy.csv (the metrics need them); "
                        "--no-record is faster and still observes passivity and bonds, but gives "
                        "no metrics")
    p.add_argument("--metrics", default=DEFAULT_METRICS, metavar="MODULE:FUNC",
                   help="metric function f(run_dir, summary) -> dict, run where the point runs "
                        "(its module importable on the workers), or 'none' (default "
                        f"{DEFAULT_METRICS}); a 'note:' line says when the topology records none "
                        "of what it needs")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="progress bar (default: when stderr is a terminal)")
    p.add_argument("-o", "--output", metavar="DIR",
                   help="output folder (default: cosim-results/NAME-sweep); a sweep holds its lock "
                        "while it runs, so a second sweep into it exits 2 naming the first one's "
                        "PID (docs/reliability.md)")
    p.add_argument("--max-points", type=positive_int, default=None, metavar="N",
                   help="allow a grid of up to N points (default 1e6; a larger grid is refused "
                        "by its count, before any point is made)")
    add_max_steps(p)
    add_log_level(p)
    p.set_defaults(func=command)
    return p


def command(args) -> int:
    from cosim.engine.errors import ConfigurationError
    from cosim.engine.structure.topology import TopologyError, resolve_topology
    from cosim.engine.sweep import MAX_POINTS, SweepSpec, parse_grid, run_sweep, sweep_report
    bad = check_outputs((args.output, "--output", True))
    if bad is not None:
        return bad
    try:
        max_points = args.max_points or MAX_POINTS
        grid = parse_grid(args.grid, max_points)
        name = _system_name(resolve_topology(args.topology))
        out = Path(args.output) if args.output else default_output("cosim-results", name, "-sweep")
        bad = None if args.output else check_outputs((out, "--output", True))
        if bad is not None:
            return bad
        ov = overrides(args)             # the options cosim run reads, the same way
        spec = SweepSpec(args.topology, grid, out, max_points=max_points,
                         stop=ov.stop, step=ov.step, algorithm=ov.algorithm, sets=ov.sets,
                         begin=ov.begin, duration=ov.duration, interval=ov.interval,
                         coupling=ov.coupling, feedthrough=ov.feedthrough,
                         metrics=None if args.metrics.lower() == "none" else args.metrics,
                         record=args.record, keep_runs=args.keep_runs, workers=args.workers,
                         scheduler=args.scheduler, max_steps=ov.max_steps)
        progress = progress_wanted(args)
        result = run_sweep(spec, progress=progress)
    except TopologyError as exc:
        return report_problems(exc)
    except ConfigurationError as exc:      # another sweep writes the folder
        err(f"error: {exc}")
        return EXIT_BAD_INPUT
    print(sweep_report(result, [name for name, _ in grid]))
    for r in result.rows:
        if r.get("status") != "ok":
            err(f"point {r['id']} {r.get('status')}: {r.get('error')}")
    return EXIT_OK if result.ok else EXIT_FAILED


def _system_name(path: Path) -> str:
    """The topology's ``name`` (default: the file name), for the default output folder."""
    try:
        return json.loads(path.read_text(encoding="utf-8")).get("name") or path.stem
    except (ValueError, AttributeError, OSError):
        return path.stem     # the loader reports the file's problems
