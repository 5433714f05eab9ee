"""The ``cosim`` command: run, check, build, inspect, graph and schema.

Exit codes (DESIGN.md's CLI contract):

* ``cosim run``: 0 done, 2 bad input, 3 simulation failed (partial results kept).
* ``cosim check``: 0 every passivity entry passive, 1 any active, 2 bad input,
  3 a simulation failed. With several topologies the code is the most severe
  outcome, in the order 2 > 3 > 1 > 0.
* ``cosim build``, ``inspect``, ``graph``, ``schema``: 0 done, 2 bad input,
  3 a build failed.

Bad input prints every problem (file, JSON path, message, suggestion) to
stderr, never a Python traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import warnings
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

from . import __version__
from .topology import TopologyError, load_schema, load_topology, shipped_topologies

__all__ = ["main", "build_parser", "EXIT_OK", "EXIT_ACTIVE", "EXIT_BAD_INPUT", "EXIT_FAILED",
           "DEFAULT_TOPOLOGY"]

EXIT_OK, EXIT_ACTIVE, EXIT_BAD_INPUT, EXIT_FAILED = 0, 1, 2, 3
#: What ``cosim run`` runs without a TOPOLOGY: the teleoperator probing foam.
DEFAULT_TOPOLOGY = "teleop_foam"


# --------------------------------------------------------------------------- output helpers
def _err(text: str) -> None:
    print(text, file=sys.stderr)


def _report_problems(exc: TopologyError) -> int:
    n = len(exc.problems)
    _err(f"error: {n} problem{'s' if n != 1 else ''} in the input:")
    for p in exc.problems:
        _err(f"  {p}")
    return EXIT_BAD_INPUT


def _fmt(x, spec: str = ".4g", none: str = "-") -> str:
    if x is None:
        return none
    if isinstance(x, bool):
        return "yes" if x else "NO"
    try:
        return format(float(x), spec)
    except (TypeError, ValueError):
        return str(x)


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    widths = [max(len(str(r[i])) for r in [header, *rows]) for i in range(len(header))]
    line = lambda r: "  ".join(str(c).ljust(w) for c, w in zip(r, widths)).rstrip()
    return "\n".join([line(header), line(["-" * w for w in widths]), *map(line, rows)])


def _load(args, topology: str):
    """The System of a topology.json / shipped name, an SSP (``.ssp``, ``.ssd`` or
    unzipped folder) or an ``OspSystemStructure.xml`` (file or folder), with the
    command-line overrides; ``--energy`` is the SSP/OSP energy side file."""
    kw = dict(stop=getattr(args, "stop", None), step=getattr(args, "step", None),
              algorithm=getattr(args, "algorithm", None),
              sets=getattr(args, "set", None) or ())
    energy = getattr(args, "energy", None)
    from .import_osp import is_osp, load_osp
    from .import_ssp import is_ssp, load_ssp
    if is_ssp(topology):
        return load_ssp(topology, energy=energy, **kw)
    if is_osp(topology):
        return load_osp(topology, energy=energy, **kw)
    if energy is not None:
        from .topology import Problem
        raise TopologyError([Problem("--energy", "--energy is for .ssp and "
                                     "OspSystemStructure.xml inputs; a topology.json holds its "
                                     "own bonds, passivity and outputs", None,
                                     "put the sections into the topology file")])
    return load_topology(topology, **kw)


# --------------------------------------------------------------------------- simulation
@dataclass
class _Outcome:
    """A run's result, or why there is none."""

    result: object | None = None     # cosim.execution.RunResult
    bad_input: str | None = None     # a ConfigurationError found by the engine


def _simulate(system, out_dir: Path, progress: bool) -> _Outcome:
    from .errors import ConfigurationError, CosimError
    from .execution import RunOptions, RunResult, simulate
    try:
        return _Outcome(simulate(system, RunOptions(out_dir=out_dir, progress=progress)))
    except ConfigurationError as exc:
        return _Outcome(bad_input=str(exc))
    except CosimError as exc:       # an engine that raises instead of returning "failed"
        return _Outcome(RunResult("failed", exc, system.experiment.start, 0.0, 0.0, 0.0))


def _units(system) -> dict[str, str]:
    from .topology import model_description
    units = {}
    for name, comp in system.components.items():
        try:
            md = model_description(comp.fmu)
        except Exception:  # units only decorate the plots
            continue
        for v in md.modelVariables:
            unit = v.unit or getattr(v.declaredType, "unit", None)
            if unit:
                units[f"{name}.{v.name}"] = unit
    return units


def _summary_text(system, result) -> str:
    ex = system.experiment
    head = (f"{system.name}: {result.status}, {_fmt(result.sim_time)} s simulated in "
            f"{_fmt(result.wall_time, '.3g')} s wall (RTF {_fmt(result.rtf, '.3g')}), "
            f"{ex.algorithm}, base step {_fmt(ex.step)} s")
    parts = [head]
    if result.passivity:
        rows = [[name, _fmt(p.get("passed")), _fmt(p.get("min_margin"), ".4e"),
                 _fmt(p.get("t_min"), ".6g"), _fmt(p.get("e0"), ".4e")]
                for name, p in result.passivity.items()]
        parts.append(_table(["passivity", "passive", "min margin (J)", "t_min (s)", "e0 (J)"], rows))
    if result.bonds:
        rows = [[name, _fmt(b.get("energy"), ".4e"), _fmt(b.get("residual"), ".4e")]
                for name, b in result.bonds.items()]
        parts.append(_table(["bond", "energy (J)", "residual (J)"], rows))
    return "\n\n".join(parts)


def _failure_text(result) -> str:
    err = result.error
    return f"error: simulation failed at t = {_fmt(result.t_end, '.9g')} s: {err}"


def _plots(system, out_dir: Path) -> list[Path]:
    from .plots import plot_run
    try:
        return plot_run(out_dir, name=system.name, units=_units(system))
    except Exception as exc:  # pragma: no cover - a plotting bug must not hide the results
        _err(f"warning: plotting failed: {exc}")
        return []


# --------------------------------------------------------------------------- run
def _cmd_run(args) -> int:
    try:
        system = _load(args, args.topology or DEFAULT_TOPOLOGY)
    except TopologyError as exc:
        return _report_problems(exc)
    out_dir = Path(args.output) if args.output else Path("cosim-results") / system.name
    outcome = _simulate(system, out_dir, progress=_progress(args))
    if outcome.bad_input is not None:
        _err(f"error: {outcome.bad_input}")
        return EXIT_BAD_INPUT
    result = outcome.result
    _plots(system, out_dir)
    print(_summary_text(system, result))
    files = [p.name for p in sorted(out_dir.glob("*")) if p.suffix in (".csv", ".json", ".png")]
    print(f"\nwrote {out_dir}/: {', '.join(files) if files else 'nothing'}")
    if result.status != "ok":
        _err(_failure_text(result))
        _err(f"partial results kept in {out_dir}")
        return EXIT_FAILED
    return EXIT_OK


def _progress(args) -> bool:
    if args.progress is not None:
        return args.progress
    return sys.stderr.isatty()


# --------------------------------------------------------------------------- check
def _check_one(args, topology: str, out_root: Path):
    """(exit code, junit Suite) of one topology."""
    from .junit import Case, Suite
    try:
        system = _load(args, topology)
    except TopologyError as exc:
        _report_problems(exc)
        text = "\n".join(str(p) for p in exc.problems)
        return EXIT_BAD_INPUT, Suite(str(topology), [Case("load", f"cosim.{Path(topology).stem}",
                                                          error=f"bad input: {len(exc.problems)} problem(s)",
                                                          details=text)])
    classname = f"cosim.{system.name}"
    out_dir = out_root / system.name
    outcome = _simulate(system, out_dir, progress=_progress(args))
    if outcome.bad_input is not None:
        _err(f"{system.name}: error: {outcome.bad_input}")
        return EXIT_BAD_INPUT, Suite(system.name, [Case("load", classname, error=outcome.bad_input)])
    result = outcome.result
    suite = Suite(system.name, time=result.wall_time)
    if result.status != "ok":
        _err(f"{system.name}: {_failure_text(result)}")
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
    from .junit import Case
    p = result.passivity.get(name, {})
    passed = bool(p.get("passed"))
    text = (f"{'PASS' if passed else 'FAIL'}  {system.name}.{name}: min margin "
            f"{_fmt(p.get('min_margin'), '.4e')} J at t = {_fmt(p.get('t_min'), '.6g')} s "
            f"(e0 = {_fmt(p.get('e0'), '.4e')} J)")
    print(text)
    props = {"min_margin": p.get("min_margin"), "t_min": p.get("t_min"), "e0": p.get("e0")}
    failure = None if passed else f"active: min margin {_fmt(p.get('min_margin'), '.4e')} J < 0"
    return Case(name, classname, result.wall_time, failure=failure, details=text,
                properties=props), passed


_SEVERITY = {EXIT_BAD_INPUT: 3, EXIT_FAILED: 2, EXIT_ACTIVE: 1, EXIT_OK: 0}


def _cmd_check(args) -> int:
    from .junit import write_junit
    suites, codes = [], []
    with ExitStack() as stack:
        out_root = (Path(args.output) if args.output
                    else Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="cosim_check_"))))
        for topology in args.topologies:
            code, suite = _check_one(args, topology, out_root)
            suites.append(suite)
            codes.append(code)
    if args.junit:
        write_junit(args.junit, suites)
    return max(codes, key=_SEVERITY.__getitem__) if codes else EXIT_OK


# --------------------------------------------------------------------------- build / inspect / graph / schema
def _cmd_build(args) -> int:
    from . import builtin
    try:
        paths = builtin.build_all(args.output, force=args.force)
    except builtin.BuildError as exc:
        _err(f"error: build failed: {exc}")
        return EXIT_FAILED
    for name, path in paths.items():
        print(f"{name:22s} {path}")
    return EXIT_OK


def _cmd_inspect(args) -> int:
    from . import builtin
    from .inspect import describe_fmu
    target = args.target
    if target in builtin.BUILTIN_FMUS:
        print(describe_fmu(builtin.fmu_path(target)))
        return EXIT_OK
    if target.lower().endswith(".fmu"):
        if not Path(target).is_file():
            _err(f"error: FMU file not found: {target}")
            return EXIT_BAD_INPUT
        try:
            print(describe_fmu(target))
        except Exception as exc:
            _err(f"error: cannot read {target}: {exc}")
            return EXIT_BAD_INPUT
        return EXIT_OK
    try:
        system = _load(args, target)
    except TopologyError as exc:
        return _report_problems(exc)
    from .graph import describe_system
    print(describe_system(system))
    return EXIT_OK


def _cmd_graph(args) -> int:
    from .graph import draw_png, to_dot
    try:
        system = _load(args, args.topology)
    except TopologyError as exc:
        return _report_problems(exc)
    dot = to_dot(system)
    if not args.output:
        print(dot, end="")
        return EXIT_OK
    out = Path(args.output)
    dot_path, png_path = ((out.with_suffix(".dot"), out) if out.suffix.lower() == ".png"
                          else (out, out.with_suffix(".png")))
    dot_path.parent.mkdir(parents=True, exist_ok=True)
    dot_path.write_text(dot, encoding="utf-8")
    draw_png(system, png_path)
    print(f"wrote {dot_path} and {png_path}")
    return EXIT_OK


def _cmd_schema(args) -> int:
    print(json.dumps(load_schema(), indent=2))
    return EXIT_OK


# --------------------------------------------------------------------------- parser
def _add_overrides(p: argparse.ArgumentParser) -> None:
    p.add_argument("--stop", type=float, metavar="T", help="stop time (s), overrides experiment.stop")
    p.add_argument("--step", type=float, metavar="H",
                   help="communication step (s), overrides experiment.step; component steps keep "
                        "their ratio to it")
    p.add_argument("--algorithm", metavar="A", help="master algorithm: gauss-seidel or jacobi")
    p.add_argument("--set", action="append", default=[], metavar="COMP.VAR=VALUE",
                   help="set a parameter (repeatable); the value is read as the variable's type")
    p.add_argument("--energy", metavar="FILE.json",
                   help="for an .ssp or OspSystemStructure.xml: a JSON file with the topology.json "
                        "'bonds', 'passivity' and 'outputs' sections (default: <name>.energy.json "
                        "beside it, if present)")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="progress bar (default: when stderr is a terminal)")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``cosim`` (subcommands run, check, build, inspect, graph, schema, analyze, export)."""
    shipped = ", ".join(shipped_topologies())
    parser = argparse.ArgumentParser(
        prog="cosim", description="FMI 2.0 co-simulation with port-energy accounting.",
        epilog=f"Shipped topologies (run them by name): {shipped}.")
    parser.add_argument("--version", action="version", version=f"cosim {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    p = sub.add_parser("run", help="run a topology (default: the teleoperator probing foam)")
    p.add_argument("topology", nargs="?", metavar="TOPOLOGY",
                   help=f"topology.json or a shipped name (default: {DEFAULT_TOPOLOGY})")
    p.add_argument("-o", "--output", metavar="DIR", help="output folder (default: cosim-results/NAME)")
    _add_overrides(p)
    p.set_defaults(func=_cmd_run)

    p = sub.add_parser("check", help="run topologies and judge every passivity entry")
    p.add_argument("topologies", nargs="+", metavar="TOPOLOGY")
    p.add_argument("--junit", metavar="FILE", help="write a JUnit XML report")
    p.add_argument("-o", "--output", metavar="DIR",
                   help="keep each run's files in DIR/NAME (default: a temporary folder)")
    _add_overrides(p)
    p.set_defaults(func=_cmd_check)

    p = sub.add_parser("build", help="build (or find up to date) the built-in FMUs")
    p.add_argument("-o", "--output", metavar="DIR", help="build folder (default: the FMU cache)")
    p.add_argument("--force", action="store_true", help="rebuild even if up to date")
    p.set_defaults(func=_cmd_build)

    p = sub.add_parser("inspect", help="variables, causality, units, parameters of an FMU or topology")
    p.add_argument("target", metavar="FMU_OR_TOPOLOGY",
                   help="an .fmu, a built-in FMU name, a topology.json or a shipped topology name")
    p.set_defaults(func=_cmd_inspect)

    p = sub.add_parser("graph", help="the network as DOT text and a PNG")
    p.add_argument("topology", metavar="TOPOLOGY")
    p.add_argument("-o", "--output", metavar="FILE",
                   help="FILE.dot or FILE.png: writes both; default: DOT to stdout")
    p.set_defaults(func=_cmd_graph)

    p = sub.add_parser("schema", help="print the topology JSON Schema")
    p.set_defaults(func=_cmd_schema)

    from .analysis import add_analyze_parser   # python-control is imported only by this command's module
    from .export_osp import add_export_parser
    add_analyze_parser(sub)
    add_export_parser(sub)
    from .identify import add_identify_parser
    add_identify_parser(sub)
    from .reproduction.report import add_report_parser
    add_report_parser(sub)
    from .sweep import add_sweep_parser
    add_sweep_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``cosim`` console script; returns the exit code."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:          # --help, --version, usage errors (2)
        return int(exc.code or 0) if not isinstance(exc.code, str) else EXIT_BAD_INPUT
    with warnings.catch_warnings():
        warnings.showwarning = _show_warning
        return args.func(args)


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """Warnings as one ``warning: ...`` line on stderr (no source line)."""
    _err(f"warning: {message}")


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
