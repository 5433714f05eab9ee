"""Recording to memory (``cosim.run`` without ``out``) against recording to CSV files (``cosim run``).

Usage::

    .venv/bin/python benchmarks/bench_api.py [--repeat 7] [--topology teleop_foam] [--stop T]

Contenders, interleaved run after run, on the same loaded system:

* ``CSV files``: :func:`cosim.engine.execution.simulate` into a folder, as
  ``cosim run`` (``results.csv`` and ``energy.csv`` complete on disk when
  the loop ends; summary not written);
* ``memory``: the same with no folder and ``memory=True``, as ``cosim.run``;
* ``recording off``: neither (the energy books only), the floor of both.

Printed per contender: the median stepping-loop time (``RunResult.wall_time``;
for memory it includes making the two tables, which happens as the rows come),
and the median of the whole call (setup, FMU loading and initialisation
included; for memory also reading ``results`` and ``energy``).
"""

from __future__ import annotations

import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import alternate, median_table, parser  # noqa: E402


def main(argv=None) -> int:
    """Run the comparison and print the tables."""
    args = parser(__doc__.splitlines()[0], repeat=7).parse_args(argv)
    from cosim.engine.execution import RunOptions, simulate
    from cosim.engine.structure.topology import load_topology
    system = load_topology(args.topology, stop=args.stop)
    loop: dict[str, list[float]] = {}

    def timed(name: str, options_of):
        def run() -> float:
            out = Path(tempfile.mkdtemp(prefix="bench_api_"))
            try:
                t0 = time.perf_counter()
                r = simulate(system, options_of(out))
                if r.recording is not None:
                    r.recording.results(), r.recording.energy()
                total = time.perf_counter() - t0
            finally:
                shutil.rmtree(out, ignore_errors=True)
            if not r.ok:
                raise RuntimeError(f"{name}: {r.error}")
            loop.setdefault(name, []).append(r.wall_time)
            return total
        return run

    contenders = {
        "CSV files (cosim run)": timed("CSV files (cosim run)",
                                       lambda out: RunOptions(out_dir=out, write_summary=False)),
        "memory (cosim.run)": timed("memory (cosim.run)",
                                    lambda out: RunOptions(out_dir=None, memory=True)),
        "recording off": timed("recording off", lambda out: RunOptions(out_dir=None, record=False)),
    }
    contenders["CSV files (cosim run)"]()        # warm-up: imports, FMU cache, formatter child
    loop.clear()
    whole = alternate(contenders, args.repeat)
    ex = system.experiment
    print(f"{args.topology}: {ex.stop - ex.start:g} s simulated, base step {ex.step:g} s, "
          f"{args.repeat} runs each, interleaved")
    print("\nstepping loop (RunResult.wall_time)")
    print(median_table(loop, floor="CSV files (cosim run)"))
    print("\nwhole call (setup, run, tables)")
    print(median_table(whole, floor="CSV files (cosim run)"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
