"""``cosim check TOPOLOGY... [--refine]``: run each topology and judge every passivity entry (JUnit report).

A verdict is ``passive`` or ``active`` only when the coupling's own energy
error at the bonds the entry touches cannot flip the margin's sign
(:mod:`cosim.engine.observer.verdict`); otherwise ``inconclusive``. With
``--refine`` an inconclusive topology is run again with every step halved
(component steps and their ratios, as ``--step`` does) until each bounded
entry is decided, at most :data:`~cosim.engine.observer.verdict.MAX_HALVINGS`
times. Exit codes (:mod:`cosim.exit_codes`): 0 every entry passive, 1 any
active, 4 any inconclusive and none active, 2 bad input (a topology without a passivity
entry too, unless ``--allow-empty``), 3 a run failed. A closed stdout stops the printing only.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from cosim.cli.common import (add_log_level, add_overrides, check_outputs, err, file_name, load_system,
                              progress_wanted, report_problems)
from cosim.cli.run import failure_text, interrupted_text
from cosim.cli.verdicts import TAGS, flush_stdout, headline, hint_line, say, verdict_line
from cosim.exit_codes import EXIT_BAD_INPUT, EXIT_FAILED, most_severe

__all__ = ["add_parser", "command", "TAGS", "verdict_line", "hint_line"]


def _refinable(passivity: dict) -> bool:
    """An entry is inconclusive only because of its bound (a smaller step may decide it)."""
    return any(p.get("verdict") == "inconclusive" and p.get("residual_bound") is not None
               for p in passivity.values())


def _bad_input_suite(topology: str, exc):
    from cosim.engine.formats.junit import Case, Suite
    report_problems(exc)
    text = "\n".join(str(p) for p in exc.problems)
    return EXIT_BAD_INPUT, Suite(str(topology), [Case("load", f"cosim.{Path(topology).stem}",
                                                      error=f"bad input: {len(exc.problems)} problem(s)",
                                                      details=text)])


def _run(args, system, out_dir: Path | None):
    """(code or None, result) of :func:`cosim.api.check`: a run, or the exit code why there is none."""
    from cosim.api import check
    from cosim.engine.errors import ConfigurationError
    try:
        result = check(system, out=out_dir, progress=progress_wanted(args),
                       allow_empty=getattr(args, "allow_empty", False),
                       strict=getattr(args, "strict", False))
    except ConfigurationError as exc:
        err(f"{system.name}: error: {exc}")
        return EXIT_BAD_INPUT, exc
    for line in result.warnings:
        err(f"{system.name}: warning: {line} (--strict makes it an error)")
    return None, result


def _refine(args, topology: str, system, result, out_dir: Path):
    """Halve every step until each bounded entry is decided; (system, result, halvings)."""
    from cosim.engine.observer.verdict import MAX_HALVINGS
    from cosim.engine.structure.topology import TopologyError
    h0 = system.experiment.default_step
    if h0 is None:
        say(f"{system.name}: --refine: the system sets no step to halve")
        return system, result, 0
    k = 0
    while _refinable(result.passivity) and k < MAX_HALVINGS:
        k += 1
        step = h0 / 2 ** k
        try:
            finer = load_system(argparse.Namespace(**{**vars(args), "step": step}), topology)
        except TopologyError as exc:
            report_problems(exc)
            break
        if finer.experiment.step >= system.experiment.step:
            say(f"{system.name}: --refine: the step cannot be overridden for this input")
            break
        code, finer_result = _run(args, finer, out_dir / f"refine-{k}" if out_dir is not None else None)
        if code is not None or finer_result.status != "ok":
            if code is None:
                err(f"{system.name}: --refine at --step {step:.6g}: {failure_text(finer_result)}")
            break
        system, result = finer, finer_result
        states = ", ".join(f"{n} {p.get('verdict')}" for n, p in result.passivity.items())
        say(f"{system.name}: --refine: --step {step:.6g} s (base step "
              f"{system.experiment.step:.6g} s): {states}")
    if _refinable(result.passivity):
        say(f"{system.name}: --refine: still inconclusive after {k} halving"
              f"{'s' if k != 1 else ''} (at most {MAX_HALVINGS})")
    return system, result, k


def _check_one(args, topology: str, out_root: Path | None):
    """(exit code, junit Suite) of one topology (:func:`cosim.api.check`)."""
    from cosim.engine.formats.junit import Case, Suite
    from cosim.engine.structure.topology import TopologyError
    try:
        system = load_system(args, topology)
    except TopologyError as exc:
        return _bad_input_suite(topology, exc)
    classname = f"cosim.{system.name}"
    out_dir = out_root / file_name(system.name) if out_root is not None else None
    code, result = _run(args, system, out_dir)
    if code is not None:
        return code, Suite(system.name, [Case("load", classname, error=str(result))])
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
    if not system.passivity:            # --allow-empty: said, and a skipped JUnit case
        say(f"{system.name}: nothing to check: no passivity entry (allowed by --allow-empty)")
        suite.cases.append(Case("passivity", classname, result.wall_time,
                                skipped="nothing to check: no passivity entry (--allow-empty)"))
    halvings = 0
    if getattr(args, "refine", False) and _refinable(result.passivity):
        system, result, halvings = _refine(args, topology, system, result, out_dir)
    for spec in system.passivity:
        suite.cases.append(_passivity_case(system, spec.name, result, classname, halvings))
    return result.exit_code, suite


def _passivity_case(system, name: str, result, classname: str, halvings: int):
    from cosim.engine.formats.junit import Case
    p = result.passivity.get(name, {})
    verdict = p.get("verdict", "inconclusive")
    lines = [verdict_line(f"{system.name}.{name}", p)]
    lines.append(f"  {p.get('reason', '')}")
    if halvings:
        lines.append(f"  decided at --step {system.experiment.default_step:.6g} s (base step "
                     f"{system.experiment.step:.6g} s, {halvings} halving{'s' if halvings != 1 else ''})"
                     if verdict != "inconclusive" else
                     f"  still inconclusive at --step {system.experiment.default_step:.6g} s")
    from cosim.engine.structure.topology import energy_candidates
    hint = hint_line(p, {b.name: energy_candidates(system, b) for b in system.bonds
                         if b.name in (p.get("unmeasured_bonds") or ())})
    if hint:
        lines.append(f"  {hint}")
    text = "\n".join(lines)
    say(text)
    props = {k: p.get(k) for k in ("verdict", "margin_lower", "margin_upper", "min_margin",
                                   "t_min", "e0", "residual_bound", "t_lower", "t_upper",
                                   "dominant_bond", "steps_coarsest")}
    props["step"] = system.experiment.step
    failure, kind = None, None
    if verdict == "active":
        failure, kind = f"{headline(p)}: {p.get('reason', '')}", "PassivityViolation"
    elif verdict == "inconclusive":
        failure, kind = f"{headline(p)}: {p.get('reason', '')}", "PassivityInconclusive"
    return Case(name, classname, result.wall_time, failure=failure, details=text,
                properties=props, failure_type=kind or "PassivityViolation")


def command(args) -> int:
    """Run ``cosim check``; the most severe outcome's exit code."""
    from cosim.engine.formats.junit import Case, Suite, write_junit
    from cosim.engine.interrupt import requested
    bad = check_outputs((args.output, "--output", True), (args.junit, "--junit", False))
    if bad is not None:                 # before any FMU loads
        return bad
    suites, codes = [], []
    out_root = Path(args.output) if args.output else None     # None: no file is written
    for topology in args.topologies:
        try:
            code, suite = _check_one(args, topology, out_root)
        except Exception as exc:  # noqa: BLE001 - a crash is exit 3, never 1 (active)
            err(f"{topology}: error: cosim check could not finish: {type(exc).__name__}: {exc}")
            code, suite = EXIT_FAILED, Suite(str(topology), [Case(
                "run", f"cosim.{Path(str(topology)).stem}", error=f"{type(exc).__name__}: {exc}")])
        suites.append(suite)
        codes.append(code)
        if requested() is not None:
            return code             # a stop signal: no report, the signal's exit code
    if args.junit:
        write_junit(args.junit, suites)
    flush_stdout()
    return most_severe(codes)


def add_parser(sub) -> None:
    """Register ``cosim check``."""
    p = sub.add_parser("check", help="run topologies and judge every passivity entry "
                                     "(exit 0 passive, 1 active, 4 inconclusive, 2 bad input, 3 failed)",
                       description="Run each topology as 'cosim run' would (the options of run but "
                                   "--real-time, --plots and --input) and judge every passivity "
                                   "entry: passive or active only when the coupling's own energy "
                                   "error (a bound from the bond residuals) cannot flip the "
                                   "margin's sign, else inconclusive, with the bond to blame and "
                                   "a step to try (docs/passivity.md). A CI gate: "
                                   "'cosim check my_topology.json --junit passivity.xml'.")
    p.add_argument("topologies", nargs="+", metavar="TOPOLOGY",
                   help="topology.json files or shipped names (an .ssp or OspSystemStructure.xml "
                        "with --energy as for run); each is judged, the most severe exit code wins")
    p.add_argument("--junit", metavar="FILE", help="write a JUnit XML report")
    p.add_argument("-o", "--output", metavar="DIR",
                   help="keep each run's files in DIR/NAME (refined runs in DIR/NAME/refine-K; "
                        "default: none are written)")
    p.add_argument("--refine", action="store_true",
                   help="an inconclusive verdict: halve every step (ratios kept) and run again, "
                        "until decided or 6 halvings")
    p.add_argument("--allow-empty", action="store_true",
                   help="a topology without a passivity entry runs and passes (default: exit 2, "
                        "nothing to check)")
    p.add_argument("--strict", action="store_true",
                   help="an input with a physical unit that no connection feeds is an error "
                        "(exit 2), not a warning")
    add_overrides(p)
    add_log_level(p)
    p.set_defaults(func=command)
