"""Scaling of the engine's step cost with the number of FMUs and of recorded variables.

Usage::

    /tmp/venv/bin/python benchmarks/bench_scaling.py [--repeat 5] [--stop 2]

Networks (generated ``topology.json`` files in a temporary folder, built-in
FMUs only, Gauss-Seidel, every component at the 1 ms base step unless said):

* ``chain-N`` (N = 2, 6, 20 FMUs): one ``Operator`` (probe, 36 mm, 4 s
  period) holding the first of ``n = N/2`` ``Manipulator`` masses; each pair
  of neighbouring masses is coupled by a ``TeleopController`` (K = 1000 N/m,
  B = 10 N s/m): ``master_i.f = controller_{i-1}.f_s + controller_i.f_m``
  (the hand's ``f_u`` added on mass 1). So N = 2 is operator + one mass,
  N = 6 is operator + 3 masses + 2 controllers, N = 20 is operator + 10
  masses + 9 controllers. No bonds, no passivity entries.
* ``teleop_foam`` (6 FMUs, the shipped scenario: joint at 0.5 ms, five bonds,
  one passivity check) for reference.

Recorded variables (on ``chain-20``, interval = base step, so one row per
step): none (recording off, ``record=False``), and recording on with 1, 10,
50 and all 139 (every output of every component) variables in
``outputs.variables``. (An empty ``outputs.variables`` list records every
output, so "0 variables" is the recording-off row.)

Prints, per contender, the median of ``--repeat`` interleaved runs of the
engine's stepping wall time (``RunResult.wall_time``), the cost per base step
and per component-step (one ``fmi2DoStep`` with its set/get), and the
real-time factor.
"""

from __future__ import annotations

import json
import statistics
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import alternate, engine_run, parser  # noqa: E402

BASE = 1e-3   # s, base step of the chains


def chain_topology(n_fmus: int, stop: float, variables: int | str | None = None) -> dict:
    """``chain-N`` as a topology document (see the module docstring).

    ``variables``: None (the default list: every mass position), an int (the
    first that many outputs in component order) or ``"all"``.
    """
    if n_fmus < 2 or n_fmus % 2:
        raise ValueError(f"chain: n_fmus = {n_fmus} must be even and >= 2")
    n = n_fmus // 2
    comps = {"operator": {"fmu": "Operator", "parameters": {"trajectory": "probe", "depth": 0.036,
                                                           "period": 4.0}}}
    conns = [{"from": "master1.x", "to": "operator.x"}, {"from": "master1.v", "to": "operator.v"}]
    outputs = {"Operator": ("f_u", "x_ref", "v_ref", "E"),
               "Manipulator": ("x", "v", "E", "E_kin", "E_stored", "E_diss", "E_damp", "E_fric",
                               "E_num"),
               "TeleopController": ("f_m", "f_s", "E_m", "E_s", "E_spring")}
    for i in range(1, n + 1):
        comps[f"master{i}"] = {"fmu": "Manipulator"}
        sources = (["operator.f_u"] if i == 1 else [f"controller{i - 1}.f_s"])
        if i < n:
            comps[f"controller{i}"] = {"fmu": "TeleopController",
                                       "parameters": {"K": 1000.0, "B": 10.0}}
            sources.append(f"controller{i}.f_m")
            for end, mass in (("m", i), ("s", i + 1)):
                conns.append({"from": f"master{mass}.x", "to": f"controller{i}.x_{end}"})
                conns.append({"from": f"master{mass}.v", "to": f"controller{i}.v_{end}"})
        conns.append({"from": sources if len(sources) > 1 else sources[0], "to": f"master{i}.f"})
    every = [f"{name}.{v}" for name, c in comps.items() for v in outputs[c["fmu"]]]
    if variables is None:
        chosen = [f"master{i}.x" for i in range(1, n + 1)]
    elif variables == "all":
        chosen = every
    elif variables < 1:
        raise ValueError("chain: an empty outputs.variables list records every output; "
                         "use variables='all' or record=False for none")
    else:
        if variables > len(every):
            raise ValueError(f"chain-{n_fmus} has only {len(every)} outputs, asked for {variables}")
        chosen = every[:variables]
    return {"name": f"chain{n_fmus}",
            "experiment": {"start": 0.0, "stop": stop, "step": BASE, "algorithm": "gauss-seidel"},
            "components": comps, "connections": conns,
            "outputs": {"interval": BASE, "variables": chosen}}


def component_steps(system) -> int:
    """Number of ``fmi2DoStep`` calls of one run (all components)."""
    ex = system.experiment
    total = 0
    for comp in system.components.values():
        total += round((ex.stop - ex.start) / comp.step)
    return total


def _load(doc: dict, folder: Path):
    from cosim.engine.structure.topology import load_topology
    path = folder / f"{doc['name']}_{len(doc['outputs']['variables'])}.json"
    path.write_text(json.dumps(doc, indent=1))
    return load_topology(path)


def main(argv=None) -> int:
    """Build the networks, run them interleaved, print the table."""
    p = parser(__doc__.splitlines()[0])
    args = p.parse_args(argv)
    stop = args.stop or 2.0
    from cosim.engine.structure.topology import load_topology
    folder = Path(tempfile.mkdtemp(prefix="scaling_"))
    cases = {}   # name -> (system, record)
    for n in (2, 6, 20):
        cases[f"chain-{n}, 1 var"] = (_load(chain_topology(n, stop, 1), folder), True)
    cases["teleop_foam (6), 10 vars"] = (load_topology("teleop_foam", stop=stop), True)
    cases["chain-20, recording off"] = (_load(chain_topology(20, stop, 1), folder), False)
    for k in (10, 50, "all"):
        doc = chain_topology(20, stop, k)
        label = f"chain-20, {len(doc['outputs']['variables'])} vars" + (" (all)" if k == "all" else "")
        cases[label] = (_load(doc, folder), True)
    for system, record in cases.values():           # warm-up (FMU cache, imports)
        engine_run(system, record=record)
    contenders = {name: (lambda s=s, r=r: engine_run(s, record=r).wall_time)
                  for name, (s, r) in cases.items()}
    samples = alternate(contenders, args.repeat)
    print(f"scaling: {stop:g} s simulated per run, {args.repeat} interleaved runs each (medians)")
    print(f"{'network':<30} {'FMUs':>5} {'comp-steps':>10} {'wall s':>8} {'us/base step':>13} "
          f"{'us/comp-step':>13} {'RTF':>7}")
    for name, (system, _) in cases.items():
        wall = statistics.median(samples[name])
        ex = system.experiment
        n_base = round((ex.stop - ex.start) / ex.step)
        cs = component_steps(system)
        print(f"{name:<30} {len(system.components):>5} {cs:>10} {wall:8.3f} "
              f"{wall / n_base * 1e6:13.1f} {wall / cs * 1e6:13.2f} {(ex.stop - ex.start) / wall:7.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
