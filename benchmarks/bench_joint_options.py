"""What fewer tendon-joint sub-steps would cost in accuracy, and save in time.

Usage::

    /tmp/venv/bin/python benchmarks/bench_joint_options.py [--repeat 3]

The joint's implicit sub-steps are the only part of its cost that can still
shrink, and every option below changes the numbers of ``teleop_foam`` (none is
applied to the shipped topology). Variants of ``teleop_foam`` (4 s, recording
``joint.E_*`` too):

* ``baseline``: joint at 0.5 ms, ``omega_h`` 0.02, ``max_substep`` 0.1 ms
  (10 sub-steps per joint step);
* ``omega_h 0.04``: 5 sub-steps per 0.5 ms (``max_substep`` binds at 5);
* ``omega_h 0.1, max_substep 0.25 ms``: 2 sub-steps per 0.5 ms;
* ``joint at 1 ms``: 19 sub-steps per 1 ms (``omega_h`` binds);
* ``joint at 1 ms, omega_h 0.04``: 10 sub-steps per 1 ms.

Per variant: the transparency error (mean and max ``|f_u - f_e|`` more than
2 mm inside the foam, :func:`cosim.teleop.metrics.scenario_metrics`), the peak foam
force, the largest |bond residual| (J) of the bonds at the joint (slave,
compensator, environment: their flow is ``joint.v1`` or ``joint.v2``), the joint's own
books ``max_t |E_a - E_e - E_stored - E_diss|`` (J), the passivity margin (J)
and the median stepping wall time (recording on). ``--profile`` adds
:mod:`profile_calls`' per-call table of each variant (the joint's share).
"""

from __future__ import annotations

import json
import statistics
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import alternate, engine_run, parser  # noqa: E402

VARIANTS = {
    "baseline": (0.0005, {}),
    "omega_h 0.04": (0.0005, {"omega_h": 0.04}),
    "omega_h 0.1, max_substep 0.25 ms": (0.0005, {"omega_h": 0.1, "max_substep": 2.5e-4}),
    "joint at 1 ms": (0.001, {}),
    "joint at 1 ms, omega_h 0.04": (0.001, {"omega_h": 0.04}),
}
BOOKS = ["joint.E_a", "joint.E_e", "joint.E_stored", "joint.E_diss"]
JOINT_BONDS = ("slave", "compensator", "environment")   # the bonds whose flow is a joint velocity


def variant_topology(folder: Path, name: str, step: float, params: dict) -> Path:
    """teleop_foam with the joint's step and parameters replaced, books recorded."""
    from cosim.engine.structure.topology import resolve_topology
    doc = json.loads(resolve_topology("teleop_foam").read_text())
    joint = doc["components"]["joint"]
    joint["step"] = step
    joint.setdefault("parameters", {}).update(params)
    doc["outputs"]["variables"] = doc["outputs"]["variables"] + BOOKS
    path = folder / (name.replace(" ", "_").replace(",", "").replace(".", "p") + ".json")
    path.write_text(json.dumps(doc, indent=1))
    return path


def accuracy(run_dir: Path, summary: dict) -> dict[str, float]:
    """Transparency, bond residuals, joint books and passivity of one run folder."""
    from cosim.teleop.metrics import scenario_metrics
    m = scenario_metrics(run_dir, summary)
    header = (run_dir / "results.csv").read_text().split("\n", 1)[0].split(",")
    data = np.loadtxt(run_dir / "results.csv", delimiter=",", skiprows=1,
                      usecols=[header.index(b) for b in BOOKS])
    books = np.abs(data[:, 0] - data[:, 1] - data[:, 2] - data[:, 3]).max()
    residual = max(abs(b["residual"]) for name, b in summary["bonds"].items()
                   if name in JOINT_BONDS)
    margin = min(p["min_margin"] for p in summary["passivity"].values())
    return {**m, "bond_residual": residual, "joint_books": float(books), "margin": margin}


def main(argv=None) -> int:
    """Run every variant, print accuracy and time."""
    p = parser(__doc__.splitlines()[0], repeat=3)
    p.add_argument("--profile", action="store_true",
                   help="also print profile_calls' per-call table of each variant")
    args = p.parse_args(argv)
    from cosim.engine.structure.topology import load_topology
    folder = Path(tempfile.mkdtemp(prefix="joint_options_"))
    systems = {name: load_topology(variant_topology(folder, name, step, params), stop=args.stop)
               for name, (step, params) in VARIANTS.items()}
    rows = {}
    for name, system in systems.items():
        out = folder / f"out_{len(rows)}"
        result = engine_run(system, record=True, out_dir=out)
        rows[name] = accuracy(out, json.loads(json.dumps(result.summary())))
    samples = alternate({n: (lambda s=s: engine_run(s, record=True).wall_time)
                         for n, s in systems.items()}, args.repeat)
    print(f"teleop_foam variants, {args.repeat} runs each for the wall time (median)")
    print(f"{'variant':<34} {'err mean N':>10} {'err max N':>10} {'peak f_e N':>10} "
          f"{'|bond res| J':>12} {'books J':>9} {'margin J':>9} {'wall s':>7}")
    for name, r in rows.items():
        print(f"{name:<34} {r['force_error_mean']:10.5f} {r['force_error_max']:10.4f} "
              f"{r['peak_foam_force']:10.5f} {r['bond_residual']:12.3e} {r['joint_books']:9.1e} "
              f"{r['margin']:9.2e} {statistics.median(samples[name]):7.3f}")
    if args.profile:
        import profile_calls
        for name, (step, params) in VARIANTS.items():
            print(f"\nper call, {name}:")
            profile_calls.main(["--topology", str(variant_topology(folder, name, step, params))]
                               + (["--stop", str(args.stop)] if args.stop else []))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
