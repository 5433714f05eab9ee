"""Result plots: drawn at the resolution they are shown at, without losing an extreme."""

from __future__ import annotations

import numpy as np

from cosim.engine.view.plots import envelope, plot_energy, plot_results


def test_envelope_keeps_every_extreme_and_draws_at_most_two_points_per_column():
    t = np.linspace(0.0, 4.0, 40001)
    y = np.sin(2 * np.pi * t) + 1e-3 * np.cos(977 * t)
    y[12345] = 7.0                      # a one-sample spike
    y[30001] = -5.0
    te, ye = envelope(t, y, columns=500)
    assert len(te) <= 2 * 500 + 2
    assert ye.max() == 7.0 and ye.min() == -5.0
    assert te[0] == t[0] and te[-1] == t[-1] and np.all(np.diff(te) > 0)
    # each column's extent is exactly the full line's extent there
    edges = np.linspace(0, len(t), 501).astype(int)
    for a, b in zip(edges[:-1], edges[1:]):
        inside = (te >= t[a]) & (te <= t[b - 1])
        assert ye[inside].max() == y[a:b].max() and ye[inside].min() == y[a:b].min()


def test_short_or_gapped_lines_are_drawn_as_they_are():
    t = np.arange(10.0)
    y = t ** 2
    assert envelope(t, y, columns=100)[1] is y
    y = np.linspace(0, 1, 10000)
    y[5] = np.nan
    assert envelope(np.arange(10000.0), y, columns=100)[1] is y


def test_plots_of_a_long_run_are_written(tmp_path):
    n = 20001
    t = np.linspace(0, 20, n).tolist()
    sin, cos = np.sin(t).tolist(), np.cos(t).tolist()
    (tmp_path / "results.csv").write_text(
        "time,a.x,a.v\n" + "\n".join(f"{a!r},{s!r},{c!r}" for a, s, c in zip(t, sin, cos)) + "\n")
    (tmp_path / "energy.csv").write_text(
        "time,b.energy,b.residual,p.E,p.margin\n"
        + "\n".join(f"{a!r},{a!r},{1e-3 * a!r},{-a!r},{1 - a!r}" for a in t) + "\n")
    assert plot_results(tmp_path / "results.csv", tmp_path / "r.png", units={"a.x": "m"}) is not None
    assert plot_energy(tmp_path / "energy.csv", tmp_path / "e.png") is not None
    assert (tmp_path / "r.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (tmp_path / "e.png").stat().st_size > 10000


def test_energy_plot_shows_each_verdict_and_its_error_band(tmp_path, monkeypatch):
    """The passivity panel: titled with the summary's verdict, margin and bound; the margin
    shaded +- the bound. An entry without a bound says unbounded and has no band."""
    import json

    import matplotlib.axes

    from cosim.engine.view.plots import plot_run
    t = np.linspace(0, 1, 11)
    (tmp_path / "energy.csv").write_text(
        "time,p.E,p.margin,q.E,q.margin\n"
        + "\n".join(f"{a!r},{-a!r},{0.5 - a!r},{a!r},{a!r}" for a in t.tolist()) + "\n")
    (tmp_path / "summary.json").write_text(json.dumps({"passivity": {
        "p": {"verdict": "active", "min_margin": -0.5, "t_min": 1.0, "residual_bound": 0.01},
        "q": {"verdict": "inconclusive", "min_margin": 0.0, "t_min": 0.0, "residual_bound": None}}}))
    titles, bands = [], []
    monkeypatch.setattr(matplotlib.axes.Axes, "set_title",
                        lambda self, text, *a, **k: titles.append(text))
    real = matplotlib.axes.Axes.fill_between
    monkeypatch.setattr(matplotlib.axes.Axes, "fill_between",
                        lambda self, x, lo, hi, **k: bands.append((np.asarray(lo), np.asarray(hi)))
                        or real(self, x, lo, hi, **k))
    assert [p.name for p in plot_run(tmp_path)] == ["energy.png"]
    assert titles == ["passivity p: active, min margin -0.5 J at t = 1 s, coupling error <= 0.01 J",
                      "passivity q: inconclusive, min margin 0 J at t = 0 s, coupling error unbounded"]
    ((lo, hi),) = bands
    assert np.allclose(hi - lo, 0.02) and np.allclose((lo + hi) / 2, 0.5 - t)
