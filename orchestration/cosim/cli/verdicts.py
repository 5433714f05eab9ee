"""How a passivity verdict reads on the console: its line and the hint for an unbounded entry."""

from __future__ import annotations

from cosim.cli.common import fmt

__all__ = ["TAGS", "verdict_line", "hint_line"]

#: The word each verdict starts its line with.
TAGS = {"passive": "PASS", "active": "FAIL", "inconclusive": "INCONCLUSIVE"}


def verdict_line(label: str, p: dict) -> str:
    """``PASS  name.entry: passive: min margin ... J at t = ... s, coupling error <= ... J (e0 ...)``."""
    verdict = p.get("verdict", "inconclusive")
    bound = p.get("residual_bound")
    bound_text = (f"coupling error <= {fmt(bound, '.4e')} J" if bound is not None
                  else "coupling error unbounded")
    return (f"{TAGS.get(verdict, verdict.upper())}  {label}: {verdict}: min margin "
            f"{fmt(p.get('min_margin'), '.4e')} J at t = {fmt(p.get('t_min'), '.6g')} s, "
            f"{bound_text} (e0 = {fmt(p.get('e0'), '.4e')} J)")


def hint_line(p: dict) -> str | None:
    """The one-line hint of an entry without a bound, else None."""
    ports, bonds = p.get("unbonded_ports") or [], p.get("unmeasured_bonds") or []
    if ports:
        return (f"hint: declare a bond on port {', '.join(ports)} (\"bonds\": effort, flow and "
                f"each side's energy output) to bound the coupling error there")
    if bonds:
        return (f"hint: give bond {', '.join(bonds)} an effort_energy or flow_energy output to "
                f"bound its coupling error")
    return None
