"""Our engine against libcosim (libcosimpy) on the same FMUs and connections (target: ours <= 0.8 x libcosim).

Usage::

    /tmp/venv/bin/python benchmarks/bench_libcosim.py [--repeat 5] [--topology teleop_foam]

The topology is translated into an ``OspSystemStructure.xml`` (each
component's ``step`` as its ``stepSize``, its parameters as initial values,
one-to-one connections as ``VariableConnection``, summed sources through a
``Sum`` function); libcosim runs it with its fixed-step algorithm and no
observer (``execution.step(N)``, one call). Ours runs the same system with
``record=False`` (bond energies and passivity still computed) in both
algorithms; libcosim's fixed-step algorithm is Jacobi-like, so
``jacobi`` is the like-for-like row. Times are stepping only, setup excluded.
Connections with a gain or offset are not translated (they raise).
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path
from xml.sax.saxutils import quoteattr

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import alternate, engine_run, parser, print_report  # noqa: E402


def _initial_value(name: str, value) -> str:
    if isinstance(value, str):
        tag = f'<String value={quoteattr(value)}/>'
    elif isinstance(value, bool):
        tag = f'<Boolean value="{str(value).lower()}"/>'
    elif isinstance(value, int):
        tag = f'<Integer value="{value}"/>'
    else:
        tag = f'<Real value="{float(value)!r}"/>'
    return f'<InitialValue variable={quoteattr(name)}>{tag}</InitialValue>'


def osp_config(system, folder: Path) -> Path:
    """``OspSystemStructure.xml`` for ``system`` (see the module docstring)."""
    ex = system.experiment
    sims, functions, conns = [], [], []
    for name, comp in system.components.items():
        inits = "".join(_initial_value(k, v) for k, v in comp.parameters.items())
        sims.append(f'<Simulator name="{name}" source="{Path(comp.fmu).resolve().as_uri()}" '
                    f'stepSize="{comp.step or ex.step!r}"><InitialValues>{inits}'
                    f'</InitialValues></Simulator>')
    var = ('<VariableConnection><Variable simulator="{}" name="{}"/>'
           '<Variable simulator="{}" name="{}"/></VariableConnection>')
    for k, c in enumerate(system.connections):
        if c.gain != 1.0 or c.offset != 0.0:
            raise ValueError(f"connection to {c.target}: gain/offset not translated to OSP")
        if len(c.sources) == 1:
            s = c.sources[0]
            conns.append(var.format(s.component, s.variable, c.target.component, c.target.variable))
            continue
        fn = f"sum{k}"
        functions.append(f'<Sum name="{fn}" inputCount="{len(c.sources)}"/>')
        for i, s in enumerate(c.sources):
            conns.append(f'<SignalConnection><Variable simulator="{s.component}" '
                         f'name="{s.variable}"/><Signal function="{fn}" name="in[{i}]"/>'
                         f'</SignalConnection>')
        conns.append(f'<SignalConnection><Signal function="{fn}" name="out"/><Variable '
                     f'simulator="{c.target.component}" name="{c.target.variable}"/>'
                     f'</SignalConnection>')
    xml = ('<?xml version="1.0" encoding="utf-8"?>\n<OspSystemStructure xmlns='
           '"http://opensimulationplatform.com/MSMI/OSPSystemStructure" version="0.1">'
           f'<StartTime>{ex.start!r}</StartTime><BaseStepSize>{ex.step!r}</BaseStepSize>'
           '<Algorithm>fixedStep</Algorithm><Simulators>' + "".join(sims) + '</Simulators>'
           '<Functions>' + "".join(functions) + '</Functions><Connections>' + "".join(conns)
           + '</Connections></OspSystemStructure>\n')
    path = Path(folder) / "OspSystemStructure.xml"
    path.write_text(xml)
    return path


def libcosim_run(config: Path, n_steps: int) -> float:
    """Wall time (s) of ``n_steps`` base steps of libcosim's fixed-step algorithm."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    log_output_level(CosimLogLevel.WARNING)
    execution = CosimExecution.from_osp_config_file(str(config))
    t0 = time.perf_counter()
    if not execution.step(n_steps):
        raise RuntimeError("libcosim step failed")
    wall = time.perf_counter() - t0
    execution.stop()
    return wall


def main(argv=None) -> int:
    """Run the comparison and print the table."""
    args = parser(__doc__.splitlines()[0]).parse_args(argv)
    from cosim.engine.algorithm.algorithms import time_grid
    from cosim.engine.structure.topology import load_topology
    gs = load_topology(args.topology, stop=args.stop, algorithm="gauss-seidel")
    jac = load_topology(args.topology, stop=args.stop, algorithm="jacobi")
    n_steps = time_grid(gs.experiment)
    config = osp_config(gs, Path(tempfile.mkdtemp(prefix="osp_")))
    contenders = {
        "libcosim fixedStep": lambda: libcosim_run(config, n_steps),
        "ours, jacobi, recording off": lambda: engine_run(jac, record=False).wall_time,
        "ours, gauss-seidel, recording off": lambda: engine_run(gs, record=False).wall_time,
    }
    libcosim_run(config, 10)                   # warm-up
    samples = alternate(contenders, args.repeat)
    sim = gs.experiment.stop - gs.experiment.start
    print_report(f"{args.topology}: {sim:g} s simulated, {n_steps} base steps of {gs.experiment.step:g} s, "
                 f"{args.repeat} runs each (medians)", samples, sim, floor="libcosim fixedStep")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
