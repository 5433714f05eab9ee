"""Wall time of ``cosim.teleop.identify.fit_loop`` on the identification tests' loops, and the fits.

Usage: ``python benchmarks/bench_identify.py [--repeat N] [--loop CSV] [--json FILE]``. Each case is
fitted ``N`` times (default 3); the median wall time is printed per case with the fitted
elements at full precision (``repr``), so two versions can be compared bit for bit.
The loops are those of ``tests/test_identify.py`` that need no FMU: eq. 28's model loop
with per-surface bounds, with negative damping (area constraint binding), one element,
and eq. 28 plus seeded noise; with ``--loop``, also the loop of a ``results.csv`` of
``cosim run identification --stop 12`` (the tests' co-simulated tendon joint).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np

from cosim.teleop.identify import fit_loop, model_force, read_loop
from cosim.teleop.reproduction.fig8 import multi_amplitude_path


def cases(loop: str | None = None) -> dict:
    """name -> (q, f, fit_loop keyword arguments); ``loop``: a results.csv to fit too."""
    q = multi_amplitude_path()
    eq28 = model_force(q, [10000.0, 1000.0], [1e-4, 8e-4])
    noise = np.random.default_rng(20070601).normal(0.0, 0.02, q.size)
    out = {
        "eq28_per_surface": (q, eq28, {"n_elements": 2, "friction": [0.45, 0.45]}),
        "eq28_area_binds": (q, eq28 - 0.15 * np.sign(np.gradient(q)), {"n_elements": 2, "friction": [2.0]}),
        "one_element": (q, model_force(q, [5000.0], [4e-4]), {"n_elements": 1}),
        "eq28_noisy": (q, eq28 + noise, {"n_elements": 2}),
    }
    if loop:
        data = read_loop(loop)
        out["tendon_joint_loop"] = (data.q, data.f, {"n_elements": 2})
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--loop", help="a results.csv of 'cosim run identification' to fit as well")
    ap.add_argument("--json", help="write the times and fits to this file")
    args = ap.parse_args()
    report = {}
    total = []
    for name, (q, f, kw) in cases(args.loop).items():
        times, fit = [], None
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            fit = fit_loop(q, f, **kw)
            times.append(time.perf_counter() - t0)
        d = fit.to_dict()
        report[name] = {"median_s": statistics.median(times), "times_s": times,
                        "fit": {k: repr(v) for k, v in d.items()}}
        total.append(statistics.median(times))
        print(f"{name:18s} median {statistics.median(times):7.3f} s  "
              f"k={[repr(e['k_c']) for e in d['elements']]} delta={[repr(e['delta_c']) for e in d['elements']]}")
    print(f"{'sum of medians':18s}        {sum(total):7.3f} s")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(report, fh, indent=1)


if __name__ == "__main__":
    main()
