"""Sweeps on workers that share no files: the cost of shipping FMUs, and 1 vs 2 workers.

Usage::

    python benchmarks/bench_cluster.py [--repeat 3] [--n 8] [--stop 0.5]

1. Shipping. For 1 and 2 workers, ``--repeat`` times each: a fresh
   ``LocalCluster``; the FMUs of ``--topology`` (default ``teleop_foam``: six
   built-in FMUs) are packed on the client and sent with
   :func:`cosim.engine.cluster.ship_fmus` (one idempotent worker plugin per
   FMU content, through the scheduler): the bytes, and the seconds from the
   first send until every worker has written them. A second call on the
   same cluster is what each later sweep pays (nothing is sent). The version
   check (:func:`cosim.engine.cluster.check_versions`, one ``client.run``)
   is timed too.
2. The sweep. ``benchmarks/bench_sweep.py``'s ``N workers, new cluster``
   contenders, alternated run after run: what ``cosim sweep --workers N``
   costs, cluster start, version check, shipping and shutdown included, for
   the ``--n`` x ``--n`` grid (default 64 points of ``--stop`` 0.5 s, recording
   and metrics on). Medians of ``--repeat`` and the ratio to 1 worker.

``--baseline SRC`` adds the same two contenders for another version of the
code, a source tree such as ``git archive OTHER | tar -x -C SRC`` (its
``orchestration``, ``src`` and ``fmus`` go first on ``PYTHONPATH``, also of
its workers). All four contenders then run in a fresh Python process each
(the time is the sweep's own ``wall_time``, interpreter start excluded),
alternated, so the two versions are measured side by side.
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import alternate, parser, print_report  # noqa: E402
from bench_sweep import _timed  # noqa: E402


def _fmu_files(topology: str) -> dict:
    """sha256 -> FMU file of ``topology``, as a sweep's client packs them."""
    from cosim.engine.packing import pack_topology
    from cosim.engine.structure.topology import load_document, read_topology
    doc, file = read_topology(topology)
    _, files = pack_topology(doc, file, load_document(doc, file))
    return files


def _ship_once(files: dict, workers: int) -> tuple:
    """On a fresh cluster: the first ShipReport, the second, the version check's seconds and the
    second call's seconds (its question to the workers included)."""
    from cosim.engine.cluster import check_versions, ship_fmus
    from cosim.engine.sweep import _local_client
    client, cluster = _local_client(workers)
    try:
        t0 = time.perf_counter()
        states = check_versions(client)
        check = time.perf_counter() - t0
        first = ship_fmus(client, files, states)
        t0 = time.perf_counter()
        second = ship_fmus(client, files)            # asks the workers, sends nothing
        again = time.perf_counter() - t0
    finally:
        client.close()
        cluster.close()
    return first, second, check, again


def _shipping(args) -> None:
    files = _fmu_files(args.topology)
    size = sum(Path(p).stat().st_size for p in files.values())
    print(f"shipping the FMUs of {args.topology}: {len(files)} FMUs, {size} B "
          f"({size / 1e6:.3f} MB); median of {args.repeat} fresh clusters")
    print(f"{'workers':>7} {'sent B':>10} {'first s':>9} {'min':>8} {'max':>8} {'per worker s':>13} "
          f"{'again B':>8} {'again s':>8} {'check s':>8}")
    for workers in (1, 2):
        runs = [_ship_once(files, workers) for _ in range(args.repeat)]
        first = [r[0].seconds for r in runs]
        med = statistics.median(first)
        assert all(r[0].bytes == size and r[0].workers == workers for r in runs), runs
        print(f"{workers:>7} {runs[0][0].bytes:>10} {med:9.4f} {min(first):8.4f} {max(first):8.4f} "
              f"{med / workers:13.4f} {max(r[1].bytes for r in runs):>8} "
              f"{statistics.median(r[3] for r in runs):8.4f} "
              f"{statistics.median(r[2] for r in runs):8.4f}")
    print()


_CHILD = """
import shutil, sys, tempfile
from pathlib import Path
from cosim.engine.sweep import SweepSpec, parse_grid, run_sweep
n, stop, workers, topology = int(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
if __name__ == "__main__":
    import logging
    logging.disable(logging.INFO)
    grid = parse_grid([f"compensator.k_c1=5000:15000:{n}", f"compensator.k_c2=500:1500:{n}"])
    out = Path(tempfile.mkdtemp(prefix="bench_cluster_"))
    try:
        r = run_sweep(SweepSpec(topology, grid, out, stop=stop, workers=workers,
                                metrics="cosim.teleop.metrics:scenario_metrics"))
    finally:
        shutil.rmtree(out, ignore_errors=True)
    assert r.ok and r.n_run == n * n, (r.n_failed, r.n_run)
    print(repr(r.wall_time))
"""


def _in_child(args, workers: int, source: Path | None):
    """A contender: one full sweep in a fresh Python (``source`` first on its path); its wall time."""
    env = dict(os.environ)
    if source is not None:
        env["PYTHONPATH"] = os.pathsep.join(
            [str(source / d) for d in ("orchestration", "src", "fmus")] + [env.get("PYTHONPATH", "")])

    def run() -> float:
        r = subprocess.run([sys.executable, "-c", _CHILD, str(args.n), str(args.stop), str(workers),
                            args.topology], env=env, capture_output=True, text=True, check=True)
        return float(r.stdout.strip().splitlines()[-1])
    return run


def main(argv=None) -> int:
    """Measure the shipping, then the 1 vs 2 worker sweep; print both tables."""
    p = parser(__doc__.splitlines()[0], repeat=3)
    p.add_argument("--n", type=int, default=8, help="points per axis (n x n points)")
    p.add_argument("--no-shipping", action="store_true", help="skip part 1")
    p.add_argument("--baseline", type=Path, metavar="SRC",
                   help="also time this source tree's sweep (all contenders in fresh processes)")
    p.set_defaults(stop=0.5)
    args = p.parse_args(argv)
    import logging
    logging.disable(logging.INFO)   # the clusters' start/stop chatter
    if not args.no_shipping:
        _shipping(args)
    if args.baseline:
        contenders = {"1 worker, new cluster": _in_child(args, 1, None),
                      "2 workers, new cluster": _in_child(args, 2, None),
                      "baseline 1 worker, new cluster": _in_child(args, 1, args.baseline.resolve()),
                      "baseline 2 workers, new cluster": _in_child(args, 2, args.baseline.resolve())}
    else:
        contenders = {"1 worker, new cluster": _timed(args, 1), "2 workers, new cluster": _timed(args, 2)}
    samples = alternate(contenders, args.repeat)
    header = (f"cosim sweep, {args.topology}, {args.n}x{args.n} = {args.n ** 2} points of "
              f"{args.stop} s, recording on, FMUs shipped to the workers; median of {args.repeat}, "
              "alternated")
    print_report(header, samples, sim_time=args.n ** 2 * args.stop, floor="1 worker, new cluster")
    print()
    pairs = [("", "")] + ([("baseline ", f" ({args.baseline})")] if args.baseline else [])
    for prefix, label in pairs:
        ratio = (statistics.median(samples[f"{prefix}2 workers, new cluster"])
                 / statistics.median(samples[f"{prefix}1 worker, new cluster"]))
        print(f"{prefix or 'this code '}2 workers / 1 worker{label}: {ratio:.3f}x")
    return 0


if __name__ == "__main__":   # LocalCluster spawns worker processes: this guard is required
    sys.exit(main())
