"""``cosim check TOPOLOGY...``: run each topology and judge every passivity entry (JUnit report)."""

from __future__ import annotations

from pathlib import Path

from cosim.cli.common import (add_overrides, check_outputs, err, fmt, load_system, progress_wanted,
                              report_problems)
from cosim.exit_codes import EXIT_ACTIVE, EXIT_BAD_INPUT, EXIT_FAILED, EXIT_OK, most_severe
from cosim.cli.run import failure_text, interrupted_text

__all__ = ["add_parser", "command"]


def _check_one(args, topology: str, out_root: Path | None):
    """(exit code, junit Suite) of one topology (:func:`cosim.api.check`)."""
    from cosim.api import check
    from cosim.engine.errors import ConfigurationError
    from cosim.engine.formats.junit import Case, Suite
    from cosim.engine.structure.topology import TopologyError
    try:
        system = load_system(args, topology)
    except TopologyError as exc:
        report_problems(exc)
        text = "\n".join(str(p) for p in exc.problems)
        return EXIT_BAD_INPUT, Suite(str(topology), [Case("load", f"cosim.{Path(topology).stem}",
                                                          error=f"bad input: {len(exc.problems)} problem(s)",
                                                          details=text)])
    classname = f"cosim.{system.name}"
    out_dir = out_root / system.name if out_root is not None else None
    try:
        result = check(system, out=out_dir, progress=progress_wanted(args))
    except ConfigurationError as exc:
        err(f"{system.name}: error: {exc}")
        return EXIT_BAD_INPUT, Suite(system.name, [Case("load", classname, error=str(exc))])
    suite = Suite(system.name, time=result.wall_time)
    if result.status == "interrupted":
        from cosim.engine.interrupt import exit_code
        err(f"{system.name}: {interrupted_text(result)}")
        return exit_code(result.signal), suite
    if result.status != "ok":
        err(f"{system.name}: {failure_text(result)}")
        names = [p.name for p in system.passivity] or ["run"]
        suite.cases = [Case(n, classname, result.wall_time, error=str(result.error)) for n in names]
        return EXIT_FAILED, suite
    code = EXIT_OK
    if not system.passivity:
        print(f"{system.name}: no passivity entries to check")
    for spec in system.passivity:
        case, passed = _passivity_case(system, spec.name, result, classname)
        suite.cases.append(case)
        code = code if passed else EXIT_ACTIVE
    return code, suite


def _passivity_case(system, name: str, result, classname: str):
    from cosim.engine.formats.junit import Case
    p = result.passivity.get(name, {})
    passed = result.verdicts.get(name) == "passive"
    text = (f"{'PASS' if passed else 'FAIL'}  {system.name}.{name}: min margin "
            f"{fmt(p.get('min_margin'), '.4e')} J at t = {fmt(p.get('t_min'), '.6g')} s "
            f"(e0 = {fmt(p.get('e0'), '.4e')} J)")
    print(text)
    props = {"min_margin": p.get("min_margin"), "t_min": p.get("t_min"), "e0": p.get("e0")}
    failure = None if passed else f"active: min margin {fmt(p.get('min_margin'), '.4e')} J < 0"
    return Case(name, classname, result.wall_time, failure=failure, details=text,
                properties=props), passed


def command(args) -> int:
    """Run ``cosim check``; the most severe outcome's exit code."""
    from cosim.engine.formats.junit import write_junit
    from cosim.engine.interrupt import requested
    bad = check_outputs((args.output, "--output", True), (args.junit, "--junit", False))
    if bad is not None:                 # before any FMU loads
        return bad
    suites, codes = [], []
    out_root = Path(args.output) if args.output else None     # None: no file is written
    for topology in args.topologies:
        code, suite = _check_one(args, topology, out_root)
        suites.append(suite)
        codes.append(code)
        if requested() is not None:
            return code             # a stop signal: no report, the signal's exit code
    if args.junit:
        write_junit(args.junit, suites)
    return most_severe(codes)


def add_parser(sub) -> None:
    """Register ``cosim check``."""
    p = sub.add_parser("check", help="run topologies and judge every passivity entry")
    p.add_argument("topologies", nargs="+", metavar="TOPOLOGY")
    p.add_argument("--junit", metavar="FILE", help="write a JUnit XML report")
    p.add_argument("-o", "--output", metavar="DIR",
                   help="keep each run's files in DIR/NAME (default: none are written)")
    add_overrides(p)
    p.set_defaults(func=command)
