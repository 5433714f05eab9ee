"""PNG plots of a run: the recorded variables (results.csv) and the energies (energy.csv).

Drawn with matplotlib's object API on the Agg canvas (no pyplot, no global
backend switch, no display needed). The readers tolerate a truncated last
line, so the partial results of a failed run plot too.

File formats (written by :mod:`cosim.engine.observer.observers`):

* ``results.csv``: header ``time,comp.var,...``; time in s, SI values.
* ``energy.csv``: header ``time`` then, per bond ``B``: ``B.energy`` (int
  effort*flow dt, J), ``B.effort_energy`` and ``B.flow_energy`` (change of
  each side's own energy output, J; nan when the side has none), ``B.residual``
  (the energy the coupling made, J); per passivity entry ``P``: ``P.E``
  (int sum sign*effort*flow dt, J) and ``P.margin`` (E + e0, J).
"""

from __future__ import annotations

import csv
from collections import OrderedDict
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

__all__ = ["read_csv", "plot_results", "plot_energy", "plot_run", "envelope"]

_MAX_PANELS = 12
_WIDTH_IN, _DPI = 9.0, 110
#: Columns of the drawing: a line is drawn through at most two points per pixel column.
_COLUMNS = int(_WIDTH_IN * _DPI)

#: What each energy.csv column of a bond means, for the legend (J).
_BOND_LABELS = {
    "energy": "bond energy: integral of effort x flow dt",
    "effort_energy": "effort side's own E output (change)",
    "flow_energy": "flow side's own E output (change)",
    "residual": "residual: energy the coupling made",
}
_PASSIVITY_LABELS = {"E": "E: integral of sum sign x effort x flow dt", "margin": "margin E + e0 (passive: >= 0)"}


def envelope(t: np.ndarray, y: np.ndarray, columns: int = _COLUMNS) -> tuple[np.ndarray, np.ndarray]:
    """The samples a plot ``columns`` pixels wide can show: per column, its first minimum and maximum.

    Every extreme of ``y`` survives (the drawn line covers exactly the pixels of the full line's
    vertical extent in each column), so peaks and spikes are never lost; at most ``2 * columns``
    points are drawn. ``t`` must be increasing. NaN samples are kept as gaps.
    """
    n = len(t)
    if n <= 2 * columns or not np.all(np.isfinite(y)):
        return t, y
    edges = np.linspace(0, n, columns + 1).astype(int)
    keep = []
    for a, b in zip(edges[:-1], edges[1:]):
        if b > a:
            seg = y[a:b]
            lo, hi = a + int(np.argmin(seg)), a + int(np.argmax(seg))
            keep += [lo, hi] if lo <= hi else [hi, lo]
    keep = np.unique(np.asarray([0, *keep, n - 1]))
    return t[keep], y[keep]


def read_csv(path: str | Path) -> tuple[list[str], np.ndarray]:
    """(header, data) of a cosim CSV; rows that are short or not numeric are skipped.

    Returns
    -------
    header : list of str
    data : ndarray, shape (n_rows, len(header))
    """
    rows: list[list[float]] = []
    with open(path, newline="", encoding="utf-8") as f:
        reader = csv.reader(f)
        header = next(reader, [])
        for row in reader:
            if len(row) != len(header):
                continue
            try:
                rows.append([float(x) for x in row])
            except ValueError:
                continue
    return header, np.asarray(rows, dtype=float).reshape(len(rows), len(header))


def _figure(n_panels: int, title: str):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    height = max(2.2 * n_panels, 3.0)
    fig = Figure(figsize=(_WIDTH_IN, height))
    FigureCanvasAgg(fig)
    # fixed margins (in inches, whatever the panel count): a layout engine costs seconds per figure
    fig.subplots_adjust(left=0.09, right=0.98, bottom=0.55 / height, top=1 - 0.55 / height,
                        hspace=0.45)
    axes = fig.subplots(n_panels, 1, sharex=True, squeeze=False)[:, 0]
    fig.suptitle(title)
    return fig, axes


def _groups(names: Sequence[str]) -> "OrderedDict[str, list[str]]":
    groups: OrderedDict[str, list[str]] = OrderedDict()
    for name in names:
        groups.setdefault(name.split(".", 1)[0], []).append(name)
    return groups


def _unit_groups(groups: Mapping[str, list[str]], units: Mapping[str, str]) -> dict[tuple[str, str], list[str]]:
    """Split each component's variables by unit, so one axis never mixes m and N."""
    out: dict[tuple[str, str], list[str]] = {}
    for comp, names in groups.items():
        for name in names:
            out.setdefault((comp, units.get(name, "")), []).append(name)
    return out


def plot_results(csv_path: str | Path, png_path: str | Path, *, title: str = "recorded variables",
                 units: Mapping[str, str] | None = None) -> Path | None:
    """One panel per component and unit, its recorded variables against time (s).

    Parameters
    ----------
    units : mapping, optional
        ``"comp.var" -> unit`` for the legends.

    Returns
    -------
    Path or None
        ``png_path``; None when the CSV has no data rows.
    """
    header, data = read_csv(csv_path)
    if data.shape[0] == 0 or len(header) < 2:
        return None
    index = {name: k for k, name in enumerate(header)}
    groups = list(_unit_groups(_groups(header[1:]), units or {}).items())[:_MAX_PANELS]
    fig, axes = _figure(len(groups), title)
    t = data[:, 0]
    for ax, ((comp, unit), names) in zip(axes, groups):
        for name in names:
            ax.plot(*envelope(t, data[:, index[name]]), label=name)
        ax.set_title(f"{comp} [{unit}]" if unit else comp, loc="left", fontsize="medium")
        ax.legend(loc="upper right", fontsize="small")
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time (s)")
    fig.savefig(png_path, dpi=_DPI)
    return Path(png_path)


def _energy_panels(header: Sequence[str]) -> list[tuple[str, str, list[str]]]:
    """(title, kind, columns) per bond and passivity entry, in file order."""
    panels: OrderedDict[str, list[str]] = OrderedDict()
    for name in header[1:]:
        panels.setdefault(name.rsplit(".", 1)[0], []).append(name)
    out = []
    for owner, cols in panels.items():
        kind = "passivity" if any(c.endswith(".margin") for c in cols) else "bond"
        out.append((owner, kind, cols))
    return out


def plot_energy(csv_path: str | Path, png_path: str | Path, *,
                title: str = "port energies", passivity: Mapping[str, dict] | None = None) -> Path | None:
    """One panel per bond (energy, both sides' own books, residual) and per passivity entry.

    Energies in J against time in s; passivity panels mark the zero line that
    the margin ``E(t) + e0`` must stay above (eq. 11). With ``passivity`` (the
    summary's entries), each entry's panel is titled with its verdict, minimum
    margin and coupling error bound, and shades the margin +- that bound. The
    bound is the largest over the run, so the band is conservative: where it
    stays on one side of zero no account of the coupling error moves the margin
    across; the verdict itself weighs the bound at each time (docs/passivity.md).

    Returns
    -------
    Path or None
        ``png_path``; None when there is nothing to plot.
    """
    header, data = read_csv(csv_path)
    panels = _energy_panels(header)[:_MAX_PANELS]
    if data.shape[0] == 0 or not panels:
        return None
    index = {name: k for k, name in enumerate(header)}
    fig, axes = _figure(len(panels), title)
    t = data[:, 0]
    for ax, (owner, kind, cols) in zip(axes, panels):
        for col in cols:
            y = data[:, index[col]]
            if np.all(np.isnan(y)):
                continue
            style = "--" if col.endswith(".residual") else "-"
            key = col.rsplit(".", 1)[1]
            labels = _PASSIVITY_LABELS if kind == "passivity" else _BOND_LABELS
            ax.plot(*envelope(t, y), style, label=labels.get(key, key))
        heading = f"{kind} {owner}"
        if kind == "passivity":
            ax.axhline(0.0, color="k", lw=0.8)
            heading += _verdict_band(ax, t, data, index, owner, (passivity or {}).get(owner))
        ax.set_title(heading, loc="left", fontsize="medium")
        ax.set_ylabel("J")
        ax.legend(loc="upper left", fontsize="small")
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time (s)")
    fig.savefig(png_path, dpi=_DPI)
    return Path(png_path)


def _verdict_band(ax, t, data, index, owner: str, entry: dict | None) -> str:
    """Shade ``margin +- residual_bound`` of one passivity entry; its title's verdict text."""
    if not entry:
        return ""
    bound, margin = entry.get("residual_bound"), f"{owner}.margin"
    if bound is not None and margin in index and np.isfinite(bound):
        tt, y = envelope(t, data[:, index[margin]])
        ax.fill_between(tt, y - bound, y + bound, color="tab:gray", alpha=0.3, lw=0,
                        label=f"margin +- coupling error bound ({bound:.3g} J)")
        ax.legend(loc="upper left", fontsize="small")
    text = f": {entry.get('verdict', 'passive' if entry.get('passed') else 'active')}"
    if entry.get("min_margin") is not None:
        text += f", min margin {entry['min_margin']:.3g} J"
        if entry.get("t_min") is not None:
            text += f" at t = {entry['t_min']:.4g} s"
    text += ", coupling error " + (f"<= {bound:.3g} J" if bound is not None else "unbounded")
    return text


def _passivity_of(out: Path) -> dict | None:
    """The ``passivity`` entries of ``out/summary.json`` (None without a readable one)."""
    import json
    try:
        return json.loads((out / "summary.json").read_text(encoding="utf-8")).get("passivity")
    except (OSError, ValueError, AttributeError):
        return None


def plot_run(out_dir: str | Path, *, name: str = "",
             units: Mapping[str, str] | None = None) -> list[Path]:
    """Write ``results.png`` and ``energy.png`` next to the CSVs in ``out_dir`` (the verdicts
    and error bands from its ``summary.json``, when there is one).

    Returns
    -------
    list of Path
        The PNGs written (a CSV that is missing or empty gives none).
    """
    out = Path(out_dir)
    written = []
    jobs = [("results.csv", "results.png", plot_results, f"{name} recorded variables".strip()),
            ("energy.csv", "energy.png", plot_energy, f"{name} port energies".strip())]
    for src, dst, func, title in jobs:
        if not (out / src).is_file():
            continue
        kwargs = {"units": units} if func is plot_results else {"passivity": _passivity_of(out)}
        png = func(out / src, out / dst, title=title, **kwargs)
        if png is not None:
            written.append(png)
    return written

