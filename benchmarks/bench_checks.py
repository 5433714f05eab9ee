"""Cost of the per-step checks a verdict rests on: the non-finite guard and the coupling error bound.

Usage::

    /tmp/venv/bin/python benchmarks/bench_checks.py [--repeat 11] [--topology teleop_foam]
                                                     [--clock wall|cpu]

Contenders, interleaved run after run (:func:`_common.alternate`), each the
stepping loop only (``RunResult.wall_time``), recording on:

* ``engine``: :func:`cosim.engine.execution.simulate` as shipped: per step the
  :class:`~cosim.engine.observer.finite.FiniteGuard` (one sum over the bus) and
  the :class:`~cosim.engine.observer.verdict.CouplingErrorObserver` (one
  closure call) next to the FMU step, the energy books and the recording;
* ``engine without the checks``: the same with the guard's per-step call
  replaced by the C builtin ``max`` on ``(n, t)`` (a call that does no Python
  work) and the coupling error observer not called at all.

Their difference over the number of base steps is what the checks add per step
(us/step), their ratio what they cost the run. ``--clock cpu`` times the loops
with this thread's CPU time (bench_engine.py's option), so that preemption by
other processes does not enter the numbers. Nothing here asserts a time.
"""

from __future__ import annotations

import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import alternate, clocked_setup, engine_run  # noqa: E402


def without_checks(system):
    """One recording run with the guard's per-step work and the bound's call taken out."""
    import cosim.engine.execution as execution
    from cosim.engine.observer.verdict import CouplingErrorObserver
    real_guard, real_start = execution.FiniteGuard, CouplingErrorObserver.start

    class NoGuard(real_guard):
        def __init__(self, bus):
            super().__init__(bus)
            self.observe = max          # C call, no Python frame: (n, t) -> t

    execution.FiniteGuard = NoGuard
    CouplingErrorObserver.start = lambda self: None
    try:
        return engine_run(system, record=True).wall_time
    finally:
        execution.FiniteGuard, CouplingErrorObserver.start = real_guard, real_start


def main(argv=None) -> int:
    """Run the comparison and print the table."""
    args, system, n_steps = clocked_setup(__doc__.splitlines()[0], 11, argv)
    ex = system.experiment
    contenders = {
        "engine": lambda: engine_run(system, record=True).wall_time,
        "engine without the checks": lambda: without_checks(system),
    }
    engine_run(system, record=True)            # warm-up: FMU build cache, formatter child
    samples = alternate(contenders, args.repeat)
    base = statistics.median(samples["engine without the checks"])
    print(f"{args.topology}: {n_steps} base steps of {ex.step:g} s, {args.repeat} interleaved "
          f"runs each, {args.clock} clock (medians)")
    print(f"{'contender':<28} {'median s':>9} {'min s':>9} {'ratio':>7} {'us/step':>8}")
    for name, xs in samples.items():
        m = statistics.median(xs)
        print(f"{name:<28} {m:9.4f} {min(xs):9.4f} {m / base:7.4f} {m / n_steps * 1e6:8.2f}")
    full = statistics.median(samples["engine"])
    print(f"the checks add {(full - base) / n_steps * 1e6:.2f} us/step "
          f"({(full / base - 1) * 100:+.1f} % of the stepping loop)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
