"""The time grid (libcosim style): a base step ``h`` and integer multiples of it.

Macro step ``n`` goes from ``t_n = start + n*h`` to ``t_{n+1}``, always computed
from the integer ``n`` (never ``t += h``). A component with step ``m*h`` (``m``
a positive integer) steps at every base step with ``n % m == 0``, over
``min(m, N-n)*h`` (the last step is cut at ``stop``). An output interval is a
multiple of ``h`` the same way.

:func:`integer_multiple` is the one test of "an integer multiple of the base
step" in the engine: the topology loader reports its failures as problems,
:func:`time_grid` and :func:`step_multiples` raise them for a
:class:`~cosim.engine.structure.system.System` built in code.
"""

from __future__ import annotations

import math

from cosim.engine.errors import ConfigurationError

__all__ = ["REL_TOL", "integer_multiple", "multiple", "time_grid", "end_time", "step_multiples"]

#: Relative tolerance of :func:`integer_multiple`: ``|value/base - m| <= REL_TOL * max(1, m)``.
REL_TOL = 1e-9


def integer_multiple(value: float, base: float) -> int | None:
    """``m = round(value / base)`` when ``value`` is ``m >= 1`` times ``base``, else None.

    Both in seconds, ``base > 0``. "Is" means ``|value/base - m| <= REL_TOL * max(1, m)``:
    a relative round-off of 1e-9 is forgiven (``0.003 / 0.001`` is ``3.0000000000000004``).
    None too when the ratio is not finite (``1e308 / 1e-3``, a NaN).
    """
    ratio = value / base
    if not math.isfinite(ratio):
        return None
    m = round(ratio)
    return m if m >= 1 and abs(ratio - m) <= REL_TOL * max(1.0, m) else None


def multiple(value: float, base: float, what: str) -> int:
    """:func:`integer_multiple`, or a :class:`ConfigurationError` naming ``what`` with a fix.

    Raises
    ------
    ConfigurationError
        ``value`` (s) is not a finite positive number, or not an integer multiple of
        ``base`` (s).
    """
    if not (value > 0 and math.isfinite(value)):
        raise ConfigurationError(f"{what} = {value!r} s must be a finite positive number")
    m = integer_multiple(value, base)
    if m is None:
        if not math.isfinite(value / base):
            raise ConfigurationError(f"{what} = {value!r} s is more than 1e308 base steps of "
                                     f"{base!r} s")
        near = max(round(value / base), 1) * base
        raise ConfigurationError(f"{what} = {value!r} s is not an integer multiple of the base "
                                 f"step {base!r} s; use e.g. {near!r} s")
    return m


def time_grid(experiment) -> int:
    """Number of base steps ``N`` with ``start + N*step == stop``.

    With ``experiment.step_to_grid`` (a single FMU run as fmpy runs it) a span
    that is no multiple of the step is allowed: ``N = ceil(span / step)``, the
    last step cut at ``stop`` (:func:`end_time`).

    Raises
    ------
    ConfigurationError
        Non-positive step, ``stop <= start``, or a span not a multiple of the step.
    """
    h = experiment.step
    if not (h > 0 and math.isfinite(h)):
        raise ConfigurationError(f"experiment.step = {h!r} s must be a finite positive number")
    span = experiment.stop - experiment.start
    if not span > 0:
        raise ConfigurationError(f"experiment.stop ({experiment.stop!r} s) must be after "
                                 f"experiment.start ({experiment.start!r} s)")
    if getattr(experiment, "step_to_grid", False) and math.isfinite(span / h) \
            and integer_multiple(span, h) is None:
        return max(1, math.ceil(span / h))
    return multiple(span, h, "experiment.stop - experiment.start")


def end_time(experiment, n_steps: int) -> float:
    """The time (s) the last of ``n_steps`` base steps ends at: ``start + n_steps * step``,
    or ``stop`` when :func:`time_grid` cut the last step there."""
    t = experiment.start + n_steps * experiment.step
    if getattr(experiment, "step_to_grid", False) and integer_multiple(
            experiment.stop - experiment.start, experiment.step) is None:
        return float(experiment.stop)
    return t


def step_multiples(system) -> dict[str, int]:
    """Each component's step as a multiple of the base step (``Component.step``; None is 1)."""
    h = system.experiment.step
    return {name: 1 if c.step is None else multiple(c.step, h, f"components.{name}.step")
            for name, c in system.components.items()}
