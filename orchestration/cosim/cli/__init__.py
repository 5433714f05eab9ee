"""The ``cosim`` command line: one module per command over the engine and the teleoperator application."""

from cosim.cli.main import main

__all__ = ["main"]
