"""CSV text of numeric rows: one function, and the child process that uses it.

This file imports only the standard library, so :mod:`cosim.csvstream` can run
it as a script in a child Python (``python -I _csvformat.py PATH NCOLS``)
without importing :mod:`cosim`. The parent formats with the same
:func:`format_rows` when it writes inline, so both ways give the same bytes.

Text of a row ``(t, y1, y2, ...)``: ``t`` with ``%.15g`` (the time grid
``t0 + n h`` printed without round-off noise), every value with ``repr`` (the
shortest text that reads back to the same double; ``nan`` where undefined).

Child protocol: the parent writes rows as native ``float64`` (``array('d')``
bytes, ``NCOLS`` values a row, whole rows only) to the child's stdin; the child
appends their text to ``PATH`` and flushes after every chunk it reads; at end
of input it flushes, closes and exits 0.
"""

from __future__ import annotations

import os
import sys
from array import array

__all__ = ["format_rows"]


def format_rows(values, ncols: int) -> str:
    """CSV text of ``len(values) // ncols`` rows (module docstring).

    Parameters
    ----------
    values : sequence of float
        Row-major values; ``values[k * ncols]`` is row ``k``'s time (s).
    ncols : int
        Values per row, time included (>= 1).
    """
    vals = values.tolist() if isinstance(values, array) else list(values)
    if ncols == 1:
        return "".join("%.15g\n" % t for t in vals)
    parts = []
    add = parts.append
    for i in range(0, len(vals), ncols):
        add("%.15g," % vals[i] + ",".join(map(repr, vals[i + 1:i + ncols])) + "\n")
    return "".join(parts)


def _serve(path: str, ncols: int) -> int:
    """Child main loop: stdin bytes -> appended CSV text (module docstring)."""
    row_bytes = 8 * ncols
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
                out.write(format_rows(array("d", data[:whole]), ncols))
                out.flush()
    return 0 if not pending else 1


if __name__ == "__main__":  # pragma: no cover - exercised through cosim.csvstream
    code = _serve(sys.argv[1], int(sys.argv[2]))
    sys.stdout.flush()
    os._exit(code)          # the file is closed: skip the interpreter's teardown
