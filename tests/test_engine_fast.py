"""The engine's specialised hot paths give the same bits as its reference paths.

* :func:`cosim.engine.algorithm.algorithms.compile_gauss_seidel` and :func:`~cosim.engine.algorithm.algorithms.compile_jacobi`
  (the generated macro steps the time loop uses) against :meth:`GaussSeidel.step` and
  :meth:`Jacobi.step`: the bus ``Y`` and ``U``
  compared byte for byte after every step, with the slaves' times and the
  units' ``end``, on a multi-rate system of hand-written C FMUs (units of 1, 2
  and 3 base steps, the last step cut at ``stop``, summed connections with
  gain and offset, an Integer output that sends one unit through the general
  path), and on the same system failing mid-run (same FMUError, same bus).
* :class:`cosim.engine.observer.observers.EnergyBooks` against the observers' own ``observe``.
* :class:`cosim.engine.observer.observers.BlockRecording` against :class:`Recorder` +
  :class:`EnergyLog`: the same file bytes, inline and through the formatter.

Equality here is exact (bytes of IEEE doubles): no tolerance.
"""

from __future__ import annotations

import ctypes
import importlib.util
import random
import shutil
from pathlib import Path
from types import SimpleNamespace

import pytest

from cosim.engine.errors import FMUError
from cosim.engine.execution import RunOptions, _Run
from cosim.engine.observer.observers import (BlockRecording, BondEnergyObserver, EnergyBooks, EnergyLog,
                             PassivityObserver, Recorder)
from cosim.engine.structure.system import (Bond, Component, Connection, Experiment, OutputSpec, PassivitySpec,
                          Port, System, VarRef)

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


def _ready_run(system, tmp: Path):
    run = _Run(system, RunOptions(out_dir=tmp, record=True, write_summary=False))
    alg = run.setup(tmp)
    run.initialize(alg)
    return run, alg


def _snapshot(run, alg):
    return (bytes(run.bus.Y), bytes(run.bus.U), [s.time for s in run.slaves.values()],
            [u.end for u in alg.units.values()])


def _step_all(run, alg, step):
    """Step to the end (or the first error); the snapshot after every step, and the error."""
    shots = [_snapshot(run, alg)]
    try:
        for n in range(alg.n_steps):
            step(n)
            shots.append(_snapshot(run, alg))
    except FMUError as exc:
        return shots + [_snapshot(run, alg)], exc
    return shots, None


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("record_integer", [True, False])
def test_generated_step_gives_the_general_steps_bits(cfmus, tmp_path, record_integer, algorithm):
    """compile_gauss_seidel / compile_jacobi: bus, slave times and unit ends equal byte for
    byte to GaussSeidel.step / Jacobi.step after each of the 10 steps."""
    system = multirate_system(cfmus, record_integer=record_integer, algorithm=algorithm)
    results = []
    for k, pick in enumerate((lambda a: a.step, lambda a: a.fast_step())):
        run, alg = _ready_run(system, tmp_path / str(k))
        try:
            fn = pick(alg)
            results.append(_step_all(run, alg, fn))
            if k == 1:
                src = fn.source
        finally:
            run.close(None)
    (ref, err_ref), (fast, err_fast) = results
    assert err_ref is None and err_fast is None
    assert len(ref) == 11 and ref == fast
    assert ref[-1][2] == pytest.approx([0.1] * 4, abs=1e-15)        # every slave reached stop
    assert ref[-1][3][2:] == [10, 10]                                # gain, decay: end at N
    # the inlined FMI calls are really used (decay only when it exchanges Reals alone)
    assert src.count("dostep") == (3 if record_integer else 4)
    assert ("feed(u" in src) == record_integer
    assert "if n % 3 == 0:" in src or record_integer
    assert ("if u1.end == n + 1:" in src or "if u2.end == n + 1:" in src) == (algorithm == "jacobi")


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_generated_step_fails_like_the_general_step(cfmus, tmp_path, algorithm):
    """Decay returns fmi2Error from doStep at t >= 0.05 s (its step at n = 6, t = 0.06 s):
    both paths raise the same FMUError and leave the same bus behind."""
    system = multirate_system(cfmus, fail_time=0.05, record_integer=False, algorithm=algorithm)
    results = []
    for k, pick in enumerate((lambda a: a.step, lambda a: a.fast_step())):
        run, alg = _ready_run(system, tmp_path / str(k))
        try:
            results.append(_step_all(run, alg, pick(alg)))
        finally:
            run.close(None)
    (ref, e1), (fast, e2) = results
    assert e1 is not None and e2 is not None
    key = lambda e: (e.component, e.function, e.status, e.time, str(e))  # noqa: E731
    assert key(e1) == key(e2)
    assert (e1.component, e1.function, e1.time) == ("decay", "fmi2DoStep", pytest.approx(0.06))
    assert ref == fast and len(ref) == 6 + 2                         # t_0, 6 steps, the failure


# --------------------------------------------------------------------------- observers
def _bus(n_slots: int, seed: int):
    refs = [VarRef("c", f"y{i}") for i in range(n_slots)]
    Y = (ctypes.c_double * n_slots)()
    rng = random.Random(seed)
    return SimpleNamespace(Y=Y, y_slot={r: i for i, r in enumerate(refs)}), refs, rng


def _books_case(bus, refs):
    """Every kind of bond (both side energies, flow only, effort only, none) and two checks."""
    sides = [(refs[2], refs[3]), (None, refs[6]), (refs[9], None), (None, None)]
    bonds = [Bond(f"b{k}", refs[4 * k], refs[4 * k + 1], a, b) for k, (a, b) in enumerate(sides)]
    specs = [PassivitySpec("p", (Port(refs[0], refs[1], 1.0), Port(refs[4], refs[5], -1.0)), 0.25),
             PassivitySpec("q", (Port(refs[8], refs[13], 0.5),), -1e-3)]
    bond = BondEnergyObserver(bus, bonds, 1e-3)
    pas = [PassivityObserver(s, bus, s.e0, 1e-3) for s in specs]
    return bond, pas


def _jitter(bus, rng, n):
    for i in range(len(bus.Y)):
        bus.Y[i] = bus.Y[i] + rng.gauss(0, 0.1) if n % 7 else (-0.0 if i % 5 == 0 else rng.uniform(-3, 3))


def _observe_both(n, t, reference, own, books, step):
    """Step ``n`` at ``t``: the reference observers' ``observe``, then the books (the
    observers themselves at n = 0, which starts the generated step; that step after).
    Returns the step function."""
    for o in reference:
        o.observe(n, t)
    if n == 0:
        for o in own:
            o.observe(0, t)
        return books.start()
    step(n, t)
    return step


def test_energy_books_give_the_observers_bits():
    """60 steps of random bus values (with -0.0 now and then): after sync, every bond's
    energy and power and every check's E, margin, min_margin, t_min equal the observers'
    own, and the books' recorded state holds the same doubles."""
    bus, refs, rng = _bus(16, 11)
    ref_bond, ref_pas = _books_case(bus, refs)
    bond, pas = _books_case(bus, refs)
    books = EnergyBooks(bond, pas)
    step = None
    for n in range(60):
        _jitter(bus, rng, n)
        t = n * 1e-3
        step = _observe_both(n, t, (ref_bond, *ref_pas), (bond, *pas), books, step)
        if n % 13 == 0 or n == 59:
            books.sync()
            assert [x.hex() for x in bond.energy] == [x.hex() for x in ref_bond.energy]
            assert [x.hex() for x in bond._power] == [x.hex() for x in ref_bond._power]
            assert [x.hex() for x in bond.values()] == [x.hex() for x in ref_bond.values()]
            for p, r in zip(pas, ref_pas):
                assert (p.energy.hex(), p.margin.hex(), p.min_margin.hex(), p._power.hex()) == \
                    (r.energy.hex(), r.margin.hex(), r.min_margin.hex(), r._power.hex())
                assert p.t_min == r.t_min
            W = books.W
            assert W[:4].tolist() == ref_bond.energy
            assert W[books.i_pas:books.i_pas + 4].tolist() == [ref_pas[0].energy, ref_pas[0].margin,
                                                               ref_pas[1].energy, ref_pas[1].margin]
    assert ref_pas[1].min_margin < 0 or ref_pas[0].t_min >= 0   # the checks did track something


@pytest.mark.parametrize("child, flush", [(False, 0.1), (True, 0.1), (None, 0.0)],
                         ids=["inline", "formatter-child", "flush-every-row"])
@pytest.mark.parametrize("every", [1, 3])
def test_block_recording_writes_the_reference_files(tmp_path, child, flush, every):
    """50 steps, every 1 or 3 (then the last point t_50 is added by finish): results.csv and
    energy.csv from the raw row block equal Recorder's and EnergyLog's byte for byte."""
    bus, refs, rng = _bus(16, 5)
    recorded = [refs[i] for i in (15, 0, 6, 6, 3, 12)]          # any order, a repeat
    ref_bond, ref_pas = _books_case(bus, refs)
    bond, pas = _books_case(bus, refs)
    books = EnergyBooks(bond, pas)
    (tmp_path / "ref").mkdir()
    opts = dict(flush_interval=flush, child=child)
    rec = Recorder(tmp_path / "ref" / "results.csv", bus, recorded, every, **opts)
    log = EnergyLog(tmp_path / "ref" / "energy.csv", [ref_bond, *ref_pas], every, **opts)
    block = BlockRecording(tmp_path / "new", bus, recorded, books, every, **opts)
    step = None
    for n in range(51):
        _jitter(bus, rng, n)
        t = n * 1e-3
        step = _observe_both(n, t, (ref_bond, *ref_pas, rec, log), (bond, *pas), books, step)
        block.observe(n, t)
    for r in (rec, log, block):
        r.finish(50, 50e-3)
        r.end_writing()
    for r in (rec, log, block):
        r.close()
    for name in ("results.csv", "energy.csv"):
        want = (tmp_path / "ref" / name).read_bytes()
        assert (tmp_path / "new" / name).read_bytes() == want, name
        assert want.count(b"\n") == 1 + (51 if every == 1 else 18)
    assert block.rows == (51 if every == 1 else 18)


def test_block_recording_with_time_only_files(tmp_path):
    """No recorded variable, no bond, no check: both files hold the time column alone."""
    bus, _, _ = _bus(3, 1)
    bond = BondEnergyObserver(bus, [], 1e-3)
    books = EnergyBooks(bond, [])
    block = BlockRecording(tmp_path, bus, [], books, 1, flush_interval=0.1, child=False)
    bond.observe(0, 0.0)
    step = books.start()
    for n in range(4):
        if n:
            step(n, n * 0.5)
        block.observe(n, n * 0.5)
    block.finish(3, 1.5)
    block.close()
    assert (tmp_path / "results.csv").read_text() == "time\n0\n0.5\n1\n1.5\n"
    assert (tmp_path / "energy.csv").read_text() == "time\n0\n0.5\n1\n1.5\n"
