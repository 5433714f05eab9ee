"""docs/topology.md says what the shipped topology files and their runs say."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

import cosim

ROOT = Path(__file__).resolve().parents[1]
DOC = (ROOT / "docs" / "topology.md").read_text(encoding="utf-8")
SHIPPED = ROOT / "orchestration" / "cosim" / "teleop" / "topologies"


def _json_blocks(text: str) -> list[str]:
    return re.findall(r"```json\n(.*?)\n```", text, flags=re.S)


def _section(title: str) -> str:
    start = DOC.index(f"## {title}\n")
    end = DOC.find("\n## ", start + 1)
    return DOC[start:end if end >= 0 else None]


def test_the_complete_example_is_the_shipped_file_itself():
    block = _json_blocks(_section("A complete example"))[0]
    assert block == (SHIPPED / "teleop_foam.json").read_text(encoding="utf-8").rstrip("\n")


def test_the_bond_and_passivity_examples_are_entries_of_the_shipped_example():
    shipped = json.loads((SHIPPED / "teleop_foam.json").read_text(encoding="utf-8"))
    bonds = [json.loads(b) for b in _json_blocks(_section("bonds"))]
    passivity = [json.loads(b) for b in _json_blocks(_section("passivity"))]
    assert bonds and all(b in shipped["bonds"] for b in bonds)
    assert passivity and all(p in shipped["passivity"] for p in passivity)


def _grid_row(path: Path) -> str:
    d = json.loads(path.read_text(encoding="utf-8"))
    e = d["experiment"]
    own = ", ".join(f"{c} {v['step']:g}" for c, v in d["components"].items() if "step" in v) or "-"
    interval = d.get("outputs", {}).get("interval")
    return (f"| `{path.stem}` | {e.get('start', 0.0):g} | {e['stop']:g} | {e['step']:g} | {own} | "
            f"{'-' if interval is None else format(interval, 'g')} | "
            f"{e.get('algorithm', 'gauss-seidel')} |")


def test_the_table_of_time_grids_lists_every_shipped_file_as_it_is():
    section = _section("Shipped topologies")
    files = sorted(SHIPPED.glob("*.json"))
    assert len(files) == 8
    for path in files:
        assert _grid_row(path) in section, path.name
    listed = re.findall(r"^\| `(\w+)` \| \d", section, flags=re.M)
    assert sorted(listed) == [p.stem for p in files]


def _broken_rows() -> dict[str, list[str]]:
    rows = re.findall(r"^\| `cosim check theorem1_broken( --step [\d.]+)?` \| (.*) \|$", DOC, flags=re.M)
    return {step.strip(): [c.strip() for c in cells.split("|")] for step, cells in rows}


@pytest.mark.parametrize("option", ["", "--step 0.002"])
def test_theorem1_broken_numbers_are_those_of_its_runs(builtin_dir, option):
    row = _broken_rows()[option]
    step = float(option.split()[1]) if option else None
    c = cosim.check("theorem1_broken", step=step)
    p = c.passivity["figure5"]
    base, margin, t_min, bound, upper, verdict = row
    assert float(base) == c.summary["step"]
    assert verdict == p["verdict"] == "active"
    for text, value in ((margin, p["min_margin"]), (bound, p["residual_bound"]),
                        (upper, p["margin_upper"])):
        assert f"{value:.2e}" == f"{float(text):.2e}", (text, value)
    assert float(t_min) == pytest.approx(p["t_min"], abs=5e-4)


def _readme() -> str:
    return (ROOT / "README.md").read_text(encoding="utf-8")


def test_readme_table_has_one_short_line_per_command():
    """Every command has its row in the README's command table; no table cell of the README
    is over 300 characters (the options are docs/cli.md's, generated from --help)."""
    from cosim.cli.main import build_parser
    import argparse
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    rows = re.findall(r"^\| `cosim (\w+)[ `]", _readme(), flags=re.M)
    assert sorted(rows) == sorted(sub.choices)
    cells = [c for line in _readme().splitlines() if line.startswith("|")
             for c in line.replace("\\|", "/").split("|")[1:-1]]
    assert cells and max(map(len, cells)) <= 300, max(cells, key=len)


def test_readme_first_topology_runs_and_is_passive(builtin_dir, tmp_path):
    """The README's first topology: the constant 2 N force moves the free joint; the energy it
    delivers is accounted (passive, a bounded coupling error)."""
    (block,) = re.findall(r"### A first topology.*?```json\n(.*?)\n```", _readme(), flags=re.S)
    r = cosim.run(json.loads(block))
    assert r.ok and r.verdicts == {"joint": "passive"}
    assert r.results["joint.q2"][-1] > 0.1                     # m: it slides
    assert r.summary["passivity"]["joint"]["residual_bound"] is not None
