"""Theorem I map (Mahvash & Okamura 2007, section III.C-D) by co-simulating the FMUs.

Theorem I: the two-port of Fig. 5 (friction compensator eq. 10 + tendon joint eq. 6 without actuator
friction, eq. 7) is passive with ``e0 = 2 f_cb2 Delta_comp`` if

1. ``f_CC <= f_cb2`` and
2. ``Delta_tendon <= Delta_comp``, ``Delta_tendon`` the *peak-to-peak* lag ``max(q1-q2) - min(q1-q2)``
   (docs/models.md: the paper's ``max |q1 - q2|`` is not sufficient).

The map sweeps ``f_CC / f_cb2`` and ``Delta_comp / Delta_tendon`` and co-simulates every point with the
shipped topology ``theorem1_map`` (one compensator element, element 2, on a joint with ``f_c1 = 0``,
driven by the controller eq. 2 tracking a sine reference, in free space). In free space the joint
breaks away at tendon force ``+-f_cb2``, so ``Delta_tendon = 2 f_cb2 / k_t`` (0.09 mm for the default
joint). A map point ``(r_f, r_d)`` is the element ``f_CC = r_f f_cb2``, ``Delta_comp = r_d Delta_tendon``,
i.e. ``delta_c2 = Delta_comp`` and ``k_c2 = 2 f_CC / Delta_comp`` (eq. 10: ``f_CC = k_c Delta/2``).

Adversarial input (per point, the minimum of ``min_t (E + e0)`` over the strokes is mapped):

* *stuck-joint strokes* (the ``Delta`` side): a sine reference of amplitude ``A*`` makes the
  actuator swing exactly ``Delta_tendon`` while the joint stays stuck: quasi-statically the tendon
  force at the actuator's extreme is ``K (A - Delta_tendon/2) + sum f_CC - f_c1 = f_cb2``, so
  ``A* = Delta_tendon/2 + (f_cb2 + f_c1 - sum f_CC) / K``. Each stroke then slides the slider
  ``Delta_tendon - Delta_comp`` while no joint friction dissipates: active after enough strokes when
  ``Delta_comp < Delta_tendon`` (eq. 24 fails), never when ``Delta_comp >= Delta_tendon``.
* *large strokes* (the ``f_CC`` side): amplitude ``n Delta_tendon`` (``n = 5``); while both slide, the
  network gains ``(f_CC - f_cb2)`` per metre of travel (eq. 19), so it is active after enough travel
  when ``f_CC > f_cb2``.

Energy: the ``theorem1`` passivity entry of the topology (ports ``controller.f_s`` x ``joint.v1`` in,
``environment.f_e`` x ``joint.v2`` out; ``e0 = 2 * joint.f_c2 * compensator.delta_c2``); the passivity
observer's ``min_t (E(t) + e0)`` is read from each run's summary. Runs go through the sweep engine's
point runner (:func:`cosim.engine.sweep.run_point`) on a Dask ``LocalCluster``; the map's points are not a
cartesian product of FMU parameters (``k_c2`` depends on both ratios), so they are submitted as a
list rather than as a :class:`~cosim.engine.sweep.SweepSpec` grid.

Section III.D (several elements, each paired with a friction surface): :data:`MULTI_CASES` on
``theorem1_map_multi`` (two elements, joint with actuator friction ``f_c1``), conditions checked per
pair (:func:`multi_conditions`: element 1 with the actuator, lag 0; element 2 with the joint, lag
``Delta_tendon``) against the co-simulated margins.

The conditions are the model package's own (:func:`teleop_models.passivity.check_theorem1`,
:func:`~teleop_models.passivity.check_multiple_elements`), not restated here.
"""

from __future__ import annotations

import math
import tempfile
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Sequence

import numpy as np
from teleop_models.compensator import CompensatorElement
from teleop_models.passivity import ElementPairing, check_multiple_elements, check_theorem1, tendon_lag

from cosim.engine.structure.system import System, VarRef
from cosim.engine.structure.topology import load_topology, model_description

__all__ = ["Plant", "MapConfig", "QUICK_MAP", "MultiCase", "MULTI_CASES", "PointResult",
           "plant_of", "in_region", "element_parameters", "stuck_amplitude", "quasi_static_gain",
           "stroke_amplitudes", "run_map",
           "map_cases", "run_points", "run_metrics", "aggregate", "judge_map", "multi_conditions",
           "check_multi", "plot_map", "reproduce", "TOPOLOGY", "TOPOLOGY_MULTI", "PASSIVITY"]

#: Shipped topologies (orchestration/cosim/topologies/) and the passivity entry they declare.
TOPOLOGY = "theorem1_map"
TOPOLOGY_MULTI = "theorem1_map_multi"
PASSIVITY = "theorem1"
#: The metric function run on every point (``module:function`` for the sweep's point runner).
METRICS = f"{__name__}:run_metrics"


# --------------------------------------------------------------------------- plant
@dataclass(frozen=True)
class Plant:
    """Plant numbers of a topology (read from its FMU parameters).

    Attributes
    ----------
    f_cb2 : float
        Joint Coulomb level ``joint.f_c2`` (N, eq. 8).
    f_c1 : float
        Actuator Coulomb level ``joint.f_c1`` (N; 0 for Theorem I, eq. 7).
    k_t : float
        Tendon stiffness ``joint.k_t`` (N/m).
    K : float
        Controller stiffness ``controller.K`` (N/m, eq. 2).
    """

    f_cb2: float
    f_c1: float
    k_t: float
    K: float

    @property
    def lag(self) -> float:
        """Free-space peak-to-peak tendon lag ``Delta_tendon = 2 f_cb2 / k_t`` (m), :func:`teleop_models.passivity.tendon_lag`."""
        return tendon_lag(self.k_t, 0.0, self.f_cb2)


def _value(system: System, name: str) -> float:
    """A Real parameter of ``system``: its override, else the FMU's start value."""
    ref = VarRef.parse(name)
    comp = system.components[ref.component]
    if ref.variable in comp.parameters:
        return float(comp.parameters[ref.variable])
    for v in model_description(comp.fmu).modelVariables:
        if v.name == ref.variable:
            return float(v.start)
    raise KeyError(f"{system.name}: no parameter {name}")


def plant_of(system: System) -> Plant:
    """The :class:`Plant` of a loaded topology (components ``joint`` and ``controller``)."""
    return Plant(_value(system, "joint.f_c2"), _value(system, "joint.f_c1"),
                 _value(system, "joint.k_t"), _value(system, "controller.K"))


def in_region(f_ratio: float, delta_ratio: float) -> bool:
    """Theorem I's region: ``f_CC / f_cb2 <= 1`` and ``Delta_comp / Delta_tendon >= 1`` (boundary included).

    :func:`teleop_models.passivity.check_theorem1` in units of ``f_cb2`` and ``Delta_tendon``
    (its relative tolerance, 1e-12, keeps the boundary inside).
    """
    return check_theorem1(f_ratio, delta_ratio, 1.0, 1.0).passed


def element_parameters(f_cc: float, delta: float, element: int = 2) -> dict[str, float]:
    """FMU parameters of one linear element: ``k_ci = 2 f_CC / Delta`` (eq. 10), ``delta_ci = Delta``.

    Parameters
    ----------
    f_cc : float
        Coulomb level of the element (N), > 0.
    delta : float
        Breakaway distance (m), > 0.
    element : int
        Element index 1..4 of the FrictionCompensator FMU.
    """
    if not (f_cc > 0 and delta > 0):
        raise ValueError(f"element_parameters: f_cc = {f_cc!r} N and delta = {delta!r} m must be > 0")
    return {f"compensator.k_c{element}": CompensatorElement.from_f_cc(f_cc, delta).spring.k,
            f"compensator.delta_c{element}": delta}


def stuck_amplitude(plant: Plant, f_cc_total: float, floor: float = 0.1) -> float:
    """Sine amplitude (m) that swings the actuator over ``Delta_tendon`` with the joint stuck.

    Quasi-static balance at the actuator's extreme ``q1 = Delta_tendon/2`` (joint at 0, tendon force
    ``f_cb2``): ``K (A - Delta_tendon/2) + f_CC,total - f_c1 = f_cb2``. Floored at ``floor *
    Delta_tendon`` (for ``f_CC`` so large that the compensator alone breaks the joint away).
    """
    a = 0.5 * plant.lag + (plant.f_cb2 + plant.f_c1 - f_cc_total) / plant.K
    return max(a, floor * plant.lag)


def quasi_static_gain(plant: Plant, f_cc: float, delta: float, amplitude: float) -> float:
    """Energy the single-element network delivers per stroke, quasi-statically (J; > 0: active).

    The actuator swings ``s = 2 A - 2 (f_cb2 - f_CC) / K`` (the controller's tracking error while
    both slide); the slider then travels ``s - Delta_comp`` and the joint ``s - Delta_tendon`` per
    stroke (none when negative), so eq. 19's ``f_CC D(p) - f_cb2 D(q2)`` grows per stroke by
    ``f_CC max(s - Delta_comp, 0) - f_cb2 max(s - Delta_tendon, 0)``. Damping, inertia and the
    springs' bounded energies are neglected. Assumes ``f_c1 = 0`` (eq. 7).
    """
    s = 2.0 * amplitude - 2.0 * (plant.f_cb2 - f_cc) / plant.K
    return f_cc * max(s - delta, 0.0) - plant.f_cb2 * max(s - plant.lag, 0.0)


# --------------------------------------------------------------------------- configuration
@dataclass(frozen=True)
class MapConfig:
    """The map's axes, strokes and run settings.

    Attributes
    ----------
    f_ratios : tuple of float
        ``f_CC / f_cb2`` values (-).
    delta_ratios : tuple of float
        ``Delta_comp / Delta_tendon`` values (-).
    stuck_scales : tuple of float
        Stuck-joint strokes, as multiples of :func:`stuck_amplitude` (-).
    lag_strokes : tuple of float
        Strokes of amplitude ``n Delta_tendon`` (-), period ``period``.
    large_strokes : tuple of float
        Large strokes, amplitudes as multiples of ``max(Delta_tendon, Delta_comp)`` (largest element)
        (-), period ``large_period``.
    multi_lag_strokes : tuple of float
        ``lag_strokes`` of the section III.D check (with actuator friction the stuck-joint
        amplitude of :func:`stuck_amplitude` does not hold: the actuator sticks at each reversal).
    period : float
        Sine period of the stuck-joint and lag strokes (s).
    large_period : float
        Sine period of the large strokes (s): slower, so that viscous losses (``c1, c2``) stay small.
    stop : float
        Simulated time per run (s).
    workers : int or None
        Dask ``LocalCluster`` worker processes (None: CPU count; 0: serial, no Dask).
    """

    f_ratios: tuple[float, ...] = (0.5, 0.625, 0.75, 0.875, 1.0, 1.125, 1.25, 1.375, 1.5)
    delta_ratios: tuple[float, ...] = (0.5, 0.625, 0.75, 0.875, 1.0, 1.25, 1.5, 1.75, 2.0)
    stuck_scales: tuple[float, ...] = (0.95, 1.0)
    lag_strokes: tuple[float, ...] = ()
    large_strokes: tuple[float, ...] = (5.0,)
    multi_lag_strokes: tuple[float, ...] = (1.0, 2.0, 4.0)
    period: float = 0.25
    large_period: float = 1.0
    stop: float = 3.0
    workers: int | None = None

    def __post_init__(self) -> None:
        for name in ("f_ratios", "delta_ratios"):
            vals = getattr(self, name)
            if not vals or any(not (v > 0 and math.isfinite(v)) for v in vals):
                raise ValueError(f"MapConfig.{name} = {vals!r}: give positive finite ratios")
        if not (self.stuck_scales or self.lag_strokes or self.large_strokes):
            raise ValueError("MapConfig: stuck_scales and large_strokes are both empty: no stroke to run")
        if not (self.period > 0 and self.large_period > 0 and self.stop > 0):
            raise ValueError(f"MapConfig: period = {self.period!r} s, large_period = {self.large_period!r} s "
                             f"and stop = {self.stop!r} s must be > 0")


#: The map of ``reproduce(quick=True)``: 3 x 3 straddling both boundaries (for tests).
QUICK_MAP = MapConfig(f_ratios=(0.75, 1.0, 1.25), delta_ratios=(0.75, 1.0, 1.5),
                      stuck_scales=(1.0,), large_strokes=(5.0,), multi_lag_strokes=(2.0,), stop=2.0,
                      workers=0)


def stroke_amplitudes(plant: Plant, f_cc_total: float, delta_max: float, cfg: MapConfig, *,
                      lag_strokes: Sequence[float] | None = None) -> tuple[tuple[str, float, float], ...]:
    """``((label, amplitude_m, period_s), ...)``: stuck-joint, lag and large strokes.

    Parameters
    ----------
    plant : Plant
    f_cc_total : float
        Sum of the elements' Coulomb levels (N).
    delta_max : float
        Largest breakaway distance of the elements (m).
    cfg : MapConfig
    lag_strokes : sequence of float, optional
        Instead of ``cfg.lag_strokes``.
    """
    a_star = stuck_amplitude(plant, f_cc_total)
    big = max(plant.lag, delta_max)
    lags = cfg.lag_strokes if lag_strokes is None else tuple(lag_strokes)
    return (tuple((f"stuck x{s:g}", s * a_star, cfg.period) for s in cfg.stuck_scales)
            + tuple((f"{n:g} lag", n * plant.lag, cfg.period) for n in lags)
            + tuple((f"large {n:g}", n * big, cfg.large_period) for n in cfg.large_strokes))


def map_cases(plant: Plant, cfg: MapConfig) -> list[tuple[dict, dict[str, float]]]:
    """Every run of the map: ``[(meta, point), ...]``.

    ``meta`` has ``f_ratio``, ``delta_ratio``, ``f_cc`` (N), ``delta_comp`` (m), ``stroke``,
    ``amplitude`` (m), ``period`` (s); ``point`` the FMU parameters to set.
    """
    cases = []
    for rf in cfg.f_ratios:
        for rd in cfg.delta_ratios:
            f_cc, delta = rf * plant.f_cb2, rd * plant.lag
            for label, amp, period in stroke_amplitudes(plant, f_cc, delta, cfg):
                meta = {"f_ratio": rf, "delta_ratio": rd, "f_cc": f_cc, "delta_comp": delta,
                        "stroke": label, "amplitude": amp, "period": period}
                point = {**element_parameters(f_cc, delta), "operator.amplitude": amp,
                         "operator.period": period}
                cases.append((meta, point))
    return cases


# --------------------------------------------------------------------------- running
def run_metrics(run_dir: Path, summary: dict) -> dict[str, float]:
    """Per-run numbers for the map (the sweep's metric hook ``f(run_dir, summary)``).

    Returns
    -------
    dict
        ``e0`` (J), ``t_min`` (s), ``energy_end`` (J, ``E`` at the stop time) of the ``theorem1``
        entry, and ``lag_range`` (m): the measured peak-to-peak tendon stretch
        ``max(q1-q2) - min(q1-q2)`` when ``results.csv`` recorded ``joint.stretch``.
    """
    p = (summary.get("passivity") or {}).get(PASSIVITY) or {}
    out = {k: float(p[src]) for k, src in (("e0", "e0"), ("t_min", "t_min"), ("energy_end", "energy"))
           if p.get(src) is not None}
    results = Path(run_dir) / "results.csv"
    if results.is_file():
        with open(results) as f:
            header = f.readline().strip().split(",")
        if "joint.stretch" in header:
            s = np.loadtxt(results, delimiter=",", skiprows=1, ndmin=2,
                           usecols=[header.index("joint.stretch")])[:, 0]
            out["lag_range"] = float(s.max() - s.min())
    return out


def run_points(topology: str, points: Sequence[dict], *, stop: float, workers: int | None = None,
               out_dir: Path | None = None, progress: bool = False) -> list[dict]:
    """Co-simulate each point (a dict of FMU parameters) with :func:`cosim.engine.sweep.run_point`.

    Parameters
    ----------
    topology : str
        Shipped topology name or path.
    points : sequence of dict
        ``{"comp.var": value}`` per run.
    stop : float
        Stop time (s).
    workers : int or None
        Dask ``LocalCluster`` processes (None: CPU count); 0: serial in this process.
    out_dir : Path, optional
        Scratch folder of the runs (default: a temporary folder, removed).
    progress : bool
        tqdm bar over the points.

    Returns
    -------
    list of dict
        The sweep rows, in the order of ``points`` (``status``, ``passivity.theorem1.min_margin`` (J),
        ``passivity.theorem1.passed``, ``metric.*`` of :func:`run_metrics`, ...).
    """
    from cosim.engine.sweep import SweepSpec
    from cosim.engine.sweep import run_points as sweep_points
    points = [{k: float(v) for k, v in p.items()} for p in points]
    with tempfile.TemporaryDirectory(prefix="cosim_theorem1_") as tmp:
        spec = SweepSpec(topology=topology, grid=(), out_dir=Path(out_dir or tmp).resolve(),
                         stop=stop, metrics=METRICS, record=True,
                         workers=workers if len(points) > 1 else 0)
        return sweep_points(spec, points, progress=progress)


# --------------------------------------------------------------------------- the map
@dataclass(frozen=True)
class PointResult:
    """One map point: the worst stroke.

    Attributes
    ----------
    f_ratio, delta_ratio : float
        ``f_CC / f_cb2`` and ``Delta_comp / Delta_tendon`` (-).
    inside : bool
        In Theorem I's region (:func:`in_region`).
    min_margin : float
        Minimum over the strokes of ``min_t (E + e0)`` (J); NaN if no stroke ran.
    e0 : float
        ``2 f_cb2 Delta_comp`` (J), as the topology evaluated it.
    worst_stroke : str
        Label of the stroke giving ``min_margin``.
    t_min : float
        Time of that minimum (s).
    end_margin : float
        ``E + e0`` at the stop time of that stroke (J).
    lag_range : float
        Largest measured peak-to-peak stretch over the stuck-joint strokes (m; NaN if not recorded).
    gain_per_stroke : float
        Energy the network delivered per stroke in the worst run, ``-E(stop) / n_strokes`` (J;
        ``n_strokes = 2 stop / period``; > 0: active).
    predicted_gain_per_stroke : float
        :func:`quasi_static_gain` of that stroke (J).
    margins : dict
        ``min_t (E + e0)`` per stroke (J).
    failed : tuple of str
        Strokes whose run failed (their errors).
    verdict : str
        The point's verdict with its coupling error bound
        (:mod:`cosim.engine.observer.verdict`): ``active`` when a stroke's verdict is active,
        ``passive`` when every stroke's is, else ``inconclusive``.
    residual_bound : float
        Largest coupling error bound over the strokes (J; NaN when a stroke has none).
    margin_lower, margin_upper : float
        Minimum over the strokes of ``min_t (E + e0 - b)`` and ``min_t (E + e0 + b)`` (J): the
        point's minimum margin lies between them whichever energy account is right.
    """

    f_ratio: float
    delta_ratio: float
    inside: bool
    min_margin: float
    e0: float
    worst_stroke: str
    t_min: float
    end_margin: float
    lag_range: float
    gain_per_stroke: float = math.nan
    predicted_gain_per_stroke: float = math.nan
    margins: dict = field(default_factory=dict)
    failed: tuple[str, ...] = ()
    verdict: str = "inconclusive"
    residual_bound: float = math.nan
    margin_lower: float = math.nan
    margin_upper: float = math.nan

    @property
    def passive(self) -> bool:
        """``min_margin >= -1e-9 J`` (the passivity observer's round-off tolerance)."""
        return bool(self.min_margin >= -1e-9)


def _margin(row: dict, key: str = "min_margin") -> float:
    v = row.get(f"passivity.{PASSIVITY}.{key}")
    return float(v) if row.get("status") == "ok" and v is not None else math.nan


def _verdict(rows: Sequence[dict]) -> dict:
    """The point's verdict over its strokes' runs, with the bound (see :class:`PointResult`)."""
    verdicts = [r.get(f"passivity.{PASSIVITY}.verdict") if r.get("status") == "ok" else None
                for r in rows]
    verdict = ("active" if "active" in verdicts else
               "passive" if verdicts and all(v == "passive" for v in verdicts) else "inconclusive")
    bounds = [_margin(r, "residual_bound") for r in rows]
    return {"verdict": verdict,
            "residual_bound": max(bounds) if bounds and not any(map(math.isnan, bounds)) else math.nan,
            "margin_lower": min((_margin(r, "margin_lower") for r in rows), default=math.nan),
            "margin_upper": min((_margin(r, "margin_upper") for r in rows), default=math.nan)}


def aggregate(cases: Sequence[tuple[dict, dict]], rows: Sequence[dict], plant: Plant,
              stop: float) -> list[PointResult]:
    """Group the runs by map point; keep each point's worst stroke.

    Parameters
    ----------
    cases : sequence of (meta, point)
        :func:`map_cases`.
    rows : sequence of dict
        :func:`run_points`' rows, in the order of ``cases``.
    plant : Plant
    stop : float
        Simulated time of every run (s).
    """
    groups: dict[tuple[float, float], list[tuple[dict, dict]]] = {}
    for (meta, _), row in zip(cases, rows):
        groups.setdefault((meta["f_ratio"], meta["delta_ratio"]), []).append((meta, row))
    return [_point(rf, rd, runs, plant, stop) for (rf, rd), runs in groups.items()]


def _point(rf: float, rd: float, runs: list[tuple[dict, dict]], plant: Plant, stop: float) -> PointResult:
    margins = {m["stroke"]: _margin(r) for m, r in runs}
    failed = tuple(f"{m['stroke']}: {r.get('error')}" for m, r in runs if r.get("status") != "ok")
    ok = [(m, r) for m, r in runs if not math.isnan(_margin(r))]
    lags = [r.get("metric.lag_range") for m, r in ok if m["stroke"].startswith("stuck")]
    lag = max((v for v in lags if v is not None), default=math.nan)
    if not ok:
        return PointResult(rf, rd, in_region(rf, rd), math.nan, math.nan, "", math.nan, math.nan, lag,
                           margins=margins, failed=failed, **_verdict([r for _, r in runs]))
    m, r = min(ok, key=lambda mr: _margin(mr[1]))
    e0 = float(r.get("metric.e0", math.nan))
    energy_end = float(r.get("metric.energy_end", math.nan))
    n_strokes = 2.0 * stop / m["period"]
    return PointResult(rf, rd, in_region(rf, rd), _margin(r), e0, m["stroke"],
                       float(r.get("metric.t_min", math.nan)), e0 + energy_end, lag,
                       -energy_end / n_strokes,
                       quasi_static_gain(plant, m["f_cc"], m["delta_comp"], m["amplitude"]),
                       margins, failed, **_verdict([r for _, r in runs]))


def _on_boundary(p: PointResult, rtol: float = 1e-9) -> bool:
    return p.inside and (abs(p.f_ratio - 1.0) <= rtol or abs(p.delta_ratio - 1.0) <= rtol)


def _brief(p: PointResult) -> dict:
    return {"f_ratio": p.f_ratio, "delta_ratio": p.delta_ratio, "min_margin": p.min_margin, "e0": p.e0,
            "margin_over_e0": p.min_margin / p.e0 if p.e0 else math.nan, "t_min": p.t_min,
            "end_margin": p.end_margin, "stroke": p.worst_stroke, "gain_per_stroke": p.gain_per_stroke,
            "predicted_gain_per_stroke": p.predicted_gain_per_stroke,
            "verdict": p.verdict, "residual_bound": p.residual_bound,
            "margin_lower": p.margin_lower, "margin_upper": p.margin_upper,
            "strokes_to_zero": (p.end_margin / p.gain_per_stroke if p.passive and p.gain_per_stroke > 0
                                else None)}


def judge_map(points: Sequence[PointResult], plant: Plant) -> dict:
    """The verdict and the numbers of the map (JSON-able; energies in J, lengths in m).

    ``agrees``: no run failed, every inside point passive, and active points exist outside on the
    ``f_CC`` side (``f_CC > f_cb2`` with ``Delta_comp >= Delta_tendon``) and on the ``Delta`` side
    (``Delta_comp < Delta_tendon`` with ``f_CC <= f_cb2``). ``passive`` / ``active`` here is the
    margin's sign; ``n_decided`` counts the points whose verdict the coupling error bound decides
    at the map's step (``n_inside_proven`` inside proven passive, ``n_outside_proven_active``
    outside proven active), ``undecided`` lists the others with their numbers.
    """
    inside = [p for p in points if p.inside]
    f_side = [p for p in points if p.f_ratio > 1 + 1e-9 and p.delta_ratio >= 1 - 1e-9]
    d_side = [p for p in points if p.delta_ratio < 1 - 1e-9 and p.f_ratio <= 1 + 1e-9]
    corner = [p for p in points if p.f_ratio > 1 + 1e-9 and p.delta_ratio < 1 - 1e-9]
    failed = [f"({p.f_ratio:g}, {p.delta_ratio:g}) {f}" for p in points for f in p.failed]
    boundary = [p for p in points if _on_boundary(p)]
    active = lambda ps: [p for p in ps if not p.passive]  # noqa: E731
    inside_ok = bool(inside) and all(p.passive for p in inside)
    agrees = inside_ok and not failed and bool(active(f_side)) and bool(active(d_side))
    return {
        "agrees": agrees,
        "n_points": len(points), "n_inside": len(inside), "n_inside_passive": len(inside) - len(active(inside)),
        "inside_min_margin": min((p.min_margin for p in inside), default=math.nan),
        "inside_min_margin_over_e0": min((p.min_margin / p.e0 for p in inside), default=math.nan),
        "n_fcc_side": len(f_side), "n_active_fcc_side": len(active(f_side)),
        "n_delta_side": len(d_side), "n_active_delta_side": len(active(d_side)),
        "n_both_sides": len(corner), "n_active_both_sides": len(active(corner)),
        "passive_outside": [_brief(p) for p in f_side + d_side + corner if p.passive],
        "outside": [_brief(p) for p in f_side + d_side + corner],
        "failed_runs": failed,
        "boundary": {
            "n_points": len(boundary),
            "min_margin": min((p.min_margin for p in boundary), default=math.nan),
            "margin_over_e0_range": [min((p.min_margin / p.e0 for p in boundary), default=math.nan),
                                     max((p.min_margin / p.e0 for p in boundary), default=math.nan)],
            "points": [_brief(p) for p in boundary],
        },
        "n_decided": sum(p.verdict != "inconclusive" for p in points),
        "n_inside_proven": sum(p.verdict == "passive" for p in inside),
        "n_outside_proven_active": sum(p.verdict == "active" for p in f_side + d_side + corner),
        "max_residual_bound": max((p.residual_bound for p in points), default=math.nan),
        "undecided": [_brief(p) for p in points if p.verdict == "inconclusive"],
        "inside_max_measured_lag": max((p.lag_range for p in inside if not math.isnan(p.lag_range)),
                                       default=math.nan),
        "delta_tendon": plant.lag, "f_cb2": plant.f_cb2,
    }


# --------------------------------------------------------------------------- section III.D
@dataclass(frozen=True)
class MultiCase:
    """A two-element compensator (eq. 26) on the joint with actuator friction (``theorem1_map_multi``).

    Element 1 is paired with the actuator friction ``f_c1`` (lag 0 behind ``q1``), element 2 with the
    joint friction ``f_cb2`` (lag ``Delta_tendon``). Forces in N, distances in m. ``expect_active``:
    True for a case built to be active (one condition broken, the others at their limits), False for
    one the conditions must keep passive, None for no expectation (reported only).
    """

    label: str
    f_cc1: float
    delta1: float
    f_cc2: float
    delta2: float
    note: str = ""
    expect_active: bool | None = None

    def parameters(self) -> dict[str, float]:
        """FMU parameters of both elements."""
        return {**element_parameters(self.f_cc1, self.delta1, 1), **element_parameters(self.f_cc2, self.delta2, 2)}


#: Section III.D cases: eq. 28, the pairs' boundaries, and one condition broken at a time; plus one
#: case whose pairwise conditions fail though the summed friction budget holds (the conditions are
#: sufficient only). Lengths are given for the default joint (Delta_tendon = 0.09 mm).
MULTI_CASES: tuple[MultiCase, ...] = (
    MultiCase("eq. 28", 0.5, 1e-4, 0.4, 8e-4, "the paper's fit", False),
    MultiCase("pairs at their limits", 0.55, 2e-5, 0.45, 9e-5, "f_CCi = f_surface, Delta_2 = Delta_tendon", False),
    MultiCase("Delta_2 < lag", 0.55, 2e-5, 0.45, 4.5e-5, "element 2: condition 2 fails", True),
    MultiCase("f_CC2 > f_cb2", 0.55, 2e-5, 0.5625, 8e-4, "element 2: condition 1 fails", True),
    MultiCase("f_CC1 > f_c1", 0.6875, 1e-4, 0.45, 8e-4, "element 1: condition 1 fails", True),
    MultiCase("budget only", 0.3, 1e-4, 0.6, 8e-4, "element 2 fails; sum f_CC 0.9 <= f_c1 + f_cb2"),
)


def multi_conditions(case: MultiCase, plant: Plant) -> list[str]:
    """The section III.D conditions that ``case`` violates (empty: predicted passive).

    Per pair (:func:`teleop_models.passivity.check_multiple_elements`): ``f_CCi <=`` the paired
    surface's Coulomb level, and ``Delta_i >=`` that surface's peak-to-peak lag behind ``q1``
    (0 for the actuator, ``Delta_tendon`` for the joint).
    """
    pairs = (ElementPairing(case.f_cc1, case.delta1, plant.f_c1, 0.0, "1", "f_c1", "lag of f_c1"),
             ElementPairing(case.f_cc2, case.delta2, plant.f_cb2, plant.lag, "2", "f_cb2", "Delta_tendon"))
    return [c.message for c in check_multiple_elements(pairs).failures]


def check_multi(cfg: MapConfig, cases: Sequence[MultiCase] = MULTI_CASES, *,
                topology: str = TOPOLOGY_MULTI) -> dict:
    """Co-simulate the section III.D cases with the map's strokes; compare with the conditions.

    Returns
    -------
    dict
        ``rows``: per case its parameters, ``violations``, ``predicted_passive``, ``min_margin`` (J,
        the worst stroke), ``e0`` (J), ``passive``, ``worst_stroke``, ``verdict``,
        ``residual_bound``, ``margin_lower``, ``margin_upper`` (as :class:`PointResult`); ``agrees``: no run failed, every
        predicted-passive case passive and every case with ``expect_active`` active.
    """
    plant = plant_of(load_topology(topology))
    cfg = replace(cfg, stuck_scales=())   # the stuck-joint amplitude assumes f_c1 = 0
    runs, points = [], []
    for case in cases:
        strokes = stroke_amplitudes(plant, case.f_cc1 + case.f_cc2, max(case.delta1, case.delta2), cfg,
                                    lag_strokes=cfg.multi_lag_strokes)
        for label, amp, period in strokes:
            runs.append((case, label))
            points.append({**case.parameters(), "operator.amplitude": amp, "operator.period": period})
    rows = run_points(topology, points, stop=cfg.stop, workers=cfg.workers)
    out = []
    for case in cases:
        mine = [(label, r) for (c, label), r in zip(runs, rows) if c is case]
        margins = {label: _margin(r) for label, r in mine}
        worst_label, worst = min(mine, key=lambda lr: _margin(lr[1]) if not math.isnan(_margin(lr[1]))
                                 else math.inf)
        violations = multi_conditions(case, plant)
        margin = _margin(worst)
        out.append({"label": case.label, "note": case.note, "f_cc1": case.f_cc1, "delta1": case.delta1,
                    "f_cc2": case.f_cc2, "delta2": case.delta2, "violations": violations,
                    "predicted_passive": not violations, "expect_active": case.expect_active,
                    "min_margin": margin,
                    "e0": worst.get("metric.e0"), "passive": bool(margin >= -1e-9),
                    "worst_stroke": worst_label, "margins": margins,
                    **_verdict([r for _, r in mine]),
                    "failed": [r.get("error") for _, r in mine if r.get("status") != "ok"]})
    agrees = all(not r["failed"] and (r["passive"] or not r["predicted_passive"])
                 and (r["expect_active"] is not True or not r["passive"]) for r in out)
    return {"agrees": agrees, "rows": out, "f_c1": plant.f_c1, "f_cb2": plant.f_cb2, "delta_tendon": plant.lag}


# --------------------------------------------------------------------------- figure
def _edges(values: Sequence[float]) -> np.ndarray:
    v = np.asarray(values, dtype=float)
    if v.size == 1:
        return np.array([v[0] - 0.5, v[0] + 0.5])
    mid = 0.5 * (v[1:] + v[:-1])
    return np.concatenate(([v[0] - (mid[0] - v[0])], mid, [v[-1] + (v[-1] - mid[-1])]))


def _label(x: float) -> str:
    return f"{x:.2f}" if abs(x) < 10 else f"{x:.0f}"


def plot_map(points: Sequence[PointResult], cfg: MapConfig, path: Path, title: str | None = None) -> Path:
    """Heat map of ``min_t (E + e0)`` (mJ) over ``(Delta_comp/Delta_tendon, f_CC/f_cb2)``.

    Cells are annotated with ``min (E + e0) / e0``; active points are crossed; Theorem I's region
    (``f_CC <= f_cb2``, ``Delta_comp >= Delta_tendon``) is outlined.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import SymLogNorm
    from matplotlib.patches import Rectangle

    fr, dr = list(cfg.f_ratios), list(cfg.delta_ratios)
    z = np.full((len(fr), len(dr)), np.nan)
    for p in points:
        z[fr.index(p.f_ratio), dr.index(p.delta_ratio)] = p.min_margin * 1e3
    finite = np.abs(z[np.isfinite(z)])
    vmax = float(finite.max()) if finite.size else 1.0
    fig, ax = plt.subplots(figsize=(8.0, 6.6), layout="constrained")
    mesh = ax.pcolormesh(_edges(dr), _edges(fr), z, cmap="RdBu",
                         norm=SymLogNorm(linthresh=0.01, vmin=-vmax, vmax=vmax, base=10), shading="flat")
    fig.colorbar(mesh, ax=ax, label="min over t of (E + e0)  [mJ]")
    ex, ey = _edges(dr), _edges(fr)
    for p in points:
        i, j = fr.index(p.f_ratio), dr.index(p.delta_ratio)
        if not p.passive:   # a small cross in the cell's upper right corner
            ax.plot(ex[j] + 0.85 * (ex[j + 1] - ex[j]), ey[i] + 0.8 * (ey[i + 1] - ey[i]), marker="x",
                    color="k", ms=5, mew=1.0)
        ax.text(p.delta_ratio, p.f_ratio, _label(p.min_margin / p.e0) if p.e0 else "?", ha="center",
                va="center", fontsize=7, zorder=5,
                bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.6})
    inside = [(fr.index(p.f_ratio), dr.index(p.delta_ratio)) for p in points if p.inside]
    if inside:   # the cells of the points inside the region
        i1, j0 = max(i for i, _ in inside), min(j for _, j in inside)
        x0, y1 = ex[j0], ey[i1 + 1]
        ax.add_patch(Rectangle((x0, ey[0]), ex[-1] - x0, y1 - ey[0], fill=False, ec="forestgreen",
                               lw=2.0, ls="--", label="cells of the points inside the region"))
    ax.plot([1.0, 1.0, ex[-1]], [ey[0], 1.0, 1.0], color="k", lw=2.0,
            label="Theorem I boundary: f_CC = f_cb2, Delta_comp = Delta_tendon (region: below right)")
    ax.plot([], [], ls="", marker="x", color="k", ms=5, label="active (min(E + e0) < 0)")
    ax.set_xlabel("Delta_comp / Delta_tendon   (Delta_tendon = 2 f_cb2 / k_t, peak-to-peak)")
    ax.set_ylabel("f_CC / f_cb2")
    ax.set_xticks(dr, [f"{v:g}" for v in dr])
    ax.set_yticks(fr, [f"{v:g}" for v in fr])
    ax.set_title(title or "Theorem I map: co-simulated min over t of (E + e0)\n"
                 "(colour: mJ; cell text: min(E + e0) / e0; e0 = 2 f_cb2 Delta_comp)", fontsize=10)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.11), fontsize=8, frameon=False, ncol=1)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# --------------------------------------------------------------------------- entry point
def run_map(cfg: MapConfig, *, topology: str = TOPOLOGY, progress: bool = False) -> tuple[list[PointResult], Plant]:
    """Co-simulate every point and stroke of ``cfg``; the points with their worst stroke, and the plant."""
    plant = plant_of(load_topology(topology))
    if plant.f_c1 != 0.0:
        raise ValueError(f"{topology}: joint.f_c1 = {plant.f_c1} N; Theorem I's map needs f_fric1 = 0 (eq. 7)")
    cases = map_cases(plant, cfg)
    rows = run_points(topology, [p for _, p in cases], stop=cfg.stop, workers=cfg.workers, progress=progress)
    return aggregate(cases, rows, plant, cfg.stop), plant


def reproduce(out_dir: Path, quick: bool = False, config: MapConfig | None = None,
              progress: bool = False) -> dict:
    """Run the Theorem I map and the section III.D check; write ``out_dir/theorem1_map.png``.

    Parameters
    ----------
    out_dir : Path
        Folder of the figure (created).
    quick : bool
        :data:`QUICK_MAP` (3 x 3, serial) instead of the full :class:`MapConfig` (9 x 9, 3 strokes).
    config : MapConfig, optional
        Overrides both.
    progress : bool
        Progress bars.

    Returns
    -------
    dict
        JSON-able: :func:`judge_map`'s keys (``agrees`` also requires the III.D check to agree),
        ``map_agrees``, ``multi`` (:func:`check_multi`), ``points`` (every map point), ``config``,
        ``figure``, ``quick``, ``claims``.
    """
    cfg = config or (QUICK_MAP if quick else MapConfig())
    out_dir = Path(out_dir)
    points, plant = run_map(cfg, progress=progress)
    figure = plot_map(points, cfg, out_dir / "theorem1_map.png")
    result = judge_map(points, plant)
    multi = check_multi(cfg)
    result.update(map_agrees=result["agrees"], multi=multi, agrees=result["agrees"] and multi["agrees"],
                  points=[{**asdict(p), "passive": p.passive} for p in points], config=asdict(cfg),
                  figure=str(figure), quick=quick)
    bnd = result["boundary"]["margin_over_e0_range"]
    result["claims"] = [
        {"claim": "Theorem I map: inside passive, active outside on both sides; margin on the boundary",
         "paper": "Theorem I: f_CC <= f_cb2 and Delta_tendon <= Delta_comp (peak-to-peak lag)",
         "measured": (f"inside {result['n_inside_passive']}/{result['n_inside']} passive (min "
                      f"{result['inside_min_margin_over_e0']:.2f} e0); active: f_CC side "
                      f"{result['n_active_fcc_side']}/{result['n_fcc_side']}, Delta side "
                      f"{result['n_active_delta_side']}/{result['n_delta_side']}; boundary min(E+e0) "
                      f"{bnd[0]:.2f}-{bnd[1]:.2f} e0; verdict decided by the coupling error bound "
                      f"at the map's step: {result['n_decided']}/{result['n_points']} points "
                      f"(inside proven passive {result['n_inside_proven']}/{result['n_inside']})"),
         "criterion": "every inside point passive, >= 1 active point on each side",
         "passed": bool(result["map_agrees"])},
        {"claim": "section III.D: per-pair conditions predict the co-simulated passivity",
         "paper": "each f_CCi <= its surface's level; each Delta_i >= that surface's lag",
         "measured": "; ".join(f"{r['label']}: {'passive' if r['passive'] else 'active'}"
                               f" ({r['min_margin'] * 1e6:.3g} uJ)" for r in multi["rows"]),
         "criterion": "predicted-passive cases passive, single-violation cases active",
         "passed": bool(multi["agrees"])}]
    return result
