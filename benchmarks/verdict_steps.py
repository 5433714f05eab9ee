"""Each shipped topology's passivity verdicts across a range of ``--step`` values.

Prints one row per (topology, step): the verdict of every entry, the base step, the
number of steps of the coarsest component, ``margin_lower`` and ``margin_upper``; then every
pair ``(h, h/10)`` whose verdicts disagree in the dangerous direction (passive at ``h``,
active at ``h/10``). docs/passivity.md quotes this table (the rule for a run too coarse
to carry a verdict). Not a test: nothing here asserts.

    python benchmarks/verdict_steps.py [--topology NAME ...] [--steps 4 0.4 ...]
"""

from __future__ import annotations

import argparse
import time

import cosim

SHIPPED = ("teleop_foam", "figure5", "teleop_foam_nocomp", "figure5_nocomp", "theorem1_broken",
           "theorem1_map")
STEPS = (4.0, 2.0, 1.0, 0.4, 0.2, 0.1, 0.04, 0.02, 0.01, 0.004, 0.002, 0.001, 0.0004, 0.0001)


def row(topology: str, step: float) -> dict | None:
    """One check at ``--step step``; None when the step does not fit the topology's span."""
    t0 = time.perf_counter()
    try:
        c = cosim.check(topology, step=step)
    except cosim.TopologyError:
        return None
    return {"topology": topology, "step": step, "wall": time.perf_counter() - t0,
            "status": c.status, "verdicts": dict(c.verdicts),
            "entries": {n: (p.get("margin_lower"), p.get("margin_upper"), p.get("steps_coarsest"))
                        for n, p in c.passivity.items()}}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--topology", nargs="*", default=list(SHIPPED))
    p.add_argument("--steps", nargs="*", type=float, default=list(STEPS))
    a = p.parse_args()
    rows = []
    for topology in a.topology:
        for step in a.steps:
            r = row(topology, step)
            if r is None:
                print(f"{topology:20s} --step {step:<8g} (not a whole number of steps: skipped)")
                continue
            rows.append(r)
            for name, (lo, up, n) in r["entries"].items():
                print(f"{topology:20s} --step {step:<8g} {name:12s} {r['verdicts'][name]:13s} "
                      f"coarsest steps {n!s:>6s}  L {lo!s:>24s}  U {up!s:>24s}  ({r['wall']:.1f} s)",
                      flush=True)
    flips = []
    by = {(r["topology"], r["step"]): r for r in rows}
    for (topology, h), r in by.items():
        fine = by.get((topology, round(h / 10, 12)))
        if fine is None:
            continue
        for name, v in r["verdicts"].items():
            if v == "passive" and fine["verdicts"].get(name) == "active":
                flips.append(f"{topology}.{name}: passive at --step {h:g}, active at {h / 10:g}")
    print(f"{len(flips)} pair(s) passive at h and active at h/10")
    for f in flips:
        print("  " + f)


if __name__ == "__main__":
    main()
