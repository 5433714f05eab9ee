"""Shared helpers of the benchmark scripts (not a test: nothing here asserts a time).

Every script measures its contenders side by side in one process, alternating
them run after run (so drift of a shared 2-core machine hits all of them), and
prints medians of ``--repeat`` runs and their ratios.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from ctypes import c_double
from pathlib import Path
from typing import Callable

__all__ = ["median_table", "parser", "engine_run", "floor_run", "Timer", "alternate"]


def parser(doc: str, repeat: int = 5) -> argparse.ArgumentParser:
    """Common command line: ``--repeat`` (>= 5 runs for a median), ``--topology``, ``--stop``."""
    p = argparse.ArgumentParser(description=doc)
    p.add_argument("--repeat", type=int, default=repeat, help="runs per contender (median)")
    p.add_argument("--topology", default="teleop_foam", help="shipped topology or a path")
    p.add_argument("--stop", type=float, default=None, help="override experiment.stop (s)")
    return p


class Timer:
    """``with Timer() as t: ...``; ``t.s`` is the elapsed wall time (s)."""

    def __enter__(self):
        self._t0 = time.perf_counter()
        return self

    def __exit__(self, *exc):
        self.s = time.perf_counter() - self._t0


def median_table(samples: dict[str, list[float]], floor: str | None = None,
                 unit: str = "s") -> str:
    """Text table: contender, median, min, max and (if ``floor``) median ratio to it."""
    rows = [f"{'contender':<34} {'median ' + unit:>12} {'min':>10} {'max':>10}"
            + (f" {'x ' + floor:>14}" if floor else "")]
    ref = statistics.median(samples[floor]) if floor else None
    for name, xs in samples.items():
        m = statistics.median(xs)
        line = f"{name:<34} {m:12.4f} {min(xs):10.4f} {max(xs):10.4f}"
        if ref:
            line += f" {m / ref:14.3f}"
        rows.append(line)
    return "\n".join(rows)


def engine_run(system, record: bool, out_dir: Path | None = None):
    """One :func:`cosim.engine.execution.simulate` run; returns the ``RunResult`` (wall_time = loop only)."""
    from cosim.engine.execution import RunOptions, simulate
    out = Path(out_dir or tempfile.mkdtemp(prefix="bench_"))
    result = simulate(system, RunOptions(out_dir=out, record=record, write_summary=False))
    if not result.ok:
        raise RuntimeError(f"engine run failed: {result.error}")
    return result


def floor_run(system) -> float:
    """Wall time (s) of the *floor*: the engine's own FMU calls from a bare loop.

    The system is set up and initialised by the engine (same FMUs, parameters,
    initial values, same value references per call), then stepped by a
    minimal Gauss-Seidel loop: per component due at step ``n`` (its step is a
    multiple ``m`` of the base step), copy its connected inputs from the
    preallocated ``c_double`` output buffer, then raw ``fmi2SetReal``,
    ``fmi2DoStep``, ``fmi2GetReal`` on preallocated ctypes arrays, through the
    same untyped function pointers and ctypes arguments the engine uses
    (:meth:`cosim.engine.fmi.slave.FMUSlave.raw_real_calls`). No status checks, no
    observers, no recording. Only Real-only, loop-free systems with the
    Gauss-Seidel algorithm are supported (the shipped teleoperator topologies
    are).
    """
    from cosim.engine.execution import RunOptions, _Run
    tmp = Path(tempfile.mkdtemp(prefix="floor_"))
    run = _Run(system, RunOptions(out_dir=tmp, record=False, write_summary=False))
    try:
        alg = run.setup(tmp)
        run.initialize(alg)
        if any(e.block for e in alg.entries):
            raise ValueError("floor_run: systems with iterated algebraic loops are not supported")
        plan = []
        for u in alg.entries:
            raw = u.slave.raw_real_calls()
            if raw is None:
                raise ValueError(f"floor_run: {u.name} exchanges Integer/Boolean values")
            c, fset, nin, vin, pin, fstep, noset, fget, nout, vout, pout, _ = raw
            plan.append((u.m, tuple(u.copies), tuple(u.general), c, fset, vin, nin, pin, fstep,
                         noset, c_double(u.m * alg.h), fget, vout, nout, pout))
        Y, U = run.bus.Y, run.bus.U
        start, h, N = alg.start, alg.h, alg.n_steps
        tv = c_double()
        t0 = time.perf_counter()
        for n in range(N):
            tv.value = start + n * h
            for (m, copies, general, c, fset, vin, nin, pin, fstep, noset, hv, fget, vout, nout,
                 pout) in plan:
                if n % m:
                    continue
                for ui, yi in copies:
                    U[ui] = Y[yi]
                for ui, ys, g, o in general:
                    s_ = 0.0
                    for yi in ys:
                        s_ += Y[yi]
                    U[ui] = g * s_ + o
                if nin:
                    fset(c, vin, nin, pin)
                fstep(c, tv, hv, noset)
                if nout:
                    fget(c, vout, nout, pout)
        return time.perf_counter() - t0
    finally:
        run.close(None)


def alternate(contenders: dict[str, Callable[[], float]], repeat: int) -> dict[str, list[float]]:
    """Run each contender ``repeat`` times, interleaved; returns the samples per name."""
    samples: dict[str, list[float]] = {k: [] for k in contenders}
    for _ in range(repeat):
        for name, fn in contenders.items():
            samples[name].append(fn())
    return samples


def print_report(header: str, samples: dict[str, list[float]], sim_time: float, floor: str) -> None:
    """Print the median table (ratios to ``floor``) and each contender's real-time factor."""
    print(header)
    print(median_table(samples, floor=floor))
    print()
    width = max(len(name) for name in samples)
    for name, xs in samples.items():
        print(f"RTF {name:<{width}} {sim_time / statistics.median(xs):8.2f}")


def use_cpu_clock() -> None:
    """Make the floor's and the engine's loop timers read this thread's CPU time."""
    import types
    import cosim.engine.execution as execution
    clock = types.SimpleNamespace(**{k: getattr(time, k) for k in dir(time) if not k.startswith("_")})
    clock.perf_counter = time.thread_time
    execution._time = clock
    globals()["time"] = clock


def clocked_setup(doc: str, repeat: int, argv=None):
    """The command line of an engine-loop comparison (:func:`parser` and ``--clock wall|cpu``,
    applied): ``(args, system, n_steps)``, the system loaded with ``--stop``."""
    p = parser(doc, repeat=repeat)
    p.add_argument("--clock", choices=("wall", "cpu"), default="wall",
                   help="time the loops by the wall clock (default) or by this thread's CPU time")
    args = p.parse_args(argv)
    from cosim.engine.structure.topology import load_topology
    system = load_topology(args.topology, stop=args.stop)
    ex = system.experiment
    if args.clock == "cpu":
        use_cpu_clock()
    return args, system, round((ex.stop - ex.start) / ex.step)
