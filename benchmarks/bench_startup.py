"""Time to result of the command line, this checkout against a baseline installation, side by side.

For each contender (a ``cosim`` executable) it times, alternating run after run:

* ``cosim --help`` (start-up: what the parser imports);
* ``cosim run TOPOLOGY -o DIR`` end to end (imports, loading, stepping, files, plots),
  and the stepping time the run reports itself (``summary.json``: ``wall_time``).

Usage::

    python benchmarks/bench_startup.py --baseline /path/to/other/venv/bin/cosim --repeat 5

Prints medians and the ratios this/baseline. Nothing here asserts a time.
"""

from __future__ import annotations

import json
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import parser  # noqa: E402


def _timed(cmd: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0


def _run(cosim: str, topology: str, stop: float | None, out: Path) -> tuple[float, float]:
    shutil.rmtree(out, ignore_errors=True)
    cmd = [cosim, "run", topology, "-o", str(out)] + (["--stop", str(stop)] if stop else [])
    total = _timed(cmd)
    stepping = json.loads((out / "summary.json").read_text())["wall_time"]
    return total, stepping


def main() -> None:
    p = parser(__doc__)
    p.add_argument("--baseline", required=True, help="the baseline's cosim executable")
    p.add_argument("--this", default=str(Path(sys.executable).with_name("cosim")),
                   help="this checkout's cosim executable (default: beside this Python)")
    args = p.parse_args()
    contenders = {"this": args.this, "baseline": args.baseline}
    times = {name: {"help": [], "run": [], "stepping": []} for name in contenders}
    with tempfile.TemporaryDirectory() as tmp:
        for name, exe in contenders.items():      # warm-up: FMU builds, page cache
            _run(exe, args.topology, args.stop, Path(tmp) / name)
        for _ in range(args.repeat):
            for name, exe in contenders.items():
                times[name]["help"].append(_timed([exe, "--help"]))
                total, stepping = _run(exe, args.topology, args.stop, Path(tmp) / name)
                times[name]["run"].append(total)
                times[name]["stepping"].append(stepping)
    med = {n: {k: statistics.median(v) for k, v in t.items()} for n, t in times.items()}
    print(f"{'median of ' + str(args.repeat):<24} {'this (s)':>10} {'baseline (s)':>13} {'ratio':>7}")
    for key, label in (("help", "cosim --help"), ("run", f"cosim run {args.topology}"),
                       ("stepping", "  of which stepping")):
        a, b = med["this"][key], med["baseline"][key]
        print(f"{label:<24} {a:>10.3f} {b:>13.3f} {a / b:>7.3f}")
    for name in contenders:
        m = med[name]
        print(f"{name}: end-to-end / stepping = {m['run'] / m['stepping']:.2f}")


if __name__ == "__main__":
    main()
