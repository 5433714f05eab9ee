"""One frequency-domain analysis of a topology: H(jw), Z_t, transparency error, Z-width, Llewellyn.

:func:`analyze` takes a :class:`~cosim.teleop.analysis.inputs.TopologyModel` and an
:class:`AnalysisConfig` and returns an :class:`AnalysisResult`; it does no
I/O (:mod:`cosim.teleop.analysis.report` writes the files).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from cosim.teleop.analysis.inputs import AnalysisInputError, TopologyModel, equilibrium_depth
from cosim.teleop.analysis.model import (Impedance, TeleopParams, closed_loop_growth_rate, hunt_crossley_linearised,
                    with_describing_function)
from cosim.teleop.analysis.twoport import (LlewellynResult, failure_bands, hybrid_matrix, llewellyn,
                      transmitted_impedance, transparency_error, z_width)

__all__ = ["ENVIRONMENTS", "AnalysisConfig", "AnalysisResult", "analyze", "frequency_grid",
           "environment_impedance"]

#: ``--env`` choices: the topology's environment linearised, free space, a rigid wall.
ENVIRONMENTS: tuple[str, ...] = ("foam", "free", "wall")


@dataclass(frozen=True)
class AnalysisConfig:
    """What to analyse.

    Attributes
    ----------
    env : str
        ``foam``: the topology's Environment component (Kelvin-Voigt as is,
        Hunt-Crossley linearised at ``depth``); ``free``: Z_e = 0; ``wall``:
        Z_e -> infinity.
    f_min, f_max : float
        Frequency band (Hz); ``f_max`` default: the Nyquist frequency 1/(2T)
        of the sampled controller, at most 1 kHz (1 kHz when T = 0).
    points_per_decade : int
        Log-spaced grid density.
    df_velocity : float or None
        Velocity amplitude V (m/s) of the describing-function friction
        equivalent 4 f_c/(pi V); None removes friction (and the compensator).
    depth : float or None
        Linearisation depth (m) of a Hunt-Crossley environment; default the
        equilibrium depth under the hand's deepest command
        (:func:`cosim.teleop.analysis.inputs.equilibrium_depth`).
    period : float or None
        Controller sample period T (s); default the controller's step.
    pade_order : int
        Order of the Pade delay standing for the ZOH.
    """

    env: str = "foam"
    f_min: float = 0.1
    f_max: float | None = None
    points_per_decade: int = 200
    df_velocity: float | None = None
    depth: float | None = None
    period: float | None = None
    pade_order: int = 4

    def __post_init__(self) -> None:
        if self.env not in ENVIRONMENTS:
            raise AnalysisInputError(f"env must be one of {', '.join(ENVIRONMENTS)}, got {self.env!r}")
        for name in ("f_min", "f_max", "df_velocity", "depth", "period"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and (v > 0 or (name in ("depth", "period") and v == 0))):
                raise AnalysisInputError(f"{name} must be a positive number, got {v!r}")
        if self.f_max is not None and self.f_max <= self.f_min:
            raise AnalysisInputError(f"f_max ({self.f_max} Hz) must exceed f_min ({self.f_min} Hz)")
        if not isinstance(self.points_per_decade, int) or self.points_per_decade < 2:
            raise AnalysisInputError(f"points_per_decade must be an integer >= 2, got "
                                     f"{self.points_per_decade!r}")


@dataclass(frozen=True)
class AnalysisResult:
    """The analysis on a frequency grid (SI units; omega in rad/s, impedances in N s/m).

    Attributes
    ----------
    model : TopologyModel
        What was read from the topology.
    config : AnalysisConfig
        What was asked.
    params : TeleopParams
        The linear model analysed (with the DF friction equivalent, if any).
    env_label : str
        Human-readable environment, e.g. ``"hunt_crossley at 24.0 mm: k_e=..."``.
    env_impedance : Impedance or None
        The environment as b + k/s (None for the rigid wall).
    omega : ndarray
        Grid (rad/s).
    H : ndarray
        Hybrid matrix, (n, 2, 2).
    Z_e, Z_t : ndarray
        Environment and transmitted impedance (Z_e = inf for the wall).
    error : ndarray or None
        |Z_t - Z_e| / |Z_e| (None when Z_e is 0 or infinite).
    Z_free, Z_wall : ndarray
        Z-width bounds: Z_t at Z_e = 0 and Z_e -> inf.
    criterion : LlewellynResult
        Llewellyn's test per frequency.
    bands : list of (float, float)
        Frequency bands (rad/s) where absolute stability fails.
    growth_rate : float or None
        Largest closed-loop pole real part (1/s) with the topology's hand and
        this environment (None without an operator or for the wall).
    notes : list of str
        Modelling choices worth reading (ignored compensator, depth used...).
    """

    model: TopologyModel
    config: AnalysisConfig
    params: TeleopParams
    env_label: str
    env_impedance: Impedance | None
    omega: np.ndarray
    H: np.ndarray
    Z_e: np.ndarray
    Z_t: np.ndarray
    error: np.ndarray | None
    Z_free: np.ndarray
    Z_wall: np.ndarray
    criterion: LlewellynResult
    bands: list[tuple[float, float]]
    growth_rate: float | None
    notes: list[str] = field(default_factory=list)

    @property
    def frequency(self) -> np.ndarray:
        """Grid in Hz."""
        return self.omega / (2.0 * math.pi)

    @property
    def absolutely_stable(self) -> bool:
        """Llewellyn's criterion holds over the whole band."""
        return not self.bands

    @property
    def low_frequency_stiffness(self) -> float:
        """Re(j w Z_t) at the lowest grid frequency (N/m): the stiffness the operator feels."""
        return float(np.real(1j * self.omega[0] * self.Z_t[0]))


def frequency_grid(config: AnalysisConfig, period: float) -> np.ndarray:
    """Log-spaced angular frequencies (rad/s) from ``f_min`` to ``f_max`` (see :class:`AnalysisConfig`)."""
    f_max = config.f_max
    if f_max is None:
        f_max = min(1000.0, 0.5 / period) if period > 0 else 1000.0
    if f_max <= config.f_min:
        raise AnalysisInputError(f"the band is empty: f_min = {config.f_min} Hz >= f_max = {f_max} Hz "
                                 f"(Nyquist of T = {period} s); lower --fmin")
    decades = math.log10(f_max / config.f_min)
    n = max(2, int(round(decades * config.points_per_decade)) + 1)
    return 2.0 * math.pi * np.logspace(math.log10(config.f_min), math.log10(f_max), n)


def _series_stiffness(model: TopologyModel) -> float:
    p = model.params
    ks = [p.K, p.k_t] + ([model.hand.impedance.k] if model.hand else [])
    return 1.0 / sum(1.0 / k for k in ks) if all(k > 0 for k in ks) else 0.0


def environment_impedance(model: TopologyModel, config: AnalysisConfig) -> tuple[Impedance | None, str, list[str]]:
    """The environment as b + k/s (None: rigid wall), a label, and notes."""
    if config.env == "free":
        return Impedance(0.0, 0.0), "free space (Z_e = 0)", []
    if config.env == "wall":
        return None, "rigid wall (Z_e -> inf)", []
    env = model.environment
    if env is None:
        raise AnalysisInputError(f"{model.source or model.name}: --env foam needs an Environment "
                                 f"component; the topology has none (use --env free or --env wall)")
    if env.model == "free":
        return Impedance(0.0, 0.0), f"{model.roles['environment']}: free (Z_e = 0)", []
    if env.model == "kelvin_voigt":
        return (Impedance(env.k, env.b),
                f"{model.roles['environment']}: Kelvin-Voigt k = {env.k:g} N/m, b = {env.b:g} N s/m", [])
    depth, notes = config.depth, []
    if depth is None:
        if model.hand is None:
            raise AnalysisInputError(f"{model.source or model.name}: a Hunt-Crossley environment is "
                                     f"linearised at a depth; give --depth (m): there is no Operator "
                                     f"to take it from")
        depth = equilibrium_depth(env, _series_stiffness(model), model.hand.x_command_max)
        notes.append(f"Hunt-Crossley linearised at the equilibrium depth {depth * 1e3:.3g} mm under "
                     f"the hand's deepest command x = {model.hand.x_command_max * 1e3:.3g} mm")
    z = hunt_crossley_linearised(env.k, env.b, env.n, depth)
    label = (f"{model.roles['environment']}: Hunt-Crossley at {depth * 1e3:.3g} mm, "
             f"k_e = {z.k:.4g} N/m, b_e = {z.b:.4g} N s/m")
    return z, label, notes


def _effective_params(model: TopologyModel, config: AnalysisConfig) -> tuple[TeleopParams, list[str]]:
    from dataclasses import replace
    p = model.params
    if config.period is not None:
        p = replace(p, T=config.period)
    p = replace(p, pade_order=config.pade_order)
    notes = [f"controller sampled at T = {p.T:g} s; ZOH as a Pade({p.pade_order}) delay of T/2"]
    if config.df_velocity is None:
        notes.append("friction removed" + (" (the compensator is ignored with it)"
                                           if model.friction.f_comp > 0 else ""))
        return p, notes
    p = with_describing_function(p, model.friction, config.df_velocity)
    notes.append(f"friction as describing-function damping at V = {config.df_velocity:g} m/s: "
                 f"c = {p.c:.4g}, c1 = {p.c1:.4g}, c2 = {p.c2:.4g} N s/m")
    if model.friction.f_comp > model.friction.f_c1:
        notes.append("the compensator's levels exceed the actuator's own friction (they also cancel "
                     "the joint's through the tendon), so the actuator's DF damping is negative: "
                     "valid only for strokes far beyond the breakaway distances")
    return p, notes


def analyze(model: TopologyModel, config: AnalysisConfig | None = None) -> AnalysisResult:
    """Run the frequency-domain analysis (see the module and class docs)."""
    config = config or AnalysisConfig()
    params, notes = _effective_params(model, config)
    env, label, env_notes = environment_impedance(model, config)
    omega = frequency_grid(config, params.T)
    H = hybrid_matrix(params, omega)
    Z_e = np.full(omega.shape, np.inf, dtype=complex) if env is None else env(1j * omega)
    Z_t = transmitted_impedance(H, Z_e)
    finite = env is not None and (env.k > 0 or env.b > 0)
    error = transparency_error(H, Z_e) if finite else None
    Z_free, Z_wall = z_width(H)
    crit = llewellyn(H)
    bands = failure_bands(omega, crit.stable, params)
    growth = (closed_loop_growth_rate(params, model.hand.impedance, env)
              if model.hand is not None and env is not None else None)
    return AnalysisResult(model, config, params, label, env, omega, H, Z_e, Z_t, error, Z_free,
                          Z_wall, crit, bands, growth, notes + env_notes)
