"""The model fast paths against the general code, interleaved in one process (issue 8).

Usage::

    /tmp/venv/bin/python benchmarks/bench_fast_paths.py [--repeat 5] [--profile]

The built-in FMUs run in this process and import this process's
``teleop_models``, so the general code can be switched back in for a run:
``general`` = ``TendonJoint`` built without its specialised linear-Coulomb
loop (``_fast_path_applies`` patched to False: every sub-step through
``TendonJoint._substep``) and ``FrictionCompensator`` re-evaluating its
eq. 10 preview at every read (memo dropped before each ``_preview``; this
adds one Python call per preview, about 0.1 us, to the general contender).
Both give byte-identical ``results.csv`` (``tests/test_fast_paths.py``).

Contenders, interleaved run after run (stepping wall time, medians):
engine with recording on and off, each with the fast and the general code.
``--profile`` also prints :mod:`profile_calls`' per-call table for each.
"""

from __future__ import annotations

import contextlib
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import alternate, engine_run, parser, print_report  # noqa: E402


@contextlib.contextmanager
def general_code():
    """Within: new TendonJoint instances take the general path, the compensator no memo."""
    import teleop_models.tendon_joint as tj
    from teleop_models.compensator import FrictionCompensator
    applies, preview = tj._fast_path_applies, FrictionCompensator._preview

    def unmemoised(self):
        self._memo = None
        return preview(self)
    tj._fast_path_applies = lambda *laws: False
    FrictionCompensator._preview = unmemoised
    try:
        yield
    finally:
        tj._fast_path_applies = applies
        FrictionCompensator._preview = preview


def main(argv=None) -> int:
    """Run the comparison and print the table."""
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--profile", action="store_true", help="also print per-call tables")
    args = p.parse_args(argv)
    from cosim.engine.structure.topology import load_topology
    system = load_topology(args.topology, stop=args.stop)
    ex = system.experiment

    def general(record: bool) -> float:
        with general_code():
            return engine_run(system, record=record).wall_time
    contenders = {
        "fast, recording off": lambda: engine_run(system, record=False).wall_time,
        "general, recording off": lambda: general(False),
        "fast, recording on": lambda: engine_run(system, record=True).wall_time,
        "general, recording on": lambda: general(True),
    }
    engine_run(system, record=False)           # warm-up
    samples = alternate(contenders, args.repeat)
    print_report(f"{args.topology}: {ex.stop - ex.start:g} s simulated, {args.repeat} runs each "
                 f"(medians)", samples, ex.stop - ex.start, floor="general, recording on")
    if args.profile:
        import profile_calls
        extra = ["--topology", args.topology] + (["--stop", str(args.stop)] if args.stop else [])
        print("\nper call, fast code:")
        profile_calls.main(extra)
        print("\nper call, general code:")
        with general_code():
            profile_calls.main(extra)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
