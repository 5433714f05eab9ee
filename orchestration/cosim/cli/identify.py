"""``cosim identify LOOP.csv``: fit eq. 26 elastic elements to a measured force-displacement loop."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from cosim.cli.common import check_outputs, err
from cosim.exit_codes import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_OK

__all__ = ["add_parser", "command"]


def _report(result, source: str) -> str:
    lines = [f"{source}: {len(result.elements)} element(s) fitted over samples {result.window[0]}.."
             f"{result.window[1]} ({result.n_reversals} reversals)",
             f"{'element':>8} {'k_c (N/m)':>12} {'Delta (mm)':>11} {'f_CC (N)':>9}"]
    for i, el in enumerate(result.elements, start=1):
        lines.append(f"{i:>8} {el.k:>12.6g} {el.delta * 1e3:>11.5g} {el.f_cc:>9.5g}")
    bound = "sum f_CCi" if len(result.friction) == 1 else "f_CCi"
    lines += [f"sum f_CCi = {result.f_cc_total:.5g} N ({bound} <= "
              f"{', '.join(f'{v:.5g}' for v in result.friction)} N; measured Coulomb level "
              f"{result.friction_measured:.5g} N); offset {result.offset:.4g} N",
              f"loop area: measured {result.area_measured:.6g} J, model {result.area_model:.6g} J "
              f"(ratio {result.area_ratio:.4f}, passivity needs <= 1); rms residual {result.rms:.4g} N"]
    return "\n".join(lines)


def command(args) -> int:
    """Run ``cosim identify``; exit 2 for a bad loop file or option."""
    from cosim.teleop.identify import IdentifyError, fit_loop, parameter_overrides, read_loop
    bad = check_outputs((args.output, "--output", False))
    if bad is not None:
        return bad
    try:
        loop = read_loop(args.loop, args.x_column, args.f_column)
        friction = None
        if args.friction is not None:
            try:
                friction = [float(v) for v in args.friction.split(",")]
            except ValueError:
                raise IdentifyError(f"--friction {args.friction!r}: give numbers (N), comma separated") from None
        result = fit_loop(loop.q, loop.f, args.elements, friction, args.min_delta)
    except IdentifyError as exc:
        msg = str(exc)
        err(f"error: {msg if msg.startswith(str(args.loop)) else f'{args.loop}: {msg}'}")
        return EXIT_BAD_INPUT
    print(_report(result, loop.source))
    overrides = parameter_overrides(result, args.component)
    out = Path(args.output)
    try:
        out.write_text(json.dumps(overrides, indent=2) + "\n")
    except OSError as exc:              # a full disk: name the file
        err(f"error: {out}: cannot write it: {exc.strerror or exc}")
        out.unlink(missing_ok=True)
        return EXIT_FAILED
    sets = " ".join(f"--set {args.component}.{k}={v!r}" for k, v in overrides[args.component].items())
    print(f"wrote {out} (topology parameter overrides); use them with\n  cosim run TOPOLOGY {sets}")
    return EXIT_OK


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``cosim identify LOOP.csv`` (exit 0 done, 2 bad input)."""
    p = subparsers.add_parser(
        "identify", help="fit friction-compensator elements (eq. 10, 26) to a force-displacement loop",
        description="Fit N single-state elastic elements with linear springs to a measured force-displacement "
                    "loop under the passivity constraints (sum f_CCi <= the friction, model loop area <= "
                    "measured area); print them and write topology parameter overrides.")
    p.add_argument("loop", metavar="LOOP.csv", help="CSV with a header, e.g. results.csv of "
                                                    "'cosim run identification'")
    p.add_argument("--elements", type=int, default=2, metavar="N", help="number of elements, 1-4 (default 2)")
    p.add_argument("--friction", metavar="F[,F2,...]",
                   help="Coulomb bound (N): one total for sum f_CCi, or one per element (sorted by breakaway "
                        "distance); default: the loop's measured Coulomb level")
    p.add_argument("--min-delta", type=float, default=1e-6, metavar="M",
                   help="smallest breakaway distance (m), default 1e-6")
    p.add_argument("--x-column", default="joint.q1", metavar="C", help="displacement column (m), default joint.q1")
    p.add_argument("--f-column", default="controller.f_s", metavar="C",
                   help="force column (N), default controller.f_s")
    p.add_argument("--component", default="compensator", metavar="NAME",
                   help="component name in the overrides (default compensator)")
    p.add_argument("-o", "--output", default="topology_params.json", metavar="FILE",
                   help="overrides JSON (default topology_params.json)")
    p.set_defaults(func=command)
    return p
