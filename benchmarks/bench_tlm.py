"""The controller's spring as a transmission line (TLM) at the master and the joint, plain exchange.

Usage::

    .venv/bin/python benchmarks/bench_tlm.py [--cases stiff_hand,wall,sine,teleop_foam]
        [--steps 0.0005,0.001,0.002] [--stop 3] [--algorithm jacobi]

For each case (``benchmarks/heldout/*.json`` and the shipped ``teleop_foam``) the reference is
Gauss-Seidel at 0.1 ms with the controller's spring (``plain``). Then, per step ``h``, the
host's algorithm (``--algorithm``, default Jacobi; ``--coupling plain``, outputs held) with the spring, and with the spring as a line
(:func:`tlm_topology`: the controller's ``K`` set to 0, its ``B`` kept; ``Z_line = K h`` on the
master and the joint; ``master.w_line -> joint.c_line`` and ``joint.w_line -> master.c_line``;
``teleop_models.line``), and the line with the hand's damping ``b_h`` applied inside the master
(:func:`hand_damping_in_master`; the recorded hand force is given its ``- b_h v`` back before the
metrics). Per run: exit code and end time, the in-contact transparency error
(mean ``|f_u - f_e|``, N, :func:`cosim.teleop.metrics.scenario_metrics`) against the
reference's, the peak foam force against the reference's, and for the line its parasitic mass
(``Z`` times the line's delay, kg; with ``--algorithm gauss-seidel`` the line is ``Z = K h / 2``,
:func:`tlm_topology`), the largest energy the line ever created (``max_t`` of both ends' ``E_line`` plus the
``E_wave`` of the waves in flight, :func:`measure`; J, ``<= 0`` by construction up to round-off) and the energy it dissipated by the end (J).

With ``--ecos ECOS`` (the ``ecos`` executable of PyPI ``ecospy``; ``LD_LIBRARY_PATH`` must find
``libtbb.so.12``) each system, the spring and the line, is also exported
(``cosim export --format ssp --no-step-search --step h``: the line's ``Z`` belongs to the step),
run by ``ecos simulate --path X.ssp --stepSize h --stopTime STOP``, nothing else, and by
``cosim run X.ssp --algorithm jacobi`` (ecos's exchange; each summed input is a component of its
own there, one step of delay more than in the topology's run). ecos records a feed-through output
such as ``operator.f_u`` after it has set the next inputs, so its forces are not those the
transparency error is made of: the "exported" row gives the transparency, the "ecos" row whether
ecos ran to the end and the largest difference of the positions (``master.x``, ``joint.q1``,
``joint.q2``, m; its CSV has six decimals) between ecos and the "exported" run.
"""

from __future__ import annotations

import argparse
import copy
import csv
import json
import math
import subprocess
import sys
import time
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_heldout import CASES, ROOT, columns, run  # noqa: E402

SHIPPED = ROOT / "orchestration" / "cosim" / "teleop" / "topologies"
LINE_OUTPUTS = ("master.E_line", "master.E_wave", "joint.E_line", "joint.E_wave")


def tlm_topology(topo: dict, h: float, algorithm: str = "jacobi", controller: str = "controller",
                 master: str = "master", joint: str = "joint") -> dict:
    """The topology with the controller's spring ``K`` as a transmission line of delay ``h``.

    Parameters
    ----------
    topo : dict
        A teleoperator topology (``topology.json``) with a ``TeleopController`` between a
        ``Manipulator`` and a ``TendonJoint``.
    h : float
        The host's step (s).
    algorithm : str
        The host's exchange: under ``jacobi`` each wave is one step late, the line's delay is
        ``h`` and ``Z = K h`` (N s/m); under ``gauss-seidel`` (the master stepped before the
        joint) the master's wave reaches the joint in the same step, the delay is ``h / 2`` each
        way on average and ``Z = K h / 2``.

    Returns
    -------
    dict
        A copy: ``K = 0`` on the controller (its ``B`` stays, as a damper on the positions the
        host passes; with ``B = 0`` the controller is removed with its connections and bonds,
        so that the hand's and the compensator's forces go to the master and the joint
        directly, with no summing block, which an exported system would step as a component
        of its own, one step of delay more), ``Z_line`` on both ends, the two wave
        connections, the step ``h``, the line's energy outputs recorded; its ``passivity``
        section removed (its port is the controller's force alone, which no longer is the
        force on the slave actuator).
    """
    t = copy.deepcopy(topo)
    comps = t["components"]
    gains = comps[controller].get("parameters", {})
    K, B = float(gains.get("K", 10000.0)), float(gains.get("B", 0.0))
    Z = K * h * (0.5 if algorithm == "gauss-seidel" else 1.0)
    comps[controller].setdefault("parameters", {})["K"] = 0.0
    if B == 0.0:
        _remove(t, controller)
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


def hand_damping_in_master(topo: dict, operator: str = "operator", master: str = "master") -> float:
    """Move the hand's damping ``b_h`` into the master's own (implicit) damping, in place.

    ``f_u = k_h (x_ref - x) + b_h (v_ref - v)`` on a master ``m a = f_u - c v + ...`` is the same
    continuous system as ``f_u' = k_h (x_ref - x) + b_h v_ref`` (the operator's ``v`` input left
    unconnected, 0) on a master of damping ``c + b_h``: the ``- b_h v`` term is then applied inside
    the master's implicit sub-steps instead of one step late through the host. The operator's
    recorded ``f_u`` is ``f_u'``; :func:`_hand_force` gives the hand's force back. Returns ``b_h``.
    """
    b_h = float(topo["components"][operator].get("parameters", {}).get("b_h", 30.0))
    gains = topo["components"][master].setdefault("parameters", {})
    gains["c"] = float(gains.get("c", 0.2)) + b_h
    topo["connections"] = [c for c in topo["connections"] if c["to"] != f"{operator}.v"]
    if f"{master}.v" not in topo["outputs"]["variables"]:
        topo["outputs"]["variables"].append(f"{master}.v")
    topo["name"] = f"{topo['name']}_hand"
    return b_h


def _hand_force(out: Path, b_h: float) -> None:
    """Rewrite ``operator.f_u`` of ``out/results.csv`` as the hand's force ``f_u' - b_h master.v``."""
    path = out / "results.csv"
    if not path.is_file():
        return
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return
    for r in rows:
        if r.get("operator.f_u") not in (None, "") and r.get("master.v") not in (None, ""):
            r["operator.f_u"] = repr(float(r["operator.f_u"]) - b_h * float(r["master.v"]))
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def _fixer(b_h):
    """A function of a ``run`` result that gives its ``operator.f_u`` the hand's damping back
    (``b_h`` N s/m, :func:`hand_damping_in_master`); the identity for ``None``."""
    def fix(r: dict) -> dict:
        if b_h is not None:
            _hand_force(r["out"], b_h)
        return r
    return fix


def _remove(t: dict, name: str) -> None:
    """Remove component ``name`` of topology ``t`` with its connections, bonds and outputs."""
    mine = (lambda v: isinstance(v, str) and v.startswith(f"{name}."))
    del t["components"][name]
    kept = []
    for c in t["connections"]:
        if mine(c["to"]):
            continue
        if isinstance(c["from"], list):
            sources = [s for s in c["from"] if not mine(s)]
            c = dict(c, **{"from": sources[0] if len(sources) == 1 else sources})
        kept.append(c)
    t["connections"] = kept
    t["bonds"] = [b for b in t.get("bonds", []) if not any(mine(v) for v in b.values())]
    t["outputs"]["variables"] = [v for v in t["outputs"]["variables"] if not mine(v)]


def _position_gap(a: Path, b: Path) -> float:
    """Largest difference of the positions recorded in two runs (m; NaN when absent)."""
    names = ("master.x", "joint.q1", "joint.q2")
    ca, cb = columns(a, ("time",) + names), columns(b, ("time",) + names)
    at = {round(t, 9): i for i, t in enumerate(cb["time"])}        # rows at the same instants
    pairs = [(i, at[round(t, 9)]) for i, t in enumerate(ca["time"]) if round(t, 9) in at]
    gaps = [abs(ca[n][i] - cb[n][j]) for n in names for i, j in pairs if len(ca[n]) > i]
    return max(gaps) if gaps and all(math.isfinite(g) for g in gaps) else math.nan


def measure(r: dict, algorithm: str = "jacobi") -> dict:
    """Transparency, peak force and the line's energy of one run (NaN where absent).

    The line's stored energy is that of its waves in flight at a communication point: both
    ends' ``E_wave`` under Jacobi, the joint's alone under Gauss-Seidel (the master's wave has
    been taken by the joint in the same step)."""
    from cosim.teleop.metrics import scenario_metrics
    m = scenario_metrics(r["out"], r["summary"]) if r["summary"] else {}
    c = columns(r["out"], ("time", "joint.q2") + LINE_OUTPUTS)
    books = [n for n in LINE_OUTPUTS if not (algorithm == "gauss-seidel" and n == "master.E_wave")]
    created = [sum(v) for v in zip(*(c[n] for n in books))]
    # a run that ends with exit 0 on positions of no physical size (> 1 m) diverged too
    rc = 3 if r["rc"] == 0 and max(map(abs, c["joint.q2"]), default=0.0) > 1.0 else r["rc"]
    return {"rc": rc, "t_end": c["time"][-1] if c["time"] else math.nan,
            "mean": m.get("force_error_mean", math.nan), "peak": m.get("peak_foam_force", math.nan),
            "created": max(created, default=math.nan),
            "dissipated": -created[-1] if created else math.nan, "wall": r["wall"]}


HEADER = (f"{'run':36s} {'exit':>4s} {'t_end':>6s} {'mean N':>8s} {'/ref-1':>8s} {'peak N':>7s} "
          f"{'/ref-1':>8s} {'Z h kg':>7s} {'max created J':>13s} {'dissip. J':>10s} {'wall s':>7s}")


def row(label: str, d: dict, ref: dict, mass: float = math.nan) -> str:
    if d["rc"] not in (0, 1):
        return f"{label:36s} {d['rc']:4d} {d['t_end']:6.3f} {'diverged' if d['rc'] == 3 else 'failed':>8s}"
    return (f"{label:36s} {d['rc']:4d} {d['t_end']:6.3f} {d['mean']:8.4f} "
            f"{d['mean'] / ref['mean'] - 1:+8.4f} {d['peak']:7.4f} {d['peak'] / ref['peak'] - 1:+8.4f} "
            f"{mass:7.3g} {d['created']:13.3g} {d['dissipated']:10.3g} {d['wall']:7.2f}")


def ecos(topology: Path, tmp: Path, h: float, stop: float, exe: str) -> dict:
    """Export ``topology`` as SSP and run it in ecos at ``h``; a ``run``-like result whose
    ``out`` holds the ecos CSV rewritten as ``results.csv`` (``COMP.VAR`` columns)."""
    out = tmp / f"{topology.stem}_ecos_{h}"   # (the spring's path is the case's own)
    out.mkdir(parents=True, exist_ok=True)
    ssp = out / "system.ssp"
    subprocess.run([sys.executable, "-m", "cosim", "export", str(topology), "--format", "ssp",
                    "--no-step-search", "--step", str(h), "-o", str(ssp)], check=True,
                   capture_output=True)
    t0 = time.perf_counter()
    p = subprocess.run([exe, "simulate", "--path", str(ssp), "--stepSize", str(h), "--stopTime",
                        str(stop)], cwd=out, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    found = sorted(out.glob("*.csv"))
    if p.returncode == 0 and found:
        with open(found[0], newline="") as f, open(out / "results.csv", "w", newline="") as g:
            rows = csv.reader(f)
            head = [c.strip().split("[")[0].replace("::", ".") for c in next(rows)]
            keep = [i for i, c in enumerate(head) if c == "time" or "." in c]
            w = csv.writer(g)
            w.writerow([head[i] for i in keep])
            for r in rows:
                w.writerow([r[i].strip() for i in keep])
    finite = all(abs(v) < 1.0 for v in columns(out, ("joint.q2",))["joint.q2"])   # m
    rc = p.returncode if p.returncode else (0 if finite and found else 3)
    return {"rc": rc, "wall": wall, "summary": {"parameters": {}} if found else {}, "out": out,
            "stderr": p.stderr}


def case(path: Path, tmp: Path, steps, stop, algorithm: str, exe: str | None = None) -> None:
    topo = json.loads(path.read_text())
    print(f"\n{path.stem}: {topo.get('description', '')[:110]}")
    print(HEADER)
    ref = measure(run(path, tmp / f"{path.stem}_ref", "gauss-seidel", 1e-4, "plain", "held", stop))
    print(row("gauss-seidel 0.1 ms (ref)", ref, ref), flush=True)
    K = float(topo["components"]["controller"].get("parameters", {}).get("K", 10000.0))
    for h in steps:
        tlm, hand = tmp / f"{path.stem}_tlm_{h}.json", tmp / f"{path.stem}_tlm_hand_{h}.json"
        tlm.write_text(json.dumps(tlm_topology(topo, h, algorithm)))
        with_hand = tlm_topology(topo, h, algorithm)
        b_h = hand_damping_in_master(with_hand)
        hand.write_text(json.dumps(with_hand))
        for label, topology in (("spring", path), ("line", tlm), ("line, b_h in master", hand)):
            fix = _fixer(b_h if topology is hand else None)
            # Z times the one-way delay: K h^2 (Jacobi), K h^2 / 4 (Gauss-Seidel)
            mass = (K * h * h * (0.25 if algorithm == "gauss-seidel" else 1.0)
                    if label.startswith("line") else math.nan)
            r = fix(run(topology, tmp / f"{path.stem}_{topology.stem}_{h}", algorithm, h, "plain",
                        "held", stop))
            print(row(f"{algorithm} {1e3 * h:g} ms {label}", measure(r, algorithm), ref, mass=mass),
                  flush=True)
            if exe:
                e = ecos(topology, tmp, h, stop, exe)
                x = fix(run(e["out"] / "system.ssp", e["out"] / "ssp_run", "jacobi", h, "plain",
                            "held", stop))
                print(row(f"{'exported ' + f'{1e3 * h:g} ms ' + label:36s}", measure(x), ref,
                          mass=mass), flush=True)
                print(f"{'ecos ' + f'{1e3 * h:g} ms ' + label:36s} {e['rc']:4d} "
                      f"{'diverged' if e['rc'] == 3 else 'stable' if e['rc'] == 0 else 'failed'}"
                      f"   positions - exported's: {_position_gap(e['out'], x['out']):.2g} m",
                      flush=True)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    names = sorted(x.stem for x in CASES.glob("*.json")) + ["teleop_foam"]
    p.add_argument("--cases", default=",".join(names),
                   help="comma-separated cases: benchmarks/heldout/ names or shipped topologies")
    p.add_argument("--steps", default="0.0005,0.001,0.002", help="comma-separated host steps (s)")
    p.add_argument("--stop", type=float, default=3.0, help="override experiment.stop (s)")
    p.add_argument("--algorithm", default="jacobi", help="the host's algorithm of the runs")
    p.add_argument("--ecos", default=None, metavar="ECOS",
                   help="also run each exported system in this ecos executable")
    args = p.parse_args(argv)
    steps = [float(s) for s in args.steps.split(",")]
    with tempfile.TemporaryDirectory(prefix="bench_tlm_") as tmp:
        for name in args.cases.split(","):
            path = CASES / f"{name}.json"
            case(path if path.is_file() else SHIPPED / f"{name}.json", Path(tmp), steps, args.stop,
                 args.algorithm, args.ecos)
    return 0


if __name__ == "__main__":
    sys.exit(main())
