"""FMU ``FrictionCompensator``: the multiple single-state elastic compensator, eq. 10 and 26.

Input ``q`` (actuator position, m); outputs ``f_comp`` = sum_i k_ci(q - p_i)
(N, added to the actuator command, eq. 9) and ``E`` = int f_comp dq (J).
Parameters ``k_c1``..``k_c4`` (N/m) and ``delta_c1``..``delta_c4`` (m), an
element with k or delta 0 being off, f_CCi = k_ci delta_ci / 2; defaults
eq. 28 (10000 N/m, 0.1 mm; 1000 N/m, 0.8 mm; the rest off). Also
``initial_extension`` (the springs' initial extension as a fraction of
Delta_i/2; -1, the default, is Theorem I's minimum extension) and ``q0``
(the actuator position the sliders are placed around; must match the
initial ``q``). Direct feed-through: ``f_comp`` answers a new ``q`` at once.
"""

from teleop_fmus.wrapper import BlockSlave, bootstrap, params_from_dataclass

_model = bootstrap(globals(), "teleop_models.compensator")

__all__ = ["FrictionCompensator"]


class FrictionCompensator(BlockSlave):
    """Passive friction compensator of Mahvash & Okamura (2007), eq. 10 and 26, discrete form."""

    description = ("Multiple single-state elastic friction compensator (Mahvash & Okamura 2007, "
                   "eq. 10, 26): f_comp = sum_i k_ci (q - p_i), f_CCi = k_ci delta_ci / 2")
    model_class = _model.FrictionCompensator
    params_class = _model.LinearCompensatorParams
    parameters = params_from_dataclass(_model.LinearCompensatorParams)
