"""FMU ``Environment``: a unilateral free / Kelvin-Voigt / Hunt-Crossley environment.

Inputs ``x``, ``v`` of the probing point; outputs ``f_e`` >= 0 (N, pushes
toward -x, never pulls), ``E`` = int f_e v dt (J), penetration ``d`` (m).
Parameters: ``model`` (String: free, kelvin_voigt, hunt_crossley),
``x_wall`` = 0.01 m, ``k`` = 1000, ``b`` = 50, ``n`` = 1.5 (reference foam).
"""

from teleop_fmus.wrapper import BlockSlave, bootstrap, params_from_dataclass

_model = bootstrap(globals(), "teleop_models.environment")

__all__ = ["Environment"]


class Environment(BlockSlave):
    """Unilateral environment (free, Kelvin-Voigt or Hunt-Crossley) probed by the slave joint."""

    description = "Unilateral environment (free, kelvin_voigt: k d + b v, hunt_crossley: k d^n + b d^n v); f_e >= 0"
    model_class = _model.Environment
    params_class = _model.EnvironmentParams
    parameters = params_from_dataclass(_model.EnvironmentParams)
