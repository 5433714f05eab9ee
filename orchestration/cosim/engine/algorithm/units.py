"""What a master algorithm steps: one :class:`Unit` per component, :class:`LoopBlock` per loop."""

from __future__ import annotations

from cosim.engine.algorithm.steps import residual, sweep
from cosim.engine.errors import ConvergenceError

__all__ = ["Unit", "LoopBlock"]


class Unit:
    """One component's hot-path record: its slave's bound calls and transfer plan.

    Attributes
    ----------
    name : str
    slave : SlaveLike
    m : int
        Its step in base steps.
    copies, general
        Its inputs' connections (:attr:`cosim.engine.algorithm.bus.Bus.transfers`).
    end : int
        Base step at which its last step ends (units of ``m > 1`` base steps).
    terms : dict of int to tuple of int
        Per ``U`` slot, the indices ``i`` of the coupling's corrections ``CS[i]`` added to the
        input's connection value in the macro step (:mod:`cosim.engine.algorithm.coupling`);
        empty for the plain coupling.
    """
    __slots__ = ("name", "slave", "m", "copies", "general", "set_inputs", "do_step",
                 "get_outputs", "end", "block", "terms")

    def __init__(self, name: str, slave, m: int, transfers):
        self.name, self.slave, self.m = name, slave, m
        self.copies, self.general = transfers
        self.set_inputs = slave.set_inputs
        self.do_step = slave.do_step
        self.get_outputs = slave.get_outputs
        self.end = 0
        self.block = False
        self.terms: dict[int, tuple] = {}


class LoopBlock:
    """Components of an algebraic loop, solved by fixed-point iteration with rollback.

    Parameters
    ----------
    units : list of Unit
        Members in sweep order (all with ``m == 1`` and FMU state support).
    internal : (copies, general)
        The members' inputs fed from members, the iteration variables, in the
        form of :attr:`cosim.engine.algorithm.bus.Bus.transfers`.
    max_iterations : int
    tolerance : float
        Convergence: ``|u_new - u| <= tolerance * max(1, |u_new|)`` for every internal input.
    jacobi : bool
        Sweep Jacobi-style (all step, then all publish) instead of sequentially.

    Attributes
    ----------
    residual : callable
        ``residual(Y, U)``: largest scaled change of an internal input if it were
        updated from ``Y`` now (:func:`cosim.engine.algorithm.steps.residual`).
    """
    block = True

    def __init__(self, units, internal, max_iterations: int, tolerance: float, jacobi: bool):
        self.units = list(units)
        self.name = "+".join(u.name for u in self.units)
        self.internal = tuple(internal)
        self.residual = residual(*self.internal)
        self.max_iterations = max_iterations
        self.tolerance = tolerance
        self.jacobi = jacobi
        self.states = [None] * len(self.units)
        self.iterations = 0          # total sweeps done (diagnostics)
        self._sweeps: dict = {}
        for u in self.units:
            u.slave.enable_rollback(True)

    def _sweep(self, stepping: bool, Y, U):
        """The sweep ``sweep(t, h)`` (:func:`cosim.engine.algorithm.steps.sweep`), made on
        first use (the slaves are instantiated by then)."""
        fn = self._sweeps.get(stepping)
        if fn is None:
            fn = self._sweeps[stepping] = sweep(self.units, self.jacobi, stepping, Y, U)
        return fn

    def solve(self, Y, U, t: float, h: float | None) -> int:
        """Iterate one macro step ``t -> t+h`` (``h=None``: initialisation, no step).

        Returns the number of sweeps; raises :class:`ConvergenceError`.
        """
        if h is not None:
            for k, u in enumerate(self.units):
                self.states[k] = u.slave.get_state(self.states[k])
        run = self._sweep(h is not None, Y, U)
        r = float("inf")
        for it in range(1, self.max_iterations + 1):
            run(t, h)
            self.iterations += 1
            r = self.residual(Y, U)
            if r <= self.tolerance:
                return it
            if h is not None and it < self.max_iterations:
                for k, u in enumerate(self.units):
                    u.slave.set_state(self.states[k])
        raise ConvergenceError([u.name for u in self.units], t, self.max_iterations, r,
                               self.tolerance)

    def free_states(self) -> None:
        """Release the saved FMU states."""
        for k, u in enumerate(self.units):
            if self.states[k] is not None:
                try:
                    u.slave.free_state(self.states[k])
                finally:
                    self.states[k] = None
