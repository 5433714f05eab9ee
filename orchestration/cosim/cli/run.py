"""``cosim run [TOPOLOGY]``: run a system, write results.csv, energy.csv, summary.json (and,
with ``--plots``, results.png and energy.png)."""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

from cosim.cli.common import (add_log_level, add_overrides, check_outputs, default_output, default_topology, err, fmt,
                              load_system, progress_wanted, report_problems, table)
from cosim.exit_codes import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_OK

__all__ = ["add_parser", "command", "Outcome", "simulate_system", "summary_text", "failure_text",
           "interrupted_text", "kept_text"]


@dataclass
class Outcome:
    """A run's result, or why there is none."""

    result: object | None = None     # cosim.engine.execution.RunResult
    bad_input: str | None = None     # a ConfigurationError found by the engine


def simulate_system(system, out_dir: Path, progress: bool, plots: bool = False,
                    real_time: bool = False) -> Outcome:
    """Run ``system`` into ``out_dir``, with its plots when ``plots`` and paced to the wall
    clock when ``real_time`` (:func:`cosim.api.simulate`); a ConfigurationError becomes
    ``bad_input``."""
    from cosim.api import simulate
    from cosim.engine.errors import ConfigurationError
    try:
        return Outcome(simulate(system, out=out_dir, progress=progress, memory=False,
                                plots=plots, real_time=real_time).run_result)
    except ConfigurationError as exc:
        return Outcome(bad_input=str(exc))


def summary_text(system, result) -> str:
    """The console summary: status, timing, the passivity and bond tables."""
    ex = system.experiment
    head = (f"{system.name}: {result.status}, {fmt(result.sim_time)} s simulated in "
            f"{fmt(result.wall_time, '.3g')} s wall (RTF {fmt(result.rtf, '.3g')}), "
            f"{ex.algorithm}, base step {fmt(ex.step)} s")
    parts = [head]
    if result.real_time is not None:
        rt = result.real_time
        parts[0] += (f"\nreal time: {rt['late_steps']} of {rt['steps']} steps late; |lateness| "
                     f"median {fmt(rt['lateness_median'], '.3g')} s, p99 "
                     f"{fmt(rt['lateness_p99'], '.3g')} s, max {fmt(rt['lateness_max'], '.3g')} s")
    ended = getattr(result, "ended_by", None)
    if ended:
        parts[0] += (f"\nended at t = {fmt(result.t_end, '.9g')} s: {ended['reason']} "
                     f"({ended['component']!r})")
    if result.passivity:
        rows = [[name, p.get("verdict", "-"), fmt(p.get("min_margin"), ".4e"),
                 fmt(p.get("residual_bound"), ".4e", none="unbounded"),
                 fmt(p.get("t_min"), ".6g"), fmt(p.get("e0"), ".4e")]
                for name, p in result.passivity.items()]
        parts.append(table(["passivity", "verdict", "min margin (J)", "coupling error <= (J)",
                            "t_min (s)", "e0 (J)"], rows) + _verdict_notes(result.passivity))
    if result.bonds:
        rows = [[name, fmt(b.get("energy"), ".4e"), fmt(b.get("residual"), ".4e")]
                for name, b in result.bonds.items()]
        parts.append(table(["bond", "energy (J)", "residual (J)"], rows))
    cost = getattr(result, "coupling_cost", None)
    if cost:
        from cosim.engine.algorithm.coupling import cost_text
        parts.append(cost_text(ex.coupling, cost))
    return "\n\n".join(parts)


def _verdict_notes(passivity: dict) -> str:
    """Under the table: why each entry that is not passive is what it is, and the bond hint."""
    from cosim.cli.verdicts import hint_line
    lines = []
    for name, p in passivity.items():
        if p.get("verdict") != "passive":
            lines.append(f"{name}: {p.get('verdict')}: {p.get('reason', '')}")
        hint = hint_line(p)
        if hint:
            lines.append(f"{name}: {hint}")
    return "".join(f"\n{line}" for line in lines)


def failure_text(result) -> str:
    """``error: simulation failed at t = ... s: <the FMU error>``."""
    return f"error: simulation failed at t = {fmt(result.t_end, '.9g')} s: {result.error}"


def interrupted_text(result) -> str:
    """``interrupted by SIGINT at t = ... s after N steps``."""
    from cosim.engine.interrupt import signal_name
    return (f"interrupted by {signal_name(result.signal)} at t = {fmt(result.t_end, '.9g')} s "
            f"after {result.steps} steps")


def kept_text(result, out_dir: Path) -> str:
    """What a failed or interrupted run left in ``out_dir`` (never claims files that are not there)."""
    kept = [p for p in (result.results_csv, result.energy_csv, result.summary_json)
            if p is not None and Path(p).is_file()]
    if result.results_csv is None or not Path(result.results_csv).is_file():
        return (f"no results written (the run ended before its first step); "
                f"{'summary.json' if result.summary_json else 'nothing'} kept in {out_dir}")
    return f"partial results kept in {out_dir}: {', '.join(Path(p).name for p in kept)}"


def command(args) -> int:
    """Run ``cosim run``; returns the exit code."""
    from cosim.engine.interrupt import exit_code
    from cosim.engine.structure.topology import TopologyError
    bad = check_outputs((args.output, "--output", True))      # before any FMU loads
    if bad is not None:
        return bad
    try:
        system = load_system(args, args.topology or default_topology())
    except TopologyError as exc:
        return report_problems(exc)
    out_dir = Path(args.output) if args.output else default_output("cosim-results", system.name)
    bad = None if args.output else check_outputs((out_dir, "--output", True))
    if bad is not None:
        return bad
    outcome = simulate_system(system, out_dir, progress=progress_wanted(args), plots=args.plots,
                              real_time=args.real_time)
    if outcome.bad_input is not None:
        err(f"error: {outcome.bad_input}")
        return EXIT_BAD_INPUT
    result = outcome.result
    print(summary_text(system, result))
    note = (getattr(result, "ecco", None) or {}).get("note")
    if note:
        err(note)
    files = [p.name for p in sorted(out_dir.glob("*")) if p.suffix in (".csv", ".json", ".png")]
    print(f"\nwrote {out_dir}/: {', '.join(files) if files else 'nothing'}")
    if result.status == "interrupted":
        err(interrupted_text(result))
        err(kept_text(result, out_dir))
        return exit_code(result.signal)
    if result.status != "ok":
        err(failure_text(result))
        err(kept_text(result, out_dir))
        return EXIT_FAILED
    return EXIT_OK


RUN_DESCRIPTION = """\
Run a system and keep an energy account at every declared port. TOPOLOGY is a topology.json \
(docs/topology.md), a shipped name, an SSP (.ssp, a folder or an .ssd), an \
OspSystemStructure.xml (its bonds and passivity entries from --energy or NAME.energy.json beside \
it) or one .fmu run alone, FMI 2.0 or 3.0, as fmpy runs it (its DefaultExperiment, its inputs at \
their start values or from --input CSV; also the network FMU 'cosim export' writes; \
docs/foreign-fmus.md).

Writes results.csv, energy.csv and summary.json (each passivity entry's verdict and coupling \
error bound) into the output folder (-o DIR, default cosim-results/NAME), and with --plots \
results.png and energy.png. FMU messages at warning or \
above are printed with the component's name (--log-level shows fewer or more). A String \
parameter outside the values its FMU declares is refused before any FMU starts (exit 2, with a \
did-you-mean). The time options follow libcosim's cosim-cli (-b, -d, --step, --interval)."""


def add_parser(sub) -> None:
    """Register ``cosim run``."""
    p = sub.add_parser("run", help="run a topology (default: the teleoperator probing foam)",
                       description=RUN_DESCRIPTION)
    p.add_argument("topology", nargs="?", metavar="TOPOLOGY",
                   help="topology.json, a shipped name, an .ssp, an OspSystemStructure.xml or "
                        "one .fmu run alone (default: the shipped teleop_foam)")
    p.add_argument("-o", "--output", metavar="DIR", help="output folder (default: cosim-results/NAME, NAME the "
                        "topology's name made a plain file name)")
    p.add_argument("--plots", action=argparse.BooleanOptionalAction, default=False,
                   help="also draw results.png and energy.png (default: no plots; drawing them "
                        "takes longer than a shipped run)")
    p.add_argument("--input", metavar="CSV",
                   help="for a single .fmu: input values over time (a 'time' column, then "
                        "input names), held or interpolated as fmpy does")
    add_overrides(p)
    add_log_level(p)
    p.add_argument("--real-time", action="store_true",
                   help="pace the run to the wall clock (step n not before t_wall0 + n*step); "
                        "summary.json's real_time reports each step's lateness (median, p99, "
                        "max, s) and how many steps were late")
    p.set_defaults(func=command)
