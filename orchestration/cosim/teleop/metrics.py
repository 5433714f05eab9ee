"""Scenario metrics of one run folder, for ``cosim sweep`` (``--metrics``).

A metric function has the signature ``f(run_dir, summary) -> dict[str, float]``:
``run_dir`` is a run's folder (``results.csv``, ``energy.csv``), ``summary``
its ``summary.json`` content (:meth:`cosim.engine.execution.RunResult.summary`). The
sweep adds ``summary["parameters"]``, the run's Real parameter values by
``"component.variable"``. It returns ``{}`` when the run did not record what
it needs, so a metric is safe on any topology; its ``needs`` attribute names
what it reads, so the sweep says before it runs when a topology records none of
it (:func:`cosim.engine.sweep.metric_notes`).

:func:`scenario_metrics` is the teleoperator-probing-foam transparency of the
paper's section IV.C (Fig. 9): the monolithic reference's definition
(``teleop_models.scenario.ScenarioResult``) applied to the recorded columns,
with the models' defaults (``ScenarioConfig.contact_depth``,
``EnvironmentParams.x_wall``).
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
from teleop_models.environment import EnvironmentParams
from teleop_models.scenario import ScenarioConfig, ScenarioResult

__all__ = ["scenario_metrics", "CONTACT_DEPTH", "DEFAULT_X_WALL"]

#: Penetration (m) beyond which a sample counts as "in contact" (section IV.C):
#: the monolithic reference's ``ScenarioConfig.contact_depth`` (2 mm).
CONTACT_DEPTH: float = ScenarioConfig.contact_depth
#: The Environment FMU's default wall position (m), ``EnvironmentParams.x_wall``, used when
#: the summary does not carry ``parameters["foam.x_wall"]`` (a plain ``cosim run`` folder).
DEFAULT_X_WALL: float = EnvironmentParams.x_wall

_HAND, _FOAM = "operator.f_u", "foam.f_e"
_POSITIONS = ("joint.q2", "master.x")   # joint position first; the master's handle as fallback


def _columns(results_csv: Path, names: list[str]) -> dict[str, np.ndarray] | None:
    """The named columns of a results.csv, or ``None`` when one is missing."""
    with open(results_csv, newline="") as f:
        header = next(csv.reader(f), [])
    index = {name: i for i, name in enumerate(header)}
    if any(n not in index for n in names):
        return None
    data = np.loadtxt(results_csv, delimiter=",", skiprows=1, ndmin=2,
                      usecols=[index[n] for n in names])
    return {n: data[:, k] for k, n in enumerate(names)}


def scenario_metrics(run_dir: Path, summary: dict, *, contact_depth: float = CONTACT_DEPTH,
                     x_wall: float | None = None) -> dict[str, float]:
    """Transparency of the teleoperator probing foam (Fig. 9, section IV.C).

    Parameters
    ----------
    run_dir : Path
        A run folder with ``results.csv`` recording ``operator.f_u`` (N, the
        hand's force on the master), ``foam.f_e`` (N, the foam's force on the
        joint, >= 0) and ``joint.q2`` (m; else ``master.x`` stands in for
        the probe position).
    summary : dict
        The run's summary; ``summary["parameters"]["foam.x_wall"]`` (m) is the
        wall position (default :data:`DEFAULT_X_WALL`).
    contact_depth : float
        A sample is in contact when the penetration ``q2 - x_wall`` exceeds
        this (m): the monolithic reference's own
        :attr:`teleop_models.scenario.ScenarioResult.in_contact` and force
        errors are evaluated on the recorded columns.
    x_wall : float, optional
        Override the wall position (m).

    Returns
    -------
    dict
        ``force_error_mean`` and ``force_error_max``: mean and max of
        ``|f_u - f_e|`` (N) over the recorded samples in contact (NaN when
        no sample is), ``peak_foam_force``: max ``f_e`` (N). ``{}`` when
        ``results.csv`` or one of the columns is absent.
    """
    results = Path(run_dir) / "results.csv"
    if not results.is_file():
        return {}
    position = None
    for name in _POSITIONS:
        cols = _columns(results, [_HAND, _FOAM, name])
        if cols is not None:
            position = name
            break
    if position is None or len(cols[_FOAM]) == 0:
        return {}
    if x_wall is None:
        x_wall = float((summary.get("parameters") or {}).get("foam.x_wall", DEFAULT_X_WALL))
    config = ScenarioConfig(environment=EnvironmentParams(x_wall=x_wall), contact_depth=contact_depth)
    run = ScenarioResult(config, {"q2": cols[position], "f_u": cols[_HAND], "f_e": cols[_FOAM]})
    touching = bool(run.in_contact.any())
    return {"force_error_mean": run.force_error_in_contact if touching else math.nan,
            "force_error_max": run.max_force_error_in_contact if touching else math.nan,
            "peak_foam_force": float(np.max(cols[_FOAM]))}


#: What :func:`scenario_metrics` reads (one of each group recorded; component names of the
#: shipped teleoperator topologies).
scenario_metrics.needs = ((_HAND,), (_FOAM,), _POSITIONS)
