"""The Block interface of every model, as the FMU wrappers use it (``fmus/wrapper.py``).

* the bulk input writer (``Block.input_writer``): all values in one call,
  checked finite at once, nothing stored on a refusal;
* the all-outputs reader (``Block.output_reader(output_names)``), a reader of
  any other list of outputs, the output attributes, ``output()`` and
  ``outputs()`` agree to the bit after every input change and step;
* ``get_state``/``set_state`` in the middle of a run, into the same model and
  into a fresh one (made before, as the wrapper makes its reader before
  fmi2SetFMUstate): the continuations are bit-identical;
* the compensator's memoised feed-through equals a fresh evaluation (a fresh
  model restored from the state, so nothing is memoised) at every read.

Every float is compared with ``float.hex`` (even the sign of a zero must agree).
"""

from __future__ import annotations

import random

import pytest

from teleop_models.block import Block
from teleop_models.compensator import (CompensatorElement, FrictionCompensator,
                                       FrictionCompensatorParams, LinearCompensatorParams,
                                       TableSpring)
from teleop_models.controller import ControllerParams, TeleopController
from teleop_models.environment import Environment, EnvironmentParams
from teleop_models.friction import CoulombViscous, LuGre
from teleop_models.manipulator import Manipulator, ManipulatorParams
from teleop_models.operator import Operator, OperatorParams
from teleop_models.tendon_joint import TableTendon, TendonJoint, TendonJointParams


def _hex(values) -> list[str]:
    return [float(v).hex() for v in values]


def _inputs(name: str, rng: random.Random) -> list[float]:
    """Plausible random inputs of each model (SI units), zeros of both signs included."""
    if name == "joint":
        return [rng.choice([0.0, rng.uniform(-0.6, 0.6), rng.uniform(-4, 4)]),
                rng.choice([0.0, -0.0, rng.uniform(-2, 2)]), rng.choice([0.0, rng.uniform(-2, 2)])]
    if name == "master":
        return [rng.choice([0.0, -0.0, rng.uniform(-0.05, 0.05), rng.uniform(-0.6, 0.6)]),
                rng.choice([0.0, -0.0, rng.uniform(-0.6, 0.6)])]
    if name == "compensator":
        return [rng.choice([0.0, -0.0, rng.uniform(-2e-3, 2e-3)])]
    if name == "controller":
        x = rng.uniform(-0.03, 0.03)
        return [x, rng.uniform(-0.2, 0.2), x + rng.choice([0.0, rng.uniform(-1e-3, 1e-3)]),
                rng.choice([0.0, -0.0, rng.uniform(-0.2, 0.2)])]
    if name == "environment":
        return [rng.uniform(0.0, 0.04), rng.choice([0.0, -0.0, rng.uniform(-0.5, 0.5)])]
    return [rng.uniform(-0.05, 0.05), rng.choice([0.0, rng.uniform(-0.2, 0.2)])]


MODELS = {
    "joint": lambda: TendonJoint(),
    "joint, LuGre and table tendon": lambda: TendonJoint(
        friction2=LuGre(1e5, 1.0, 0.01, 0.5), tendon=TableTendon((0.0, 1e-3, 2e-3), (0.0, 10.0, 40.0))),
    "master": lambda: Manipulator(),
    "master, line": lambda: Manipulator(ManipulatorParams(Z_line=10.0)),
    "joint, line": lambda: TendonJoint(TendonJointParams(Z_line=10.0)),
    "master, LuGre": lambda: Manipulator(friction=LuGre(2e3, 1.0, 0.1, 0.02, f_s=0.03)),
    "master, Stribeck": lambda: Manipulator(friction=CoulombViscous(0.02, c=0.1, f_s=0.03)),
    "compensator": lambda: FrictionCompensator(),
    "compensator, table spring": lambda: FrictionCompensator(FrictionCompensatorParams(
        (CompensatorElement(TableSpring((0.0, 1e-4, 4e-4), (0.0, 0.2, 1.4)), 6e-4),
         CompensatorElement.linear(1e4, 1e-4)))),
    "controller": lambda: TeleopController(ControllerParams(B=10.0)),
    "environment": lambda: Environment(),
    "environment, Kelvin-Voigt": lambda: Environment(EnvironmentParams(model="kelvin_voigt")),
    "operator": lambda: Operator(),
    "operator, sine": lambda: Operator(OperatorParams(trajectory="sine", amplitude=0.01), t0=0.3),
}


def _check_reads(model, read) -> list[str]:
    """All the ways to read the outputs agree; returns them as hex."""
    names = model.output_names
    want = _hex(read())
    assert _hex(getattr(model, n) for n in names) == want
    assert _hex(model.output(n) for n in names) == want
    assert _hex(model.outputs().values()) == want and list(model.outputs()) == list(names)
    subset = names[::-2]
    assert _hex(model.output_reader(subset)()) == [want[names.index(n)] for n in subset]
    assert _hex(model.output_reader(names[1:2])()) == want[1:2]
    assert model.output_reader(())() == ()
    return want


def _run(model, kind: str, rng: random.Random, steps: int, read=None) -> list[list[str]]:
    """Random inputs of a model of ``kind`` (held now and then), reads before and after
    every step, mixed ``step``/``stepper``; the outputs after every step."""
    read = read or model.output_reader(model.output_names)
    write, step, out = model.input_writer(model.input_names), model.stepper(), []
    for _ in range(steps):
        if rng.random() < 0.8:
            values = _inputs(kind, rng)
            if rng.random() < 0.5:
                write(values)
            else:
                for name, value in zip(model.input_names, values):
                    model.set_input(name, value)
            _check_reads(model, read)
        dt = rng.choice([1e-3, 1e-3, 5e-4, 3e-5])
        step(dt) if rng.random() < 0.5 else model.step(dt)
        out.append(_check_reads(model, read))
    return out


@pytest.mark.parametrize("case", MODELS)
def test_readers_properties_and_state_round_trips_agree(case):
    """300 random steps; a state saved after 100 is restored at 150 into the model itself
    and into a fresh one whose reader was made before; the three continuations are
    bit-identical (inputs included in the state)."""
    rng, kind = random.Random(sum(map(ord, case))), case.split(",")[0]
    a = MODELS[case]()
    _run(a, kind, rng, 100)
    saved = a.get_state()
    _run(a, kind, rng, 50)
    b = MODELS[case]()
    read_b = b.output_reader(b.output_names)
    for m in (a, b):
        m.set_state(saved)
    assert _hex(read_b()) == _check_reads(a, a.output_reader(a.output_names))
    assert [b.input(n) for n in b.input_names] == [a.input(n) for n in a.input_names]
    c = MODELS[case]()
    c.set_state(saved)
    runs = [_run(m, kind, random.Random(7), 150, read) for m, read in ((a, None), (b, read_b), (c, None))]
    assert runs[0] == runs[1] == runs[2]


def test_compensator_memo_equals_a_fresh_evaluation():
    """Random q (held as the same object, re-set as an equal one, reversing) with 0-3 reads
    before each commit: f_comp, E, sliders, extensions, slide work and spring energy equal
    those of a fresh compensator restored from the same state (no memo), to the bit."""
    rng = random.Random(5)
    params = LinearCompensatorParams(k_c3=3000.0, delta_c3=2e-4)
    comp = FrictionCompensator(params)

    def observed(m: FrictionCompensator) -> list[str]:
        return _hex([m.f_comp, m.E, m.slide_work, m.spring_energy, *m.slider_positions,
                     *m.extensions])
    for i in range(1500):
        r = rng.random()
        if r < 0.6:
            comp.set_input("q", comp.input("q") + rng.uniform(-3e-4, 3e-4))
        elif r < 0.7:
            comp.set_input("q", float.fromhex(comp.input("q").hex()))
        for _ in range(rng.randint(0, 3)):
            fresh = FrictionCompensator(params)
            fresh.set_state(comp.get_state())
            assert observed(comp) == observed(fresh), f"sample {i}"
        comp.step(1e-3)


class _SixInputs(Block):
    """A block with more inputs than any model, for writers of every length."""

    input_names = ("a", "b", "c", "d", "e", "f")
    output_names = ("y",)
    y = property(lambda self: sum(self._u.values()))

    def _advance(self, dt: float) -> None:
        pass


def test_bulk_input_writer_checks_all_values_and_names():
    """``Block.input_writer``: one call sets every input; a non-finite value stores nothing
    and names the input; finite values whose sum overflows are stored; a wrong number of
    values is refused; after ``set_state`` the writer still sets the inputs; an unknown
    input fails when the writer is made. Every count of names from one to six."""
    joint, ctrl, comp = TendonJoint(), TeleopController(), FrictionCompensator()
    six = _SixInputs()
    cases = [(joint, ("f_e", "f_a")), (ctrl, ("v_s", "x_m", "x_s", "v_m")), (comp, ("q",)),
             (ctrl, ("x_s", "v_m", "x_m"))]
    cases += [(six, six.input_names[:n]) for n in range(1, 7)] + [(six, six.input_names[::-1])]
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
        for wrong in (len(names) - 1, len(names) + 1):
            with pytest.raises(ValueError, match=f"{wrong} values for the {len(names)} inputs"):
                write([0.5] * wrong)
            assert [block.input(n) for n in names] == big
        block.set_state(block.get_state())      # a new input dict: the writer follows it
        write(good)
        assert [block.input(n) for n in names] == good
    with pytest.raises(ValueError, match="3 values for the 4 inputs"):
        ctrl.input_writer(("x_m", "v_m", "x_s", "v_s"))([0.0, 0.0, 0.0])
    with pytest.raises(KeyError, match="f_a, f_e"):
        joint.input_writer(("f_a", "f_x"))
    with pytest.raises(KeyError, match="f_comp, E"):
        comp.output_reader(("f_comp", "F"))


def test_output_attributes_are_documented_from_port_info():
    """An output the class does not define itself reads the one output definition and
    carries its port description and unit."""
    assert "tendon force" in TendonJoint.f_t.__doc__ and "(N)" in TendonJoint.f_t.__doc__
    assert "(J)" in FrictionCompensator.E.__doc__
