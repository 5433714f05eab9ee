"""The coupling rules of a macro step, written once as source templates.

Each master algorithm is one generated ``step(n)`` per system
(:func:`~cosim.engine.algorithm.gauss_seidel.compile_gauss_seidel`,
:func:`~cosim.engine.algorithm.jacobi.compile_jacobi`; :func:`generate`), and
for a variable macro step (:mod:`~cosim.engine.algorithm.ecco`) the same body
as ``step_at(t, h)`` beside it: the algorithm only arranges the parts made
here, and there is no other implementation of them.

* A connection's value (:func:`connection_value`): a copy passes ``Y[y]`` on
  as it is; any other connection is ``gain * (0.0 + Y[y1] + Y[y2] ...) +
  offset``, summed left to right (when ``gain == 1`` and ``offset == 0`` the
  product and the sum are left out: they would not change a bit, the sum
  starting at ``+0.0`` is never ``-0.0``). The same text writes an input
  (:func:`transfer_lines`) and measures a loop block's residual
  (:func:`compile_residual`).
* A unit's feed and step (:func:`feed_lines`): its inputs from ``Y``, then
  ``fmi2SetReal``, ``fmi2DoStep`` over ``h`` or, for a unit of ``m`` base
  steps, over ``min(m, N - n) * h`` (the last step cut at ``stop``; the unit's
  ``end`` set to ``n + min(m, N - n)``); its publish (:func:`publish_lines`):
  ``fmi2GetReal`` into ``Y``. A unit steps at the steps ``n`` with
  ``n % m == 0`` (:func:`when_due`); a slower unit's outputs are published
  when the base clock reaches the end of its step (:func:`when_ended`, used
  by Jacobi). A loop block's sweeps and the initial feed of each unit are
  made of the same parts (:func:`compile_sweep`).

Two spellings of the same calls, chosen per unit: a Real-only FMU is called
through its untyped ctypes functions (:meth:`FMUSlave.raw_real_calls`, every
index, array, pointer and handle bound at generation time, the same status
checks and :class:`~cosim.engine.errors.FMUError` as the slave's methods, and
``slave.time`` kept); any other slave (Integer or Boolean exchange, a test
double) through its ``set_inputs`` / ``do_step`` / ``get_outputs``.
"""

from __future__ import annotations

import ctypes
import math
from typing import Callable, NamedTuple

from cosim.engine.structure.timegrid import end_time

__all__ = ["number", "connection_value", "transfer_lines", "compile_residual",
           "input_lines", "step_lines", "feed_lines", "publish_lines", "solve_lines",
           "compile_sweep", "when_due", "when_ended", "Steps", "generate"]

_PAD = "    "


def number(x: float, env: dict, name: str) -> str:
    """Source text of the float ``x``: its repr when that reads back exactly, else a name."""
    if math.isfinite(x):
        return repr(float(x))
    env[name] = x
    return name


def connection_value(source, env: dict, key: str) -> str:
    """Source text of the value a connection gives from ``Y`` (module docstring).

    ``source`` is a copy ``(u, y)`` or a general connection ``(u, (y, ...),
    gain, offset)`` of :attr:`cosim.engine.algorithm.bus.Bus.transfers`;
    non-finite gains or offsets are bound in ``env`` under names made from ``key``.
    """
    if len(source) == 2:
        return f"Y[{source[1]}]"
    _, ys, g, o = source
    s = "(0.0" + "".join(f" + Y[{yi}]" for yi in ys) + ")"
    if g == 1.0 and o == 0.0 and str(o) == "0.0":
        return s
    return f"{number(g, env, f'g{key}')} * {s} + {number(o, env, f'o{key}')}"


def transfer_lines(copies, general, env: dict, key: str, terms=None) -> list[str]:
    """``U[u] = <connection value>`` for every input of a unit: copies first, then the rest;
    ``terms`` (``{u: text}``) adds a coupling correction to an input's value."""
    terms = terms or {}
    return [f"U[{c[0]}] = {connection_value(c, env, f'{key}_{j}')}{terms.get(c[0], '')}"
            for j, c in enumerate((*copies, *general))]


def _compile(source: str, env: dict, name: str, label: str):
    label = label.replace("\x00", "\\x00")        # a system name is data: it may hold a NUL
    exec(compile(source, f"<cosim {label}>", "exec"), env)  # noqa: S102 - the engine's own plans
    fn = env[name]
    fn.source = source
    return fn


def compile_residual(copies, general, label: str = "residual"):
    """``residual(Y, U)``: the largest ``|v - U[u]| / max(1, |v|)`` over the given inputs,
    ``v`` the value their connections give from ``Y`` now (0.0 for none; NaN is skipped)."""
    env: dict = {}
    body = ["r = 0.0"]
    for j, c in enumerate((*copies, *general)):
        body += [f"v = {connection_value(c, env, f'r_{j}')}",
                 f"d = abs(v - U[{c[0]}]) / max(1.0, abs(v))",
                 "if d > r:",
                 f"{_PAD}r = d"]
    body.append("return r")
    return _compile("def residual(Y, U):\n" + "".join(f"{_PAD}{b}\n" for b in body),
                    env, "residual", label)


def indent(lines: list[str], level: int = 1) -> list[str]:
    """``lines`` indented by ``level`` steps."""
    return [_PAD * level + line for line in lines]


def when_due(unit, lines: list[str]) -> list[str]:
    """``lines`` run at the steps ``n`` where a unit of ``m`` base steps steps (``n % m == 0``)."""
    return lines if unit.m == 1 or not lines else [f"if n % {unit.m} == 0:"] + indent(lines)


def when_ended(unit, k: int, lines: list[str]) -> list[str]:
    """``lines`` run when unit ``k``'s step ends at ``t_{n+1}`` (every step for ``m == 1``)."""
    return lines if unit.m == 1 or not lines else [f"if u{k}.end == n + 1:"] + indent(lines)


def _raw_calls(unit):
    """:meth:`FMUSlave.raw_real_calls` of the unit's slave, None for other slaves."""
    raw = getattr(unit.slave, "raw_real_calls", None)
    return raw() if raw is not None else None


def _bind(unit, k: int, env: dict):
    """Bind unit ``k``'s calls in ``env``; its raw-call tuple, or None (method calls)."""
    raw = _raw_calls(unit)
    env.update({f"u{k}": unit, f"s{k}": unit.slave})
    if raw is None:
        env.update({f"set_inputs{k}": unit.set_inputs, f"do_step{k}": unit.do_step,
                    f"get_outputs{k}": unit.get_outputs})
        return None
    c, fset, n_in, vin, pin, fstep, noset, fget, n_out, vout, pout, fail = raw
    env.update({f"c{k}": c, f"set{k}": fset, f"vin{k}": vin, f"pin{k}": pin, f"nin{k}": n_in,
                f"dostep{k}": fstep, f"noset{k}": noset, f"get{k}": fget, f"vout{k}": vout,
                f"pout{k}": pout, f"nout{k}": n_out, f"fail{k}": fail})
    return raw


def _checked(call: str, k: int, function: str, time: str) -> list[str]:
    return [f"st = {call}", "if st > 1:", f"{_PAD}raise fail{k}('{function}', st, {time})"]


def input_lines(unit, k: int, env: dict, corrected: bool = True) -> list[str]:
    """Unit ``k``'s inputs from ``Y`` and ``fmi2SetReal`` (binds its calls in ``env``);
    ``corrected``: with the coupling's correction terms of its inputs (:attr:`Unit.terms`)."""
    raw = _bind(unit, k, env)
    lines = transfer_lines(unit.copies, unit.general, env, str(k),
                           getattr(unit, "terms", None) if corrected else None)
    if raw is None:
        lines.append(f"set_inputs{k}()")
    elif raw[2].value:
        lines += _checked(f"set{k}(c{k}, vin{k}, nin{k}, pin{k})", k, "fmi2SetReal", f"s{k}.time")
    return lines


def step_lines(unit, k: int, env: dict) -> list[str]:
    """Unit ``k``'s ``fmi2DoStep`` from ``t`` (after :func:`input_lines` bound its calls).

    The raw call takes the time from the shared ``c_double`` ``tv`` and the
    step size from ``hv`` (or, for a unit of ``m`` base steps, ``hkv``).
    """
    raw = f"do_step{k}" not in env
    slow = unit.m != 1
    lines = []
    if slow:
        lines += ["kk = N - n", f"if kk > {unit.m}:", f"{_PAD}kk = {unit.m}", "hk = kk * h"]
        lines += ["hkv.value = hk"] if raw else []
    hk, hv = ("hk", "hkv") if slow else ("h", "hv")
    if raw:   # a refused step: the slave's step_refused raises, or notes a completed stop
        lines += [f"st = dostep{k}(c{k}, tv, {hv}, noset{k})", "if st > 1:",
                  f"{_PAD}s{k}.step_refused(st, t, {hk})", f"s{k}.time = t + {hk}"]
    else:
        lines.append(f"do_step{k}(t, {hk})")
    if slow:
        lines.append(f"u{k}.end = n + kk")
    return lines


def feed_lines(unit, k: int, env: dict) -> list[str]:
    """:func:`input_lines` then :func:`step_lines`: feed unit ``k`` and step it."""
    return input_lines(unit, k, env) + step_lines(unit, k, env)


def publish_lines(unit, k: int, env: dict) -> list[str]:
    """Unit ``k``'s ``fmi2GetReal`` into ``Y`` (after :func:`feed_lines` bound its calls)."""
    if f"get_outputs{k}" in env:
        return [f"get_outputs{k}()"]
    if env[f"nout{k}"].value:
        return _checked(f"get{k}(c{k}, vout{k}, nout{k}, pout{k})", k, "fmi2GetReal", f"s{k}.time")
    return []


def solve_lines(block, k: int, env: dict) -> list[str]:
    """A loop block's fixed-point iteration over the macro step (:meth:`LoopBlock.solve`)."""
    env[f"solve{k}"] = block.solve
    return [f"solve{k}(Y, U, t, h)"]


def compile_sweep(units, jacobi: bool, stepping: bool, label: str = "sweep"):
    """``sweep(Y, U, t, h)``: one sweep of a loop block's units (all of one base step).

    ``stepping``: each unit is fed and stepped over ``h`` from ``t`` and
    publishes right after its step, or (``jacobi``) all publish after the
    last step; otherwise (initialisation) each is fed and publishes, no step.
    """
    env: dict = {"tv": ctypes.c_double(), "hv": ctypes.c_double()}
    body, last = (["tv.value = t", "hv.value = h"] if stepping else []), []
    for k, u in enumerate(units):
        body += input_lines(u, k, env) + (step_lines(u, k, env) if stepping else [])
        (last if stepping and jacobi else body).extend(publish_lines(u, k, env))
    body += last
    return _compile("def sweep(Y, U, t, h):\n" + "".join(f"{_PAD}{b}\n" for b in body or ["pass"]),
                    env, "sweep", label)


class Steps(NamedTuple):
    """The generated macro steps of one system (:func:`generate`), compiled from one source.

    Attributes
    ----------
    step : callable
        ``step(n)``: the fixed step from ``t_n = start + n * h`` to ``t_{n+1}`` (``h``
        ``experiment.step``, s).
    step_at : callable or None
        ``step_at(t, h)``: the same body from ``t`` over ``h`` (s), for a variable macro
        step (:mod:`cosim.engine.algorithm.ecco`); None unless asked for.
    source : str
        The one generated source of ``step``, ``step_at`` and the ``"passive"`` redo's ``body(n)``.
    """
    step: Callable[[int], None]
    step_at: Callable[[float, float], None] | None
    source: str


def generate(alg, body: list[str], env: dict, coupling=([], [])) -> Steps:
    """Compile ``def step(n)`` with ``body`` in ``env`` plus the shared names: ``t_n`` as
    ``t`` (and in ``tv``), ``h``, ``N``, the bus ``Y`` and ``U``; ``coupling``: the
    coupling's lines at ``t_n`` and at ``t_{n+1}``
    (:func:`cosim.engine.algorithm.coupling.coupling_lines`) around ``body``; with a third
    item true, ``body`` alone is also compiled as ``body(n)`` in ``env`` (a coupling that
    redoes the step).

    With ``experiment.step_to_grid`` the step from ``t_n`` is ``t_(n+1) - t_n`` (both from
    ``n``; fmpy's ``simulate_fmu`` steps so), in ``h`` and ``hv`` per step, instead of
    ``experiment.step``: the two differ in the last bit at some ``n``; the last step ends
    at :func:`~cosim.engine.structure.timegrid.end_time` (``stop`` when it is off the grid).

    For an algorithm of variable step (``alg.variable_step``) the same lines are also
    compiled as ``def step_at(t, h)``: ``t`` and ``h`` (s) are its arguments, and the raw
    ``fmi2DoStep`` takes the step from a ``c_double`` of its own, ``hv_at``, set per call
    (``step(n)``'s ``hv`` holds ``experiment.step``, set once here, so the fixed step makes
    no extra work). Only for lines that do not depend on ``n``: every unit at the base
    step and no coupling that redoes the step (else ``ValueError``).
    """
    redo = len(coupling) > 2 and coupling[2]
    variable = alg.variable_step
    if variable and (redo or any(u.m != 1 for u in alg.units.values())):
        raise ValueError(f"{alg.name}: a variable macro step needs every component at the base "
                         f"step and a coupling that does not redo the step")
    head = ["    t = start + n * h", "    tv.value = t"]
    if getattr(alg.system.experiment, "step_to_grid", False):   # h_n = t_(n+1) - t_n
        head = ["    t = start + n * h0", "    tv.value = t",
                "    h = (start + (n + 1) * h0 if n + 1 < N else t_end) - t", "    hv.value = h"]
        env["t_end"] = end_time(alg.system.experiment, alg.n_steps)
    lines = coupling[0] + body + coupling[1]
    env.update({"start": alg.start, "h": alg.h, "h0": alg.h, "N": alg.n_steps, "Y": alg.bus.Y,
                "U": alg.bus.U, "tv": ctypes.c_double(), "hv": ctypes.c_double(alg.h),
                "hkv": ctypes.c_double()})
    source = ["def step(n):"] + head + indent(lines)
    if redo:
        source += ["def body(n):"] + head + indent(body)
    if variable:
        env["hv_at"] = ctypes.c_double()
        source += ["def step_at(t, h):", "    tv.value = t", "    hv = hv_at",
                   "    hv.value = h"] + indent(lines)
    step = _compile("\n".join(source) + "\n", env, "step", f"{alg.name} step of {alg.system.name}")
    step_at = env["step_at"] if variable else None
    return Steps(step, step_at, step.source)
