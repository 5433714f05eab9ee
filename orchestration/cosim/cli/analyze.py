"""``cosim analyze TOPOLOGY``: frequency-domain transparency and Llewellyn stability (python-control).

::

    cosim analyze TOPOLOGY [--env foam|free|wall] [-o DIR] [--set comp.var=value]...
                  [--df-velocity V] [--depth D] [--period T] [--fmin F] [--fmax F]
                  [--pade-order N]

python-control is imported only when the command runs, never to build the parser.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cosim.cli.common import bounded_float, check_outputs, default_output, err
from cosim.exit_codes import EXIT_BAD_INPUT, EXIT_OK

__all__ = ["add_parser", "command", "F_RANGE"]

#: The frequencies ``--fmin`` and ``--fmax`` may name (Hz): a micro-hertz to a giga-hertz.
F_RANGE = (1e-6, 1e9)


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``analyze`` to an :meth:`argparse.ArgumentParser.add_subparsers` object.

    Sets ``func=command`` as the parser default and returns the new parser.
    """
    p = subparsers.add_parser(
        "analyze", help="frequency-domain transparency and stability analysis (linear model)",
        description="Linearise the teleoperator of a topology (friction removed or as its "
                    "describing-function damping) and write its hybrid matrix, transmitted "
                    "impedance, Z-width and Llewellyn's absolute-stability test. The topology "
                    "needs one Manipulator (master), one TeleopController and one TendonJoint "
                    "component; an Operator, an Environment and a FrictionCompensator are used "
                    "when present (docs/analysis.md).")
    p.add_argument("topology", help="topology.json, or the name of a shipped topology")
    p.add_argument("--env", default="foam", metavar="ENV",
                   help="environment: foam (default) is the topology's own Environment "
                        "component, whatever its model (Hunt-Crossley foam linearised at a depth, "
                        "a Kelvin-Voigt wall as it is); free: free space (Z_e = 0); wall: a rigid "
                        "wall (Z_e -> infinity)")
    p.add_argument("-o", "--output", dest="out", type=Path, default=None, metavar="DIR",
                   help="output folder (default: cosim-results/NAME-analysis, beside the other "
                        "commands' cosim-results/NAME and cosim-results/NAME-sweep)")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="COMP.VAR=VALUE",
                   help="override a parameter (repeatable)")
    p.add_argument("--df-velocity", type=float, default=None, metavar="V",
                   help="keep friction as describing-function damping 4 f_c/(pi V) at velocity "
                        "amplitude V (m/s); default: friction removed")
    p.add_argument("--depth", type=bounded_float(0, 1, "m"), default=None, metavar="D",
                   help="Hunt-Crossley linearisation depth (m, 0 to 1); default: equilibrium "
                        "under the hand's deepest command")
    p.add_argument("--period", type=float, default=None, metavar="T",
                   help="controller sample period (s); default: the controller's step")
    p.add_argument("--fmin", type=bounded_float(*F_RANGE, "Hz"), default=0.1, metavar="F",
                   help="lowest frequency (Hz, 1e-6 to 1e9; default 0.1)")
    p.add_argument("--fmax", type=bounded_float(*F_RANGE, "Hz"), default=None, metavar="F",
                   help="highest frequency (Hz, 1e-6 to 1e9; default min(1 kHz, Nyquist 1/(2T)))")
    p.add_argument("--pade-order", type=int, default=4, help="Pade order of the ZOH delay T/2")
    p.set_defaults(func=command)
    return p


def command(args: argparse.Namespace) -> int:
    """Run ``cosim analyze``; print the summary; return the exit code (0 ok, 2 bad input)."""
    from cosim.engine.structure.topology import TopologyError
    from cosim.teleop.analysis.analyze import AnalysisConfig, analyze
    from cosim.teleop.analysis.inputs import AnalysisInputError, load_model
    from cosim.teleop.analysis.report import summary_text, write_report
    bad = check_outputs((args.out, "--output", True))
    if bad is not None:
        return bad
    try:
        config = AnalysisConfig(env=args.env, f_min=args.fmin, f_max=args.fmax,
                                df_velocity=args.df_velocity, depth=args.depth,
                                period=args.period, pade_order=args.pade_order)
        model = load_model(args.topology, sets=args.sets, period=args.period,
                           pade_order=args.pade_order)
        result = analyze(model, config)
    except TopologyError as exc:
        err(f"error: {exc}")
        return EXIT_BAD_INPUT
    except (AnalysisInputError, ValueError) as exc:
        err(f"error: {_named(str(exc), args.topology)}")
        return EXIT_BAD_INPUT
    out = args.out if args.out is not None else default_output("cosim-results", model.name, "-analysis")
    bad = None if args.out is not None else check_outputs((out, "--output", True))
    if bad is not None:
        return bad
    try:
        paths = write_report(result, out)
    except OSError as exc:
        err(f"error: cannot write to {out}: {exc}")
        return EXIT_BAD_INPUT
    sys.stdout.write(summary_text(result))
    print("wrote " + ", ".join(str(p) for p in paths))
    return EXIT_OK


def _named(text: str, topology: str) -> str:
    """``text`` led by the topology's name, unless it already names the file."""
    first = text.split(": ", 1)[0]
    return text if topology in first or first.endswith(".json") else f"{topology}: {text}"
