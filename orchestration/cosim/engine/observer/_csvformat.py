"""CSV text of numeric rows: one function, and the child process that uses it.

This file imports only the standard library, so :mod:`cosim.engine.observer.csvstream` can run
it as a script in a child Python (``python -I -S _csvformat.py``, protocol below)
without importing :mod:`cosim`. The parent formats with the same
:func:`format_rows` when it writes inline, so both ways give the same bytes.

Text of a row ``(t, y1, y2, ...)``: ``t`` with ``%.15g`` (the time grid
``t0 + n h`` printed without round-off noise), every value with ``repr`` (the
shortest text that reads back to the same double; ``nan`` where undefined).

Raw rows and a column plan
--------------------------
A stream may carry *raw* rows of ``width`` doubles (``raw[0]`` the time) and a
*plan* that makes the CSV columns from them, so the recording process only
copies numbers and the arithmetic runs where the text is made. A plan is a
list of expressions, one per column, over raw indices; each is the IEEE
operations it spells, in the order it spells them (the same bits as the
Python it stands for)::

    ["v", i]             raw[i]
    ["-", a, b]          a - b          (a, b expressions)
    ["+", a, b]          a + b
    ["nan"]              nan

No plan: the columns are ``raw[1:]``.

Child protocol: ``python -I -S _csvformat.py``: one formatter process serves
any number of files. The parent writes frames ``<I stream, <B kind, <I n``
followed by ``n`` payload bytes to the child's stdin:

* kind 0, open: payload JSON ``{"path", "width", "plan"}``; the file (its
  header already written) is opened for appending;
* kind 1, rows: whole raw rows as native ``float64`` bytes; their text is
  appended and the file flushed;
* kind 2, close: the file is closed and the child answers on its stdout with
  ``<I stream, <I m`` and ``m`` bytes of error text (``m = 0``: the file is
  complete).

At end of input the child closes what is open and exits 0.
"""

from __future__ import annotations

import os
import struct
import sys
from array import array

__all__ = ["format_rows", "compile_plan", "expression"]


def _expr(op, at) -> str:
    """Python text of the plan expression ``op``; ``at(i)`` is the text of raw index ``i``."""
    if isinstance(op, (list, tuple)) and op:
        name, *args = op
        if name == "v" and len(args) == 1 and type(args[0]) is int and args[0] >= 0:
            return at(args[0])
        if name in ("-", "+") and len(args) == 2:
            return f"({_expr(args[0], at)} {name} {_expr(args[1], at)})"
        if name == "nan" and not args:
            return "NAN"
    raise ValueError(f"bad column plan operation {op!r}")


expression = _expr


def compile_plan(plan):
    """``f(raw_row) -> tuple`` of the plan's columns (module docstring); None for no plan.

    ``f.row(values, i)`` is the CSV line of the raw row starting at ``values[i]``.
    """
    if plan is None:
        return None
    exprs = [_expr(op, lambda i: f"r[{i}]") for op in plan]
    body = "(" + ", ".join(exprs) + ",)" if exprs else "()"
    env = {"NAN": float("nan"), "FMT": _row_format(len(exprs))}
    fn = eval("lambda r: " + body, env)  # noqa: S307 - built from checked ops
    fn.ncols = len(exprs)
    # the same expressions on row i of a flat list, straight into the row's text
    at = [_expr(op, lambda k: f"r[i + {k}]") for op in plan]
    fn.row = eval("lambda r, i: FMT % (" + ", ".join(["r[i]"] + at) + ",)", env)  # noqa: S307
    return fn


def _row_format(ncols: int) -> str:
    """``%`` format of one row: the time with ``%.15g``, each column with ``%r`` (= ``repr``)."""
    return "%.15g" + ",%r" * ncols + "\n"


def format_rows(values, width: int, plan=None) -> str:
    """CSV text of ``len(values) // width`` rows (module docstring).

    Parameters
    ----------
    values : sequence of float
        Row-major raw values; ``values[k * width]`` is row ``k``'s time (s).
    width : int
        Raw values per row, time included (>= 1).
    plan : callable, optional
        :func:`compile_plan`'s function; default: the columns are the raw values.
    """
    vals = values.tolist() if isinstance(values, array) else list(values)
    if plan is None and width == 1:
        return "".join("%.15g\n" % t for t in vals)
    if plan is not None and not getattr(plan, "ncols", 1):      # the time column only
        return "".join("%.15g\n" % vals[i] for i in range(0, len(vals), width))
    if plan is None:
        fmt = _row_format(width - 1)
        return "".join([fmt % tuple(vals[i:i + width]) for i in range(0, len(vals), width)])
    row = plan.row
    return "".join([row(vals, i) for i in range(0, len(vals), width)])


FRAME = struct.Struct("<IBI")
ACK = struct.Struct("<II")


class _File:
    """One open output of the child: file, raw width, compiled plan."""

    def __init__(self, spec: dict):
        self.width = int(spec["width"])
        self.plan = compile_plan(spec.get("plan"))
        self.out = open(spec["path"], "a", newline="")

    def rows(self, data: bytes) -> None:
        self.out.write(format_rows(array("d", data), self.width, self.plan))
        self.out.flush()


def _read(stream, n: int) -> bytes:
    data = b""
    while len(data) < n:
        chunk = stream.read(n - len(data))
        if not chunk:
            raise EOFError
        data += chunk
    return data


def _serve() -> int:
    """Child main loop: frames on stdin -> CSV files (module docstring)."""
    import json
    stdin, stdout = sys.stdin.buffer, sys.stdout.buffer
    files: dict[int, _File] = {}
    while True:
        try:
            sid, kind, n = FRAME.unpack(_read(stdin, FRAME.size))
            payload = _read(stdin, n)
        except EOFError:
            break
        if kind == 0:
            files[sid] = _File(json.loads(payload))
        elif kind == 1:
            files[sid].rows(payload)
        else:
            error = b""
            try:
                files.pop(sid).out.close()
            except (KeyError, OSError) as exc:
                error = repr(exc).encode()
            stdout.write(ACK.pack(sid, len(error)) + error)
            stdout.flush()
    for f in files.values():
        f.out.close()
    return 0


if __name__ == "__main__":  # pragma: no cover - exercised through cosim.engine.observer.csvstream
    code = _serve()
    sys.stdout.flush()
    os._exit(code)          # every file is closed: skip the interpreter's teardown
