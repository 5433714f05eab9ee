"""The engine's hot path through its public entry points, exact to the bit.

* The macro step calls a Real-only FMU through its raw ctypes
  functions and any other slave through ``set_inputs`` / ``do_step`` /
  ``get_outputs``: :func:`cosim.engine.execution.simulate` with the FMUs seen
  through the slave protocol alone (``slave_factory``) writes the same
  ``results.csv`` and ``energy.csv`` bytes and fails with the same
  :class:`FMUError`, on a multi-rate system of hand-written C FMUs (units of 1,
  2 and 3 base steps, the last step cut at ``stop``, summed connections with
  gain and offset, an Integer output that sends one unit through the methods
  in every run), under both algorithms.
* :class:`cosim.engine.observer.observers.EnergyBooks` against the energy
  rule, the bond residual and eq. 11's margin written out here from their
  definitions (:mod:`cosim.engine.observer.books`), on random bus values.
* :class:`cosim.engine.observer.observers.BlockRecording`: ``results.csv``
  and ``energy.csv`` hold exactly the bus values and those numbers (every kind
  of bond's columns), inline and through the formatter child.

Equality here is exact (bytes of IEEE doubles): no tolerance.
"""

from __future__ import annotations

import csv
import ctypes
import importlib.util
import json
import math
import random
import shutil
from pathlib import Path
from types import SimpleNamespace

import pytest

from cosim.engine.execution import RunOptions, simulate
from cosim.engine.fmi.slave import open_slave
from cosim.engine.observer.observers import BlockRecording, EnergyBooks
from cosim.engine.structure.system import (Bond, Component, Connection, Experiment, OutputSpec,
                                           PassivitySpec, Port, System, VarRef)

HERE = Path(__file__).parent


@pytest.fixture(scope="module")
def cfmus(tmp_path_factory):
    if shutil.which("gcc") is None:
        pytest.skip("gcc not available")
    spec = importlib.util.spec_from_file_location("cfmu_build", HERE / "cfmu" / "build.py")
    build = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(build)
    out = tmp_path_factory.mktemp("cfmu_fast")
    return {n: build.build_fmu(n, out) for n in ("Decay", "Gain", "Force", "Mass")}


def multirate_system(cfmus, fail_time=-1.0, record_integer=True, algorithm="gauss-seidel"):
    """Mass (1 h) <- Force (1 h) + Gain (2 h); Gain.u = Mass.x; Decay (3 h) <- Gain.

    h = 10 ms to 0.1 s: Decay's step at n = 9 is cut to one base step.
    """
    V = VarRef.parse
    comps = {"mass": Component("mass", cfmus["Mass"], {"m": 2.0, "x0": 0.1, "v0": -0.3}),
             "force": Component("force", cfmus["Force"], {"F0": 1.5}),
             "gain": Component("gain", cfmus["Gain"], {"k": -40.0, "c": 0.2}, step=0.02),
             "decay": Component("decay", cfmus["Decay"], {"a": 3.0, "fail_time": fail_time},
                                step=0.03)}
    conns = (Connection((V("mass.v"),), V("force.v")),
             Connection((V("force.F"), V("gain.y")), V("mass.F"), 0.5, -0.1),
             Connection((V("mass.x"),), V("gain.u")),
             Connection((V("gain.y"),), V("decay.u"), -0.5, 0.25))
    record = ["mass.x", "mass.v", "decay.x"] + (["decay.steps"] if record_integer else [])
    bonds = (Bond("push", V("force.F"), V("mass.v"), V("force.E"), V("mass.E")),)
    return System("fast", Experiment(0.0, 0.1, 0.01, algorithm), comps, conns, bonds, (),
                  OutputSpec(None, tuple(V(r) for r in record)))


class ProtocolSlave:
    """An :class:`FMUSlave` seen through :class:`SlaveLike` alone, its ``do_step`` calls logged.

    ``raw=False`` hides ``raw_real_calls``, so the macro step must call the
    slave's methods; ``raw=True`` keeps it (then ``do_step`` is called only
    for a slave exchanging Integer or Boolean values).
    """

    def __init__(self, slave, raw: bool):
        object.__setattr__(self, "_slave", slave)
        object.__setattr__(self, "_raw", raw)
        object.__setattr__(self, "steps", [])

    def __getattr__(self, name):
        if name == "raw_real_calls" and not self._raw:
            raise AttributeError(name)
        return getattr(self._slave, name)

    def __setattr__(self, name, value):
        setattr(self._slave, name, value)

    def do_step(self, t, h):
        self.steps.append((t, h))
        self._slave.do_step(t, h)


def _run(system, out: Path, raw: bool | None):
    """simulate(); ``raw=None``: the engine's own FMU slaves, else :class:`ProtocolSlave` s."""
    made = {}

    def factory(name, comp):
        made[name] = ProtocolSlave(open_slave(name, comp.fmu), raw)
        return made[name]

    result = simulate(system, RunOptions(out_dir=out, format_child=False),
                      slave_factory=None if raw is None else factory)
    files = {f: (out / f).read_bytes() for f in ("results.csv", "energy.csv")}
    return result, files, made


def _last_row(path: Path) -> dict:
    rows = list(csv.DictReader(path.open()))
    return {k: float(v) for k, v in rows[-1].items()}


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("record_integer", [True, False])
def test_inlined_fmu_calls_give_the_slave_methods_bits(cfmus, tmp_path, record_integer, algorithm):
    """The same run three ways (the engine's slaves; the protocol with and without raw calls):
    results.csv, energy.csv and the bond summary equal byte for byte; the methods path
    steps every unit at its own rate, Decay's last step cut to one base step at stop."""
    system = multirate_system(cfmus, record_integer=record_integer, algorithm=algorithm)
    own, own_files, _ = _run(system, tmp_path / "own", None)
    raw, raw_files, raw_slaves = _run(system, tmp_path / "raw", True)
    meth, meth_files, slaves = _run(system, tmp_path / "methods", False)
    for r in (own, raw, meth):
        assert r.ok, r.error
        assert r.steps == 10 and r.algorithm == algorithm
    assert own_files == raw_files == meth_files
    assert json.dumps(own.bonds) == json.dumps(raw.bonds) == json.dumps(meth.bonds)
    h = 0.01
    assert [t for t, _ in slaves["gain"].steps] == pytest.approx([n * h for n in range(0, 10, 2)])
    assert {dt for _, dt in slaves["gain"].steps} == {2 * h}
    assert [x for step in slaves["decay"].steps for x in step] == \
        pytest.approx([0.0, 3 * h, 3 * h, 3 * h, 6 * h, 3 * h, 9 * h, h])
    assert len(slaves["mass"].steps) == len(slaves["force"].steps) == 10
    # with raw calls only the unit exchanging an Integer goes through do_step
    assert [len(raw_slaves[n].steps) for n in ("mass", "force", "gain")] == [0, 0, 0]
    assert len(raw_slaves["decay"].steps) == (4 if record_integer else 0)
    last = _last_row(tmp_path / "own" / "results.csv")
    assert last["time"] == pytest.approx(0.1, abs=1e-15)
    if record_integer:
        assert last["decay.steps"] == 4
    # summary.json's bond numbers are energy.csv's last row (one definition, two readers)
    energy = _last_row(tmp_path / "own" / "energy.csv")
    push = own.bonds["push"]
    for key in ("energy", "effort_energy", "flow_energy", "residual"):
        assert push[key].hex() == energy[f"push.{key}"].hex(), key


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_inlined_fmu_calls_fail_like_the_slave_methods(cfmus, tmp_path, algorithm):
    """Decay returns fmi2Error from doStep at t >= 0.05 s (its step at n = 6, t = 0.06 s):
    both paths end the run with the same FMUError and the same files up to t_6."""
    system = multirate_system(cfmus, fail_time=0.05, record_integer=False, algorithm=algorithm)
    own, own_files, _ = _run(system, tmp_path / "own", None)
    meth, meth_files, _ = _run(system, tmp_path / "methods", False)
    key = lambda e: (e.component, e.function, e.status, e.time, str(e))  # noqa: E731
    assert own.status == meth.status == "failed"
    assert key(own.error) == key(meth.error)
    assert (own.error.component, own.error.function, own.error.time) == \
        ("decay", "fmi2DoStep", pytest.approx(0.06))
    assert own.steps == meth.steps == 6
    assert own_files == meth_files
    assert own_files["results.csv"].count(b"\n") == 1 + 7                # header, t_0 .. t_6


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_inlined_fmu_calls_in_an_iterated_loop(cfmus, tmp_path, algorithm):
    """g1.u = g2.y, g2.u = g1.y + decay.x (a summed connection inside the loop): a certain
    algebraic loop of two C FMUs, iterated with rollback. The sweeps with raw calls and
    with the slave methods give the same files; every recorded point is converged
    (g1.u = g2.y to the tolerance)."""
    V = VarRef.parse
    comps = {"g1": Component("g1", cfmus["Gain"], {"k": 0.5, "c": 1.0}),
             "g2": Component("g2", cfmus["Gain"], {"k": -0.8, "c": 0.3}),
             "decay": Component("decay", cfmus["Decay"], {"a": 2.0, "x0": 1.0})}
    conns = (Connection((V("g2.y"),), V("g1.u")),
             Connection((V("g1.y"), V("decay.x")), V("g2.u")),
             Connection((V("g1.y"),), V("decay.u"), -1.0, 0.5))
    record = ("g1.u", "g1.y", "g2.y", "decay.x")
    system = System("loop", Experiment(0.0, 0.2, 0.01, algorithm, 1e-12, 100), comps, conns, (), (),
                    OutputSpec(None, tuple(V(r) for r in record)))
    own, own_files, _ = _run(system, tmp_path / "own", None)
    meth, meth_files, _ = _run(system, tmp_path / "methods", False)
    assert own.ok and meth.ok, (own.error, meth.error)
    assert own_files == meth_files
    assert own.algebraic_loops == [{"cycle": ["g2.y", "g1.u", "g1.y", "g2.u", "g2.y"],
                                    "certain": True, "iterated": True}]
    rows = list(csv.DictReader((tmp_path / "own" / "results.csv").open()))
    assert len(rows) == 21
    for row in rows:
        assert abs(float(row["g1.u"]) - float(row["g2.y"])) <= 1e-11
        assert float(row["g1.y"]) == 0.5 * float(row["g1.u"]) + 1.0


# --------------------------------------------------------------------------- the books
def _bus(n_slots: int):
    refs = [VarRef("c", f"y{i}") for i in range(n_slots)]
    Y = (ctypes.c_double * n_slots)()
    return SimpleNamespace(Y=Y, y_slot={r: i for i, r in enumerate(refs)}), refs


def _books_case(bus, refs, h=1e-3):
    """Every kind of bond (both side energies, flow only, effort only, none) and two checks."""
    sides = [(refs[2], refs[3]), (None, refs[6]), (refs[9], None), (None, None)]
    bonds = [Bond(f"b{k}", refs[4 * k], refs[4 * k + 1], a, b) for k, (a, b) in enumerate(sides)]
    specs = [PassivitySpec("p", (Port(refs[0], refs[1], 1.0), Port(refs[4], refs[5], -1.0)), 0.25),
             PassivitySpec("q", (Port(refs[8], refs[13], 0.5),), -1e-3)]
    books = EnergyBooks(bus, bonds, specs, [0.25, -1e-3], h, atol=1e-4)
    return books, bonds, specs


class Oracle:
    """The books' definitions written out (:mod:`cosim.engine.observer.books`): left Riemann
    sums of the powers held over each step, the side-energy changes since t_0, the residual,
    eq. 11's margin E + e0 and its minimum."""

    def __init__(self, Y, bonds, specs, e0, h, slot):
        self.Y, self.bonds, self.specs, self.e0, self.h, self.slot = Y, bonds, specs, e0, h, slot
        self.E = [0.0] * len(bonds)
        self.PE = [0.0] * len(specs)
        self.min = [math.inf] * len(specs)
        self.tmin = [math.nan] * len(specs)

    def _y(self, ref):
        return self.Y[self.slot[ref]]

    def observe(self, n, t):
        if n == 0:
            self.side0 = [(self._y(b.effort_energy) if b.effort_energy else None,
                           self._y(b.flow_energy) if b.flow_energy else None) for b in self.bonds]
        else:
            self.E = [E + P * self.h for E, P in zip(self.E, self.P)]
            self.PE = [E + P * self.h for E, P in zip(self.PE, self.PP)]
        self.P = [self._y(b.effort) * self._y(b.flow) for b in self.bonds]
        self.PP = []
        for s in self.specs:
            p = 0.0
            for port in s.ports:
                p = p + port.sign * self._y(port.effort) * self._y(port.flow)
            self.PP.append(p)
        self.margin = [E + e0 for E, e0 in zip(self.PE, self.e0)]
        for j, m in enumerate(self.margin):
            if m < self.min[j]:
                self.min[j], self.tmin[j] = m, t

    def columns(self) -> list[float]:
        out = []
        for k, b in enumerate(self.bonds):
            a0, f0 = self.side0[k]
            da = self._y(b.effort_energy) - a0 if b.effort_energy else math.nan
            df = self._y(b.flow_energy) - f0 if b.flow_energy else math.nan
            r = (df - da if b.effort_energy and b.flow_energy else df - self.E[k] if b.flow_energy
                 else self.E[k] - da if b.effort_energy else math.nan)
            out += [self.E[k], da, df, r]
        for E, m in zip(self.PE, self.margin):
            out += [E, m]
        return out


def _jitter(bus, rng, n):
    for i in range(len(bus.Y)):
        bus.Y[i] = bus.Y[i] + rng.gauss(0, 0.1) if n % 7 else (-0.0 if i % 5 == 0 else rng.uniform(-3, 3))


def _hex(xs):
    return [x.hex() if isinstance(x, float) else x for x in xs]


def test_energy_books_follow_their_definitions():
    """60 steps of random bus values (with -0.0 now and then): the recorded state and both
    summaries equal the definitions bit for bit after every step, for every kind of bond;
    a check passes by min_margin >= -atol."""
    bus, refs = _bus(16)
    rng = random.Random(11)
    books, bonds, specs = _books_case(bus, refs)
    oracle = Oracle(bus.Y, bonds, specs, [0.25, -1e-3], 1e-3, bus.y_slot)
    assert books.columns() == ["b0.energy", "b0.effort_energy", "b0.flow_energy", "b0.residual",
                               "b1.energy", "b1.effort_energy", "b1.flow_energy", "b1.residual",
                               "b2.energy", "b2.effort_energy", "b2.flow_energy", "b2.residual",
                               "b3.energy", "b3.effort_energy", "b3.flow_energy", "b3.residual",
                               "p.E", "p.margin", "q.E", "q.margin"]
    observe = None
    for n in range(60):
        _jitter(bus, rng, n)
        t = n * 1e-3
        oracle.observe(n, t)
        if n == 0:
            observe = books.start(t)
        else:
            observe(n, t)
        want = oracle.columns()
        assert _hex(books.W[books.i_energy:books.i_energy + 4]) == _hex(oracle.E)
        assert _hex(books.W[books.i_pas:books.i_pas + 4]) == _hex(want[16:])
        summary = books.bonds_summary()
        for k, b in enumerate(bonds):
            got = summary[b.name]
            E, da, df, r = want[4 * k:4 * k + 4]
            assert (got["effort_energy"] is None) == (b.effort_energy is None)
            assert (got["flow_energy"] is None) == (b.flow_energy is None)
            assert _hex([got["energy"], got["effort_energy"], got["flow_energy"], got["residual"]]) == \
                _hex([E, None if b.effort_energy is None else da, None if b.flow_energy is None else df,
                      None if b.effort_energy is None and b.flow_energy is None else r]), (n, k)
        pas = books.passivity_summary()
        for j, s in enumerate(specs):
            got = pas[s.name]
            assert _hex([got["energy"], got["min_margin"], got["e0"]]) == \
                _hex([oracle.PE[j], oracle.min[j], oracle.e0[j]])
            assert got["t_min"] == oracle.tmin[j] or (math.isnan(got["t_min"]) and math.isnan(oracle.tmin[j]))
            assert got["passed"] == (oracle.min[j] >= -1e-4)
    assert summary["b3"]["residual"] is None and math.isnan(want[15])
    assert pas["q"]["min_margin"] < 0 or oracle.tmin[0] >= 0


@pytest.mark.parametrize("child, flush", [(False, 0.1), (True, 0.1), (None, 0.0)],
                         ids=["inline", "formatter-child", "flush-every-row"])
@pytest.mark.parametrize("every", [1, 3])
def test_block_recording_writes_the_bus_and_the_books(tmp_path, child, flush, every):
    """50 steps, every 1 or 3 (then the last point t_50 is added by finish): results.csv holds
    the recorded bus values (any order, a repeat) and energy.csv the books' definitions,
    the time with %.15g and every value as repr, byte for byte."""
    bus, refs = _bus(16)
    rng = random.Random(5)
    recorded = [refs[i] for i in (15, 0, 6, 6, 3, 12)]
    books, bonds, specs = _books_case(bus, refs)
    oracle = Oracle(bus.Y, bonds, specs, [0.25, -1e-3], 1e-3, bus.y_slot)
    block = BlockRecording(tmp_path, bus, recorded, books, every, flush_interval=flush, child=child)
    results = ["time," + ",".join(map(str, recorded))]
    energy = ["time," + ",".join(books.columns())]
    observe = None
    for n in range(51):
        _jitter(bus, rng, n)
        t = n * 1e-3
        oracle.observe(n, t)
        observe = books.start(t) if n == 0 else observe
        if n:
            observe(n, t)
        block.observe(n, t)
        if n % every == 0 or n == 50:
            results.append("%.15g" % t + "".join(f",{bus.Y[bus.y_slot[r]]!r}" for r in recorded))
            energy.append("%.15g" % t + "".join(f",{x!r}" for x in oracle.columns()))
    block.finish(50, 50e-3)
    block.end_writing()
    block.close()
    assert (tmp_path / "results.csv").read_text() == "\n".join(results) + "\n"
    assert (tmp_path / "energy.csv").read_text() == "\n".join(energy) + "\n"
    assert block.rows == (51 if every == 1 else 18) == len(results) - 1


def test_block_recording_with_time_only_files(tmp_path):
    """No recorded variable, no bond, no check: both files hold the time column alone."""
    bus, _ = _bus(3)
    books = EnergyBooks(bus, [], [], [], 1e-3)
    block = BlockRecording(tmp_path, bus, [], books, 1, flush_interval=0.1, child=False)
    step = books.start(0.0)
    for n in range(4):
        if n:
            step(n, n * 0.5)
        block.observe(n, n * 0.5)
    block.finish(3, 1.5)
    block.close()
    assert (tmp_path / "results.csv").read_text() == "time\n0\n0.5\n1\n1.5\n"
    assert (tmp_path / "energy.csv").read_text() == "time\n0\n0.5\n1\n1.5\n"
    assert books.bonds_summary() == {} and books.passivity_summary() == {}


class _Broken(ProtocolSlave):
    """A slave whose ``do_step`` raises a Python error at ``t >= 0.05`` s (a bug in a component)."""

    def do_step(self, t, h):
        if t >= 0.05:
            raise ZeroDivisionError("component bug")
        super().do_step(t, h)


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_failing_component_traceback_shows_source_lines(cfmus, tmp_path, algorithm):
    """A Python error inside a component propagates out of the macro step with every frame a
    real file and line of source: the engine's step is plain code, nothing generated."""
    import traceback
    system = multirate_system(cfmus, record_integer=False, algorithm=algorithm)

    def factory(name, comp):
        return _Broken(open_slave(name, comp.fmu), False)

    with pytest.raises(ZeroDivisionError) as info:
        simulate(system, RunOptions(out_dir=tmp_path, format_child=False), slave_factory=factory)
    frames = traceback.extract_tb(info.value.__traceback__)
    assert any(Path(f.filename).name == "steps.py" for f in frames)
    for f in frames:
        assert Path(f.filename).is_file(), f.filename
        assert f.line, (f.filename, f.lineno)
