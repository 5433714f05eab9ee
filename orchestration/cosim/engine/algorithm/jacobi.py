"""Jacobi: every component steps from the values at ``t_n``, then all publish.

Every due component gets its inputs from ``Y`` at ``t_n`` and steps; the loop
blocks are solved (their outside inputs still at ``t_n``); only then are
outputs published: every connection is delayed one step. A slower
component's outputs are published when the base clock reaches the end of its
step (libcosim's rule), so every value in ``Y`` at ``t_n`` is its source's
value at ``t_n`` (zero-order hold in between).
"""

from __future__ import annotations

from cosim.engine.algorithm.coupling import coupling_actions
from cosim.engine.algorithm.feedthrough import resolve_actions, resolved_units
from cosim.engine.algorithm.master import MasterAlgorithm
from cosim.engine.algorithm.steps import Clock, UnitCalls, assemble, solve_act, when_due, when_ended

__all__ = ["Jacobi", "jacobi_steps"]


class Jacobi(MasterAlgorithm):
    """All components step from ``t_n`` values, then all publish (one-step delay).

    Its one implementation is the step :func:`jacobi_steps` arranges.
    """
    name = "jacobi"
    jacobi = True

    def _arrange(self):
        return jacobi_steps(self)


def jacobi_steps(alg: MasterAlgorithm):
    """The Jacobi ``step(n)`` (and ``step_at(t, h)``) of ``alg``'s system (module docstring),
    as :class:`~cosim.engine.algorithm.steps.Steps`: the three phases of the units' calls
    as in :func:`~cosim.engine.algorithm.gauss_seidel.gauss_seidel_steps`, the coupling
    first and last, the ``"resolved"`` feed-through after the publish
    (:mod:`cosim.engine.algorithm.feedthrough`)."""
    coupling = coupling_actions(alg)
    CS = coupling.CS if coupling is not None else None
    Y, U = alg.bus.Y, alg.bus.U
    clock = Clock(alg.n_steps)
    step, solve, publish = [], [], []
    # a resolved unit's inputs were set from these values at the end of the last step
    preset = {n for n in resolved_units(alg) if not getattr(alg.units[n], "terms", None)}
    for u in alg.entries:
        if u.block:
            solve.append(solve_act(u, Y, U))
            continue
        calls = UnitCalls(u, Y, U, clock.values(), CS=CS)
        step.append(when_due(u, calls.step if u.name in preset else calls.feed_step()))
        publish.append(when_ended(u, calls.publish_act()))
    return assemble(alg, clock, step + solve + publish + resolve_actions(alg, clock), coupling)
