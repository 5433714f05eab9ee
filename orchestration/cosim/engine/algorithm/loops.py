"""The component graph: algebraic loops and the Gauss-Seidel order.

Order rule (documented choice)
------------------------------
Direct feed-through of a component: output ``y`` depends on input ``u`` at
the same communication point when ``u`` is among ``y``'s ModelStructure
``dependencies``; when the attribute is absent, FMI 2.0 (section 2.2.8)
says ``y`` may depend on every input, and we assume so ("assumed" edges).
The Gauss-Seidel order is a topological order of the component graph with an
edge ``A -> B`` for each connection from ``A`` into ``B``. Cycles (feedback)
are broken at a component whose remaining inputs all lack feed-through (a
state-like component such as a mass, which is then stepped first with
inputs held from ``t_n``); ties go to the order of declaration.

Algebraic loops
---------------
A cycle in the variable graph (connection edges plus feed-through edges) is
an algebraic loop. If it closes with declared dependencies alone, it is
certain; otherwise only assumed (what the master does with each:
:mod:`cosim.engine.algorithm.master`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

from cosim.engine.algorithm.bus import Bus
from cosim.engine.structure.system import System

__all__ = ["AlgebraicLoopWarning", "LoopInfo", "find_algebraic_loops", "component_order"]


class AlgebraicLoopWarning(UserWarning):
    """A possible algebraic loop (feed-through only assumed) broken by a one-step delay."""


@dataclass
class LoopInfo:
    """One algebraic loop found in the variable graph."""
    cycle: list[str]                 # closed: first == last
    components: list[str]
    certain: bool                    # closes with declared dependencies alone
    iterated: bool = False

    def __str__(self) -> str:
        return " -> ".join(self.cycle)


def _feedthrough_edges(system: System, slaves: Mapping, bus: Bus):
    """Variable graph: ``{node: {succ: declared?}}`` with nodes ``"comp.var"``."""
    graph: dict[str, dict[str, bool]] = {}
    for target, sources in bus.sources.items():
        for s in sources:
            graph.setdefault(str(s), {})[str(target)] = True
    for name in system.components:
        slave = slaves[name]
        connected = bus.inputs[name]
        for out, deps in slave.feedthrough.items():
            for u in connected:
                if deps is None or u in deps:
                    graph.setdefault(f"{name}.{u}", {})[f"{name}.{out}"] = deps is not None
    return graph


def _sccs(nodes: Sequence[str], succ) -> list[list[str]]:
    """Strongly connected components (iterative Tarjan), in discovery order."""
    index, low, on, stack, out = {}, {}, set(), [], []
    counter = [0]
    for root in nodes:
        if root in index:
            continue
        work = [(root, iter(succ(root)))]
        index[root] = low[root] = counter[0]; counter[0] += 1
        stack.append(root); on.add(root)
        while work:
            v, it = work[-1]
            nxt = next(it, None)
            if nxt is not None:
                if nxt not in index:
                    index[nxt] = low[nxt] = counter[0]; counter[0] += 1
                    stack.append(nxt); on.add(nxt)
                    work.append((nxt, iter(succ(nxt))))
                elif nxt in on:
                    low[v] = min(low[v], index[nxt])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop(); on.discard(w); comp.append(w)
                    if w == v:
                        break
                out.append(comp)
    return out


def _cycle_through(start: str, members: set, succ) -> list[str]:
    """A shortest closed cycle ``start -> ... -> start`` inside ``members`` (BFS)."""
    parent = {start: None}
    queue = [start]
    for v in queue:
        for w in succ(v):
            if w == start:
                path = [v]
                while parent[path[-1]] is not None:
                    path.append(parent[path[-1]])
                return path[::-1] + [start]
            if w in members and w not in parent:
                parent[w] = v
                queue.append(w)
    return [start, start]  # pragma: no cover - start is on a cycle by construction


def find_algebraic_loops(system: System, slaves: Mapping, bus: Bus) -> list[LoopInfo]:
    """Every algebraic loop (cyclic SCC of the variable graph), with one cycle each."""
    graph = _feedthrough_edges(system, slaves, bus)
    order = {n: i for i, n in enumerate(graph)}
    for succs in graph.values():
        for w in succs:
            order.setdefault(w, len(order))
    nodes = sorted(order, key=order.get)
    declared = lambda v: [w for w, d in graph.get(v, {}).items() if d]  # noqa: E731
    certain_sets = [set(c) for c in _sccs(nodes, declared)
                    if len(c) > 1 or c[0] in declared(c[0])]
    loops = []
    for comp in _sccs(nodes, lambda v: list(graph.get(v, {}))):
        if len(comp) == 1 and comp[0] not in graph.get(comp[0], {}):
            continue
        members = set(comp)
        certain = [s for s in certain_sets if s <= members]
        start = min(certain[0] if certain else members, key=order.get)
        succ = declared if certain else (lambda v: list(graph.get(v, {})))
        cycle = _cycle_through(start, certain[0] if certain else members, succ)
        names = sorted({v.partition(".")[0] for v in comp}, key=list(system.components).index)
        loops.append(LoopInfo(cycle, names, bool(certain)))
    return loops


def component_order(names: Sequence[str], edges: Mapping[tuple[str, str], bool]) -> list[str]:
    """Gauss-Seidel order of ``names`` (declaration order breaks ties).

    ``edges[(a, b)]`` is True when the connection ``a -> b`` feeds an input of
    ``b`` with direct feed-through (strong), False otherwise (weak). Kahn's
    algorithm; when every remaining node has a predecessor, the first node
    whose remaining in-edges are all weak goes next (else the one with the
    fewest strong in-edges).
    """
    rank = {n: i for i, n in enumerate(names)}
    preds: dict[str, dict[str, bool]] = {n: {} for n in names}
    for (a, b), strong in edges.items():
        if a != b and a in preds and b in preds:
            preds[b][a] = preds[b].get(a, False) or strong
    order, left = [], list(names)
    while left:
        ready = [n for n in left if not preds[n]]
        if not ready:
            ready = sorted(left, key=lambda n: (sum(preds[n].values()), rank[n]))
        nxt = ready[0]
        order.append(nxt)
        left.remove(nxt)
        for n in left:
            preds[n].pop(nxt, None)
    return order
