"""Engine overhead per macro step in absolute terms: (engine - floor) / N, recording off and on.

Usage::

    /tmp/venv/bin/python benchmarks/bench_engine.py [--repeat 9] [--topology teleop_foam]
                                                     [--clock wall|cpu]

Contenders, interleaved run after run (:func:`_common.alternate`), each the
stepping loop only (as ``RunResult.wall_time``):

* ``floor``: the same FMI calls from a bare ctypes loop
  (:func:`_common.floor_run`);
* ``engine, recording off`` and ``engine, recording on``:
  :func:`cosim.engine.execution.simulate` (bond energies and passivity observed in
  both; ``results.csv`` and ``energy.csv`` streamed in the second);
* ``floor, recording bus``: the floor reading the recorded-only outputs too
  (:func:`floor_recording_bus`).

The FMUs' own cost is in the floor, so ``(engine - floor) / N`` is what the
engine adds per base step (us/step). ``--clock cpu`` times the loops with
this thread's CPU time instead of the wall clock: on a machine shared with
other processes, preemption then no longer enters the numbers (but the
formatter child's work on the other core does not either).
Prints medians and the ratio to the floor; nothing here asserts a time.
"""

from __future__ import annotations

import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import alternate, clocked_setup, engine_run, floor_run  # noqa: E402


def floor_recording_bus(system) -> float:
    """:func:`_common.floor_run` on the bus of a recording run (its floor definition unchanged).

    Recording adds the recorded-only outputs to what every FMU's
    ``fmi2GetReal`` returns (values the FMU computes, part of the FMUs' cost);
    this floor reads them too, so ``engine, recording on`` minus it is the
    engine's own recording cost.
    """
    import cosim.engine.execution as execution
    real = execution.RunOptions

    def recording(*args, **kw):
        kw["record"] = True
        return real(*args, **kw)

    execution.RunOptions = recording
    try:
        return floor_run(system)
    finally:
        execution.RunOptions = real


def main(argv=None) -> int:
    """Run the comparison and print the table."""
    args, system, n_steps = clocked_setup(__doc__.splitlines()[0], 9, argv)
    ex = system.experiment
    contenders = {
        "floor (bare ctypes loop)": lambda: floor_run(system),
        "engine, recording off": lambda: engine_run(system, record=False).wall_time,
        "engine, recording on": lambda: engine_run(system, record=True).wall_time,
        "floor, recording bus": lambda: floor_recording_bus(system),
    }
    engine_run(system, record=True)            # warm-up: FMU build cache, formatter child
    samples = alternate(contenders, args.repeat)
    floor = statistics.median(samples["floor (bare ctypes loop)"])
    print(f"{args.topology}: {n_steps} base steps of {ex.step:g} s, {args.repeat} interleaved "
          f"runs each, {args.clock} clock (medians)")
    print(f"{'contender':<28} {'median s':>9} {'min s':>9} {'x floor':>8} {'us/step':>8} "
          f"{'over floor':>11}")
    for name, xs in samples.items():
        m = statistics.median(xs)
        print(f"{name:<28} {m:9.4f} {min(xs):9.4f} {m / floor:8.3f} {m / n_steps * 1e6:8.2f} "
              f"{(m - floor) / n_steps * 1e6:8.2f} us")
    on = statistics.median(samples["engine, recording on"])
    floor_rec = statistics.median(samples["floor, recording bus"])
    print(f"engine's own recording cost (recording on - floor on the recording bus): "
          f"{(on - floor_rec) / n_steps * 1e6:.2f} us/step")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
