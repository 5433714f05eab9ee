"""The sweep's metric functions under their documented name ``cosim.metrics:scenario_metrics``
(``cosim sweep --metrics MODULE:FUNC``); they live in :mod:`cosim.teleop.metrics`."""

from cosim.teleop.metrics import scenario_metrics

__all__ = ["scenario_metrics"]
