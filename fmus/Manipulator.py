"""FMU ``Manipulator``: the master device, a mass with damping and exact-sticking Coulomb friction.

Input ``f`` (net applied force, N); outputs ``x`` (m), ``v`` (m/s), ``E`` =
int f v dt (J) and the energy books (``E_stored``, ``E_diss`` and its parts).
Parameters ``m`` = 0.1 kg, ``c`` = 0.2 N s/m, ``f_c`` = 0.02 N, the implicit
sub-step bounds ``max_substep``, ``omega_h`` and the initial position ``x0``.
Transmission-line port (``teleop_models.line``; off with ``Z_line`` = 0): input
``c_line`` (incident wave, N), outputs ``w_line`` (outgoing wave, N), ``E_line``,
``E_wave`` (J).
"""

from teleop_fmus.wrapper import BlockSlave, ParamSpec, bootstrap, params_from_dataclass

_model = bootstrap(globals(), "teleop_models.manipulator")

__all__ = ["Manipulator"]


class Manipulator(BlockSlave):
    """Master manipulator: m x'' + c x' + f_fric = f, set-valued Coulomb friction (exact sticking)."""

    description = "Master manipulator: m x'' + c x' + f_fric = f with set-valued Coulomb friction (exact sticking)"
    model_class = _model.Manipulator
    params_class = _model.ManipulatorParams
    parameters = params_from_dataclass(_model.ManipulatorParams) + (
        ParamSpec("x0", 0.0, "m", "initial position (the device starts at rest)"),)
    constructor_parameter = "x0"
