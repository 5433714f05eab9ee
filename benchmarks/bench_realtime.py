"""Step jitter of ``cosim run --real-time``: the lateness of each macro step vs its deadline.

Runs ``cosim run TOPOLOGY --stop T --real-time`` ``--repeat`` times (1 kHz on the
shipped teleop_foam) and prints, per run, what ``summary.json``'s ``real_time``
says: late steps, median / p99 / max |lateness| (s), with the load average
of the machine before the run. ``--prefix "chrt -f 50"`` runs the command under
another scheduler (as root). Nothing here asserts a time.

Usage::

    python benchmarks/bench_realtime.py --stop 2 --repeat 3 [--cosim .venv/bin/cosim]
"""

from __future__ import annotations

import json
import os
import shlex
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import parser  # noqa: E402


def one(cosim: str, prefix: str, topology: str, stop: float, out: Path) -> dict:
    cmd = [*shlex.split(prefix), cosim, "run", topology, "--stop", repr(stop), "--real-time",
           "-o", str(out), "--no-progress"]
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    summary = json.loads((out / "summary.json").read_text())
    return {**summary["real_time"], "wall_time": summary["wall_time"]}


def main() -> None:
    p = parser(__doc__, repeat=3)
    p.add_argument("--cosim", default=shutil.which("cosim") or "cosim")
    p.add_argument("--prefix", default="", help="command prefix, e.g. 'chrt -f 50'")
    args = p.parse_args()
    stop = args.stop if args.stop is not None else 2.0
    print(f"{args.prefix or '(default scheduler)'}: cosim run {args.topology} --stop {stop} "
          "--real-time")
    print("load1  steps  late  median_s  p99_s  max_s  wall_s")
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.repeat):
            load = os.getloadavg()[0]
            r = one(args.cosim, args.prefix, args.topology, stop, Path(tmp) / f"r{k}")
            print(f"{load:5.2f}  {r['steps']}  {r['late_steps']}  {r['lateness_median']:.3g}  "
                  f"{r['lateness_p99']:.3g}  {r['lateness_max']:.3g}  {r['wall_time']:.4f}")


if __name__ == "__main__":
    main()
