"""FMU ``TendonJoint``: the tendon-driven slave joint of eq. 6 (two masses, a tendon, two Coulomb surfaces).

Inputs ``f_a`` (actuator force) and ``f_e`` (environment force on the joint,
entering eq. 6 as -f_e), N. Outputs ``q1``, ``v1`` (actuator), ``q2``,
``v2`` (joint), ``f_t`` (tendon force) and the energy books ``E_a`` =
int f_a v1 dt, ``E_e`` = int f_e v2 dt, ``E_stored``, ``E_diss`` (with
E_a - E_e = E_stored + E_diss to rounding) and their parts. Parameters
``m1`` = 0.1 kg, ``m2`` = 0.3 kg, ``c1`` = ``c2`` = 0.5 N s/m, ``k_t`` =
10000 N/m, ``f_c1`` = 0.55 N, ``f_c2`` = 0.45 N, the implicit sub-step bounds
``omega_h``, ``max_substep``, and the initial position ``q0`` of both masses.
Transmission-line port at the actuator (``teleop_models.line``; off with
``Z_line`` = 0): input ``c_line``, outputs ``w_line``, ``E_line``, ``E_wave``.
No feed-through (outputs are state).
"""

from teleop_fmus.wrapper import BlockSlave, ParamSpec, bootstrap, params_from_dataclass

_model = bootstrap(globals(), "teleop_models.tendon_joint")

__all__ = ["TendonJoint"]


class TendonJoint(BlockSlave):
    """Tendon-driven joint, eq. 6 of Mahvash & Okamura (2007), implicit with exact Coulomb sticking."""

    description = ("Tendon-driven joint (Mahvash & Okamura 2007, eq. 6): m1 q1'' + c1 q1' + f_fric1 = f_a - f_t, "
                   "m2 q2'' + c2 q2' + f_fric2 = f_t - f_e, f_t = k_t (q1 - q2)")
    model_class = _model.TendonJoint
    params_class = _model.TendonJointParams
    parameters = params_from_dataclass(_model.TendonJointParams) + (
        ParamSpec("q0", 0.0, "m", "initial position of both masses (at rest, tendon unstretched)"),)
    constructor_parameter = "q0"
