"""Pictures and text of a resolved :class:`~cosim.engine.structure.system.System`.

* :func:`to_dot`: Graphviz DOT text (components as boxes, one arrow per pair
  of components listing every ``source -> target`` variable, bonds dashed).
* :func:`draw_png`: the same network drawn with matplotlib alone (no
  Graphviz binary needed): components on a circle, curved arrows labelled
  with the variables they carry.
* :func:`describe_system`: the text of ``cosim inspect TOPOLOGY``.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from pathlib import Path

from cosim.engine.structure.system import Connection, System

__all__ = ["edges", "to_dot", "draw_png", "describe_system"]


def _connection_label(c: Connection, source) -> str:
    lin = ""
    if c.gain != 1.0:
        lin += f" x{c.gain:g}"
    if c.offset != 0.0:
        lin += f" {c.offset:+g}"
    summed = " (sum)" if len(c.sources) > 1 else ""
    return f"{source.variable} -> {c.target.variable}{summed}{lin}"


def edges(system: System) -> "OrderedDict[tuple[str, str], list[str]]":
    """(source component, target component) -> labels ``"var -> var"`` of its connections.

    A summed connection gives one label per source, marked ``(sum)``; gain and
    offset are appended as ``x2 +0.1``.
    """
    out: OrderedDict[tuple[str, str], list[str]] = OrderedDict()
    for c in system.connections:
        for s in c.sources:
            out.setdefault((s.component, c.target.component), []).append(_connection_label(c, s))
    return out


def _q(text: str) -> str:
    """A DOT quoted string; newlines become DOT's centred line breaks (backslash n)."""
    escaped = text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")
    return f'"{escaped}"'


def to_dot(system: System) -> str:
    """DOT text of ``system`` (render with ``dot -Tpng``)."""
    lines = [f"digraph {_q(system.name)} {{", "  rankdir=LR;",
             '  node [shape=box, style=rounded, fontname="Helvetica"];',
             '  edge [fontname="Helvetica", fontsize=9];']
    for name, comp in system.components.items():
        lines.append(f"  {_q(name)} [label={_q(name + chr(10) + Path(comp.fmu).stem)}];")
    for (a, b), labels in edges(system).items():
        lines.append(f"  {_q(a)} -> {_q(b)} [label={_q(chr(10).join(labels))}];")
    for bond in system.bonds:
        lines.append(f"  {_q(bond.effort.component)} -> {_q(bond.flow.component)} "
                     f"[style=dashed, color=red, dir=both, arrowhead=none, arrowtail=none, "
                     f"label={_q('bond ' + bond.name)}, fontcolor=red];")
    lines.append("}")
    return "\n".join(lines) + "\n"


def _positions(names: list[str]) -> dict[str, tuple[float, float]]:
    n = len(names)
    if n == 1:
        return {names[0]: (0.0, 0.0)}
    return {name: (math.cos(math.pi - 2 * math.pi * k / n), math.sin(math.pi - 2 * math.pi * k / n))
            for k, name in enumerate(names)}


def draw_png(system: System, path: str | Path, *, dpi: int = 110) -> Path:
    """Draw the network with matplotlib (Agg) into ``path``; returns ``path``."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    names = list(system.components)
    pos = _positions(names)
    fig = Figure(figsize=(9, 7.5), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    ax.set_axis_off()
    ax.set_xlim(-1.45, 1.45)
    ax.set_ylim(-1.25, 1.25)
    ax.set_title(system.name)
    rad = 0.18
    for (a, b), labels in edges(system).items():
        (x1, y1), (x2, y2) = pos[a], pos[b]
        if a == b:
            ax.annotate("", xy=(x1 + 0.05, y1 + 0.12), xytext=(x1 - 0.05, y1 + 0.12),
                        arrowprops=dict(arrowstyle="-|>", connectionstyle="arc3,rad=-1.5"))
            ax.text(x1, y1 + 0.3, "\n".join(labels), ha="center", fontsize=7, color="tab:blue")
            continue
        ax.annotate("", xy=(x2, y2), xytext=(x1, y1),
                    arrowprops=dict(arrowstyle="-|>", color="0.25", shrinkA=28, shrinkB=28,
                                    connectionstyle=f"arc3,rad={rad}"))
        dx, dy = x2 - x1, y2 - y1
        mx, my = (x1 + x2) / 2 + 0.5 * rad * dy, (y1 + y2) / 2 - 0.5 * rad * dx
        ax.text(mx, my, "\n".join(labels), ha="center", va="center", fontsize=7,
                color="tab:blue", bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none",
                                           alpha=0.8))
    for bond in system.bonds:
        (x1, y1), (x2, y2) = pos[bond.effort.component], pos[bond.flow.component]
        ax.plot([x1, x2], [y1, y2], ls="--", color="tab:red", lw=0.8, zorder=0)
        ax.text(0.7 * x1 + 0.3 * x2, 0.7 * y1 + 0.3 * y2, f"bond {bond.name}", color="tab:red",
                fontsize=7, ha="center", va="center", zorder=2,
                bbox=dict(boxstyle="round,pad=0.1", fc="white", ec="none", alpha=0.8))
    for name in names:
        x, y = pos[name]
        ax.text(x, y, f"{name}\n{Path(system.components[name].fmu).stem}", ha="center",
                va="center", fontsize=10, zorder=3,
                bbox=dict(boxstyle="round,pad=0.4", fc="#e8f0fb", ec="0.2"))
    fig.savefig(path, dpi=dpi)
    return Path(path)


def _variable_lines(comp) -> list[str]:
    from cosim.engine.structure.topology import model_description
    md = model_description(comp.fmu)
    rows = []
    for v in md.modelVariables:
        unit = v.unit or getattr(v.declaredType, "unit", None) or ""
        value = comp.parameters.get(v.name, v.start)
        mark = " (set)" if v.name in comp.parameters else ""
        rows.append((v.name, v.causality, v.variability or "", v.type, unit,
                     "" if value is None else f"{value}{mark}"))
    head = ("variable", "causality", "variability", "type", "unit", "start")
    widths = [max(len(str(r[i])) for r in [head, *rows]) for i in range(len(head))]
    fmt = lambda r: "    " + "  ".join(str(c).ljust(w) for c, w in zip(r, widths)).rstrip()
    return [fmt(head)] + [fmt(r) for r in rows]


def describe_system(system: System) -> str:
    """Components, their variables and parameters, the wiring, bonds and passivity checks."""
    ex = system.experiment
    out = [f"topology {system.name}" + (f" ({system.source})" if system.source else ""),
           f"experiment: start {ex.start:g} s, stop {ex.stop:g} s, base step {ex.step:g} s, "
           f"algorithm {ex.algorithm}",
           f"outputs: every {system.outputs.interval:g} s, "
           + (", ".join(map(str, system.outputs.variables)) or "every output"), ""]
    for name, comp in system.components.items():
        out.append(f"component {name}: {comp.fmu} (step {comp.step:g} s)")
        out += _variable_lines(comp)
        out.append("")
    out.append("connections:")
    for c in system.connections:
        src = " + ".join(map(str, c.sources))
        lin = (f" (gain {c.gain:g}, offset {c.offset:g})" if (c.gain, c.offset) != (1.0, 0.0)
               else "")
        out.append(f"  {src} -> {c.target}{lin}")
    if system.bonds:
        out.append("bonds:")
        for b in system.bonds:
            out.append(f"  {b.name}: effort {b.effort}, flow {b.flow}; own energies "
                       f"{b.effort_energy or '-'} / {b.flow_energy or '-'}")
    if system.passivity:
        out.append("passivity:")
        for p in system.passivity:
            ports = " + ".join(f"{'-' if port.sign < 0 else ''}{port.effort}*{port.flow}"
                               for port in p.ports)
            out.append(f"  {p.name}: int({ports}) dt + e0 >= 0, e0 = {p.e0}")
    return "\n".join(out) + "\n"
