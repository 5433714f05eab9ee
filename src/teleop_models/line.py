"""Transmission-line (TLM) end: a power port that stays passive in any once-per-step host.

A lossless transmission line of impedance ``Z`` (N s/m) and delay ``T`` (s)
joins two bodies (Auslander 1968; Krus, Jansson and Palmberg 1990, the
bilateral delay line of OMSimulator's TLM connections). Each body ``i``
applies, implicitly inside its own sub-steps, the line force

    F_i = c_i - Z v_i                       (N, on body i, + in its +x)

with ``c_i`` the incident wave (an input, N, held over the step) and ``v_i``
the body's own velocity at the end of each implicit sub-step, and emits the
outgoing wave

    w_i = 2 Z vbar_i - c_i                  (N),  vbar_i = dx_i / dt

the mean velocity over the step it has just taken. A host that copies
``w_j`` to ``c_i`` at each communication point (Jacobi or Gauss-Seidel, no
iteration, no coupling of its own) is the line with ``T`` = one step. In the
limit of slow motion a line of delay ``T`` is a spring of stiffness
``K = Z / T`` with the parasitic mass ``Z T`` (kg) along it: the controller's
virtual spring ``K`` of eq. 2 is the line of ``Z = K h`` (``h`` the host's
step), with the parasitic mass ``K h^2`` (:func:`impedance_for_spring`,
:func:`parasitic_mass`). Two bodies at rest hold each other with
``c_1 = -c_2``: equal and opposite forces.

Energy (J). The line receives ``-F_i v_i = Z v_i^2 - c_i v_i`` at end ``i``;
over a step, ``(w_i^2 - c_i^2) dt / (4 Z)`` of it leaves as the outgoing wave
minus the end's own loss ``Z (sum_k v_k^2 h_k - vbar^2 dt) >= 0`` (the mean
of the sub-steps' ``v^2`` is at least the square of their mean, Jensen):
:func:`end_loss`. A wave carries ``w^2 dt / (4 Z)`` (:func:`wave_energy`)
while it is in flight, and each wave the host passes on is incident for
exactly one step, so the energy the line stores at a communication point is
the sum of its two in-flight waves' energies and

    created = sum_i E_line_i + sum_i E_wave_i <= 0

at every communication point (``E_line_i = int F_i v_i dt``, the energy the
line delivered to body ``i``; ``E_wave_i`` the energy of the wave it
emitted last): the coupling dissipates, by construction, whatever the step,
for a fixed step (a step of another length than the one a wave was emitted
over changes its energy by the ratio of the two).

``Z = 0`` switches the line off: ``F_i = c_i`` (0 unless wired); the end then reflects
the wave, ``w = -c``, and sends none (``w = 0``) once ``c = 0``.
"""

from __future__ import annotations

__all__ = ["line_power", "wave_out", "wave_energy", "end_loss", "impedance_for_spring",
           "parasitic_mass"]


def line_power(c: float, Z: float, v: float, dx: float) -> float:
    """Energy the line delivers to the body over one implicit sub-step (J).

    Parameters
    ----------
    c : float
        Incident wave (N), held over the step.
    Z : float
        Line impedance (N s/m), >= 0.
    v : float
        The body's velocity at the end of the sub-step (m/s), the implicit one.
    dx : float
        The body's displacement over the sub-step (m), ``h v``.

    Returns
    -------
    float
        ``(c - Z v) dx``: the line force ``F = c - Z v`` times the displacement.
    """
    return (c - Z * v) * dx


def wave_out(c: float, Z: float, dx: float, dt: float) -> float:
    """Outgoing wave of a step (N): ``w = 2 Z dx / dt - c``.

    Parameters
    ----------
    c : float
        Incident wave over the step (N).
    Z : float
        Line impedance (N s/m).
    dx : float
        The body's displacement over the whole step (m).
    dt : float
        The step (s), > 0.

    Returns
    -------
    float
        The wave the other end receives over the next step (0 for ``Z = 0, c = 0``).
    """
    return 2.0 * Z * dx / dt - c


def wave_energy(w: float, Z: float, dt: float) -> float:
    """Energy a wave ``w`` (N) carries over a step of ``dt`` s: ``w^2 dt / (4 Z)`` (J); 0 for ``Z = 0``."""
    return w * w * dt / (4.0 * Z) if Z > 0.0 else 0.0


def end_loss(Z: float, sum_v2h: float, dx: float, dt: float) -> float:
    """The line end's loss over a step (J), ``Z (sum_k v_k^2 h_k - dx^2 / dt) >= 0``.

    ``sum_v2h`` is the sum over the sub-steps of ``v^2 h`` (m^2/s): the part of
    the energy received at the end that the mean-velocity wave does not carry on.
    """
    return Z * (sum_v2h - dx * dx / dt)


def impedance_for_spring(K: float, h: float) -> float:
    """The line impedance that is a spring ``K`` (N/m) over a delay of one step ``h`` (s): ``Z = K h`` (N s/m)."""
    return K * h


def parasitic_mass(Z: float, h: float) -> float:
    """The mass a line of impedance ``Z`` (N s/m) and delay ``h`` (s) carries along: ``Z h`` (kg)."""
    return Z * h
