"""Files of ``cosim analyze``: a CSV over the grid, a text table, a JSON summary, Bode plots (PNG).

* ``analysis.csv``: one row per grid frequency (columns in :data:`CSV_COLUMNS`);
* ``analysis.txt``: the summary and a table at 1-2-5 frequencies;
* ``analysis.json``: the summary as data;
* ``hybrid.png``: Bode plot of h11, h12, h21, h22;
* ``impedance.png``: |Z_t| against |Z_e| and the Z-width (free space .. rigid wall);
* ``llewellyn.png``: Re h11, Re h22 and Llewellyn's eta, failure bands shaded.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np

from cosim.teleop.analysis.analyze import AnalysisResult

__all__ = ["CSV_COLUMNS", "write_report", "write_csv", "summary", "summary_text", "plot_hybrid",
           "plot_impedance", "plot_llewellyn"]

#: Columns of ``analysis.csv`` (units in the names).
CSV_COLUMNS: tuple[str, ...] = (
    "f_Hz", "omega_rad_s",
    "h11_re_Ns_m", "h11_im_Ns_m", "h12_re", "h12_im", "h21_re", "h21_im", "h22_re_m_Ns", "h22_im_m_Ns",
    "Ze_abs_Ns_m", "Zt_abs_Ns_m", "Zt_phase_deg", "transparency_error",
    "Zfree_abs_Ns_m", "Zwall_abs_Ns_m", "llewellyn_eta", "absolutely_stable")


def _hz(w: float) -> float:
    return w / (2.0 * math.pi)


def write_csv(result: AnalysisResult, path: Path) -> Path:
    """Write the per-frequency table (:data:`CSV_COLUMNS`) to ``path``."""
    H, r = result.H, result
    err = r.error if r.error is not None else np.full(r.omega.shape, np.nan)
    cols = [r.frequency, r.omega,
            H[:, 0, 0].real, H[:, 0, 0].imag, H[:, 0, 1].real, H[:, 0, 1].imag,
            H[:, 1, 0].real, H[:, 1, 0].imag, H[:, 1, 1].real, H[:, 1, 1].imag,
            np.abs(r.Z_e), np.abs(r.Z_t), np.degrees(np.angle(r.Z_t)), err,
            np.abs(r.Z_free), np.abs(r.Z_wall), r.criterion.eta, r.criterion.stable.astype(int)]
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(CSV_COLUMNS)
        for row in zip(*cols):
            w.writerow([repr(float(v)) for v in row])
    return path


def summary(result: AnalysisResult) -> dict:
    """The headline numbers as a JSON-ready dict (SI units, frequencies in Hz)."""
    p = result.params
    return {
        "topology": result.model.name,
        "environment": result.env_label,
        "params": {k: getattr(p, k) for k in ("m", "c", "K", "B", "m1", "c1", "m2", "c2", "k_t",
                                              "T", "pade_order")},
        "band_Hz": [float(result.frequency[0]), float(result.frequency[-1])],
        "absolutely_stable": result.absolutely_stable,
        "llewellyn_failure_bands_Hz": [[_hz(a), _hz(b)] for a, b in result.bands],
        "low_frequency_stiffness_N_m": result.low_frequency_stiffness,
        "closed_loop_growth_rate_1_s": result.growth_rate,
        "notes": list(result.notes),
    }


def _table_rows(result: AnalysisResult) -> list[int]:
    """Grid indices nearest the 1-2-5 frequencies inside the band."""
    f = result.frequency
    marks = [m * 10.0 ** e for e in range(-2, 5) for m in (1, 2, 5)]
    idx = [int(np.argmin(np.abs(np.log(f / m)))) for m in marks
           if f[0] * (1 - 1e-9) <= m <= f[-1] * (1 + 1e-9)]
    return sorted(set(idx))


def summary_text(result: AnalysisResult) -> str:
    """Human-readable summary and table."""
    s = summary(result)
    lines = [f"cosim analyze: {s['topology']}", f"environment: {s['environment']}"]
    lines += [f"note: {n}" for n in s["notes"]]
    lines.append(f"low-frequency transmitted stiffness: {s['low_frequency_stiffness_N_m']:.6g} N/m")
    if s["closed_loop_growth_rate_1_s"] is not None:
        g = s["closed_loop_growth_rate_1_s"]
        lines.append(f"closed loop with the topology's hand: largest pole real part {g:.4g} 1/s "
                     f"({'UNSTABLE' if g > 0 else 'stable'})")
    if result.absolutely_stable:
        lines.append(f"Llewellyn: absolutely stable over {s['band_Hz'][0]:g}..{s['band_Hz'][1]:g} Hz: "
                     "stable with any passive hand and environment")
    else:
        bands = ", ".join(f"{a:.4g}..{b:.4g} Hz" for a, b in s["llewellyn_failure_bands_Hz"])
        lines.append(f"Llewellyn: NOT absolutely stable in {bands}: there, some passive hand and "
                     "environment can destabilise the teleoperator (the two-port is not passive "
                     "at those frequencies); whether this topology's own do is what "
                     + ("the closed-loop line above says" if s["closed_loop_growth_rate_1_s"] is not None
                        else "a co-simulation says (no closed-loop rate without an Operator, "
                              "nor against the rigid wall)"))
    header = ("f (Hz)", "|h11| N s/m", "|h12|", "|h21|", "|h22| m/(N s)", "|Z_t| N s/m",
              "|Z_e| N s/m", "error", "|Z_free|", "|Z_wall|", "eta", "abs. stable")
    rows = []
    for i in _table_rows(result):
        err = "-" if result.error is None else f"{result.error[i]:.3g}"
        rows.append((f"{result.frequency[i]:.4g}", *(f"{abs(result.H[i, a, b]):.4g}"
                    for a, b in ((0, 0), (0, 1), (1, 0), (1, 1))),
                     f"{abs(result.Z_t[i]):.4g}", f"{abs(result.Z_e[i]):.4g}", err,
                     f"{abs(result.Z_free[i]):.4g}", f"{abs(result.Z_wall[i]):.4g}",
                     f"{result.criterion.eta[i]:.3g}", "yes" if result.criterion.stable[i] else "NO"))
    widths = [max(len(h), *(len(r[k]) for r in rows)) if rows else len(h) for k, h in enumerate(header)]
    fmt = lambda cells: "  ".join(c.rjust(w) for c, w in zip(cells, widths))  # noqa: E731
    lines += ["", fmt(header), fmt(["-" * w for w in widths]), *(fmt(r) for r in rows)]
    return "\n".join(lines) + "\n"


def _axes(nrows: int, title: str):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(nrows, 1, sharex=True, figsize=(8, 3 * nrows))
    axes[0].set_title(title, fontsize=10)
    return fig, axes


def _shade(axes, result: AnalysisResult) -> None:
    for a, b in result.bands:
        for ax in axes:
            ax.axvspan(_hz(a), _hz(b), color="tab:red", alpha=0.15, lw=0)


def _finish(fig, axes, path: Path) -> Path:
    import matplotlib.pyplot as plt
    axes[-1].set_xlabel("frequency (Hz)")
    for ax in axes:
        ax.set_xscale("log")
        ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_hybrid(result: AnalysisResult, path: Path) -> Path:
    """Bode plot (magnitude, phase) of the four hybrid parameters."""
    fig, (mag, ph) = _axes(2, f"hybrid matrix H(jw): {result.model.name}")
    f = result.frequency
    labels = {(0, 0): "h11 (N s/m)", (0, 1): "h12 (1)", (1, 0): "h21 (1)", (1, 1): "h22 (m/(N s))"}
    for (a, b), label in labels.items():
        h = result.H[:, a, b]
        mag.loglog(f, np.abs(h), label=label)
        ph.semilogx(f, np.degrees(np.unwrap(np.angle(h))), label=label)
    mag.set_ylabel("magnitude")
    ph.set_ylabel("phase (deg)")
    mag.legend(fontsize=8)
    _shade((mag, ph), result)
    return _finish(fig, (mag, ph), path)


def plot_impedance(result: AnalysisResult, path: Path) -> Path:
    """|Z_t| and its phase against Z_e, inside the Z-width band [Z_free, Z_wall]."""
    fig, (mag, ph) = _axes(2, f"transmitted impedance Z_t = F_h/V_h\n{result.env_label}")
    f = result.frequency
    mag.fill_between(f, np.abs(result.Z_free), np.abs(result.Z_wall), color="0.85",
                     label="Z-width (free .. wall)")
    mag.loglog(f, np.abs(result.Z_t), color="tab:blue", label="|Z_t| felt by the operator")
    ph.semilogx(f, np.degrees(np.angle(result.Z_t)), color="tab:blue", label="Z_t")
    if np.all(np.isfinite(result.Z_e)) and np.any(result.Z_e != 0):
        mag.loglog(f, np.abs(result.Z_e), "--", color="tab:orange", label="|Z_e| environment")
        ph.semilogx(f, np.degrees(np.angle(result.Z_e)), "--", color="tab:orange", label="Z_e")
    mag.set_ylabel("|Z| (N s/m)")
    ph.set_ylabel("phase (deg)")
    mag.legend(fontsize=8)
    _shade((mag, ph), result)
    return _finish(fig, (mag, ph), path)


def symlog_ticks(y: np.ndarray, linthresh: float, per_side: int = 3) -> list[float]:
    """0 and at most ``per_side`` decades on each side, none inside 10 linthresh of 0 (their labels
    would overlap the 0 label: the linear band is drawn one decade high)."""
    ticks = [0.0]
    lowest = math.floor(math.log10(linthresh)) + 1
    for sign, values in ((1.0, y[y > 0]), (-1.0, -y[y < 0])):
        if values.size == 0:
            continue
        top = math.ceil(math.log10(float(values.max())))
        decades = list(range(lowest, top + 1))
        step = max(2, math.ceil(len(decades) / per_side))   # labels two decades apart at least
        ticks += [sign * 10.0 ** k for k in decades[::-1][::step]]
    return sorted(ticks)


def plot_llewellyn(result: AnalysisResult, path: Path) -> Path:
    """Llewellyn's three conditions over frequency (symlog), failing bands shaded red."""
    from matplotlib.ticker import FixedLocator, NullLocator
    fig, axes = _axes(3, "Llewellyn's absolute stability criterion (each must be >= 0)")
    f, c = result.frequency, result.criterion
    for ax, y, label in zip(axes, (c.re_h11, c.re_h22, c.eta),
                            ("Re h11 (N s/m)", "Re h22 (m/(N s))", "eta (1)")):
        ax.plot(f, y)
        ax.axhline(0.0, color="k", lw=0.8)
        linthresh = max(1e-12, float(np.percentile(np.abs(y), 10)) or 1e-12)
        ax.set_yscale("symlog", linthresh=linthresh)
        ax.yaxis.set_major_locator(FixedLocator(symlog_ticks(y, linthresh)))
        ax.yaxis.set_minor_locator(NullLocator())
        ax.set_ylabel(label)
    _shade(axes, result)
    return _finish(fig, axes, path)


def write_report(result: AnalysisResult, out_dir: str | Path) -> list[Path]:
    """Write every file of the module docstring into ``out_dir`` (created); return their paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "analysis.txt").write_text(summary_text(result))
    (out / "analysis.json").write_text(json.dumps(summary(result), indent=2))
    return [write_csv(result, out / "analysis.csv"), out / "analysis.txt", out / "analysis.json",
            plot_hybrid(result, out / "hybrid.png"), plot_impedance(result, out / "impedance.png"),
            plot_llewellyn(result, out / "llewellyn.png")]
