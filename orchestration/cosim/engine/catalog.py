"""Named FMUs and named topologies that applications lend the engine.

The engine knows no model by name. An application (this distribution's
:mod:`cosim.teleop`, or a third party's) registers a *catalog*
under the entry-point group ``cosim.catalog``; its object has

``fmu_names``
    tuple of str: FMU names a topology may use as ``"fmu": NAME``;
``fmu_path(name) -> Path``
    the FMU file for one of them (built or fetched on demand; raises on failure);
``topologies() -> dict[str, Path]``
    named topology files (``cosim run NAME``);
``default_topology``
    str or None: what ``cosim run`` runs without a topology argument.

and optionally ``announce(names)``: the named FMUs a topology is about to ask
for, so a catalog that builds on demand can count its builds over them.

Several catalogs merge in entry-point name order (the first one naming an
FMU or topology wins). The merged view is :func:`catalog`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

__all__ = ["Catalog", "catalog", "ENTRY_POINT_GROUP"]

ENTRY_POINT_GROUP = "cosim.catalog"


@dataclass(frozen=True)
class Catalog:
    """The merged view of every installed catalog (see the module docstring)."""

    members: tuple[Any, ...]

    @property
    def fmu_names(self) -> tuple[str, ...]:
        names: list[str] = []
        for m in self.members:
            names += [n for n in m.fmu_names if n not in names]
        return tuple(names)

    def fmu_path(self, name: str) -> Path:
        """The FMU file of a named FMU (``KeyError`` when no catalog names it)."""
        for m in self.members:
            if name in m.fmu_names:
                return Path(m.fmu_path(name))
        raise KeyError(name)

    def announce(self, names) -> None:
        """Tell each catalog that has ``announce`` the named FMUs about to be asked for (its own)."""
        for m in self.members:
            tell = getattr(m, "announce", None)
            if tell is not None:
                tell([n for n in names if n in m.fmu_names])

    def topologies(self) -> dict[str, Path]:
        found: dict[str, Path] = {}
        for m in self.members:
            for name, path in m.topologies().items():
                found.setdefault(name, Path(path))
        return found

    @property
    def default_topology(self) -> str | None:
        return next((m.default_topology for m in self.members if m.default_topology), None)


@lru_cache(maxsize=1)
def catalog() -> Catalog:
    """Every catalog installed under :data:`ENTRY_POINT_GROUP`, merged."""
    from importlib.metadata import entry_points
    eps = sorted(entry_points(group=ENTRY_POINT_GROUP), key=lambda ep: ep.name)
    return Catalog(tuple(ep.load() for ep in eps))
