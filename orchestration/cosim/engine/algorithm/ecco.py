"""ECCO: the macro step adapted to the energy the coupling creates at the power bonds.

Energy-Conservation-based Co-simulation (Sadjina, Kyllingstad, Skjong &
Pedersen, "Energy conservation and power bonds in co-simulations:
non-iterative adaptive step size control and error estimation", Engineering
with Computers 33, 2017; in libcosim as ``ecco_algorithm``). Each macro step
``t_n -> t_{n+1} = t_n + h_n`` exchanges values exactly as Gauss-Seidel or
Jacobi does (the same actions, :mod:`~cosim.engine.algorithm.gauss_seidel`,
:mod:`~cosim.engine.algorithm.jacobi`; ``experiment.ecco.exchange``, run as
``step_at(t, h)`` beside the fixed ``step(n)``, :func:`~cosim.engine.algorithm.steps.assemble`);
only ``h_n`` changes from step to step. Non-iterative: a step is never repeated.

Error estimate
--------------
Per declared bond ``k`` with a residual (a side energy output), the residual
energy of the step is ``dR_k = R_k(t_{n+1}) - R_k(t_n)`` (J), ``R_k`` the
``residual`` column of ``energy.csv`` (the same expression,
:meth:`EnergyBooks.residual_function <cosim.engine.observer.books.EnergyBooks.residual_function>`),
and the energy it is measured against is ``dE_k`` (J), the largest of the
step's changes of the bond energy and of the side energy outputs. The
step's error is the root mean square over the bonds (libcosim sums the
bonds' powers into one estimate instead; docs/coupling.md)

    eps_n = sqrt( mean_k ( |dR_k| / (atol + rtol |dE_k|) )^2 ) .

Step control (PI)
-----------------
``h_{n+1} = clamp(h_n * clamp(safety * eps_n^-(k_I + k_P) * eps_{n-1}^k_P,
r_min, r_max), min_step, max_step)``, with libcosim's ``k_P = 0.2``,
``k_I = 0.15``, ``r_min = 0.2``, ``r_max = 1.5``; when ``eps_n`` or
``eps_{n-1}`` is 0 the step is kept (libcosim's rule). The first step is
``experiment.step`` clamped to ``[min_step, max_step]``.

Output grid
-----------
Results stay on the output grid ``t_0 + j * H`` (``H`` = ``outputs.interval``,
default ``experiment.step``; times computed from the integer ``j`` as in a
fixed-step run, and ``stop``): a step that would cross the next output time
is cut to end on it exactly, and a step that would leave less than
``min_step`` before it is stretched to end on it (when that stays within
``max_step``, or the rest is under ``2 min_step``) or shortened to leave
exactly ``min_step``; a step within round-off (1e-9 relative) of the rest is
taken as it is and its end time is the output time. A cut step that met the
tolerance does not lower the controller's proposal. So no value is
interpolated: every row of ``results.csv`` and ``energy.csv`` holds the FMUs' outputs at that time, and
the energy books integrate every macro step with its own length.

Refused (:class:`~cosim.engine.errors.ConfigurationError`, the CLI's exit 2):
an FMU whose modelDescription says ``canHandleVariableCommunicationStepSize="false"``,
a component with a step of its own (multi-rate), a coupling other than
``"plain"``, no bond with a residual.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from cosim.engine.algorithm.gauss_seidel import gauss_seidel_steps
from cosim.engine.algorithm.jacobi import jacobi_steps
from cosim.engine.algorithm.master import MasterAlgorithm
from cosim.engine.errors import ConfigurationError

__all__ = ["EccoSettings", "Ecco", "StepController", "EXCHANGES", "P_GAIN", "I_GAIN",
           "MIN_CHANGE_RATE", "MAX_CHANGE_RATE"]

#: libcosim's gains and change-rate limits (tests/ecco_algorithm_test.cpp), fixed here.
P_GAIN, I_GAIN = 0.2, 0.15
MIN_CHANGE_RATE, MAX_CHANGE_RATE = 0.2, 1.5

#: The exchanges a step can use, by ``experiment.ecco.exchange`` (the first is the default).
EXCHANGES = {"gauss-seidel": gauss_seidel_steps, "jacobi": jacobi_steps}


@dataclass(frozen=True)
class EccoSettings:
    """``experiment.ecco``: tolerances and step limits (defaults: libcosim's
    ``tests/ecco_algorithm_test.cpp``; docs/coupling.md).

    Attributes
    ----------
    rtol : float
        Relative tolerance on the step's residual energy (1), >= 0.
    atol : float
        Absolute tolerance (J), >= 0; ``rtol + atol > 0``.
    safety : float
        Safety factor of the step proposal, in (0, 1].
    min_step, max_step : float
        Limits of the macro step (s), ``0 < min_step <= max_step``.
    exchange : str
        How a step exchanges values: ``"gauss-seidel"`` or ``"jacobi"``.
    """
    rtol: float = 1e-4
    atol: float = 1e-4
    safety: float = 0.8
    min_step: float = 1e-4
    max_step: float = 1e-2
    exchange: str = "gauss-seidel"

    def problems(self) -> list[tuple[str, str]]:
        """``(key, message)`` for every value out of range (empty: valid)."""
        out = []
        for key in ("rtol", "atol", "safety", "min_step", "max_step"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                out.append((key, f"{v!r} is not a finite number"))
        if out:
            return out
        if self.rtol < 0 or self.atol < 0 or self.rtol + self.atol <= 0:
            out.append(("atol", f"rtol = {self.rtol!r} and atol = {self.atol!r} must be >= 0 and "
                                "not both 0"))
        if not 0 < self.safety <= 1:
            out.append(("safety", f"{self.safety!r} must be in (0, 1], e.g. 0.8"))
        if not self.min_step > 0:
            out.append(("min_step", f"{self.min_step!r} s must be > 0"))
        elif not self.max_step >= self.min_step:
            out.append(("max_step", f"{self.max_step!r} s must be >= min_step = {self.min_step!r} s"))
        if self.exchange not in EXCHANGES:
            out.append(("exchange", f"unknown exchange {self.exchange!r}; use "
                                    f"{' or '.join(repr(e) for e in EXCHANGES)}"))
        return out


class StepController:
    """The PI step control of the module docstring (libcosim's ``adjust_step_size``)."""

    def __init__(self, settings: EccoSettings, h0: float):
        self.s = settings
        self.h = min(max(float(h0), settings.min_step), settings.max_step)
        self.prev = 0.0
        self.eps_max = 0.0          # the largest eps of any step (1)

    def update(self, h: float, eps: float) -> float:
        """The next proposal (s) after a step of ``h`` s with error ``eps`` (1).

        A step shorter than the proposal (cut to end on an output time) that met the
        tolerance (``eps <= 1``) does not lower the proposal.
        """
        s, proposal = self.s, self.h
        if eps > self.eps_max or eps != eps:
            self.eps_max = eps
        if self.prev == 0.0 or eps == 0.0 or not math.isfinite(eps):
            self.prev = eps if math.isfinite(eps) else self.prev
            new = h
        else:
            gain = s.safety * eps ** (-I_GAIN - P_GAIN) * self.prev ** P_GAIN
            gain = min(max(gain, MIN_CHANGE_RATE), MAX_CHANGE_RATE)
            self.prev = eps
            new = h * gain
        if h < proposal and eps <= 1.0:
            new = max(new, proposal)
        self.h = min(max(new, s.min_step), s.max_step)
        return self.h


class Ecco(MasterAlgorithm):
    """Adaptive macro steps from the bonds' residual energy (module docstring).

    Attributes
    ----------
    settings : EccoSettings
    controller : StepController
    n_macro : int
        Macro steps made.
    h_min, h_max : float
        Smallest and largest macro step made (s).
    """
    name = "ecco"
    variable_step = True

    def __init__(self, system, slaves, bus):
        ex = system.experiment
        self.settings = ex.ecco if ex.ecco is not None else EccoSettings()
        bad = self.settings.problems()
        if bad:
            key, msg = bad[0]
            raise ConfigurationError(f"experiment.ecco.{key}: {msg}")
        for name, c in system.components.items():
            if c.step is not None and c.step != ex.step:
                raise ConfigurationError(
                    f"components.{name}.step: ecco steps every component together; remove the "
                    f"component's own step (multi-rate runs need gauss-seidel or jacobi)")
        for name, slave in slaves.items():
            if not getattr(slave, "can_vary_step", True):
                raise ConfigurationError(
                    f"components.{name}: its FMU declares canHandleVariableCommunicationStepSize="
                    f"\"false\" in modelDescription.xml, so ecco cannot vary its step; use "
                    f"--algorithm gauss-seidel or jacobi")
        if ex.coupling != "plain":
            raise ConfigurationError(f"experiment.coupling = {ex.coupling!r}: ecco runs with the "
                                     f"plain coupling only")
        self.jacobi = self.settings.exchange == "jacobi"
        super().__init__(system, slaves, bus)
        self.controller = StepController(self.settings, self.h)
        self.n_macro, self.h_min, self.h_max = 0, math.inf, 0.0
        self.n_cut = 0              # steps the output times cut below the controller's proposal
        self._reset = self._error = None

    def _arrange(self):
        return EXCHANGES[self.settings.exchange](self)

    def attach_books(self, books) -> None:
        """The books the error estimate reads (the ``residual`` column's expressions)."""
        super().attach_books(books)
        ks = [k for k in range(len(books.bonds)) if books.residual_function(k) is not None]
        if not ks:
            raise ConfigurationError("ecco: no bond has a side energy output, so no residual "
                                     "drives the step; declare effort_energy or flow_energy "
                                     "on a bond (docs/topology.md)")
        self._reset, self._error = _error_function(books, self.bus, ks, self.settings)

    def begin(self) -> None:
        """Take the books' values at ``t_0`` as the start of the first step (after the books'
        first observation)."""
        self._reset()

    def error(self) -> float:
        """``eps_n`` (module docstring) of the step just observed by the books."""
        return self._error()

    def record(self, h: float) -> None:
        """Count a finished macro step of ``h`` s."""
        self.n_macro += 1
        if h < self.h_min:
            self.h_min = h
        if h > self.h_max:
            self.h_max = h

    def schedule(self, t: float, target: float) -> tuple[float, bool]:
        """The step (s) to take from ``t`` towards the output time ``target`` and whether it
        ends on ``target`` (module docstring: cut, stretched or shortened)."""
        s, h = self.settings, self.controller.h
        rem = target - t
        if abs(rem - h) <= 1e-9 * h:
            return h, True          # on target to round-off: the step itself (t_n from the grid)
        if h >= rem:
            self.n_cut += rem < h * (1 - 1e-9)
            return rem, True
        if rem - h < s.min_step:
            # stretched onto target, unless that exceeds max_step (beyond round-off): then
            # shortened to leave min_step, itself >= min_step
            if rem <= s.max_step * (1 + 1e-9) or rem < 2 * s.min_step:
                return rem, True
            return rem - s.min_step, False
        return h, False

    def summary(self) -> dict:
        """``summary.json``'s ``ecco`` entry: macro steps made, smallest and largest (s), settings."""
        st = self.settings
        out = {"macro_steps": self.n_macro,
               "min_step_taken": self.h_min if self.n_macro else None,
               "max_step_taken": self.h_max if self.n_macro else None,
               "rtol": st.rtol, "atol": st.atol, "safety": st.safety,
               "min_step": st.min_step, "max_step": st.max_step, "exchange": st.exchange,
               "error_max": self.controller.eps_max}
        note = self.unchanged_note()
        if note:
            out["note"] = note
        return out

    def unchanged_note(self) -> str | None:
        """Why the macro step never changed (None when it did, or no step was made): the
        limits, the output interval or the tolerances (``summary.json``'s ``ecco.note``)."""
        if not self.n_macro or self.h_max > self.h_min * (1 + 1e-9):
            return None
        st, eps, h = self.settings, self.controller.eps_max, self.h_min
        head = f"ecco: the macro step never changed ({h:.6g} s in all {self.n_macro} steps): "
        if st.min_step >= st.max_step * (1 - 1e-9):
            return head + (f"experiment.ecco.min_step = max_step = {st.max_step:g} s leaves it no "
                           f"room; widen them")
        if eps == 0.0:
            return head + ("no bond made any residual energy (error 0 at every step), and a step "
                           "with error 0 is kept; this run is the fixed-step one")
        if eps <= 1.0 and (self.n_cut or h >= st.max_step * (1 - 1e-9)):
            limit = ("experiment.ecco.max_step" if h >= st.max_step * (1 - 1e-9)
                     else "the output interval (outputs.interval; a step never crosses an output time)")
            return head + (f"every step's error was within the tolerances (largest "
                           f"{eps:.3g} of 1 with rtol = {st.rtol:g}, atol = {st.atol:g} J), so the "
                           f"step wanted to grow, and {limit} held it at {h:g} s; this run is the "
                           f"fixed-step one. Tighten rtol/atol, lengthen the output interval or "
                           f"start from a smaller experiment.step to let it adapt")
        return head + (f"the largest error was {eps:.3g} of 1 (rtol = {st.rtol:g}, atol = "
                       f"{st.atol:g} J)")


def _error_function(books, bus, ks, settings: EccoSettings):
    """``(reset, error)``: ``reset()`` takes the books' values now as the start of the next
    step; ``error()`` is ``eps`` of the step since (module docstring) and moves the start on."""
    W, Y = books.W, bus.Y
    parts = []
    for k in ks:
        b = books.bonds[k]
        sides = [(Y, bus.y_slot[r]) for r in (b.effort_energy, b.flow_energy) if r is not None]
        parts.append((books.residual_function(k), ((W, books.i_energy + k), *sides)))
    parts = tuple(parts)
    atol, rtol, inv = float(settings.atol), float(settings.rtol), 1.0 / len(ks)

    def values():
        return [(r(), tuple(a[i] for a, i in energy)) for r, energy in parts]
    prev = []

    def reset():
        prev[:] = values()

    def error():
        now = values()
        s = 0.0
        for (r, es), (r0, es0) in zip(now, prev):
            level = max([abs(x - x0) for x, x0 in zip(es, es0)])
            e = abs(r - r0) / max(atol + rtol * level, 1e-300)
            s += e * e
        prev[:] = now
        return (s * inv) ** 0.5
    return reset, error
