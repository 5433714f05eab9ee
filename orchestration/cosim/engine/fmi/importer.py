"""The one place that tells FMI 2.0 from FMI 3.0: slaves and variable views by ``fmiVersion``.

:func:`open_slave` loads an FMU as :class:`~cosim.engine.fmi.slave.FMUSlave`
(FMI 2.0) or :class:`~cosim.engine.fmi.v3.FMI3Slave` (FMI 3.0) from its
modelDescription's ``fmiVersion``; :func:`interface_problem` and
:func:`engine_variables` give the topology loader the same view of either
version without loading a binary. Other versions (FMI 1.0) are refused.
"""

from __future__ import annotations

from pathlib import Path

from cosim.engine.errors import ConfigurationError

__all__ = ["SUPPORTED", "INT_RANGES", "SCALAR_TYPES", "major_version", "interface_problem", "engine_variables", "open_slave"]

#: The FMI major versions cosim runs.
SUPPORTED = ("2", "3")

#: The engine's variable types (an FMI 3.0 array, Binary or Clock variable has none of them).
SCALAR_TYPES = ("Real", "Integer", "Boolean", "Enumeration", "String")

#: FMI 3.0 integer type -> its (min, max) (FMI 3.0 section 2.2.2); FMI 2.0's Integer is Int32.
INT_RANGES = {f"{u}Int{b}": ((0, 2**b - 1) if u else (-2**(b - 1), 2**(b - 1) - 1))
              for u in ("", "U") for b in (8, 16, 32, 64)}
INT_RANGES["Enumeration"] = INT_RANGES["Int64"]


def major_version(md) -> str:
    """``"2"`` or ``"3"`` (or another major number) of an fmpy ``ModelDescription``."""
    return str(md.fmiVersion).split(".")[0]


def interface_problem(md, file_name: str) -> str | None:
    """Why ``md`` cannot be run as a co-simulation slave (a sentence naming ``file_name``), or None."""
    major = major_version(md)
    if major not in SUPPORTED:
        return (f"{file_name} is FMI {md.fmiVersion}; cosim runs FMI 2.0 and FMI 3.0 "
                "co-simulation FMUs")
    if major == "3":
        from cosim.engine.fmi.v3 import interface_problem as v3_problem
        return v3_problem(md, file_name)
    if md.coSimulation is None:
        return f"{file_name} does not support co-simulation (model exchange only)"
    return None


def engine_variables(md) -> dict:
    """Name -> variable of ``md``, each with the engine's ``type`` (FMI 2.0: fmpy's own objects;
    FMI 3.0: :class:`~cosim.engine.fmi.v3.EngineVariable`, ``Float64`` seen as ``Real`` ...,
    an array's elements ``y[1]``, ``y[2]``, ... after it: :func:`~cosim.engine.fmi.v3.engine_view`)."""
    if major_version(md) == "3":
        from cosim.engine.fmi.v3 import engine_view
        return engine_view(md)
    return {v.name: v for v in md.modelVariables}


def open_slave(name: str, fmu_path, unzip_dir=None):
    """Load the FMU at ``fmu_path`` as the slave of its FMI version (not yet instantiated).

    Raises
    ------
    ConfigurationError
        The file is missing or unreadable, not FMI 2.0/3.0, or has no co-simulation interface.
    """
    from cosim.engine.fmi.slave import FMUSlave, read_model_description
    path = Path(fmu_path)
    md = read_model_description(name, path)
    problem = interface_problem(md, path.name)
    if problem:
        raise ConfigurationError(f"component {name!r}: {problem}")
    if major_version(md) == "3":
        from cosim.engine.fmi.v3 import FMI3Slave
        return FMI3Slave(name, path, unzip_dir, model_description=md)
    return FMUSlave(name, path, unzip_dir, model_description=md)
