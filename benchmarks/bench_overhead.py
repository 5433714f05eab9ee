"""Engine overhead against the floor (target: engine <= 1.25 x floor) and the RTF (target >= 20).

Usage::

    /tmp/venv/bin/python benchmarks/bench_overhead.py [--repeat 7] [--topology teleop_foam]

Contenders, interleaved run after run, each the stepping loop only (setup,
FMU loading and initialisation excluded, as ``RunResult.wall_time``):

* ``floor``: the engine's FMU calls (set, doStep, get; same value
  references, same components due at each base step) from a bare Python
  loop on preallocated ctypes buffers, no status checks, no recording
  (:func:`_common.floor_run`);
* ``engine, recording off``: :func:`cosim.engine.execution.simulate` with
  ``record=False`` (bond energies and passivity still observed);
* ``engine, recording on``: as ``cosim run`` (``results.csv`` and
  ``energy.csv`` streamed, one flush per row).

Prints the medians, the ratios to the floor and the real-time factor
``sim_time / median wall``.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import alternate, engine_run, floor_run, parser, print_report  # noqa: E402


def main(argv=None) -> int:
    """Run the comparison and print the table."""
    args = parser(__doc__.splitlines()[0]).parse_args(argv)
    from cosim.engine.structure.topology import load_topology
    system = load_topology(args.topology, stop=args.stop)
    ex = system.experiment
    sim = ex.stop - ex.start
    contenders = {
        "floor (bare ctypes loop)": lambda: floor_run(system),
        "engine, recording off": lambda: engine_run(system, record=False).wall_time,
        "engine, recording on": lambda: engine_run(system, record=True).wall_time,
    }
    engine_run(system, record=False)           # warm-up: FMU build cache, imports
    samples = alternate(contenders, args.repeat)
    print_report(f"{args.topology}: {sim:g} s simulated, base step {ex.step:g} s, "
                 f"{args.repeat} runs each (medians)", samples, sim, floor="floor (bare ctypes loop)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
