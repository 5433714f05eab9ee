"""``cosim identify``: fit single-state elastic friction elements to a measured force-displacement loop.

Section IV.B of Mahvash & Okamura (2007): the slave joint is moved slowly back
and forth with no compensation, the actuator force ``f`` (N) is recorded
against the actuator displacement ``q`` (m), and a multiple single-state
elastic compensator (eq. 26) with linear springs is fitted to the loop
under the passivity constraints of Theorem I / section III.D:

* each element's Coulomb level ``f_CCi`` is at most the friction it cancels
  (``sum_i f_CCi <= F`` for one level ``F``, or ``f_CCi <= F_i`` per surface);
* the model loop's area (the work ``int f dq`` along the measured path) is
  at most the measured one.

The model loop (eq. 10, discrete form; eq. 26)
----------------------------------------------
Element ``i`` is a linear spring ``k_ci`` in series with a slider at ``p_i``;
its extension ``e_i = q - p_i`` is confined to ``[-Delta_i/2, Delta_i/2]``,
``Delta_i`` being the breakaway distance (the input travel from ``-f_CCi``
to ``+f_CCi`` after a reversal). At each sample::

    p_k = p_{k-1}              if |q_k - p_{k-1}| <  Delta/2
    p_k = q_k -+ Delta/2       if |q_k - p_{k-1}| >= Delta/2   (slider dragged)

and ``f_k = sum_i k_ci (q_k - p_ik)`` with ``f_CCi = k_ci Delta_i / 2``
(eq. 10: ``f_CC = k_c(Delta_comp/2)``). This is a stop/play operator per
element (a Prandtl-Ishlinskii model). The update and the initial state
``q(0) - p_i(0) = s Delta_i/2`` (``s``: the FMU's ``initial_extension``) are
not written here: :func:`model_extensions` calls the model's own
:func:`teleop_models.compensator.slide` and
:func:`~teleop_models.compensator.start_extension`, the functions the
``FrictionCompensator`` FMU steps with, on whole monotone runs of the path at
once (numpy); ``tests/test_identify.py`` holds the two together to 1e-9 N.

The FMU's parameters ``delta_ci`` *are* the paper's ``Delta_comp,i`` (the full
breakaway distance, not the half ``Delta/2``): eq. 28's
``Delta_comp1 = 0.1 mm`` is ``delta_c1 = 1e-4`` m, and
``f_CC1 = k_c1 delta_c1 / 2 = 10000 N/m x 0.05 mm = 0.5 N``.

The fit
-------
The force of element ``i`` is ``f_CCi s_i(Delta_i)``, ``s_i in [-1, 1]`` the
normalised play output, so for fixed breakaway distances the model is linear
in the Coulomb levels and a constant force offset ``c`` (a bias such as
gravity; it adds no loop area on a closed path), and both constraints are
linear. The Coulomb levels are solved as a small constrained least-squares
problem (SLSQP, exact), and the breakaway distances by a grid search in
``log Delta`` refined with bounded Nelder-Mead (variable projection).

Residuals are counted from the first reversal to the last; the model starts
at the first sample as if the joint had last moved against the first
motion, and every ``Delta_i`` is bounded by the travel before the first
reversal, so every element is saturated at the window's start whatever the
true initial state.
"""

from __future__ import annotations

import csv
import io
import itertools
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np
from teleop_models.compensator import CompensatorElement, LinearCompensatorParams, slide, start_extension

__all__ = ["LoopData", "Element", "FitResult", "IdentifyError", "read_loop", "reversals",
           "model_extensions", "model_force", "loop_work", "coulomb_level", "fit_loop",
           "parameter_overrides", "compensator_force_fmu",
           "MAX_ELEMENTS"]

#: Elements the ``FrictionCompensator`` FMU has (``k_c1``..``k_c4``).
MAX_ELEMENTS = LinearCompensatorParams.n_elements


class IdentifyError(ValueError):
    """Bad input to the identification (file, column, too few reversals, N); CLI exit 2."""


# --------------------------------------------------------------------------- data
@dataclass(frozen=True)
class LoopData:
    """A measured force-displacement loop.

    Attributes
    ----------
    q : ndarray
        Displacement (m), one sample per row.
    f : ndarray
        Force (N) applied by the actuator, positive in +q.
    source : str
        Where it came from (file name), for messages.
    """

    q: np.ndarray
    f: np.ndarray
    source: str = ""


#: Largest displacement (m) and force (N) a loop file may hold; beyond it the fit's sums of
#: squares would overflow a double long before any physical loop reaches it.
LOOP_LIMIT = 1e6


def _csv_rows(p: Path) -> list[list[str]]:
    """The rows of the CSV file ``p``; IdentifyError naming the line of bytes that are not
    UTF-8 text or not CSV (a NUL, a field beyond the csv module's limit)."""
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise IdentifyError(f"{p}: cannot read it: {exc.strerror}") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw[:exc.start].count(b"\n") + 1
        raise IdentifyError(f"{p}: line {line}: not UTF-8 text ({exc.reason} at byte {exc.start}); "
                            "give a CSV text file") from None
    reader = csv.reader(io.StringIO(text, newline=""))
    try:
        return list(reader)
    except csv.Error as exc:
        raise IdentifyError(f"{p}: line {reader.line_num}: not CSV ({exc}); give a CSV text "
                            "file") from None


def read_loop(path: str | Path, x_column: str = "joint.q1", f_column: str = "controller.f_s") -> LoopData:
    """Read displacement and force columns from a CSV file with a header row.

    Parameters
    ----------
    path : path-like
        A CSV file, e.g. the ``results.csv`` of ``cosim run identification``.
    x_column, f_column : str
        Header names of the displacement (m) and force (N) columns.

    Raises
    ------
    IdentifyError
        Missing file, bytes that are not UTF-8 CSV text (line named), missing
        column (with a did-you-mean among the header names), a non-numeric
        cell, a value beyond :data:`LOOP_LIMIT`, or fewer than 3 rows.
    """
    from cosim.engine.structure.topology import did_you_mean
    p = Path(path)
    if not p.is_file():
        raise IdentifyError(f"{p}: no such file (give the CSV of a force-displacement loop, e.g. "
                            f"results.csv of 'cosim run identification')")
    rows = _csv_rows(p)
    header = [h.strip() for h in rows[0]] if rows else []
    cols = []
    for role, name in (("--x-column", x_column), ("--f-column", f_column)):
        if name not in header:
            hint = did_you_mean(name, header)
            raise IdentifyError(f"{p}: no column {name!r} ({role}); columns: {', '.join(header)}"
                                + (f" ({hint})" if hint else ""))
        cols.append(header.index(name))
    data = []
    for line, row in enumerate(rows[1:], start=2):
        try:
            data.append([float(row[c]) for c in cols])
        except (ValueError, IndexError):
            raise IdentifyError(f"{p}: line {line}: columns {x_column!r}, {f_column!r} must be numbers, "
                                f"got {row!r}") from None
    if len(data) < 3:
        raise IdentifyError(f"{p}: {len(data)} data rows; a loop needs many more")
    arr = np.asarray(data, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise IdentifyError(f"{p}: columns {x_column!r}, {f_column!r} contain non-finite values")
    beyond = np.flatnonzero(np.any(np.abs(arr) > LOOP_LIMIT, axis=1))
    if beyond.size:
        raise IdentifyError(f"{p}: line {beyond[0] + 2}: {x_column!r} = {arr[beyond[0], 0]:.6g}, "
                            f"{f_column!r} = {arr[beyond[0], 1]:.6g}: beyond +-{LOOP_LIMIT:g} (m, N); "
                            "give the loop in metres and newtons")
    return LoopData(arr[:, 0].copy(), arr[:, 1].copy(), str(p))


def reversals(q: np.ndarray, tol: float | None = None) -> np.ndarray:
    """Indices where the motion reverses (the first sample reaching each extremum).

    A reversal is recorded once ``q`` has retreated from the running extremum
    by more than ``tol`` (m), so noise smaller than ``tol`` does not count.

    Parameters
    ----------
    q : ndarray
        Displacement (m).
    tol : float, optional
        Hysteresis (m); default 1e-3 of the displacement span.
    """
    q = np.asarray(q, dtype=float)
    span = float(np.ptp(q)) if q.size else 0.0
    tol = 1e-3 * span if tol is None else float(tol)
    out: list[int] = []
    direction, ext = 0, 0
    for k in range(1, q.size):
        if direction == 0:
            if abs(q[k] - q[0]) > tol:
                direction = 1 if q[k] > q[0] else -1
                ext = k
            continue
        if (q[k] - q[ext]) * direction > 0:
            ext = k
        elif (q[ext] - q[k]) * direction > tol:
            out.append(ext)
            direction, ext = -direction, k
    return np.asarray(out, dtype=int)


# --------------------------------------------------------------------------- model (eq. 10, 26)
def model_extensions(q: np.ndarray, deltas: Sequence[float], initial_extension: float = -1.0) -> np.ndarray:
    """Spring extensions ``e_i = q - p_i`` (m) of play elements along a path (eq. 10, discrete form).

    Parameters
    ----------
    q : ndarray, shape (n,)
        Input displacement (m), sample by sample.
    deltas : sequence of float
        Breakaway distances ``Delta_i`` (m, the full distance: ``|e_i| <= Delta_i/2``).
        An element with ``Delta_i = 0`` is off (extension 0).
    initial_extension : float
        ``s`` in [-1, 1]: ``e_i(0) = s Delta_i / 2`` (the FMU's parameter).

    Returns
    -------
    ndarray, shape (n, len(deltas))
        The extensions. A dragged slider gives ``e = +-Delta/2`` exactly.

    Notes
    -----
    Vectorised over monotone runs of ``q``: on a run the slider moves one way
    only, so the model's update :func:`~teleop_models.compensator.slide`
    applied to the run's samples from the slider position at its start gives
    every sample's extension, and its last slider position is the next run's
    start.
    """
    q = np.asarray(q, dtype=float)
    half = 0.5 * np.asarray(deltas, dtype=float)
    e = np.zeros((q.size, half.size))
    if q.size == 0:
        return e
    p, e[:] = start_extension(q[0], half, initial_extension)   # kept until the first move
    for a, b in _runs(q):
        ps, e[a:b] = slide(q[a:b, None], p, half, np)
        p = ps[-1]
    e[:, ~(half > 0.0)] = 0.0
    return e


def _runs(q: np.ndarray) -> list[tuple[int, int]]:
    """Monotone runs ``(a, b)`` (samples ``a..b-1``) covering samples 1..n-1 (samples with dq = 0 join a run).

    Leading samples with ``q`` unchanged keep the initial state (the FMU's
    ``q == q_prev`` rule) and belong to no run.
    """
    sign = np.sign(np.diff(q))
    nz = np.flatnonzero(sign)
    if nz.size == 0:
        return []
    s = sign[nz]
    cuts = nz[np.flatnonzero(s[1:] != s[:-1]) + 1]
    starts = np.concatenate(([nz[0]], cuts)) + 1
    ends = np.concatenate((cuts + 1, [q.size]))
    return [(int(a), int(b)) for a, b in zip(starts, ends)]


def model_force(q: np.ndarray, k: Sequence[float], deltas: Sequence[float],
                initial_extension: float = -1.0) -> np.ndarray:
    """Compensator force ``f_comp = sum_i k_ci (q - p_i)`` (N) along ``q`` (eq. 10, 26).

    Parameters
    ----------
    q : ndarray
        Input displacement (m).
    k : sequence of float
        Spring stiffnesses ``k_ci`` (N/m).
    deltas : sequence of float
        Breakaway distances ``Delta_i`` (m); ``f_CCi = k_ci Delta_i / 2``.
    initial_extension : float
        As in :func:`model_extensions`.
    """
    k = np.asarray(k, dtype=float)
    e = model_extensions(q, deltas, initial_extension)
    f = np.zeros(e.shape[0])
    for i in range(k.size):       # summed element by element, in order, like the FMU
        f = f + k[i] * e[:, i]
    return f


def loop_work(q: np.ndarray, f: np.ndarray) -> float:
    """Work ``int f dq`` (J) along the sampled path (trapezoidal rule).

    On a closed path this is the loop's area, the energy a force-displacement
    loop dissipates (positive for a clockwise loop in (q, f)).
    """
    q, f = np.asarray(q, dtype=float), np.asarray(f, dtype=float)
    return float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(q)))


def coulomb_level(q: np.ndarray, f: np.ndarray, rev: np.ndarray) -> tuple[float, float]:
    """The loop's Coulomb level and offset (N) from the ends of its long strokes.

    Strokes between consecutive reversals at least half as long as the
    longest one are used; on each, the samples of the last 10 % of its travel
    (where every element with ``Delta`` below 90 % of the stroke is
    saturated). Level = (mean force of rising strokes - mean of falling
    ones) / 2, offset = their mean. An unsaturated stroke gives a lower
    level, the conservative side for passivity.
    """
    ends = np.concatenate((rev, [q.size - 1]))
    strokes = [(a, b) for a, b in zip(ends[:-1], ends[1:]) if b > a]
    travel = np.array([abs(q[b] - q[a]) for a, b in strokes])
    ups, downs = [], []
    for (a, b), L in zip(strokes, travel):
        if L < 0.5 * travel.max():
            continue
        sel = np.arange(a, b + 1)
        done = np.abs(q[sel] - q[a])
        tail = f[sel[(done >= 0.9 * L) & (np.arange(sel.size) > 0)]]
        (ups if q[b] > q[a] else downs).append(float(np.mean(tail)))
    if not ups or not downs:
        raise IdentifyError("the loop needs long strokes in both directions to find its Coulomb level")
    up, down = float(np.mean(ups)), float(np.mean(downs))
    return 0.5 * (up - down), 0.5 * (up + down)


# --------------------------------------------------------------------------- fit
@dataclass(frozen=True)
class Element:
    """One fitted linear element (eq. 10).

    Attributes
    ----------
    k : float
        Spring stiffness ``k_ci`` (N/m).
    delta : float
        Breakaway distance ``Delta_comp,i`` (m), the FMU's ``delta_ci``.
    """

    k: float
    delta: float

    @property
    def f_cc(self) -> float:
        """Coulomb level ``f_CCi = k_ci Delta_i / 2`` (N), the model's :attr:`CompensatorElement.f_cc`."""
        return CompensatorElement.linear(self.k, self.delta).f_cc


@dataclass(frozen=True)
class FitResult:
    """The identified compensator and how well it fits.

    Attributes
    ----------
    elements : tuple of Element
        Sorted by breakaway distance.
    offset : float
        Constant force offset of the loop (N); not a compensator parameter.
    friction : tuple of float
        The Coulomb bound(s) used (N): one total, or one per element.
    friction_measured : float
        The loop's Coulomb level (N), :func:`coulomb_level`.
    area_measured, area_model : float
        ``int f dq`` (J) over the fit window for the measured and the model force.
    rms : float
        RMS force residual over the window (N), weighted by displacement.
    window : tuple of int
        First and last sample of the fit window (first and last reversal).
    n_reversals : int
    """

    elements: tuple[Element, ...]
    offset: float
    friction: tuple[float, ...]
    friction_measured: float
    area_measured: float
    area_model: float
    rms: float
    window: tuple[int, int]
    n_reversals: int
    initial_extension: float = field(default=-1.0)

    @property
    def f_cc_total(self) -> float:
        """``sum_i f_CCi`` (N)."""
        return sum(el.f_cc for el in self.elements)

    @property
    def area_ratio(self) -> float:
        """Model area / measured area (<= 1: the passivity constraint)."""
        return self.area_model / self.area_measured

    def to_dict(self) -> dict:
        """JSON-ready summary (SI units)."""
        return {"elements": [{"k_c": el.k, "delta_c": el.delta, "f_cc": el.f_cc} for el in self.elements],
                "f_cc_total": self.f_cc_total, "offset": self.offset, "friction_bound": list(self.friction),
                "friction_measured": self.friction_measured, "area_measured": self.area_measured,
                "area_model": self.area_model, "area_ratio": self.area_ratio, "rms": self.rms,
                "window": list(self.window), "n_reversals": self.n_reversals}


@dataclass(frozen=True)
class _Problem:
    """The fit's fixed data: windowed samples, constraints, Delta bounds."""

    q: np.ndarray
    f: np.ndarray
    a: int
    b: int
    s0: float
    friction: tuple[float, ...]
    area: float
    log_lo: float
    log_hi: float
    sw: np.ndarray     # sqrt of each window sample's weight (m^0.5)


def fit_loop(q: np.ndarray, f: np.ndarray, n_elements: int = 2, friction: Sequence[float] | None = None,
             min_delta: float = 1e-6, grid: int | None = None) -> FitResult:
    """Fit ``n_elements`` linear single-state elastic elements (eq. 10, 26) to a loop.

    Parameters
    ----------
    q, f : ndarray
        Displacement (m) and actuator force (N) samples.
    n_elements : int
        Number of elements, 1..4 (the FMU has four).
    friction : sequence of float, optional
        One value: bound on ``sum f_CCi`` (N). ``n_elements`` values: bound
        on each ``f_CCi`` (per friction surface), elements sorted by
        breakaway distance. Default: the loop's measured Coulomb level.
    min_delta : float
        Smallest breakaway distance (m), > 0 (Theorem I wants it at least the
        displacement lag of the surface the element cancels).
    grid : int, optional
        Grid points per ``log Delta`` axis of the initial search.

    Returns
    -------
    FitResult

    Raises
    ------
    IdentifyError
        ``n_elements`` out of range, fewer than 3 reversals, bad bounds.
    """
    prob, level = _problem(q, f, n_elements, friction, min_delta)
    g = grid or {1: 40, 2: 24, 3: 12}.get(n_elements, 8)
    logd = _search(prob, n_elements, g)
    logd = _refine(prob, logd)
    deltas = np.sort(np.exp(logd))
    x, c, res = _levels(prob, deltas)
    els = tuple(Element(float(2.0 * xi / d), float(d)) for xi, d in zip(x, deltas))
    fm = model_force(prob.q, [e.k for e in els], deltas, prob.s0) + c
    a, b = prob.a, prob.b
    return FitResult(els, float(c), prob.friction, level, prob.area, loop_work(q[a:b + 1], fm[a:b + 1]),
                     float(np.sqrt(res / np.sum(prob.sw ** 2))), (a, b), len(reversals(q)), prob.s0)


def _problem(q, f, n, friction, min_delta) -> tuple[_Problem, float]:
    q, f = np.asarray(q, dtype=float), np.asarray(f, dtype=float)
    if not isinstance(n, (int, np.integer)) or not 1 <= n <= MAX_ELEMENTS:
        raise IdentifyError(f"--elements {n}: give 1 to {MAX_ELEMENTS} elements (the FrictionCompensator "
                            f"FMU has k_c1..k_c{MAX_ELEMENTS})")
    rev = reversals(q)
    if rev.size < 3:
        raise IdentifyError(f"the loop has {rev.size} reversal(s); at least 3 are needed (one stroke each "
                            f"way between reversals): move the joint back and forth more")
    level, _ = coulomb_level(q, f, rev)
    bound = (level,) if friction is None else tuple(float(v) for v in friction)
    if len(bound) not in (1, n) or any(not np.isfinite(v) or v <= 0 for v in bound):
        raise IdentifyError(f"--friction {','.join(map(str, bound))}: give one total Coulomb level or "
                            f"{n} per-element levels, each > 0 N")
    first = float(abs(q[rev[0]] - q[0]))
    if not min_delta > 0 or min_delta >= first:
        raise IdentifyError(f"--min-delta {min_delta}: must be > 0 and below the first stroke's "
                            f"travel {first:.4g} m")
    a, b = int(rev[0]), int(rev[-1])
    s0 = -1.0 if q[rev[0]] > q[0] else 1.0
    prob = _Problem(q, f, a, b, s0, bound, loop_work(q[a:b + 1], f[a:b + 1]),
                    float(np.log(min_delta)), float(np.log(first)), np.sqrt(_weights(q[a:b + 1])))
    return prob, level


def _weights(q: np.ndarray) -> np.ndarray:
    """Displacement each sample covers (m): half the travel to each neighbour.

    A rate-independent loop is a curve in the (q, f) plane, so residuals are
    weighted by displacement, not time: samples where the joint sticks (the
    force changes at constant q, a vertical segment) carry no weight, and a
    slow stretch of the path counts no more than a fast one.
    """
    d = np.abs(np.diff(q))
    w = np.zeros(q.size)
    w[:-1] += 0.5 * d
    w[1:] += 0.5 * d
    return w


def _basis(prob: _Problem, deltas: np.ndarray) -> np.ndarray:
    """Normalised element forces ``s_i = e_i / (Delta_i/2)`` on the window, shape (m, len)."""
    e = model_extensions(prob.q, deltas, prob.s0)[prob.a:prob.b + 1]
    return e / (0.5 * np.asarray(deltas))


def _levels(prob: _Problem, deltas: np.ndarray, S: np.ndarray | None = None):
    """Coulomb levels ``f_CCi`` (N), offset (N) and weighted squared residual (N^2 m) for fixed ``Delta_i``."""
    from scipy.optimize import minimize
    S = _basis(prob, deltas) if S is None else S
    qw = prob.q[prob.a:prob.b + 1]
    fw = prob.sw * prob.f[prob.a:prob.b + 1]
    n = S.shape[1]
    B = prob.sw[:, None] * np.column_stack((S, np.ones(S.shape[0])))
    G, h, ff = B.T @ B, B.T @ fw, float(fw @ fw)
    w = np.array([loop_work(qw, S[:, i]) for i in range(n)] + [float(qw[-1] - qw[0])])
    cap = _area_cap(prob)
    cons = [{"type": "ineq", "fun": lambda z: cap - w @ z, "jac": lambda z: -w}]
    if len(prob.friction) == 1:
        ones = np.r_[np.ones(n), 0.0]
        cons.append({"type": "ineq", "fun": lambda z: prob.friction[0] - ones @ z, "jac": lambda z: -ones})
    hi = prob.friction if len(prob.friction) == n else (prob.friction[0],) * n
    bounds = [(0.0, v) for v in hi] + [(None, None)]
    z0 = np.r_[np.full(n, 0.5 * min(hi) / n), 0.0]
    scale = max(ff, 1e-300)
    r = minimize(lambda z: (z @ G @ z - 2 * h @ z + ff) / scale, z0,
                 jac=lambda z: (2 * G @ z - 2 * h) / scale, method="SLSQP", bounds=bounds,
                 constraints=cons, options={"ftol": 1e-14, "maxiter": 200})
    z = _feasible(r.x.copy(), n, hi, prob, w)
    return z[:n], float(z[n]), max(float(z @ G @ z - 2 * h @ z + ff), 0.0)


def _feasible(z: np.ndarray, n: int, hi: Sequence[float], prob: _Problem, w: np.ndarray) -> np.ndarray:
    """Pull SLSQP's answer exactly inside the constraints (it may overshoot by its tolerance)."""
    z[:n] = np.clip(z[:n], 0.0, hi)
    if len(prob.friction) == 1 and z[:n].sum() > prob.friction[0]:
        z[:n] *= prob.friction[0] / z[:n].sum()
    room = _area_cap(prob) - w[n] * z[n]
    work = float(w[:n] @ z[:n])
    if work > room:
        z[:n] *= max(room, 0.0) / work
    return z


def _area_cap(prob: _Problem) -> float:
    """The area bound (J), 1e-10 relative inside the measured area so that rounding in the
    recomputed model area cannot put it above."""
    return prob.area - 1e-10 * abs(prob.area)


def _search(prob: _Problem, n: int, g: int) -> np.ndarray:
    """Best ``log Delta`` combination (non-decreasing) on a ``g``-point grid."""
    grid = np.linspace(prob.log_lo, prob.log_hi, g)
    S_all = _basis(prob, np.exp(grid))
    best, best_res = None, np.inf
    for combo in itertools.combinations_with_replacement(range(g), n):
        res = _levels(prob, np.exp(grid[list(combo)]), S_all[:, list(combo)])[2]
        if res < best_res:
            best, best_res = grid[list(combo)], res
    return np.asarray(best)


def _refine(prob: _Problem, logd: np.ndarray) -> np.ndarray:
    """Bounded Nelder-Mead on ``log Delta`` from the grid's best point."""
    from scipy.optimize import minimize
    bounds = [(prob.log_lo, prob.log_hi)] * logd.size
    step = (prob.log_hi - prob.log_lo) / 20
    simplex = np.vstack([logd] + [logd + step * np.eye(logd.size)[i] for i in range(logd.size)])
    simplex = np.clip(simplex, prob.log_lo, prob.log_hi)
    r = minimize(lambda x: _levels(prob, np.exp(x))[2], logd, method="Nelder-Mead", bounds=bounds,
                 options={"initial_simplex": simplex, "xatol": 1e-4, "fatol": 1e-12, "maxiter": 400})
    return r.x if r.fun <= _levels(prob, np.exp(logd))[2] else logd


# --------------------------------------------------------------------------- outputs
def parameter_overrides(result: FitResult, component: str = "compensator") -> dict:
    """Topology parameter overrides ``{component: {"k_c1": ..., "delta_c1": ..., ...}}`` (SI).

    Unused elements up to :data:`MAX_ELEMENTS` are switched off (``k = 0``,
    ``delta = 0``), so the overrides replace the FMU's eq. 28 defaults fully.
    """
    params: dict[str, float] = {}
    for i in range(MAX_ELEMENTS):
        el = result.elements[i] if i < len(result.elements) else Element(0.0, 0.0)
        params[f"k_c{i + 1}"] = float(el.k)
        params[f"delta_c{i + 1}"] = float(el.delta)
    return {component: params}


def compensator_force_fmu(q: np.ndarray, parameters: dict | None = None, fmu: str | Path | None = None,
                          step: float = 1e-3) -> np.ndarray:
    """Drive the ``FrictionCompensator`` FMU with ``q`` (m) through fmpy; its ``f_comp`` (N) per sample.

    At each sample the input ``q_k`` is set, ``f_comp`` read (direct
    feed-through), then ``fmi2DoStep`` commits the sliders. ``q0`` is set to
    ``q[0]`` unless given in ``parameters``.

    Parameters
    ----------
    q : ndarray
        Input path (m).
    parameters : dict, optional
        FMU parameters (``k_c1``, ``delta_c1``, ..., ``initial_extension``).
    fmu : path-like, optional
        The ``.fmu``; default the built-in one (:func:`cosim.teleop.builtin.fmu_path`).
    step : float
        Communication step (s); the model is rate independent.
    """
    from cosim.teleop.builtin import fmu_path
    from cosim.engine.fmi.slave import FMUSlave
    q = np.asarray(q, dtype=float)
    values = {"q0": float(q[0]), **(parameters or {})}
    slave = FMUSlave("compensator", fmu if fmu is not None else fmu_path("FrictionCompensator"))
    out = np.empty(q.size)
    try:
        slave.instantiate()
        slave.setup_experiment(0.0, None)
        slave.set_start_values(values)
        slave.enter_initialization()
        slave.set_value("q", float(q[0]))
        slave.exit_initialization()
        for k, qk in enumerate(q):
            slave.set_value("q", float(qk))
            out[k] = slave.get_value("f_comp")
            slave.do_step(k * step, step)
        slave.terminate()
    finally:
        slave.free()
    return out
