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
    ["i", a]             int(a)         (an Integer, Enumeration or Boolean value: ``3``, not ``3.0``)
    ["s", key, a]        the String number int(a) of the string table ``key``
                         (:func:`register_strings`; inline formatting only), CSV-quoted

No plan: the columns are ``raw[1:]``.

Child protocol: ``python -I -S _csvformat.py``: one formatter process serves
any number of files. The parent writes frames ``<I stream, <B kind, <I n``
followed by ``n`` payload bytes to the child's stdin:

* kind 0, open: payload JSON ``{"path", "width", "plan", "group"}``; the file
  (its header already written) is opened for appending;
* kind 1, rows: whole raw rows as native ``float64`` bytes; their text is
  appended with ``write(2)`` calls (no buffer left behind);
* kind 2, close: the file is closed and the child answers on its stdout with
  ``<I stream, <i errno, <I m`` and ``m`` bytes of error text (``m = 0``: the
  file is complete).

Whole lines, one last time: a chunk of rows that cannot be written whole
(disk full) is cut off again (``ftruncate`` to the size before it), so a file
only ever holds whole lines. The streams of one ``group`` (``results.csv`` and
``energy.csv`` of a run, fed the same chunks in turn) then all stop at the
chunk before the failed one: a stream that already took that chunk is cut
back too, and every later chunk of the group is dropped. The failing
stream's answer is sent at once (its close sends none), so the parent learns
of the failure at its next hand-off; the others answer ``m = 0`` at close.

The child ignores SIGINT and SIGTERM (a Ctrl-C reaches the whole process
group): it writes what the parent sends until its stdin ends, then closes
what is open and exits 0.
"""

from __future__ import annotations

import os
import signal
import struct
import sys
import weakref
from array import array
from operator import itemgetter

__all__ = ["format_rows", "compile_plan", "column", "StringTable", "register_strings"]


class _CSVText(str):
    """A CSV field already quoted: ``%r`` gives it as it is."""

    def __repr__(self) -> str:
        return str(self)


class StringTable:
    """The String values of a run, numbered: a String variable's bus slot holds its number.

    Every distinct text is kept once (``texts``), with its UTF-8 bytes for
    ``fmi2SetString`` and its CSV field (always in double quotes, a quote
    doubled: RFC 4180), so the numbers stay valid for the whole run.
    """

    def __init__(self):
        self.texts: list[str] = []
        self.raw: list[bytes] = []
        self.csv: list[_CSVText] = []
        self._number: dict[str, int] = {}
        self.number("")        # number 0: the text of a slot not yet written

    def number(self, text: str) -> float:
        """The number of ``text`` (added if new), as the float the bus holds."""
        k = self._number.get(text)
        if k is None:
            k = self._number[text] = len(self.texts)
            self.texts.append(text)
            self.raw.append(text.encode("utf-8"))
            self.csv.append(_CSVText('"' + text.replace('"', '""') + '"'))
        return float(k)


_TABLES = weakref.WeakValueDictionary()      # key -> StringTable, while its run holds it


def register_strings(table: StringTable) -> int:
    """Make ``table`` known to column plans (their ``["s", key, a]``) while anything holds
    it (the run's bus, a compiled plan); returns ``key``."""
    _TABLES[id(table)] = table
    return id(table)



def column(op, at=itemgetter):
    """``value(row)`` of the plan expression ``op`` (module docstring) on a raw row: the IEEE
    operations it spells, in the order it spells them. ``at(k)`` makes the function
    ``row -> value`` of raw index ``k`` (default ``row[k]``)."""
    if isinstance(op, (list, tuple)) and op:
        name, *args = op
        if name == "v" and len(args) == 1 and type(args[0]) is int and args[0] >= 0:
            return at(args[0])
        if name in ("-", "+") and len(args) == 2:
            x, y = column(args[0], at), column(args[1], at)
            if name == "-":
                return lambda r: x(r) - y(r)
            return lambda r: x(r) + y(r)
        if name == "nan" and not args:
            return lambda r: _NAN
        if name == "i" and len(args) == 1:
            x = column(args[0], at)
            return lambda r: int(x(r))
        if name == "s" and len(args) == 2 and args[0] in _TABLES:
            texts, x = _TABLES[args[0]].csv, column(args[1], at)   # the plan holds the table
            return lambda r: texts[int(x(r))]
    raise ValueError(f"bad column plan operation {op!r}")


_NAN = float("nan")


def _reach(op) -> int:
    """One more than the largest raw index the (checked) plan expression ``op`` reads."""
    if op[0] == "v":
        return op[1] + 1
    return max([_reach(a) for a in op[1:] if isinstance(a, (list, tuple))], default=0)


def compile_plan(plan):
    """``f(raw_row) -> tuple`` of the plan's columns (module docstring); None for no plan.

    ``f.row(values, i)`` is the CSV line of the raw row starting at ``values[i]``.
    """
    if plan is None:
        return None
    cols = tuple(column(op) for op in plan)
    fmt = _row_format(len(cols))
    reach = max([1, *(_reach(op) for op in plan)])
    if cols and all(op[0] == "v" for op in plan):        # copies only: one C call per row
        pick = itemgetter(0, *(op[1] for op in plan))

        def row(r, i):
            return fmt % pick(r[i:i + reach])
    else:
        def row(r, i):
            v = r[i:i + reach]
            return fmt % (v[0], *[f(v) for f in cols])

    def fn(r):
        return tuple(f(r) for f in cols)
    fn.ncols = len(cols)
    fn.row = row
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
ACK = struct.Struct("<IiI")


def write_all(fd: int, data: bytes, size: int) -> int:
    """Append ``data`` to ``fd`` (at ``size`` bytes) whole or not at all; the new size.

    A failed or short write is undone (``ftruncate`` back to ``size``) and
    its ``OSError`` raised, so the file never ends inside a line.
    """
    view, done = memoryview(data), 0
    try:
        while done < len(view):
            n = os.write(fd, view[done:])
            if n <= 0:
                raise OSError(28, os.strerror(28))          # ENOSPC: nothing more fits
            done += n
    except OSError:
        try:
            os.ftruncate(fd, size)
        except OSError:  # pragma: no cover - shrinking a regular file does not fail
            pass
        raise
    return size + done


class _File:
    """One open output of the child: file, raw width, compiled plan, group."""

    def __init__(self, spec: dict):
        self.width = int(spec["width"])
        self.plan = compile_plan(spec.get("plan"))
        self.group = spec.get("group")
        self.fd = os.open(spec["path"], os.O_WRONLY | os.O_APPEND)
        self.size = os.fstat(self.fd).st_size
        self.start = self.size           # size before the last chunk written
        self.chunks = 0                  # chunks written whole
        self.last_t = None               # time of the last row in the file
        self.failed = False              # this stream's group stopped writing
        self.answered = False            # the close answer was sent already

    def rows(self, data: bytes) -> None:
        values = array("d", data)
        text = format_rows(values, self.width, self.plan).encode()
        size = write_all(self.fd, text, self.size)
        self.start, self.size = self.size, size
        self.chunks += 1
        if values:
            self.last_t = values[len(values) - self.width]

    def cut_last(self) -> None:
        """Remove the last chunk again (its group could not write the same chunk)."""
        os.ftruncate(self.fd, self.start)
        self.size = self.start
        self.chunks -= 1

    def close(self) -> None:
        os.close(self.fd)


class _Failed(_File):
    """A stream whose file could not be opened: nothing is written to it."""

    def __init__(self, spec: dict):
        self.group, self.chunks, self.last_t, self.fd = spec.get("group"), 0, None, None
        self.failed = self.answered = False

    def close(self) -> None:
        pass


def _answer(stdout, sid: int, errno: int, text: bytes) -> None:
    stdout.write(ACK.pack(sid, errno, len(text)) + text)
    stdout.flush()


def _fail(files: dict, sid: int, exc: OSError, stdout) -> None:
    """Stream ``sid`` could not write a chunk: stop its group there and answer at once."""
    bad = files[sid]
    for other in files.values():
        if other is not bad and other.group is not None and other.group == bad.group:
            if other.chunks > bad.chunks and not other.failed:
                other.cut_last()
            other.failed = True
    bad.failed = bad.answered = True
    kept = "no row" if bad.last_t is None else f"the row at t = {bad.last_t:.15g} s"
    text = f"{exc.strerror or exc}; the file ends with {kept}"
    _answer(stdout, sid, exc.errno or 5, text.encode())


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
            spec = json.loads(payload)
            try:
                files[sid] = _File(spec)
            except OSError as exc:           # answered at once; its rows are dropped
                files[sid] = _Failed(spec)
                _fail(files, sid, exc, stdout)
        elif kind == 1:
            f = files[sid]
            if f.failed:
                continue                 # its group stopped at a failed chunk
            try:
                f.rows(payload)
            except OSError as exc:
                _fail(files, sid, exc, stdout)
        else:
            errno, error = 0, b""
            f = files.pop(sid, None)
            try:
                if f is None:
                    raise KeyError(f"stream {sid} is not open")
                f.close()
            except (KeyError, OSError) as exc:
                errno, error = getattr(exc, "errno", None) or 5, repr(exc).encode()
            if f is None or not f.answered:
                _answer(stdout, sid, errno, error)
    for f in files.values():
        f.close()
    return 0


if __name__ == "__main__":  # pragma: no cover - exercised through cosim.engine.observer.csvstream
    for _sig in (signal.SIGINT, signal.SIGTERM):   # the parent decides when to stop
        signal.signal(_sig, signal.SIG_IGN)
    code = _serve()
    sys.stdout.flush()
    os._exit(code)          # every file is closed: skip the interpreter's teardown
