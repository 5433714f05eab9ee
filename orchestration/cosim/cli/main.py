"""The ``cosim`` command: the parser and the entry point.

Each command is one module of :mod:`cosim.cli` with ``add_parser(subparsers)``
(cheap: argparse only) and ``command(args) -> int`` (imports what it needs when
it runs), so ``cosim --help`` loads neither fmpy, python-control, scipy nor dask.
Exit codes: :mod:`cosim.exit_codes`. Bad input prints every problem (file, JSON
path, message, suggestion) to stderr, never a Python traceback. SIGINT and
SIGTERM stop a command cleanly (:mod:`cosim.engine.interrupt`; exit 130 / 143);
a file that cannot be read or written where no command expected it is reported
with its name (exit 3). FMU messages at fmi2Warning or worse are printed with
the component's name (``fmu warning:`` / ``fmu error:``); only ``--log-level
error`` hides the warnings.

``--log-level`` (run, check, sweep; cosim-cli's levels, default ``warning``):
``error`` shows only errors (FMU errors, ours) and hides our warnings and the
build progress; ``warning`` adds FMU and our warnings; ``info`` adds the FMUs'
fmi2OK messages (with their debug logging turned on,
:mod:`cosim.engine.fmi.slave`) and our ``cosim info:`` lines (a run's set-up
and stepping times, :data:`cosim.engine.execution.LOG`); ``debug`` adds
``cosim debug:`` lines (each FMU instantiated); ``trace`` shows what
``debug`` shows (cosim has no finer messages). Build progress (``building FMU NAME
(k/n)...``, :mod:`cosim.teleop.builtin`) is shown at every level but ``error``.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import re
import sys
import textwrap
import warnings
from typing import Sequence

from cosim import __version__
from cosim.cli.common import LOG_LEVELS, err
from cosim.exit_codes import BY_COMMAND, EXIT_BAD_INPUT, EXIT_FAILED, EXIT_OK

__all__ = ["main", "build_parser", "COMMANDS", "TOPOLOGY_ARGUMENTS"]

#: The command modules of :mod:`cosim.cli`, in ``cosim --help`` order.
COMMANDS = ("run", "check", "build", "describe", "graph", "schema", "analyze", "export",
            "identify", "report", "sweep")


#: Positional arguments that name a topology: their command's help lists the shipped names.
TOPOLOGY_ARGUMENTS = ("topology", "topologies", "target")


class HelpFormatter(argparse.HelpFormatter):
    """argparse's formatter, but a description or epilog keeps its paragraphs (blank lines)
    and its list items (lines that start with two spaces, wrapped under their text)."""

    def _fill_text(self, text, width, indent):
        paragraphs = []
        for para in text.split("\n\n"):
            lines, prose = [], []
            for line in para.splitlines():
                if line.startswith("  "):
                    head = re.match(r"\s*\S+\s+", line)
                    hang = " " * (len(head.group(0)) if head else 4)
                    lines.append(textwrap.fill(line.strip(), width,
                                               initial_indent=indent + line[:len(line) - len(line.lstrip())],
                                               subsequent_indent=indent + hang,
                                               break_on_hyphens=False))
                else:
                    prose.append(line)
            if prose:
                lines.insert(0, textwrap.fill(" ".join(prose), width, initial_indent=indent,
                                              subsequent_indent=indent, break_on_hyphens=False))
            paragraphs.append("\n".join(lines))
        return "\n\n".join(paragraphs)


def exit_code_text(command: str) -> str:
    """The ``exit codes:`` paragraph of ``cosim COMMAND --help`` (:data:`cosim.exit_codes.BY_COMMAND`)."""
    return "exit codes:\n" + "\n".join(f"  {code:<3} {meaning}" for code, meaning in BY_COMMAND[command])


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``cosim`` (one subcommand per module in :data:`COMMANDS`).

    Each command's help gets its exit codes and, when it takes a topology, the shipped names.
    """
    from cosim.engine.catalog import catalog
    shipped = ", ".join(catalog().topologies())
    parser = argparse.ArgumentParser(
        prog="cosim", description="FMI 2.0 and 3.0 co-simulation with port-energy accounting. "
                                  "'cosim COMMAND --help' describes a command, its options and "
                                  "its exit codes; docs/cli.md lists them all.",
        epilog=f"Shipped topologies (run them by name): {shipped}.", formatter_class=HelpFormatter)
    parser.add_argument("--version", action="version", version=f"cosim {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMANDS:
        importlib.import_module(f"cosim.cli.{name}").add_parser(sub)
    for command, p in sub.choices.items():
        p.formatter_class = HelpFormatter
        takes_topology = any(a.dest in TOPOLOGY_ARGUMENTS and not a.option_strings for a in p._actions)
        p.epilog = exit_code_text(command) + (
            f"\n\nshipped topologies (give the name as TOPOLOGY): {shipped}" if takes_topology else "")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``cosim`` console script; returns the exit code."""
    from cosim.engine import interrupt
    if argv is None:                         # this process's own command line: it ends after it
        interrupt.ignore_at_exit()
    try:
        with interrupt.handling(to_exit=argv is None):
            try:
                return _main(argv)
            except interrupt.Interrupted as exc:
                return _interrupted(exc)
    except interrupt.Interrupted as exc:     # in the microseconds the handlers are swapped
        return _interrupted(exc)


def _interrupted(exc) -> int:
    """``interrupted by SIGINT`` on stderr; the exit code 130 (143 for SIGTERM)."""
    from cosim.engine import interrupt
    err(f"interrupted by {interrupt.signal_name(exc.signum)}")
    return exc.exit_code


def _main(argv) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:          # --help, --version, usage errors (2)
        return int(exc.code or 0) if not isinstance(exc.code, str) else EXIT_BAD_INPUT
    level = LOG_LEVELS[getattr(args, "log_level", None) or "warning"]
    with warnings.catch_warnings(), _messages(level):
        warnings.showwarning = _show_warning if level <= logging.WARNING else _drop_warning
        try:
            return args.func(args)
        except BrokenPipeError:        # `cosim inspect X | head`: the reader left; not an error of ours
            _silence_stdout()
            return EXIT_OK
        except OSError as exc:         # a file no check foresaw (a full disk, a removed folder)
            name = f"{exc.filename}: " if exc.filename else ""
            err(f"error: {name}{exc.strerror or exc}")
            return EXIT_FAILED


def _silence_stdout() -> None:
    """Point stdout at /dev/null so the interpreter's final flush does not fail again."""
    import os
    try:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    except OSError:  # pragma: no cover - no stdout file descriptor at all
        pass


class _Formatter(logging.Formatter):
    """``fmu warning: ...`` for FMU messages, ``cosim info: ...`` for ours; build progress as is."""

    def format(self, record) -> str:
        if record.name == "cosim.build":
            return record.getMessage()
        kind = ("error" if record.levelno >= logging.ERROR else "warning"
                if record.levelno >= logging.WARNING else "info"
                if record.levelno >= logging.INFO else "debug")
        who = "fmu" if record.name == "cosim.fmu" else "cosim"
        return f"{who} {kind}: {record.getMessage()}"


class _messages:
    """For the block: the ``cosim`` loggers (FMU messages ``cosim.fmu``, build progress
    ``cosim.build``, ours) to stderr, at ``level`` (module docstring)."""

    def __init__(self, level: int):
        self.level = level

    def __enter__(self):
        self.handler = logging.StreamHandler(sys.stderr)
        self.handler.setFormatter(_Formatter())
        self.saved = []
        for name, level in (("cosim", self.level),
                            ("cosim.build", logging.INFO if self.level <= logging.WARNING
                             else logging.ERROR)):
            logger = logging.getLogger(name)
            self.saved.append((logger, logger.level, logger.propagate))
            logger.setLevel(level)
        root = self.saved[0][0]
        root.addHandler(self.handler)
        root.propagate = False
        return self

    def __exit__(self, *exc):
        self.saved[0][0].removeHandler(self.handler)
        for logger, level, propagate in self.saved:
            logger.setLevel(level)
            logger.propagate = propagate


def _drop_warning(*args, **kwargs) -> None:
    """``--log-level error``: our warnings are not shown."""


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """Warnings as one ``warning: ...`` line on stderr (no source line)."""
    err(f"warning: {message}")


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
