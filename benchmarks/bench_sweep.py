"""Sweep wall time on 1 vs 2 Dask workers (target: 2 workers <= 0.65 x 1 worker).

Usage::

    /tmp/venv/bin/python benchmarks/bench_sweep.py [--repeat 3] [--n 8] [--stop 0.5]

The sweep: ``--n`` x ``--n`` points (default 8 x 8 = 64) of the teleoperator
probing foam (``teleop_foam``, ``--stop`` s each), over the compensator's two
stiffnesses ``compensator.k_c1`` = 5000..15000 N/m and ``compensator.k_c2`` =
500..1500 N/m, recording on (each point writes results.csv and energy.csv
and the scenario metrics are taken, as ``cosim sweep`` does by default).

Contenders, alternated run after run, each a whole :func:`cosim.engine.sweep.run_sweep`
into a fresh folder (so nothing is skipped):

* ``N workers, new cluster``: what ``cosim sweep --workers N`` costs, the
  ``LocalCluster`` start and shutdown included;
* ``N workers, warm cluster``: the same sweep on an already running cluster
  of N worker processes (``run_sweep(spec, client=...)``), whose workers have
  already loaded cosim and extracted the FMUs.

Prints the medians, the ratios to ``1 worker, new cluster`` and the sweep's
throughput as simulated seconds per wall second (``RTF``).
"""

from __future__ import annotations

import shutil
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import alternate, parser, print_report  # noqa: E402


def _spec(args, workers: int):
    from cosim.engine.sweep import SweepSpec, parse_grid
    grid = parse_grid([f"compensator.k_c1=5000:15000:{args.n}",
                       f"compensator.k_c2=500:1500:{args.n}"])
    out = Path(tempfile.mkdtemp(prefix="bench_sweep_"))
    return SweepSpec(args.topology, grid, out, stop=args.stop, workers=workers,
                     metrics="cosim.teleop.metrics:scenario_metrics")


def _timed(args, workers: int, client=None):
    """A contender: one full sweep; returns its wall time (s), checking every point is ok."""
    def run() -> float:
        from cosim.engine.sweep import run_sweep
        spec = _spec(args, workers)
        try:
            result = run_sweep(spec, client=client)
        finally:
            shutil.rmtree(spec.out_dir, ignore_errors=True)
        if not result.ok or result.n_run != args.n ** 2:
            raise RuntimeError(f"sweep: {result.n_failed} failed, {result.n_run} run")
        return result.wall_time
    return run


def main(argv=None) -> int:
    """Run the comparison and print the table."""
    p = parser(__doc__.splitlines()[0], repeat=3)
    p.add_argument("--n", type=int, default=8, help="points per axis (n x n points)")
    p.set_defaults(stop=0.5)
    args = p.parse_args(argv)
    import logging
    logging.disable(logging.INFO)   # the clusters' start/stop chatter
    from cosim.engine.sweep import _local_client
    clients = {n: _local_client(n) for n in (1, 2)}
    try:
        contenders = {
            "1 worker, new cluster": _timed(args, 1),
            "2 workers, new cluster": _timed(args, 2),
            "1 worker, warm cluster": _timed(args, 1, clients[1][0]),
            "2 workers, warm cluster": _timed(args, 2, clients[2][0]),
        }
        for name in ("1 worker, warm cluster", "2 workers, warm cluster"):
            contenders[name]()     # warm-up: import cosim and extract the FMUs in every worker
        samples = alternate(contenders, args.repeat)
    finally:
        for client, cluster in clients.values():
            client.close()
            cluster.close()
    header = (f"cosim sweep, {args.topology}, {args.n}x{args.n} = {args.n ** 2} points of "
              f"{args.stop} s, recording on; median of {args.repeat}, alternated")
    print_report(header, samples, sim_time=args.n ** 2 * args.stop, floor="1 worker, new cluster")
    return 0


if __name__ == "__main__":   # LocalCluster spawns worker processes: this guard is required
    sys.exit(main())
