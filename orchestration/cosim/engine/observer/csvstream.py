"""Stream rows of floats to a CSV file, formatting inline or in a child process.

Turning a double into its shortest round-trip text costs about 0.4 us in
CPython; a run recording 30 values per millisecond spends more time on text
than on the orchestration itself. :class:`ChildCSVStream` therefore hands the
rows as packed ``float64`` bytes, in batches, to a child Python that does the
formatting on the other core (:mod:`cosim.engine.observer._csvformat`). :class:`InlineCSVStream`
formats in this process. Both write the same bytes (one formatting function).

Durability
----------
A row is handed on (to the file, or to the formatter, which flushes every
chunk it gets) by the first write at least ``flush_interval`` seconds of wall
time after the previous hand-off, when 32 KiB are buffered, and at
:meth:`CSVStream.close`, which an FMU failure also reaches: nothing finished
before a failure is lost. Only if this process is killed outright (a segfault
inside an FMU) can the rows since the last hand-off be missing. ``flush_interval = 0`` writes and flushes every row inline: the old,
slower, crash-proof behaviour.

Whole lines
-----------
Every chunk of rows goes to the file in ``write(2)`` calls of its whole
text; a chunk that does not fit (disk full, file too large) is cut off again
(``ftruncate`` back to the size before it), here and in the formatter, so a
file never ends inside a line. The streams fed by one :class:`RowBlock`
(``results.csv`` and ``energy.csv``) stop at the same chunk: when one cannot
take a chunk, a stream that already took it is cut back and the block hands
on nothing more, so both files end at the same row. The error (an
``OSError`` naming the file, raised by the next hand-off or by
:meth:`CSVStream.close`) ends the run.
"""

from __future__ import annotations

import abc
import errno
import itertools
import json
import os
import select
import subprocess
import sys
from time import perf_counter
from array import array
from pathlib import Path
from typing import Sequence

from cosim.engine.observer._csvformat import ACK, FRAME, compile_plan, format_rows, write_all

__all__ = ["CSVStream", "InlineCSVStream", "ChildCSVStream", "ChildFileError", "RowBlock",
           "open_csv_stream", "new_group"]

_CHILD_SCRIPT = Path(__file__).with_name("_csvformat.py")
_writev = getattr(os, "writev", None)       # POSIX; elsewhere one write per part
_BATCH_VALUES = 4096       # values (32 KiB) that make a batch whatever the clock says
_PIPE_BYTES = 1 << 20      # pipe buffer asked for, so the parent never waits on the child
_GROUPS = itertools.count(1)


def new_group() -> int:
    """A fresh group number for streams that must end at the same row (:class:`RowBlock`)."""
    return next(_GROUPS)


def _write_header(path: Path, text: str) -> None:
    """Create (truncate) ``path`` holding the header line, whole or empty."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_CLOEXEC, 0o666)
    try:
        write_all(fd, text.encode(), 0)
    except OSError as exc:
        raise OSError(exc.errno, exc.strerror, str(path)) from None
    finally:
        os.close(fd)


class CSVStream(abc.ABC):
    """A CSV file of numeric rows: the header now, then :meth:`write` per row.

    Parameters
    ----------
    path : Path
        The file (created; parent folders too).
    header : sequence of str
        Column names; the first is ``time``.
    flush_interval : float
        Longest wall time (s) a written row may stay in memory.
    width, plan : optional
        Raw rows of ``width`` doubles and the column plan that turns them into
        the ``len(header) - 1`` columns after the time (:mod:`cosim.engine.observer._csvformat`);
        default: the rows are the columns.
    group : int, optional
        Streams of one group (:func:`new_group`) end at the same row when one
        of them fails (module docstring).
    """

    def __init__(self, path: Path, header: Sequence[str], flush_interval: float,
                 width: int | None = None, plan: Sequence | None = None,
                 group: int | None = None):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.ncols = len(header)
        self.width = self.ncols if width is None else int(width)
        self.plan = None if plan is None or (not plan and self.width == 1) else \
            [list(op) for op in plan]
        if self.plan is not None and len(self.plan) != self.ncols - 1:
            raise ValueError(f"{self.path}: the column plan has {len(self.plan)} columns, the "
                             f"header {self.ncols - 1} after the time")
        self._plan_fn = compile_plan(self.plan)
        self.flush_interval = float(flush_interval)
        self.group = group
        self.rows = 0
        _write_header(self.path, ",".join(header) + "\n")
        self._buf = array("d")
        self._batch = _BATCH_VALUES
        self._t_flush = perf_counter()
        self.closed = False

    def write(self, t: float, values: Sequence[float]) -> None:
        """Append the row ``(t, *values)``: time (s), then ``width - 1`` values."""
        self._buf.append(t)
        self._buf.extend(values)
        self._row_done()

    def write_parts(self, t: float, *parts: Sequence[float]) -> None:
        """Append the row ``(t, *parts[0], *parts[1], ...)`` (``width`` values in all)."""
        buf = self._buf
        buf.append(t)
        for part in parts:
            buf.extend(part)
        self._row_done()

    def write_raw(self, data) -> None:
        """Append whole raw rows (``k * width`` native ``float64`` values as bytes) and hand
        every buffered row on now (:class:`RowBlock` decides when)."""
        self._buf.frombytes(data)
        self.rows += len(data) // (8 * self.width)
        self._t_flush = perf_counter()
        self.flush()

    def _row_done(self) -> None:
        self.rows += 1
        now = perf_counter()
        if now - self._t_flush >= self.flush_interval or len(self._buf) >= self._batch:
            self._t_flush = now
            self.flush()

    def flush(self) -> None:
        """Hand every buffered row on toward the file."""
        if self._buf:
            buf, self._buf = self._buf, array("d")
            try:
                self._emit(buf)
            except OSError as exc:
                if isinstance(exc, ChildFileError) or exc.filename:
                    raise
                raise OSError(exc.errno, exc.strerror or str(exc), str(self.path)) from exc

    @abc.abstractmethod
    def _emit(self, values: array) -> None:
        """Send whole rows on (to the file or the formatter)."""

    def cut_last(self) -> None:
        """Take the last chunk handed on out of the file again, if this stream can
        (another stream of its group could not write it); the formatter does it
        for its own streams."""

    def end_writing(self) -> None:
        """Flush and say no more rows come (the formatter goes on meanwhile); idempotent.

        Closing several streams is quicker as ``end_writing()`` on all, then
        :meth:`close` on all: the formatter finishes them while nobody waits.
        """
        if not self.closed:
            self.closed = True
            self.flush()
            self._end()

    def close(self) -> None:
        """:meth:`end_writing`, then wait until the file is complete; idempotent."""
        self.end_writing()
        self._finish()

    def _end(self) -> None:
        """Signal the end of the rows."""

    def _finish(self) -> None:
        """Release the file or child (called once or more)."""


class InlineCSVStream(CSVStream):
    """Formats in this process (module docstring)."""

    def __init__(self, path: Path, header: Sequence[str], flush_interval: float = 0.1,
                 width: int | None = None, plan: Sequence | None = None,
                 group: int | None = None):
        super().__init__(path, header, flush_interval, width, plan, group)
        self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CLOEXEC)
        self._size = self._start = os.fstat(self._fd).st_size
        self._last_t = self._prev_t = None      # time of the file's last row, and before it

    def _emit(self, values: array) -> None:
        text = format_rows(values, self.width, self._plan_fn).encode()
        try:
            size = write_all(self._fd, text, self._size)      # whole, or undone and raised
        except OSError as exc:
            kept = "no row" if self._last_t is None else f"the row at t = {self._last_t:.15g} s"
            raise OSError(exc.errno, f"{exc.strerror}; the file ends with {kept}",
                          str(self.path)) from None
        self._start, self._size = self._size, size
        if values:
            self._prev_t, self._last_t = self._last_t, values[len(values) - self.width]

    def cut_last(self) -> None:
        if self._fd is not None and self._start < self._size:
            os.ftruncate(self._fd, self._start)
            self._size = self._start
            self._last_t = self._prev_t

    def _end(self) -> None:
        fd, self._fd = self._fd, None
        if fd is not None:
            os.close(fd)


class _Formatter:
    """The one formatter child of this process, shared by every :class:`ChildCSVStream`.

    One process for all files keeps this process plus one formatter on a
    2-core machine (a child per file made three runnable processes at every
    hand-off, which cost the stepping loop about 6 %); it is started on first
    use, kept for later runs, and replaced after a fork or a death.
    """

    _current: "_Formatter | None" = None

    def __init__(self):
        self.pid = os.getpid()
        self.proc = subprocess.Popen([sys.executable, "-I", "-S", str(_CHILD_SCRIPT)],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE)
        self.fd = self.proc.stdin.fileno()
        self.out_fd = self.proc.stdout.fileno()     # read raw (select must see every byte)
        _widen_pipe(self.fd)
        self.next_id = 1
        self.acks: dict[int, tuple[int, bytes]] = {}
        self._inbuf = bytearray()

    @classmethod
    def get(cls) -> "_Formatter":
        f = cls._current
        if f is None or f.pid != os.getpid() or f.proc.poll() is not None:
            f = cls._current = cls()
        return f

    def send(self, sid: int, kind: int, payload) -> None:
        data = memoryview(payload).cast("B") if isinstance(payload, array) else memoryview(payload)
        frame = memoryview(FRAME.pack(sid, kind, len(data)))
        try:
            done = _writev(self.fd, (frame, data)) if _writev else 0   # one call per frame
            for part in (frame, data):
                skip = min(done, len(part))
                done -= skip
                part = part[skip:]
                while part:                              # the rest of a partial write
                    part = part[os.write(self.fd, part):]
        except OSError:              # a broken pipe, or its end already closed
            raise OSError(errno.EPIPE, self.error()) from None

    def _parse(self) -> None:
        """Move every complete answer in the input buffer into :attr:`acks`."""
        buf = self._inbuf
        while len(buf) >= ACK.size:
            sid, code, n = ACK.unpack_from(buf)
            if len(buf) < ACK.size + n:
                return
            self.acks[sid] = (code, bytes(buf[ACK.size:ACK.size + n]))
            del buf[:ACK.size + n]

    def _read_some(self) -> bool:
        """Read what the child wrote (blocking); False at its end of output."""
        try:
            data = os.read(self.out_fd, 65536)
        except OSError:
            return False
        self._inbuf += data
        self._parse()
        return bool(data)

    def poll(self) -> None:
        """Take in, without waiting, the answers the child sent so far (an early failure)."""
        try:
            while select.select([self.out_fd], [], [], 0)[0]:
                if not self._read_some():
                    return
        except (OSError, ValueError):  # pragma: no cover - a closed pipe: the next send says it
            pass

    def failure(self, sid: int) -> tuple[int, bytes] | None:
        """The child's early answer for stream ``sid`` (a chunk it could not write), or None."""
        got = self.acks.get(sid)
        return got if got is not None and got[1] else None

    def wait_closed(self, sid: int) -> tuple[int, bytes]:
        """Block until the child confirms stream ``sid`` closed; (errno, error text), b"" if none."""
        while sid not in self.acks:
            if not self._read_some():
                raise OSError(errno.EIO, self.error())
        return self.acks.pop(sid)

    def error(self) -> str:
        code = self.proc.poll()
        if code is None:
            return "the CSV formatter process stopped answering"
        err = self.proc.stderr.read().decode(errors="replace").strip()
        return f"the CSV formatter process ended (exit {code}){': ' + err if err else ''}"


class ChildCSVStream(CSVStream):
    """Formats in this process's formatter child, fed packed ``float64`` rows.

    Raises
    ------
    OSError
        The child could not be started, or it failed (the message names the
        file; nothing is dropped silently).
    """

    def __init__(self, path: Path, header: Sequence[str], flush_interval: float = 0.1,
                 width: int | None = None, plan: Sequence | None = None,
                 group: int | None = None):
        super().__init__(path, header, flush_interval, width, plan, group)
        self._formatter = _Formatter.get()
        self._id = self._formatter.next_id
        self._formatter.next_id += 1
        # absolute: the formatter was started in the working folder of its first stream
        spec = {"path": os.path.abspath(self.path), "width": self.width, "plan": self.plan,
                "group": group}
        self._call(0, json.dumps(spec).encode())
        self._waiting = False
        self._reported = False      # the child's failure was raised already

    def _call(self, kind: int, payload) -> None:
        try:
            self._formatter.send(self._id, kind, payload)
        except OSError as exc:
            raise OSError(exc.errno, exc.strerror, str(self.path)) from None

    def _emit(self, values: array) -> None:
        if self._reported:
            return                   # the child drops this stream's rows since its failure
        f = self._formatter
        f.poll()
        failed = f.failure(self._id)
        if failed is not None:
            self._reported = True
            raise ChildFileError(failed[0], failed[1].decode(errors="replace"), str(self.path))
        self._call(1, values)

    def _end(self) -> None:
        self._call(2, b"")
        self._waiting = True

    def _finish(self) -> None:
        if not self._waiting:
            return
        self._waiting = False
        try:
            code, error = self._formatter.wait_closed(self._id)
        except OSError as exc:
            raise OSError(exc.errno, exc.strerror, str(self.path)) from None
        if error and not self._reported:
            self._reported = True
            raise ChildFileError(code or errno.EIO, error.decode(errors="replace"), str(self.path))


class ChildFileError(OSError):
    """The formatter could not write this stream's file (its own error, e.g. disk full)."""


class RowBlock:
    """Raw rows ``(t, *source_0, *source_1, ...)`` copied byte for byte from fixed buffers.

    The recording hot path: :meth:`write` stores the time and copies each
    source (a ctypes ``c_double`` array or an ``array("d")``, never resized)
    into a preallocated block with one ``memoryview`` slice assignment each,
    no Python float per value. The same rows go to every attached stream
    (each makes its own columns with its column plan, :mod:`cosim.engine.observer._csvformat`).
    Rows are handed on under the :class:`CSVStream` rule: by the first write
    at least ``flush_interval`` s after the previous hand-off, when the block
    is full (32 KiB), and by :meth:`flush`.

    Parameters
    ----------
    streams : sequence of CSVStream
        Each with ``width == 1 + sum(len(source))``.
    sources : sequence of buffers of float64
    flush_interval : float
        Longest wall time (s) a row stays in the block; 0 hands on every row.

    Attributes
    ----------
    write : callable
        ``write(t)``: append one row, ``t`` the time (s), the sources as they are now.
    """

    def __init__(self, streams: Sequence[CSVStream], sources: Sequence, flush_interval: float):
        views = [memoryview(src).cast("B") for src in sources]
        self.width = 1 + sum(v.nbytes for v in views) // 8
        for st in streams:
            if st.width != self.width:
                raise ValueError(f"{st.path}: raw width {st.width}, the row block's is {self.width}")
        self.streams = tuple(streams)
        self.rows = 0
        cap = max(1, _BATCH_VALUES // self.width) * self.width       # doubles
        data = bytearray(8 * cap)
        B = memoryview(data)
        D = B.cast("d")
        spans, at = [], 8
        for v in views:
            spans.append((at, at + v.nbytes, v))
            at += v.nbytes
        interval = float(flush_interval)
        width = self.width
        state = {"k": 0, "t": perf_counter()}     # k: doubles used; t: last hand-off
        self._state, self._view = state, B
        self.failed: OSError | None = None        # a stream could not take a chunk

        def hand_on(k: int) -> None:
            state["k"] = 0
            if self.failed is not None:
                return                             # the files end at the failed chunk
            chunk = B[:8 * k]
            for j, st in enumerate(self.streams):
                try:
                    st.write_raw(chunk)
                except OSError as exc:
                    for done in self.streams[:j]:  # same last row in every file
                        done.cut_last()
                    self.failed = self._blame(st, exc)
                    raise self.failed from exc
            self.rows += k // width

        self._hand_on = hand_on
        # raw rows are plain doubles (module docstring of _csvformat): copied, never converted
        spans = tuple(spans)

        def write(t: float) -> None:
            k = state["k"]
            D[k] = t
            b = 8 * k
            for a, z, v in spans:
                B[b + a:b + z] = v
            k += width
            now = perf_counter()
            if k == cap or now - state["t"] >= interval:
                state["t"] = now
                hand_on(k)
            else:
                state["k"] = k
        self.write = write

    def observer(self, every: int = 1):
        """``observe(n, t)``: :meth:`write` at every ``every``-th step ``n`` (one call)."""
        write, every = self.write, int(every)
        if every == 1:
            return lambda n, t: write(t)

        def observe(n: int, t: float) -> None:
            if n % every:
                return
            write(t)
        return observe

    def _blame(self, stream: CSVStream, exc: OSError) -> OSError:
        """The error to raise: streams sharing one formatter child fail together when it
        fails, and that is reported on the block's first file (its rows went first)."""
        first = self.streams[0]
        shared = getattr(stream, "_formatter", None)
        if isinstance(exc, ChildFileError):
            return exc                  # that file's own error, not the formatter's
        if stream is not first and shared is not None and shared is getattr(first, "_formatter", None):
            return OSError(exc.errno, exc.strerror, str(first.path))
        return exc

    def flush(self) -> None:
        """Hand the rows in the block on to every stream."""
        k = self._state["k"]
        if k:
            self._state["t"] = perf_counter()
            self._hand_on(k)


def _widen_pipe(fd: int) -> None:
    """Ask Linux for a 1 MiB pipe buffer (``F_SETPIPE_SZ``); elsewhere keep the default."""
    try:
        import fcntl
        fcntl.fcntl(fd, getattr(fcntl, "F_SETPIPE_SZ", 1031), _PIPE_BYTES)
    except (ImportError, OSError):
        pass


def open_csv_stream(path: Path, header: Sequence[str], *, child: bool | None = None,
                    flush_interval: float = 0.1, width: int | None = None,
                    plan: Sequence | None = None, group: int | None = None) -> CSVStream:
    """A :class:`ChildCSVStream` or an :class:`InlineCSVStream`.

    Parameters
    ----------
    path, header, width, plan, group
        As :class:`CSVStream`.
    child : bool, optional
        Format in a child process; default: when this machine has more than
        one CPU and ``flush_interval > 0``.
    flush_interval : float
        Longest wall time (s) a row stays in memory; 0 writes every row inline.
    """
    if child is None:
        child = flush_interval > 0.0 and (os.cpu_count() or 1) > 1
    if child and flush_interval > 0.0:
        return ChildCSVStream(path, header, flush_interval, width, plan, group)
    return InlineCSVStream(path, header, flush_interval, width, plan, group)
