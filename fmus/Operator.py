"""FMU ``Operator``: the human hand as an impedance tracking a reference trajectory.

Inputs ``x``, ``v`` of the handle; outputs ``f_u = k_h(x_ref-x) + b_h(v_ref-v)``
(N), ``x_ref`` (m), ``v_ref`` (m/s), ``E`` (J). Parameters ``k_h`` = 3000 N/m,
``b_h`` = 30 N s/m, ``trajectory`` (String: probe, sine, tap), ``depth`` = 0.036 m,
``period`` = 4 s, ``offset``, ``amplitude``. The trajectory's time is the
experiment time (its origin is the start time of fmi2SetupExperiment).
"""

from teleop_fmus.wrapper import BlockSlave, bootstrap, params_from_dataclass

_model = bootstrap(globals(), "teleop_models.operator")

__all__ = ["Operator"]


class Operator(BlockSlave):
    """Operator hand: impedance k_h, b_h tracking a probe, sine or tap reference."""

    description = "Operator hand: f_u = k_h(x_ref-x) + b_h(v_ref-v) tracking a probe, sine or tap reference trajectory"
    model_class = _model.Operator
    params_class = _model.OperatorParams
    parameters = params_from_dataclass(_model.OperatorParams)

    def build_model(self, values):
        """Operator model whose clock starts at the experiment start time (s)."""
        return self.model_class(self.params_class(**values), t0=self._start_time)
