"""Peak memory of a long recorded run (target: 600 s, recording every step, peak RSS < 300 MB).

Usage::

    /tmp/venv/bin/python benchmarks/bench_memory.py [--stop 600] [--tracemalloc]

Runs ``teleop_foam`` (the probe operator repeats its 4 s cosine stroke for the
whole run: ``x_ref = depth/2 (1 - cos(2 pi t / period))``) with
``outputs.interval`` removed, i.e. the base step (1 ms: one ``results.csv`` and
``energy.csv`` row per base step), in a child process, the way ``cosim run``
does (``simulate`` with recording on). The parent samples the child's
``VmRSS`` (``/proc/<pid>/status``, itself and its descendants, e.g. a CSV
formatter process) every 0.25 s and prints

* the peak RSS: ``getrusage(RUSAGE_CHILDREN).ru_maxrss`` (the largest
  descendant) and the child's own ``RUSAGE_SELF`` peak,
* the RSS at 10 %, 50 % and 90 % of the run (growth with run length),
* the sizes and row counts of ``results.csv`` and ``energy.csv`` (the run
  folder is deleted afterwards unless ``--keep``).

``--tracemalloc`` (use a shorter ``--stop``, it is slow) makes the child
trace Python allocations and print the 15 source lines whose live memory grew
most between 25 % and 100 % of the run.
"""

from __future__ import annotations

import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import parser  # noqa: E402


def _rss_kb(pid: int) -> int:
    """VmRSS (kB) of ``pid`` and all its descendants; 0 once gone."""
    total = 0
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    total += int(line.split()[1])
        for task in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{task}/children") as f:
                total += sum(_rss_kb(int(c)) for c in f.read().split())
    except (FileNotFoundError, ProcessLookupError, ValueError):
        pass
    return total


def _topology(stop: float, folder: Path) -> Path:
    """teleop_foam with one recorded row per base step."""
    from cosim.engine.structure.topology import resolve_topology
    doc = json.loads(resolve_topology("teleop_foam").read_text())
    doc["experiment"]["stop"] = stop
    doc["outputs"].pop("interval", None)          # the default: every base step
    path = folder / "teleop_foam_every_step.json"
    path.write_text(json.dumps(doc, indent=1))
    return path


def child(topology: str, out: str, trace: bool) -> int:
    """The measured run (in the child process); prints one JSON line."""
    import tracemalloc
    from cosim.engine.execution import RunOptions, simulate
    from cosim.engine.structure.topology import load_topology
    system = load_topology(topology)
    snaps = []
    if trace:
        tracemalloc.start(4)
        ex = system.experiment

        def cb(t: float, stop: float) -> None:
            if not snaps and t >= ex.start + 0.25 * (stop - ex.start):
                snaps.append(tracemalloc.take_snapshot())
        opts = RunOptions(out_dir=Path(out), progress_callback=cb)
    else:
        opts = RunOptions(out_dir=Path(out))
    result = simulate(system, opts)
    report = {"ok": result.ok, "error": str(result.error) if not result.ok else None,
              "wall_time": result.wall_time,
              "self_maxrss_kb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss}
    if trace and snaps:
        end = tracemalloc.take_snapshot()
        stats = end.compare_to(snaps[0], "lineno")[:15]
        report["growth"] = [f"{s.size_diff / 1024:+.1f} KiB ({s.count_diff:+d} blocks) "
                            f"{s.traceback[0].filename}:{s.traceback[0].lineno}" for s in stats]
        report["traced_current_kb"] = tracemalloc.get_traced_memory()[0] // 1024
    print(json.dumps(report))
    return 0 if result.ok else 3


def _rows(path: Path) -> int:
    with open(path, "rb") as f:
        return sum(chunk.count(b"\n") for chunk in iter(lambda: f.read(1 << 20), b""))


def main(argv=None) -> int:
    """Run the child, sample its RSS, print the report."""
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--tracemalloc", action="store_true", help="trace Python allocations (slow)")
    p.add_argument("--keep", action="store_true",
                   help="keep the run folder (600 s: about 0.7 GB of CSV); default: delete it")
    p.add_argument("--child", nargs=2, metavar=("TOPOLOGY", "OUT"), help=argparse_hidden())
    args = p.parse_args(argv)
    if args.child:
        return child(*args.child, args.tracemalloc)
    stop = args.stop or 600.0
    folder = Path(tempfile.mkdtemp(prefix="memory_"))
    topo, out = _topology(stop, folder), folder / "out"
    cmd = [sys.executable, __file__, "--child", str(topo), str(out)]
    if args.tracemalloc:
        cmd.append("--tracemalloc")
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    samples = []
    while proc.poll() is None:
        samples.append((time.perf_counter() - t0, _rss_kb(proc.pid)))
        time.sleep(0.25)
    stdout = proc.stdout.read()
    peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    report = json.loads(stdout.strip().splitlines()[-1])
    total = time.perf_counter() - t0
    print(f"teleop_foam, {stop:g} s simulated, one row per base step, exit {proc.returncode}"
          f" ({'ok' if report['ok'] else report['error']})")
    print(f"stepping wall time {report['wall_time']:.1f} s (RTF {stop / report['wall_time']:.2f}),"
          f" process total {total:.1f} s")
    print(f"peak RSS: largest descendant {peak / 1024:.1f} MB (ru_maxrss), run process itself "
          f"{report['self_maxrss_kb'] / 1024:.1f} MB, sampled max (with its children) "
          f"{max(kb for _, kb in samples) / 1024:.1f} MB")
    live = [(t, kb) for t, kb in samples if kb > 0]
    for frac in (0.1, 0.5, 0.9):
        t, kb = live[min(len(live) - 1, int(frac * len(live)))]
        print(f"  RSS at {frac:.0%} of the run (t = {t:6.1f} s wall): {kb / 1024:7.1f} MB")
    for name in ("results.csv", "energy.csv"):
        f = out / name
        if f.exists():
            print(f"{name}: {f.stat().st_size / 1e6:.1f} MB, {_rows(f)} lines")
    for line in report.get("growth", []):
        print("  grew:", line)
    if "traced_current_kb" in report:
        print(f"  traced Python memory at the end: {report['traced_current_kb'] / 1024:.1f} MB")
    if args.keep:
        print(f"run folder kept: {out}")
    else:
        shutil.rmtree(folder, ignore_errors=True)
    return proc.returncode


def argparse_hidden() -> str:
    """Help text of the internal ``--child`` option (suppressed)."""
    import argparse
    return argparse.SUPPRESS


if __name__ == "__main__":
    raise SystemExit(main())
