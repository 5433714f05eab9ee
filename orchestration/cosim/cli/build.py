"""``cosim build``: build (or find up to date) the built-in FMUs."""

from __future__ import annotations

from cosim.cli.common import check_outputs, err
from cosim.exit_codes import EXIT_FAILED, EXIT_OK

__all__ = ["add_parser", "command"]


def command(args) -> int:
    """Run ``cosim build``; exit 3 when a build failed."""
    from cosim.teleop import builtin
    bad = check_outputs((args.output, "--output", True))
    if bad is not None:
        return bad
    try:
        paths = builtin.build_all(args.output, force=args.force)
    except builtin.BuildError as exc:
        err(f"error: build failed: {exc}")
        return EXIT_FAILED
    for name, path in paths.items():
        print(f"{name:22s} {path}")
    return EXIT_OK


def add_parser(sub) -> None:
    """Register ``cosim build``."""
    p = sub.add_parser("build", help="build (or find up to date) the built-in FMUs",
                       description="Build the built-in FMUs (the six teleoperator parts and the "
                                   "SignalSum helper) into the FMU cache: $COSIM_FMU_DIR or "
                                   "~/.cache/cosim/fmus (a relative -o or $COSIM_FMU_DIR taken "
                                   "against the current directory). Other commands build missing "
                                   "or stale ones themselves, saying 'building FMU NAME (k/n)...' "
                                   "on stderr with the time each took. The FMUs' self-starting "
                                   "binary is compiled with the system C compiler; without one "
                                   "a warning, and the FMUs load only into Python hosts "
                                   "(docs/fmus.md).")
    p.add_argument("-o", "--output", metavar="DIR", help="build folder (default: the FMU cache)")
    p.add_argument("--force", action="store_true", help="rebuild even if up to date")
    p.set_defaults(func=command)
