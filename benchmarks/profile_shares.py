"""Where the stepping time goes, by Python function, from a py-spy sampling profile.

Usage::

    /tmp/venv/bin/python benchmarks/profile_shares.py [--topology teleop_foam] [--stop 40] [--rate 2000]

Runs ``cosim.engine.execution.simulate`` (recording on, as ``cosim run``) under
``py-spy record --format raw`` (py-spy is a development tool, not a
dependency: ``pip install py-spy``), keeps the samples taken inside the
engine's Gauss-Seidel ``step`` (the stepping loop; setup, FMU
loading and the final flush are left out) and prints each leaf function's
share of them. The FMUs run in this process, so their Python (wrapper and
model) appears by name; time in C (pythonfmu's C++ layer, ctypes) is
charged to the Python frame that called it, mostly the unit's ``act`` in the ``step``
itself. The line ``any frame of <name>`` (``--focus``, default
``TendonJoint``) is the share of samples with that class anywhere on the
stack; the tendon joint's internal integration is its ``TendonJoint._advance``
leaf.
"""

from __future__ import annotations

import argparse
import collections
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

_RUN = """
from pathlib import Path
from cosim.engine.structure.topology import load_topology
from cosim.engine.execution import simulate, RunOptions
simulate(load_topology({topology!r}, stop={stop!r}), RunOptions(out_dir=Path({out!r})))
"""


def shares(raw: Path, focus: str) -> tuple[int, collections.Counter]:
    """Samples inside the macro step (``steps.py``'s ``step``), and a counter of leaf functions (plus the focus line)."""
    counts: collections.Counter = collections.Counter()
    inside = 0
    for line in raw.read_text().splitlines():
        stack, _, n = line.rpartition(" ")
        frames = stack.split(";")
        if not any(f.startswith("step (") and "algorithm/steps.py" in f for f in frames):
            continue
        k = int(n)
        inside += k
        counts[frames[-1].split(" (")[0]] += k
        if any(f.split(" (")[0].startswith(focus + ".") for f in frames):
            counts[f"any frame of {focus}"] += k
    return inside, counts


def main(argv=None) -> int:
    """Profile one run and print the table."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--topology", default="teleop_foam")
    p.add_argument("--stop", type=float, default=40.0, help="simulated time (s); longer = more samples")
    p.add_argument("--rate", type=int, default=2000, help="py-spy samples per second")
    p.add_argument("--focus", default="TendonJoint", help="class whose whole share is printed")
    p.add_argument("--top", type=int, default=20)
    args = p.parse_args(argv)
    spy = shutil.which("py-spy") or str(Path(sys.executable).with_name("py-spy"))
    if not Path(spy).exists():
        print("profile_shares: py-spy not found; pip install py-spy", file=sys.stderr)
        return 2
    tmp = Path(tempfile.mkdtemp(prefix="shares_"))
    script = tmp / "run.py"
    script.write_text(_RUN.format(topology=args.topology, stop=args.stop, out=str(tmp / "out")))
    raw = tmp / "profile.txt"
    subprocess.run([spy, "record", "-r", str(args.rate), "-f", "raw", "-o", str(raw), "--",
                    sys.executable, str(script)], check=True, capture_output=True)
    inside, counts = shares(raw, args.focus)
    print(f"{args.topology}, {args.stop:g} s simulated: {inside} samples inside the stepping loop")
    for name, k in counts.most_common(args.top):
        print(f"{k / inside:6.1%}  {name}")
    shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
