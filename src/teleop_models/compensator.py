"""Single-state elastic friction compensator, eq. 10 and eq. 26 of Mahvash & Okamura (2007).

One *element* is a spring ``k_c(.)`` in series with a Coulomb slider
(Fig. 4a). Its input is the actuator position ``q`` (m); its slider sits at
``p`` (m); the spring extension is ``e = q - p`` (m) and the element's force
on the actuator is ``k_c(e)`` (N), positive in +x (it pushes the actuator
*along* its motion, cancelling friction, eq. 9: ``f_a = f_c + f_comp``).

Discrete form of eq. 10 (the paper's, used here): at sample ``k``::

    p_k = p_{k-1}                if |q_k - p_{k-1}| <  Delta/2
    p_k = q_k - sgn(.) Delta/2   if |q_k - p_{k-1}| >= Delta/2

(the slider is dragged so that the spring stays at its maximum stretch
``Delta/2``), and ``f_k = k_c(q_k - p_k)``, so ``|f_k| <= f_CC = k_c(Delta/2)``.
``Delta`` (the breakaway distance) is the input travel from one saturation to
the other after a reversal. The multiple-element compensator (eq. 26) sums
any number of such elements sharing the input ``q``:
``f_comp = sum_i k_ci(q - p_i)``. An element with zero stiffness or zero
``Delta`` is off (it gives exactly 0 N and 0 J).

Energy ``E = int f_comp dq`` (J) is the work the compensator does on the
actuator (positive: the compensator is an active element and delivers energy
while its sliders move). Per element, eq. 16 gives
``int k_c(e) dq = f_CC D(p) + U(e(t)) - U(e(0))`` with the spring energy
``U(x) = int_0^x k_c(s) ds`` and the travelled distance ``D`` of eq. 12.

Initial slider (Theorem I's proof, eq. 16-17): the proof puts the spring at
its *minimum* extension, ``q(0) - p(0) = -Delta/2`` (the lower limit of the
spring-energy integral of eq. 16), so that ``U(e) - U(e(0)) <= 0`` for all
time (eq. 17). The paper's text writes ``p(0) - q1(0) = -Delta/2``, which
contradicts its eq. 16; for an odd spring both signs have the same energy
``U(Delta/2)`` and the same bound. The parameter ``initial_extension`` ``s``
in [-1, 1] sets ``q(0) - p(0) = s Delta_i/2`` for every element: the default
``-1`` is the proof's choice (``f_comp(0) = -sum f_CCi``); ``0`` is a relaxed
spring (``f_comp(0) = 0``), for which Theorem I's ``e0`` must be raised by
``sum_i U_i(Delta_i/2)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, ClassVar, Mapping, Protocol, Sequence, runtime_checkable

from .block import Block
from .elastic import PiecewiseLinear, check_table, hooke_energy, hooke_force
from .params import require_finite, require_nonnegative, require_positive

__all__ = [
    "Spring", "LinearSpring", "TableSpring", "CallableSpring",
    "CompensatorElement", "FrictionCompensatorParams", "LinearCompensatorParams",
    "FrictionCompensator", "eq28_params", "eq28_compensator", "gauss_legendre",
    "ScalarOps", "slide", "start_extension",
]


# ----------------------------------------------------------------------------
# springs k_c(.) with their energy U(x) = int_0^x k_c(s) ds
# ----------------------------------------------------------------------------
@runtime_checkable
class Spring(Protocol):
    """An odd, non-decreasing force-extension law ``k_c(x)`` (N of m).

    ``x_max`` (m) is the largest extension the law covers.
    """

    x_max: float

    def force(self, x: float) -> float:
        """Spring force ``k_c(x)`` (N) at extension ``x`` (m)."""

    def energy(self, x: float) -> float:
        """Stored energy ``U(x) = int_0^x k_c(s) ds`` (J), even in ``x``."""


@dataclass(frozen=True)
class LinearSpring:
    """Linear spring ``k_c(x) = k x``, ``U(x) = k x^2 / 2``.

    Hooke's law of :mod:`teleop_models.elastic`, as the joint's
    :class:`~teleop_models.tendon_joint.LinearTendon`.

    Parameters
    ----------
    k : float
        Stiffness (N/m), >= 0.
    """

    k: float = field(metadata={"unit": "N/m", "description": "spring stiffness"})

    def __post_init__(self) -> None:
        require_nonnegative("LinearSpring", "k", self.k)

    def force(self, x: float) -> float:
        """Force ``k x`` (N)."""
        return hooke_force(self.k, x)

    def energy(self, x: float) -> float:
        """Energy ``k x^2 / 2`` (J), exact."""
        return hooke_energy(self.k, x)

    @property
    def x_max(self) -> float:
        """Largest extension the law is defined for (m): unbounded."""
        return math.inf


@dataclass(frozen=True)
class TableSpring:
    """Piecewise-linear spring from a table for ``x >= 0``, extended as an odd function.

    Between nodes the force is interpolated linearly; the energy is the exact
    integral of that interpolant (a quadratic on each segment). Beyond the
    last node the last segment's slope is extrapolated (a compensator element
    never stretches its spring beyond ``Delta/2``, which the element checks
    lies inside the table). The interpolant and its exact integral are
    :class:`teleop_models.elastic.PiecewiseLinear`, as the joint's
    :class:`~teleop_models.tendon_joint.TableTendon`.

    Parameters
    ----------
    x : sequence of float
        Extensions (m), strictly increasing, starting at 0.
    f : sequence of float
        Forces (N) at ``x``, starting at 0 and non-decreasing.
    """

    x: tuple[float, ...] = field(metadata={"unit": "m", "description": "table extensions"})
    f: tuple[float, ...] = field(metadata={"unit": "N", "description": "table forces"})
    _table: PiecewiseLinear = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        x = tuple(float(v) for v in self.x)
        f = tuple(float(v) for v in self.f)
        check_table("TableSpring", "x", "f", x, f, "a spring k_c(.) of eq. 10 is increasing")
        if x[0] != 0.0 or f[0] != 0.0:
            raise ValueError("TableSpring: parameters x[0] and f[0] must be 0 (the spring is odd: "
                             "k_c(0) = 0); give the table for x >= 0 only")
        object.__setattr__(self, "x", x)
        object.__setattr__(self, "f", f)
        object.__setattr__(self, "_table", PiecewiseLinear(x, f))

    def force(self, x: float) -> float:
        """Interpolated force (N), odd in ``x``."""
        return math.copysign(self._table.value(abs(x)), x)

    def energy(self, x: float) -> float:
        """Exact integral of the interpolant from 0 to ``|x|`` (J)."""
        return self._table.integral(abs(x))

    @property
    def x_max(self) -> float:
        """Last table extension (m)."""
        return self.x[-1]


def _legendre(n: int, x: float) -> tuple[float, float]:
    """``(P_n(x), P_n'(x))`` by the three-term recurrence (|x| < 1)."""
    p0, p1 = 1.0, x
    for k in range(2, n + 1):
        p0, p1 = p1, ((2 * k - 1) * x * p1 - (k - 1) * p0) / k
    return p1, n * (x * p1 - p0) / (x * x - 1.0)


def gauss_legendre(n: int) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Nodes (ascending) and weights of the ``n``-point Gauss-Legendre rule on [-1, 1].

    Standard library only (the FMUs run without numpy). Each node is a root
    of the Legendre polynomial ``P_n``, found by Newton's iteration from the
    estimate ``cos(pi (i + 3/4) / (n + 1/2))``; weight ``2 / ((1 - x^2) P_n'(x)^2)``.
    As ``numpy.polynomial.legendre.leggauss`` does, the nodes are then made
    exactly antisymmetric, the weights symmetric and scaled to sum to 2.
    Exact for polynomials of degree <= 2n - 1. For ``n = 8``: within 1.2e-16
    (nodes) and 9e-16 (weights) of numpy's, and within 1e-16 of the exact
    values (a 50-digit computation), numpy's weights within 8e-16.
    """
    if not isinstance(n, int) or n < 1:
        raise ValueError(f"gauss_legendre: n = {n!r} must be an int >= 1")
    xs, ws = [], []
    for i in range(n):
        x = -math.cos(math.pi * (i + 0.75) / (n + 0.5))
        for _ in range(50):
            p, dp = _legendre(n, x)
            dx = p / dp
            x -= dx
            if abs(dx) <= 2e-16:
                break
        dp = _legendre(n, x)[1]
        xs.append(x)
        ws.append(2.0 / ((1.0 - x * x) * dp * dp))
    xs = [(a - b) / 2 for a, b in zip(xs, reversed(xs))]
    ws = [(a + b) / 2 for a, b in zip(ws, reversed(ws))]
    scale = 2.0 / math.fsum(ws)
    return tuple(xs), tuple(w * scale for w in ws)


_GL_NODES, _GL_WEIGHTS = gauss_legendre(8)


@dataclass(frozen=True)
class CallableSpring:
    """Spring given by a Python callable ``func(x) -> force``, odd and non-decreasing.

    The energy is integrated once at construction on ``n_cells`` equal cells
    of ``[0, x_max]`` with 8-point Gauss-Legendre quadrature per cell
    (exact for polynomials up to degree 15 per cell; for a smooth law the
    error is at rounding level), and for a query ``U(x)`` the partial cell
    ``[x_j, |x|]`` is integrated with the same rule. So ``U`` is accurate to
    rounding for smooth laws; a law with kinks should be given as a
    :class:`TableSpring` (exact). The callable is checked on the grid for
    ``func(0) = 0``, oddness and monotonicity.

    Parameters
    ----------
    func : callable
        ``k_c(x)`` (N) for a float extension ``x`` (m).
    x_max : float
        Largest extension the law must cover (m), > 0 (at least ``Delta/2``).
    n_cells : int
        Number of integration cells (default 256).
    """

    func: Callable[[float], float]
    x_max: float = field(metadata={"unit": "m", "description": "largest extension covered"})
    n_cells: int = 256
    _grid: tuple[float, ...] = field(init=False, repr=False, compare=False)
    _u: tuple[float, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not callable(self.func):
            raise ValueError(f"CallableSpring: parameter func = {self.func!r} must be callable")
        require_positive("CallableSpring", "x_max", self.x_max)
        if not isinstance(self.n_cells, int) or self.n_cells < 1:
            raise ValueError(f"CallableSpring: parameter n_cells = {self.n_cells!r} must be an int >= 1")
        grid = [self.x_max * i / self.n_cells for i in range(self.n_cells + 1)]
        self._check(grid)
        u = [0.0]
        for a, b in zip(grid, grid[1:]):
            u.append(u[-1] + self._quad(a, b))
        object.__setattr__(self, "_grid", tuple(grid))
        object.__setattr__(self, "_u", tuple(u))

    def _check(self, grid: Sequence[float]) -> None:
        f = [float(self.func(x)) for x in grid]
        scale = max(abs(v) for v in f) or 1.0
        if any(not math.isfinite(v) for v in f):
            raise ValueError("CallableSpring: parameter func returns a non-finite force on [0, x_max]")
        if abs(f[0]) > 1e-12 * scale:
            raise ValueError(f"CallableSpring: parameter func must give func(0) = 0, got {f[0]!r}")
        if any(b < a - 1e-12 * scale for a, b in zip(f, f[1:])):
            raise ValueError("CallableSpring: parameter func must be non-decreasing on [0, x_max]")
        odd = max(abs(float(self.func(-x)) + v) for x, v in zip(grid, f))
        if odd > 1e-9 * scale:
            raise ValueError(f"CallableSpring: parameter func must be odd (func(-x) = -func(x)); "
                             f"worst |func(-x) + func(x)| = {odd:.3g} N")

    def _quad(self, a: float, b: float) -> float:
        half, mid = 0.5 * (b - a), 0.5 * (b + a)
        return half * sum(w * float(self.func(mid + half * t)) for t, w in zip(_GL_NODES, _GL_WEIGHTS))

    def force(self, x: float) -> float:
        """``func(x)`` (N)."""
        return float(self.func(x))

    def energy(self, x: float) -> float:
        """``int_0^|x| func(s) ds`` (J), Gauss-Legendre on the precomputed cells."""
        a = abs(x)
        j = min(int(a / self.x_max * self.n_cells), self.n_cells)
        if j >= self.n_cells:
            j = self.n_cells - 1
        xj = self._grid[j]
        return self._u[j] + (self._quad(xj, a) if a > xj else -self._quad(a, xj))


# ----------------------------------------------------------------------------
# eq. 10's discrete update: the one definition, for floats and for arrays
# ----------------------------------------------------------------------------
class ScalarOps:
    """The three array operations :func:`slide` needs, for Python floats.

    ``numpy`` has the same three (``numpy.minimum``, ``numpy.maximum``,
    ``numpy.where``) for arrays, so :func:`slide` runs unchanged on either;
    this class keeps the FMUs' code path free of numpy. ``minimum`` and
    ``maximum`` are the built-ins: they return one of their arguments, and
    NaN when the first is NaN, as numpy's do.
    """

    minimum = staticmethod(min)
    maximum = staticmethod(max)

    @staticmethod
    def where(cond: bool, a: float, b: float) -> float:
        """``a`` if ``cond`` else ``b``."""
        return a if cond else b


def slide(q: Any, p: Any, half: Any, xp: Any = ScalarOps) -> tuple[Any, Any]:
    """One sample of eq. 10, discrete form: the slider ``p`` (m) of an element meets the input ``q`` (m).

    With ``x = q - p`` (m) and ``half = Delta/2`` (m, > 0)::

        e' = clip(x, -Delta/2, Delta/2)
        p' = q - e'    if |x| >= Delta/2   (slider dragged: e' = +-Delta/2 exactly)
        p' = p         otherwise

    Returns ``(p', e')`` (m); NaN input leaves the slider and gives ``e' = NaN``.
    The only definition of the update:
    :class:`FrictionCompensator` calls it per element and sample with floats
    (``xp`` = :class:`ScalarOps`); ``cosim.teleop.identify`` calls it with
    ``xp = numpy`` on whole monotone runs of a path at once. On a monotone run
    the slider moves one way only, so the update from the run's first state
    equals the sample-by-sample one (up to the rounding of ``q - p``).

    Parameters
    ----------
    q, p, half : float or array
        Input, committed slider position and half breakaway distance (m);
        arrays broadcast (numpy rules).
    xp : namespace
        Provides ``minimum``, ``maximum`` and ``where(cond, a, b)``: :class:`ScalarOps`
        (default) or ``numpy``.
    """
    x, lo = q - p, -half
    e = xp.minimum(xp.maximum(x, lo), half)
    return xp.where((x >= half) | (x <= lo), q - e, p), e


def start_extension(q0: Any, half: Any, s: float) -> tuple[Any, Any]:
    """Initial slider ``p(0) = q0 - e(0)`` and extension ``e(0) = s Delta/2`` (m), Theorem I's proof (eq. 16-17).

    ``s`` in [-1, 1] is the ``initial_extension`` parameter (-1: the proof's
    minimum extension); ``q0`` (m) the input there, ``half = Delta/2`` (m).
    Floats or arrays. Returns ``(p, e)``.
    """
    e = s * half
    return q0 - e, e


# ----------------------------------------------------------------------------
# one element of eq. 10 and the compensator parameters
# ----------------------------------------------------------------------------
@dataclass(frozen=True)
class CompensatorElement:
    """One single-state elastic friction model (eq. 10): spring ``k_c(.)`` + slider.

    Parameters
    ----------
    spring : LinearSpring, TableSpring or CallableSpring
        Force-extension law ``k_c(.)`` (Fig. 4b).
    delta : float
        Breakaway distance ``Delta_comp`` (m), >= 0: input travel from
        ``-f_CC`` to ``+f_CC``.
    name : str
        Label used in messages (default "").
    """

    spring: Spring
    delta: float = field(metadata={"unit": "m", "description": "breakaway distance Delta_comp"})
    name: str = ""

    def __post_init__(self) -> None:
        who = f"CompensatorElement {self.name}".strip()
        require_nonnegative(who, "delta", self.delta)
        if not isinstance(self.spring, Spring):
            raise ValueError(f"{who}: parameter spring = {self.spring!r} must be a LinearSpring, "
                             f"TableSpring or CallableSpring")
        if self.delta / 2 > self.spring.x_max:
            raise ValueError(f"{who}: parameter delta = {self.delta!r} m needs the spring law up to "
                             f"delta/2 = {self.delta / 2!r} m, but it ends at x_max = {self.spring.x_max!r} m")

    @classmethod
    def linear(cls, k: float, delta: float, name: str = "") -> CompensatorElement:
        """Element with a linear spring of stiffness ``k`` (N/m); ``f_CC = k delta / 2``."""
        require_nonnegative(f"CompensatorElement {name}".strip(), "k", k)
        return cls(LinearSpring(k), delta, name)

    @classmethod
    def from_f_cc(cls, f_cc: float, delta: float, name: str = "") -> CompensatorElement:
        """Linear element with Coulomb level ``f_cc`` (N): ``k = 2 f_cc / delta``."""
        who = f"CompensatorElement {name}".strip()
        require_nonnegative(who, "f_cc", f_cc)
        require_nonnegative(who, "delta", delta)
        return cls(LinearSpring(2.0 * f_cc / delta if delta > 0 else 0.0), delta, name)

    @property
    def f_cc(self) -> float:
        """Coulomb level ``f_CC = k_c(Delta/2)`` (N)."""
        return self.spring.force(0.5 * self.delta)

    @property
    def active(self) -> bool:
        """False for an element that is off (``Delta = 0`` or ``f_CC = 0``)."""
        return self.delta > 0.0 and self.f_cc > 0.0


@dataclass(frozen=True)
class FrictionCompensatorParams:
    """General compensator (eq. 26): any number of elements.

    Parameters
    ----------
    elements : sequence of CompensatorElement
        The elements, summed (eq. 26). May be empty (compensator off).
    initial_extension : float
        ``s`` in [-1, 1]: initial spring extension ``q(0) - p_i(0) = s Delta_i/2``
        (default -1: minimum extension, Theorem I's proof).
    q0 : float
        Initial actuator position (m) where the sliders are placed.
    """

    elements: tuple[CompensatorElement, ...] = ()
    initial_extension: float = field(default=-1.0, metadata={
        "unit": "1", "description": "initial spring extension q(0)-p(0) as a fraction of Delta/2 (-1: Theorem I)"})
    q0: float = field(default=0.0, metadata={"unit": "m", "description": "initial actuator position"})

    def __post_init__(self) -> None:
        elements = tuple(self.elements)
        for i, el in enumerate(elements):
            if not isinstance(el, CompensatorElement):
                raise ValueError(f"FrictionCompensatorParams: parameter elements[{i}] = {el!r} "
                                 f"must be a CompensatorElement")
        object.__setattr__(self, "elements", elements)
        _check_extension("FrictionCompensatorParams", self.initial_extension)
        require_finite("FrictionCompensatorParams", "q0", self.q0)

    def to_params(self) -> FrictionCompensatorParams:
        """Itself (the common interface with :class:`LinearCompensatorParams`)."""
        return self

    @property
    def f_cc_total(self) -> float:
        """``sum_i f_CCi`` (N) of the active elements, in order: the bound on ``|f_comp|`` (eq. 26)."""
        return sum((el.f_cc for el in self.elements if el.active), 0.0)


def _check_extension(owner: str, s: float) -> None:
    require_finite(owner, "initial_extension", s)
    if not -1.0 <= s <= 1.0:
        raise ValueError(f"{owner}: parameter initial_extension = {s!r} must lie in [-1, 1] "
                         f"(a fraction of Delta/2; -1 is Theorem I's minimum extension)")


def _kfield(default: float, i: int) -> Any:
    return field(default=default, metadata={"unit": "N/m", "description": f"spring stiffness of element {i} (0: off)"})


def _dfield(default: float, i: int) -> Any:
    return field(default=default, metadata={"unit": "m", "description": f"breakaway distance of element {i} (0: off)"})


@dataclass(frozen=True)
class LinearCompensatorParams:
    """Flat parameters of up to four linear elements (the FMU contract; defaults: eq. 28).

    ``f_CCi = k_ci delta_ci / 2``; an element with ``k_ci = 0`` or
    ``delta_ci = 0`` is off. :attr:`n_elements` is the number of elements.
    """

    n_elements: ClassVar[int] = 4

    k_c1: float = _kfield(10000.0, 1)
    delta_c1: float = _dfield(1e-4, 1)
    k_c2: float = _kfield(1000.0, 2)
    delta_c2: float = _dfield(8e-4, 2)
    k_c3: float = _kfield(0.0, 3)
    delta_c3: float = _dfield(0.0, 3)
    k_c4: float = _kfield(0.0, 4)
    delta_c4: float = _dfield(0.0, 4)
    initial_extension: float = field(default=-1.0, metadata={
        "unit": "1", "description": "initial spring extension q(0)-p(0) as a fraction of Delta/2 (-1: Theorem I)"})
    q0: float = field(default=0.0, metadata={"unit": "m", "description": "initial actuator position"})

    def __post_init__(self) -> None:
        for i in range(1, self.n_elements + 1):
            require_nonnegative("LinearCompensatorParams", f"k_c{i}", getattr(self, f"k_c{i}"))
            require_nonnegative("LinearCompensatorParams", f"delta_c{i}", getattr(self, f"delta_c{i}"))
        _check_extension("LinearCompensatorParams", self.initial_extension)
        require_finite("LinearCompensatorParams", "q0", self.q0)

    @classmethod
    def from_elements(cls, values: Mapping[str, float], prefix: str = "") -> LinearCompensatorParams:
        """The elements of a flat mapping ``{prefix + "k_c1": N/m, prefix + "delta_c1": m, ...}``.

        An element whose ``k_ci`` is missing there is off (``k_ci = delta_ci = 0``,
        not eq. 28's default); ``initial_extension`` and ``q0`` keep their defaults.
        """
        args = {}
        for i in range(1, cls.n_elements + 1):
            on = f"{prefix}k_c{i}" in values
            args[f"k_c{i}"] = values[f"{prefix}k_c{i}"] if on else 0.0
            args[f"delta_c{i}"] = values[f"{prefix}delta_c{i}"] if on else 0.0
        return cls(**args)

    def to_params(self) -> FrictionCompensatorParams:
        """The equivalent :class:`FrictionCompensatorParams` (all four elements, off ones included)."""
        els = tuple(CompensatorElement.linear(getattr(self, f"k_c{i}"), getattr(self, f"delta_c{i}"), str(i))
                    for i in range(1, self.n_elements + 1))
        return FrictionCompensatorParams(els, self.initial_extension, self.q0)


def eq28_params(initial_extension: float = -1.0, q0: float = 0.0) -> LinearCompensatorParams:
    """The paper's fitted two-element compensator, eq. 28.

    ``f_CC1 = 0.5 N, Delta_1 = 0.1 mm, k_c1 = 10000 N/m``;
    ``f_CC2 = 0.4 N, Delta_2 = 0.8 mm, k_c2 = 1000 N/m``.
    """
    return LinearCompensatorParams(10000.0, 1e-4, 1000.0, 8e-4, 0.0, 0.0, 0.0, 0.0, initial_extension, q0)


def eq28_compensator(initial_extension: float = -1.0, q0: float = 0.0) -> FrictionCompensator:
    """A :class:`FrictionCompensator` with the parameters of eq. 28."""
    return FrictionCompensator(eq28_params(initial_extension, q0))


# ----------------------------------------------------------------------------
# the block
# ----------------------------------------------------------------------------
class FrictionCompensator(Block):
    """Multiple single-state elastic friction compensator (eq. 10, 26), discrete form.

    Input ``q`` (m, actuator position); outputs ``f_comp`` (N, added to the
    actuator command, eq. 9) and ``E = int f_comp dq`` (J, work done on the
    actuator). Direct feed-through: both outputs are evaluated at the
    *current* input with the slider update of the current sample applied to
    the committed sliders (``p_i'``); :meth:`step` commits ``p_i = p_i'``. A
    co-simulation master that sets ``q_k`` and reads ``f_comp`` sees
    ``f_k = sum_i k_ci(q_k - p_ik)``. Time does not enter (the model is
    rate independent): ``dt`` is only checked.

    Energy: ``E = sum_i [f_CCi D(p_i) + U_i(q - p_i) - U_i(q(0) - p_i(0))]``
    with ``D(p_i) = sum_k |p_ik - p_i,k-1|`` (eq. 12, 16), i.e. per sample
    ``E += sum_i [U_i(e_ik) - U_i(e_i,k-1)] + sum_i f_CCi |p_ik - p_i,k-1|``.
    This is the *exact* work ``int f_comp dq`` of continuous eq. 10 along
    the straight input path from ``q_{k-1}`` to ``q_k``: on a monotone path
    (say increasing) the extension ``e = q - p`` first grows with ``p``
    fixed, the force being ``k_c(e)`` and the work ``U(e_end) - U(e_{k-1})``;
    if ``e`` reaches ``Delta/2`` the slider is dragged with ``e = Delta/2``
    fixed, the force is ``k_c(Delta/2) = f_CC`` and ``dq = dp``, giving work
    ``f_CC |p_k - p_{k-1}|`` with no change of ``U``. The continuous path
    ends in exactly the state of the discrete update (``p_k = q_k - Delta/2``
    if ``q_k - p_{k-1} >= Delta/2``, else ``p_k = p_{k-1}``), so the sum of
    the two parts is the formula above, for each element independently.
    (It is not the ZOH work ``f_{k-1} (q_k - q_{k-1})`` a master computes
    from held samples; the difference is the coupling's own energy.)

    One evaluation serves the outputs, the step and the inspection
    properties (:meth:`_evaluate`: eq. 10's update of every element, the
    slide work, ``f_comp`` and ``E`` in one pass), memoised for the current
    input and committed state. A :class:`LinearSpring`'s ``k x`` and
    ``k x^2 / 2`` are evaluated there with its stiffness as a plain float,
    any other spring through its ``force`` and ``energy``; the element sums
    are left-to-right additions from 0.0, on every Python version.

    Parameters
    ----------
    params : FrictionCompensatorParams or LinearCompensatorParams
        Default: eq. 28 (:class:`LinearCompensatorParams` defaults).
    """

    input_names = ("q",)
    output_names = ("f_comp", "E")
    feedthrough = {"f_comp": ("q",), "E": ("q",)}
    port_info: ClassVar[dict[str, tuple[str, str]]] = {
        "q": ("m", "actuator position q1 (compensator input)"),
        "f_comp": ("N", "compensator force added to the actuator command, sum_i k_ci(q-p_i) (eq. 10, 26)"),
        "E": ("J", "work done by the compensator on the actuator, int f_comp dq"),
    }

    def __init__(self, params: FrictionCompensatorParams | LinearCompensatorParams | None = None) -> None:
        super().__init__()
        self.params = params if params is not None else LinearCompensatorParams()
        if not isinstance(self.params, (FrictionCompensatorParams, LinearCompensatorParams)):
            raise ValueError(f"FrictionCompensator: params = {self.params!r} must be "
                             f"FrictionCompensatorParams or LinearCompensatorParams")
        self._elements = tuple(el for el in self.params.to_params().elements if el.active)
        self._consts = tuple(_element_constants(el) for el in self._elements)
        self.reset(self.params.q0)

    # -- state -------------------------------------------------------------
    def reset(self, q0: float) -> None:
        """Place the sliders for an actuator at ``q0`` (m); zero the energy.

        ``p_i = q0 - s Delta_i/2`` with ``s = params.initial_extension``. The
        FMU wrapper may call this at the end of initialisation with the then
        connected ``q``.
        """
        require_finite("FrictionCompensator.reset", "q0", q0)
        s = self.params.initial_extension
        self._u["q"] = float(q0)
        self._q = float(q0)
        start = [start_extension(q0, 0.5 * el.delta, s) for el in self._elements]
        self._p = [p for p, _ in start]
        self._e = [e for _, e in start]
        self._W = 0.0
        self._U0 = 0.0
        self._memo: list | None = None   # see _evaluate
        self._U0 = self._evaluate()[6]   # the springs' energy at the initial extensions
        self._memo = None

    def _state_attrs(self) -> tuple[str, ...]:
        return ("_u", "_q", "_p", "_e", "_W", "_U0")

    @property
    def elements(self) -> tuple[CompensatorElement, ...]:
        """The active elements (off ones dropped), in order."""
        return self._elements

    # -- feed-through evaluation -----------------------------------------
    def _evaluate(self) -> list:
        """Eq. 10 and eq. 26 at the current input ``q``, from the committed state.

        Returns ``[q, p', e', W', f_comp, E, U]``: the input (the float object
        itself), the slider positions ``p_i'`` and extensions ``e_i'`` (m)
        after the discrete update of every element (a dragged slider puts the
        extension at exactly ``+-Delta_i/2``; an unchanged input keeps the
        committed extensions bit for bit), the slide work ``W' = W + sum_i
        f_CCi |p_i' - p_i|``, ``f_comp = sum_i k_ci(e_i')`` (N), ``E = W' + U
        - U_0`` (J) and the springs' energy ``U = sum_i U_i(e_i')`` (J).
        Memoised for the current input object and committed state (a master
        reads the outputs several times per sample); every change of the
        committed state (:meth:`_advance`, :meth:`reset`, :meth:`set_state`)
        drops the memo.
        """
        q = self._u["q"]
        memo = self._memo
        if memo is not None and memo[0] is q:
            return memo
        moved = q != self._q
        ps, es = [], []
        w, f, U = self._W, 0.0, 0.0
        for (half, f_cc, k, half_k, spring), p, e in zip(self._consts, self._p, self._e):
            p1, e1 = slide(q, p, half) if moved else (p, e)   # eq. 10: |e| <= Delta/2
            w += f_cc * abs(p1 - p)
            ps.append(p1)
            es.append(e1)
            if spring is None:              # LinearSpring: k x, k x^2 / 2
                f += k * e1
                U += half_k * e1 * e1
            else:
                f += spring.force(e1)
                U += spring.energy(e1)
        memo = [q, ps, es, w, f, w + U - self._U0, U]
        self._memo = memo
        return memo

    def _output_values(self) -> tuple[float, float]:
        """``(f_comp, E)`` at the current input (:meth:`_evaluate`, its memo looked up here
        first: a master reads the outputs right after each step, which kept it)."""
        memo = self._memo
        if memo is None or memo[0] is not self._u["q"]:
            memo = self._evaluate()
        return memo[4], memo[5]

    @property
    def slider_positions(self) -> tuple[float, ...]:
        """Slider positions ``p_i'`` (m) of the active elements at the current input."""
        return tuple(self._evaluate()[1])

    @property
    def extensions(self) -> tuple[float, ...]:
        """Spring extensions ``q - p_i'`` (m) of the active elements."""
        return tuple(self._evaluate()[2])

    @property
    def slide_work(self) -> float:
        """Slider part of ``E``: ``sum_i f_CCi D(p_i)`` (J), never decreasing."""
        return self._evaluate()[3]

    @property
    def spring_energy(self) -> float:
        """Energy stored in the springs, ``sum_i U_i(q - p_i')`` (J)."""
        return self._evaluate()[6]

    @property
    def f_cc_total(self) -> float:
        """``sum_i f_CCi`` (N): the bound on ``|f_comp|``."""
        return self.params.to_params().f_cc_total

    # -- time --------------------------------------------------------------
    def _advance(self, dt: float) -> None:
        """Commit the evaluation of the current input (:meth:`_evaluate`).

        At the committed input every slider stays (``q == q_prev``) and the
        slide work gains ``f_CC |p - p| = +0.0`` per element, which leaves
        ``W`` unchanged unless it is ``-0.0``: so the memo, the evaluation of
        the input just committed, is also that of the new committed state and
        is kept (dropped when ``W`` is ``-0.0``).
        """
        memo = self._evaluate()
        self._q, self._p, self._e, self._W = memo[0], memo[1], memo[2], memo[3]
        if not (self._W != 0.0 or math.copysign(1.0, self._W) > 0.0):
            self._memo = None

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore a state returned by :meth:`get_state` (and drop the memo)."""
        super().set_state(state)
        self._memo = None


def _element_constants(el: CompensatorElement) -> tuple:
    """``(Delta/2, f_CC, k, k/2, spring)`` of an element for :meth:`FrictionCompensator._evaluate`:
    a :class:`LinearSpring` (exact type: a subclass may redefine its law) as the plain
    floats ``k``, ``k/2`` (N/m) with ``spring`` None; any other spring as itself."""
    if type(el.spring) is LinearSpring:
        return 0.5 * el.delta, el.f_cc, el.spring.k, 0.5 * el.spring.k, None
    return 0.5 * el.delta, el.f_cc, 0.0, 0.0, el.spring
