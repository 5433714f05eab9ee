"""The communication step an exported system needs in a host that exchanges once per step.

Most co-simulation hosts (ecos, libcosim's ``fixedStep``) step every component once per
communication step and then pass the outputs on: Jacobi exchange. An exported SSP system also
has its summed connections as ``SignalSum`` components, each a step of delay on its path
under Jacobi. The topology's own step is chosen for its own master (Gauss-Seidel, summed
connections inside the master): the exported system may diverge at it.

:func:`exchange_step` measures the step: it runs the system as exported (``SignalSum``
components included) under Jacobi exchange at the topology's step, then at half of it, and so
on, until the run reaches the stop time with finite outputs and every recorded output is
within ``tolerance`` of the reference run (the topology as loaded, summed connections inside
the master, under its own algorithm, usually Gauss-Seidel, at the same step: the error is the
exchange's, not the step's), relative to that output's range over the run. The error is the largest over outputs
and recorded times of ``|y_jacobi - y_ref| / (max y_ref - min y_ref)``; outputs constant in
the reference are left out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from cosim.engine.structure.system import System

__all__ = ["StepSearch", "StepFinding", "exchange_step", "with_step"]


@dataclass(frozen=True)
class StepSearch:
    """How :func:`exchange_step` searches.

    Parameters
    ----------
    tolerance : float
        Largest accepted error, relative to each output's range (default 2 %).
    halvings : int
        How many times the step may be halved (default 5: down to 1/32 of it).
    """

    tolerance: float = 0.02
    halvings: int = 5


@dataclass(frozen=True)
class StepFinding:
    """What :func:`exchange_step` measured.

    Attributes
    ----------
    step : float or None
        The largest step tried that is stable and within the tolerance (s); None if none.
    error : float
        Its error relative to the reference (nan when none was found).
    reference : str
        The reference run, e.g. ``"gauss-seidel at 0.001 s"``.
    tried : tuple of (float, str)
        Each step tried (s) and what it gave (``"error 0.31 %"``, ``"diverged at t = 0.345 s"``).
    """

    step: float | None
    error: float
    reference: str
    tried: tuple[tuple[float, str], ...]

    def summary(self, tolerance: float) -> str:
        """One line for stderr and the exported file."""
        tried = "; ".join(f"{h * 1e3:g} ms: {what}" for h, what in self.tried)
        if self.step is None:
            return (f"no communication step found at which the exported system runs under Jacobi "
                    f"exchange within {tolerance:.3g} of each output's range of {self.reference} "
                    f"({tried})")
        return (f"communication step {self.step:g} s: the exported system under Jacobi exchange "
                f"(every component once per step, then the values passed on) is within "
                f"{self.error:.2%} of each output's range of {self.reference} (tolerance "
                f"{tolerance:.0%}; {tried})")


def with_step(system: System, step: float, algorithm: str | None = None) -> System:
    """``system`` at base step ``step``: every component's own step scaled alike."""
    ex = system.experiment
    scale = step / ex.step
    components = {n: replace(c, step=None if c.step is None else c.step * scale)
                  for n, c in system.components.items()}
    return replace(system, components=components,
                   experiment=replace(ex, step=step, algorithm=algorithm or ex.algorithm))


def _run(system: System):
    """Run in memory; the FMUs' messages are not echoed (a diverging trial logs its failure,
    which :class:`StepFinding` reports as ``diverged at t``)."""
    from cosim.engine.execution import RunOptions, simulate
    from cosim.engine.fmi.slave import FMU_LOGGER
    was, FMU_LOGGER.disabled = FMU_LOGGER.disabled, True
    try:
        result = simulate(system, RunOptions(out_dir=None, record=True, memory=True))
    finally:
        FMU_LOGGER.disabled = was
    rows = result.recording.results() if result.recording is not None else None
    return result, rows


def _error(rows, ref) -> float:
    t_ref = ref["time"]
    worst = 0.0
    for name in ref.dtype.names:
        if name == "time" or name not in rows.dtype.names:
            continue
        y_ref = ref[name].astype(float)
        span = float(np.max(y_ref) - np.min(y_ref))
        if not span > 0.0:
            continue
        y = np.interp(t_ref, rows["time"], rows[name].astype(float))
        worst = max(worst, float(np.sqrt(np.mean((y - y_ref) ** 2))) / span)
    return worst


def exchange_step(reference: System, exported: System,
                  search: StepSearch = StepSearch()) -> StepFinding:
    """Measure the step of ``exported`` under Jacobi exchange (module docstring).

    Parameters
    ----------
    reference : System
        The topology as loaded (its algorithm and step make the reference run).
    exported : System
        The system as exported (e.g. with summing components, :func:`.export_ssp.expand_sums`).
    search : StepSearch

    Returns
    -------
    StepFinding
    """
    ex = reference.experiment
    label = f"{ex.algorithm} (cosim run) at the same step"
    tried = []
    h = exported.experiment.step
    for _ in range(search.halvings + 1):
        result, rows = _run(with_step(exported, h, "jacobi"))
        if not result.ok:
            tried.append((h, f"diverged at t = {result.t_end:.4g} s"))
        else:
            ref_result, ref = _run(with_step(reference, h))
            if not ref_result.ok or ref is None or len(ref) == 0:
                tried.append((h, f"the reference failed at t = {ref_result.t_end:.4g} s"))
            else:
                error = _error(rows, ref)
                tried.append((h, f"error {error:.2%}"))
                if error <= search.tolerance:
                    return StepFinding(h, error, label, tuple(tried))
        h /= 2
    return StepFinding(None, math.nan, label, tuple(tried))
