"""Units as physical dimensions: what an FMU's declared unit says a variable is.

A dimension is the tuple of SI base-unit exponents ``(kg, m, s, A, K, mol, cd)``; a radian
is a number (``N.m x rad/s`` is a power). A variable's dimension comes from the FMU's
``UnitDefinitions`` (``<BaseUnit kg="1" m="2" s="-2"/>``) when its unit is defined there,
else from the unit's text: symbols (``N``, ``J``, ``W``, ``V``, ``A``, ``Pa``, ``Hz``, ``rad``,
the SI base units, with SI prefixes: ``mm``, ``kJ``), joined by ``.`` or ``*`` (product) and
``/`` (quotient), each with an integer exponent (``m2``, ``s-2``, ``m^2``). A unit it cannot
read (``degC``, a tool's own name) and an undeclared one give None: nothing is checked.

The energy books need two laws of the declared units (docs/passivity.md): a side's energy
output is an energy (J), and a port's effort times its flow is a power (W). The factor of a
unit (``kJ``, ``mm``) is not checked, only its dimension.
"""

from __future__ import annotations

import re
from typing import Iterable, Mapping

__all__ = ["BASE", "ENERGY", "POWER", "parse", "definitions", "dimension", "product", "text", "unit_of",
           "energy_outputs", "physical_inputs"]

#: The SI base units, in the order of a dimension's exponents.
BASE = ("kg", "m", "s", "A", "K", "mol", "cd")

Dim = tuple[int, ...]


def _d(kg=0, m=0, s=0, A=0, K=0, mol=0, cd=0) -> Dim:
    return (kg, m, s, A, K, mol, cd)


NUMBER = _d()
ENERGY = _d(kg=1, m=2, s=-2)
POWER = _d(kg=1, m=2, s=-3)

_SYMBOLS: dict[str, Dim] = {
    "1": NUMBER, "rad": NUMBER, "sr": NUMBER, "deg": NUMBER, "%": NUMBER,
    "kg": _d(kg=1), "g": _d(kg=1), "m": _d(m=1), "s": _d(s=1), "A": _d(A=1), "K": _d(K=1),
    "mol": _d(mol=1), "cd": _d(cd=1), "min": _d(s=1), "h": _d(s=1),
    "N": _d(kg=1, m=1, s=-2), "J": ENERGY, "Wh": ENERGY, "eV": ENERGY, "W": POWER,
    "Pa": _d(kg=1, m=-1, s=-2), "bar": _d(kg=1, m=-1, s=-2), "Hz": _d(s=-1), "rpm": _d(s=-1),
    "C": _d(s=1, A=1), "V": _d(kg=1, m=2, s=-3, A=-1), "Ohm": _d(kg=1, m=2, s=-3, A=-2),
    "ohm": _d(kg=1, m=2, s=-3, A=-2), "F": _d(kg=-1, m=-2, s=4, A=2),
    "H": _d(kg=1, m=2, s=-2, A=-2), "T": _d(kg=1, s=-2, A=-1), "Wb": _d(kg=1, m=2, s=-2, A=-1),
    "l": _d(m=3), "L": _d(m=3),
}
_PREFIXES = ("da", "Y", "Z", "E", "P", "T", "G", "M", "k", "h", "d", "c", "m", "u", "µ", "n",
             "p", "f", "a")
_TOKEN = re.compile(r"^([A-Za-zµ%]+|1)(?:\^|\*\*)?\(?(-?\d+)?\)?$")


def _symbol(name: str) -> Dim | None:
    if name in _SYMBOLS:
        return _SYMBOLS[name]
    for prefix in _PREFIXES:
        rest = name[len(prefix):]
        if name.startswith(prefix) and rest in _SYMBOLS and rest not in ("1", "%", "kg"):
            return _SYMBOLS[rest]
    return None


def _scaled(d: Dim, k: int) -> Dim:
    return tuple(x * k for x in d)


def product(a: Dim, b: Dim) -> Dim:
    """The dimension of a product of quantities of dimensions ``a`` and ``b``."""
    return tuple(x + y for x, y in zip(a, b))


def parse(unit: str) -> Dim | None:
    """The dimension of a unit's text (module docstring); None when it cannot be read."""
    text = unit.strip().replace("·", ".").replace(" ", ".")
    if not text:
        return None
    parts = text.split("/")
    out = NUMBER
    for i, part in enumerate(parts):
        for token in (t for t in re.split(r"[.*]", part.strip("()")) if t):
            m = _TOKEN.match(token)
            if m is None:
                return None
            d = _symbol(m.group(1))
            if d is None:
                return None
            k = int(m.group(2)) if m.group(2) else 1
            out = product(out, _scaled(d, k if i == 0 else -k))
    return out


def definitions(md) -> dict[str, Dim]:
    """Unit name -> dimension of the ``UnitDefinitions`` of an fmpy model description that
    give a ``BaseUnit`` (radians dropped)."""
    out = {}
    for unit in getattr(md, "unitDefinitions", None) or ():
        base = getattr(unit, "baseUnit", None)
        if base is not None:
            out[unit.name] = tuple(int(getattr(base, b, 0) or 0) for b in BASE)
    return out


def unit_of(var) -> str | None:
    """A variable's declared unit (its own, else its declared type's), None without one."""
    if getattr(var, "unit", None):
        return var.unit
    return getattr(getattr(var, "declaredType", None), "unit", None) or None


def dimension(var, defined: Mapping[str, Dim] | None = None) -> Dim | None:
    """The dimension of a variable's declared unit: from the FMU's definitions (``defined``,
    :func:`definitions`) when it is there, else from its text; None when undeclared or not read."""
    unit = unit_of(var)
    if unit is None:
        return None
    if defined and unit in defined:
        return defined[unit]
    return parse(unit)


def text(d: Dim) -> str:
    """``kg.m2/s2``: a dimension in SI base units (``1`` for a number)."""
    up = [f"{b}{k if k != 1 else ''}" for b, k in zip(BASE, d) if k > 0]
    down = [f"{b}{-k if k != -1 else ''}" for b, k in zip(BASE, d) if k < 0]
    return (".".join(up) or "1") + (f"/{'.'.join(down)}" if down else "")


def energy_outputs(variables: Mapping, defined: Mapping[str, Dim] | None = None) -> list[str]:
    """The names of the Real outputs of one FMU (``name -> variable``) declared as energies."""
    return [name for name, v in variables.items()
            if getattr(v, "causality", None) == "output" and getattr(v, "type", None) == "Real"
            and dimension(v, defined) == ENERGY]


def physical_inputs(variables: Mapping, defined: Mapping[str, Dim] | None = None) -> Iterable[str]:
    """The names of the Real inputs of one FMU declared with a physical unit (not a number):
    left unconnected, each holds its start value over the run and changes the physics."""
    for name, v in variables.items():
        if getattr(v, "causality", None) == "input" and getattr(v, "type", None) == "Real":
            d = dimension(v, defined)
            if d is not None and d != NUMBER:
                yield name
