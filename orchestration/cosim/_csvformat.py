"""CSV text of numeric rows: one function, and the child process that uses it.

This file imports only the standard library, so :mod:`cosim.csvstream` can run
it as a script in a child Python (``python -I _csvformat.py PATH NCOLS``)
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
list of operations over raw indices (each the same IEEE operations, in the
same order, as the Python they replace, so the values are the same bits)::

    ["v", i]             raw[i]
    ["d", i, j]          raw[i] - raw[j]
    ["dd", i, j, k, l]   (raw[i] - raw[j]) - (raw[k] - raw[l])
    ["dv", i, j, k]      (raw[i] - raw[j]) - raw[k]
    ["vd", k, i, j]      raw[k] - (raw[i] - raw[j])
    ["nan"]              nan

No plan: the columns are ``raw[1:]``.

Child protocol: ``python -I -S _csvformat.py PATH WIDTH [PLAN_JSON]``; the
parent writes raw rows as native ``float64`` (``array('d')`` bytes, ``WIDTH``
values a row, whole rows only) to the child's stdin; the child appends their
text to ``PATH`` and flushes after every chunk it reads; at end of input it
flushes, closes and exits 0.
"""

from __future__ import annotations

import os
import sys
from array import array

__all__ = ["format_rows", "compile_plan"]

_OPS = {
    "v": "r[{0}]",
    "d": "(r[{0}] - r[{1}])",
    "dd": "((r[{0}] - r[{1}]) - (r[{2}] - r[{3}]))",
    "dv": "((r[{0}] - r[{1}]) - r[{2}])",
    "vd": "(r[{0}] - (r[{1}] - r[{2}]))",
    "nan": "NAN",
}


def compile_plan(plan):
    """``f(raw_row) -> tuple`` of the plan's columns (module docstring); None for no plan."""
    if plan is None:
        return None
    exprs = []
    for op in plan:
        name, *idx = op
        if name not in _OPS or not all(isinstance(i, int) and i >= 0 for i in idx):
            raise ValueError(f"bad column plan operation {op!r}")
        exprs.append(_OPS[name].format(*idx))
    body = "(" + ", ".join(exprs) + ",)" if exprs else "()"
    return eval("lambda r: " + body, {"NAN": float("nan")})  # noqa: S307 - built from checked ops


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
    parts = []
    add = parts.append
    if plan is None:
        for i in range(0, len(vals), width):
            add("%.15g," % vals[i] + ",".join(map(repr, vals[i + 1:i + width])) + "\n")
    else:
        for i in range(0, len(vals), width):
            add("%.15g," % vals[i] + ",".join(map(repr, plan(vals[i:i + width]))) + "\n")
    return "".join(parts)


def _serve(path: str, width: int, plan=None) -> int:
    """Child main loop: stdin bytes -> appended CSV text (module docstring)."""
    row_bytes = 8 * width
    stdin = sys.stdin.buffer
    pending = b""
    with open(path, "a", newline="") as out:
        while True:
            chunk = stdin.read1(1 << 20)
            if not chunk:
                break
            data = pending + chunk
            whole = len(data) - len(data) % row_bytes
            pending = data[whole:]
            if whole:
                out.write(format_rows(array("d", data[:whole]), width, plan))
                out.flush()
    return 0 if not pending else 1


if __name__ == "__main__":  # pragma: no cover - exercised through cosim.csvstream
    import json
    code = _serve(sys.argv[1], int(sys.argv[2]),
                  compile_plan(json.loads(sys.argv[3])) if len(sys.argv) > 3 else None)
    sys.stdout.flush()
    os._exit(code)          # the file is closed: skip the interpreter's teardown
