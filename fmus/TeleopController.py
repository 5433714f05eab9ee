"""FMU ``TeleopController``: the position-tracking controller of eq. 2.

Inputs ``x_m``, ``v_m`` (master), ``x_s``, ``v_s`` (slave actuator); outputs
``f_m = -K(x_m-x_s) - B(v_m-v_s)``, ``f_s = -f_m`` (N) and the port energies.
Parameters ``K`` = 10000 N/m (eq. 27), ``B`` = 0 N s/m.
"""

from teleop_fmus.wrapper import BlockSlave, bootstrap, params_from_dataclass

_model = bootstrap(globals(), "teleop_models.controller")

__all__ = ["TeleopController"]


class TeleopController(BlockSlave):
    """Teleoperation controller, eq. 2 of Mahvash & Okamura (2007): f_m = -K(x_m-x_s) - B(v_m-v_s), f_s = -f_m."""

    description = "Teleoperation controller, eq. 2 of Mahvash & Okamura (2007): f_m = -K(x_m-x_s) - B(v_m-v_s), f_s = -f_m"
    model_class = _model.TeleopController
    params_class = _model.ControllerParams
    parameters = params_from_dataclass(_model.ControllerParams)
