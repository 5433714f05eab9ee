"""Each model's one step: its plain-float cases give the bits of its general branch.

A model has one implementation of its step. Where a law's parameters allow,
the step evaluates it with plain floats fixed at construction or once per
step (a :class:`CoulombViscous` law without Stribeck level, whose step law is
constant; a :class:`LinearTendon`'s energy ``k s^2/2``; a
:class:`LinearSpring`'s ``k x`` and ``k x^2/2``); any other law is called
through its methods, per sub-step. A law of a *subclass* (same parameters,
nothing overridden) takes the general branch, so the pairs below run the two
branches of the same step on the same physics; their outputs must agree to
the bit after every step (``float.hex``, even the sign of a zero). A subclass
that does override a method is honoured.

* joint (eq. 6) and master: random parameters and forces that make the
  surfaces stick, slide both ways, reverse and change regime (the joint's
  kink scan), counted and required;
* compensator (eq. 10, 26): random 0- to 4-element linear compensators with
  reads between the samples, held and repeated inputs, reversals and jumps;
* environment, controller (eq. 2) and operator: the outputs and energy
  accounts against the formulas of their module docstrings written out here.
"""

from __future__ import annotations

import math
import random

import pytest

from teleop_models.block import Block
from teleop_models.compensator import (CompensatorElement, FrictionCompensator,
                                       FrictionCompensatorParams, LinearCompensatorParams,
                                       LinearSpring, TableSpring)
from teleop_models.controller import ControllerParams, TeleopController
from teleop_models.environment import Environment, EnvironmentParams
from teleop_models.friction import CoulombViscous
from teleop_models.manipulator import Manipulator, ManipulatorParams
from teleop_models.operator import Operator, OperatorParams, reference, reference_integral
from teleop_models.tendon_joint import LinearTendon, TendonJoint, TendonJointParams

DTS = (1e-3, 1e-3, 5e-4, 2.5e-4, 3e-5)


def _hex(values) -> list[str]:
    return [float(v).hex() for v in values]


def _outputs(model: Block) -> list[str]:
    return _hex(model.output_reader(model.output_names)())


def _sign(v: float) -> int:
    return (v > 0.0) - (v < 0.0)


class _Coulomb(CoulombViscous):
    """CoulombViscous under another type: its step law is taken per sub-step."""


class _Tendon(LinearTendon):
    """LinearTendon under another type: its energy() and force() are called."""


class _Spring(LinearSpring):
    """LinearSpring under another type: its force() and energy() are called."""


class _DoubledCoulomb(CoulombViscous):
    """Twice the Coulomb level in the step law (an override the steps must honour)."""

    def step_law(self, z, v_prev, h):
        f0, c, r = super().step_law(z, v_prev, h)
        return f0, c, 2.0 * r


# -- tendon joint --------------------------------------------------------------
def _random_joint(rng: random.Random, general: tuple[bool, bool, bool]) -> TendonJoint:
    """Random masses, damping, stiffness, Coulomb levels (sometimes 0) and surface
    viscosity; ``general`` picks the subclass for surface 1, surface 2, the tendon."""
    p = TendonJointParams(m1=rng.uniform(0.02, 0.5), m2=rng.uniform(0.05, 1.0),
                          c1=rng.choice([0.0, rng.uniform(0.0, 3.0)]), c2=rng.uniform(0.0, 3.0),
                          k_t=rng.uniform(1e3, 5e4), omega_h=rng.choice([0.02, 0.05]))
    laws = [(_Coulomb if g else CoulombViscous)(rng.choice([0.0, rng.uniform(0.0, 1.0)]),
                                                c=rng.choice([0.0, rng.uniform(0.0, 1.0)]))
            for g in general[:2]]
    tendon = (_Tendon if general[2] else LinearTendon)(p.k_t)
    return TendonJoint(p, *laws, tendon=tendon, q0=rng.choice([0.0, rng.uniform(-0.1, 0.1)]))


def _drive_joint(joint: TendonJoint, rng: random.Random, steps: int) -> list[list[str]]:
    """Piecewise-constant random forces (zero, below friction, large, sign flips), random dt."""
    out, f_a, f_e = [], 0.0, 0.0
    for i in range(steps):
        if i % 7 == 0 or rng.random() < 0.1:
            kind = rng.random()
            f_a = 0.0 if kind < 0.1 else rng.uniform(-0.6, 0.6) if kind < 0.4 else rng.uniform(-4, 4)
            f_e = rng.choice([0.0, -0.0, rng.uniform(-2.0, 2.0)])
        joint.step(rng.choice(DTS), f_a=f_a, f_e=f_e)
        out.append(_outputs(joint))
    return out


def test_joint_plain_floats_give_the_general_branch_bits():
    """40 random joints x 300 steps, each against a twin whose laws take the general
    branch (both surfaces, one of them, the tendon, or all three): every output equal to
    the bit after every step. The runs stick, reverse and change regime (counted)."""
    stuck = reversing = changes = 0
    for seed in range(40):
        general = [(True, True, True), (True, False, False), (False, True, False),
                   (False, False, True)][seed % 4]
        plain = _drive_joint(_random_joint(random.Random(seed), (False, False, False)),
                             random.Random(1000 + seed), 300)
        twin = _drive_joint(_random_joint(random.Random(seed), general), random.Random(1000 + seed), 300)
        for k, (a, b) in enumerate(zip(plain, twin)):
            assert a == b, f"seed {seed} step {k}: {a} != {b}"
        signs = [(_sign(float.fromhex(r[1])), _sign(float.fromhex(r[3]))) for r in plain]
        stuck += sum(s[1] == 0 for s in signs)
        reversing += {-1, 1} <= {s[1] for s in signs}
        changes += sum(a != b for a, b in zip(signs, signs[1:]))
    assert stuck > 300 and reversing >= 30 and changes > 1000


def test_joint_honours_an_overridden_step_law():
    """A CoulombViscous subclass whose step law doubles the level moves the joint exactly
    as CoulombViscous with twice the level (its step law is taken, not assumed)."""
    runs = [_drive_joint(TendonJoint(friction1=law, friction2=CoulombViscous(0.2)),
                         random.Random(3), 200)
            for law in (_DoubledCoulomb(0.3, c=0.1), CoulombViscous(0.6, c=0.1))]
    assert runs[0] == runs[1]
    assert runs[0] != _drive_joint(TendonJoint(friction1=CoulombViscous(0.3, c=0.1),
                                               friction2=CoulombViscous(0.2)), random.Random(3), 200)


# -- master --------------------------------------------------------------------
def _random_manipulator(rng: random.Random, general: bool) -> Manipulator:
    p = ManipulatorParams(m=rng.uniform(0.02, 0.5), c=rng.choice([0.0, rng.uniform(0.0, 2.0)]),
                          f_c=rng.choice([0.0, rng.uniform(0.0, 0.5)]))
    law = (_Coulomb if general else CoulombViscous)(p.f_c, c=rng.choice([0.0, rng.uniform(0.0, 1.0)]))
    return Manipulator(p, x0=rng.choice([0.0, -0.0, rng.uniform(-0.1, 0.1)]), friction=law)


def _drive_manipulator(m: Manipulator, rng: random.Random, steps: int, f_c: float | None = None
                       ) -> list[list[str]]:
    """Piecewise-constant random forces around the Coulomb level ``f_c`` (N; default the
    law's), random dt of 1 to 10 sub-steps; the outputs after every step."""
    out, f, f_c = [], 0.0, m.friction.f_c if f_c is None else f_c
    for i in range(steps):
        if i % 9 == 0 or rng.random() < 0.1:
            kind = rng.random()
            f = (rng.choice([0.0, -0.0]) if kind < 0.1 else rng.uniform(-f_c, f_c) if kind < 0.4
                 else rng.uniform(-3.0, 3.0) * (f_c + 0.1))
        m.step(rng.choice(DTS + (2.5e-3, 1e-2)), f=f)      # 2.5 and 10 ms: several sub-steps
        out.append(_outputs(m))
    return out


def test_manipulator_plain_floats_give_the_general_branch_bits():
    """40 random masters x 300 steps against a twin with the general branch: every output
    equal to the bit after every step; the mass sticks, slides both ways and reverses."""
    stuck = reversing = 0
    for seed in range(40):
        plain = _drive_manipulator(_random_manipulator(random.Random(seed), False),
                                   random.Random(1000 + seed), 300)
        twin = _drive_manipulator(_random_manipulator(random.Random(seed), True),
                                  random.Random(1000 + seed), 300)
        for k, (a, b) in enumerate(zip(plain, twin)):
            assert a == b, f"seed {seed} step {k}: {a} != {b}"
        v = [float.fromhex(row[1]) for row in plain]
        stuck += sum(x == 0.0 for x in v)
        reversing += any(x > 0 for x in v) and any(x < 0 for x in v)
    assert stuck > 600 and reversing >= 30


def test_manipulator_honours_an_overridden_step_law():
    runs = [_drive_manipulator(Manipulator(friction=law), random.Random(4), 300, f_c=0.04)
            for law in (_DoubledCoulomb(0.02, c=0.1), CoulombViscous(0.04, c=0.1))]
    assert runs[0] == runs[1]


# -- compensator ---------------------------------------------------------------
def _linear_params(rng: random.Random, n: int, spring=LinearSpring) -> FrictionCompensatorParams:
    """``n`` active linear elements (k 10..5e4 N/m, Delta 10 um..2 mm) of type ``spring``."""
    els = tuple(CompensatorElement(spring(rng.choice([1e4, 1e3, rng.uniform(10.0, 5e4)])),
                                   rng.choice([1e-4, 8e-4, rng.uniform(1e-5, 2e-3)]), str(i))
                for i in range(n))
    return FrictionCompensatorParams(els, initial_extension=rng.choice([-1.0, 0.0, 1.0, rng.uniform(-1, 1)]),
                                     q0=rng.choice([0.0, rng.uniform(-0.05, 0.05)]))


def _next_q(rng: random.Random, q: float, scale: float) -> float:
    """Hold (same object), an equal new object, a zero of either sign, a small move,
    a reversal past the breakaway distance, or a jump."""
    r = rng.random()
    if r < 0.15:
        return q
    if r < 0.25:
        return float.fromhex(q.hex())
    if r < 0.30:
        return rng.choice([0.0, -0.0])
    if r < 0.70:
        return q + rng.uniform(-0.3, 0.3) * scale
    if r < 0.95:
        return q + rng.choice([-1.0, 1.0]) * rng.uniform(0.5, 3.0) * scale
    return rng.uniform(-20.0, 20.0) * scale


def _observed(c: FrictionCompensator) -> list[str]:
    return _hex([c.f_comp, c.E, c.slide_work, c.spring_energy, *c.slider_positions, *c.extensions])


def _drive_compensators(models: list[FrictionCompensator], rng: random.Random, steps: int,
                        scale: float) -> tuple[int, int]:
    """One input sequence into ``models`` (same physics), 0-3 reads between samples, the
    reader, properties and committed sliders compared after every read and step.
    Returns how many steps dragged some slider up and down."""
    readers = [m.output_reader(m.output_names) for m in models]
    q, up, down = models[0].input("q"), 0, 0
    for i in range(steps):
        before = models[0].slider_positions        # the committed sliders (at the committed q)
        q = _next_q(rng, q, scale)
        if rng.random() < 0.9:
            for m in models:
                m.set_input("q", q) if rng.random() < 0.5 else m.input_writer(("q",))([q])
        for _ in range(rng.randint(0, 3)):
            want = _observed(models[0])
            for m, read in zip(models, readers):
                assert _hex(read()) == want[:2] and _observed(m) == want, f"read before step {i}"
        for m in models:
            m.stepper()(1e-3) if rng.random() < 0.7 else m.step(1e-3)
        after = models[0].slider_positions
        up += any(b > a for a, b in zip(before, after))
        down += any(b < a for a, b in zip(before, after))
        want = _observed(models[0])
        for m, read in zip(models, readers):
            assert _hex(read()) == want[:2] and _observed(m) == want, f"after step {i}"
    return up, down


@pytest.mark.parametrize("n_elements", [0, 1, 2, 3, 4])
def test_linear_springs_give_the_general_branch_bits(n_elements):
    """10 random linear compensators x 400 samples per element count (eq. 28's two
    elements among them): LinearSpring elements against the same elements of a subclass
    (called), the outputs, sliders, extensions, slide work and spring energy equal to the bit."""
    up = down = 0
    for seed in range(10):
        rng = random.Random(100 * n_elements + seed)
        plain = FrictionCompensator(_linear_params(random.Random(seed), n_elements))
        twin = FrictionCompensator(_linear_params(random.Random(seed), n_elements, _Spring))
        scale = max([el.delta for el in plain.elements] or [1e-3])
        u, d = _drive_compensators([plain, twin], rng, 400, scale)
        up, down = up + u, down + d
    assert n_elements == 0 or min(up, down) > 400
    eq28 = FrictionCompensator()
    same = FrictionCompensator(FrictionCompensatorParams(
        tuple(CompensatorElement(_Spring(el.spring.k), el.delta) for el in eq28.elements)))
    assert min(_drive_compensators([eq28, same], random.Random(28), 400, 8e-4)) > 50


def test_exactly_linear_table_springs_equal_linear_springs():
    """TableSpring((0, 1 m), (0, k)) is k x to the bit (slope k/1, U = (k/2) h h): three
    such elements give the three-element linear compensator, read for read."""
    ks, deltas = (1e4, 1e3, 2500.0), (1e-4, 8e-4, 3e-4)
    table = FrictionCompensator(FrictionCompensatorParams(
        tuple(CompensatorElement(TableSpring((0.0, 1.0), (0.0, k)), d) for k, d in zip(ks, deltas))))
    linear = FrictionCompensator(LinearCompensatorParams(ks[0], deltas[0], ks[1], deltas[1], ks[2], deltas[2]))
    assert min(_drive_compensators([table, linear], random.Random(3), 1500, 8e-4)) > 150


def test_compensator_honours_an_overridden_spring_law():
    """A LinearSpring subclass with twice the force and energy acts as LinearSpring(2 k)."""
    class Doubled(LinearSpring):
        def force(self, x):
            return (2.0 * self.k) * x

        def energy(self, x):
            return 0.5 * (2.0 * self.k) * x * x
    a = FrictionCompensator(FrictionCompensatorParams((CompensatorElement(Doubled(5e3), 1e-4),)))
    b = FrictionCompensator(FrictionCompensatorParams((CompensatorElement(LinearSpring(1e4), 1e-4),)))
    assert min(_drive_compensators([a, b], random.Random(9), 300, 1e-4)) > 20


def test_signed_zero_corner_of_a_relaxed_element():
    """A relaxed element (q0 = 0, s = 0: slider at +0) probed at q = -0.0 has extension
    -0.0 and force -0.0; the sum from 0.0 gives f_comp = +0.0, on both branches."""
    for spring in (LinearSpring, _Spring):
        el = CompensatorElement(spring(1e4), 1e-4)
        comp = FrictionCompensator(FrictionCompensatorParams((el, el), initial_extension=0.0))
        comp.set_input("q", 1e-5)        # inside the band: the sliders stay at +0
        comp.step(1e-3)
        comp.set_input("q", -0.0)
        assert _hex(comp.extensions) == [(-0.0).hex()] * 2
        assert _outputs(comp) == [0.0.hex()] * 2
        comp.step(1e-3)
        assert _outputs(comp) == [0.0.hex()] * 2


# -- environment and controller --------------------------------------------------
def _reference_environment(p: EnvironmentParams, x: float, v: float) -> tuple[float, float, float, float]:
    """``(f_e, f_el, potential, d)`` from the module docstring's laws, in the operation
    order of the model."""
    d = x - p.x_wall
    if d <= 0.0 or p.model == "free":
        return 0.0, 0.0, 0.0, d
    if p.model == "kelvin_voigt":
        elastic, damping, potential = p.k * d, p.b * v, 0.5 * p.k * d * d
    else:
        elastic, damping = p.k * d ** p.n, p.b * d ** p.n * v
        potential = p.k * d ** (p.n + 1.0) / (p.n + 1.0)
    return max(0.0, elastic + damping), elastic, potential, d


def _drive_block(models: list[Block], gen, reference, rng: random.Random, steps: int) -> None:
    """Same inputs into ``models``; after every read and step the reader, the properties
    and ``reference`` agree; a state saved at a third of the run is restored at half."""
    readers = [m.output_reader(m.output_names) for m in models]
    saved = None
    for i in range(steps):
        if rng.random() < 0.85:
            values = gen(rng)
            for m in models:
                m.input_writer(m.input_names)(values)
        for _ in range(rng.randint(1, 3)):
            want = _hex(reference.outputs(models[0]))
            for m, read in zip(models, readers):
                assert _hex(read()) == _hex(getattr(m, n) for n in m.output_names) == want, f"step {i}"
        dt = rng.choice(DTS)
        reference.advance(models[0], dt)
        for m in models:
            m.stepper()(dt) if rng.random() < 0.5 else m.step(dt)
        if i == steps // 3:
            saved = (models[0].get_state(), reference.snapshot())
        if i == steps // 2:
            for m in models:
                m.set_state(saved[0])
            reference.restore(saved[1])


class _EnvironmentReference:
    def __init__(self, p: EnvironmentParams) -> None:
        self.p, self.E_diss = p, 0.0

    def outputs(self, env: Environment) -> tuple[float, float, float]:
        f_e, _, potential, d = _reference_environment(self.p, env.input("x"), env.input("v"))
        return f_e, potential + self.E_diss, d

    def advance(self, env: Environment, dt: float) -> None:
        v = env.input("v")
        f_e, elastic, _, _ = _reference_environment(self.p, env.input("x"), v)
        self.E_diss += (f_e - elastic) * v * dt

    def snapshot(self) -> float:
        return self.E_diss

    def restore(self, E_diss: float) -> None:
        self.E_diss = E_diss


@pytest.mark.parametrize("model", ["free", "kelvin_voigt", "hunt_crossley"])
def test_environment_follows_its_laws_to_the_bit(model):
    """8 random environments x 300 steps per model: in and out of contact, both ways, at
    rest (v = +-0), with f_e clipped at 0 when pulling out fast."""
    clipped = contact = 0
    for seed in range(8):
        rng = random.Random(seed)
        p = EnvironmentParams(model=model, x_wall=rng.choice([0.01, rng.uniform(-0.02, 0.02)]),
                              k=rng.choice([1000.0, rng.uniform(0.0, 5e4)]),
                              b=rng.choice([50.0, 0.0, rng.uniform(0.0, 500.0)]),
                              n=rng.choice([1.5, 1.0, rng.uniform(0.5, 3.0)]))

        def gen(r, p=p):
            return [p.x_wall + r.uniform(-0.01, 0.03),
                    r.choice([0.0, -0.0, r.uniform(-0.5, 0.5), r.uniform(-50.0, 5.0)])]
        _drive_block([Environment(p), Environment(p)], gen, _EnvironmentReference(p), rng, 300)
        for _ in range(200):
            f_e, elastic, _, d = _reference_environment(p, *gen(rng))
            contact += d > 0.0
            clipped += d > 0.0 and model != "free" and f_e == 0.0 and elastic > 0.0
    assert contact > 600 and (model == "free" or clipped > 20)


class _ControllerReference:
    """eq. 2 and the port energies written out with ``p.K``, ``p.B``."""

    def __init__(self, p: ControllerParams) -> None:
        self.p, self.E = p, [0.0, 0.0]

    def _f_m(self, c: TeleopController) -> float:
        return (-self.p.K * (c.input("x_m") - c.input("x_s"))
                - self.p.B * (c.input("v_m") - c.input("v_s")))

    def outputs(self, c: TeleopController) -> tuple[float, ...]:
        f_m, e = self._f_m(c), c.input("x_m") - c.input("x_s")
        return f_m, -f_m, self.E[0], self.E[1], 0.5 * self.p.K * e * e

    def advance(self, c: TeleopController, dt: float) -> None:
        f_m = self._f_m(c)
        self.E[0] += f_m * c.input("v_m") * dt
        self.E[1] -= f_m * c.input("v_s") * dt

    def snapshot(self) -> list[float]:
        return list(self.E)

    def restore(self, E: list[float]) -> None:
        self.E = list(E)


def test_controller_follows_eq2_to_the_bit():
    """8 random gain pairs (eq. 27's K = 1e4 N/m, B = 0 included) x 300 steps."""
    for seed in range(8):
        rng = random.Random(50 + seed)
        p = ControllerParams(K=rng.choice([1e4, rng.uniform(0.0, 5e4)]),
                             B=rng.choice([0.0, rng.uniform(0.0, 100.0)]))

        def gen(r):
            x_m = r.uniform(-0.03, 0.03)
            return [x_m, r.uniform(-0.2, 0.2), r.choice([x_m, x_m + r.uniform(-1e-3, 1e-3)]),
                    r.choice([0.0, -0.0, r.uniform(-0.2, 0.2)])]
        _drive_block([TeleopController(p), TeleopController(p)], gen, _ControllerReference(p), rng, 300)


# -- operator ------------------------------------------------------------------
def _x_ref(p: OperatorParams, t: float) -> tuple[float, float]:
    """The module docstring's trajectories: reference position (m) and velocity (m/s)."""
    w = 2.0 * math.pi / p.period
    if p.trajectory == "probe":
        half = 0.5 * p.depth
        return p.offset + half * (1.0 - math.cos(w * t)), half * w * math.sin(w * t)
    return p.offset + p.amplitude * math.sin(w * t), p.amplitude * w * math.cos(w * t)


def _x_ref_integral(p: OperatorParams, t0: float, t1: float) -> float:
    """``int x_ref dt`` over [t0, t1] (m s), exact."""
    w = 2.0 * math.pi / p.period
    if p.trajectory == "probe":
        half = 0.5 * p.depth
        return (p.offset + half) * (t1 - t0) - half / w * (math.sin(w * t1) - math.sin(w * t0))
    return p.offset * (t1 - t0) - p.amplitude / w * (math.cos(w * t1) - math.cos(w * t0))


def _random_operator(rng: random.Random, trajectory: str) -> Operator:
    p = OperatorParams(k_h=rng.uniform(0.0, 5000.0), b_h=rng.choice([0.0, rng.uniform(0.0, 50.0)]),
                       trajectory=trajectory, depth=rng.uniform(0.0, 0.05),
                       period=rng.uniform(0.3, 5.0), offset=rng.choice([0.0, rng.uniform(-0.01, 0.01)]),
                       amplitude=rng.uniform(0.0, 0.01))
    return Operator(p, t0=rng.choice([0.0, 0.0, rng.uniform(-1.0, 2.0)]))


@pytest.mark.parametrize("trajectory", ["probe", "sine"])
def test_operator_follows_its_definition_to_the_bit(trajectory):
    """20 random operators x 300 steps, dt mostly constant with changes: the clock
    ``t = t_base + n h`` (a new dt restarts the count from the current time), the outputs
    ``f_u = k_h (x_ref - x) + b_h (v_ref - v)`` at that time, and
    ``E += v [k_h (int x_ref dt - x dt) + b_h (x_ref(t1) - x_ref(t0) - v dt)]``, all to
    the bit; :func:`reference` and :func:`reference_integral` are the same formulas."""
    restarts = 0
    for seed in range(20):
        rng = random.Random(seed)
        o = _random_operator(rng, trajectory)
        p, read = o.params, o.output_reader(o.output_names)
        t_base, n, h, E, dt = o.time, 0, 0.0, 0.0, 1e-3
        for i in range(300):
            if rng.random() < 0.3:
                o.input_writer(("x", "v"))([rng.uniform(-0.05, 0.05), rng.choice([0.0, rng.uniform(-0.2, 0.2)])])
            if rng.random() < 0.03:
                dt = rng.choice(DTS + (1e-2,))
            x, v, t0 = o.input("x"), o.input("v"), o.time
            o.step(dt)
            E += v * (p.k_h * (_x_ref_integral(p, t0, t0 + dt) - x * dt)
                      + p.b_h * (_x_ref(p, t0 + dt)[0] - _x_ref(p, t0)[0] - v * dt))
            if dt != h:
                t_base, n, h = t0, 0, dt
                restarts += i > 0
            n += 1
            t = t_base + n * h
            x_ref, v_ref = _x_ref(p, t)
            want = _hex([p.k_h * (x_ref - x) + p.b_h * (v_ref - v), x_ref, v_ref, E])
            assert _hex([o.time]) == _hex([t]) and _hex(read()) == want, f"seed {seed} step {i}"
            assert _hex(reference(p, t)) == _hex([x_ref, v_ref])
            assert _hex([reference_integral(p, t0, t)]) == _hex([_x_ref_integral(p, t0, t)])
    assert restarts >= 5
