"""Fault injection into real ``cosim run`` processes: the figures of docs/reliability.md.

Usage::

    .venv/bin/python benchmarks/bench_faults.py [--signals 20] [--disk 3] [--seed 1]

Each trial starts ``cosim run teleop_foam --stop 600`` in its own session and

* ``--signals N``: waits until ``results.csv`` has rows, then a random 0-1.5 s
  more, and sends SIGINT to the process group (a terminal's Ctrl-C) or
  SIGTERM to the process (``kill``), at random;
* ``--disk N``: runs into a tmpfs of 1, 2 or 3 MB (needs root; skipped
  otherwise) until the disk is full.

Per trial it records the exit code, whether stderr holds a Python traceback,
and the output folder: whole lines only, both CSV files ending at the same
row, ``summary.json`` valid JSON (or absent, on a full disk), and for a stop
signal the rows lost: ``summary.steps + 1 - rows`` of each CSV file (every
step made must be in both files). It prints one line per trial and a tally.
Nothing here asserts; ``tests/test_faults.py`` is the test.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

COSIM = [sys.executable, "-c", "import sys; from cosim.cli import main; sys.exit(main())"]


def csv_state(path: Path) -> dict | None:
    if not path.is_file():
        return None
    data = path.read_bytes()
    rows = data.decode().splitlines()
    width = len(rows[0].split(",")) if rows else 0
    return {"rows": len(rows) - 1, "last": rows[-1].split(",", 1)[0] if len(rows) > 1 else None,
            "whole": data.endswith(b"\n") and all(len(r.split(",")) == width for r in rows)}


def judge(out: Path, code: int, err: str, expect: int) -> dict:
    res, en = csv_state(out / "results.csv"), csv_state(out / "energy.csv")
    try:
        summary = json.loads((out / "summary.json").read_text())
        valid = True
    except FileNotFoundError:
        summary, valid = None, None
    except ValueError:
        summary, valid = None, False
    lost = None
    if summary and summary.get("status") == "interrupted" and res and en:
        lost = max(summary["steps"] + 1 - res["rows"], summary["steps"] + 1 - en["rows"])
    return {"code": code, "expected": code == expect, "traceback": "Traceback" in err,
            "whole": all(s is None or s["whole"] for s in (res, en)),
            "same_last": (res is None) == (en is None) and (res is None or res["last"] == en["last"]),
            "summary_valid": valid, "rows": res["rows"] if res else 0, "lost": lost}


def wait_rows(path: Path, n: int, timeout: float = 120) -> None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        try:
            if sum(1 for _ in open(path, "rb")) > n:
                return
        except FileNotFoundError:
            pass
        time.sleep(0.02)


def signal_trial(rng: random.Random, root: Path, env: dict) -> dict:
    out = root / "out"
    sig, group = rng.choice([(signal.SIGINT, True), (signal.SIGTERM, False)])
    proc = subprocess.Popen(COSIM + ["run", "teleop_foam", "-o", str(out), "--stop", "600",
                                     "--no-progress"], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    wait_rows(out / "results.csv", 2)
    time.sleep(rng.uniform(0.0, 1.5))
    (os.killpg if group else os.kill)(proc.pid, sig)
    _, err = proc.communicate(timeout=120)
    row = judge(out, proc.returncode, err, 128 + sig)
    row["fault"] = signal.Signals(sig).name + (" to the group" if group else "")
    row["tmp_clean"] = os.listdir(env["TMPDIR"]) == []
    return row


def disk_trial(size_mb: int, root: Path, env: dict) -> dict | None:
    mnt = root / "mnt"
    mnt.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size_mb}M", "tmpfs", str(mnt)],
                      capture_output=True).returncode != 0:
        return None
    try:
        out = mnt / "out"
        done = subprocess.run(COSIM + ["run", "teleop_foam", "-o", str(out), "--stop", "40",
                                       "--no-progress"], env=env, capture_output=True, text=True)
        row = judge(out, done.returncode, done.stderr, 3)
        row["fault"] = f"disk full ({size_mb} MB tmpfs)"
        row["names_file"] = "results.csv: recording failed" in done.stderr or \
            "energy.csv: recording failed" in done.stderr
        return row
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--signals", type=int, default=20)
    p.add_argument("--disk", type=int, default=3)
    p.add_argument("--seed", type=int, default=1)
    args = p.parse_args()
    rng = random.Random(args.seed)
    rows = []
    trials = [("signal", None)] * args.signals + [("disk", 1 + k % 3) for k in range(args.disk)]
    for kind, size in trials:
        with tempfile.TemporaryDirectory(prefix="bench_faults_") as tmp:
            root = Path(tmp)
            (root / "tmp").mkdir()
            env = {**os.environ, "TMPDIR": str(root / "tmp")}
            row = signal_trial(rng, root, env) if kind == "signal" else disk_trial(size, root, env)
        if row is None:
            print(f"disk trial skipped: cannot mount a tmpfs here")
            continue
        rows.append(row)
        print(json.dumps(row))
    n = len(rows)
    tally = {k: sum(bool(r.get(k)) for r in rows) for k in ("expected", "traceback", "whole",
                                                             "same_last")}
    lost = [r["lost"] for r in rows if r["lost"] is not None]
    print(f"\n{n} faults injected: expected exit code {tally['expected']}/{n}, tracebacks "
          f"{tally['traceback']}, whole lines {tally['whole']}/{n}, same last row "
          f"{tally['same_last']}/{n}, summary.json invalid "
          f"{sum(r['summary_valid'] is False for r in rows)}; rows lost over "
          f"{len(lost)} stopped runs: {sum(lost)} (max {max(lost, default=0)})")


if __name__ == "__main__":
    main()
