"""Validation helpers for the frozen parameter dataclasses of the models."""

from __future__ import annotations

import math

__all__ = ["require_nonnegative", "require_positive", "require_finite", "require_choice"]


def require_finite(owner: str, name: str, value: float) -> None:
    """Raise ValueError naming ``owner.name`` if ``value`` is not finite."""
    if not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{owner}: parameter {name} = {value!r} must be a finite number")


def require_nonnegative(owner: str, name: str, value: float) -> None:
    """Raise ValueError naming ``owner.name`` if ``value`` < 0 or not finite."""
    require_finite(owner, name, value)
    if value < 0:
        raise ValueError(f"{owner}: parameter {name} = {value!r} must be >= 0")


def require_positive(owner: str, name: str, value: float) -> None:
    """Raise ValueError naming ``owner.name`` if ``value`` <= 0 or not finite."""
    require_finite(owner, name, value)
    if value <= 0:
        raise ValueError(f"{owner}: parameter {name} = {value!r} must be > 0")


def require_choice(owner: str, name: str, value: str, choices: tuple[str, ...]) -> None:
    """Raise ValueError naming ``owner.name`` if ``value`` is not one of ``choices``."""
    if value not in choices:
        import difflib
        near = difflib.get_close_matches(str(value), choices, n=1)
        hint = f"; did you mean {near[0]!r}?" if near else ""
        raise ValueError(f"{owner}: parameter {name} = {value!r} must be one of "
                         f"{', '.join(choices)}{hint}")
