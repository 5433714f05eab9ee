"""Gauss-Seidel: components step one after another, each taking its inputs just before.

In the component order (:func:`~cosim.engine.algorithm.loops.component_order`)
each due component gets its inputs from ``Y``, steps, and publishes its outputs
right after its step, so inputs from components earlier in the order are
already their values at the end of their step (``t_{n+1}``, or ``t_{n+m}``
for a slower one: the look-ahead that makes Gauss-Seidel an explicit
sampled-data coupling with no extra delay when state-like components come
first). A loop block is solved in its place in the order.
"""

from __future__ import annotations

from cosim.engine.algorithm.coupling import coupling_actions
from cosim.engine.algorithm.feedthrough import resolve_actions
from cosim.engine.algorithm.master import MasterAlgorithm
from cosim.engine.algorithm.steps import Clock, UnitCalls, assemble, solve_act, when_due

__all__ = ["GaussSeidel", "gauss_seidel_steps"]


class GaussSeidel(MasterAlgorithm):
    """Sequential stepping in :attr:`order`; inputs taken just before each step.

    Its one implementation is the step :func:`gauss_seidel_steps` arranges.
    """
    name = "gauss-seidel"

    def _arrange(self):
        return gauss_seidel_steps(self)


def gauss_seidel_steps(alg: MasterAlgorithm):
    """The Gauss-Seidel ``step(n)`` of ``alg``'s system (module docstring), and for an
    algorithm of variable step its ``step_at(t, h)``
    (:class:`~cosim.engine.algorithm.steps.Steps`).

    Per entry in order: a loop block is solved; a unit due at ``n`` is fed,
    stepped and published (:class:`~cosim.engine.algorithm.steps.UnitCalls`), every
    index, value-reference array, bus pointer, ctypes function and FMU handle bound
    once, so a macro step makes no attribute look-up beyond the FMI calls themselves.
    The coupling (:func:`~cosim.engine.algorithm.coupling.coupling_actions`) acts first
    and last, the ``"resolved"`` feed-through after the last entry
    (:mod:`cosim.engine.algorithm.feedthrough`).
    """
    coupling = coupling_actions(alg)
    CS = coupling.CS if coupling is not None else None
    Y, U = alg.bus.Y, alg.bus.U
    clock = Clock(alg.n_steps)
    body = []
    for u in alg.entries:
        if u.block:
            body.append(solve_act(u, Y, U))
        else:
            body.append(when_due(u, UnitCalls(u, Y, U, clock.values(), CS=CS).feed_step_publish()))
    return assemble(alg, clock, body + resolve_actions(alg, clock), coupling)
