"""``cosim inspect FMU_OR_TOPOLOGY``: variables and units of an FMU; components and links of a system."""

from __future__ import annotations

from pathlib import Path

from cosim.cli.common import err, input_problem, load_system, report_problems
from cosim.exit_codes import EXIT_BAD_INPUT, EXIT_OK

__all__ = ["add_parser", "command"]


def command(args) -> int:
    """Run ``cosim inspect``; exit 2 for a missing or unreadable target."""
    from cosim.engine.catalog import catalog
    from cosim.engine.fmi.describe import describe_fmu
    from cosim.engine.structure.topology import TopologyError
    target = args.target
    bad = input_problem(target, "FMU_OR_TOPOLOGY")
    if bad is not None:
        return report_problems(TopologyError([bad]))
    if target in catalog().fmu_names:
        print(describe_fmu(catalog().fmu_path(target)))
        return EXIT_OK
    if target.lower().endswith(".fmu"):
        if not Path(target).is_file():
            err(f"error: FMU file not found: {target}")
            return EXIT_BAD_INPUT
        try:
            print(describe_fmu(target))
        except Exception as exc:
            err(f"error: cannot read {target}: {exc}")
            return EXIT_BAD_INPUT
        return EXIT_OK
    try:
        system = load_system(args, target)
    except TopologyError as exc:
        return report_problems(exc)
    from cosim.engine.view.graph import describe_system
    print(describe_system(system))
    return EXIT_OK


def add_parser(sub) -> None:
    """Register ``cosim inspect``."""
    p = sub.add_parser("inspect", help="variables, causality, units, parameters of an FMU or topology",
                       description="Print an FMU's variables (causality, variability, type, unit, "
                                   "start), or a topology's experiment, recorded outputs and each "
                                   "component's FMU and variables, with the values it sets.")
    p.add_argument("target", metavar="FMU_OR_TOPOLOGY",
                   help="an .fmu, a built-in FMU name, a topology.json or a shipped topology name")
    p.set_defaults(func=command)
