"""Fig. 9 of Mahvash & Okamura (2007): force-displacement while probing foam, with and without compensation.

Section IV.C of the paper probes a piece of foam through the teleoperator twice, without friction
compensation and with the compensator of eq. 28 under the controller gain of eq. 27, and plots
three force-displacement curves: the foam's own response, the operator's without compensation and
the operator's with compensation. The paper's claims reproduced here:

* with compensation the operator's curve is close to the foam's (transparency): we measure the
  mean and max transparency error ``|f_u - f_e|`` in contact for both runs;
* after a reversal of the motion "the sliders of the friction compensator stop for a range of
  displacements of the operator", and "considering friction compensator parameters (28) and the
  controller gain (27), the displacement distance for which the friction compensator did not
  provide full compensation is 0.8 mm": we measure that distance after each reversal and derive
  its analytic estimate (:func:`analytic_zone`).

Both runs are co-simulations of the shipped topologies ``teleop_foam`` and ``teleop_foam_nocomp``
through :func:`cosim.engine.structure.topology.load_topology` and :func:`cosim.engine.execution.simulate`; every number is
read from the recorded signals (``outputs`` of the topologies) and the FMUs' parameters.

Sign conventions (README): positive displacement points from the operator toward the foam.
``operator.f_u`` is the force the hand applies to the master, positive in +x, i.e. into the foam;
``foam.f_e >= 0`` is the force the foam resists penetration with, i.e. the force the probe presses
into the foam with. Both are therefore plotted as they are: positive into the foam, as in the paper.
Displacements are measured from the foam surface ``foam.x_wall``: the foam's curve against the
joint's penetration (``foam.x - x_wall``), the operator's against the master displacement
(``master.x - x_wall``; the controller tracks positions one to one).
"""

from __future__ import annotations

import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Mapping

import numpy as np
from teleop_models.compensator import LinearCompensatorParams
from teleop_models.scenario import ScenarioConfig

from cosim.engine.execution import RunOptions, simulate
from cosim.engine.view.plots import read_csv
from cosim.engine.structure.system import System, VarRef
from cosim.engine.structure.topology import load_topology, model_description

__all__ = ["Fig9Config", "ProbeRun", "IncompleteZone", "run_probe", "contact_mask", "force_error",
           "read_probe", "turning_points", "incomplete_zones", "saturation", "analytic_zone", "plot_fig9", "reproduce"]

#: The variables Fig. 9 reads; the shipped topologies record all of them.
REQUIRED = ("master.x", "operator.f_u", "foam.f_e", "joint.q1", "joint.q2", "compensator.f_comp")


@dataclass(frozen=True)
class Fig9Config:
    """What Fig. 9 runs and how it judges the signals.

    Parameters
    ----------
    with_compensation, without_compensation : str
        Topologies (shipped names or paths) of the second and first test of section IV.C.
    contact_depth : float
        Samples count as in contact when ``foam.f_e > 0`` and the penetration exceeds this (m);
        the definition of ``teleop_models.scenario.ScenarioResult.force_error_in_contact``.
    zone_tolerance : float
        Compensation counts as complete again after a reversal once ``compensator.f_comp`` is within
        this fraction of its full swing ``2 sum f_CCi`` of the opposite saturation (-).
    reversal_hysteresis : float
        A turning point of ``master.x`` counts as a reversal once the master has travelled this far
        back from it (m); filters sample-level jitter, far below the zone's size.
    quick_stop : float
        Stop time of ``quick`` runs (s): the probe's push-in, its one reversal at half the 4 s period,
        the incomplete zone (about 0.2 s) and the start of the retraction.
    dpi : int
        Resolution of ``fig9.png``.
    """

    with_compensation: str = "teleop_foam"
    without_compensation: str = "teleop_foam_nocomp"
    contact_depth: float = ScenarioConfig.contact_depth
    zone_tolerance: float = 0.01
    reversal_hysteresis: float = 5e-5
    quick_stop: float = 2.6
    dpi: int = 130


@dataclass(frozen=True)
class ProbeRun:
    """The recorded signals of one probing run (SI units) and the parameters Fig. 9 needs.

    ``signals`` maps ``"time"`` and every recorded ``"comp.var"`` to arrays; ``penetration`` is the
    joint's depth in the foam ``foam.x - x_wall`` (m) and ``master_depth`` the master's
    ``master.x - x_wall`` (m).
    """

    name: str
    signals: Mapping[str, np.ndarray]
    parameters: Mapping[str, float]
    penetration: np.ndarray
    master_depth: np.ndarray

    def __getitem__(self, name: str) -> np.ndarray:
        return self.signals[name]


@dataclass(frozen=True)
class IncompleteZone:
    """The master travel after one reversal over which compensation is incomplete.

    Attributes
    ----------
    t_reversal : float
        Time of the master's turning point (s).
    x_reversal : float
        Master displacement from the foam surface at the turning point (m).
    direction : int
        Direction of the motion after the reversal (+1 into the foam, -1 out of it).
    t_complete : float or None
        Time at which ``f_comp`` is back within the tolerance of its opposite saturation (s);
        None when the run ends first.
    master_travel : float or None
        Master displacement from the turning point to ``t_complete`` (m): the paper's
        "displacement distance for which the friction compensator did not provide full compensation".
    actuator_travel : float or None
        Actuator (``joint.q1``) displacement from its own turning point (it stops a little after
        the master) to ``t_complete`` (m); the compensator's breakaway distances are travelled in
        this coordinate, so it is the largest ``delta_ci`` short of the tolerance.
    foam_force_drop : float or None
        ``foam.f_e`` at the reversal minus at ``t_complete`` (N): the foam's unloading over the
        zone, which the controller's tracking error takes over (see :func:`analytic_zone`).
    """

    t_reversal: float
    x_reversal: float
    direction: int
    t_complete: float | None
    master_travel: float | None
    actuator_travel: float | None
    foam_force_drop: float | None


# --------------------------------------------------------------------------- running
def _parameter(system: System, ref: str) -> float:
    """A Real parameter's value: the topology's start value, else the FMU's declared start."""
    comp, var = VarRef.parse(ref).component, VarRef.parse(ref).variable
    component = system.components[comp]
    if var in component.parameters:
        return float(component.parameters[var])
    for v in model_description(component.fmu).modelVariables:
        if v.name == var:
            return float(v.start)
    raise KeyError(f"{system.name}: component {comp!r} has no variable {var!r}")


def _fmu_parameters(system: System) -> dict[str, float]:
    refs = ["foam.x_wall", "controller.K", "joint.f_c1", "joint.f_c2", "joint.k_t"]
    refs += [f"compensator.{p}{i}" for i in range(1, 5) for p in ("k_c", "delta_c")]
    return {ref: _parameter(system, ref) for ref in refs}


def _feed(system: System, target: str) -> tuple[str, float, float]:
    """(source, gain, offset) of the single-source connection feeding ``target``."""
    ref = VarRef.parse(target)
    for conn in system.connections:
        if conn.target == ref and len(conn.sources) == 1:
            return str(conn.sources[0]), conn.gain, conn.offset
    raise KeyError(f"{system.name}: no single-source connection feeds {target}")


def read_probe(system: System, results_csv: Path) -> ProbeRun:
    """Read a probing run's ``results.csv`` (written by :func:`cosim.engine.execution.simulate` for ``system``).

    Raises
    ------
    KeyError
        The run does not record a variable of :data:`REQUIRED` (names them and the fix).
    """
    header, data = read_csv(results_csv)
    signals = {h: data[:, k] for k, h in enumerate(header)}
    missing = [v for v in REQUIRED if v not in signals]
    if missing:
        raise KeyError(f"{system.name} does not record {', '.join(missing)}: add them to "
                       f"$.outputs.variables of {system.source}")
    params = _fmu_parameters(system)
    source, gain, offset = _feed(system, "foam.x")
    wall = params["foam.x_wall"]
    return ProbeRun(system.name, signals, params, gain * signals[source] + offset - wall,
                    signals["master.x"] - wall)


def run_probe(topology: str, runs_dir: Path, stop: float | None = None) -> ProbeRun:
    """Co-simulate one probing topology and read back what Fig. 9 needs.

    Parameters
    ----------
    topology : str
        Shipped topology name or path; it must record :data:`REQUIRED`.
    runs_dir : Path
        Folder for the run's ``results.csv`` (a subfolder named after the topology).
    stop : float, optional
        Override of ``experiment.stop`` (s).

    Raises
    ------
    RuntimeError
        The co-simulation failed (names the component, FMI function and time).
    KeyError
        The topology does not record a required variable.
    """
    system = load_topology(topology, stop=stop)
    out = Path(runs_dir) / system.name
    result = simulate(system, RunOptions(out_dir=out))
    if not result.ok:
        raise RuntimeError(f"co-simulation of {system.name} failed: {result.error}")
    return read_probe(system, out / "results.csv")


# --------------------------------------------------------------------------- transparency
def contact_mask(run: ProbeRun, depth: float) -> np.ndarray:
    """Samples in contact: ``foam.f_e > 0`` and penetration above ``depth`` (m)."""
    return (run["foam.f_e"] > 0.0) & (run.penetration > depth)


def force_error(run: ProbeRun, depth: float) -> dict[str, float]:
    """Transparency error in contact (Fig. 9): mean and max of ``|f_u - f_e|`` (N).

    Returns
    -------
    dict
        ``mean_N``, ``max_N``, ``samples`` (number of samples in contact), ``peak_foam_force_N``.
    """
    mask = contact_mask(run, depth)
    if not mask.any():
        raise ValueError(f"{run.name}: no sample is more than {depth * 1e3:g} mm inside the foam")
    err = np.abs(run["operator.f_u"][mask] - run["foam.f_e"][mask])
    return {"mean_N": float(err.mean()), "max_N": float(err.max()), "samples": int(mask.sum()),
            "peak_foam_force_N": float(run["foam.f_e"].max())}


# --------------------------------------------------------------------------- incomplete zone
def turning_points(x: np.ndarray, hysteresis: float) -> list[tuple[int, int]]:
    """The reversals of ``x``: extremes that ``x`` then leaves by more than ``hysteresis``.

    Returns
    -------
    list of (int, int)
        ``(index of the extreme, direction after it)``, the direction +1 or -1. The first motion
        away from the initial value is not a reversal (the run starts at rest).
    """
    points: list[tuple[int, int]] = []
    direction = 0
    extreme = 0
    for i in range(1, len(x)):
        if direction == 0:
            if abs(x[i] - x[0]) > hysteresis:
                direction, extreme = int(np.sign(x[i] - x[0])), i
            continue
        if direction * (x[i] - x[extreme]) > 0:
            extreme = i
        elif direction * (x[extreme] - x[i]) > hysteresis:
            points.append((extreme, -direction))
            direction, extreme = -direction, i
    return points


def _crossing(f: np.ndarray, start: int, level: float, direction: int) -> float | None:
    """Fractional index after ``start`` where ``direction * f`` first reaches ``direction * level``."""
    beyond = np.nonzero(direction * (f[start:] - level) >= 0.0)[0]
    if beyond.size == 0:
        return None
    j = start + int(beyond[0])
    if j == start:
        return float(j)
    f0, f1 = f[j - 1], f[j]
    return j - 1 + float((level - f0) / (f1 - f0))


def _at(x: np.ndarray, index: float) -> float:
    return float(np.interp(index, np.arange(len(x)), x))


def saturation(parameters: Mapping[str, float]) -> float:
    """The compensator's full force ``sum f_CCi = sum k_ci delta_ci / 2`` (N), eq. 26."""
    return LinearCompensatorParams.from_elements(parameters, "compensator.").to_params().f_cc_total


def incomplete_zones(run: ProbeRun, tolerance: float, hysteresis: float) -> list[IncompleteZone]:
    """The incomplete-compensation zone after each reversal of the master.

    Before a reversal every slider of the compensator slides with the actuator and ``f_comp`` sits
    at its saturation ``+-F`` (``F = sum f_CCi``, :func:`saturation`) along the motion. After the
    reversal the sliders stop; ``f_comp`` swings towards ``-+F`` as the actuator travels back, and
    compensation is full again once every slider slides, i.e. ``f_comp = -+F``. The zone ends when
    ``f_comp`` is within ``tolerance * 2 F`` of the opposite saturation (linear interpolation between
    samples); its length is the master's travel from the turning point.

    Returns
    -------
    list of IncompleteZone
        One per reversal; empty when the compensator is off (``F = 0``).
    """
    f_sat = saturation(run.parameters)
    if f_sat <= 0.0:
        return []
    t, x, q1, fc = run["time"], run.master_depth, run["joint.q1"], run["compensator.f_comp"]
    fe = run["foam.f_e"]
    zones = []
    for i, direction in turning_points(x, hysteresis):
        level = direction * f_sat * (1.0 - 2.0 * tolerance)
        end = _crossing(fc, i, level, direction)
        if end is None:
            zones.append(IncompleteZone(float(t[i]), float(x[i]), direction, None, None, None, None))
            continue
        q1_turn = float(np.max(-direction * q1[i:int(np.ceil(end)) + 1]) * -direction)
        zones.append(IncompleteZone(
            float(t[i]), float(x[i]), direction, _at(t, end), float(abs(_at(x, end) - x[i])),
            float(abs(_at(q1, end) - q1_turn)), float(fe[i] - _at(fe, end))))
    return zones


def analytic_zone(parameters: Mapping[str, float]) -> dict[str, float]:
    """The paper's estimate of the incomplete zone and ours, from eq. 27 and 28 (m).

    After a reversal, quasi-statically (inertia, damping and the master's own friction neglected):

    1. the actuator sticks until the controller force ``f_s = K (x_m - q1)`` (eq. 2) has fallen by
       ``2 f_c1`` (its Coulomb friction turns round), while the stopped sliders hold ``f_comp``;
    2. the actuator then travels back the largest breakaway distance ``Delta_comp,max`` (eq. 28:
       ``delta_c2`` = 0.8 mm) until every slider slides again; meanwhile ``f_comp`` falls by
       ``2 F = 2 sum f_CCi``, which ``f_s`` must take over, and the tendon unloads by the joint's
       ``2 f_c2`` before the joint turns round.

    The master travels the actuator's distance plus the change of the tracking error
    ``x_m - q1 = f_s / K``:

        d = Delta_comp,max + 2 (f_c1 + f_c2 - F) / K   (+ the foam's unloading over the zone / K).

    With eq. 28 (F = 0.9 N) against f_c1 + f_c2 = 1.0 N and K = 10000 N/m this is
    0.8 mm + 0.02 mm: the friction the compensator cancels and the force it hands back nearly
    cancel, so the paper's 0.8 mm is the compensator's largest breakaway distance.

    Returns
    -------
    dict
        ``paper_m`` (the largest ``delta_ci``), ``controller_term_m`` (``2 (f_c1 + f_c2 - F) / K``),
        ``estimate_m`` (their sum), ``stick_m`` (``2 f_c1 / K``, the master travel before the
        actuator moves at all).
    """
    K = parameters["controller.K"]
    delta_max = max(parameters[f"compensator.delta_c{i}"] for i in range(1, 5)
                    if parameters[f"compensator.k_c{i}"] > 0.0)
    friction = parameters["joint.f_c1"] + parameters["joint.f_c2"]
    controller = 2.0 * (friction - saturation(parameters)) / K
    return {"paper_m": delta_max, "controller_term_m": controller, "estimate_m": delta_max + controller,
            "stick_m": 2.0 * parameters["joint.f_c1"] / K}


# --------------------------------------------------------------------------- figure
def _zone_panel(ax, run: ProbeRun, zone: IncompleteZone, width: float) -> None:
    """Panel (b): the compensated run around one reversal, the incomplete zone shaded."""
    dt = run["time"] - zone.t_reversal
    window = (np.abs(run.master_depth - zone.x_reversal) < width) & (dt > -0.2) & (dt < 0.5)
    ax.plot(run.master_depth[window] * 1e3, run["operator.f_u"][window], color="C2",
            label="operator f_u (with compensation)")
    ax.plot(run.penetration[window] * 1e3, run["foam.f_e"][window], color="k", lw=1.0,
            label="foam f_e (same run)")
    ax2 = ax.twinx()
    ax2.plot(run.master_depth[window] * 1e3, run["compensator.f_comp"][window], color="C3", ls="--",
             label="compensator f_comp")
    ax2.set_ylabel("compensator force f_comp (N)", color="C3")
    if zone.master_travel is not None:
        end = zone.x_reversal + zone.direction * zone.master_travel
        ax.axvspan(min(zone.x_reversal, end) * 1e3, max(zone.x_reversal, end) * 1e3, color="C1",
                   alpha=0.2, label=f"incomplete zone {zone.master_travel * 1e3:.2f} mm")
    ax.set_xlabel("displacement from the foam surface (mm)")
    ax.set_ylabel("force into the foam (N)")
    ax.set_title(f"(b) reversal at t = {zone.t_reversal:.2f} s", loc="left", fontsize="medium")
    lines = ax.get_legend_handles_labels()
    lines2 = ax2.get_legend_handles_labels()
    ax.legend(lines[0] + lines2[0], lines[1] + lines2[1], loc="lower left", fontsize="small")
    ax.grid(True, alpha=0.3)


def plot_fig9(without: ProbeRun, with_comp: ProbeRun, zones: list[IncompleteZone],
              png: Path, dpi: int = 130) -> Path:
    """Draw Fig. 9: (a) the three force-displacement curves, (b) a reversal's incomplete zone.

    Forces are positive into the foam (N), displacements measured from the foam surface (mm).
    The foam's curve is taken from the uncompensated run, the paper's first test.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(12, 4.8), layout="constrained")
    FigureCanvasAgg(fig)
    ax, axz = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1.4, 1.0]})
    near = without.master_depth > -1e-3
    ax.plot(without.penetration[without.penetration > -1e-3] * 1e3,
            without["foam.f_e"][without.penetration > -1e-3], color="k", label="(1) foam f_e")
    ax.plot(without.master_depth[near] * 1e3, without["operator.f_u"][near], color="C0",
            label="(2) operator f_u, no compensation")
    near_c = with_comp.master_depth > -1e-3
    ax.plot(with_comp.master_depth[near_c] * 1e3, with_comp["operator.f_u"][near_c], color="C2",
            label="(3) operator f_u, compensation eq. 28")
    for zone in zones:
        ax.axvline(zone.x_reversal * 1e3, color="C1", lw=0.8, ls=":")
    ax.set_xlabel("displacement from the foam surface (mm)")
    ax.set_ylabel("force into the foam (N)")
    ax.set_title("(a) probing foam: Fig. 9 of Mahvash & Okamura 2007", loc="left", fontsize="medium")
    ax.legend(loc="upper left", fontsize="small")
    ax.grid(True, alpha=0.3)
    if zones:
        _zone_panel(axz, with_comp, zones[0], width=2.5e-3)
    else:
        axz.set_axis_off()
    fig.savefig(png, dpi=dpi)
    return Path(png)


# --------------------------------------------------------------------------- entry point
def _zone_dict(zone: IncompleteZone) -> dict:
    return asdict(zone)


def _reduction(without: float, with_comp: float) -> float:
    """Relative change of the error, (with - without) / without (-): -0.829 is -82.9 %."""
    return (with_comp - without) / without


def reproduce(out_dir: Path, quick: bool = False, config: Fig9Config | None = None,
              runs_dir: Path | None = None) -> dict:
    """Co-simulate both probing tests of section IV.C, write ``out_dir/fig9.png``, return the numbers.

    Parameters
    ----------
    out_dir : Path
        Folder for ``fig9.png`` (created).
    quick : bool
        Stop at ``config.quick_stop`` (2.6 s) instead of the topologies' 4 s: the push-in, the
        reversal and its incomplete zone, without the rest of the retraction.
    config : Fig9Config, optional
    runs_dir : Path, optional
        Keep each run's ``results.csv``, ``energy.csv``, ``summary.json`` here; default: a
        temporary folder, removed afterwards.

    Returns
    -------
    dict
        JSON-able: ``force_error`` (per run ``mean_N``, ``max_N``, ``samples``,
        ``peak_foam_force_N``; ``reduction``, the relative change of the mean),
        ``incomplete_zone`` (``reversals``: one :class:`IncompleteZone` as a dict per reversal,
        lengths in m; ``tolerance``; ``sensitivity``: the first zone's master travel (m) at other
        tolerances; ``analytic``: :func:`analytic_zone`), ``paper`` (the quoted numbers),
        ``figure``, ``quick``, ``stop_s``.
    """
    cfg = config or Fig9Config()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    stop = cfg.quick_stop if quick else None
    with tempfile.TemporaryDirectory(prefix="cosim_fig9_") as tmp:
        base = Path(runs_dir) if runs_dir is not None else Path(tmp)
        without = run_probe(cfg.without_compensation, base, stop)
        with_comp = run_probe(cfg.with_compensation, base, stop)
    err_without = force_error(without, cfg.contact_depth)
    err_with = force_error(with_comp, cfg.contact_depth)
    zones = incomplete_zones(with_comp, cfg.zone_tolerance, cfg.reversal_hysteresis)
    sensitivity = {}
    for tol in (0.1, 0.05, 0.01, 0.001):
        first = incomplete_zones(with_comp, tol, cfg.reversal_hysteresis)[:1]
        sensitivity[str(tol)] = first[0].master_travel if first else None
    png = plot_fig9(without, with_comp, zones, out_dir / "fig9.png", cfg.dpi)
    return {
        "figure": png.name,
        "quick": quick,
        "stop_s": float(with_comp["time"][-1]),
        "topologies": {"without_compensation": without.name, "with_compensation": with_comp.name},
        "contact_depth_m": cfg.contact_depth,
        "force_error": {"without_compensation": err_without, "with_compensation": err_with,
                        "reduction": _reduction(err_without["mean_N"], err_with["mean_N"])},
        "incomplete_zone": {"tolerance": cfg.zone_tolerance,
                            "reversals": [_zone_dict(z) for z in zones],
                            "sensitivity": sensitivity,
                            "analytic": analytic_zone(with_comp.parameters)},
        "paper": {"incomplete_zone_m": 0.8e-3, "penetration_depth_m": 26e-3},
    }
