"""`cosim report`: every part run in isolation, claims judged, exit codes 0 / 1 / 2 / 3."""

import json
import sys
import types

import pytest

from cosim.cli import main as cosim
from cosim.teleop.reproduction import fig9, report


def _fake_part(monkeypatch, module: str, reproduce) -> None:
    """Install ``cosim.teleop.reproduction.<module>`` with the given ``reproduce`` (report imports by name)."""
    mod = types.ModuleType(f"cosim.teleop.reproduction.{module}")
    mod.reproduce = reproduce
    monkeypatch.setitem(sys.modules, mod.__name__, mod)


def _identify(error: float):
    def reproduce(out_dir, quick=False):
        (out_dir / "fig8.png").write_bytes(b"\x89PNG\r\n\x1a\n")
        return {"figure": "fig8.png", "identify": {"max_relative_error": error}}
    return reproduce


def _theorem(agrees: bool):
    return lambda out_dir, quick=False: {"agrees": agrees, "claims": [
        {"claim": "margin on the boundary", "paper": "E + e0 >= 0", "measured": "-1e-12 J",
         "criterion": ">= -1e-9 J", "passed": True}]}


def _boom(out_dir, quick=False):
    raise RuntimeError("FMU exploded at t = 1.234 s")


def _read(out):
    return json.loads((out / "report.json").read_text()), (out / "report.md").read_text()


@pytest.mark.slow
def test_crashing_part_exits_3_and_the_others_are_still_written(tmp_path, monkeypatch):
    """The real Fig. 9 (quick) runs and passes; the crashed theorem part is named with its error."""
    _fake_part(monkeypatch, "theorem_map", _boom)
    code = cosim(["report", "-o", str(tmp_path), "--quick", "--only", "fig9,theorem1"])
    assert code == 3
    data, md = _read(tmp_path)
    assert data["exit_code"] == 3
    assert data["parts"]["theorem1"]["status"] == "crashed"
    assert "FMU exploded at t = 1.234 s" in data["parts"]["theorem1"]["error"]
    assert data["parts"]["fig9"]["status"] == "ok"
    assert data["parts"]["fig9"]["result"]["force_error"]["reduction"] <= -0.75
    assert [c["passed"] for c in data["claims"] if c["part"] == "fig9"] == [True, True]
    assert (tmp_path / "fig9.png").stat().st_size > 20_000
    assert "**CRASHED**" in md and "FMU exploded" in md and "![fig9](fig9.png)" in md


def test_monkeypatched_fig9_crash_keeps_the_other_parts(tmp_path, monkeypatch):
    monkeypatch.setattr(fig9, "reproduce", _boom)
    _fake_part(monkeypatch, "fig8", _identify(0.03))
    _fake_part(monkeypatch, "theorem_map", _theorem(True))
    assert report.make_report(tmp_path, quick=True, echo=lambda s: None) == 3
    data, _ = _read(tmp_path)
    assert data["parts"]["fig9"]["status"] == "crashed"
    assert {p: data["parts"][p]["status"] for p in ("fig8", "theorem1")} == {"fig8": "ok", "theorem1": "ok"}
    assert (tmp_path / "fig8.png").exists()


@pytest.mark.parametrize("error,agrees,code", [(0.03, True, 0), (0.12, True, 1), (0.03, False, 1)])
def test_exit_code_follows_the_issue_criteria(tmp_path, monkeypatch, error, agrees, code):
    """identify within 10 % and the map agreeing with Theorem I pass; either failing exits 1."""
    _fake_part(monkeypatch, "fig8", _identify(error))
    _fake_part(monkeypatch, "theorem_map", _theorem(agrees))
    assert cosim(["report", "-o", str(tmp_path), "--only", "fig8,theorem1"]) == code
    data, md = _read(tmp_path)
    by_claim = {c["claim"]: c["passed"] for c in data["claims"]}
    assert by_claim["margin on the boundary"] is True              # a part's own claim is tabled
    assert sum(v is False for v in by_claim.values()) == (code == 1)
    assert md.count("| fig8 |") == 1 and md.count("| theorem1 |") == 2


def test_missing_key_is_a_failed_claim_naming_the_key(tmp_path, monkeypatch):
    _fake_part(monkeypatch, "fig8", lambda out_dir, quick=False: {"loop_area": 1.0})
    assert report.make_report(tmp_path, only=["fig8"], echo=lambda s: None) == 1
    data, _ = _read(tmp_path)
    assert "identify.max_relative_error" in data["claims"][0]["measured"]


def test_unknown_part_exits_2_with_did_you_mean(tmp_path, capsys):
    assert cosim(["report", "-o", str(tmp_path), "--only", "fig9,theorm1"]) == 2
    err = capsys.readouterr().err
    assert "'theorm1'" in err and "did you mean theorem1" in err
    assert not (tmp_path / "report.json").exists()
