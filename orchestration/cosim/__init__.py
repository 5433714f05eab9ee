"""cosim: an fmpy-based FMI co-simulation orchestrator with port-energy accounting.

:mod:`cosim.engine` is generic FMI: FMUs, connections and energy, never friction physics.
:mod:`cosim.teleop` is the teleoperator application on it; :mod:`cosim.cli` the command line;
:mod:`cosim.api` the same as Python functions (docs/api.md)::

    import cosim
    result = cosim.run("teleop_foam", stop=1.0)
    result.results["joint.q2"], result.verdicts

The names below come from :mod:`cosim.api` and the engine's errors, imported
on first use, so ``import cosim`` (and ``cosim --help``) stays light.
"""

__version__ = "0.1.0"

_LAZY = {
    "run": "cosim.api", "check": "cosim.api", "load": "cosim.api", "sweep": "cosim.api",
    "load_system": "cosim.api", "simulate": "cosim.api", "Result": "cosim.api",
    "Check": "cosim.api", "verdict_of": "cosim.api", "Overrides": "cosim.api",
    "TopologyError": "cosim.engine.structure.topology", "Problem": "cosim.engine.structure.topology",
    "CosimError": "cosim.engine.errors", "ConfigurationError": "cosim.engine.errors",
    "FMUError": "cosim.engine.errors",
}

__all__ = ["__version__", *_LAZY]


def __getattr__(name: str):
    """The public API on first use (module-level ``__getattr__``, PEP 562)."""
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'cosim' has no attribute {name!r}")
    import importlib
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
