"""The models' own cost per step, without FMI: teleop_foam's six models wired in one Python loop.

Usage::

    python benchmarks/bench_models.py [--repeat 7] [--stop 4] [--clock wall|cpu] [--json]
    python benchmarks/bench_models.py --against /other/venv/bin/python [--repeat 7]
    python benchmarks/bench_models.py --against-models /other/src/teleop_models [--repeat 7]

Each model is driven exactly as its FMU wrapper drives it (``fmus/wrapper.py``):
per communication step one call of its bulk input writer
(``Block.input_writer``), one of its step (``Block.stepper``) and one of its
all-outputs reader (``Block.output_reader(output_names)``). The wiring,
parameters and order are teleop_foam's (Gauss-Seidel at 1 ms: operator,
master, controller, compensator, joint, foam), so the inputs are those of
the co-simulation. Only public interfaces are used, so the script runs
against any version of ``teleop_models``.

Two kinds of sample per run: the loop's wall time without timers
(``loop``), and, in a second pass, each model's write + step + read time
(``perf_counter`` around each; the timers' own cost, about 0.1 us per model
and step, is included and the same for every version).

``--clock cpu`` times with this thread's CPU time instead of the wall clock
(on a machine shared with other processes, preemption then no longer enters
the numbers).

``--against PYTHON`` runs this script under this interpreter and under
``PYTHON`` alternately, one run each per repeat, each first in turn (so
drift of a shared machine, and whatever the first of a pair pays, hits
both), and prints the medians side by side with their ratio.

``--against-models FOLDER`` compares with another copy of the package (its
folder, e.g. an older checkout's ``src/teleop_models``) in this same
process: imported under another name, the two networks run in turn, each
first in turn, one run each per repeat. No second interpreter, so nothing
that differs between two processes (memory layout, start-up state) enters
the ratio.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path


def _network(package: str = "teleop_models"):
    def load(module):
        return importlib.import_module(f"{package}.{module}")
    controller = load("controller")
    models = {"operator": load("operator").Operator(), "master": load("manipulator").Manipulator(),
              "controller": controller.TeleopController(controller.ControllerParams(K=10000.0, B=10.0)),
              "compensator": load("compensator").FrictionCompensator(),
              "joint": load("tendon_joint").TendonJoint(), "foam": load("environment").Environment()}
    ports = {name: (m.input_writer(m.input_names), m.stepper(), m.output_reader(m.output_names))
             for name, m in models.items()}
    return models, ports


def _run(stop: float, timed: bool, clock=time.perf_counter,
         package: str = "teleop_models") -> dict[str, float]:
    """One run of ``stop`` s at 1 ms; time of the loop or per model (s) by ``clock``."""
    models, ports = _network(package)
    names = {n: {k: i for i, k in enumerate(m.output_names)} for n, m in models.items()}
    y = {n: ports[n][2]() for n in models}
    mx, mv = names["master"]["x"], names["master"]["v"]
    fu, fm, fs = names["operator"]["f_u"], names["controller"]["f_m"], names["controller"]["f_s"]
    fc, q1, v1 = names["compensator"]["f_comp"], names["joint"]["q1"], names["joint"]["v1"]
    q2, v2, fe = names["joint"]["q2"], names["joint"]["v2"], names["foam"]["f_e"]
    wiring = {   # inputs of each model from the current outputs (Gauss-Seidel: latest values)
        "operator": lambda: (y["master"][mx], y["master"][mv]),
        "master": lambda: (y["operator"][fu] + y["controller"][fm],),
        "controller": lambda: (y["master"][mx], y["master"][mv], y["joint"][q1], y["joint"][v1]),
        "compensator": lambda: (y["joint"][q1],),
        "joint": lambda: (y["controller"][fs] + y["compensator"][fc], y["foam"][fe]),
        "foam": lambda: (y["joint"][q2], y["joint"][v2]),
    }
    order = [(n, wiring[n], *ports[n]) for n in models]
    dt, n_steps = 1e-3, int(round(stop / 1e-3))
    if not timed:
        t0 = clock()
        for _ in range(n_steps):
            for name, inputs, write, step, read in order:
                write(inputs())
                step(dt)
                y[name] = read()
        return {"loop": clock() - t0}
    spent = dict.fromkeys(models, 0.0)
    for _ in range(n_steps):
        for name, inputs, write, step, read in order:
            u = inputs()
            t0 = clock()
            write(u)
            step(dt)
            y[name] = read()
            spent[name] += clock() - t0
    return spent


def _samples(stop: float, repeat: int, clock=time.perf_counter,
             package: str = "teleop_models") -> dict[str, list[float]]:
    out: dict[str, list[float]] = {}
    _run(0.2, False, clock, package)                  # warm-up
    for _ in range(repeat):
        for key, value in {**_run(stop, False, clock, package),
                           **_run(stop, True, clock, package)}.items():
            out.setdefault(key, []).append(value)
    return out


def _load_against(folder: str) -> str:
    """Import the package in ``folder`` as ``teleop_models_against``; its name."""
    path = Path(folder).resolve()
    spec = importlib.util.spec_from_file_location("teleop_models_against", path / "__init__.py",
                                                  submodule_search_locations=[str(path)])
    if spec is None or not (path / "__init__.py").is_file():
        raise SystemExit(f"bench_models: --against-models {folder}: no package there "
                         f"(give the folder holding teleop_models' __init__.py)")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return spec.name


def _us_per_step(samples: dict[str, list[float]], stop: float) -> dict[str, float]:
    steps = stop / 1e-3
    return {k: statistics.median(v) / steps * 1e6 for k, v in samples.items()}


def main(argv=None) -> int:
    """Measure (and with ``--against``, compare) and print the table."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeat", type=int, default=7, help="runs (median)")
    p.add_argument("--stop", type=float, default=4.0, help="simulated time per run (s)")
    p.add_argument("--json", action="store_true", help="print the raw samples as JSON")
    p.add_argument("--against", metavar="PYTHON", help="another interpreter to compare with")
    p.add_argument("--against-models", metavar="FOLDER",
                   help="another copy of teleop_models to compare with in this process")
    p.add_argument("--clock", choices=("wall", "cpu"), default="wall",
                   help="time by the wall clock (default) or by this thread's CPU time")
    args = p.parse_args(argv)
    clock = time.thread_time if args.clock == "cpu" else time.perf_counter
    if args.against_models:
        pair = (("this", "teleop_models"), ("against", _load_against(args.against_models)))
        runs = {"this": {}, "against": {}}
        for i in range(args.repeat):
            for who, package in (pair if i % 2 == 0 else pair[::-1]):
                for key, values in _samples(args.stop, 1, clock, package).items():
                    runs[who].setdefault(key, []).extend(values)
        _print_table(runs, args)
        return 0
    if not args.against:
        samples = _samples(args.stop, args.repeat, clock)
        if args.json:
            print(json.dumps(samples))
        else:
            for key, us in _us_per_step(samples, args.stop).items():
                print(f"{key:<12} {us:8.3f} us/step")
        return 0
    runs: dict[str, dict[str, list[float]]] = {"this": {}, "against": {}}
    pair = (("this", sys.executable), ("against", args.against))
    for i in range(args.repeat):
        for who, python in (pair if i % 2 == 0 else pair[::-1]):    # each first in turn
            text = subprocess.run([python, __file__, "--repeat", "1", "--stop", str(args.stop),
                                   "--clock", args.clock, "--json"],
                                  check=True, capture_output=True, text=True).stdout
            for key, values in json.loads(text).items():
                runs[who].setdefault(key, []).extend(values)
    _print_table(runs, args)
    return 0


def _print_table(runs: dict[str, dict[str, list[float]]], args: argparse.Namespace) -> None:
    this, other = (_us_per_step(runs[w], args.stop) for w in ("this", "against"))
    print(f"us per 1 ms step, medians of {args.repeat} alternating runs, {args.clock} clock\n"
          f"{'':<12} {'this':>9} {'against':>9} {'this/against':>13}")
    for key in this:
        print(f"{key:<12} {this[key]:9.3f} {other[key]:9.3f} {this[key] / other[key]:13.3f}")


if __name__ == "__main__":
    raise SystemExit(main())
