"""Load and validate a ``topology.json`` into a :class:`cosim.engine.structure.system.System`.

The file format is specified by ``cosim/schema/topology.schema.json`` and
documented in ``docs/topology.md``. Loading runs the JSON Schema and then the
semantic checks below, and reports *every* problem at once in a
:class:`TopologyError` (a list of :class:`Problem`, each with the file, a JSON
path such as ``$.connections[3].to``, a message and, where it fits, a
did-you-mean suggestion):

* JSON syntax (line and column), schema violations, unknown keys;
* non-finite numbers anywhere (``NaN``, ``Infinity``, ``-Infinity`` and
  literals beyond the double range such as ``1e309``, which JSON readers
  turn into infinity): an ``e0``, gain, offset, step, stop, tolerance or
  parameter that is not a finite number is refused at its JSON path;
* components: unknown built-in FMU, missing ``.fmu`` file, unreadable or
  non-FMI-2.0-co-simulation model description;
* parameters (in the file or from ``--set comp.var=value``): unknown
  variable, a variable that is not a parameter, wrong value type, value
  outside the declared ``min``/``max``;
* experiment: ``stop <= start``, non-finite or non-positive times and steps
  (``NaN``, ``Infinity``, ``--stop inf``), a component step that is not an
  integer multiple of the base step (the smallest component step), an output
  interval that is not a multiple of it, a run ``stop - start`` that is not a
  whole number of base steps, ``--duration`` and ``--stop`` that disagree,
  more base steps than
  :data:`MAX_STEPS` (``--max-steps N`` raises the bound), unknown algorithm;
* connections: unknown component or variable, a ``from`` that is not an
  output, a ``to`` that is not an input, an input fed twice, type mismatch,
  declared unit mismatch;
* bonds, passivity ports, ``e0`` expressions and recorded outputs: unknown
  variables, non-Real variables, expressions that do not parse or whose
  constant value cannot be computed (``1/0``, ``9**9**9``); where the FMUs
  declare units (:mod:`cosim.engine.structure.dimensions`), a bond's or port's
  effort x flow that is not a power, a bond's energy output that is not an
  energy (the component's outputs in J suggested);
* FMU archives: unsafe member names and expanded sizes above the cap
  (:mod:`cosim.engine.archive`).

Time handling (libcosim style): ``experiment.step`` is the default
communication step of every component; a component may set its own ``step``.
The run's base step (``System.experiment.step``) is the smallest component
step, and every component step must be an integer multiple of it. A
``step=`` override (``cosim run --step H``) rescales every component step by
``H / experiment.step``, so multi-rate ratios are kept; the file's
``outputs.interval`` is kept when it is an integer multiple of the new base
step, else rescaled by the same factor (its ratio to the step kept). An
``interval=`` override (``--interval``) replaces it and must be a multiple of
the base step. ``begin=`` (``-b``) replaces ``experiment.start`` t0 and
``duration=`` (``-d``) sets ``stop = t0 + duration``; time is t0 + n*h.
All overrides travel as one :class:`~cosim.engine.structure.overrides.Overrides`.
"""

from __future__ import annotations

import difflib
import json
import math
from dataclasses import dataclass, field
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any, Iterable, Sequence

from cosim.engine import archive
from cosim.engine.algorithm.algorithms import ALGORITHMS
from cosim.engine.algorithm.coupling import COUPLINGS
from cosim.engine.algorithm.feedthrough import FEEDTHROUGHS
from cosim.engine.catalog import catalog
from cosim.engine.fmi import choices
from cosim.engine.fmi.importer import INT_RANGES, SCALAR_TYPES, engine_variables, interface_problem
from cosim.engine.structure import dimensions, expr
from cosim.engine.structure.system import (Bond, Component, Connection, Experiment, OutputSpec, PassivitySpec,
                     Port, System, VarRef)
from cosim.engine.structure.overrides import Overrides
from cosim.engine.structure.timegrid import REL_TOL, integer_multiple

__all__ = ["Problem", "TopologyError", "ALGORITHMS", "load_topology", "load_document", "read_topology",
           "load_schema",
           "shipped_topologies", "resolve_topology", "model_description", "parse_set",
           "SCHEMA_VERSION_URI", "did_you_mean", "number_or_text", "MAX_STEPS", "MAX_JSON_DEPTH",
           "parse_json", "unconnected_inputs", "energy_candidates"]

SCHEMA_VERSION_URI = "https://json-schema.org/draft/2020-12/schema"
#: Most base steps a run may have unless ``max_steps`` (``--max-steps N``) allows more:
#: 1e8 steps of a six-FMU system take about an hour and write about 30 GB of CSV.
MAX_STEPS = 10**8
_INT32 = (-2**31, 2**31 - 1)   # the range of an FMI 2.0 Integer (fmi2Integer is a C int)
_DOUBLE_MAX = 1.7976931348623157e308


# --------------------------------------------------------------------------- problems
@dataclass(frozen=True)
class Problem:
    """One problem found in a topology.

    Attributes
    ----------
    path : str
        JSON path of the offending value (``$.connections[3].to``), or the
        command-line option (``--set joint.k=1``, ``--step``).
    message : str
        What is wrong, naming the variable or parameter.
    file : str or None
        The topology file (``None`` for command-line problems).
    suggestion : str or None
        The likely fix, e.g. ``did you mean plant.x?``.
    """

    path: str
    message: str
    file: str | None = None
    suggestion: str | None = None

    def __str__(self) -> str:
        where = f"{self.file}: " if self.file else "command line: " if self.path.startswith("--") else ""
        hint = f" ({self.suggestion})" if self.suggestion else ""
        return f"{where}{self.path}: {self.message}{hint}"


class TopologyError(Exception):
    """A topology with problems; ``problems`` lists all of them."""

    def __init__(self, problems: Sequence[Problem]):
        self.problems = list(problems)
        n = len(self.problems)
        lines = "\n".join(f"  {p}" for p in self.problems)
        super().__init__(f"{n} problem{'s' if n != 1 else ''} in topology:\n{lines}")


# --------------------------------------------------------------------------- resources
def load_schema() -> dict:
    """The topology JSON Schema (draft 2020-12) as a dict."""
    text = resources.files("cosim.engine.structure").joinpath("schema/topology.schema.json").read_text("utf-8")
    return json.loads(text)


def shipped_topologies() -> dict[str, Path]:
    """Named topologies of the installed catalogs: name -> path (``cosim run figure5``)."""
    return catalog().topologies()


def resolve_topology(name_or_path: str | Path) -> Path:
    """An existing file path, else a shipped topology name (``figure5`` or ``figure5.json``).

    Raises
    ------
    TopologyError
        When neither exists, with a did-you-mean among the shipped names.
    """
    path = Path(name_or_path)
    try:
        if path.is_file():
            return path
    except OSError as exc:     # a name longer than the file system allows, a loop, ...
        raise TopologyError([Problem("$", f"cannot use this path: {exc.strerror}",
                                     _short_path(name_or_path))]) from None
    shipped = shipped_topologies()
    stem = path.name[:-5] if path.name.endswith(".json") else path.name
    if str(path.parent) in ("", ".") and stem in shipped:
        return shipped[stem]
    hint = did_you_mean(stem, shipped)
    raise TopologyError([Problem("$", f"no topology file {str(name_or_path)!r} and no shipped "
                                 f"topology of that name (shipped: {', '.join(shipped)})",
                                 str(name_or_path), hint)])


@lru_cache(maxsize=64)
def _read_md(path: str, mtime_ns: int, size: int):
    import fmpy
    return fmpy.read_model_description(path, validate=False)


def model_description(path: str | Path):
    """fmpy's ``ModelDescription`` of an .fmu, cached by path, mtime and size."""
    p = Path(path).resolve()
    st = p.stat()
    return _read_md(str(p), st.st_mtime_ns, st.st_size)


# --------------------------------------------------------------------------- helpers
def did_you_mean(word: str, candidates: Iterable[str], prefix: str = "") -> str | None:
    """``"did you mean <prefix><match>?"`` for the candidates closest to ``word``
    (a case-only difference first, then spelling); None when none is close."""
    cands = list(candidates)
    lower = {c.lower(): c for c in cands}
    if word.lower() in lower and lower[word.lower()] != word:
        return f"did you mean {prefix}{lower[word.lower()]}?"
    close = difflib.get_close_matches(word, cands, n=3, cutoff=0.5)
    if not close:
        return None
    return "did you mean " + " or ".join(f"{prefix}{c}" for c in close) + "?"


def _short_path(path) -> str:
    """A path for a message: long ones cut in the middle."""
    text = str(path)
    return text if len(text) <= 120 else f"{text[:60]}...{text[-40:]} ({len(text)} characters)"


def _finite(x: Any) -> bool:
    """A JSON number that is a finite double (not NaN, not +-Infinity, not a bool)."""
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        return False
    try:
        return math.isfinite(x)
    except OverflowError:          # an integer beyond the double range
        return False


def _multiples_hint(value: float, base: float) -> str | None:
    """``use A or B``: the multiples of ``base`` around ``value`` (None when out of range)."""
    ratio = value / base
    if not (math.isfinite(ratio) and ratio < 1e15):
        return None
    n = max(1, math.floor(ratio))
    return f"use {_fmt(n * base)} or {_fmt((n + 1) * base)}"


def _fmt(x: float) -> str:
    return f"{x:.10g}"


def _jsonpath(parts: Iterable[Any]) -> str:
    out = "$"
    for part in parts:
        if isinstance(part, int):
            out += f"[{part}]"
        elif isinstance(part, str) and part.isidentifier():
            out += f".{part}"
        else:
            out += f"[{json.dumps(part)}]"
    return out


@dataclass
class _FmuInfo:
    path: Path
    variables: dict  # name -> fmpy ScalarVariable
    allowed: dict = field(default_factory=dict)  # String variable -> its allowed values
    units: dict = field(default_factory=dict)    # unit name -> dimension (dimensions.definitions)


@dataclass
class _Context:
    doc: dict
    file: str | None         # None: a dict given in Python
    base_dir: Path
    problems: list[Problem] = field(default_factory=list)
    schema_paths: set[str] = field(default_factory=set)   # reported by the schema already
    fmus: dict[str, _FmuInfo | None] = field(default_factory=dict)  # None: failed to load

    def add(self, path: str, message: str, suggestion: str | None = None,
            command_line: bool = False) -> None:
        if path in self.schema_paths:
            return
        self.problems.append(Problem(path, message, None if command_line else self.file, suggestion))

    def items(self, key: str) -> list:
        value = self.doc.get(key, [])
        return value if isinstance(value, list) else []

    def components(self) -> dict:
        value = self.doc.get("components", {})
        return value if isinstance(value, dict) else {}

    # -- variables --------------------------------------------------------------------
    def variable(self, text: Any, path: str, prefer: Sequence[str] = ()):
        """(VarRef, ScalarVariable) for ``comp.var``; None (and a problem) when unknown.

        ``prefer`` lists causalities whose names come first in suggestions.
        Returns None silently when the component's FMU failed to load (already reported).
        """
        if not isinstance(text, str):
            return None
        try:
            ref = VarRef.parse(text)
        except ValueError:
            self.add(path, f"{text!r} is not of the form component.variable")
            return None
        if ref.component not in self.components():
            self.add(path, f"unknown component {ref.component!r} in {text!r}",
                     did_you_mean(ref.component, self.components()))
            return None
        info = self.fmus.get(ref.component)
        if info is None:
            return None
        var = info.variables.get(ref.variable)
        if var is None:
            self.add(path, f"unknown variable {text!r}: the FMU {info.path.name} has no "
                     f"variable {ref.variable!r}", self._suggest_var(ref, info, prefer))
            return None
        return ref, var

    @staticmethod
    def _suggest_var(ref: VarRef, info: _FmuInfo, prefer: Sequence[str]) -> str | None:
        preferred = [n for n, v in info.variables.items() if v.causality in prefer]
        prefix = f"{ref.component}."
        return (did_you_mean(ref.variable, preferred, prefix) if preferred else None) \
            or did_you_mean(ref.variable, info.variables, prefix)

    def real_variable(self, text: Any, path: str, role: str):
        found = self.variable(text, path, prefer=("output",))
        if found and found[1].type != "Real":
            self.add(path, f"{role} {text} is of type {found[1].type}; it must be Real")
            return None
        return found


# --------------------------------------------------------------------------- parsing
#: Deepest nesting of JSON arrays and objects a topology or energy file may have.
MAX_JSON_DEPTH = 32


def parse_json(text: str, file: str) -> Any:
    """The JSON document in ``text`` (read from ``file``).

    Raises
    ------
    TopologyError
        Invalid JSON (line and column), a number beyond the parser's limits,
        nesting deeper than :data:`MAX_JSON_DEPTH`, or a key given twice in
        one object (each at its JSON path).
    """
    try:
        doc = json.loads(text, object_pairs_hook=_pairs)
    except json.JSONDecodeError as exc:
        lines = text.splitlines()
        line = lines[exc.lineno - 1] if 0 < exc.lineno <= len(lines) else ""
        raise TopologyError([Problem(
            "$", f"invalid JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}", file,
            f"near {line.strip()[:60]!r}" if line.strip() else None)]) from None
    except (ValueError, RecursionError) as exc:   # a 5000-digit integer, 10^5 nested brackets
        raise TopologyError([Problem("$", f"unreadable JSON: {str(exc)[:200] or 'nested too deeply'}",
                                     file)]) from None
    if _json_depth(doc) > MAX_JSON_DEPTH:
        raise TopologyError([Problem("$", f"JSON nested deeper than {MAX_JSON_DEPTH} levels", file)])
    twice = _duplicate_keys(doc)
    if twice:
        raise TopologyError([Problem(_jsonpath(parts), "key given twice in one object (JSON "
                                     "keeps only the last, so the first would be dropped)", file,
                                     "remove or rename one of them") for parts in twice])
    return doc


class _Twice(dict):
    """A JSON object that held a key more than once (:attr:`twice`: those keys)."""

    twice: list


def _pairs(pairs: list) -> dict:
    """``object_pairs_hook``: a dict, or a :class:`_Twice` when a key repeats."""
    obj = dict(pairs)
    if len(obj) == len(pairs):
        return obj
    seen, twice = set(), []
    for key, _ in pairs:
        if key in seen and key not in twice:
            twice.append(key)
        seen.add(key)
    obj = _Twice(obj)
    obj.twice = twice
    return obj


def _duplicate_keys(doc: Any) -> list[tuple]:
    """The JSON paths (as parts) of every key given twice in an object of ``doc``."""
    found, todo = [], [(doc, ())]
    while todo:
        node, parts = todo.pop()
        if isinstance(node, _Twice):
            found += [(*parts, key) for key in node.twice]
        if isinstance(node, dict):
            todo.extend((v, (*parts, k)) for k, v in node.items())
        elif isinstance(node, list):
            todo.extend((v, (*parts, i)) for i, v in enumerate(node))
    return sorted(found, key=str)


def _json_depth(doc: Any) -> int:
    deepest, todo = 0, [(doc, 1)]
    while todo and deepest <= MAX_JSON_DEPTH:
        node, d = todo.pop()
        if isinstance(node, (dict, list)):
            deepest = max(deepest, d)
            todo.extend((v, d + 1) for v in (node.values() if isinstance(node, dict) else node))
    return deepest


def _read_json(path: Path) -> dict:
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise TopologyError([Problem("$", f"cannot read topology file: {exc.strerror}", str(path))])
    except UnicodeDecodeError as exc:
        raise TopologyError([Problem("$", f"not UTF-8 text ({exc.reason} at byte {exc.start})",
                                     str(path))]) from None
    doc = parse_json(text, str(path))
    if not isinstance(doc, dict):
        raise TopologyError([Problem("$", f"a topology is a JSON object, got {type(doc).__name__}",
                                     str(path))])
    return doc


def _schema_problems(ctx: _Context) -> None:
    import jsonschema
    schema = load_schema()
    validator = jsonschema.Draft202012Validator(schema)
    for err in sorted(validator.iter_errors(ctx.doc), key=lambda e: list(map(str, e.absolute_path))):
        _schema_problem(ctx, err, schema)
    ctx.schema_paths = {p.path for p in ctx.problems}


def _schema_problem(ctx: _Context, err, schema: dict) -> None:
    path = _jsonpath(err.absolute_path)
    if err.validator == "additionalProperties" and isinstance(err.instance, dict):
        allowed = list(err.schema.get("properties", {}))
        for key in err.instance:
            if key not in allowed:
                ctx.add(_jsonpath([*err.absolute_path, key]), f"unknown key {key!r}",
                        did_you_mean(key, allowed) or f"allowed keys: {', '.join(allowed)}")
        return
    if err.validator == "oneOf" and err.context:
        best = min(err.context, key=lambda e: len(list(e.absolute_path)))
        ctx.add(path, f"{best.message}")
        return
    if err.validator == "exclusiveMinimum":
        ctx.add(path, f"{err.instance!r} must be > {err.validator_value}")
        return
    if err.validator == "minimum":
        ctx.add(path, f"{err.instance!r} must be >= {err.validator_value}")
        return
    if err.validator == "enum":
        ctx.add(path, f"{err.instance!r} must be one of {', '.join(map(json.dumps, err.validator_value))}")
        return
    if err.validator == "pattern":
        if "\\." in err.validator_value:
            ctx.add(path, f"{err.instance!r} is not of the form component.variable")
        else:
            ctx.add(path, f"{err.instance!r} is not a valid name (letters, digits and _, "
                    "not starting with a digit; no dots)")
        return
    ctx.add(path, err.message)


def _beyond_double(value: Any) -> bool:
    """NaN, +-inf, or an integer literal no double can hold (``10**400``)."""
    if isinstance(value, float):
        return not math.isfinite(value)
    return isinstance(value, int) and not isinstance(value, bool) and abs(value) > _DOUBLE_MAX


def _non_finite(ctx: _Context) -> None:
    """Refuse every non-finite number of the document at its JSON path, then drop it.

    Python's JSON reader accepts ``NaN``, ``Infinity`` and ``-Infinity`` and
    reads ``1e309`` as infinity; none of them is a number a run can use (a NaN
    ``e0`` would make every margin comparison false). The value is removed
    from the document after it is reported (replacing what the schema said at
    that path), so the later checks see it as absent and do not report it
    again under another name.
    """
    def walk(node, parts):
        items = node.items() if isinstance(node, dict) else enumerate(node)
        for key, value in list(items):
            if _beyond_double(value):
                path = _jsonpath([*parts, key])
                shown = (repr(value) if isinstance(value, float)
                         else f"an integer of {len(str(abs(value)))} digits")
                ctx.problems[:] = [p for p in ctx.problems if p.path != path]  # replaces the schema's
                ctx.problems.append(Problem(path, f"{shown} is not a finite number", ctx.file,
                                            "give a finite number; NaN, Infinity and literals "
                                            "beyond 1.8e308 cannot be used"))
                ctx.schema_paths.add(path)
                if isinstance(node, dict):
                    del node[key]
                else:
                    node[key] = None
            elif isinstance(value, (dict, list)):
                walk(value, [*parts, key])
    walk(ctx.doc, [])


# --------------------------------------------------------------------------- components
def _resolve_fmu(ctx: _Context, name: str, spec: str, path: str) -> Path | None:
    names = list(catalog().fmu_names)
    if spec in names:
        try:
            return catalog().fmu_path(spec)
        except Exception as exc:  # a build failure is a user-visible problem, not a crash
            ctx.add(path, f"could not build the built-in FMU {spec!r}: {exc}",
                    "run 'cosim build' to see the full build log")
            return None
    candidate = Path(spec)
    if not candidate.is_absolute():
        candidate = ctx.base_dir / candidate
    try:
        if candidate.is_file():
            return candidate
    except (OSError, ValueError) as exc:     # a name too long for the file system, a NUL
        ctx.add(path, f"component {name!r}: cannot use the FMU path "
                f"{_short_path(spec)!r}: {getattr(exc, 'strerror', None) or exc}")
        return None
    looks_like_name = candidate.suffix.lower() != ".fmu" and "/" not in spec and "\\" not in spec
    if looks_like_name:
        ctx.add(path, f"component {name!r}: {spec!r} is neither a built-in FMU nor an .fmu file",
                did_you_mean(spec, names) or (f"built-in FMUs: {', '.join(names)}" if names else None))
    else:
        ctx.add(path, f"component {name!r}: FMU file not found: {_short_path(candidate)}",
                "paths are relative to the topology file" if ctx.file else
                "a dict's relative paths resolve against base_dir (default: the current directory)")
    return None


def _load_fmu(ctx: _Context, name: str, fmu_path: Path, path: str,
              limit: int | None) -> _FmuInfo | None:
    try:
        archive.check_archive(fmu_path, limit)
    except archive.ArchiveError as exc:
        ctx.add(path, f"component {name!r}: the FMU is refused: {exc.reason}"
                + (f" (member {exc.member!r})" if exc.member is not None else ""),
                None if "MiB" in exc.reason
                else "an FMU is a zip archive with relative '/'-separated member names")
        return None
    try:
        md = model_description(fmu_path)
    except Exception as exc:
        ctx.add(path, f"component {name!r}: cannot read the model description of "
                f"{_short_path(fmu_path)}: {exc}")
        return None
    problem = interface_problem(md, fmu_path.name)
    if problem:
        ctx.add(path, f"component {name!r}: {problem}")
        return None
    try:
        allowed = choices.allowed_values(fmu_path)
    except Exception:   # noqa: BLE001 - fmpy read it; an odd annotation only loses the check
        allowed = {}
    return _FmuInfo(fmu_path, engine_variables(md), allowed, dimensions.definitions(md))


def _components(ctx: _Context) -> None:
    try:
        limit = archive.max_expanded_bytes()
    except archive.ArchiveError as exc:
        ctx.add(f"environment variable {archive.ENV_MAX_MB}", exc.reason, command_line=True)
        limit = archive.DEFAULT_MAX_MB << 20
    named = catalog().fmu_names
    catalog().announce([s["fmu"] for s in ctx.components().values()
                        if isinstance(s, dict) and s.get("fmu") in named])
    for name, spec in ctx.components().items():
        if not isinstance(spec, dict) or not isinstance(spec.get("fmu"), str):
            ctx.fmus[name] = None
            continue
        path = _jsonpath(["components", name, "fmu"])
        fmu = _resolve_fmu(ctx, name, spec["fmu"], path)
        ctx.fmus[name] = _load_fmu(ctx, name, fmu, path, limit) if fmu else None


# --------------------------------------------------------------------------- parameters
def _convert(var, value: Any, from_text: bool) -> tuple[Any, str | None]:
    """(converted value, error message or None) for a start value of ``var``."""
    kind = var.type
    if from_text:
        value = _from_text(kind, value)
    if kind == "Real":
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            return None, f"must be a finite number (Real), got {value!r}"
        return _bounded(var, float(value))
    if kind == "Integer":
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        if isinstance(value, bool) or not isinstance(value, int):
            return None, f"must be an integer (Integer), got {value!r}"
        fmi3 = INT_RANGES.get(getattr(var, "fmi_type", None))
        if fmi3 is not None and not fmi3[0] <= value <= fmi3[1]:
            return None, f"= {value} is outside the range [{fmi3[0]}, {fmi3[1]}] of an FMI {var.fmi_type}"
        if fmi3 is None and not _INT32[0] <= value <= _INT32[1]:
            return None, f"= {value} is outside the 32-bit range of an FMI Integer"
        return _bounded(var, value)
    if kind == "Boolean":
        if not isinstance(value, bool):
            return None, f"must be true or false (Boolean), got {value!r}"
        return value, None
    if kind == "Enumeration":
        return _enumeration(var, value)
    if kind == "String":
        if not isinstance(value, str):
            return None, f"must be a string (String), got {value!r}"
        return value, None
    return None, f"has type {kind}, which cosim cannot set"


def number_or_text(text: str) -> int | float | str:
    """``text`` as an int, else a float, else unchanged (an enumeration or string value)."""
    for conv in (int, float):
        try:
            return conv(text)
        except ValueError:
            pass
    return text


def _from_text(kind: str, text: str) -> Any:
    if kind in ("Real", "Integer", "Enumeration"):
        return number_or_text(text)
    if kind == "Boolean":
        return {"true": True, "1": True, "false": False, "0": False}.get(text.strip().lower(), text)
    return text


def _bounded(var, value):
    lo = _number(getattr(var, "min", None))
    hi = _number(getattr(var, "max", None))
    dt = getattr(var, "declaredType", None)
    lo = lo if lo is not None else _number(getattr(dt, "min", None))
    hi = hi if hi is not None else _number(getattr(dt, "max", None))
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        return None, (f"= {value!r} is outside the declared range "
                      f"[{'-inf' if lo is None else _fmt(lo)}, {'inf' if hi is None else _fmt(hi)}]")
    return value, None


def _number(x) -> float | None:
    try:
        return None if x is None else float(x)
    except (TypeError, ValueError):
        return None


def _enumeration(var, value):
    items = list(getattr(getattr(var, "declaredType", None), "items", []) or [])
    by_name = {it.name: int(it.value) for it in items}
    if isinstance(value, str) and value in by_name:
        return by_name[value], None
    if isinstance(value, int) and not isinstance(value, bool) and (not items or value in by_name.values()):
        return value, None
    names = ", ".join(by_name) or "integers"
    return None, f"must be one of {names} (Enumeration), got {value!r}"


def _parameter(ctx: _Context, comp: str, name: str, value: Any, path: str,
               from_text: bool = False) -> tuple[bool, Any]:
    """Validate one parameter; (ok, converted value)."""
    info = ctx.fmus.get(comp)
    if info is None:
        return False, None
    var = info.variables.get(name)
    cmd = _is_override(path)
    if var is None:
        params = [n for n, v in info.variables.items() if v.causality == "parameter"]
        ctx.add(path, f"unknown parameter {comp}.{name}: the FMU {info.path.name} has no variable "
                f"{name!r}", did_you_mean(name, params, f"{comp}.")
                or (f"parameters: {', '.join(params)}" if params else None), cmd)
        return False, None
    if var.causality != "parameter" or var.variability not in ("fixed", "tunable"):
        ctx.add(path, f"{comp}.{name} is not a settable parameter (causality {var.causality}, "
                f"variability {var.variability}); only fixed or tunable parameters can be set",
                "connect inputs instead" if var.causality == "input" else None, cmd)
        return False, None
    converted, error = _convert(var, value, from_text)
    if error:
        ctx.add(path, f"parameter {comp}.{name} {error}", None, cmd)
        return False, None
    allowed = info.allowed.get(name)
    if allowed and converted not in allowed:
        ctx.add(path, f"parameter {comp}.{name} = {converted!r} is not one of the values "
                f"{info.path.name} allows: {', '.join(allowed)}",
                did_you_mean(converted, allowed), cmd)
        return False, None
    return True, converted


def _parameters(ctx: _Context) -> dict[str, dict]:
    out: dict[str, dict] = {}
    for comp, spec in ctx.components().items():
        out[comp] = {}
        params = spec.get("parameters", {}) if isinstance(spec, dict) else {}
        if not isinstance(params, dict):
            continue
        for name, value in params.items():
            ok, conv = _parameter(ctx, comp, name, value,
                                  _jsonpath(["components", comp, "parameters", name]))
            if ok:
                out[comp][name] = conv
    return out


def _is_override(path: str) -> bool:
    """A problem path of an override (``--set ...``, ``set['comp.var']``), not of the file."""
    return path.startswith(("--", "set["))


def parse_set(text: str) -> tuple[VarRef, str]:
    """Split ``comp.var=value`` into (VarRef, value text).

    Raises
    ------
    ValueError
        When ``text`` is not of that form.
    """
    lhs, sep, value = text.partition("=")
    if not sep or not value.strip():
        raise ValueError(f"{text!r} is not of the form component.variable=value")
    return VarRef.parse(lhs.strip()), value.strip()


def _override(ctx: _Context, item) -> tuple[str, VarRef, Any, bool] | None:
    """(problem path, VarRef, value, value is text) of one ``sets`` item: a
    ``"comp.var=value"`` text (``--set``) or a ``("comp.var", value)`` pair (the
    Python API's ``set``); None (and a problem) when it names no variable."""
    if isinstance(item, str):
        path = f"--set {item}"
        try:
            ref, value = parse_set(item)
        except ValueError as exc:
            ctx.add(path, str(exc), "e.g. --set joint.k_t=20000", command_line=True)
            return None
        return path, ref, value, True
    name, value = item
    path = f"set[{name!r}]"
    try:
        return path, VarRef.parse(str(name)), value, False
    except ValueError as exc:
        ctx.add(path, str(exc), "e.g. set={'joint.k_t': 20000.0}", command_line=True)
        return None


def _apply_sets(ctx: _Context, params: dict[str, dict], sets: Sequence) -> None:
    for item in sets:
        found = _override(ctx, item)
        if found is None:
            continue
        path, ref, value, text = found
        if ref.component not in ctx.components():
            ctx.add(path, f"unknown component {ref.component!r}",
                    did_you_mean(ref.component, ctx.components()), command_line=True)
            continue
        ok, conv = _parameter(ctx, ref.component, ref.variable, value, path, from_text=text)
        if ok:
            params[ref.component][ref.variable] = conv


# --------------------------------------------------------------------------- experiment
@dataclass
class _Times:
    start: float
    stop: float
    default_step: float
    scale: float            # override step / file step (1 without override)
    paths: dict = field(default_factory=dict)   # "start"/"stop"/"step" -> where each came from


def _seconds(ctx: _Context, value, where: str, positive: bool = False) -> bool:
    """Whether ``value`` (s) is finite (and > 0 with ``positive``); a problem at ``where`` if not."""
    cmd = where.startswith("--")
    if positive and not (_finite(value) and value > 0):
        ctx.add(where, f"the {where.lstrip('-')} must be > 0 s and finite, got {value!r}",
                command_line=cmd)
        return False
    if not _finite(value):
        ctx.add(where, f"{value!r} is not a finite number of seconds",
                None if cmd else "give a plain number (JSON has no NaN or Infinity)",
                command_line=cmd)
        return False
    return True


def _stop_of(ctx: _Context, ov: Overrides, start: float, file_stop, start_path: str):
    """(stop, where it came from) from ``--stop``, ``--duration`` or the file; (None, path) when bad."""
    if ov.duration is None:
        return (ov.stop, "--stop") if ov.stop is not None else (file_stop, "$.experiment.stop")
    if not _seconds(ctx, ov.duration, "--duration", positive=True):
        return None, "--duration"
    stop = start + ov.duration
    if ov.stop is not None and _finite(ov.stop) \
            and abs(ov.stop - stop) > REL_TOL * max(1.0, abs(stop), abs(ov.stop)):
        origin = "--begin" if start_path.startswith("--") else start_path
        ctx.add("--duration", f"--duration {_fmt(ov.duration)} s from the start {_fmt(start)} s "
                f"({origin}) ends at {_fmt(stop)} s, but --stop says {_fmt(ov.stop)} s",
                "give --stop or --duration, not both, or values that agree", command_line=True)
        return None, "--duration"
    return stop, "--duration"


def _times(ctx: _Context, ov: Overrides) -> _Times | None:
    exp = ctx.doc.get("experiment")
    if not isinstance(exp, dict):
        return None
    start, file_stop, file_step = exp.get("start", 0.0), exp.get("stop"), exp.get("step")
    if not all(isinstance(x, (int, float)) and not isinstance(x, bool)
               for x in (start, file_stop, file_step)):
        return None  # the schema reported it
    start_path = "$.experiment.start"
    if ov.begin is not None:
        start, start_path = ov.begin, "--begin"
    ok = all([_seconds(ctx, start, start_path),
              _seconds(ctx, file_step, "$.experiment.step"),
              ov.stop is None or _seconds(ctx, ov.stop, "--stop"),
              ov.step is None or _seconds(ctx, ov.step, "--step", positive=True)])
    if not ok:
        return None
    stop, stop_path = _stop_of(ctx, ov, start, file_stop, start_path)
    if stop is None or not _seconds(ctx, stop, stop_path):
        return None
    if file_step <= 0:
        return None  # schema reported it
    if not stop > start:
        where = stop_path if stop_path.startswith("--") else start_path \
            if start_path.startswith("--") else stop_path
        origin = lambda path: f" ({path})" if path.startswith("--") else ""
        ctx.add(where, f"stop = {_fmt(stop)} s{origin(stop_path)} must be greater than start = "
                f"{_fmt(start)} s{origin(start_path)}", command_line=where.startswith("--"))
        return None
    scale = ov.step / file_step if ov.step is not None else 1.0
    return _Times(float(start), float(stop), float(ov.step or file_step), scale,
                  {"start": start_path, "stop": stop_path,
                   "step": "--step" if ov.step is not None else "$.experiment.step"})


def _choice(ctx: _Context, key: str, override: str | None, known, default: str) -> str:
    """``experiment.<key>`` (or its command-line override ``--<key>``), one of ``known``."""
    exp = ctx.doc.get("experiment") if isinstance(ctx.doc.get("experiment"), dict) else {}
    value = override if override is not None else exp.get(key, default)
    path = f"--{key}" if override is not None else f"$.experiment.{key}"
    if isinstance(value, str) and value not in known:
        ctx.add(path, f"unknown {key} {value!r}; cosim knows {', '.join(known)}",
                did_you_mean(value, known), command_line=override is not None)
    return value


def _algorithm(ctx: _Context, algorithm: str | None) -> str:
    return _choice(ctx, "algorithm", algorithm, ALGORITHMS, "gauss-seidel")


def _coupling(ctx: _Context, coupling: str | None) -> str:
    return _choice(ctx, "coupling", coupling, COUPLINGS, "plain")


def _feedthrough(ctx: _Context, feedthrough: str | None) -> str:
    return _choice(ctx, "feedthrough", feedthrough, FEEDTHROUGHS, "held")


def _ecco(ctx: _Context, algorithm) -> object | None:
    """``experiment.ecco`` as :class:`~cosim.engine.algorithm.ecco.EccoSettings` when the
    algorithm is ``"ecco"`` (None otherwise); values out of range are problems."""
    from cosim.engine.algorithm.ecco import EccoSettings
    if algorithm != "ecco":
        return None
    exp = ctx.doc.get("experiment") if isinstance(ctx.doc.get("experiment"), dict) else {}
    given = exp.get("ecco", {})
    if not isinstance(given, dict):
        return None  # the schema reported it
    known = {k: v for k, v in given.items() if k in EccoSettings.__dataclass_fields__}
    settings = EccoSettings(**known)
    for key, msg in settings.problems():
        path = f"$.experiment.ecco.{key}"
        if path not in ctx.schema_paths:
            ctx.add(path, msg)
    return settings


def _component_steps(ctx: _Context, times: _Times) -> tuple[dict[str, float], float] | None:
    steps: dict[str, float] = {}
    paths: dict[str, str] = {}
    for comp, spec in ctx.components().items():
        own = spec.get("step") if isinstance(spec, dict) else None
        if isinstance(own, (int, float)) and not isinstance(own, bool):
            if not _finite(own) or not _finite(own * times.scale):
                ctx.add(_jsonpath(["components", comp, "step"]),
                        f"component {comp!r}: step {own!r} is not a finite number of seconds")
                return None
            if own <= 0:
                return None  # the schema reported it
            steps[comp] = own * times.scale
            paths[comp] = _jsonpath(["components", comp, "step"])
        else:
            steps[comp] = times.default_step
            paths[comp] = "$.experiment.step"
    if not steps:
        return None
    base = min(steps.values())
    bad = False
    for comp, h in steps.items():
        if integer_multiple(h, base) is None:
            ctx.add(paths[comp], f"component {comp!r}: step {_fmt(h)} s is not an integer multiple "
                    f"of the base step {_fmt(base)} s (the smallest component step)",
                    _multiples_hint(h, base))
            bad = True
    return (None if bad else (steps, base))


def _step_count(ctx: _Context, times: _Times, base: float, max_steps: int | None) -> None:
    """A problem when the run would take more than ``max_steps`` base steps."""
    limit = float(MAX_STEPS if max_steps is None else min(max_steps, 10**300))
    n = (times.stop - times.start) / base
    if n <= limit * (1 + REL_TOL):
        return
    where = next((times.paths[k] for k in ("step", "stop", "start")
                  if times.paths[k].startswith("--")), "$.experiment.stop")
    count = f"{n:.3g}" if math.isfinite(n) else "more than 1e308"
    ctx.add(where, f"the run would take {count} base steps of {_fmt(base)} s from "
            f"{_fmt(times.start)} s to {_fmt(times.stop)} s, more than the {limit:.0f} allowed",
            f"pass --max-steps {math.ceil(n)}" if math.isfinite(n) and n < 1e15
            else "use a larger step or an earlier stop", command_line=where.startswith("--"))


def _span(ctx: _Context, times: _Times, base: float) -> None:
    """A problem when ``stop - start`` is not an integer multiple of the base step
    (time is t0 + n*h: the run must end on the grid)."""
    span = times.stop - times.start
    if integer_multiple(span, base) is not None or not math.isfinite(span / base):
        return
    given = [times.paths[k] for k in ("step", "stop", "start") if times.paths[k].startswith("--")]
    where = given[0] if given else times.paths["stop"]
    n = max(1, math.floor(span / base))
    ctx.add(where, f"the run from {_fmt(times.start)} s to {_fmt(times.stop)} s "
            f"({_fmt(span)} s) is not a whole number of base steps of {_fmt(base)} s"
            + (f" (given: {', '.join(given)})" if len(given) > 1 else ""),
            f"end at {_fmt(times.start + n * base)} or {_fmt(times.start + (n + 1) * base)} s",
            command_line=where.startswith("--"))


def _output_interval(ctx: _Context, times: _Times, base: float, override: float | None) -> float:
    """The output interval (s): ``--interval``, else the file's (kept when it is a multiple
    of the base step, else rescaled like the component steps when ``--step`` is given),
    else ``experiment.step`` when a multiple of the base step, else the base step."""
    if override is not None:
        if not _seconds(ctx, override, "--interval", positive=True):
            return base
        if integer_multiple(override, base) is None:
            ctx.add("--interval", f"--interval {_fmt(override)} s is not an integer multiple of "
                    f"the base step {_fmt(base)} s", _multiples_hint(override, base),
                    command_line=True)
        return float(override)
    out = ctx.doc.get("outputs") if isinstance(ctx.doc.get("outputs"), dict) else {}
    interval = out.get("interval")
    if isinstance(interval, (int, float)) and not isinstance(interval, bool) \
            and not _finite(interval):
        ctx.add("$.outputs.interval", f"output interval {interval!r} is not a finite number "
                "of seconds")
        return base
    if not isinstance(interval, (int, float)) or isinstance(interval, bool) or interval <= 0:
        return times.default_step if integer_multiple(times.default_step, base) else base
    if times.scale != 1.0 and integer_multiple(interval, base) is None \
            and _finite(interval * times.scale):
        interval = interval * times.scale      # --step: keep its ratio to the step
    if integer_multiple(interval, base) is None:
        ctx.add("$.outputs.interval", f"output interval {_fmt(interval)} s is not an integer "
                f"multiple of the base step {_fmt(base)} s", _multiples_hint(interval, base))
    return float(interval)


# --------------------------------------------------------------------------- connections
def _sources(value: Any) -> list[str]:
    if isinstance(value, str):
        return [value]
    if isinstance(value, list):
        return [v for v in value if isinstance(v, str)]
    return []


def _connections(ctx: _Context) -> tuple[Connection, ...]:
    out: list[Connection] = []
    fed: dict[VarRef, int] = {}
    for i, conn in enumerate(ctx.items("connections")):
        if not isinstance(conn, dict):
            continue
        made = _connection(ctx, i, conn, fed)
        if made is not None:
            out.append(made)
    return tuple(out)


def _connection(ctx: _Context, i: int, conn: dict, fed: dict[VarRef, int]) -> Connection | None:
    base = f"$.connections[{i}]"
    target = _target(ctx, conn.get("to"), f"{base}.to", i, fed)
    srcs = conn.get("from")
    multi = isinstance(srcs, list)
    sources = []
    for k, text in enumerate(_sources(srcs)):
        src = _source(ctx, text, f"{base}.from[{k}]" if multi else f"{base}.from")
        sources.append(src)
    if target is None or not sources or any(s is None for s in sources):
        return None
    gain, offset = conn.get("gain", 1.0), conn.get("offset", 0.0)
    if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in (gain, offset)):
        return None                      # the schema reported it
    if not _compatible(ctx, base, sources, target, conn, gain, offset):
        return None
    return Connection(tuple(s[0] for s in sources), target[0], float(gain), float(offset))


def _target(ctx: _Context, text: Any, path: str, i: int, fed: dict[VarRef, int]):
    found = ctx.variable(text, path, prefer=("input",))
    if found is None:
        return None
    ref, var = found
    if var.causality != "input":
        hint = ("did you mean to swap 'from' and 'to'?" if var.causality == "output" else
                f"set it under $.components.{ref.component}.parameters" if var.causality == "parameter"
                else None)
        ctx.add(path, f"{ref} has causality {var.causality}; a connection's 'to' must be an input", hint)
        return None
    if ref in fed:
        ctx.add(path, f"input {ref} is fed twice: already by $.connections[{fed[ref]}]",
                "list several sources in one connection's 'from' to sum them")
        return None
    fed[ref] = i
    return found


def _source(ctx: _Context, text: str, path: str):
    found = ctx.variable(text, path, prefer=("output",))
    if found is None:
        return None
    ref, var = found
    if var.causality != "output":
        hint = "did you mean to swap 'from' and 'to'?" if var.causality == "input" else None
        ctx.add(path, f"{ref} has causality {var.causality}; a connection's 'from' must be an output",
                hint)
        return None
    return found


def _compatible(ctx: _Context, base: str, sources, target, conn: dict, gain, offset) -> bool:
    tref, tvar = target
    ok = True
    for k, (sref, svar) in enumerate(sources):
        where = f"{base}.from[{k}]" if isinstance(conn.get("from"), list) else f"{base}.from"
        if _not_scalar(ctx, where, sref, svar) or _not_scalar(ctx, f"{base}.to", tref, tvar):
            ok = False
            continue
        if svar.type != tvar.type:
            ctx.add(where, f"type mismatch: {sref} is {svar.type} but {tref} is {tvar.type}")
            ok = False
            continue
        su, tu = dimensions.unit_of(svar), dimensions.unit_of(tvar)
        if conn.get("check_units", True) and su and tu and su != tu:
            ctx.add(where, f"unit mismatch: {sref} is in {su} but {tref} is in {tu}",
                    "connect variables of the same unit, or set \"check_units\": false "
                    "if 'gain' converts them")
            ok = False
    if ok and tvar.type != "Real" and (len(sources) > 1 or gain != 1 or offset != 0):
        ctx.add(base, f"{tref} is {tvar.type}: sums, gain and offset are only allowed between Real "
                "variables")
        ok = False
    return ok


# --------------------------------------------------------------------------- bonds, passivity, outputs
def _unique_name(ctx: _Context, seen: set, name: Any, path: str, what: str) -> None:
    if isinstance(name, str):
        if name in seen:
            ctx.add(path, f"duplicate {what} name {name!r}")
        seen.add(name)


def _energy_ref(ctx: _Context, bond: dict, key: str, side: VarRef | None, path: str):
    """The side's energy variable: explicit, explicit null, or the default <comp>.E."""
    if key in bond:
        if bond[key] is None:
            return True, None
        found = ctx.real_variable(bond[key], path, "energy variable")
        return (found is not None), (found[0] if found else None)
    if side is None:
        return True, None
    info = ctx.fmus.get(side.component)
    var = info.variables.get("E") if info else None
    return True, (VarRef(side.component, "E") if var is not None and var.type == "Real" else None)


def _bonds(ctx: _Context) -> tuple[Bond, ...]:
    out, seen = [], set()
    for i, bond in enumerate(ctx.items("bonds")):
        if not isinstance(bond, dict):
            continue
        base = f"$.bonds[{i}]"
        _unique_name(ctx, seen, bond.get("name"), f"{base}.name", "bond")
        effort = ctx.real_variable(bond.get("effort"), f"{base}.effort", "bond effort")
        flow = ctx.real_variable(bond.get("flow"), f"{base}.flow", "bond flow")
        ok_e, e_energy = _energy_ref(ctx, bond, "effort_energy", effort[0] if effort else None,
                                     f"{base}.effort_energy")
        ok_f, f_energy = _energy_ref(ctx, bond, "flow_energy", flow[0] if flow else None,
                                     f"{base}.flow_energy")
        if effort and flow and ok_e and ok_f and isinstance(bond.get("name"), str):
            made = Bond(bond["name"], effort[0], flow[0], e_energy, f_energy)
            if _bond_units(ctx, base, made, bond):
                out.append(made)
    return tuple(out)


def _dimension(ctx: _Context, ref: VarRef):
    """(declared unit, dimension) of a resolved variable; the dimension None when unknown."""
    info = ctx.fmus.get(ref.component)
    var = info.variables.get(ref.variable) if info else None
    if var is None:
        return None, None
    return dimensions.unit_of(var), dimensions.dimension(var, info.units)


def _energy_candidates(ctx: _Context, *components: str) -> list[str]:
    """``comp.var`` of every output declared as an energy of the given components."""
    out = []
    for comp in dict.fromkeys(components):
        info = ctx.fmus.get(comp)
        if info is not None:
            out += [f"{comp}.{n}" for n in dimensions.energy_outputs(info.variables, info.units)]
    return out


def _power_units(ctx: _Context, path: str, what: str, effort: VarRef, flow: VarRef) -> bool:
    """A problem when the declared units of ``effort`` times ``flow`` are not a power (W)."""
    (eu, ed), (fu, fd) = _dimension(ctx, effort), _dimension(ctx, flow)
    if ed is None or fd is None or dimensions.product(ed, fd) == dimensions.POWER:
        return True
    got = dimensions.text(dimensions.product(ed, fd))
    ctx.add(path, f"{what}: effort {effort} in {eu} x flow {flow} in {fu} is in {got}, not a power "
            f"(W = kg.m2/s3)", "effort x flow must be a power: N x m/s, N.m x rad/s, V x A")
    return False


def _bond_units(ctx: _Context, base: str, bond: Bond, raw: dict) -> bool:
    """The declared units of a bond: effort x flow a power, each energy output an energy."""
    ok = _power_units(ctx, base, f"bond {bond.name!r}", bond.effort, bond.flow)
    for key, ref, side in (("effort_energy", bond.effort_energy, bond.effort),
                           ("flow_energy", bond.flow_energy, bond.flow)):
        unit, dim = _dimension(ctx, ref) if ref is not None else (None, None)
        if dim is None or dim == dimensions.ENERGY:
            continue
        where = f"{base}.{key}" if key in raw else base
        found = _energy_candidates(ctx, side.component)
        ctx.add(where, f"bond {bond.name!r}: {key} {ref} is in {unit} ({dimensions.text(dim)}), "
                f"not an energy: a side's energy output must be in J (kg.m2/s2)",
                f"outputs in J of {side.component}: {', '.join(found)}" if found
                else f"{side.component} declares no output in J")
        ok = False
    return ok


def _e0(ctx: _Context, value: Any, path: str):
    if isinstance(value, bool):
        return None
    if isinstance(value, (int, float)):
        return float(value)     # finite: _non_finite removed the others
    if not isinstance(value, str):
        return None
    try:
        parsed = expr.parse(value)
    except expr.ExpressionError as exc:
        ctx.add(path, f"e0 expression does not parse: {exc}",
                "write numbers, + - * / ** and component.variable names")
        return None
    ok = all(ctx.variable(str(ref), path) is not None for ref in sorted(parsed.variables, key=str))
    if not ok:
        return None
    if parsed.variables:
        return parsed.text
    try:
        value = parsed.evaluate(lambda ref: 0.0)
    except expr.ExpressionError as exc:
        ctx.add(path, f"e0 cannot be computed: {exc}", "e0 is an energy in J: a finite number")
        return None
    if not math.isfinite(value):
        ctx.add(path, f"e0 = {value!r} is not a finite number", "e0 is an energy in J: a finite number")
        return None
    return value


def _passivity(ctx: _Context) -> tuple[PassivitySpec, ...]:
    out, seen = [], set()
    for i, spec in enumerate(ctx.items("passivity")):
        if not isinstance(spec, dict):
            continue
        base = f"$.passivity[{i}]"
        _unique_name(ctx, seen, spec.get("name"), f"{base}.name", "passivity")
        ports = []
        raw_ports = spec.get("ports") if isinstance(spec.get("ports"), list) else []
        for k, port in enumerate(raw_ports):
            if not isinstance(port, dict):
                continue
            effort = ctx.real_variable(port.get("effort"), f"{base}.ports[{k}].effort", "port effort")
            flow = ctx.real_variable(port.get("flow"), f"{base}.ports[{k}].flow", "port flow")
            sign = port.get("sign", 1.0)
            if effort and flow and sign in (1, -1) and _power_units(
                    ctx, f"{base}.ports[{k}]", "port", effort[0], flow[0]):
                ports.append(Port(effort[0], flow[0], float(sign)))
        e0 = _e0(ctx, spec.get("e0", 0.0), f"{base}.e0")
        if e0 is not None and raw_ports and len(ports) == len(raw_ports) \
                and isinstance(spec.get("name"), str):
            out.append(PassivitySpec(spec["name"], tuple(ports), e0))
    return tuple(out)


def _outputs(ctx: _Context, interval: float) -> OutputSpec:
    out = ctx.doc.get("outputs") if isinstance(ctx.doc.get("outputs"), dict) else {}
    refs = []
    variables = out.get("variables") if isinstance(out.get("variables"), list) else []
    first: dict[VarRef, int] = {}
    for k, text in enumerate(variables):
        path = f"$.outputs.variables[{k}]"
        found = ctx.variable(text, path, prefer=("output",))
        if found and found[0] in first:
            ctx.add(path, f"{text} is recorded twice (also $.outputs.variables[{first[found[0]]}])",
                    "list each variable once")
        elif found and _not_scalar(ctx, path, *found):
            pass
        elif found:
            first[found[0]] = k
            refs.append(found[0])
    return OutputSpec(interval, tuple(refs))


def _not_scalar(ctx: _Context, path: str, ref: VarRef, var) -> bool:
    """Report (and say True for) an array, Binary or Clock variable of an FMI 3.0 FMU."""
    if var.type in SCALAR_TYPES:
        return False
    hint = (f"give its elements, {ref}[1], ..." if getattr(var, "dimensions", None) and
            getattr(var, "shape", None) else "see docs/foreign-fmus.md#value-types")
    ctx.add(path, f"{ref} is a {var.type} variable; cosim connects and records scalar variables "
            f"and array elements only", hint)
    return True


# --------------------------------------------------------------------------- entry point
def load_topology(path: str | Path, overrides: Overrides | None = None, **given) -> System:
    """Read, validate and resolve a topology file.

    Parameters
    ----------
    path : str or Path
        A ``topology.json``, or the name of a shipped topology (``"figure5"``).
    overrides : Overrides, optional
        What the run changes of the file (:class:`~cosim.engine.structure.overrides.Overrides`:
        begin, stop, duration, step, interval, algorithm, coupling, feedthrough, sets,
        max_steps; ``energy`` is for SSP/OSP inputs and ignored here).
    **given
        Fields of :class:`Overrides` by keyword (``stop=1.0``), replacing those
        of ``overrides``.

    Returns
    -------
    System
        Every component with an explicit ``step`` (s); ``experiment.step`` is the
        base step (the smallest component step); ``outputs.interval`` explicit;
        bonds with their energy variables resolved (default ``<comp>.E``).

    Raises
    ------
    TopologyError
        With every problem found (file, JSON path, message, suggestion).
    TypeError
        A keyword that is no field of :class:`Overrides`.
    """
    ov = Overrides.of(overrides, **given)
    doc, file = read_topology(path)
    return load_document(doc, file, overrides=ov)


def read_topology(path: str | Path) -> tuple[dict, Path]:
    """The JSON document of a topology file (or shipped name) and the file it was read from.

    Raises
    ------
    TopologyError
        No such file or name, unreadable file, invalid JSON, not a JSON object.
    """
    file = resolve_topology(path)
    return _read_json(file), file


def load_document(doc: dict, source: str | Path | None, *, base_dir: str | Path | None = None,
                  overrides: Overrides | None = None, **given) -> System:
    """:func:`load_topology` of a document already read (:func:`read_topology`).

    Parameters
    ----------
    doc : dict
        The topology JSON document (not modified).
    source : str, Path or None
        The file it came from: named in every problem, ``System.source``,
        and the system's name when the document has none (its stem). It is
        not read. None: a dict made in Python (the Python API): problems name
        no file, the name defaults to ``"topology"``.
    base_dir : str or Path, optional
        Folder that relative ``fmu`` paths are relative to (default: the
        folder of ``source``; the current directory without one).
    overrides, **given
        As for :func:`load_topology`.
    """
    ov = Overrides.of(overrides, **given)
    file = Path(source) if source is not None else None
    base = (Path(base_dir) if base_dir is not None else file.resolve().parent if file is not None
            else Path.cwd())
    ctx = _Context(doc, str(file) if file is not None else None, base)
    _schema_problems(ctx)
    _non_finite(ctx)
    _components(ctx)
    params = _parameters(ctx)
    _apply_sets(ctx, params, ov.sets)
    times = _times(ctx, ov)
    algo = _algorithm(ctx, ov.algorithm)
    coupled = _coupling(ctx, ov.coupling)
    feedthrough = _feedthrough(ctx, ov.feedthrough)
    ecco = _ecco(ctx, algo)
    steps = _component_steps(ctx, times) if times else None
    if steps:
        _step_count(ctx, times, steps[1], ov.max_steps)
        _span(ctx, times, steps[1])
    interval = _output_interval(ctx, times, steps[1], ov.interval) if steps else None
    connections = _connections(ctx)
    bonds = _bonds(ctx)
    passivity = _passivity(ctx)
    outputs = _outputs(ctx, interval)
    if ctx.problems:
        raise TopologyError(ctx.problems)
    exp = doc["experiment"]
    experiment = Experiment(times.start, times.stop, steps[1], algo, exp.get("tolerance"),
                            int(exp.get("max_iterations", 0)), default_step=times.default_step,
                            coupling=coupled, feedthrough=feedthrough, ecco=ecco)
    components = {name: Component(name, ctx.fmus[name].path, params[name], steps[0][name])
                  for name in ctx.components()}
    return System(doc.get("name") or (file.stem if file is not None else "topology"), experiment,
                  components, connections, bonds, passivity, outputs, file)


# --------------------------------------------------------------------------- physics warnings
def _fmu_units(path) -> tuple[dict, dict]:
    """(variables, unit definitions) of an FMU (:func:`model_description`, cached)."""
    md = model_description(path)
    return engine_variables(md), dimensions.definitions(md)


def _used_outputs(system: System) -> set[VarRef]:
    """The variables the system's physics reads: connection sources, bond and port signals and
    the bonds' energy outputs."""
    used = {ref for c in system.connections for ref in c.sources}
    used |= {r for b in system.bonds for r in (b.effort, b.flow, b.effort_energy, b.flow_energy)
             if r is not None}
    return used | {r for p in system.passivity for port in p.ports for r in (port.effort, port.flow)}


def _feeds_only_unused(md, var: str, component: str, used: set[VarRef]) -> bool:
    """The FMU's ModelStructure names ``var`` among the dependencies of some outputs, and the
    system uses none of them (an input that drives only unused outputs leaves the physics alone)."""
    readers = [o.variable.name for o in getattr(md, "outputs", None) or ()
               if o.dependencies is not None and any(d.name == var for d in o.dependencies)]
    return bool(readers) and not any(VarRef(component, r) in used for r in readers)


def unconnected_inputs(system: System) -> list[str]:
    """One line per Real input declared with a physical unit that no connection feeds and the
    topology does not set: it holds its start value over the whole run (a forgotten
    connection changes the physics). An input the FMU's ModelStructure declares a direct
    dependency only of outputs the system does not use, or that the FMU declares optional
    (:func:`cosim.engine.fmi.choices.optional_inputs`), is left out. ``cosim check`` warns
    of each; ``--strict`` refuses them."""
    fed, used = {c.target for c in system.connections}, _used_outputs(system)
    out = []
    for name, comp in system.components.items():
        try:
            md = model_description(comp.fmu)
        except Exception:   # noqa: BLE001 - the loader read it; a warning is not worth a failure
            continue
        variables, optional = engine_variables(md), choices.optional_inputs(comp.fmu)
        for var in dimensions.physical_inputs(variables, dimensions.definitions(md)):
            if (VarRef(name, var) in fed or var in comp.parameters or var in optional
                    or _feeds_only_unused(md, var, name, used)):
                continue
            v = variables[var]
            start = getattr(v, "start", None)
            out.append(f"input {name}.{var} ({dimensions.unit_of(v)}) is not connected: it "
                       f"keeps its start value {start if start is not None else 0} over the run; "
                       f"connect it ($.connections) or set it ($.components.{name}.parameters)")
    return out


def energy_candidates(system: System, bond: Bond) -> list[str]:
    """``comp.var`` of every output declared in J of the two components a bond joins (the
    candidates for its ``effort_energy`` / ``flow_energy``)."""
    out = []
    for comp in dict.fromkeys((bond.effort.component, bond.flow.component)):
        try:
            variables, units = _fmu_units(system.components[comp].fmu)
        except Exception:   # noqa: BLE001 - only a hint
            continue
        out += [f"{comp}.{n}" for n in dimensions.energy_outputs(variables, units)]
    return out
