"""What several commands share: loading any system file, reporting problems, small text tables."""

from __future__ import annotations

import argparse
import sys
from typing import Sequence

from cosim.exit_codes import EXIT_BAD_INPUT

__all__ = ["err", "report_problems", "fmt", "table", "load_system", "add_overrides", "progress_wanted",
           "default_topology"]


def err(text: str) -> None:
    """One line (or block) to stderr."""
    print(text, file=sys.stderr)


def report_problems(exc) -> int:
    """Print every problem of a :class:`~cosim.engine.structure.topology.TopologyError`; exit 2."""
    n = len(exc.problems)
    err(f"error: {n} problem{'s' if n != 1 else ''} in the input:")
    for p in exc.problems:
        err(f"  {p}")
    return EXIT_BAD_INPUT


def fmt(x, spec: str = ".4g", none: str = "-") -> str:
    """A number for a table cell (``-`` for None, yes/NO for booleans)."""
    if x is None:
        return none
    if isinstance(x, bool):
        return "yes" if x else "NO"
    try:
        return format(float(x), spec)
    except (TypeError, ValueError):
        return str(x)


def table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """A plain-text table with a rule under the header."""
    widths = [max(len(str(r[i])) for r in [header, *rows]) for i in range(len(header))]
    line = lambda r: "  ".join(str(c).ljust(w) for c, w in zip(r, widths)).rstrip()
    return "\n".join([line(header), line(["-" * w for w in widths]), *map(line, rows)])


def default_topology() -> str:
    """What ``cosim run`` runs without a TOPOLOGY (the installed catalog's default)."""
    from cosim.engine.catalog import catalog
    return catalog().default_topology or "topology.json"


def load_system(args, topology: str):
    """The System of a topology.json / shipped name, an SSP (``.ssp``, ``.ssd`` or
    unzipped folder) or an ``OspSystemStructure.xml`` (file or folder), with the
    command-line overrides; ``--energy`` is the SSP/OSP energy side file."""
    from cosim.engine.formats.import_osp import is_osp, load_osp
    from cosim.engine.formats.import_ssp import is_ssp, load_ssp
    from cosim.engine.structure.topology import Problem, TopologyError, load_topology
    kw = dict(stop=getattr(args, "stop", None), step=getattr(args, "step", None),
              algorithm=getattr(args, "algorithm", None),
              coupling=getattr(args, "coupling", None),
              sets=getattr(args, "set", None) or ())
    energy = getattr(args, "energy", None)
    if is_ssp(topology):
        return load_ssp(topology, energy=energy, **kw)
    if is_osp(topology):
        return load_osp(topology, energy=energy, **kw)
    if energy is not None:
        raise TopologyError([Problem("--energy", "--energy is for .ssp and "
                                     "OspSystemStructure.xml inputs; a topology.json holds its "
                                     "own bonds, passivity and outputs", None,
                                     "put the sections into the topology file")])
    return load_topology(topology, **kw)


def add_overrides(p: argparse.ArgumentParser) -> None:
    """The options ``run`` and ``check`` share: stop, step, algorithm, coupling, set, energy, progress."""
    p.add_argument("--stop", type=float, metavar="T", help="stop time (s), overrides experiment.stop")
    p.add_argument("--step", type=float, metavar="H",
                   help="communication step (s), overrides experiment.step; component steps keep "
                        "their ratio to it")
    p.add_argument("--algorithm", metavar="A", help="master algorithm: gauss-seidel or jacobi")
    p.add_argument("--coupling", metavar="C",
                   help="coupling at the declared bonds: plain, passive or nepce "
                        "(overrides experiment.coupling; docs/coupling.md)")
    p.add_argument("--set", action="append", default=[], metavar="COMP.VAR=VALUE",
                   help="set a parameter (repeatable); the value is read as the variable's type")
    p.add_argument("--energy", metavar="FILE.json",
                   help="for an .ssp or OspSystemStructure.xml: a JSON file with the topology.json "
                        "'bonds', 'passivity' and 'outputs' sections (default: <name>.energy.json "
                        "beside it, if present)")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="progress bar (default: when stderr is a terminal)")


def progress_wanted(args) -> bool:
    """``--progress``/``--no-progress``, else whether stderr is a terminal."""
    if getattr(args, "progress", None) is not None:
        return args.progress
    return sys.stderr.isatty()
