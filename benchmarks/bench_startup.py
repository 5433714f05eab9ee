"""Time to result of the command line, this checkout against a baseline installation, side by side.

For each contender (a ``cosim`` executable) it times, alternating run after run:

* ``cosim --help`` (start-up: what the parser imports);
* ``cosim run TOPOLOGY -o DIR`` end to end, as a user types it (imports, loading,
  stepping, files, and the plots where the contender draws them by default), and
  the stepping time the run reports itself (``summary.json``: ``wall_time``);
* ``cosim run TOPOLOGY -o DIR --plots`` end to end (this checkout only: the baseline
  always draws them);
* setup + stepping: in the contender's own Python, after ``import cosim.api``, the
  wall time of ``load_system`` (topology, FMU checks, fmpy) plus ``simulate`` with
  ``plots=False`` (FMU extraction, instantiation, initialisation, stepping, the CSV
  files and summary.json complete on disk).

The figure of merit is end to end / (setup + stepping): what the command adds on top
of the work it must do (Python start-up, imports, plots, the console summary).

Usage::

    python benchmarks/bench_startup.py --baseline /path/to/other/venv/bin/cosim --repeat 5

Prints medians and the ratios this/baseline. Nothing here asserts a time.
"""

from __future__ import annotations

import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import parser  # noqa: E402


#: Environment per contender (``--baseline-fmu-dir``: the baseline's own FMU cache).
ENV: dict[str, dict[str, str]] = {}


def _timed(cmd: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                   env=ENV.get(cmd[0]))
    return time.perf_counter() - t0


def _run(cosim: str, topology: str, stop: float | None, out: Path,
         extra: tuple[str, ...] = ()) -> tuple[float, float]:
    shutil.rmtree(out, ignore_errors=True)
    cmd = [cosim, "run", topology, "-o", str(out), *extra] + (["--stop", str(stop)] if stop else [])
    total = _timed(cmd)
    stepping = json.loads((out / "summary.json").read_text())["wall_time"]
    return total, stepping


#: Run in the contender's Python: setup + stepping of one run, imports of cosim.api excluded.
_WORK = r"""
import json, sys, time
from cosim import api
out, topology, stop = sys.argv[1], sys.argv[2], sys.argv[3]
t0 = time.perf_counter()
system = api.load_system(topology, stop=None if stop == "-" else float(stop))
result = api.simulate(system, out=out, plots=False, memory=False)
print(json.dumps({"work": time.perf_counter() - t0, "stepping": result.run_result.wall_time}))
"""


def _work(cosim: str, topology: str, stop: float | None, out: Path) -> float:
    """Setup + stepping (s) of one run in the contender's Python (beside its ``cosim``)."""
    shutil.rmtree(out, ignore_errors=True)
    python = str(Path(cosim).with_name("python"))
    proc = subprocess.run([python, "-c", _WORK, str(out), topology, "-" if stop is None else str(stop)],
                          check=True, capture_output=True, text=True, env=ENV.get(cosim))
    return json.loads(proc.stdout.strip().splitlines()[-1])["work"]


def main() -> None:
    p = parser(__doc__)
    p.add_argument("--baseline", required=True, help="the baseline's cosim executable")
    p.add_argument("--this", default=str(Path(sys.executable).with_name("cosim")),
                   help="this checkout's cosim executable (default: beside this Python)")
    p.add_argument("--baseline-fmu-dir", metavar="DIR",
                   help="COSIM_FMU_DIR for the baseline (its FMU sources may differ from this "
                        "checkout's; one cache for both would rebuild on every run)")
    args = p.parse_args()
    contenders = {"this": args.this, "baseline": args.baseline}
    if args.baseline_fmu_dir:
        ENV[args.baseline] = {**os.environ, "COSIM_FMU_DIR": args.baseline_fmu_dir}
    keys = ("help", "run", "stepping", "work", "plots")
    times = {name: {k: [] for k in keys} for name in contenders}
    with tempfile.TemporaryDirectory() as tmp:
        for name, exe in contenders.items():      # warm-up: FMU builds, page cache
            _run(exe, args.topology, args.stop, Path(tmp) / name)
        for _ in range(args.repeat):
            for name, exe in contenders.items():
                out = Path(tmp) / name
                times[name]["help"].append(_timed([exe, "--help"]))
                total, stepping = _run(exe, args.topology, args.stop, out)
                times[name]["run"].append(total)
                times[name]["stepping"].append(stepping)
                times[name]["work"].append(_work(exe, args.topology, args.stop, out))
                if name == "this":
                    times[name]["plots"].append(_run(exe, args.topology, args.stop, out,
                                                     ("--plots",))[0])
    med = {n: {k: statistics.median(v) if v else float("nan") for k, v in t.items()}
           for n, t in times.items()}
    print(f"{'median of ' + str(args.repeat):<34} {'this (s)':>10} {'baseline (s)':>13} {'ratio':>7}")
    rows = (("help", "cosim --help"), ("run", f"cosim run {args.topology}"),
            ("work", "  setup + stepping"), ("stepping", "  of which stepping"))
    for key, label in rows:
        a, b = med["this"][key], med["baseline"][key]
        print(f"{label:<34} {a:>10.3f} {b:>13.3f} {a / b:>7.3f}")
    print(f"{'cosim run ' + args.topology + ' --plots':<34} {med['this']['plots']:>10.3f}")
    print()
    print(f"{'end to end / (setup + stepping)':<34} {'this':>10} {'baseline':>13}")
    e2e = {n: med[n]["run"] / med[n]["work"] for n in contenders}
    print(f"{'cosim run ' + args.topology:<34} {e2e['this']:>10.2f} {e2e['baseline']:>13.2f}")
    print(f"{'  with --plots (this)':<34} {med['this']['plots'] / med['this']['work']:>10.2f}")
    print(f"{'end to end / stepping':<34} {med['this']['run'] / med['this']['stepping']:>10.2f} "
          f"{med['baseline']['run'] / med['baseline']['stepping']:>13.2f}")

if __name__ == "__main__":
    main()
