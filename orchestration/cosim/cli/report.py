"""``cosim report [-o DIR] [--quick] [--only PARTS]``: the paper's figures and claims, regenerated."""

from __future__ import annotations

import argparse
from pathlib import Path

from cosim.cli.common import check_outputs, err
from cosim.exit_codes import EXIT_BAD_INPUT
from cosim.teleop.reproduction.report import DEFAULT_OUT, PARTS

__all__ = ["add_parser", "command"]



def command(args: argparse.Namespace) -> int:
    """Run ``cosim report``; the exit code of :func:`cosim.teleop.reproduction.report.make_report`."""
    from cosim.teleop.reproduction.report import make_report, parse_only
    try:
        only = parse_only(args.only)
    except ValueError as exc:
        err(f"error: {exc}")
        return EXIT_BAD_INPUT
    bad = check_outputs((args.output, "--output", True))
    if bad is not None:
        return bad
    return make_report(Path(args.output), quick=args.quick, only=only)


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``cosim report [-o DIR] [--quick] [--only fig8,fig9,theorem1]``."""
    p = subparsers.add_parser(
        "report", help="regenerate the paper's figures (Fig. 8, Fig. 9, Theorem I map) and judge its claims",
        description="Co-simulate every reproduction, write the PNGs, report.json and report.md into DIR. "
                    "Exit 0 when every claim holds, 1 when one fails, 2 bad input, 3 when a part crashed.")
    p.add_argument("-o", "--output", default=str(DEFAULT_OUT), metavar="DIR",
                   help=f"output folder (default {DEFAULT_OUT}; the docs use docs/figures)")
    p.add_argument("--quick", action="store_true", help="shorter runs and coarser grids (each part says how)")
    p.add_argument("--only", metavar="PARTS", default=None,
                   help="comma-separated parts to run: " + ",".join(x.name for x in PARTS))
    p.set_defaults(func=command)
    return p
