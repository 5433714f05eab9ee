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
