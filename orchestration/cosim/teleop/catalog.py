"""The teleoperator application's catalog for the engine (:mod:`cosim.engine.catalog`):
the built-in FMUs and the shipped topologies."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from cosim.teleop import builtin

fmu_names = builtin.BUILTIN_FMUS
fmu_path = builtin.fmu_path
announce = builtin.announce
default_topology = "teleop_foam"


def topologies() -> dict[str, Path]:
    """Topologies shipped with cosim: name -> path (``cosim run figure5``)."""
    folder = Path(str(resources.files("cosim.teleop").joinpath("topologies")))
    return {p.stem: p for p in sorted(folder.glob("*.json"))}
