"""Issue 8: the specialised fast paths give the general paths' results to the bit.

* ``TendonJoint._advance_linear_coulomb`` (linear tendon, two Coulomb/viscous
  surfaces) against ``TendonJoint._advance_general`` on random parameters and
  inputs that make the surfaces stick, slide, reverse and miss the warm start
  (the kink-scan fallback): every output and every state variable is compared
  with ``float.hex`` (so even the sign of a zero must agree).
* the memoised ``FrictionCompensator`` feed-through against a fresh evaluation
  at every read.
* a whole ``teleop_foam`` co-simulation (FMUs in this process, so they use the
  same model classes) with both fast paths against one with both disabled:
  ``results.csv`` and ``energy.csv`` byte-identical.

No tolerance anywhere: bit-identity is the contract (the fast paths perform the
same floating-point operations in the same order).
"""

from __future__ import annotations

import random
from pathlib import Path

import pytest

import teleop_models.tendon_joint as tj
from teleop_models.compensator import FrictionCompensator, LinearCompensatorParams
from teleop_models.friction import CoulombViscous, LuGre
from teleop_models.tendon_joint import LinearTendon, TableTendon, TendonJoint, TendonJointParams


def _bits(joint: TendonJoint) -> tuple:
    """Every output and state variable of ``joint``, exactly (hex floats)."""
    outs = tuple(float(getattr(joint, n)).hex() for n in joint.output_names)
    state = tuple(getattr(joint, a) for a in ("_q1", "_q2", "_v1", "_v2", "_z1", "_z2", "_F"))
    return outs + tuple(float(x).hex() for x in state) + (joint._reg,)


def _random_joint(rng: random.Random) -> TendonJoint:
    """Random masses, damping, stiffness, Coulomb levels (sometimes 0), surface viscosity."""
    p = TendonJointParams(m1=rng.uniform(0.02, 0.5), m2=rng.uniform(0.05, 1.0),
                          c1=rng.choice([0.0, rng.uniform(0.0, 3.0)]), c2=rng.uniform(0.0, 3.0),
                          k_t=rng.uniform(1e3, 5e4), omega_h=rng.choice([0.02, 0.05]))
    laws = [CoulombViscous(rng.choice([0.0, rng.uniform(0.0, 1.0)]),
                           c=rng.choice([0.0, rng.uniform(0.0, 1.0)])) for _ in range(2)]
    return TendonJoint(p, *laws, q0=rng.choice([0.0, rng.uniform(-0.1, 0.1)]))


def _drive(joint: TendonJoint, rng: random.Random, steps: int, fast: bool) -> list[tuple]:
    """Piecewise-constant random forces (zero, sub-friction, large, sign flips), random dt."""
    advance = joint._advance_linear_coulomb if fast else joint._advance_general
    out, f_a, f_e = [], 0.0, 0.0
    for i in range(steps):
        if i % 7 == 0 or rng.random() < 0.1:
            kind = rng.random()
            f_a = 0.0 if kind < 0.1 else rng.uniform(-0.6, 0.6) if kind < 0.4 else rng.uniform(-4, 4)
            f_e = rng.choice([0.0, -0.0, rng.uniform(-2.0, 2.0)])
        joint.set_input("f_a", f_a)
        joint.set_input("f_e", f_e)
        advance(rng.choice([5e-4, 5e-4, 1e-3, 2.5e-4, 3e-5]))
        out.append(_bits(joint))
    return out


def test_default_joint_takes_the_fast_path_and_others_do_not():
    """Selection by the laws' exact types: Stribeck, LuGre, slack or table tendon,
    or a subclass of CoulombViscous take the general path."""
    class MyCoulomb(CoulombViscous):
        pass
    assert TendonJoint()._fast
    assert TendonJoint(friction1=CoulombViscous(0.3, c=0.2))._fast
    assert not TendonJoint(friction1=CoulombViscous(0.3, f_s=0.4))._fast
    assert not TendonJoint(friction2=LuGre(1e5, 0.0, 0.01, 0.5))._fast
    assert not TendonJoint(tendon=LinearTendon(1e4, slack=True))._fast
    assert not TendonJoint(tendon=TableTendon((0.0, 1.0), (0.0, 1e4)))._fast
    assert not TendonJoint(friction1=MyCoulomb(0.3))._fast


def test_joint_fast_path_is_bit_identical_to_the_general_path(monkeypatch):
    """40 random joints x 400 steps: every output and state equal to the bit after
    every step; the inputs exercise sticking, sliding both ways, reversals and the
    warm-start misses (kink-scan fallback), each counted and required."""
    calls = {"fallback": 0}
    solve = tj._solve_linear

    def counting(*args):
        calls["fallback"] += 1
        return solve(*args)

    stuck = moving_both_ways = 0
    for seed in range(40):
        general = _drive(_random_joint(random.Random(seed)), random.Random(1000 + seed), 400, False)
        monkeypatch.setattr(tj, "_solve_linear", counting)
        fast = _drive(_random_joint(random.Random(seed)), random.Random(1000 + seed), 400, True)
        monkeypatch.setattr(tj, "_solve_linear", solve)
        for k, (a, b) in enumerate(zip(general, fast)):
            assert a == b, f"seed {seed} step {k}: general {a} != fast {b}"
        v2 = [float.fromhex(row[3]) for row in general]
        stuck += sum(v == 0.0 for v in v2)
        moving_both_ways += any(v > 0 for v in v2) and any(v < 0 for v in v2)
    print(f"fast path: {calls['fallback']} kink-scan fallbacks, {stuck} steps ending stuck, "
          f"{moving_both_ways}/40 runs reversing")
    assert calls["fallback"] > 1000 and stuck > 300 and moving_both_ways >= 30


def test_joint_fast_path_survives_state_round_trip():
    """get_state/set_state in the middle of a fast run: the continuation is bit-identical."""
    rng = random.Random(7)
    a, b = _random_joint(random.Random(3)), _random_joint(random.Random(3))
    _drive(a, rng, 50, True)
    b.set_state(a.get_state())
    rng_a, rng_b = random.Random(8), random.Random(8)
    assert _drive(a, rng_a, 100, True) == _drive(b, rng_b, 100, False)


def test_joint_one_frame_output_reader_equals_the_properties():
    """``output_reader(output_names)`` (one frame, inlined) gives every property to the bit
    along 20 random fast runs; a subset, or a joint off the fast path, uses the default."""
    for seed in range(20):
        joint = _random_joint(random.Random(seed))
        read = joint.output_reader(joint.output_names)
        rng = random.Random(500 + seed)
        for _ in range(60):
            _drive(joint, rng, 1, True)
            assert [float(v).hex() for v in read()] == \
                [float(getattr(joint, n)).hex() for n in joint.output_names]
    lugre = TendonJoint(friction2=LuGre(1e5, 0.0, 0.01, 0.5))
    lugre.set_input("f_a", 1.5)
    lugre.step(1e-3)
    assert lugre.output_reader(lugre.output_names)() == tuple(
        getattr(lugre, n) for n in lugre.output_names)
    assert TendonJoint().output_reader(("q2", "E_e"))() == (0.0, 0.0)


def test_bulk_input_writer_checks_all_values_and_names():
    """``Block.input_writer`` (unrolled for one and two inputs, a loop beyond): one call
    sets every input; a non-finite value stores nothing and names the inputs; finite
    values whose sum overflows are stored; an unknown input fails when the writer is made."""
    from teleop_models.controller import TeleopController
    joint, ctrl, comp = TendonJoint(), TeleopController(), FrictionCompensator()
    cases = [(joint, ("f_e", "f_a")), (ctrl, ("v_s", "x_m", "x_s", "v_m")), (comp, ("q",))]
    for block, names in cases:
        write = block.input_writer(names)
        good = [0.25 * (i + 1) * (-1) ** i for i in range(len(names))]
        write(good)
        assert [block.input(n) for n in names] == good
        for k in range(len(names)):
            for bad in (float("nan"), float("inf"), -float("inf")):
                values = list(good)
                values[k] = bad
                with pytest.raises(ValueError, match=rf"input {names[k]} = -?(nan|inf) is not"):
                    write(values)
                assert [block.input(n) for n in names] == good
        big = [1e308] * len(names)
        write(big)
        assert [block.input(n) for n in names] == big
    with pytest.raises(ValueError, match="3 values for the 4 inputs"):
        ctrl.input_writer(("x_m", "v_m", "x_s", "v_s"))([0.0, 0.0, 0.0])
    with pytest.raises(KeyError, match="f_a, f_e"):
        joint.input_writer(("f_a", "f_x"))


def test_compensator_memo_is_bit_identical_to_fresh_evaluation():
    """Random q (held, repeated, reversing) with reads before and after each commit and a
    state round trip: memoised f_comp, E, sliders equal a fresh evaluation to the bit."""
    rng = random.Random(5)
    comp = FrictionCompensator(LinearCompensatorParams(k_c3=3000.0, delta_c3=2e-4))
    saved = None
    for i in range(3000):
        if rng.random() < 0.7:
            comp.set_input("q", comp.input("q") + rng.uniform(-3e-4, 3e-4))
        for _ in range(rng.randint(0, 3)):
            memo = (comp.f_comp, comp.E, comp.slider_positions, comp.slide_work)
            comp._memo = None
            fresh = (comp.f_comp, comp.E, comp.slider_positions, comp.slide_work)
            assert [float(x).hex() if isinstance(x, float) else x for x in memo] == \
                   [float(x).hex() if isinstance(x, float) else x for x in fresh], f"sample {i}"
        comp.step(1e-3)
        if i == 1000:
            saved = (comp.get_state(), comp.f_comp, comp.E)
    comp.set_state(saved[0])
    assert (comp.f_comp, comp.E) == saved[1:]


@pytest.mark.fmu
def test_teleop_foam_cosimulation_is_byte_identical_with_and_without_fast_paths(
        builtin_fmus, tmp_path, monkeypatch):
    """1 s of teleop_foam (six FMUs, loaded in this process): results.csv and energy.csv
    of the fast paths == those of the general joint path and an unmemoised compensator."""
    from cosim.engine.execution import RunOptions, simulate
    from cosim.engine.structure.topology import load_topology
    monkeypatch.setenv("COSIM_FMU_DIR", str(builtin_fmus["TendonJoint"].parent))

    def run(out: Path) -> tuple[bytes, bytes]:
        result = simulate(load_topology("teleop_foam", stop=1.0), RunOptions(out_dir=out))
        assert result.ok, result.error
        return (out / "results.csv").read_bytes(), (out / "energy.csv").read_bytes()

    fast = run(tmp_path / "fast")
    preview = FrictionCompensator._preview
    used = {"joint": 0, "compensator": 0}

    def unmemoised(self):
        used["compensator"] += 1
        self._memo = None
        return preview(self)

    def general_path(*laws):
        used["joint"] += 1
        return False

    monkeypatch.setattr(tj, "_fast_path_applies", general_path)
    monkeypatch.setattr(FrictionCompensator, "_preview", unmemoised)
    general = run(tmp_path / "general")
    assert used["joint"] >= 1 and used["compensator"] > 1000   # the FMUs saw the patches
    assert len(fast[0]) > 10000
    assert fast == general
