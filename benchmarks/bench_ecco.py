"""ECCO side by side: fixed steps, our ``ecco`` and libcosim's ECCO (docs/coupling.md).

Usage::

    .venv/bin/python benchmarks/bench_ecco.py [--topology T] [--tolerances 1e-6,1e-7]
        [--stop 4] [--no-libcosim] [--no-jacobi]

All runs are of one topology (``--topology``, default the stiff teleoperator
``tests/data/teleop_stiff.json``; output interval 1 ms), in one process, one
after the other:

* the reference: Gauss-Seidel at 0.05 ms;
* Gauss-Seidel at fixed 1 ms, 0.5 ms and 0.25 ms;
* ``ecco`` (Gauss-Seidel exchange) at a few tolerances ``atol = rtol``;
* the like-for-like pair with libcosim: ``ecco`` with the Jacobi exchange and
  only the ``environment`` bond (the one bond that travels over plain
  connections, so the only OSP power bond of this system), and libcosim's
  ECCO on the same system exported by ``cosim export --format osp --ecco``
  with the same settings, run through libcosimpy one macro step at a time
  (its values sampled after every step with a last-value observer, then
  linearly interpolated onto the 1 ms grid; libcosim's own progress print to
  standard output is sent to /dev/null during its run).

Columns: macro steps, smallest and largest step (ms), the largest
``|residual|`` over all bonds and output times (J, from ``energy.csv``; the
libcosim run has no energy books: "-"), the largest error against the
reference over the 1 ms grid of ``foam.f_e`` (N) and ``joint.q2`` (um), and
the wall time of the stepping loop (s).

It prints ``ecco``'s macro steps at the largest ``|residual|`` of fixed
0.25 ms, interpolated in log-log between the two ``ecco`` Gauss-Seidel rows
whose residuals bracket it, and their ratio to fixed 0.25 ms's steps.

It also prints the best step ratio any adaptive first-order step control
could reach at equal accumulated residual, from the reference run's residual
profile: with a per-step residual ``c(t) h^2`` the accumulated residual is
``int c h dt``; for ``M`` steps it is least with ``h ~ c^-1/2``, and the
ratio of steps at equal residual, adaptive / uniform, is
``(int sqrt(c) dt)^2 / (T int c dt)`` (``c`` taken as the summed
``|d residual / dt|`` of the bonds, over 50 ms windows), the same over 10 ms
windows, and the best ratio when no step may exceed the output interval
(``h = min(lam c^-1/2, H)``, 10 ms windows; ``ecco`` never steps over an output
time).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import math
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
STIFF = ROOT / "tests" / "data" / "teleop_stiff.json"
VARS = ("foam.f_e", "joint.q2")


def ours(system, out: Path) -> dict:
    """One :func:`cosim.engine.execution.simulate` run into ``out``: steps, wall, CSV columns."""
    from cosim.engine.execution import RunOptions, simulate
    r = simulate(system, RunOptions(out_dir=out, format_child=False))
    if not r.ok:
        raise RuntimeError(f"{out.name}: {r.status} {r.error}")
    with open(out / "results.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    with open(out / "energy.csv", newline="") as f:
        energy = list(csv.DictReader(f))
    res = [abs(float(e[k])) for e in energy for k in e if k.endswith(".residual")
           and math.isfinite(float(e[k]))]
    e = r.ecco or {}
    h = system.experiment.step
    return {"steps": r.steps, "wall": r.wall_time,
            "h_min": e.get("min_step_taken", h), "h_max": e.get("max_step_taken", h),
            "t": [float(x["time"]) for x in rows],
            "vals": {v: [float(x[v]) for x in rows] for v in VARS},
            "max_res": max(res) if res else math.nan, "energy": energy}


def libcosim(system, settings, folder: Path) -> dict:
    """libcosim's ECCO on ``system`` exported to OSP with ``settings``; values per step."""
    import numpy as np
    from cosim.engine.formats.export_osp import EccoConfiguration, export_osp
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    ex = system.experiment
    cfg = EccoConfiguration(step_size=min(max(ex.step, settings.min_step), settings.max_step),
                            minimum_step_size=settings.min_step, maximum_step_size=settings.max_step,
                            safety_factor=settings.safety, relative_tolerance=settings.rtol,
                            absolute_tolerance=settings.atol)
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        path = export_osp(system, folder, copy_fmus=False, ecco=cfg)
    log_output_level(CosimLogLevel.ERROR)
    execution = CosimExecution.from_osp_config_file(str(path))
    obs = CosimObserver.create_last_value()
    execution.add_observer(obs)
    idx = {s.name.decode(): s.index for s in execution.slave_infos()}
    refs = []
    for v in VARS:
        comp, name = v.split(".", 1)
        vr = {x.name.decode(): x.reference for x in execution.slave_variables(idx[comp])}
        refs.append((idx[comp], vr[name]))
    ts, vals = [ex.start], [[obs.last_real_values(i, [r])[0] for i, r in refs]]
    n, t, stop = 0, ex.start, ex.stop
    sys.stdout.flush()
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    t0 = time.perf_counter()
    try:
        while t < stop - 1e-12:
            if not execution.step(1):
                raise RuntimeError("libcosim ECCO step failed")
            n += 1
            t = execution.status().current_time * 1e-9
            ts.append(t)
            vals.append([obs.last_real_values(i, [r])[0] for i, r in refs])
        wall = time.perf_counter() - t0
    finally:
        os.dup2(saved, 1)
        os.close(devnull)
        os.close(saved)
    execution.stop()
    steps = np.diff(ts)
    grid = np.arange(0, round((stop - ex.start) / 1e-3) + 1) * 1e-3 + ex.start
    arr = np.array(vals)
    return {"steps": n, "wall": wall, "h_min": float(steps.min()), "h_max": float(steps.max()),
            "t": list(grid), "vals": {v: list(np.interp(grid, ts, arr[:, j])) for j, v in enumerate(VARS)},
            "max_res": math.nan, "t_end": t}


def errors(run: dict, ref: dict) -> dict:
    """Largest |value - reference| per variable over the common grid times."""
    at = {round(t, 9): j for j, t in enumerate(ref["t"])}
    out = {}
    for v in VARS:
        d = [abs(x - ref["vals"][v][at[round(t, 9)]]) for t, x in zip(run["t"], run["vals"][v])
             if round(t, 9) in at]
        out[v] = max(d) if d else math.nan
    return out


def residual_rates(energy: list, window: float) -> list:
    """Summed ``|d residual / dt|`` of the bonds (W) over windows of ``window`` s."""
    keys = [k for k in energy[0] if k.endswith(".residual")]
    t = [float(r["time"]) for r in energy]
    dt = t[1] - t[0]
    every = max(1, round(window / dt))
    rates = []
    for j in range(every, len(energy), every):
        c = sum(abs(float(energy[j][k]) - float(energy[j - every][k])) for k in keys
                if math.isfinite(float(energy[j][k])))
        rates.append(c / (t[j] - t[j - every]))
    return rates


def best_ratio(energy: list, window: float = 0.05) -> float:
    """``(int sqrt(c))^2 / (T int c)`` from a run's residual columns (module docstring)."""
    rates = residual_rates(energy, window)
    T = window * len(rates)
    s = sum(math.sqrt(c) * window for c in rates)
    i = sum(c * window for c in rates)
    return s * s / (T * i) if i > 0 else math.nan


def best_ratio_capped(energy: list, h0: float, cap: float, window: float = 0.01) -> float:
    """The best steps ratio, adaptive / uniform ``h0``, at equal accumulated residual
    ``int c h dt`` when no step may exceed ``cap`` (s; the output interval): ``h = min(lam
    c^-1/2, cap)``, ``lam`` by bisection so that ``int c h dt = h0 int c dt``."""
    rates = residual_rates(energy, window)
    target = h0 * sum(c * window for c in rates)
    if target <= 0:
        return math.nan

    def steps(lam):
        hs = [min(lam / math.sqrt(c), cap) if c > 0 else cap for c in rates]
        return sum(c * h * window for c, h in zip(rates, hs)), sum(window / h for h in hs)

    lo, hi = 1e-30, 1e30
    for _ in range(400):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if steps(mid)[0] < target else (lo, mid)
    return steps(hi)[1] / (window * len(rates) / h0)


def steps_at_residual(runs: list, target: float) -> tuple[float, str]:
    """Macro steps at max |residual| ``target`` (J), log-log interpolated between the two
    runs of ``runs`` (``(steps, max_res)`` pairs) whose residuals bracket it; ``(nan, why)``
    when none do."""
    pts = sorted((r, n) for n, r in runs if math.isfinite(r) and r > 0)
    for (r0, n0), (r1, n1) in zip(pts, pts[1:]):
        if r0 <= target <= r1 and r1 > r0:
            a = math.log(target / r0) / math.log(r1 / r0)
            return math.exp(math.log(n0) + a * (math.log(n1) - math.log(n0))), "interpolated"
    hit = [n for r, n in pts if r <= target]
    if hit:
        return float(min(hit)), "at most (no tolerance brackets it)"
    return math.nan, "no tolerance reached it"


def ref_name(topology: str) -> str:
    """The topology's name for the table's title."""
    return Path(topology).stem


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--stop", type=float, default=None, help="stop time (s); default the file's 4 s")
    p.add_argument("--topology", default=str(STIFF),
                   help="topology file or shipped name (default tests/data/teleop_stiff.json)")
    p.add_argument("--tolerances", default="1e-6,1e-7,3e-8",
                   help="comma-separated atol = rtol values of the ecco rows")
    p.add_argument("--no-libcosim", action="store_true", help="leave libcosim's ECCO out")
    p.add_argument("--no-jacobi", action="store_true",
                   help="leave out the like-for-like pair (our Jacobi rows and libcosim's ECCO)")
    args = p.parse_args(argv)
    from cosim.engine.algorithm.ecco import EccoSettings
    from cosim.engine.structure.topology import load_topology
    tmp = Path(tempfile.mkdtemp(prefix="bench_ecco_"))

    def fixed(step):
        return load_topology(args.topology, stop=args.stop, step=step, algorithm="gauss-seidel")

    def ecco(tol, exchange="gauss-seidel", bonds=None):
        s = load_topology(args.topology, stop=args.stop, algorithm="ecco")
        st = EccoSettings(rtol=tol, atol=tol, min_step=1e-5, max_step=1e-2, exchange=exchange)
        s = dataclasses.replace(s, experiment=dataclasses.replace(s.experiment, ecco=st))
        if bonds is not None:
            s = dataclasses.replace(s, bonds=tuple(b for b in s.bonds if b.name in bonds))
        return s, st

    rows = {}
    ref = ours(fixed(5e-5), tmp / "ref")
    rows["gauss-seidel 0.05 ms (reference)"] = ref
    for h in (1e-3, 5e-4, 2.5e-4):
        rows[f"gauss-seidel {h * 1e3:g} ms"] = ours(fixed(h), tmp / f"gs{h}")
    tols = [float(x) for x in args.tolerances.split(",")]
    for tol in tols:
        s, _ = ecco(tol)
        rows[f"ecco gauss-seidel, tol {tol:g}"] = ours(s, tmp / f"ecco{tol}")
    for tol in ([] if args.no_jacobi else tols):
        s, st = ecco(tol, "jacobi", {"environment"})
        rows[f"ecco jacobi, environment bond, tol {tol:g}"] = ours(s, tmp / f"eccoj{tol}")
        if not args.no_libcosim:
            try:
                rows[f"libcosim ECCO, tol {tol:g}"] = libcosim(s, st, tmp / f"osp{tol}")
            except Exception as exc:  # noqa: BLE001 - report and go on
                print(f"libcosim ECCO, tol {tol:g}: {exc}")
    fixed_res = rows["gauss-seidel 0.25 ms"]["max_res"]
    fixed_steps = rows["gauss-seidel 0.25 ms"]["steps"]
    print(f"{ref_name(args.topology)}, {ref['t'][-1]:g} s; reference Gauss-Seidel 0.05 ms; errors over the 1 ms grid\n")
    head = ("run", "macro steps", "steps / fixed 0.25 ms", "h min (ms)", "h max (ms)",
            "max |residual| (J)", "residual / fixed 0.25 ms", "max err f_e (N)", "max err q2 (um)",
            "wall (s)")
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for name, r in rows.items():
        e = errors(r, ref)
        res = r["max_res"]
        print(f"| {name} | {r['steps']} | {r['steps'] / fixed_steps:.3f} | {r['h_min'] * 1e3:.4g} | "
              f"{r['h_max'] * 1e3:.4g} | " + (f"{res:.4e} | {res / fixed_res:.3f}" if math.isfinite(res)
                                                else "- | -")
              + f" | {e['foam.f_e']:.4e} | {e['joint.q2'] * 1e6:.4e} | {r['wall']:.2f} |")
    print(f"\nbest possible steps ratio at equal accumulated residual (adaptive / uniform), from the "
          f"reference's residual profile: {best_ratio(ref['energy']):.3f}")
    cap = ref["t"][1] - ref["t"][0]
    print(f"the same over 10 ms windows: {best_ratio(ref['energy'], 0.01):.3f}; with no step above "
          f"the {cap * 1e3:g} ms output interval (10 ms windows): "
          f"{best_ratio_capped(ref['energy'], 2.5e-4, cap):.3f}")
    gs = [(r["steps"], r["max_res"]) for name, r in rows.items() if name.startswith("ecco gauss-seidel")]
    n, how = steps_at_residual(gs, fixed_res)
    print(f"ecco (Gauss-Seidel exchange) macro steps at the max |residual| of fixed 0.25 ms "
          f"({fixed_res:.4e} J), {how} between the tolerance rows: {n:.0f}, "
          f"ratio to fixed 0.25 ms {n / fixed_steps:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
