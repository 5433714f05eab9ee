"""Recorded rows reach the CSV file exactly, inline or through the formatter child."""

from __future__ import annotations

import math
import random
import struct
import time
from pathlib import Path

import pytest

from cosim.engine.observer.csvstream import ChildCSVStream, InlineCSVStream, open_csv_stream


def _awkward_doubles(n: int, seed: int = 3) -> list[float]:
    """Doubles whose shortest text is long or special: random bits, subnormals, -0.0, inf, nan."""
    rng = random.Random(seed)
    special = [0.0, -0.0, math.inf, -math.inf, math.nan, 5e-324, 2.2250738585072014e-308,
               1.7976931348623157e308, 0.1, 1 / 3]
    vals = []
    while len(vals) < n:
        x = struct.unpack("<d", rng.getrandbits(64).to_bytes(8, "little"))[0]
        vals.append(x if math.isfinite(x) else rng.choice(special))
    return special + vals


def _rows(n_rows: int, n_vals: int):
    vals = _awkward_doubles(n_rows * n_vals)
    return [(k * 1e-3, vals[k * n_vals:(k + 1) * n_vals]) for k in range(n_rows)]


def _same_bits(a: float, b: float) -> bool:
    return struct.pack("<d", a) == struct.pack("<d", b) or (math.isnan(a) and math.isnan(b))


@pytest.mark.parametrize("make", [
    lambda p, h: InlineCSVStream(p, h, flush_interval=0.0),
    lambda p, h: InlineCSVStream(p, h, flush_interval=0.1),
    lambda p, h: ChildCSVStream(p, h, flush_interval=0.1),
    lambda p, h: ChildCSVStream(p, h, flush_interval=0.0),
], ids=["inline-every-row", "inline-batched", "child", "child-every-write"])
def test_every_value_reads_back_to_the_same_double(tmp_path, make):
    rows = _rows(3000, 7)           # 3000 x 8 x 8 B = 192 KB: several batches and pipe fills
    path = tmp_path / "r.csv"
    s = make(path, ["time"] + [f"c.y{i}" for i in range(7)])
    for t, v in rows:
        s.write(t, v)
    s.close()
    s.close()                       # idempotent
    lines = path.read_text().splitlines()
    assert lines[0] == "time," + ",".join(f"c.y{i}" for i in range(7))
    assert len(lines) == 1 + len(rows) and s.rows == len(rows)
    for line, (t, v) in zip(lines[1:], rows):
        fields = line.split(",")
        assert fields[0] == "%.15g" % t
        assert all(_same_bits(float(f), x) for f, x in zip(fields[1:], v))


def test_child_and_inline_write_the_same_bytes(tmp_path):
    rows = _rows(500, 3)
    texts = []
    for k, child in enumerate((False, True)):
        path = tmp_path / f"{k}.csv"
        s = open_csv_stream(path, ["time", "a", "b", "c"], child=child)
        assert isinstance(s, ChildCSVStream if child else InlineCSVStream)
        for t, v in rows:
            s.write(t, v)
        s.close()
        texts.append(path.read_bytes())
    assert texts[0] == texts[1]
    assert texts[0].decode().splitlines()[1:] == [",".join(["%.15g" % t, *map(repr, v)]) for t, v in rows]


@pytest.mark.parametrize("plan", [None, []])
@pytest.mark.parametrize("child", [False, True])
def test_time_only_rows(tmp_path, child, plan):
    s = open_csv_stream(tmp_path / "t.csv", ["time"], child=child, width=1, plan=plan)
    for n in range(5):
        s.write(n * 0.1, ())
    s.close()
    assert (tmp_path / "t.csv").read_text() == "time\n0\n0.1\n0.2\n0.3\n0.4\n"


def test_rows_are_on_disk_within_the_flush_interval(tmp_path):
    """A row waits at most until the first write ``flush_interval`` s after the last hand-off."""
    path = tmp_path / "d.csv"
    s = ChildCSVStream(path, ["time", "y"], flush_interval=0.05)
    s.write(0.0, (1.0,))
    assert path.read_text().count("\n") == 1          # buffered: header only
    time.sleep(0.06)
    s.write(0.001, (2.0,))                            # past the interval: both rows handed on
    deadline = time.monotonic() + 5.0
    while path.read_text().count("\n") < 3 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert path.read_text().splitlines()[1:] == ["0,1.0", "0.001,2.0"]
    s.close()


def test_child_failure_is_an_error_naming_the_file(tmp_path, formatter_children):
    s = ChildCSVStream(tmp_path / "x.csv", ["time", "y"], flush_interval=0.0)
    (child,) = formatter_children.pids()
    formatter_children.kill(child)
    with pytest.raises(OSError, match=r"the CSV formatter process ended \(exit -9\).*x\.csv"):
        for n in range(20000):           # the first hand-off meets the dead child
            s.write(n * 1e-3, (float(n),))
        s.close()
    t = ChildCSVStream(tmp_path / "y.csv", ["time", "y"])   # a new formatter takes over
    t.write(0.0, (1.0,))
    t.close()
    assert (tmp_path / "y.csv").read_text() == "time,y\n0,1.0\n"


def test_one_formatter_serves_interleaved_files_and_survives_runs(tmp_path, formatter_children):
    """Several files through the process's one formatter child, interleaved, closed in any order."""
    streams = [ChildCSVStream(tmp_path / f"{k}.csv", ["time", "a"], flush_interval=0.0)
               for k in range(3)]
    assert len(formatter_children.pids()) == 1
    for n in range(300):
        for k, s in enumerate(streams):
            s.write(n * 1e-3, (float(k * 1000 + n),))
    for s in streams:
        s.end_writing()
    for s in reversed(streams):
        s.close()
    for k in range(3):
        lines = (tmp_path / f"{k}.csv").read_text().splitlines()
        assert len(lines) == 301 and lines[-1] == f"0.299,{float(k * 1000 + 299)!r}"


def _plan_value(op, row):
    """A column-plan expression evaluated as its definition says (module docstring of _csvformat)."""
    if op[0] == "v":
        return row[op[1]]
    if op[0] == "nan":
        return math.nan
    return _plan_value(op[1], row) - _plan_value(op[2], row)


@pytest.mark.parametrize("child", [False, True], ids=["inline", "formatter-child"])
def test_column_plan_computes_nested_differences_exactly(tmp_path, child):
    """Random plan expressions (nested differences of raw values, nan) over awkward doubles:
    the text a stream writes with the plan is Python's a - b, bit for bit (``repr`` round-trips),
    as the energy books' residual columns need."""
    rng = random.Random(7)
    width = 9

    def tree(depth):
        r = rng.random()
        if depth == 0 or r < 0.3:
            return ["v", rng.randrange(1, width)]
        return ["nan"] if r < 0.35 else ["-", tree(depth - 1), tree(depth - 1)]

    plan = [tree(4) for _ in range(12)] + [["-", ["-", ["v", 1], ["v", 2]], ["-", ["v", 3], ["v", 4]]]]
    vals = _awkward_doubles(40 * (width - 1))
    rows = [[k * 1e-3] + vals[k * (width - 1):(k + 1) * (width - 1)] for k in range(40)]
    path = tmp_path / "plan.csv"
    stream = open_csv_stream(path, ["time"] + [f"c{i}" for i in range(len(plan))], child=child,
                             width=width, plan=plan)
    for row in rows:
        stream.write(row[0], row[1:])
    stream.close()
    lines = path.read_text().splitlines()
    assert len(lines) == 1 + len(rows)
    for line, row in zip(lines[1:], rows):
        fields = line.split(",")
        assert fields[0] == "%.15g" % row[0]
        assert fields[1:] == [repr(_plan_value(op, row)) for op in plan]


def test_bad_plan_is_refused(tmp_path):
    for plan in ([["v", 1], ["exec", 2]], [["-", ["v", 1], ["v", -2]]]):
        with pytest.raises(ValueError, match="bad column plan operation"):
            InlineCSVStream(tmp_path / "bad.csv", ["time", *"ab"[:len(plan)]], width=3, plan=plan)
    with pytest.raises(ValueError, match="the column plan has 1 columns, the header 2"):
        InlineCSVStream(Path("/tmp/never.csv"), ["time", "a", "b"], width=3, plan=[["v", 1]])
