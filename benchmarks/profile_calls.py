"""Where the stepping time goes, per component and per FMI call (set, doStep, get).

Usage::

    /tmp/venv/bin/python benchmarks/profile_calls.py [--topology teleop_foam]

The system is set up and initialised by the engine, then stepped by a
Gauss-Seidel loop that times each component's ``fmi2SetReal``, ``fmi2DoStep``
and ``fmi2GetReal`` (the engine's untyped calls, ``FMUSlave.raw_real_calls``) with ``perf_counter``.
Prints microseconds per call and each component's share of the FMU time.
The timing itself adds about 0.1 us per call.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import parser  # noqa: E402

from ctypes import c_double  # noqa: E402


def main(argv=None) -> int:
    """Step once with timers around every call and print the table."""
    args = parser(__doc__.splitlines()[0]).parse_args(argv)
    from cosim.engine.execution import RunOptions, _Run
    from cosim.engine.structure.topology import load_topology
    system = load_topology(args.topology, stop=args.stop)
    tmp = Path(tempfile.mkdtemp(prefix="prof_"))
    run = _Run(system, RunOptions(out_dir=tmp, record=False, write_summary=False))
    pc = time.perf_counter
    acc: dict[str, list[float]] = {}
    try:
        alg = run.setup(tmp)
        run.initialize(alg)
        Y, U = run.bus.Y, run.bus.U
        start, h = alg.start, alg.h
        raws = [u.slave.raw_real_calls() for u in alg.entries]   # the engine's untyped calls
        tv, hvs = c_double(), [c_double(u.m * h) for u in alg.entries]
        for n in range(alg.n_steps):
            tv.value = start + n * h
            for u, raw, hv in zip(alg.entries, raws, hvs):
                if n % u.m:
                    continue
                c, fset, nin, vin, pin, fstep, noset, fget, nout, vout, pout, _ = raw
                for ui, yi in u.copies:          # the connections, as the floor moves them
                    U[ui] = Y[yi]
                for ui, ys, g, o in u.general:
                    s_ = 0.0
                    for yi in ys:
                        s_ += Y[yi]
                    U[ui] = g * s_ + o
                a = pc()
                fset(c, vin, nin, pin)
                b = pc()
                fstep(c, tv, hv, noset)
                c_ = pc()
                fget(c, vout, nout, pout)
                d = pc()
                r = acc.setdefault(u.name, [0.0, 0.0, 0.0, 0])
                r[0] += b - a
                r[1] += c_ - b
                r[2] += d - c_
                r[3] += 1
    finally:
        run.close(None)
    total = sum(a + b + c for a, b, c, _ in acc.values())
    print(f"{'component':<12} {'calls':>6} {'set us':>8} {'doStep us':>10} {'get us':>8} "
          f"{'total s':>8} {'share':>6}")
    for name, (a, b, c, k) in acc.items():
        print(f"{name:<12} {k:6d} {a / k * 1e6:8.2f} {b / k * 1e6:10.2f} {c / k * 1e6:8.2f} "
              f"{a + b + c:8.3f} {(a + b + c) / total:6.1%}")
    print(f"{'all':<12} {'':6} {'':8} {'':10} {'':8} {total:8.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
