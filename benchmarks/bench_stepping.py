"""Stepping time of ``cosim run``, this checkout against a baseline installation, side by side.

Each contender is a ``cosim`` executable with its own FMU cache. The script runs
``cosim run TOPOLOGY -o DIR [ARGS]`` with each, alternating run after run (so drift
of a shared machine hits both), reads the stepping time the run reports
(``summary.json``'s ``wall_time``, s) and prints the medians and the ratio
this / baseline. ``--clock cpu`` runs each contender's CLI in its own Python with the
engine's loop clock set to the stepping thread's CPU time (``time.thread_time``), so
``wall_time`` is then the CPU time of the stepping, which a loaded machine disturbs less.
Nothing here asserts a time.

Usage::

    python benchmarks/bench_stepping.py --baseline /path/to/other/venv/bin/cosim \\
        --baseline-fmus /path/to/its/fmu/cache --repeat 7 [--args "--algorithm jacobi"] \
        [--clock cpu]
"""

from __future__ import annotations

import json
import os
import shlex
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from _common import parser


#: ``python -c`` text: the CLI with the engine's loop clock on the thread's CPU time.
_CPU_CLI = ("import sys, time, types; import cosim.engine.execution as ex; "
            "ex._time = types.SimpleNamespace(**{k: getattr(time, k) for k in dir(time) "
            "if not k.startswith('_')}); ex._time.perf_counter = time.thread_time; "
            "from cosim.cli import main; sys.argv[0] = 'cosim'; sys.exit(main())")


def _stepping(cosim: str, fmus: str | None, topology: str, args: list[str], out: Path,
              cpu: bool = False) -> float:
    """One run's ``wall_time`` (s; with ``cpu`` the stepping thread's CPU time)."""
    env = dict(os.environ)
    if fmus:
        env["COSIM_FMU_DIR"] = fmus
    head = [str(Path(cosim).with_name("python")), "-c", _CPU_CLI] if cpu else [cosim]
    subprocess.run([*head, "run", topology, "-o", str(out), *args], env=env, check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return float(json.loads((out / "summary.json").read_text())["wall_time"])


def main() -> None:
    p = parser(__doc__, repeat=7)
    p.add_argument("--baseline", required=True, help="the baseline's cosim executable")
    p.add_argument("--baseline-fmus", default=None, help="COSIM_FMU_DIR for the baseline")
    p.add_argument("--this", default=str(Path(sys.executable).with_name("cosim")),
                   help="this checkout's cosim executable (default: beside this Python)")
    p.add_argument("--fmus", default=os.environ.get("COSIM_FMU_DIR"),
                   help="COSIM_FMU_DIR for this checkout (default: the environment's)")
    p.add_argument("--args", default="", help="more arguments of cosim run, one string")
    p.add_argument("--clock", choices=("wall", "cpu"), default="wall",
                   help="stepping by the wall clock (default) or the stepping thread's CPU time")
    a = p.parse_args()
    args = shlex.split(a.args) + (["--stop", str(a.stop)] if a.stop is not None else [])
    times: dict[str, list[float]] = {"this": [], "baseline": []}
    with tempfile.TemporaryDirectory() as tmp:
        for who, cosim, fmus in (("this", a.this, a.fmus), ("baseline", a.baseline, a.baseline_fmus)):
            _stepping(cosim, fmus, a.topology, args, Path(tmp) / f"warm-{who}", a.clock == "cpu")   # FMU caches built
        for i in range(a.repeat):
            for who, cosim, fmus in (("this", a.this, a.fmus),
                                     ("baseline", a.baseline, a.baseline_fmus)):
                times[who].append(_stepping(cosim, fmus, a.topology, args, Path(tmp) / f"{who}{i}",
                                            a.clock == "cpu"))
    med = {k: statistics.median(v) for k, v in times.items()}
    print(f"cosim run {a.topology} {' '.join(args)}: stepping (summary.json wall_time, "
          f"{a.clock} clock), median of {a.repeat} alternating runs")
    for k, v in times.items():
        print(f"  {k:9s} {med[k]:.4f} s   ({', '.join(f'{x:.3f}' for x in v)})")
    print(f"  ratio this/baseline {med['this'] / med['baseline']:.3f}")


if __name__ == "__main__":
    main()
