"""``cosim report``: regenerate every reproduction figure and judge the paper's claims.

Each part is a module of :mod:`cosim.teleop.reproduction` with ``reproduce(out_dir, quick=False) -> dict``
(JSON-able numbers; its PNGs written into ``out_dir``). The modules are imported lazily, by name, one
at a time, so a part that is missing or crashes is reported (naming it, with its error) while the
others still run and are written.

Outputs in ``DIR`` (default ``cosim-results/report``; ``cosim report -o docs/figures`` makes the
documentation's figures):

* the parts' PNGs (``fig8*.png``, ``fig9.png``, ``theorem1*.png``, ...);
* ``report.json``: per part its status, run time, result dict or error; every claim; the exit code;
* ``report.md``: a table of each claim of the paper beside our measured number and its acceptance
  criterion, pass or fail, then the figures.

Claims (what the reproduction must show), evaluated from the keys each part returns:

========  ===================================================================  ==========================
part      claim                                                                key read
========  ===================================================================  ==========================
fig9      compensation cuts the mean in-contact transparency error >= 75 %     ``force_error.reduction``
fig9      incomplete zone after every reversal within 0.5-1.2 mm (paper 0.8)   ``incomplete_zone.reversals[*].master_travel``
fig8      ``identify`` recovers eq. 28-like parameters, each within 10 %       ``identify.max_relative_error``
theorem1  the passivity map agrees with Theorem I                              ``agrees``
========  ===================================================================  ==========================

A part may add claims of its own as ``result["claims"]``: a list of dicts with the keys
``claim``, ``paper``, ``measured``, ``criterion`` (strings) and ``passed`` (bool).

Exit codes: 0 every claim holds, 1 a claim fails (or a part did not report a claim's key),
2 bad input (an unknown ``--only`` name), 3 a part crashed (the most severe outcome wins).
"""

from __future__ import annotations

import difflib
import importlib
import json
import math
import sys
import time
import traceback
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

__all__ = ["Part", "PartOutcome", "Claim", "PARTS", "DEFAULT_OUT", "run_part", "claims_for",
           "write_report", "make_report", "parse_only"]

from cosim.exit_codes import EXIT_BAD_INPUT, EXIT_CLAIM_FAILED, EXIT_OK
from cosim.exit_codes import EXIT_FAILED as EXIT_CRASHED
#: Default output folder of ``cosim report``.
DEFAULT_OUT = Path("cosim-results") / "report"

#: The acceptance bounds of the claims.
MIN_ERROR_REDUCTION = 0.75          # -, relative drop of the mean in-contact |f_u - f_e|
ZONE_RANGE = (0.5e-3, 1.2e-3)       # m, incomplete-compensation zone after a reversal
MAX_IDENTIFY_ERROR = 0.10           # -, relative error of each identified parameter


@dataclass(frozen=True)
class Part:
    """One reproduction: ``--only`` name, module under :mod:`cosim.teleop.reproduction`, title."""

    name: str
    module: str
    title: str

    @property
    def import_name(self) -> str:
        """Full module name, e.g. ``cosim.teleop.reproduction.fig9``."""
        return f"{__package__}.{self.module}"


PARTS: tuple[Part, ...] = (
    Part("fig8", "fig8", "Fig. 8: compensator loop over the tendon joint's loop; parameter identification"),
    Part("fig9", "fig9", "Fig. 9: force-displacement while probing foam"),
    Part("theorem1", "theorem_map", "Theorem I: passivity map over f_CC and Delta_comp"),
)


@dataclass
class PartOutcome:
    """What running one part gave: ``status`` is ``"ok"`` or ``"crashed"``; ``seconds`` wall time."""

    part: Part
    status: str
    seconds: float
    result: dict | None = None
    error: str | None = None
    traceback: str | None = None


@dataclass(frozen=True)
class Claim:
    """One row of the report's table. ``passed`` is None when the part crashed (not judged)."""

    part: str
    claim: str
    paper: str
    measured: str
    criterion: str
    passed: bool | None


# --------------------------------------------------------------------------- running the parts
def run_part(part: Part, out_dir: Path, quick: bool) -> PartOutcome:
    """Import ``part``'s module by name and call its ``reproduce(out_dir, quick=quick)``.

    Any exception (the module missing, no ``reproduce``, a failed co-simulation, a result that is
    not a dict) makes a ``"crashed"`` outcome carrying the error; it is never raised.
    """
    t0 = time.perf_counter()
    try:
        module = importlib.import_module(part.import_name)
        reproduce = getattr(module, "reproduce", None)
        if not callable(reproduce):
            raise AttributeError(f"{part.import_name} has no function reproduce(out_dir, quick)")
        result = reproduce(Path(out_dir), quick=quick)
        if not isinstance(result, dict):
            raise TypeError(f"{part.import_name}.reproduce returned {type(result).__name__}, not a dict")
    except Exception as exc:  # noqa: BLE001 - one failing part must not lose the others
        return PartOutcome(part, "crashed", time.perf_counter() - t0,
                           error=f"{type(exc).__name__}: {exc}", traceback=traceback.format_exc())
    return PartOutcome(part, "ok", time.perf_counter() - t0, result=json_safe(result))


def json_safe(x: Any) -> Any:
    """``x`` with numpy scalars and arrays as Python numbers and lists, paths as str, nan/inf as None."""
    if isinstance(x, dict):
        return {str(k): json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    if isinstance(x, Path):
        return str(x)
    if hasattr(x, "tolist"):                 # numpy scalar or array
        return json_safe(x.tolist())
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


# --------------------------------------------------------------------------- claims
def _get(result: dict, path: str) -> Any:
    """``result["a"]["b"]`` for ``path = "a.b"``; KeyError naming the path when absent."""
    value: Any = result
    for key in path.split("."):
        if not isinstance(value, dict) or key not in value:
            raise KeyError(path)
        value = value[key]
    return value


def _missing(part: str, claim: str, paper: str, criterion: str, key: str) -> Claim:
    return Claim(part, claim, paper, f"not reported (expected key {key!r})", criterion, False)


def _fig9_claims(r: dict) -> list[Claim]:
    out = []
    claim = "friction compensation makes the operator's force match the foam's (transparency)"
    paper = "curves (1) and (3) close; monolithic reference -82.9 %"
    crit = f"mean |f_u - f_e| in contact drops >= {MIN_ERROR_REDUCTION:.0%}"
    try:
        fe = _get(r, "force_error")
        red = float(fe["reduction"])
        measured = (f"{fe['without_compensation']['mean_N']:.3f} N -> {fe['with_compensation']['mean_N']:.3f} N "
                    f"({red:+.1%}); max {fe['without_compensation']['max_N']:.2f} N -> "
                    f"{fe['with_compensation']['max_N']:.2f} N")
        out.append(Claim("fig9", claim, paper, measured, crit, red <= -MIN_ERROR_REDUCTION))
    except (KeyError, TypeError):
        out.append(_missing("fig9", claim, paper, crit, "force_error.reduction"))
    claim = "compensation is incomplete over a short displacement after each reversal"
    paper = "0.8 mm (from eq. 27, 28)"
    lo, hi = ZONE_RANGE
    crit = f"every reversal's zone in {lo * 1e3:g}-{hi * 1e3:g} mm"
    try:
        zones = _get(r, "incomplete_zone.reversals")
        travels = [z["master_travel"] for z in zones]
        measured = ", ".join("run ended first" if d is None else f"{d * 1e3:.2f} mm" for d in travels)
        ok = bool(travels) and all(d is not None and lo <= d <= hi for d in travels)
        out.append(Claim("fig9", claim, paper, measured or "no reversal", crit, ok))
    except (KeyError, TypeError):
        out.append(_missing("fig9", claim, paper, crit, "incomplete_zone.reversals"))
    return out


def _fig8_claims(r: dict) -> list[Claim]:
    claim = "identify recovers eq. 28-like parameters from a noisy loop"
    paper = "eq. 28 (f_CC 0.5, 0.4 N; Delta 0.1, 0.8 mm)"
    crit = f"each parameter within {MAX_IDENTIFY_ERROR:.0%}"
    try:
        err = float(_get(r, "identify.max_relative_error"))
    except (KeyError, TypeError, ValueError):
        return [_missing("fig8", claim, paper, crit, "identify.max_relative_error")]
    return [Claim("fig8", claim, paper, f"max relative error {err:.1%}", crit, err <= MAX_IDENTIFY_ERROR)]


def _theorem1_claims(r: dict) -> list[Claim]:
    claim = "passive inside Theorem I's region, active points found outside it"
    paper = "Theorem I: f_CC <= f_cb2 and Delta_tendon <= Delta_comp"
    crit = "map agrees with the theorem"
    try:
        agrees = _get(r, "agrees")
    except KeyError:
        return [_missing("theorem1", claim, paper, crit, "agrees")]
    return [Claim("theorem1", claim, paper, "agrees" if agrees else "disagrees", crit, bool(agrees))]


_EVALUATORS: dict[str, Callable[[dict], list[Claim]]] = {
    "fig8": _fig8_claims, "fig9": _fig9_claims, "theorem1": _theorem1_claims}


def _extra_claims(part: str, r: dict) -> list[Claim]:
    """The part's own ``claims`` list; a malformed entry is a failed claim naming the problem."""
    out = []
    for k, c in enumerate(r.get("claims") or []):
        try:
            out.append(Claim(part, str(c["claim"]), str(c.get("paper", "")), str(c["measured"]),
                             str(c.get("criterion", "")), bool(c["passed"])))
        except (KeyError, TypeError):
            out.append(Claim(part, f"claims[{k}]", "", f"malformed claim {c!r}",
                             "keys claim, measured, passed", False))
    return out


def claims_for(outcome: PartOutcome) -> list[Claim]:
    """The claims judged from one part's result; one unjudged row when the part crashed."""
    name = outcome.part.name
    if outcome.status != "ok":
        return [Claim(name, outcome.part.title, "", f"crashed: {outcome.error}", "runs", None)]
    evaluate = _EVALUATORS.get(name, lambda r: [])
    return evaluate(outcome.result) + _extra_claims(name, outcome.result)


def exit_code(outcomes: Sequence[PartOutcome], claims: Sequence[Claim]) -> int:
    """3 if a part crashed, else 1 if a claim failed, else 0."""
    if any(o.status != "ok" for o in outcomes):
        return EXIT_CRASHED
    if any(c.passed is False for c in claims):
        return EXIT_CLAIM_FAILED
    return EXIT_OK


# --------------------------------------------------------------------------- writing
def _verdict(passed: bool | None) -> str:
    return {True: "pass", False: "**FAIL**", None: "**CRASHED**"}[passed]


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _figures(outcome: PartOutcome) -> list[str]:
    r = outcome.result or {}
    names = r.get("figures") or ([r["figure"]] if r.get("figure") else [])
    return [Path(str(n)).name for n in names]      # the parts write their PNGs into out_dir


def _markdown(outcomes: Sequence[PartOutcome], claims: Sequence[Claim], quick: bool, code: int) -> str:
    lines = ["# Reproduction report: Mahvash & Okamura 2007", "",
             f"Made by `cosim report{' --quick' if quick else ''}`; exit code {code}.", "",
             "| part | claim | paper | measured | criterion | result |",
             "| --- | --- | --- | --- | --- | --- |"]
    lines += [f"| {c.part} | {_cell(c.claim)} | {_cell(c.paper)} | {_cell(c.measured)} | "
              f"{_cell(c.criterion)} | {_verdict(c.passed)} |" for c in claims]
    for o in outcomes:
        lines += ["", f"## {o.part.title}", "", f"`{o.part.name}`: {o.status} in {o.seconds:.1f} s."]
        if o.status != "ok":
            lines += ["", "```text", (o.traceback or o.error or "").rstrip(), "```"]
        lines += [f"\n![{o.part.name}]({name})" for name in _figures(o)]
    return "\n".join(lines) + "\n"


def write_report(out_dir: Path, outcomes: Sequence[PartOutcome], claims: Sequence[Claim],
                 quick: bool) -> int:
    """Write ``report.json`` and ``report.md`` into ``out_dir``; return the exit code."""
    code = exit_code(outcomes, claims)
    data = {"quick": quick, "exit_code": code,
            "parts": {o.part.name: {"module": o.part.import_name, "status": o.status,
                                    "seconds": o.seconds, "error": o.error, "result": o.result}
                      for o in outcomes},
            "claims": [asdict(c) for c in claims]}
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "report.json").write_text(json.dumps(json_safe(data), indent=2) + "\n")
    (out_dir / "report.md").write_text(_markdown(outcomes, claims, quick, code))
    return code


def make_report(out_dir: Path, quick: bool = False, only: Sequence[str] | None = None,
                parts: Sequence[Part] = PARTS, echo: Callable[[str], None] = print) -> int:
    """Run the selected parts one after the other, write the report, return the exit code.

    Parameters
    ----------
    out_dir : Path
        Folder for the PNGs, ``report.json`` and ``report.md`` (created).
    quick : bool
        Passed to every part's ``reproduce``.
    only : sequence of str, optional
        Part names (``fig8``, ``fig9``, ``theorem1``); default all, in :data:`PARTS` order.
    echo : callable
        Progress lines (one per part, then the table).
    """
    out_dir = Path(out_dir)
    selected = [p for p in parts if only is None or p.name in only]
    outcomes, claims = [], []
    for part in selected:
        echo(f"{part.name}: running {part.import_name}.reproduce ...")
        outcome = run_part(part, out_dir, quick)
        outcomes.append(outcome)
        claims += claims_for(outcome)
        echo(f"{part.name}: {outcome.status} in {outcome.seconds:.1f} s"
             + (f" ({outcome.error})" if outcome.error else ""))
    code = write_report(out_dir, outcomes, claims, quick)
    for c in claims:
        echo(f"  [{_verdict(c.passed).strip('*')}] {c.part}: {c.claim}: {c.measured} ({c.criterion})")
    echo(f"wrote {out_dir / 'report.md'} and {out_dir / 'report.json'}")
    return code


# --------------------------------------------------------------------------- CLI
def parse_only(text: str | None, parts: Sequence[Part] = PARTS) -> list[str] | None:
    """``--only`` names, validated; ValueError naming an unknown one with a did-you-mean."""
    if text is None:
        return None
    names = [n.strip() for n in text.split(",") if n.strip()]
    known = [p.name for p in parts]
    for n in names:
        if n not in known:
            close = difflib.get_close_matches(n, known, n=1)
            hint = f" (did you mean {close[0]}?)" if close else ""
            raise ValueError(f"--only: unknown part {n!r}{hint}; choose from {', '.join(known)}")
    if not names:
        raise ValueError(f"--only: no part named; choose from {', '.join(known)}")
    return names
