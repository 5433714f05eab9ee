"""Every coupling on teleoperators the couplings were not tuned to (docs/coupling.md, held-out).

Usage::

    .venv/bin/python benchmarks/bench_heldout.py [--cases stiff_hand,wall,sine] [--stop 3]
        [--step 0.001] [--runs plain/held,nepce/held,...]

The cases are ``benchmarks/heldout/*.json``: teleoperators with other controller gains (``K``,
``B``), hands, tendons and environments than the shipped ones, all five bonds declared as in
teleop_foam. For each case the reference is Gauss-Seidel at 0.1 ms (``plain``); then Jacobi at
``--step`` (default 1 ms) with every coupling, the feed-through outputs held and resolved, and
``--algorithm ecco``. Per run it prints: the exit code and end time, the in-contact transparency
error (mean of ``|f_u - f_e|``, N, :func:`cosim.teleop.metrics.scenario_metrics`) and its
relative difference to the reference's, whether the slave reaches the environment (the largest
``joint.q2`` beyond the wall), the largest ``master.x`` (a frozen teleoperator stays at 0), the
passivity verdict, the energy the coupling's correction removed (J, the sum over the bonds of
``correction_energy``; > 0 dissipated) and its share of the port energy
(``summary.json`` ``coupling_cost``), the macro steps ``passive`` redid and the wall time.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CASES = ROOT / "benchmarks" / "heldout"
RUNS = ("plain/held", "nepce/held", "passive/held", "passive-foh/held", "nepce-foh/held",
        "plain/resolved", "nepce/resolved", "passive/resolved", "ecco/held")


def run(topology: Path, out: Path, algorithm: str, step: float, coupling: str, feedthrough: str,
        stop) -> dict:
    """``cosim run`` into ``out``: exit code, wall time (s), summary and stderr."""
    cmd = [sys.executable, "-m", "cosim", "run", str(topology), "--algorithm", algorithm,
           "--step", str(step), "--coupling", coupling, "--feedthrough", feedthrough, "-o", str(out)]
    if stop is not None:
        cmd += ["--stop", str(stop)]
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    s = out / "summary.json"
    return {"rc": p.returncode, "wall": wall, "summary": json.loads(s.read_text()) if s.is_file() else {},
            "stderr": p.stderr, "out": out}


def columns(out: Path, names) -> dict:
    """Columns of ``results.csv`` (empty lists when absent)."""
    cols = {n: [] for n in names}
    path = out / "results.csv"
    if not path.is_file():
        return cols
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            for n in names:
                if row.get(n) not in (None, ""):
                    cols[n].append(float(row[n]))
    return cols


def describe(r: dict, x_wall: float) -> dict:
    """The table's values of one run (NaN where the run gave none)."""
    from cosim.teleop.metrics import scenario_metrics
    m = scenario_metrics(r["out"], r["summary"]) if r["summary"] else {}
    c = columns(r["out"], ("joint.q2", "master.x", "time"))
    verdicts = [p.get("verdict", "-") for p in (r["summary"].get("passivity") or {}).values()]
    cost = r["summary"].get("coupling_cost") or {}
    return {"rc": r["rc"], "t_end": c["time"][-1] if c["time"] else math.nan,
            "mean": m.get("force_error_mean", math.nan),
            "reach": max(c["joint.q2"], default=math.nan) - x_wall,
            "xmax": max(c["master.x"], default=math.nan),
            "verdict": ",".join(verdicts) or "-",
            "removed": cost.get("correction_energy", math.nan),
            "share": cost.get("share", math.nan), "flag": "!" if cost.get("exceeded") else "",
            "redone": (r["summary"].get("coupling_redos") or {}).get("steps", 0),
            "wall": r["wall"]}


HEADER = (f"{'run':32s} {'exit':>4s} {'t_end':>6s} {'mean N':>8s} {'/ref-1':>8s} {'reach mm':>8s} "
          f"{'max x mm':>8s} {'verdict':>12s} {'corr J':>10s} {'share':>7s} {'redone':>6s} {'wall s':>7s}")


def line(label: str, d: dict, ref_mean: float) -> str:
    rel = d["mean"] / ref_mean - 1.0
    return (f"{label:32s} {d['rc']:4d} {d['t_end']:6.3f} {d['mean']:8.4f} {rel:+8.3f} "
            f"{1e3 * d['reach']:8.2f} {1e3 * d['xmax']:8.2f} {d['verdict']:>12s} {d['removed']:10.3g} "
            f"{d['share']:7.3f}{d['flag']:1s}{d['redone']:6d} {d['wall']:7.2f}")


def case(path: Path, tmp: Path, step: float, stop, runs) -> None:
    topo = json.loads(path.read_text())
    x_wall = topo["components"]["foam"].get("parameters", {}).get("x_wall", 0.01)
    print(f"\n{path.stem}: {topo['description']}")
    print(HEADER)
    ref = describe(run(path, tmp / f"{path.stem}_ref", "gauss-seidel", 1e-4, "plain", "held", stop),
                   x_wall)
    print(line("gauss-seidel 0.1 ms (ref)", ref, ref["mean"]), flush=True)
    for spec in runs:
        coupling, feed = spec.split("/")
        algorithm = "ecco" if coupling == "ecco" else "jacobi"
        r = run(path, tmp / f"{path.stem}_{coupling}_{feed}", algorithm, step,
                "plain" if coupling == "ecco" else coupling, feed, stop)
        d = describe(r, x_wall)
        note = ""
        if r["rc"] not in (0, 1):
            note = "  " + (r["stderr"].strip().splitlines() or ["?"])[-1][:100]
        elif coupling == "ecco" and (r["summary"].get("ecco") or {}).get("note"):
            note = "  " + r["summary"]["ecco"]["note"][:100]
        print(line(f"jacobi {1e3 * step:g} ms {coupling}, {feed}"
                   if coupling != "ecco" else f"ecco (from {1e3 * step:g} ms)", d, ref["mean"]) + note,
              flush=True)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cases", default=",".join(sorted(x.stem for x in CASES.glob("*.json"))),
                   help="comma-separated case names of benchmarks/heldout/ (default: all)")
    p.add_argument("--stop", type=float, default=None, help="override experiment.stop (s)")
    p.add_argument("--step", type=float, default=1e-3, help="Jacobi macro step (s)")
    p.add_argument("--runs", default=",".join(RUNS), help="comma-separated COUPLING/FEEDTHROUGH runs "
                   "('ecco/held': --algorithm ecco)")
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="bench_heldout_") as tmp:
        for name in args.cases.split(","):
            case(CASES / f"{name}.json", Path(tmp), args.step, args.stop, args.runs.split(","))
    return 0


if __name__ == "__main__":
    sys.exit(main())
