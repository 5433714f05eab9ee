"""A topology as content: what a process that shares no files with the client needs to load it.

A sweep's client resolves the topology once (:func:`pack_topology`): the JSON
document as read, the client's file name (for messages only, never read
elsewhere) and, per component, the sha256 and file name of the FMU the
loader resolved it to (a built-in FMU is built or found by the client; a
relative path is resolved against the client's topology folder). The FMU
files travel separately, by content hash (:mod:`cosim.engine.cluster`).
:func:`unpack` loads the document where the FMUs are, given a map from
sha256 to a local file: the loader sees every ``fmu`` as that absolute path.

No Dask here: serial sweeps use the same path with the client's own files.
"""

from __future__ import annotations

import copy
import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

from cosim.engine.errors import CosimError
from cosim.engine.structure.overrides import Overrides
from cosim.engine.structure.system import System
from cosim.engine.structure.topology import load_document

__all__ = ["PackedTopology", "pack_topology", "unpack", "file_sha256", "local_fmus", "cosim_version",
           "NotShipped"]

_CHUNK = 1 << 20
_LOCAL: dict[str, Path] = {}      # sha256 -> this process's copy (filled by cluster.FmuCache.setup)


def cosim_version() -> str:
    """``cosim.__version__`` of this process."""
    import cosim
    return cosim.__version__


def local_fmus() -> dict[str, Path]:
    """The FMUs shipped to this process (sha256 -> file; empty outside a Dask worker)."""
    return _LOCAL


class NotShipped(CosimError):
    """An FMU of a packed topology is not in this process (not shipped here): a failure, not bad input."""


@dataclass(frozen=True)
class PackedTopology:
    """A resolved topology without paths of the machine that packed it.

    Attributes
    ----------
    document : dict
        The topology JSON document, as read (``fmu`` fields as written).
    source : str
        The file it was read from, on the client: named in the loader's
        messages and the system's name when the document has none. Never read.
    fmus : tuple of (str, str, str)
        ``(component, sha256, file name)`` per component.
    """

    document: dict
    source: str
    fmus: tuple[tuple[str, str, str], ...]

    @property
    def hashes(self) -> tuple[str, ...]:
        """The distinct FMU contents (sha256), in component order."""
        return tuple(dict.fromkeys(sha for _, sha, _ in self.fmus))


def file_sha256(path: str | Path) -> str:
    """The sha256 of a file's bytes (hex)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(_CHUNK), b""):
            h.update(block)
    return h.hexdigest()


def pack_topology(document: dict, source: str | Path, system: System) -> tuple[PackedTopology, dict[str, Path]]:
    """Pack ``document`` (read from ``source``), whose loaded form is ``system``.

    Parameters
    ----------
    document : dict
        The topology document (:func:`~cosim.engine.structure.topology.read_topology`).
    source : str or Path
        Its file.
    system : System
        ``document`` loaded on this machine: its components' ``fmu`` are the
        resolved FMU files.

    Returns
    -------
    PackedTopology
    dict of str to Path
        sha256 -> the FMU file on this machine, one entry per distinct content.
    """
    files: dict[str, Path] = {}
    hashes: dict[Path, str] = {}
    fmus = []
    for name, comp in system.components.items():
        path = Path(comp.fmu).resolve()
        if path not in hashes:
            hashes[path] = file_sha256(path)
            files.setdefault(hashes[path], path)
        fmus.append((name, hashes[path], path.name))
    return PackedTopology(copy.deepcopy(document), str(source), tuple(fmus)), files


def unpack(packed: PackedTopology, files: Mapping[str, Path], overrides: Overrides | None = None,
           **given) -> System:
    """Load ``packed`` with its FMUs at ``files`` (sha256 -> local file).

    ``overrides`` and the keyword fields ``given`` (``stop=``, ``sets=``, ...)
    are the load-time :class:`~cosim.engine.structure.overrides.Overrides`, as
    for :func:`~cosim.engine.structure.topology.load_document`.

    Raises
    ------
    NotShipped
        An FMU of the topology is not in ``files`` (not shipped to this process).
    TopologyError
        As :func:`~cosim.engine.structure.topology.load_document` (e.g. a bad
        override); messages name ``packed.source``.
    """
    doc = copy.deepcopy(packed.document)
    folder = None
    for comp, sha, name in packed.fmus:
        path = files.get(sha)
        if path is None:
            raise NotShipped(f"component {comp!r}: its FMU {name} (sha256 {sha[:12]}...) "
                             "was not shipped to this process")
        doc["components"][comp]["fmu"] = str(path)
        folder = folder or Path(path).parent
    return load_document(doc, packed.source, base_dir=folder or Path.cwd(),
                         overrides=Overrides.of(overrides, **given))
