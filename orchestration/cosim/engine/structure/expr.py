"""Safe arithmetic expressions over component variables (the ``e0`` of eq. 11).

A topology's passivity entry may give its initial-energy constant ``e0``
(Definition I, eq. 11 of Mahvash & Okamura 2007) as an expression such as
``"2 * joint.f_c2 * compensator.delta_c2"`` (Theorem I: e0 = 2 f_cb2 Delta_comp,
in J when the forces are in N and the distances in m). The orchestrator
evaluates it after initialisation, without knowing any physics.

The grammar is a whitelist over Python's :mod:`ast` (the text is parsed, never
evaluated with :func:`eval`):

* numbers (``2``, ``0.5``, ``1e-3``; not booleans, not complex),
* the binary operators ``+ - * / **`` and unary ``-`` / ``+``,
* parentheses,
* variable names ``component.variable`` (an FMI structured name such as
  ``comp.a.b`` is component ``comp``, variable ``a.b``).

Everything else (calls, subscripts, bare names, comparisons, lambdas, string
literals, attribute access on anything but a name ...) is rejected with an
:class:`ExpressionError` that names the offending token. Arithmetic is done in
floating point; overflow, division by zero and complex results are errors.

Size bounds: at most :data:`MAX_LENGTH` characters and :data:`MAX_DEPTH`
levels of nesting (operators and parentheses), and every literal must be a
finite double (``1e999`` or a 400-digit integer is refused). Whatever goes
wrong -- the parser's own limits, a recursion or overflow -- surfaces as an
:class:`ExpressionError`, never as another exception.

Examples
--------
>>> e = parse("2 * joint.f_c2 * compensator.delta_c2")
>>> sorted(str(v) for v in e.variables)
['compensator.delta_c2', 'joint.f_c2']
>>> e.evaluate({VarRef("joint", "f_c2"): 0.45, VarRef("compensator", "delta_c2"): 8e-4}.__getitem__)
0.00072
"""

from __future__ import annotations

import ast
import math
import operator
from dataclasses import dataclass
from typing import Callable

from cosim.engine.structure.system import VarRef

__all__ = ["Expression", "ExpressionError", "parse", "evaluate", "MAX_LENGTH", "MAX_DEPTH"]

#: Longest accepted expression text (characters); longer text is rejected.
MAX_LENGTH = 1000
#: Deepest accepted nesting of operators and parentheses (``-(-(-1))`` is 3 deep).
MAX_DEPTH = 64

_BINARY: dict[type, Callable[[float, float], float]] = {
    ast.Add: operator.add,
    ast.Sub: operator.sub,
    ast.Mult: operator.mul,
    ast.Div: operator.truediv,
    ast.Pow: math.pow,          # float power: raises instead of going complex
}
_UNARY: dict[type, Callable[[float], float]] = {
    ast.USub: operator.neg,
    ast.UAdd: operator.pos,
}
_KIND: dict[type, str] = {
    ast.Call: "function calls are not allowed",
    ast.Subscript: "subscripts are not allowed",
    ast.Lambda: "lambda is not allowed",
    ast.Compare: "comparisons are not allowed",
    ast.BoolOp: "boolean operators are not allowed",
    ast.IfExp: "conditional expressions are not allowed",
    ast.Name: "a bare name is not a variable; write component.variable",
}


class ExpressionError(ValueError):
    """An expression that does not parse, uses a forbidden construct, or fails to evaluate.

    Attributes
    ----------
    text : str
        The whole expression.
    token : str or None
        The offending token or sub-expression, when there is one.
    column : int or None
        0-based column of ``token`` in ``text``.
    """

    def __init__(self, message: str, text: str, token: str | None = None,
                 column: int | None = None):
        self.text = text
        self.token = token
        self.column = column
        where = f" at column {column + 1}" if column is not None else ""
        tok = f": {_short(token)!r}" if token is not None else ""
        super().__init__(f"{message}{where}{tok} (in expression {_short(text)!r})")
        self.reason = message


def _short(text: str, keep: int = 60) -> str:
    """``text``, cut to its first ``keep`` characters plus the length when longer."""
    return text if len(text) <= keep + 20 else f"{text[:keep]}... ({len(text)} characters)"


@dataclass(frozen=True)
class Expression:
    """A parsed, validated arithmetic expression.

    Attributes
    ----------
    text : str
        The source text.
    variables : frozenset of VarRef
        Every ``component.variable`` the expression reads.
    """

    text: str
    variables: frozenset
    _tree: ast.Expression

    def evaluate(self, lookup: Callable[[VarRef], float]) -> float:
        """Value of the expression, reading each variable through ``lookup``.

        Parameters
        ----------
        lookup : callable
            ``lookup(VarRef) -> float``; its exceptions propagate unchanged.

        Returns
        -------
        float

        Raises
        ------
        ExpressionError
            On division by zero, overflow, a complex result, or a non-numeric
            value returned by ``lookup``.
        """
        try:
            return _Evaluator(self.text, lookup).visit(self._tree.body)
        except (ArithmeticError, RecursionError, MemoryError) as exc:   # bounded by parse()
            raise ExpressionError(f"arithmetic error ({exc or type(exc).__name__})",
                                  self.text) from None

    def __str__(self) -> str:
        return self.text


def parse(text: str) -> Expression:
    """Parse and validate ``text``; see the module docstring for the grammar.

    Raises
    ------
    ExpressionError
        Naming the offending token, e.g. ``function calls are not allowed at
        column 5: 'max(a.b, 1)'``.
    """
    if not isinstance(text, str):
        raise ExpressionError(f"expected a string, got {type(text).__name__}", repr(text))
    if len(text) > MAX_LENGTH:
        raise ExpressionError(f"longer than {MAX_LENGTH} characters", text)
    text = text.strip()
    if not text:
        raise ExpressionError("empty expression", text)
    try:
        tree = ast.parse(text, mode="eval")
    except SyntaxError as exc:
        raise _syntax_error(text, exc) from None
    except (RecursionError, MemoryError):      # the parser's own depth limits
        raise ExpressionError(f"nested deeper than {MAX_DEPTH} levels", text) from None
    except (ValueError, OverflowError) as exc:   # e.g. a NUL character
        raise ExpressionError(f"cannot parse ({exc})", text) from None
    if _depth(tree.body) > MAX_DEPTH:
        raise ExpressionError(f"nested deeper than {MAX_DEPTH} levels", text)
    variables: set[VarRef] = set()
    _check(tree.body, text, variables)
    return Expression(text, frozenset(variables), tree)


def evaluate(text: str, lookup: Callable[[VarRef], float]) -> float:
    """``parse(text).evaluate(lookup)``."""
    return parse(text).evaluate(lookup)


def _depth(root: ast.AST) -> int:
    """Nesting depth of a tree (iterative: any tree the parser made is measured)."""
    deepest, todo = 0, [(root, 1)]
    while todo:
        node, d = todo.pop()
        deepest = max(deepest, d)
        if deepest > MAX_DEPTH:
            break
        todo.extend((child, d + 1) for child in ast.iter_child_nodes(node)
                    if not isinstance(child, (ast.operator, ast.unaryop, ast.expr_context)))
    return deepest


def _syntax_error(text: str, exc: SyntaxError) -> ExpressionError:
    if text[-1] in "+-*/(":
        return ExpressionError("incomplete expression (ends with an operator)", text,
                               text[-1], len(text) - 1)
    col = min(max((exc.offset or 1) - 1, 0), len(text) - 1)
    rest = text[col:].split()
    token = rest[0] if rest else text[col:]
    reason = exc.msg if exc.msg and exc.msg != "invalid syntax" else "invalid syntax"
    if reason != "invalid syntax":
        reason = f"invalid syntax ({reason})"
    return ExpressionError(reason, text, token, col)


def _segment(text: str, node: ast.AST) -> tuple[str, int | None]:
    seg = ast.get_source_segment(text, node)
    return (seg if seg is not None else type(node).__name__), getattr(node, "col_offset", None)


def _varref(node: ast.Attribute) -> VarRef | None:
    """``a.b.c`` -> VarRef('a', 'b.c'); None when the chain does not start at a name."""
    parts: list[str] = []
    cur: ast.AST = node
    while isinstance(cur, ast.Attribute):
        parts.append(cur.attr)
        cur = cur.value
    if not isinstance(cur, ast.Name):
        return None
    return VarRef(cur.id, ".".join(reversed(parts)))


def _reject(node: ast.AST, text: str, reason: str) -> ExpressionError:
    seg, col = _segment(text, node)
    return ExpressionError(reason, text, seg, col)


def _check(node: ast.AST, text: str, variables: set[VarRef]) -> None:
    if isinstance(node, ast.BinOp):
        if type(node.op) not in _BINARY:
            raise _operator_error(node, text)
        _check(node.left, text, variables)
        _check(node.right, text, variables)
    elif isinstance(node, ast.UnaryOp):
        if type(node.op) not in _UNARY:
            raise _reject(node, text, f"operator {_op_symbol(node.op)!r} is not allowed")
        _check(node.operand, text, variables)
    elif isinstance(node, ast.Constant):
        if isinstance(node.value, bool) or not isinstance(node.value, (int, float)):
            raise _reject(node, text, "only numbers are allowed as constants")
        try:
            finite = math.isfinite(float(node.value))
        except OverflowError:
            finite = False
        if not finite:
            raise _reject(node, text, "the number is too large for a double (|x| < 1.8e308)")
    elif isinstance(node, ast.Attribute):
        ref = _varref(node)
        if ref is None:
            raise _reject(node, text, "attribute access is only allowed as component.variable")
        variables.add(ref)
    else:
        raise _reject(node, text, _KIND.get(type(node), f"{type(node).__name__} is not allowed"))


_SYMBOLS = {ast.FloorDiv: "//", ast.Mod: "%", ast.MatMult: "@", ast.BitAnd: "&",
            ast.BitOr: "|", ast.BitXor: "^", ast.LShift: "<<", ast.RShift: ">>",
            ast.Invert: "~", ast.Not: "not"}


def _op_symbol(op: ast.AST) -> str:
    return _SYMBOLS.get(type(op), type(op).__name__)


def _operator_error(node: ast.BinOp, text: str) -> ExpressionError:
    symbol = _op_symbol(node.op)
    left_end = getattr(node.left, "end_col_offset", None)
    col = text.find(symbol, left_end) if left_end is not None else -1
    return ExpressionError(f"operator {symbol!r} is not allowed (use + - * / **)", text,
                           symbol, col if col >= 0 else None)


class _Evaluator:
    """Walks a validated tree in float arithmetic."""

    def __init__(self, text: str, lookup: Callable[[VarRef], float]):
        self.text = text
        self.lookup = lookup

    def visit(self, node: ast.AST) -> float:
        if isinstance(node, ast.Constant):
            return float(node.value)
        if isinstance(node, ast.Attribute):
            return self._variable(node)
        if isinstance(node, ast.UnaryOp):
            return _UNARY[type(node.op)](self.visit(node.operand))
        left, right = self.visit(node.left), self.visit(node.right)
        try:
            value = _BINARY[type(node.op)](left, right)
        except ZeroDivisionError:
            raise _reject(node, self.text, "division by zero") from None
        except (OverflowError, ValueError) as exc:
            raise _reject(node, self.text, f"arithmetic error ({exc})") from None
        if not math.isfinite(value):
            raise _reject(node, self.text, "result is not finite")
        return value

    def _variable(self, node: ast.Attribute) -> float:
        ref = _varref(node)
        value = self.lookup(ref)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            try:
                value = float(value)
            except (TypeError, ValueError):
                raise _reject(node, self.text, f"{ref} is not numeric (got {value!r})") from None
        return float(value)
