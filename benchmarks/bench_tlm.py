"""The controller's spring as a transmission line (TLM) at the master and the joint, plain Jacobi.

Usage::

    .venv/bin/python benchmarks/bench_tlm.py [--cases stiff_hand,wall,sine,teleop_foam]
        [--steps 0.0005,0.001,0.002] [--stop 3] [--algorithm jacobi]

For each case (``benchmarks/heldout/*.json`` and the shipped ``teleop_foam``) the reference is
Gauss-Seidel at 0.1 ms with the controller's spring (``plain``). Then, per step ``h``, plain
Jacobi (``--coupling plain``, outputs held) with the spring, and with the spring as a line
(:func:`tlm_topology`: the controller's ``K`` set to 0, its ``B`` kept; ``Z_line = K h`` on the
master and the joint; ``master.w_line -> joint.c_line`` and ``joint.w_line -> master.c_line``;
``teleop_models.line``). Per run: exit code and end time, the in-contact transparency error
(mean ``|f_u - f_e|``, N, :func:`cosim.teleop.metrics.scenario_metrics`) against the
reference's, the peak foam force against the reference's, and for the line its parasitic mass
``Z h`` (kg), the largest energy the line ever created (``max_t sum E_line + sum E_wave``, J,
``<= 0`` by construction up to round-off) and the energy it dissipated by the end (J).
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_heldout import CASES, ROOT, columns, run  # noqa: E402

SHIPPED = ROOT / "orchestration" / "cosim" / "teleop" / "topologies"
LINE_OUTPUTS = ("master.E_line", "master.E_wave", "joint.E_line", "joint.E_wave")


def tlm_topology(topo: dict, h: float, controller: str = "controller", master: str = "master",
                 joint: str = "joint") -> dict:
    """The topology with the controller's spring ``K`` as a transmission line of delay ``h``.

    Parameters
    ----------
    topo : dict
        A teleoperator topology (``topology.json``) with a ``TeleopController`` between a
        ``Manipulator`` and a ``TendonJoint``.
    h : float
        The host's step (s): the line's delay, ``Z = K h`` (N s/m).

    Returns
    -------
    dict
        A copy: ``K = 0`` on the controller (its ``B`` stays, as a damper on the positions the
        host passes), ``Z_line`` on both ends, the two wave connections, the step ``h``, the
        line's energy outputs recorded; its ``passivity`` section removed (its port is the
        controller's force alone, which no longer is the force on the slave actuator).
    """
    t = copy.deepcopy(topo)
    comps = t["components"]
    K = float(comps[controller].get("parameters", {}).get("K", 10000.0))
    Z = K * h
    comps[controller].setdefault("parameters", {})["K"] = 0.0
    for name in (master, joint):
        comps[name].setdefault("parameters", {})["Z_line"] = Z
    t["connections"] += [{"from": f"{master}.w_line", "to": f"{joint}.c_line"},
                         {"from": f"{joint}.w_line", "to": f"{master}.c_line"}]
    t["experiment"]["step"] = h
    t["outputs"]["interval"] = max(float(t["outputs"].get("interval", h)), h)
    t.pop("passivity", None)
    variables = t["outputs"]["variables"]
    variables += [v for v in LINE_OUTPUTS if v not in variables]
    t["name"] = f"{t.get('name', 'teleop')}_tlm"
    return t


def measure(r: dict, ref: dict | None = None) -> dict:
    """Transparency, peak force and the line's energy of one run (NaN where absent)."""
    from cosim.teleop.metrics import scenario_metrics
    m = scenario_metrics(r["out"], r["summary"]) if r["summary"] else {}
    c = columns(r["out"], ("time",) + LINE_OUTPUTS)
    created = [sum(v) for v in zip(*(c[n] for n in LINE_OUTPUTS))]
    return {"rc": r["rc"], "t_end": c["time"][-1] if c["time"] else math.nan,
            "mean": m.get("force_error_mean", math.nan), "peak": m.get("peak_foam_force", math.nan),
            "created": max(created, default=math.nan),
            "dissipated": -created[-1] if created else math.nan, "wall": r["wall"]}


HEADER = (f"{'run':28s} {'exit':>4s} {'t_end':>6s} {'mean N':>8s} {'/ref-1':>8s} {'peak N':>7s} "
          f"{'/ref-1':>8s} {'Z h kg':>7s} {'max created J':>13s} {'dissip. J':>10s} {'wall s':>7s}")


def row(label: str, d: dict, ref: dict, mass: float = math.nan) -> str:
    if d["rc"] not in (0, 1):
        return f"{label:28s} {d['rc']:4d} {d['t_end']:6.3f} {'diverged' if d['rc'] == 3 else 'failed':>8s}"
    return (f"{label:28s} {d['rc']:4d} {d['t_end']:6.3f} {d['mean']:8.4f} "
            f"{d['mean'] / ref['mean'] - 1:+8.4f} {d['peak']:7.4f} {d['peak'] / ref['peak'] - 1:+8.4f} "
            f"{mass:7.3g} {d['created']:13.3g} {d['dissipated']:10.3g} {d['wall']:7.2f}")


def case(path: Path, tmp: Path, steps, stop, algorithm: str) -> None:
    topo = json.loads(path.read_text())
    print(f"\n{path.stem}: {topo.get('description', '')[:110]}")
    print(HEADER)
    ref = measure(run(path, tmp / f"{path.stem}_ref", "gauss-seidel", 1e-4, "plain", "held", stop))
    print(row("gauss-seidel 0.1 ms (ref)", ref, ref), flush=True)
    K = float(topo["components"]["controller"].get("parameters", {}).get("K", 10000.0))
    for h in steps:
        d = measure(run(path, tmp / f"{path.stem}_plain_{h}", algorithm, h, "plain", "held", stop))
        print(row(f"{algorithm} {1e3 * h:g} ms spring", d, ref), flush=True)
        tlm = tmp / f"{path.stem}_tlm_{h}.json"
        tlm.write_text(json.dumps(tlm_topology(topo, h)))
        d = measure(run(tlm, tmp / f"{path.stem}_tlm_{h}", algorithm, h, "plain", "held", stop))
        print(row(f"{algorithm} {1e3 * h:g} ms line", d, ref, mass=K * h * h), flush=True)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    names = sorted(x.stem for x in CASES.glob("*.json")) + ["teleop_foam"]
    p.add_argument("--cases", default=",".join(names),
                   help="comma-separated cases: benchmarks/heldout/ names or shipped topologies")
    p.add_argument("--steps", default="0.0005,0.001,0.002", help="comma-separated host steps (s)")
    p.add_argument("--stop", type=float, default=3.0, help="override experiment.stop (s)")
    p.add_argument("--algorithm", default="jacobi", help="the host's algorithm of the runs")
    args = p.parse_args(argv)
    steps = [float(s) for s in args.steps.split(",")]
    with tempfile.TemporaryDirectory(prefix="bench_tlm_") as tmp:
        for name in args.cases.split(","):
            path = CASES / f"{name}.json"
            case(path if path.is_file() else SHIPPED / f"{name}.json", Path(tmp), steps, args.stop,
                 args.algorithm)
    return 0


if __name__ == "__main__":
    sys.exit(main())
