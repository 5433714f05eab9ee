"""The standard-library Gauss-Legendre rule of ``teleop_models.compensator`` (no numpy in FMUs).

Reference: ``numpy.polynomial.legendre.leggauss``. Tolerances: nodes within
2.3e-16 (one ulp near 1) and weights within 3e-15 of numpy's for 1..30
points (measured: 1.1e-16 and 2.4e-15, at n = 30; against a 50-digit
computation for n = 8 our weights are within 1e-16, numpy's within 8e-16),
8 points within 1.2e-16 and 9e-16; each rule integrates x^k exactly to
4e-15 for every k <= 2n - 1.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from teleop_models.compensator import CallableSpring, gauss_legendre


@pytest.mark.parametrize("n", range(1, 31))
def test_nodes_and_weights_equal_numpys(n):
    x, w = gauss_legendre(n)
    ref_x, ref_w = np.polynomial.legendre.leggauss(n)
    assert all(type(v) is float for v in x + w)
    assert np.max(np.abs(np.array(x) - ref_x)) <= 2.3e-16
    assert np.max(np.abs(np.array(w) - ref_w)) <= 3e-15
    assert list(x) == sorted(x) and all(a == -b for a, b in zip(x, reversed(x)))


def test_the_compensators_eight_point_rule():
    x, w = gauss_legendre(8)
    ref_x, ref_w = np.polynomial.legendre.leggauss(8)
    assert np.max(np.abs(np.array(x) - ref_x)) <= 1.2e-16
    assert np.max(np.abs(np.array(w) - ref_w)) <= 9e-16


@pytest.mark.parametrize("n", [1, 2, 5, 8, 13])
def test_exact_for_polynomials_up_to_degree_2n_minus_1(n):
    x, w = gauss_legendre(n)
    for k in range(2 * n):
        exact = 2.0 / (k + 1) if k % 2 == 0 else 0.0
        assert math.fsum(wi * xi ** k for xi, wi in zip(x, w)) == pytest.approx(exact, abs=4e-15)


def test_bad_point_count_is_refused():
    with pytest.raises(ValueError, match="n = 0"):
        gauss_legendre(0)


def test_callable_spring_energy_of_a_cubic_law_is_exact():
    """U(x) = int_0^x (a s + b s^3) ds = a x^2/2 + b x^4/4, integrated by the rule per cell."""
    a, b = 2e3, 4e9
    spring = CallableSpring(lambda s: a * s + b * s ** 3, 1e-3, n_cells=16)
    for x in (1e-4, 3.3e-4, -7e-4, 1e-3):
        exact = a * x * x / 2 + b * x ** 4 / 4
        assert spring.energy(x) == pytest.approx(exact, rel=1e-13)
