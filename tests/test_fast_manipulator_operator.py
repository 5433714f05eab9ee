"""Issue 8: the Manipulator's and Operator's fast paths give the definitions' results to the bit.

* ``Manipulator._advance`` (specialised to a :class:`CoulombViscous` surface
  without Stribeck level) against ``Manipulator._advance_general`` (``_substep`` with
  the friction law's methods) on random parameters, forces and step sizes
  (1 to 10 sub-steps) that make the mass stick, slide both ways and reverse.
* ``Operator._advance`` (constants resolved at construction, the reference at
  the current time cached) against the committed definition of the step
  (:func:`reference` / :func:`reference_integral` evaluated afresh), both
  trajectories, random parameters, start times, inputs and changing ``dt``.
* both models' one-call ``output_reader`` against their output properties,
  and ``get_state`` / ``set_state`` in the middle of a run.

Every float is compared with ``float.hex`` (even the sign of a zero must
agree): no tolerance anywhere, bit-identity is the contract (the fast paths
perform the same floating-point operations in the same order).
"""

from __future__ import annotations

import random

from teleop_models.block import Block
from teleop_models.friction import CoulombViscous, LuGre
from teleop_models.manipulator import Manipulator, ManipulatorParams
from teleop_models.operator import Operator, OperatorParams, reference, reference_integral

DTS = (1e-3, 1e-3, 5e-4, 2.5e-3, 3e-5, 1e-2)     # s; 2.5 ms -> 3 sub-steps, 10 ms -> 10


def _hex(values) -> tuple[str, ...]:
    return tuple(float(x).hex() for x in values)


# -- Manipulator ---------------------------------------------------------------
def _manip_bits(m: Manipulator) -> tuple[str, ...]:
    """Every output (through its property) and every float of the state, exactly."""
    outs = _hex(getattr(m, name) for name in m.output_names)
    return outs + _hex(getattr(m, a) for a in ("_x", "_v", "_z", "_E", "_E_damp", "_E_fric", "_E_num"))


def _random_manipulator(rng: random.Random, general: bool = False) -> Manipulator:
    """Random mass, damping, Coulomb level (sometimes 0) and surface viscosity."""
    p = ManipulatorParams(m=rng.uniform(0.02, 0.5), c=rng.choice([0.0, rng.uniform(0.0, 2.0)]),
                          f_c=rng.choice([0.0, rng.uniform(0.0, 0.5)]))
    law = CoulombViscous(p.f_c, c=rng.choice([0.0, rng.uniform(0.0, 1.0)]))
    m = Manipulator(p, x0=rng.choice([0.0, -0.0, rng.uniform(-0.1, 0.1)]), friction=law)
    m._fast = m._fast and not general        # general: the step and reader of any other law
    return m


def _drive_manipulator(m: Manipulator, rng: random.Random, steps: int) -> list[tuple]:
    """Piecewise-constant random forces (zero, sub-friction, large, sign flips), random dt;
    after every step all outputs and the state, and the reader's tuple next to them."""
    read, out, f = m.output_reader(m.output_names), [], 0.0
    f_c = m.friction.f_static if isinstance(m.friction, CoulombViscous) else m.friction.f_c
    for i in range(steps):
        if i % 9 == 0 or rng.random() < 0.1:
            kind = rng.random()
            f = (rng.choice([0.0, -0.0]) if kind < 0.1 else rng.uniform(-f_c, f_c) if kind < 0.4
                 else rng.uniform(-3.0, 3.0) * (f_c + 0.1))
        m.step(rng.choice(DTS), f=f)
        bits = _manip_bits(m)
        assert _hex(read()) == bits[:len(m.output_names)], f"step {i}: reader != properties"
        out.append(bits)
    return out


def test_default_manipulator_takes_the_fast_path_and_others_do_not():
    """Selection by the law's exact type: Stribeck, LuGre or a subclass of
    CoulombViscous take the general path."""
    class MyCoulomb(CoulombViscous):
        pass
    assert Manipulator()._fast
    assert Manipulator(friction=CoulombViscous(0.3, c=0.2))._fast
    assert not Manipulator(friction=CoulombViscous(0.02, f_s=0.03))._fast
    assert not Manipulator(friction=LuGre(1e3, 1.0, 0.1, 0.02))._fast
    assert not Manipulator(friction=MyCoulomb(0.02))._fast


def test_manipulator_fast_path_is_bit_identical_to_the_general_path(monkeypatch):
    """40 random manipulators x 300 steps: every output and state equal to the bit after
    every step; the inputs make the mass stick, slide both ways and reverse (counted),
    and only the general run calls ``_substep``."""
    calls = {"substep": 0}
    substep = Manipulator._substep

    def counting(self, h, f):
        calls["substep"] += 1
        substep(self, h, f)
    monkeypatch.setattr(Manipulator, "_substep", counting)
    stuck = reversing = 0
    for seed in range(40):
        general = _drive_manipulator(_random_manipulator(random.Random(seed), general=True),
                                     random.Random(1000 + seed), 300)
        assert calls["substep"] >= 300
        calls["substep"] = 0
        fast = _drive_manipulator(_random_manipulator(random.Random(seed)),
                                  random.Random(1000 + seed), 300)
        assert calls["substep"] == 0
        for k, (a, b) in enumerate(zip(general, fast)):
            assert a == b, f"seed {seed} step {k}: general {a} != fast {b}"
        v = [float.fromhex(row[1]) for row in general]
        stuck += sum(x == 0.0 for x in v)
        reversing += any(x > 0 for x in v) and any(x < 0 for x in v)
    print(f"manipulator: {stuck} steps ending stuck, {reversing}/40 runs moving both ways")
    assert stuck > 1000 and reversing >= 30


def test_manipulator_state_round_trip_mid_run_is_bit_identical():
    """get_state after 60 fast steps, set_state into a fresh model: the continuation
    (fast, and the general path from the restored state) equals the original's to the bit."""
    a = _random_manipulator(random.Random(3))
    _drive_manipulator(a, random.Random(4), 60)
    saved = a.get_state()
    b, c = _random_manipulator(random.Random(3)), _random_manipulator(random.Random(3), general=True)
    read = b.output_reader(b.output_names)            # made before, as the FMU wrapper does
    b.set_state(saved)
    c.set_state(saved)
    assert _hex(read()) == _manip_bits(a)[:len(a.output_names)]
    runs = [_drive_manipulator(m, random.Random(5), 150) for m in (a, b, c)]
    assert runs[0] == runs[1] == runs[2]


def test_manipulator_reader_equals_properties_for_general_laws():
    """LuGre (bristle energy in E_stored, several sub-steps) and Stribeck surfaces:
    the one-call reader equals the properties after every step; a subset of names
    gets the base reader, also equal."""
    for law in (LuGre(2e3, 1.0, 0.1, 0.02, f_s=0.03), CoulombViscous(0.02, c=0.1, f_s=0.03)):
        m = Manipulator(friction=law)
        rows = _drive_manipulator(m, random.Random(11), 200)
        assert any(float.fromhex(r[2]) != 0.0 for r in rows[1:])            # it moved
        sub = m.output_reader(("E_stored", "x"))
        assert _hex(sub()) == _hex((m.E_stored, m.x))
    lugre = Manipulator(friction=LuGre(2e3, 1.0, 0.1, 0.02))
    lugre.step(1e-3, f=0.5)
    assert lugre.E_stored != lugre.E_kin and lugre.substeps(1e-3) > 1


# -- Operator ------------------------------------------------------------------
class _DefinitionOperator(Operator):
    """The step as committed before issue 8: reference() and reference_integral()
    evaluated afresh at t0 and t1 = t0 + dt (the definition the fast step must match);
    outputs read through the properties only."""

    output_reader = Block.output_reader

    def _advance(self, dt: float) -> None:
        p, x, v, t0 = self.params, self._u["x"], self._u["v"], self.time
        t1 = t0 + dt
        spring = p.k_h * (reference_integral(p, t0, t1) - x * dt)
        damper = p.b_h * (reference(p, t1)[0] - reference(p, t0)[0] - v * dt)
        self._E += v * (spring + damper)
        if dt != self._h:
            self._t_base, self._n, self._h = self.time, 0, dt
        self._n += 1


def _random_operator(rng: random.Random, trajectory: str, cls=Operator) -> Operator:
    p = OperatorParams(k_h=rng.uniform(0.0, 5000.0), b_h=rng.choice([0.0, rng.uniform(0.0, 50.0)]),
                       trajectory=trajectory, depth=rng.uniform(0.0, 0.05),
                       period=rng.uniform(0.3, 5.0), offset=rng.choice([0.0, rng.uniform(-0.01, 0.01)]),
                       amplitude=rng.uniform(0.0, 0.01))
    return cls(p, t0=rng.choice([0.0, 0.0, rng.uniform(-1.0, 2.0)]))


def _drive_operator(o: Operator, rng: random.Random, steps: int) -> list[tuple]:
    """Random held inputs (changed now and then), dt mostly constant with changes
    (which restart the clock's base). After every step: all outputs through the
    properties, E and time; the reader must equal the properties after a new input
    (f_u is feed-through) and after the step."""
    read, dt, out = o.output_reader(o.output_names), 1e-3, []
    for i in range(steps):
        if rng.random() < 0.3:
            o.set_input("x", rng.uniform(-0.05, 0.05))
            o.set_input("v", rng.choice([0.0, rng.uniform(-0.2, 0.2)]))
            assert _hex(read()) == _hex(getattr(o, n) for n in o.output_names), f"step {i}: new input"
        if rng.random() < 0.02:
            dt = rng.choice(DTS)
        o.step(dt)
        out.append(_hex([getattr(o, name) for name in o.output_names] + [o.time]))
        assert _hex(read()) == out[-1][:4], f"step {i}: reader != properties"
    return out


def test_operator_step_is_bit_identical_to_the_definition():
    """2 trajectories x 25 random operators (random start time, some negative) x 400
    steps: f_u, x_ref, v_ref, E and time equal to the bit after every step."""
    resets = 0
    for trajectory in ("probe", "sine"):
        for seed in range(25):
            plain = _drive_operator(_random_operator(random.Random(seed), trajectory, _DefinitionOperator),
                                    random.Random(seed + 50), 400)
            o = _random_operator(random.Random(seed), trajectory)
            fast = _drive_operator(o, random.Random(seed + 50), 400)
            for k, (a, b) in enumerate(zip(plain, fast)):
                assert a == b, f"{trajectory} seed {seed} step {k}: definition {a} != fast {b}"
            resets += o._n < 400
    assert resets >= 10          # dt changed (clock base restarted) in at least 10 runs


def test_operator_state_round_trip_mid_run_is_bit_identical():
    """get_state after 150 steps into a fresh operator (its cached reference is at t0):
    the continuation equals the original's and the definition's to the bit."""
    for trajectory in ("probe", "sine"):
        a = _random_operator(random.Random(9), trajectory)
        ref = _random_operator(random.Random(9), trajectory, _DefinitionOperator)
        _drive_operator(a, random.Random(10), 150)
        _drive_operator(ref, random.Random(10), 150)
        b = _random_operator(random.Random(9), trajectory)
        read = b.output_reader(b.output_names)        # made before, as the FMU wrapper does
        b.set_state(a.get_state())
        assert _hex(read()) == _hex(getattr(b, n) for n in b.output_names)
        runs = [_drive_operator(m, random.Random(12), 200) for m in (a, b, ref)]
        assert runs[0] == runs[1] == runs[2]
