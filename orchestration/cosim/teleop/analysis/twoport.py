"""The teleoperator as a two-port: hybrid matrix, transmitted impedance, Llewellyn's criterion.

Hybrid form (Lawrence 1993), with this project's signs::

    [ F_h ]       [ V_h ]        V_h = v_m   master (hand) velocity, m/s
    [-V_e ] = H   [ F_e ]        V_e = v2    joint velocity, m/s
                                 F_h  hand force on the master, N (+x)
                                 F_e  environment force on the joint, N (eq. 6 sign)

so an ideal teleoperator has H = [[0, 1], [-1, 0]] (F_h = F_e, V_e = V_h).
A passive environment closes the slave port with ``F_e = Z_e V_e``; the
operator then feels ``Z_t = F_h / V_h = (h11 + det(H) Z_e) / (1 + h22 Z_e)``.

H is computed per frequency by nodal analysis of the three-body network of
:mod:`cosim.teleop.analysis.model` (dynamic impedance matrix ``Z(jw) = jw M + C +
(k_t/jw) L_t + Z_c(jw) L_c``, L the branch Laplacians), which stays
well-conditioned even for the rigid, massless limit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cosim.teleop.analysis.model import TeleopParams, controller_impedance

__all__ = ["hybrid_matrix", "transmitted_impedance", "transparency_error", "z_width",
           "LlewellynResult", "llewellyn", "failure_bands", "IDEAL_HYBRID"]

#: The hybrid matrix of a perfectly transparent teleoperator.
IDEAL_HYBRID = np.array([[0.0, 1.0], [-1.0, 0.0]], dtype=complex)


def _nodal_impedance(p: TeleopParams, omega: np.ndarray) -> np.ndarray:
    """Z(jw), shape (n, 3, 3), over node velocities (v_m, v1, v2): Z v = (F_h, 0, -F_e)."""
    s = 1j * omega[:, None, None]
    lap = np.array([[1.0, -1.0], [-1.0, 1.0]])
    Z = np.zeros((omega.size, 3, 3), dtype=complex)
    Z += s * np.diag([p.m, p.m1, p.m2]) + np.diag([p.c, p.c1, p.c2])
    Z[:, 0:2, 0:2] += controller_impedance(p, omega)[:, None, None] * lap
    Z[:, 1:3, 1:3] += (p.k_t / s) * lap
    return Z


def hybrid_matrix(params: TeleopParams, omega: np.ndarray) -> np.ndarray:
    """Hybrid matrix H(jw) of the teleoperator, shape (n, 2, 2).

    Parameters
    ----------
    params : TeleopParams
        The linear model (friction removed or DF-equivalent).
    omega : array_like
        Angular frequencies (rad/s), > 0.

    Returns
    -------
    numpy.ndarray
        ``H[i] = [[h11, h12], [h21, h22]]`` at ``omega[i]``: h11 (N s/m) the
        impedance felt with the slave free (F_e = 0), h12 (1) the force
        transmission with the master clamped, h21 (1) minus the velocity
        transmission, h22 (m/(N s)) the slave admittance with the master
        clamped.
    """
    w = np.atleast_1d(np.asarray(omega, dtype=float))
    if np.any(w <= 0.0) or not np.all(np.isfinite(w)):
        raise ValueError("hybrid_matrix: omega must be finite and > 0 (rad/s)")
    Z = _nodal_impedance(params, w)
    A = Z[:, 1:, 1:]                                    # actuator, joint rows
    rhs = np.stack([Z[:, 1:, 0], np.broadcast_to([0.0, 1.0], (w.size, 2))], axis=-1)
    sol = np.linalg.solve(A, rhs)                       # A^-1 [z, e2]
    y, u = sol[..., 0], sol[..., 1]
    H = np.empty((w.size, 2, 2), dtype=complex)
    H[:, 0, 0] = Z[:, 0, 0] - np.einsum("ni,ni->n", Z[:, 0, 1:], y)
    H[:, 0, 1] = -np.einsum("ni,ni->n", Z[:, 0, 1:], u)
    H[:, 1, 0] = y[:, 1]
    H[:, 1, 1] = u[:, 1]
    return H


def transmitted_impedance(H: np.ndarray, Z_e: np.ndarray | complex | float) -> np.ndarray:
    """Impedance felt by the operator, Z_t = (h11 + det(H) Z_e) / (1 + h22 Z_e) (N s/m).

    ``Z_e`` (N s/m, per frequency or scalar) may be 0 (free space) or
    ``numpy.inf`` (rigid wall: Z_t = det(H) / h22).
    """
    h11, h22 = H[:, 0, 0], H[:, 1, 1]
    det = h11 * h22 - H[:, 0, 1] * H[:, 1, 0]
    Z_e = np.broadcast_to(np.asarray(Z_e, dtype=complex), h11.shape)
    rigid = np.isinf(Z_e)
    ze = np.where(rigid, 0.0, Z_e)
    return np.where(rigid, det / h22, (h11 + det * ze) / (1.0 + h22 * ze))


def transparency_error(H: np.ndarray, Z_e: np.ndarray | complex) -> np.ndarray:
    """Relative transparency error |Z_t - Z_e| / |Z_e| (1) for a finite, nonzero Z_e."""
    Z_e = np.broadcast_to(np.asarray(Z_e, dtype=complex), H.shape[:1])
    if np.any(Z_e == 0) or np.any(~np.isfinite(Z_e)):
        raise ValueError("transparency_error: Z_e must be finite and nonzero "
                         "(for free space or a rigid wall use z_width)")
    return np.abs(transmitted_impedance(H, Z_e) - Z_e) / np.abs(Z_e)


def z_width(H: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Z-width: (Z_t in free space, Z_e = 0; Z_t at a rigid wall, Z_e -> inf), N s/m."""
    return transmitted_impedance(H, 0.0), transmitted_impedance(H, np.inf)


@dataclass(frozen=True)
class LlewellynResult:
    """Llewellyn's absolute-stability test per frequency.

    Attributes
    ----------
    re_h11 : ndarray
        Re h11 (N s/m), must be >= 0.
    re_h22 : ndarray
        Re h22 (m/(N s)), must be >= 0.
    eta : ndarray
        2 Re h11 Re h22 - Re(h12 h21) - |h12 h21| (1), must be >= 0.
    stable : ndarray of bool
        All three conditions hold (to ``rtol``).
    """

    re_h11: np.ndarray
    re_h22: np.ndarray
    eta: np.ndarray
    stable: np.ndarray


def llewellyn(H: np.ndarray, rtol: float = 1e-9) -> LlewellynResult:
    """Llewellyn's criterion for absolute stability of a two-port, per frequency.

    The two-port is absolutely stable (stable with every passive pair of
    terminations) at a frequency iff Re h11 >= 0, Re h22 >= 0 and
    ``eta = 2 Re h11 Re h22 - Re(h12 h21) - |h12 h21| >= 0``.

    A lossless two-port sits on the boundary (eta = 0), so each condition is
    judged with a rounding allowance: ``Re h11 >= -rtol |h11|``,
    ``Re h22 >= -rtol |h22|``, ``eta >= -rtol (2 |h11 h22| + 2 |h12 h21|)``.
    """
    h11, h12, h21, h22 = H[:, 0, 0], H[:, 0, 1], H[:, 1, 0], H[:, 1, 1]
    p = h12 * h21
    r11, r22 = h11.real, h22.real
    eta = 2.0 * r11 * r22 - p.real - np.abs(p)
    scale = 2.0 * np.abs(h11 * h22) + 2.0 * np.abs(p)
    ok = (r11 >= -rtol * np.abs(h11)) & (r22 >= -rtol * np.abs(h22)) & (eta >= -rtol * scale)
    return LlewellynResult(r11, r22, eta, ok)


def _refine(params: TeleopParams, lo: float, hi: float, lo_ok: bool, iterations: int) -> float:
    """Bisect the stability boundary between omega ``lo`` and ``hi`` (rad/s)."""
    for _ in range(iterations):
        mid = np.sqrt(lo * hi)
        ok = bool(llewellyn(hybrid_matrix(params, np.array([mid]))).stable[0])
        if ok == lo_ok:
            lo = mid
        else:
            hi = mid
    return float(np.sqrt(lo * hi))


def failure_bands(omega: np.ndarray, stable: np.ndarray, params: TeleopParams | None = None,
                  iterations: int = 40) -> list[tuple[float, float]]:
    """Contiguous frequency bands (rad/s) where the criterion fails.

    Parameters
    ----------
    omega : ndarray
        Increasing grid (rad/s).
    stable : ndarray of bool
        :attr:`LlewellynResult.stable` on that grid.
    params : TeleopParams, optional
        If given, each interior band edge is refined by bisection on the
        criterion (relative precision about 1e-12); else band edges are grid
        points.

    Returns
    -------
    list of (float, float)
        ``(w_lo, w_hi)`` per band; a band touching the end of the grid ends at
        that grid point.
    """
    bad = ~np.asarray(stable, dtype=bool)
    bands = []
    i, n = 0, len(omega)
    while i < n:
        if not bad[i]:
            i += 1
            continue
        j = i
        while j + 1 < n and bad[j + 1]:
            j += 1
        lo, hi = float(omega[i]), float(omega[j])
        if params is not None and i > 0:
            lo = _refine(params, float(omega[i - 1]), lo, True, iterations)
        if params is not None and j + 1 < n:
            hi = _refine(params, hi, float(omega[j + 1]), False, iterations)
        bands.append((lo, hi))
        i = j + 1
    return bands
