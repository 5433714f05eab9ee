"""How a passivity verdict reads on the console: its headline, its details, the hint for an
unbounded entry; and printing that a closed stdout does not turn into a failure."""

from __future__ import annotations

import os
import sys

from cosim.cli.common import fmt

__all__ = ["TAGS", "headline", "verdict_line", "hint_line", "say", "flush_stdout"]

#: The word each verdict starts its line with.
TAGS = {"passive": "PASS", "active": "FAIL", "inconclusive": "INCONCLUSIVE"}


def _signed(x) -> str:
    return fmt(x, "+.4e")


def headline(p: dict) -> str:
    """``passive: least margin in [+L, +U] J (signed: ...)``: the verdict and the interval that
    holds the least margin of every account of the co-simulation (docs/passivity.md)."""
    verdict = p.get("verdict", "inconclusive")
    lo, up = p.get("margin_lower"), p.get("margin_upper")
    if lo is None or up is None:
        return f"{verdict}: least margin not bounded (coupling error unbounded)"
    return (f"{verdict}: least margin in [{_signed(lo)}, {_signed(up)}] J (signed: passive needs "
            f"the lower end >= 0, active the upper end < 0)")


def verdict_line(label: str, p: dict) -> str:
    """The headline and, on a second line, the bus account's least margin and its time ``t_min``,
    the coupling error bound and ``e0``."""
    verdict = p.get("verdict", "inconclusive")
    bound = p.get("residual_bound")
    bound_text = (f"coupling error <= {fmt(bound, '.4e')} J either way" if bound is not None
                  else "coupling error unbounded")
    return (f"{TAGS.get(verdict, verdict.upper())}  {label}: {headline(p)}\n"
            f"  least margin of the bus account {_signed(p.get('min_margin'))} J at "
            f"t = {fmt(p.get('t_min'), '.6g')} s (t_min), {bound_text}, "
            f"e0 = {fmt(p.get('e0'), '.4e')} J")


def hint_line(p: dict, candidates: dict | None = None) -> str | None:
    """The one-line hint of an entry without a bound, else None. ``candidates``: bond -> the
    outputs in J of its components, named in the hint."""
    ports, bonds = p.get("unbonded_ports") or [], p.get("unmeasured_bonds") or []
    if ports:
        return (f"hint: declare a bond on port {', '.join(ports)} (\"bonds\": effort, flow and "
                f"each side's energy output) to bound the coupling error there")
    if bonds:
        named = [f"{b} ({', '.join(candidates[b])})" for b in bonds if (candidates or {}).get(b)]
        found = f"; outputs in J there: {'; '.join(named)}" if named else ""
        return (f"hint: give bond {', '.join(bonds)} an effort_energy or flow_energy output to "
                f"bound its coupling error{found}")
    return None


def _stdout_closed() -> None:
    """The reader of stdout went away (``| head -1``): the rest goes to /dev/null."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        sys.stdout = open(os.devnull, "w", encoding="utf-8")
    finally:
        os.close(devnull)


def say(text: str) -> None:
    """``print(text)``; a closed stdout only stops the printing (the checks, their exit code
    and their JUnit report are what they would have been)."""
    try:
        print(text)
    except BrokenPipeError:
        _stdout_closed()


def flush_stdout() -> None:
    """Flush stdout before the exit code is returned; a closed one is not an error."""
    try:
        sys.stdout.flush()
    except BrokenPipeError:
        _stdout_closed()
