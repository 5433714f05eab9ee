"""``cosim export TOPOLOGY --format osp|ssp|fmu -o OUT``: the system for other FMI tools."""

from __future__ import annotations

import argparse

from cosim.cli.common import check_outputs, err, report_problems
from cosim.exit_codes import EXIT_BAD_INPUT, EXIT_OK

__all__ = ["add_parser", "command"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``cosim export TOPOLOGY --format osp|ssp|fmu -o OUT`` to a subparsers object."""
    p = subparsers.add_parser(
        "export", help="export a topology for other FMI tools (OSP, SSP, one network FMU)",
        description="Write the system for libcosim (an OspSystemStructure.xml with Sum, "
                    "LinearTransformation and power bonds, and the FMUs), as an SSP 1.0 archive "
                    "(sums through the SignalSum FMU), or the whole network as one co-simulation "
                    "FMU (an fmpy container) that 'cosim run' and other hosts run alone "
                    "(docs/topology.md).")
    p.add_argument("topology", metavar="TOPOLOGY", help="topology.json or a shipped name")
    p.add_argument("--format", choices=["osp", "ssp", "fmu"], default="osp",
                   help="osp: OspSystemStructure.xml + FMUs in a folder (libcosim); "
                        "ssp: an SSP 1.0 archive; fmu: the whole network as one "
                        "co-simulation FMU")
    p.add_argument("-o", "--output", metavar="DIR_OR_FILE", required=True,
                   help="osp: output folder; ssp: the .ssp file; fmu: the .fmu file")
    p.add_argument("--no-copy", action="store_true",
                   help="osp: reference the FMUs by absolute URI instead of copying them")
    p.add_argument("--ecco", action="store_true",
                   help="osp: use libcosim's ECCO algorithm (energy-based step control over the "
                        "exported power bonds; initial step = the base step; tolerances and step "
                        "limits from experiment.ecco with algorithm ecco)")
    p.add_argument("--expose", action="append", default=[], metavar="COMP.VAR",
                   help="fmu: also expose this member variable as an output (repeatable); the "
                        "recorded outputs, free inputs and all parameters are exposed anyway")
    p.add_argument("--stop", type=float, metavar="T", help="stop time (s)")
    p.add_argument("--step", type=float, metavar="H",
                   help="base step (s); given, it is exported as is (no step search)")
    p.add_argument("--no-step-search", action="store_true",
                   help="osp, ssp: export the topology's step as is. By default the export runs "
                        "the exported system under Jacobi exchange (every component once per "
                        "step, then the values passed on, as ecos and libcosim do; SSP's summing "
                        "components included) at the topology's step, halving it until the run "
                        "is stable and within --step-tolerance of cosim run at the same step, "
                        "and exports that step (said on stderr and in the file)")
    p.add_argument("--step-tolerance", type=float, default=0.01, metavar="E",
                   help="step search: largest accepted root-mean-square difference of every "
                        "recorded output from cosim run, relative to its range (default 0.01)")
    p.add_argument("--set", action="append", default=[], metavar="COMP.VAR=VALUE",
                   help="set a parameter (repeatable)")
    p.set_defaults(func=command)
    return p


def _searched_step(system, args):
    """``(system at the measured step, note)`` for osp/ssp (``cosim.engine.formats.export_step``);
    the system as is and no note with --step, --no-step-search, --ecco or --format fmu."""
    if args.format == "fmu" or args.step is not None or args.no_step_search or args.ecco:
        return system, None
    from cosim.engine.errors import ConfigurationError
    from cosim.engine.formats.export_ssp import expand_sums
    from cosim.engine.formats.export_step import StepSearch, exchange_step, with_step
    if not args.step_tolerance > 0:
        raise ConfigurationError(f"--step-tolerance {args.step_tolerance}: must be > 0 "
                                 f"(for instance 0.01, 1 % of each output's range)")
    search = StepSearch(tolerance=args.step_tolerance)
    exported = expand_sums(system) if args.format == "ssp" else system
    err(f"searching the communication step of the exported system (Jacobi exchange, from "
        f"{system.experiment.step:g} s) ...")
    found = exchange_step(system, exported, search)
    note = found.summary(search.tolerance)
    err(note)
    if found.step is None:
        raise ConfigurationError(note + "; give a step with --step (exported as is) or a "
                                 "larger --step-tolerance")
    return with_step(system, found.step), note


def command(args) -> int:
    """Run ``cosim export``; returns the exit code (0 done, 2 bad input)."""
    from fmpy.model_description import ValidationError
    from cosim.engine.errors import ConfigurationError
    from cosim.engine.formats.export_osp import EccoConfiguration, export_osp
    from cosim.engine.structure.topology import TopologyError, load_topology
    bad = check_outputs((args.output, "--output", args.format == "osp"))
    if bad is not None:
        return bad
    try:
        system = load_topology(args.topology, stop=args.stop, step=args.step, sets=args.set)
        if system.experiment.coupling != "plain":
            raise ConfigurationError(
                f"experiment.coupling = {system.experiment.coupling!r} is done by cosim's own "
                f"master and cannot be exported (the exported system couples plainly); set it "
                f"to 'plain' to export")
        if system.experiment.feedthrough != "held":
            raise ConfigurationError(
                f"experiment.feedthrough = {system.experiment.feedthrough!r} is done by cosim's "
                f"own master and cannot be exported (the exported system passes outputs on as "
                f"each step left them); set it to 'held' to export")
        system, note = _searched_step(system, args)
        if args.format == "ssp":
            from cosim.engine.formats.export_ssp import export_ssp
            path = export_ssp(system, args.output, step_note=note)
        elif args.format == "fmu":
            from cosim.engine.formats.export_fmu import export_fmu
            path = export_fmu(system, args.output, expose=args.expose)
        else:
            ecco = None
            if args.ecco:
                h, st = system.experiment.step, system.experiment.ecco
                ecco = (EccoConfiguration(step_size=h, minimum_step_size=min(h, 1e-4),
                                          maximum_step_size=max(h, 1e-2)) if st is None else
                        EccoConfiguration(step_size=min(max(h, st.min_step), st.max_step),
                                          minimum_step_size=st.min_step, maximum_step_size=st.max_step,
                                          safety_factor=st.safety, relative_tolerance=st.rtol,
                                          absolute_tolerance=st.atol))
            path = export_osp(system, args.output, copy_fmus=not args.no_copy, ecco=ecco,
                              step_note=note)
    except TopologyError as exc:
        return report_problems(exc)
    except (ConfigurationError, ImportError, OSError, ValidationError) as exc:
        err(f"error: {exc}")     # an FMU whose modelDescription.xml other tools would refuse
        return EXIT_BAD_INPUT
    print(path)
    return EXIT_OK
