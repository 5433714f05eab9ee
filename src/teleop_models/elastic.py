"""Elastic laws shared by the compensator's springs and the joint's tendon.

The spring ``k_c(.)`` of a compensator element (eq. 10, Fig. 4b) and the
tendon ``k_t(.)`` of eq. 6 are the same two kinds of law with their energy:

* Hooke's law, force ``k x`` (N) and energy ``k x**2 / 2`` (J) at the
  extension ``x`` (m): :func:`hooke_force`, :func:`hooke_energy`
  (:class:`~teleop_models.compensator.LinearSpring`,
  :class:`~teleop_models.tendon_joint.LinearTendon`);
* a piecewise-linear table with the exact integral of its interpolant:
  :class:`PiecewiseLinear`, checked by :func:`check_table`
  (:class:`~teleop_models.compensator.TableSpring`, odd, from ``x = 0``;
  :class:`~teleop_models.tendon_joint.TableTendon`, from its first stretch).

Standard library only (the FMUs run without numpy).
"""

from __future__ import annotations

import bisect
from collections.abc import Sequence

from .params import require_finite

__all__ = ["hooke_force", "hooke_energy", "PiecewiseLinear", "check_table"]


def hooke_force(k: float, x: float) -> float:
    """Force ``k x`` (N) of stiffness ``k`` (N/m) at extension ``x`` (m)."""
    return k * x


def hooke_energy(k: float, x: float) -> float:
    """Energy ``k x**2 / 2`` (J) of stiffness ``k`` (N/m) at extension ``x`` (m), exact."""
    return 0.5 * k * x * x


class PiecewiseLinear:
    """The piecewise-linear function through the nodes ``(x[i], y[i])`` and its integral.

    Between nodes ``y`` is interpolated linearly; beyond the first and last
    node the end segments' slopes are extrapolated. The integral from
    ``x[0]`` is exact (a quadratic on each segment; the nodes' partial sums
    are trapezoids, exact for the interpolant).

    Parameters
    ----------
    x : sequence of float
        Nodes, strictly increasing, at least two (checked by :func:`check_table`).
    y : sequence of float
        Values at the nodes, same length.
    """

    __slots__ = ("x", "y", "slopes", "cum")

    def __init__(self, x: Sequence[float], y: Sequence[float]) -> None:
        self.x, self.y = tuple(x), tuple(y)
        n = len(self.x) - 1
        self.slopes = tuple((self.y[i + 1] - self.y[i]) / (self.x[i + 1] - self.x[i])
                            for i in range(n))
        cum = [0.0]                                   # int_{x[0]}^{x[i]} y
        for i in range(n):
            cum.append(cum[-1] + 0.5 * (self.y[i] + self.y[i + 1]) * (self.x[i + 1] - self.x[i]))
        self.cum = tuple(cum)

    def segment(self, s: float) -> int:
        """Index ``i`` of the segment ``[x[i], x[i+1]]`` that serves ``s`` (the end
        segments beyond the table)."""
        return min(max(bisect.bisect_right(self.x, s) - 1, 0), len(self.x) - 2)

    def value(self, s: float) -> float:
        """The interpolant at ``s``."""
        i = self.segment(s)
        return self.y[i] + self.slopes[i] * (s - self.x[i])

    def slope(self, s: float) -> float:
        """Slope of the segment serving ``s``."""
        return self.slopes[self.segment(s)]

    def integral(self, s: float) -> float:
        """``int_{x[0]}^s`` of the interpolant, exact."""
        i = self.segment(s)
        d = s - self.x[i]
        return self.cum[i] + self.y[i] * d + 0.5 * self.slopes[i] * d * d


def check_table(owner: str, x_name: str, y_name: str, x: Sequence[float], y: Sequence[float],
                rising: str) -> None:
    """Check a force table: the same length >= 2, finite, ``x`` strictly increasing,
    ``y`` nondecreasing (``rising``: why, for the message).

    Raises
    ------
    ValueError
        Naming ``owner``, the parameter and the first offending entry.
    """
    if len(x) < 2 or len(x) != len(y):
        raise ValueError(f"{owner}: parameters {x_name} and {y_name} need the same length >= 2, "
                         f"got {len(x)} and {len(y)}")
    for i, (xi, yi) in enumerate(zip(x, y)):
        require_finite(owner, f"{x_name}[{i}]", xi)
        require_finite(owner, f"{y_name}[{i}]", yi)
    for i in range(len(x) - 1):
        if not x[i + 1] > x[i]:
            raise ValueError(f"{owner}: parameter {x_name} must be strictly increasing, but "
                             f"{x_name}[{i + 1}] = {x[i + 1]!r} <= {x_name}[{i}] = {x[i]!r}")
        if y[i + 1] < y[i]:
            raise ValueError(f"{owner}: parameter {y_name} must be nondecreasing ({rising}), but "
                             f"{y_name}[{i + 1}] = {y[i + 1]!r} < {y_name}[{i}] = {y[i]!r}")
