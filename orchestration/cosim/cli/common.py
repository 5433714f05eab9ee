"""What several commands share: loading any system file, reporting problems, small text tables."""

from __future__ import annotations

import argparse
import hashlib
import os
import re
import sys
import tempfile
from pathlib import Path
from typing import Sequence

from cosim.exit_codes import EXIT_BAD_INPUT

__all__ = ["err", "report_problems", "fmt", "table", "load_system", "overrides", "add_overrides", "add_time_options",
           "add_algorithm", "add_exchange_options",
           "progress_wanted", "default_topology", "output_problem", "check_outputs", "add_max_steps",
           "input_problem", "LOG_LEVELS", "add_log_level", "file_name", "default_output", "positive_int",
           "bounded_float"]

#: ``--log-level`` values (cosim-cli's, most severe first) and the :mod:`logging` level each shows.
LOG_LEVELS = {"error": 40, "warning": 30, "info": 20, "debug": 10, "trace": 5}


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


def _short(path) -> str:
    text = str(path)
    return text if len(text) <= 120 else f"{text[:60]}...{text[-40:]} ({len(text)} characters)"


def input_problem(text: str, where: str):
    """A Problem when the input path ``text`` cannot even be looked at (too long, a NUL)."""
    from cosim.engine.structure.topology import Problem
    try:
        os.stat(text)
    except (FileNotFoundError, NotADirectoryError):
        return None                     # not there: the loader says so (or it is a shipped name)
    except OSError as exc:
        return Problem(where, f"cannot use the path {_short(text)!r}: {exc.strerror}")
    except ValueError as exc:           # an embedded NUL
        return Problem(where, f"cannot use the path {_short(text)!r}: {exc}")
    return None


#: Characters a system's name keeps in a file name; any other becomes ``_``.
_UNSAFE = re.compile(r"[^A-Za-z0-9_.-]")
#: Longest file name :func:`file_name` makes (bytes; every file system allows 255).
_NAME_BYTES = 100


def file_name(name: str) -> str:
    """``name`` (a system's, as given in its file) made a plain file name: never a path.

    A name of letters, digits, ``_``, ``-`` and ``.`` (not starting with ``.``),
    at most 100 characters, is kept. Any other has each other character
    replaced by ``_``, leading dots dropped, is cut to 80 characters and gets
    ``-`` and 8 hex digits of the SHA-1 of the name appended, so two names that
    differ keep different folders: ``"/"`` -> ``_-42099b4a``, ``"../../X"`` ->
    ``_.._X-f7b23999``. The name itself is kept for display (console,
    ``summary.json``, JUnit).
    """
    text = str(name)
    plain = _UNSAFE.sub("_", text).lstrip(".")
    if plain == text and plain and len(plain) <= _NAME_BYTES:
        return plain
    digest = hashlib.sha1(text.encode("utf-8", "surrogatepass")).hexdigest()[:8]
    return f"{plain[:80] or 'unnamed'}-{digest}"


def default_output(root: str, name: str, suffix: str = "") -> Path:
    """The default output folder ``root/NAME[suffix]`` under the working folder, NAME the
    :func:`file_name` of ``name``."""
    return Path(root) / f"{file_name(name)}{suffix}"


def _probe(parent: Path, folder: bool, option: str, target: Path):
    """A Problem when a temporary folder (``folder``) or file cannot be created (and
    removed at once) in ``parent``: the error a real write there would meet
    (``/proc``, a read-only mount, no space or inodes left), else None."""
    from cosim.engine.structure.topology import Problem
    try:
        if folder:
            os.rmdir(tempfile.mkdtemp(prefix=".cosim-probe-", dir=parent))
        else:
            fd, probe = tempfile.mkstemp(prefix=".cosim-probe-", dir=parent)
            os.close(fd)
            os.unlink(probe)
    except OSError as exc:
        return Problem(option, f"cannot write {_short(target)}: creating a "
                       f"{'folder' if folder else 'file'} in {_short(parent)} fails: {exc.strerror}",
                       None, "give a path on a file system this user can write")
    return None


def output_problem(path, option: str, folder: bool):
    """A :class:`~cosim.engine.structure.topology.Problem` when ``path`` cannot be the
    output folder (``folder``) or file an option names, else None; nothing is written.

    Refused: an existing file where a folder is wanted (or a folder where a file
    is), a path under an existing file, a name longer than the file system
    allows, a folder that cannot be written, a NUL character; a folder where a
    probe (a temporary file or folder, removed at once) cannot be created, such
    as ``/proc`` or a read-only or full file system.
    """
    from cosim.engine.structure.topology import Problem
    p = Path(path)
    want = "folder" if folder else "file"
    if "\x00" in str(path):
        return Problem(option, f"the {want} name {_short(path)!r} holds a NUL character")
    try:
        if p.exists():
            if folder != p.is_dir():
                return Problem(option, f"{_short(p)} is an existing {'file' if folder else 'folder'}; "
                               f"give a {want} name", None,
                               "a folder is created if missing" if folder else None)
            if folder and not os.access(p, os.W_OK | os.X_OK):
                return Problem(option, f"the folder {_short(p)} is not writable")
            return _probe(p if folder else p.parent, folder, option, p)
        parent = next((q for q in p.parents if q.exists()), Path("."))
        if not parent.is_dir():
            return Problem(option, f"{_short(parent)} is a file, so the {want} {_short(p)} cannot "
                           "be created under it")
        if not os.access(parent, os.W_OK | os.X_OK):
            return Problem(option, f"cannot create {_short(p)}: the folder {_short(parent)} is not "
                           "writable")
        limit = os.pathconf(parent, "PC_NAME_MAX")
        long = next((part for part in p.parts if len(os.fsencode(part)) > limit), None)
        if long is not None:
            return Problem(option, f"the name {_short(long)!r} is longer than the {limit} bytes "
                           "the file system allows")
        return _probe(parent, folder or parent != p.parent, option, p)
    except (OSError, ValueError) as exc:
        return Problem(option, f"cannot use {_short(p)!r}: {getattr(exc, 'strerror', None) or exc}")


def check_outputs(*checks) -> int | None:
    """Report every :func:`output_problem` of ``(path, option, folder)`` triples (skipping
    None paths); the exit code 2 when there is one, else None."""
    from cosim.engine.structure.topology import TopologyError
    problems = [p for path, option, folder in checks if path is not None
                for p in [output_problem(path, option, folder)] if p is not None]
    return report_problems(TopologyError(problems)) if problems else None


#: ``argparse`` destination -> :class:`~cosim.engine.structure.overrides.Overrides` field.
_OVERRIDE_ARGS = {"begin": "begin", "stop": "stop", "duration": "duration", "step": "step",
                  "interval": "interval", "algorithm": "algorithm", "coupling": "coupling",
                  "feedthrough": "feedthrough", "set": "sets", "energy": "energy", "max_steps": "max_steps",
                  "input": "inputs"}


def overrides(args):
    """The :class:`~cosim.engine.structure.overrides.Overrides` of a command's options
    (those it does not have stay None)."""
    from cosim.engine.structure.overrides import Overrides
    given = {field: getattr(args, dest, None) for dest, field in _OVERRIDE_ARGS.items()}
    given["sets"] = tuple(given["sets"] or ())
    return Overrides(**given)


def load_system(args, topology: str):
    """The System of a topology.json / shipped name, an SSP (``.ssp``, ``.ssd`` or
    unzipped folder) or an ``OspSystemStructure.xml`` (file or folder), with the
    command-line overrides (:func:`overrides`); ``--energy`` is the SSP/OSP energy
    side file (:func:`cosim.api.load_system`)."""
    from cosim.api import load_system as load
    from cosim.engine.structure.topology import TopologyError
    ov = overrides(args)
    bad = [p for p in (input_problem(str(topology), "TOPOLOGY"),
                       input_problem(str(ov.energy), "--energy") if ov.energy is not None else None)
           if p]
    if bad:
        raise TopologyError(bad)
    return load(topology, ov)


def add_overrides(p: argparse.ArgumentParser) -> None:
    """The options ``run`` and ``check`` share: the time options (:func:`add_time_options`),
    algorithm, coupling, feedthrough, set, energy, progress, max-steps."""
    add_time_options(p)
    add_algorithm(p)
    add_exchange_options(p)
    p.add_argument("--set", action="append", default=[], metavar="COMP.VAR=VALUE",
                   help="set a parameter (repeatable); the value is read as the variable's type")
    p.add_argument("--energy", metavar="FILE.json",
                   help="for an .ssp or OspSystemStructure.xml: a JSON file with the topology.json "
                        "'bonds', 'passivity' and 'outputs' sections (default: <name>.energy.json "
                        "beside it, if present)")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="progress bar (default: when stderr is a terminal)")
    add_max_steps(p)


def _one_of(names) -> str:
    """``a, b or c``."""
    names = list(names)
    return ", ".join(names[:-1]) + f" or {names[-1]}" if len(names) > 1 else "".join(names)


def add_algorithm(p: argparse.ArgumentParser) -> None:
    """``--algorithm A``, its values those of :data:`cosim.engine.algorithm.algorithms.ALGORITHMS`."""
    from cosim.engine.algorithm.algorithms import ALGORITHMS
    p.add_argument("--algorithm", metavar="A",
                   help=f"master algorithm: {_one_of(ALGORITHMS)} (overrides experiment.algorithm; "
                        "ecco: adaptive step, settings in experiment.ecco)")


def add_exchange_options(p: argparse.ArgumentParser) -> None:
    """How the bonds and the feed-through outputs are exchanged (``run``, ``check``, ``sweep``;
    :func:`overrides` reads them): coupling, feedthrough; the values are the engine's
    (:data:`cosim.engine.algorithm.coupling.COUPLINGS`, ``feedthrough.FEEDTHROUGHS``)."""
    from cosim.engine.algorithm.coupling import COUPLINGS
    from cosim.engine.algorithm.feedthrough import FEEDTHROUGHS
    p.add_argument("--coupling", metavar="C",
                   help=f"coupling at the declared bonds: {_one_of(COUPLINGS)} (overrides "
                        "experiment.coupling; docs/coupling.md)")
    p.add_argument("--feedthrough", metavar="F",
                   help=f"feed-through outputs at a communication point: {_one_of(FEEDTHROUGHS)} "
                        "(held: as the step left them; resolved: re-read from the new inputs; "
                        "overrides experiment.feedthrough; docs/coupling.md)")


def add_time_options(p: argparse.ArgumentParser) -> None:
    """The time options of ``run``, ``check`` and ``sweep`` (cosim-cli's ``-b``, ``-d``,
    ``--interval``; :func:`overrides` reads them): begin, stop, duration, step, interval."""
    p.add_argument("-b", "--begin", type=float, metavar="T",
                   help="start time t0 (s), overrides experiment.start; time is t0 + n*step")
    p.add_argument("--stop", type=float, metavar="T", help="stop time (s), overrides experiment.stop")
    p.add_argument("-d", "--duration", type=float, metavar="T",
                   help="simulated time (s): stop = begin + duration; with --stop both must "
                        "name the same stop time")
    p.add_argument("--step", type=float, metavar="H",
                   help="base communication step (s), overrides experiment.step; component "
                        "steps keep their ratio to it, and the file's output interval is kept "
                        "when it is a multiple of the new base step, else it keeps its ratio "
                        "to the step too")
    p.add_argument("--interval", type=float, metavar="H",
                   help="output interval of results.csv (s), overrides outputs.interval; an "
                        "integer multiple of the base step")


def positive_int(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if not 1 <= n <= 10**15:
        raise argparse.ArgumentTypeError(f"{text[:30]!r} must be between 1 and 1e15")
    return n


def bounded_float(low: float, high: float, unit: str):
    """An ``argparse`` type: a number in ``[low, high]`` (so finite), else a usage error
    naming the range (exit 2 with the option named)."""
    def parse(text: str) -> float:
        try:
            x = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text[:30]!r} is not a number") from None
        if not low <= x <= high:
            raise argparse.ArgumentTypeError(f"{text[:30]!r} is outside [{low:g}, {high:g}] {unit}")
        return x
    parse.__name__ = "number"
    return parse


def add_max_steps(p: argparse.ArgumentParser) -> None:
    """``--max-steps N``: the most base steps a run may take."""
    p.add_argument("--max-steps", type=positive_int, metavar="N",
                   help="allow up to N base steps per run (default 1e8; a run that would take "
                        "more is refused before it starts)")


def add_log_level(p: argparse.ArgumentParser) -> None:
    """``--log-level LEVEL``: which FMU messages and which of ours are shown (``cosim.cli.main``)."""
    p.add_argument("--log-level", choices=tuple(LOG_LEVELS), default="warning", metavar="LEVEL",
                   help="messages shown on stderr, as cosim-cli: error, warning (default), info "
                        "(also turns the FMUs' debug logging on), debug, trace")


def progress_wanted(args) -> bool:
    """``--progress``/``--no-progress``, else whether stderr is a terminal."""
    if getattr(args, "progress", None) is not None:
        return args.progress
    return sys.stderr.isatty()
