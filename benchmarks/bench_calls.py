"""The fixed cost of a pythonfmu FMI call, by calling convention.

Usage::

    /tmp/venv/bin/python benchmarks/bench_calls.py [--repeat 7] [--steps 4000]

Builds a trivial pythonfmu 0.7 FMU (one input, one output; ``set_real`` does
nothing, ``get_real`` returns a constant, ``do_step`` returns True) in a
temporary folder, loads six instances with fmpy and steps them like the
teleoperator (per step and instance: ``fmi2SetReal``, ``fmi2DoStep``,
``fmi2GetReal``), interleaved run after run, with three conventions:

* ``typed``: fmpy's ctypes prototypes (``argtypes`` set, arguments Python
  ints and floats), the GIL released around each call;
* ``untyped``: fresh pointers without ``argtypes``, every argument a
  preallocated ctypes object (``cosim.engine.fmi.slave.FMUSlave.raw_real_calls``);
* ``untyped, GIL held``: the same through ``ctypes.PyDLL`` (what the engine
  does for PythonFMU FMUs, which take the GIL themselves).

Prints the medians in us per step and per call, and the ratios. What remains
in the last row is pythonfmu's C++ layer, ctypes' call and a one-line Python
method: the floor of any master driving pythonfmu FMUs this way.
"""

from __future__ import annotations

import argparse
import ctypes
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

_SCRIPT = '''
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Initial


class TrivialCall(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.y = 0.0
        self.register_variable(Real("u", causality=Fmi2Causality.input,
                                    variability=Fmi2Variability.continuous))
        self.register_variable(Real("y", causality=Fmi2Causality.output,
                                    variability=Fmi2Variability.continuous,
                                    initial=Fmi2Initial.exact))

    def get_real(self, vrs):
        return [0.0]

    def set_real(self, vrs, values):
        pass

    def do_step(self, current_time, step_size):
        return True
'''


def build(folder: Path) -> Path:
    """The trivial FMU, built with ``pythonfmu build`` into ``folder``."""
    script = folder / "TrivialCall.py"
    script.write_text(_SCRIPT)
    subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f", str(script), "-d", str(folder)],
                   check=True, capture_output=True)
    return folder / "TrivialCall.fmu"


def instances(fmu: Path, n: int) -> list:
    """``n`` initialised fmpy slaves of ``fmu``."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    md = read_model_description(str(fmu))
    out = []
    for k in range(n):
        s = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu)),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName=f"i{k}")
        s.instantiate()
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.exitInitializationMode()
        out.append(s)
    return out


def plans(slaves: list) -> dict[str, tuple]:
    """Per convention: the per-instance call tuples and the time/step arguments."""
    vin, vout = (ctypes.c_uint * 1)(0), (ctypes.c_uint * 1)(1)
    bufs = [((ctypes.c_double * 1)(0.0), (ctypes.c_double * 1)(0.0)) for _ in slaves]
    typed = [(s.component, s._functions["fmi2SetReal"], s._functions["fmi2DoStep"],
              s._functions["fmi2GetReal"], 1, b_in, b_out) for s, (b_in, b_out) in zip(slaves, bufs)]

    def untyped(cls):
        rows = []
        for s, (b_in, b_out) in zip(slaves, bufs):
            lib = cls(s.dll._name, handle=s.dll._handle)
            fs = []
            for name in ("fmi2SetReal", "fmi2DoStep", "fmi2GetReal"):
                f = lib[name]
                f.restype = ctypes.c_int
                fs.append(f)
            rows.append((ctypes.c_void_p(s.component), *fs, ctypes.c_size_t(1), b_in, b_out))
        return rows
    return {"typed": (typed, vin, vout), "untyped": (untyped(ctypes.CDLL), vin, vout),
            "untyped, GIL held": (untyped(ctypes.PyDLL), vin, vout)}


def run(name: str, plan: tuple, steps: int, h: float = 1e-3) -> float:
    """Wall time (s) of ``steps`` steps of every instance with convention ``name``."""
    rows, vin, vout = plan
    t0 = time.perf_counter()
    if name == "typed":
        for n in range(steps):
            t = n * h
            for c, fset, fstep, fget, one, b_in, b_out in rows:
                fset(c, vin, one, b_in)
                fstep(c, t, h, 1)
                fget(c, vout, one, b_out)
    else:
        tv, hv, noset = ctypes.c_double(), ctypes.c_double(h), ctypes.c_int(1)
        for n in range(steps):
            tv.value = n * h
            for c, fset, fstep, fget, one, b_in, b_out in rows:
                fset(c, vin, one, b_in)
                fstep(c, tv, hv, noset)
                fget(c, vout, one, b_out)
    return time.perf_counter() - t0


def main(argv=None) -> int:
    """Build, run interleaved, print the table."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeat", type=int, default=7)
    p.add_argument("--steps", type=int, default=4000)
    p.add_argument("--instances", type=int, default=6)
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="calls_") as tmp:
        slaves = instances(build(Path(tmp)), args.instances)
        conventions = plans(slaves)
        samples: dict[str, list[float]] = {k: [] for k in conventions}
        for _ in range(args.repeat):
            for name, plan in conventions.items():
                samples[name].append(run(name, plan, args.steps))
        for s in slaves:
            s.terminate()
            s.freeInstance()
    calls = 3 * args.instances
    base = statistics.median(samples["typed"])
    print(f"{args.instances} trivial pythonfmu FMUs, {args.steps} steps, {args.repeat} interleaved "
          f"runs (medians)")
    print(f"{'convention':<20} {'us/step':>8} {'us/call':>8} {'x typed':>8}")
    for name, xs in samples.items():
        m = statistics.median(xs)
        print(f"{name:<20} {m / args.steps * 1e6:8.2f} {m / args.steps / calls * 1e6:8.3f} "
              f"{m / base:8.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
