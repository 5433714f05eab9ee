"""Direct feed-through outputs at a communication point: ``experiment.feedthrough``.

An output with direct feed-through (ModelStructure ``dependencies``,
:mod:`cosim.engine.algorithm.loops`) depends on the component's inputs at the
same instant. After ``fmi2DoStep`` from ``t_n`` an FMU's outputs at ``t_{n+1}``
are computed from the inputs it stepped with, those of ``t_n``:

``"held"`` (default)
    The master passes them on as the step left them: ``y_{n+1} = g(x_{n+1}, u_n)``.
    Under Jacobi every feed-through path then carries one more step of delay
    than its state-like source; a controller reading a mass's position and
    velocity acts on values one step old, and at a power bond the exchanged
    effort is not the one the effort side integrates its energy with over the
    next step (it sees ``u_{n+1}``). libcosim's fixed-step algorithm does this.
``"resolved"``
    After the step's outputs are published, every component with a feed-through
    output (not a member of an iterated loop block) gets its inputs from the
    bus at ``t_{n+1}`` and its outputs are read again, without a step, in the
    component order (:func:`~cosim.engine.algorithm.loops.component_order`: a
    feed-through chain is resolved from its state-like source on; the order
    puts each such component after the components that feed it when the graph
    has no algebraic loop). So ``y_{n+1} = g(x_{n+1}, u_{n+1})``: what the
    textbook Jacobi scheme exchanges (Kübler & Schiehlen 2000; Gomes et al.,
    "Co-simulation: a survey", ACM Comput. Surv. 51(3), 2018, the Jacobi
    algorithm with feed-through), the values every row of ``results.csv`` and
    the energy books see, and the inputs each component steps with next
    (under Jacobi its next step sets none, unless a coupling corrects one of
    them: they are already set; Gauss-Seidel sets them again, as the
    components before it in the order may have changed them). A slower
    component is resolved when its own step ends. Under Gauss-Seidel a
    component stepped after its sources already published outputs from
    their new values, so there the resolution changes only components whose
    inputs changed after their own step.

The cost per resolved component and step is one ``fmi2GetReal`` more under
Jacobi, one ``fmi2SetReal`` and one ``fmi2GetReal`` under Gauss-Seidel. They are
actions of the master's ``step(n)`` made of the same parts as the rest of the step
(:class:`cosim.engine.algorithm.steps.UnitCalls`): ``"held"`` adds none.
"""

from __future__ import annotations

from cosim.engine.algorithm.steps import UnitCalls, when_ended

__all__ = ["FEEDTHROUGHS", "resolved_units", "resolve_actions"]

#: The values ``experiment.feedthrough`` accepts (the first is the default).
FEEDTHROUGHS = ("held", "resolved")


def _has_feedthrough(unit, connected) -> bool:
    """Unit has an output depending on a connected input (undeclared dependencies: on all)."""
    return any(deps is None or any(u in deps for u in connected)
               for deps in unit.slave.feedthrough.values())


def resolved_units(alg) -> list[str]:
    """Names of the components ``"resolved"`` re-evaluates, in the order they are resolved."""
    if alg.system.experiment.feedthrough != "resolved":
        return []
    return [u.name for u in alg.entries
            if not u.block and alg.bus.inputs[u.name] and _has_feedthrough(u, alg.bus.inputs[u.name])]


def resolve_actions(alg, clock) -> list:
    """Actions ``act(n, t, h)`` at the end of a macro step: every resolved component's inputs
    from ``Y`` and its outputs into ``Y`` (module docstring); none for ``"held"``.

    The inputs are the connection values alone: a coupling's correction
    (:mod:`cosim.engine.algorithm.coupling`) belongs to the next step's feed.
    """
    names = set(resolved_units(alg))
    Y, U = alg.bus.Y, alg.bus.U
    return [when_ended(u, UnitCalls(u, Y, U, clock.values(), corrected=False).feed_publish())
            for u in alg.entries if not u.block and u.name in names]
