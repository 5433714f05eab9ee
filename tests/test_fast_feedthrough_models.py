"""Issue 8: the one-frame fast paths of the feed-through models equal their general paths to the bit.

* ``FrictionCompensator`` (eq. 10, 26): the linear-spring fast path
  (``_evaluate_linear``, ``_advance_linear`` and the one-frame reader) against
  the general path (``_preview``, ``_advance_general``, the properties) of a
  twin built with the fast path disabled, on random 1- to 4-element linear
  compensators (eq. 28 included); a compensator of table springs that are
  exactly linear (general path) against the same linear one (fast path); a
  genuinely non-linear table-spring compensator keeps the general path.
* ``Environment`` (free, Kelvin-Voigt, Hunt-Crossley) and ``TeleopController``
  (eq. 2): the one-frame reader against the properties, ``Block``'s default
  reader and the formulas of the module docstrings written out here with the
  parameters' fields, in the operation order of the committed code.

The input sequences (seeded ``random``) hold inputs, re-set the same float
object or an equal one, reverse, jump, read 0-3 times between sets, vary
``dt`` and save/restore the state mid-run (into the same and a fresh model).
Every comparison is of ``float.hex`` strings: no tolerance, even the sign of
a zero must agree (the fast paths perform the same operations in the same
order).
"""

from __future__ import annotations

import random
import sys

import pytest

import teleop_models.compensator as cm
from teleop_models.block import Block
from teleop_models.compensator import (
    CompensatorElement, FrictionCompensator, FrictionCompensatorParams, LinearCompensatorParams,
    TableSpring)
from teleop_models.controller import ControllerParams, TeleopController
from teleop_models.environment import Environment, EnvironmentParams

DTS = (1e-3, 1e-3, 5e-4, 2e-3, 3e-5)


def _hex(values) -> list[str]:
    return [float(v).hex() for v in values]


def _props(model: Block) -> list[str]:
    """Every output read as a property (the readable definition)."""
    return _hex(getattr(model, name) for name in model.output_names)


# ----------------------------------------------------------------------------
# FrictionCompensator
# ----------------------------------------------------------------------------
def _comp_state(comp: FrictionCompensator) -> list[str]:
    return _hex([comp._q, comp._W, comp._U0, *comp._p, *comp._e])


def _general_twin(params, monkeypatch) -> FrictionCompensator:
    """The same compensator with the fast path disabled at construction."""
    with monkeypatch.context() as m:
        m.setattr(cm, "_fast_path_applies", lambda comp: False)
        twin = FrictionCompensator(params)
    assert not twin._linear and twin.stepper() == twin._advance_general
    return twin


def _random_linear_params(rng: random.Random, n: int) -> LinearCompensatorParams:
    """``n`` active linear elements (k 10..5e4 N/m, Delta 10 um..2 mm), random start."""
    kw = {}
    for i in range(1, n + 1):
        kw[f"k_c{i}"] = rng.choice([1e4, 1e3, rng.uniform(10.0, 5e4)])
        kw[f"delta_c{i}"] = rng.choice([1e-4, 8e-4, rng.uniform(1e-5, 2e-3)])
    for i in range(n + 1, 5):
        kw[f"k_c{i}"] = 0.0
    return LinearCompensatorParams(**kw, initial_extension=rng.choice([-1.0, 0.0, 1.0, rng.uniform(-1, 1)]),
                                   q0=rng.choice([0.0, rng.uniform(-0.05, 0.05)]))


def _next_q(rng: random.Random, q: float, scale: float) -> float:
    """Hold (same object), an equal new object, a zero of either sign, a small move,
    a reversal past the breakaway distance, or a jump."""
    r = rng.random()
    if r < 0.15:
        return q
    if r < 0.25:
        return float.fromhex(q.hex())                       # equal value, new object
    if r < 0.30:
        return rng.choice([0.0, -0.0])
    if r < 0.70:
        return q + rng.uniform(-0.3, 0.3) * scale
    if r < 0.95:
        return q + rng.choice([-1.0, 1.0]) * rng.uniform(0.5, 3.0) * scale
    return rng.uniform(-20.0, 20.0) * scale


def _drive_compensators(models: list[FrictionCompensator], rng: random.Random, steps: int,
                        scale: float, poke_memo: bool) -> tuple[int, int]:
    """Drive ``models`` (same parameters) with one input sequence, comparing after every
    read and step. ``models[0]`` is the reference whose outputs are read as properties
    with the memo dropped (a fresh general evaluation). Returns how many steps dragged
    some slider of ``models[0]`` up and down."""
    readers = [m.output_reader(m.output_names) for m in models]
    steppers = [m.stepper() for m in models]
    q, up, down = models[0].input("q"), 0, 0
    for i in range(steps):
        q = _next_q(rng, q, scale)
        if rng.random() < 0.9:
            for m in models:
                if rng.random() < 0.5:
                    m.set_input("q", q)
                else:
                    m.input_writer(("q",))([q])
        for _ in range(rng.randint(0, 3)):
            if poke_memo and rng.random() < 0.3:    # a partial memo (no f_comp/E) from _preview
                assert _hex(models[1].slider_positions) == _hex(models[0].slider_positions)
            models[0]._memo = None
            want = _props(models[0])
            for m, read in zip(models, readers):
                assert _hex(read()) == want == _props(m), f"read before step {i}"
        before = models[0]._p
        dt = rng.choice(DTS)
        for m, stepper in zip(models, steppers):
            if rng.random() < 0.7:
                stepper(dt)
            else:
                m.step(dt)
        up += any(b > a for a, b in zip(before, models[0]._p))
        down += any(b < a for a, b in zip(before, models[0]._p))
        models[0]._memo = None
        want, state = _props(models[0]), _comp_state(models[0])
        for m, read in zip(models, readers):
            assert _hex(read()) == want == _props(m) and _comp_state(m) == state, f"after step {i}"
    return up, down


def test_compensator_takes_the_fast_path_only_for_linear_springs():
    """Selection at construction: linear springs (eq. 28, up to four elements, off ones
    dropped) are fast; a table or callable spring, a LinearSpring subclass or a replaced
    ``_preview`` take the general path."""
    class MySpring(cm.LinearSpring):
        pass

    class MyComp(FrictionCompensator):
        def _preview(self):
            return super()._preview()

    def params(*springs):
        return FrictionCompensatorParams(tuple(CompensatorElement(s, 2e-4) for s in springs))
    eq28 = FrictionCompensator()
    assert eq28._linear and len(eq28.elements) == 2 and eq28.stepper() == eq28._advance_linear
    four = FrictionCompensator(LinearCompensatorParams(k_c3=3000.0, delta_c3=2e-4, k_c4=50.0, delta_c4=1e-3))
    assert four._linear == (sys.version_info < (3, 12))
    assert FrictionCompensator(LinearCompensatorParams(k_c1=0.0, k_c2=0.0))._linear
    assert not FrictionCompensator(params(cm.LinearSpring(1e4), TableSpring((0.0, 1.0), (0.0, 1e4))))._linear
    assert not FrictionCompensator(params(cm.CallableSpring(lambda x: 1e3 * x, 1e-3)))._linear
    assert not FrictionCompensator(params(MySpring(1e4)))._linear
    assert not MyComp()._linear


@pytest.mark.parametrize("n_elements", [0, 1, 2, 3, 4])
def test_linear_fast_path_is_bit_identical_to_the_general_path(n_elements, monkeypatch):
    """12 random linear compensators x 500 samples per element count: the fast model's
    one-frame reader and properties == the general twin's properties (memo dropped)
    after every read and step; sliders, extensions, slide work, q and U0 equal too."""
    up = down = 0
    for seed in range(12):
        rng = random.Random(100 * n_elements + seed)
        p = _random_linear_params(rng, n_elements)
        fast = FrictionCompensator(p)
        if not fast._linear:
            pytest.skip("sum() of three or more floats is compensated from Python 3.12 on")
        general = _general_twin(p, monkeypatch)
        scale = max([p.delta_c1, p.delta_c2, p.delta_c3, p.delta_c4][:n_elements] or [1e-3])
        u, d = _drive_compensators([general, fast], rng, 500, scale, poke_memo=True)
        up, down = up + u, down + d
    print(f"{n_elements} elements: sliders dragged up in {up}, down in {down} of 6000 steps")
    assert n_elements == 0 or min(up, down) > 600


def test_eq28_fast_path_survives_state_round_trips(monkeypatch):
    """eq. 28 with a state saved mid-run: restored into the same model, into a fresh fast
    model and into a general one, the continuations are bit-identical; the saved state
    holds every committed variable, and a state with slide work -0.0 (the corner the
    memo rule of ``_advance`` guards) gives the general result too."""
    rng = random.Random(28)
    fast, general = FrictionCompensator(), _general_twin(LinearCompensatorParams(), monkeypatch)
    _drive_compensators([general, fast], rng, 300, 8e-4, poke_memo=False)
    saved = fast.get_state()
    assert set(saved) == {"_u", "_q", "_p", "_e", "_W", "_U0"}
    _drive_compensators([general, fast], rng, 100, 8e-4, poke_memo=False)
    fresh, general2 = FrictionCompensator(), _general_twin(LinearCompensatorParams(), monkeypatch)
    for m in (fast, fresh, general2):
        m.set_state(saved)
    _drive_compensators([general2, fast, fresh], rng, 300, 8e-4, poke_memo=True)
    for params in (LinearCompensatorParams(), LinearCompensatorParams(k_c1=0.0, k_c2=0.0)):
        fast, general = FrictionCompensator(params), _general_twin(params, monkeypatch)
        for m in (fast, general):
            m.set_state(dict(fast.get_state(), _W=-0.0))
        _drive_compensators([general, fast], rng, 50, 8e-4, poke_memo=False)


def test_exactly_linear_table_springs_on_the_general_path_equal_the_fast_path():
    """TableSpring((0, 1 m), (0, k)) is k x to the bit (slope k/1, U = (k/2) h h): three
    such elements (general path) give the three-element linear compensator (fast path)
    output for output and state for state."""
    ks, deltas = (1e4, 1e3, 2500.0), (1e-4, 8e-4, 3e-4)
    table = FrictionCompensator(FrictionCompensatorParams(
        tuple(CompensatorElement(TableSpring((0.0, 1.0), (0.0, k)), d) for k, d in zip(ks, deltas))))
    linear = FrictionCompensator(LinearCompensatorParams(ks[0], deltas[0], ks[1], deltas[1], ks[2], deltas[2]))
    if not linear._linear:
        pytest.skip("sum() of three or more floats is compensated from Python 3.12 on")
    assert not table._linear
    assert min(_drive_compensators([table, linear], random.Random(3), 1500, 8e-4, poke_memo=True)) > 150


def test_nonlinear_table_spring_compensator_keeps_the_general_path():
    """A two-element compensator with a stiffening table spring: the default reader equals
    the properties and a fresh evaluation, and a state round trip continues bit-identically."""
    soft = TableSpring((0.0, 1e-4, 4e-4), (0.0, 0.2, 1.4))
    params = FrictionCompensatorParams((CompensatorElement(soft, 6e-4), CompensatorElement.linear(1e4, 1e-4)))
    a, b = FrictionCompensator(params), FrictionCompensator(params)
    assert not a._linear and a.stepper() == a._advance_general
    rng = random.Random(11)
    _drive_compensators([a, b], rng, 400, 6e-4, poke_memo=True)
    b.set_state(a.get_state())
    assert min(_drive_compensators([a, b], rng, 400, 6e-4, poke_memo=True)) > 40


# ----------------------------------------------------------------------------
# Environment and TeleopController
# ----------------------------------------------------------------------------
def _reference_environment(p: EnvironmentParams, x: float, v: float) -> tuple[float, float, float, float]:
    """``(f_e, f_el, potential, d)`` from the module docstring's laws, with ``p.model``
    compared as a string as the committed code did (same operation order)."""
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
    """Same inputs into ``models``; after every read and step the one-frame reader ==
    the properties == Block's default reader == ``reference()`` (for ``models[0]``);
    a state save/restore at a third of the run (into the same model and into the second)."""
    readers = [m.output_reader(m.output_names) for m in models]
    defaults = [Block.output_reader(m, m.output_names) for m in models]
    saved = None
    for i in range(steps):
        if rng.random() < 0.85:
            values = gen(rng)
            for m in models:
                m.input_writer(m.input_names)(values)
        for _ in range(rng.randint(1, 3)):
            want = _hex(reference.outputs(models[0]))
            for m, read, default in zip(models, readers, defaults):
                assert _hex(read()) == _props(m) == _hex(default()) == want, f"step {i}"
        dt = rng.choice(DTS)
        reference.advance(models[0], dt)
        for m in models:
            if rng.random() < 0.5:
                m.stepper()(dt)
            else:
                m.step(dt)
        if i == steps // 3:
            saved = (models[0].get_state(), reference.snapshot())
        if i == steps // 2:
            for m in models:
                m.set_state(saved[0])
            reference.restore(saved[1])


class _EnvironmentReference:
    """The environment's outputs and energy account from :func:`_reference_environment`."""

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
def test_environment_one_frame_reader_is_bit_identical(model):
    """8 random environments x 400 steps per model: probe in and out of contact, moving
    both ways, at rest (v = +-0), with f_e clipped at 0 when pulling out fast."""
    clipped = contact = 0
    for seed in range(8):
        rng = random.Random(seed)
        p = EnvironmentParams(model=model, x_wall=rng.choice([0.01, rng.uniform(-0.02, 0.02)]),
                              k=rng.choice([1000.0, rng.uniform(0.0, 5e4)]),
                              b=rng.choice([50.0, 0.0, rng.uniform(0.0, 500.0)]),
                              n=rng.choice([1.5, 1.0, rng.uniform(0.5, 3.0)]))

        def gen(r, p=p):
            x = p.x_wall + r.uniform(-0.01, 0.03)
            v = r.choice([0.0, -0.0, r.uniform(-0.5, 0.5), r.uniform(-50.0, 5.0)])
            return [x, v]
        envs = [Environment(p), Environment(p)]
        _drive_block(envs, gen, _EnvironmentReference(p), rng, 400)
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


def test_controller_one_frame_reader_is_bit_identical():
    """8 random gain pairs (eq. 27's K = 1e4 N/m, B = 0 included) x 400 steps."""
    for seed in range(8):
        rng = random.Random(50 + seed)
        p = ControllerParams(K=rng.choice([1e4, rng.uniform(0.0, 5e4)]),
                             B=rng.choice([0.0, rng.uniform(0.0, 100.0)]))

        def gen(r):
            x_m = r.uniform(-0.03, 0.03)
            return [x_m, r.uniform(-0.2, 0.2), r.choice([x_m, x_m + r.uniform(-1e-3, 1e-3)]),
                    r.choice([0.0, -0.0, r.uniform(-0.2, 0.2)])]
        _drive_block([TeleopController(p), TeleopController(p)], gen, _ControllerReference(p), rng, 400)
    assert set(TeleopController().get_state()) == {"_u", "_E_m", "_E_s"}
    assert set(Environment().get_state()) == {"_u", "_E_diss"}


def test_subsets_of_outputs_use_the_default_reader():
    """A reader for some outputs (or another order) is Block's, equal to the properties."""
    comp, env, ctl = FrictionCompensator(), Environment(), TeleopController()
    comp.set_input("q", 3e-4)
    env.input_writer(("x", "v"))([0.02, -0.1])
    ctl.input_writer(("x_m", "x_s"))([0.01, 0.008])
    assert comp.output_reader(("E", "f_comp"))() == (comp.E, comp.f_comp)
    assert env.output_reader(("d",))() == (env.d,)
    assert ctl.output_reader(("E_spring", "f_s"))() == (ctl.E_spring, ctl.f_s)


def test_signed_zero_corners_match_the_general_path(monkeypatch):
    """Where only the sign of a zero can differ: a relaxed element (q0 = 0, s = 0, so
    p = +0) probed at q = -0.0 has extension -0.0, force -0.0 and ``sum`` (from the int 0)
    gives f_comp = +0.0 on both paths; an environment restored with E_diss = -0.0 reads
    E = 0.0 + -0.0 = +0.0 out of contact, in the reader as in the property."""
    p = LinearCompensatorParams(initial_extension=0.0, q0=0.0)
    fast, general = FrictionCompensator(p), _general_twin(p, monkeypatch)
    for m in (fast, general):
        m.set_input("q", 1e-5)          # inside both elements' band: the sliders stay at +0
        m.step(1e-3)
        m.set_input("q", -0.0)
    assert _hex(fast.extensions) == _hex(general.extensions) == [(-0.0).hex()] * 2
    assert _hex(fast.output_reader(fast.output_names)()) == _props(general) == [0.0.hex()] * 2
    fast.step(1e-3)
    general.step(1e-3)
    assert _hex(fast.output_reader(fast.output_names)()) == _props(general) == [0.0.hex()] * 2
    env = Environment()
    env.set_state(dict(env.get_state(), _E_diss=-0.0))
    assert _hex(env.output_reader(env.output_names)()) == _props(env) == _hex([0.0, 0.0, -0.01])
