"""Hostile input: every bad input is exit 2 with a named location, never a traceback.

Each case runs ``cosim.cli.main`` in this process on a small system of
model-description-only FMUs (``test_topology.make_fmu``: the loader needs no
binaries) and checks the exit code, that stderr names where the problem is
(file and JSON path, the option, the archive member) and that nothing was
written where the output should have gone. The fuzz tests (hypothesis) feed
random topology documents, SSP/OSP files and command lines to ``main`` and
fail on any exception escaping it (the in-process form of a traceback) or an
exit code outside {0, 2, 3}.
"""

from __future__ import annotations

import json
import os
import shutil
import zipfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from cosim.cli import main
from cosim.engine import archive
from cosim.engine.structure.topology import MAX_STEPS, TopologyError, load_topology

from helpers import MASS, SPRING, good_doc, make_fmu, write

NAME_MAX = 255


@pytest.fixture(scope="module")
def fmus(tmp_path_factory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("hostile_fmus")
    return {"Mass": make_fmu(folder, "Mass", MASS), "Spring": make_fmu(folder, "Spring", SPRING)}


def cli(capsys, *argv) -> tuple[int, str, str]:
    try:
        code = main([str(a) for a in argv])
    except SystemExit as exc:      # main returns its code; a SystemExit escaping it is a bug too
        pytest.fail(f"SystemExit({exc.code}) escaped main for {argv!r}")
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err
    return code, out, err


def doc_with(fmus, edit) -> dict:
    doc = good_doc(fmus)
    edit(doc)
    return doc


def refused(capsys, tmp_path, topology, *extra, where: str) -> str:
    """Run ``cosim run`` on ``topology``; exit 2, ``where`` named, no output folder made."""
    out = tmp_path / "out"
    code, _, err = cli(capsys, "run", topology, "-o", out, *extra)
    assert code == 2, err
    assert where in err, err
    assert not out.exists()
    return err


# --------------------------------------------------------------------------- times and sizes
@pytest.mark.parametrize("args, where, text", [
    (["--stop", "1e308"], "--stop", "more than the 100000000 allowed"),
    (["--stop", "inf"], "--stop", "inf is not a finite number"),
    (["--stop=-inf"], "--stop", "-inf is not a finite number"),
    (["--stop", "nan"], "--stop", "nan is not a finite number"),
    (["--step", "1e-300"], "--step", "2e+300 base steps"),
    (["--step", "nan"], "--step", "> 0 s and finite"),
    (["--stop", "1e6"], "--stop", "pass --max-steps 1000000000"),
    (["--max-steps", "9" * 400], "--max-steps", "must be between 1 and 1e15"),
    (["--max-steps", "0"], "--max-steps", "must be between 1 and 1e15"),
])
def test_absurd_times_on_the_command_line(capsys, tmp_path, fmus, args, where, text):
    err = refused(capsys, tmp_path, write(tmp_path, good_doc(fmus)), *args, where=where)
    assert text in err


@pytest.mark.parametrize("edit, where", [
    (lambda d: d["experiment"].update(step=float("nan")), "$.experiment.step"),
    (lambda d: d["experiment"].update(start=float("-inf")), "$.experiment.start"),
    (lambda d: d["experiment"].update(stop=float("inf")), "$.experiment.stop"),
    (lambda d: d["experiment"].update(stop=1e308), "$.experiment.stop"),
    (lambda d: d["components"]["mass"].update(step=float("nan")), "$.components.mass.step"),
    (lambda d: d["components"]["mass"].update(step=1e308), "$.components.mass.step"),
    (lambda d: d["outputs"].update(interval=float("nan")), "$.outputs.interval"),
    (lambda d: d["outputs"].update(interval=1e308), "$.outputs.interval"),
    (lambda d: d["components"]["mass"]["parameters"].update(n=2**40), "$.components.mass.parameters.n"),
])
def test_non_finite_and_absurd_times_in_the_file(capsys, tmp_path, fmus, edit, where):
    path = write(tmp_path, json.dumps(doc_with(fmus, edit)))     # NaN / Infinity as JSON allows
    err = refused(capsys, tmp_path, path, where=where)
    assert str(path) in err


def test_max_steps_allows_a_long_run_and_bounds_a_short_one(tmp_path, fmus):
    path = write(tmp_path, good_doc(fmus))
    with pytest.raises(TopologyError) as info:
        load_topology(path, stop=1e6)                # 1e6 s / 1 ms (the base step) = 1e9 steps
    assert "pass --max-steps 1000000000" in str(info.value)
    assert load_topology(path, stop=1e6, max_steps=10**9).experiment.stop == 1e6
    with pytest.raises(TopologyError, match="more than the 100 allowed"):
        load_topology(path, max_steps=100)           # 1 s / 1 ms = 1000 steps
    assert MAX_STEPS == 10**8


# --------------------------------------------------------------------------- e0 expressions
@pytest.mark.parametrize("e0, text", [
    ("1/0", "division by zero"),
    ("9**9**9", "arithmetic error"),
    ("9" * 999, "too large for a double"),
    ("-" * 998 + "1", "nested deeper than 64 levels"),
    ("(" * 250 + "1" + ")" * 250, "too many nested parentheses"),
    ("1e999", "too large for a double"),
    ("2" + "**2" * 300, "nested deeper than 64 levels"),
    ("x" * 5000, "longer than 1000 characters"),
    ("1\x00", "null"),
])
def test_e0_expressions_that_cannot_be_computed(capsys, tmp_path, fmus, e0, text):
    doc = doc_with(fmus, lambda d: d["passivity"][1].update(e0=e0))
    err = refused(capsys, tmp_path, write(tmp_path, doc), where="$.passivity[1].e0")
    assert text in err
    assert len(err) < 2000                                  # long input is cut in the message


# --------------------------------------------------------------------------- archives
def _with_member(src: Path, dest: Path, member: str, data: bytes = b"x") -> Path:
    shutil.copy(src, dest)
    with zipfile.ZipFile(dest, "a", zipfile.ZIP_DEFLATED) as z:
        z.writestr(member, data)
    return dest


@pytest.mark.parametrize("member, text", [
    ("/etc/evil.txt", "absolute path"), ("resources\\evil.txt", "backslash"),
    ("../evil.txt", "'..' in the path"), ("C:/evil.txt", "drive or device letter"),
])
def test_fmu_with_unsafe_member_names(capsys, tmp_path, fmus, member, text):
    bad = _with_member(fmus["Mass"], tmp_path / "Mass.fmu", member)
    doc = doc_with(fmus, lambda d: d["components"]["mass"].update(fmu=str(bad)))
    err = refused(capsys, tmp_path, write(tmp_path, doc), where="$.components.mass.fmu")
    assert text in err and repr(member) in err


def test_archive_expansion_is_capped(capsys, tmp_path, fmus, monkeypatch):
    bomb = _with_member(fmus["Mass"], tmp_path / "Mass.fmu", "resources/zeros.bin", bytes(3 << 20))
    assert bomb.stat().st_size < 50_000                     # 3 MiB of zeros, a few kB zipped
    doc = doc_with(fmus, lambda d: d["components"]["mass"].update(fmu=str(bomb)))
    monkeypatch.setenv(archive.ENV_MAX_MB, "2")
    err = refused(capsys, tmp_path, write(tmp_path, doc), where="$.components.mass.fmu")
    assert "expands to 3.0 MiB, more than the 2 MiB allowed" in err
    with pytest.raises(archive.ArchiveError, match="more than the 2 MiB"):
        archive.extract(bomb, tmp_path / "x")               # the extractor refuses it too
    assert not (tmp_path / "x").exists()
    monkeypatch.setenv(archive.ENV_MAX_MB, "-1")
    err = refused(capsys, tmp_path, write(tmp_path, doc), where=archive.ENV_MAX_MB)
    monkeypatch.setenv(archive.ENV_MAX_MB, "4")
    assert archive.extract(bomb, tmp_path / "y") == tmp_path / "y"
    assert (tmp_path / "y" / "resources" / "zeros.bin").stat().st_size == 3 << 20


def _ssp(tmp_path: Path, fmus, extra: dict[str, bytes]) -> Path:
    ssd = SSD.format(mass=fmus["Mass"].name, spring=fmus["Spring"].name, stop="1.0", step="0.01")
    path = tmp_path / "sys.ssp"
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("SystemStructure.ssd", ssd)
        z.write(fmus["Mass"], f"resources/{fmus['Mass'].name}")
        z.write(fmus["Spring"], f"resources/{fmus['Spring'].name}")
        for name, data in extra.items():
            z.writestr(name, data)
    return path


def test_ssp_archive_unsafe_names_and_size(capsys, tmp_path, fmus, monkeypatch):
    err = refused(capsys, tmp_path, _ssp(tmp_path, fmus, {"/abs.txt": b"x"}), where="/abs.txt")
    assert "absolute path" in err
    err = refused(capsys, tmp_path, _ssp(tmp_path, fmus, {"a\\b.txt": b"x"}), where="a\\b.txt")
    monkeypatch.setenv(archive.ENV_MAX_MB, "1")
    err = refused(capsys, tmp_path, _ssp(tmp_path, fmus, {"big.bin": bytes(2 << 20)}),
                  where="sys.ssp")
    assert "more than the 1 MiB allowed" in err


# --------------------------------------------------------------------------- paths
def test_paths_longer_than_the_name_limit(capsys, tmp_path, fmus):
    long = "x" * (NAME_MAX + 45)
    topo = write(tmp_path, good_doc(fmus))
    refused(capsys, tmp_path, tmp_path / f"{long}.json", where="File name too long")
    refused(capsys, tmp_path, topo, "--energy", tmp_path / long, where="--energy")
    code, _, err = cli(capsys, "run", topo, "-o", tmp_path / long)
    assert code == 2 and "--output" in err and "File name too long" in err
    doc = doc_with(fmus, lambda d: d["components"]["mass"].update(fmu=str(tmp_path / f"{long}.fmu")))
    refused(capsys, tmp_path, write(tmp_path, doc), where="$.components.mass.fmu")


def test_output_that_is_a_file_or_under_a_file(capsys, tmp_path, fmus):
    topo = write(tmp_path, good_doc(fmus))
    afile = tmp_path / "afile"
    afile.write_text("keep me")
    for out, text in ((afile, "is an existing file"), (afile / "sub", "is a file, so")):
        code, _, err = cli(capsys, "run", topo, "-o", out)
        assert code == 2 and "--output" in err and text in err, err
    adir = tmp_path / "adir"
    adir.mkdir()
    code, _, err = cli(capsys, "check", topo, "--junit", adir)
    assert code == 2 and "--junit: " in err and "is an existing folder" in err
    code, _, err = cli(capsys, "check", topo, "--junit", afile / "r.xml")
    assert code == 2 and "--junit: " in err
    code, _, err = cli(capsys, "graph", topo, "-o", afile / "x.png")
    assert code == 2 and "is a file, so the file" in err
    assert afile.read_text() == "keep me" and list(adir.iterdir()) == []


def test_bad_input_found_after_loading_leaves_no_folder_and_no_old_run(capsys, tmp_path, fmus):
    """These FMUs have no binary: the engine refuses them (exit 2) after the folder lock;
    a folder it created is removed, an earlier run's files in an existing one are gone
    (never an old summary.json beside nothing), other files stay."""
    topo = write(tmp_path, good_doc(fmus))
    code, _, err = cli(capsys, "run", topo, "-o", tmp_path / "new")
    assert code == 2 and "component 'mass': cannot load" in err
    assert not (tmp_path / "new").exists()
    old = tmp_path / "old"
    old.mkdir()
    for name in ("summary.json", "results.csv", "energy.csv", "notes.txt"):
        (old / name).write_text("from an earlier run")
    code, _, _ = cli(capsys, "run", topo, "-o", old)
    assert code == 2 and sorted(p.name for p in old.iterdir()) == ["notes.txt"]


def test_output_checked_before_any_fmu_is_built_or_loaded(capsys, tmp_path, monkeypatch):
    """A bad -o is refused before the topology (here one that names built-in FMUs) loads."""
    import cosim.engine.structure.topology as topology
    monkeypatch.setattr(topology, "load_topology", lambda *a, **k: pytest.fail("loaded"))
    (tmp_path / "afile").write_text("")
    code, _, err = cli(capsys, "run", "teleop_foam", "-o", tmp_path / "afile")
    assert code == 2 and "--output" in err


# --------------------------------------------------------------------------- fuzzing
SSD = """<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
 xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
 xmlns:osp="http://opensimulationplatform.com/SSP/OSPAnnotations" name="fz" version="1.0">
 <ssd:System name="s"><ssd:Elements>
  <ssd:Component name="mass" source="resources/{mass}"/>
  <ssd:Component name="spring" source="resources/{spring}"/>
 </ssd:Elements><ssd:Connections>
  <ssd:Connection startElement="mass" startConnector="x" endElement="spring" endConnector="x"/>
  <ssd:Connection startElement="spring" startConnector="f" endElement="mass" endConnector="f">
   <ssc:LinearTransformation factor="-1" offset="0"/></ssd:Connection>
 </ssd:Connections></ssd:System>
 <ssd:DefaultExperiment startTime="0" stopTime="{stop}"><ssd:Annotations>
  <ssc:Annotation type="com.opensimulationplatform"><osp:Algorithm>
   <osp:FixedStepAlgorithm baseStepSize="{step}"/></osp:Algorithm></ssc:Annotation>
 </ssd:Annotations></ssd:DefaultExperiment>
</ssd:SystemStructureDescription>
"""
OSP = """<?xml version="1.0" encoding="UTF-8"?>
<OspSystemStructure xmlns="http://opensimulationplatform.com/MSMI/OSPSystemStructure" version="0.1">
 <StartTime>0.0</StartTime><EndTime>{stop}</EndTime><BaseStepSize>{step}</BaseStepSize>
 <Simulators><Simulator name="mass" source="{mass}"/><Simulator name="spring" source="{spring}"/>
 </Simulators><Connections><VariableConnection><Variable simulator="mass" name="x"/>
 <Variable simulator="spring" name="x"/></VariableConnection></Connections>
</OspSystemStructure>
"""

HOSTILE_TEXT = ["", "a", "a.b", "mass.x", "1/0", "9**9**9", "9" * 400, "-" * 998 + "1", "nan",
                "inf", "-1", "0", "1e308", "1e-300", "\x00", "x" * 300, "../../etc/passwd",
                "/abs", "C:\\x", "&amp;", "]]>", "<a>", "\u00e9\u4e2d", "mass.x=1", "%s%n"]
HOSTILE_NUMBERS = [float("nan"), float("inf"), float("-inf"), 1e308, -1e308, 5e-324, 0, -1,
                   2**64, 10**400, 0.5, 1]
json_leaf = st.one_of(st.none(), st.booleans(), st.sampled_from(HOSTILE_NUMBERS),
                      st.floats(allow_nan=True), st.integers(), st.sampled_from(HOSTILE_TEXT),
                      st.text(max_size=20))
json_value = st.recursive(json_leaf, lambda kids: st.one_of(
    st.lists(kids, max_size=3), st.dictionaries(st.sampled_from(HOSTILE_TEXT + ["e0", "step"]),
                                                kids, max_size=3)), max_leaves=6)
#: ``COSIM_FUZZ_SCALE=10`` runs ten times the examples (about 1000: a deeper search).
SCALE = int(os.environ.get("COSIM_FUZZ_SCALE", "1"))


def fuzz(examples: int):
    """Hypothesis settings: ``examples * SCALE`` examples, no deadline, no example database."""
    return settings(max_examples=examples * SCALE, deadline=None, database=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture,
                                           HealthCheck.too_slow])


def _paths(doc, prefix=()):
    """Every JSON path (tuple of keys) in ``doc``."""
    yield prefix
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            yield from _paths(v, (*prefix, i))


def _mutate(doc, path, value, delete: bool):
    if not path:
        return value
    parent = doc
    for key in path[:-1]:
        parent = parent[key]
    if delete and isinstance(parent, dict):
        del parent[path[-1]]
    else:
        parent[path[-1]] = value
    return doc


def _exit_ok(code) -> None:
    assert code in (0, 2, 3), code


@fuzz(40)
@given(data=st.data())
def test_fuzz_topology_documents(capsys, tmp_path, fmus, data):
    doc = good_doc(fmus)
    for _ in range(data.draw(st.integers(1, 3))):
        paths = list(_paths(doc))
        path = data.draw(st.sampled_from(paths))
        doc = _mutate(doc, path, data.draw(json_value), data.draw(st.booleans()))
    text = json.dumps(doc)
    if data.draw(st.booleans()):                       # and bytes that are not even JSON
        cut = data.draw(st.integers(0, len(text)))
        text = text[:cut] + data.draw(st.sampled_from(["", "\x00", "{", "]", "\ud800", "\xff"]))
    path = tmp_path / "fuzz.json"
    path.write_text(text, encoding="utf-8", errors="surrogatepass")
    command = data.draw(st.sampled_from(["graph", "run", "inspect"]))
    argv = [command, path] + (["-o", tmp_path / "out"] if command == "run" else [])
    code, _, _ = cli(capsys, *argv)
    _exit_ok(code)


@pytest.mark.filterwarnings("ignore:Duplicate name")
@fuzz(30)
@given(data=st.data())
def test_fuzz_ssp_and_osp_files(capsys, tmp_path, fmus, data):
    attr = st.one_of(st.sampled_from(HOSTILE_TEXT), st.text(max_size=10))
    fields = {k: data.draw(attr) if data.draw(st.booleans()) else v
              for k, v in (("mass", fmus["Mass"].name), ("spring", fmus["Spring"].name),
                           ("stop", "1.0"), ("step", "0.01"))}
    esc = {k: v.replace("&", "&amp;").replace("<", "&lt;").replace('"', "&quot;")
           if data.draw(st.booleans()) else v for k, v in fields.items()}
    kind = data.draw(st.sampled_from(["ssd", "ssp", "osp"]))
    folder = tmp_path / "sys"
    shutil.rmtree(folder, ignore_errors=True)
    (folder / "resources").mkdir(parents=True)
    for f in fmus.values():
        shutil.copy(f, folder / "resources" / f.name)
        shutil.copy(f, folder / f.name)
    if kind == "osp":
        target = folder / "OspSystemStructure.xml"
        target.write_text(OSP.format(**esc), encoding="utf-8", errors="surrogatepass")
    else:
        target = folder / "SystemStructure.ssd"
        target.write_text(SSD.format(**esc), encoding="utf-8", errors="surrogatepass")
    if kind == "ssp":
        members = data.draw(st.lists(st.sampled_from(["ok.txt", "/abs", "..\\x", "../x", "a:b",
                                                      "SystemStructure.ssd"]), max_size=2))
        ssp = tmp_path / "sys.ssp"
        with zipfile.ZipFile(ssp, "w") as z:
            for f in sorted(folder.rglob("*")):
                if f.is_file():
                    z.write(f, f.relative_to(folder).as_posix())
            for m in members:
                z.writestr(m, b"x")
        target = ssp
    args = data.draw(st.lists(st.sampled_from(["--stop", "--step", "--algorithm", "--set",
                                               "--energy"]), max_size=2, unique=True))
    argv = ["run", target, "-o", tmp_path / "out"]
    for a in args:
        argv += [a, data.draw(st.sampled_from(HOSTILE_TEXT + ["0.5", "jacobi", str(target)]))]
    code, _, _ = cli(capsys, *argv)
    _exit_ok(code)


@fuzz(30)
@given(data=st.data())
def test_fuzz_command_lines(capsys, tmp_path, fmus, data, monkeypatch):
    monkeypatch.chdir(tmp_path)                          # default output folders land here
    topo = write(tmp_path, good_doc(fmus))
    afile = tmp_path / "afile"
    afile.write_text("x")
    (tmp_path / "adir").mkdir(exist_ok=True)
    garbage = tmp_path / "garbage.csv"                 # a loop file of binary bytes
    garbage.write_bytes(bytes(range(256)) * 3)
    value = st.sampled_from(HOSTILE_TEXT + [str(topo), str(afile), str(afile / "x"), "adir",
                                            str(garbage), "/proc/x", "-1e308", "1e-320",
                                            "mass.c=0.1,0.2", "mass.c=0:1:1000000000", "0.5",
                                            "3", "99999999999999999999", "-o", "--help"])
    command = data.draw(st.sampled_from(["run", "check", "graph", "inspect", "schema", "export",
                                         "identify", "analyze", "sweep", "nonsense"]))
    options = {"run": ["-o", "--stop", "--step", "--algorithm", "--set", "--energy",
                       "--max-steps", "-b", "-d", "--interval", "--coupling", "--feedthrough",
                       "--log-level", "--input"],
               "check": ["-o", "--junit", "--stop", "--step", "--set", "--max-steps", "-b", "-d",
                         "--interval", "--log-level"],
               "graph": ["-o"], "inspect": [], "schema": [],
               "export": ["-o", "--format", "--stop", "--set", "--expose"],
               "identify": ["-o", "--elements", "--friction", "--x-column", "--f-column",
                            "--min-delta", "--component"],
               "analyze": ["-o", "--env", "--set", "--fmin", "--fmax", "--depth", "--df-velocity",
                           "--period", "--pade-order"],
               "sweep": ["-o", "--grid", "--set", "--stop", "--step", "--max-steps", "--max-points",
                         "-b", "-d", "--interval", "--algorithm", "--coupling", "--feedthrough",
                         "--keep-runs"],
               "nonsense": []}[command]
    argv = [command]
    if data.draw(st.booleans()) or command != "sweep":      # ("" would run the default topology)
        first = st.just(str(garbage)) if command == "identify" else st.just(str(topo))
        argv.append(data.draw(st.one_of(first, value.filter(bool))))
    for opt in data.draw(st.lists(st.sampled_from(options or ["-x"]), max_size=3)):
        argv += [opt, data.draw(value)]
    if command == "sweep":
        argv += ["--workers", "0", "--metrics", "none"]
    code, _, _ = cli(capsys, *argv)
    _exit_ok(code)


# --------------------------------------------------------------------------- names that are paths
def _named(tmp_path: Path, name: str) -> Path:
    """teleop_foam with another ``name``, in a file of its own."""
    doc = json.loads(Path(load_topology("teleop_foam").source).read_text())
    doc["name"] = name
    path = tmp_path / "named.json"
    path.write_text(json.dumps(doc))
    return path


def _tree(folder: Path) -> set[str]:
    return {str(p.relative_to(folder)) for p in folder.rglob("*")}


@pytest.mark.parametrize("name", ["/", "../../X", "ABSOLUTE", "a\x00b\x1b<&", ".", "\u00e9/..\\x"])
def test_a_name_that_is_a_path_stays_a_folder_name(capsys, tmp_path, builtin_dir, monkeypatch, name):
    """The name is data: run, check and analyze write under their default folder (or -o),
    in a folder named by ``file_name``; nothing is written beside or above it."""
    from cosim.cli.common import file_name
    victim = tmp_path / "victim"
    victim.mkdir()
    (victim / "results.csv").write_text("keep me")
    name = str(victim) if name == "ABSOLUTE" else name
    topo = _named(tmp_path, name)
    work = tmp_path / "work" / "deeper"
    work.mkdir(parents=True)
    monkeypatch.chdir(work)
    root_before = set(os.listdir("/"))
    safe = file_name(name)
    assert "/" not in safe and "\x00" not in safe and not safe.startswith(".") and safe
    code, out, _ = cli(capsys, "run", topo, "--stop", "0.01")
    assert code == 0 and f"cosim-results/{safe}/" in out
    code, _, _ = cli(capsys, "check", topo, "--stop", "0.01", "-o", "out", "--junit", "out/j.xml")
    assert code in (0, 1, 4)
    import xml.etree.ElementTree as ET
    suite = ET.parse(work / "out" / "j.xml").getroot()[0]            # valid XML, whatever the name
    assert suite.get("name") == name.replace("\x00", "\\x00").replace("\x1b", "\\x1b")
    assert _tree(work) >= {f"cosim-results/{safe}/summary.json", f"out/{safe}/summary.json"}
    assert {p.split("/")[0] for p in _tree(work)} == {"cosim-results", "out"}
    assert sorted(os.listdir(tmp_path)) == ["named.json", "victim", "work"]
    assert _tree(tmp_path / "work") == {"deeper", *(f"deeper/{p}" for p in _tree(work))}
    assert (victim / "results.csv").read_text() == "keep me" and _tree(victim) == {"results.csv"}
    assert set(os.listdir("/")) == root_before
    summary = json.loads((work / "cosim-results" / safe / "summary.json").read_text())
    assert summary["name"] == name                                   # kept for display


@pytest.mark.slow
def test_sweep_and_analyze_default_folders_keep_a_path_name_inside(capsys, tmp_path, builtin_dir,
                                                                  monkeypatch):
    from cosim.cli.common import file_name
    topo = _named(tmp_path, "../../X")
    work = tmp_path / "a" / "b"
    work.mkdir(parents=True)
    monkeypatch.chdir(work)
    code, _, _ = cli(capsys, "sweep", topo, "--workers", "0", "--stop", "0.01", "--metrics", "none",
                     "--grid", "compensator.delta_c1=1e-4")
    assert code == 0
    code, _, _ = cli(capsys, "analyze", topo)
    assert code == 0
    safe = file_name("../../X")
    assert (work / "cosim-results" / f"{safe}-sweep" / "sweep.csv").is_file()
    assert (work / "cosim-results" / f"{safe}-analysis" / "analysis.json").is_file()
    assert sorted(os.listdir(tmp_path)) == ["a", "named.json"] and os.listdir(tmp_path / "a") == ["b"]
    assert sorted(os.listdir(work)) == ["cosim-results"]


def test_file_name_keeps_plain_names_and_separates_the_others():
    from cosim.cli.common import file_name
    assert file_name("teleop_foam") == "teleop_foam" and file_name("a-1.b") == "a-1.b"
    made = {file_name(n) for n in ("/", "//", "../../X", "..", ".", "", "x" * 300, "a/b", "a_b ")}
    assert len(made) == 9 and all(0 < len(m) <= 100 and "/" not in m and m[0] != "." for m in made)


# --------------------------------------------------------------------------- grids
def test_a_grid_is_counted_before_it_is_made(capsys):
    from cosim.engine.sweep import MAX_POINTS, Linspace, parse_grid
    code, _, err = cli(capsys, "sweep", "teleop_foam", "--workers", "0", "--grid",
                       "compensator.delta_c1=0:1:1000000000")
    assert code == 2 and "1e+09 points" in err and "--max-points" in err and "--grid" in err
    code, _, err = cli(capsys, "sweep", "teleop_foam", "--workers", "0", "--grid",
                       "compensator.delta_c1=0:1:1001", "--grid", "compensator.k_c1=0:1:1000")
    assert code == 2 and "1.001e+06 points (1001 x 1000)" in err
    grid = parse_grid(["a.x=0:1:1000000000"], max_points=10**9)      # allowed: nothing made
    assert isinstance(grid[0][1], Linspace) and len(grid[0][1]) == 10**9
    assert grid[0][1][-1] == 1.0 and grid[0][1][1] == 1 / 999_999_999 and MAX_POINTS == 10**6
    code, _, err = cli(capsys, "sweep", "teleop_foam", "--grid", "compensator.delta_c1=1:1:3",
                       "--workers", "0")
    assert code == 2 and "repeats values" in err


@pytest.mark.parametrize("a, b, n", [(0, 1, 7), (2e-5, 8e-4, 5), (-3.3, 1e3, 1001), (1, 1, 1),
                                     (5e-324, 1e-300, 9)])
def test_a_lazy_range_has_numpys_values_bit_for_bit(a, b, n):
    import numpy as np
    from cosim.engine.sweep import Linspace
    assert [float(x) for x in np.linspace(a, b, n)] == list(Linspace(a, b, n))


def test_a_huge_grid_is_refused_in_flat_memory(tmp_path):
    """The 1e9-point grid under a 300 MB address-space ceiling: refused by its count (a list of
    its values alone would take 8 GB)."""
    import subprocess
    import sys
    limit = 300 * 2**20
    code = ("import resource, sys; resource.setrlimit(resource.RLIMIT_AS, (%d, %d)); "
            "from cosim.cli import main; sys.exit(main(['sweep', 'teleop_foam', '--workers', '0', "
            "'--grid', 'compensator.delta_c1=0:1:1000000000', '--grid', "
            "'compensator.k_c1=0:1:1000000000', '--max-points', '1000000000000000']))") % (limit, limit)
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, cwd=tmp_path)
    assert done.returncode == 2, done.stderr
    assert "1e+18 points" in done.stderr and "Traceback" not in done.stderr


# --------------------------------------------------------------------------- readers
@pytest.mark.parametrize("content, text", [
    (bytes(range(256)) * 4, "line 2: not UTF-8 text (invalid start byte at byte 128)"),
    (b"joint.q1,controller.f_s\n1,2\n" + b"\xff\xfe" * 10, "line 3: not UTF-8 text"),
    (b"joint.q1,controller.f_s\n1," + b"9" * 200_000 + b"\n", "line 2: not CSV"),
    (b"joint.q1,controller.f_s\n" + b"1e308,1\n2,2\n3,3\n", "line 2: 'joint.q1' = 1e+308"),
])
def test_identify_of_bytes_that_are_not_a_loop(capsys, tmp_path, content, text):
    loop = tmp_path / "loop.csv"
    loop.write_bytes(content)
    code, _, err = cli(capsys, "identify", loop, "-o", tmp_path / "p.json")
    assert code == 2 and str(loop) in err and text in err, err
    assert not (tmp_path / "p.json").exists()


@pytest.mark.parametrize("args, named", [
    (["--fmax", "1e308"], "argument --fmax: '1e308' is outside [1e-06, 1e+09] Hz"),
    (["--fmin", "nan"], "argument --fmin: 'nan' is outside"),
    (["--fmin", "-1"], "argument --fmin"), (["--fmax", "1e-7"], "argument --fmax"),
    (["--depth", "1e308"], "argument --depth: '1e308' is outside [0, 1] m"),
    (["--df-velocity", "inf"], "df_velocity must be a positive number"),
    (["--df-velocity", "1e-400"], "df_velocity must be a positive number"),
    (["--period", "inf"], "period must be a positive number"),
    (["--pade-order", "99999999999"], "pade_order must be an integer in 1..10")])
def test_analyze_absurd_numbers_name_the_option(capsys, tmp_path, args, named):
    code, _, err = cli(capsys, "analyze", "teleop_foam", "-o", tmp_path / "an", *args)
    assert code == 2 and named in err, err
    assert not (tmp_path / "an").exists()


# --------------------------------------------------------------------------- JSON duplicate keys
def test_a_key_given_twice_is_bad_input_at_its_path(capsys, tmp_path, fmus):
    text = json.dumps(good_doc(fmus))
    text = text.replace('"components": {', '"components": {"mass": {"fmu": "gone.fmu"}, ', 1)
    text = text.replace('"k": 400.0', '"k": 400.0, "k": 1.0', 1)
    text = text.replace('{"name": "mass_spring"', '{"name": "a", "name": "mass_spring"', 1)
    err = refused(capsys, tmp_path, write(tmp_path, text), where="$.components.mass: key given twice")
    assert "$.components.spring.parameters.k: key given twice" in err and "$.name: key" in err
    energy = tmp_path / "e.json"
    energy.write_text('{"bonds": [], "bonds": []}')
    osp = tmp_path / "OspSystemStructure.xml"
    osp.write_text(OSP.format(mass=fmus["Mass"], spring=fmus["Spring"], stop=1, step=0.01))
    err = refused(capsys, tmp_path, osp, "--energy", energy, where="$.bonds: key given twice")
    assert str(energy) in err


# --------------------------------------------------------------------------- unusable outputs
@pytest.mark.parametrize("argv", [
    ["run", "TOPO", "-o", "/proc/x"], ["check", "TOPO", "-o", "/proc/x"],
    ["check", "TOPO", "--junit", "/proc/x.xml"], ["sweep", "TOPO", "--grid", "mass.c=1,2",
                                                  "--workers", "0", "-o", "/proc/x"],
    ["build", "-o", "/proc/x"], ["graph", "TOPO", "-o", "/proc/x.png"],
    ["identify", "LOOP", "-o", "/proc/x.json"], ["analyze", "teleop_foam", "-o", "/proc/x"],
    ["export", "TOPO", "--format", "ssp", "-o", "/proc/x.ssp"],
    ["run", "TOPO", "-o", "/sys/x/y"]])
def test_unusable_output_paths_are_refused_before_any_work(capsys, tmp_path, fmus, monkeypatch, argv):
    if not Path("/proc/self").is_dir():
        pytest.skip("no /proc here")
    import cosim.engine.structure.topology as topology
    monkeypatch.setattr(topology, "load_topology", lambda *a, **k: pytest.fail("loaded"))
    monkeypatch.setattr(topology, "load_document", lambda *a, **k: pytest.fail("loaded"))
    loop = tmp_path / "loop.csv"
    loop.write_text("joint.q1,controller.f_s\n")
    subst = {"TOPO": str(write(tmp_path, good_doc(fmus))), "LOOP": str(loop)}
    code, _, err = cli(capsys, *[subst.get(a, a) for a in argv])
    option = "--junit" if "--junit" in argv else "--output"
    assert code == 2 and f"{option}: cannot write" in err, err


def test_a_binary_that_cannot_load_leaves_no_lock_and_no_folders(capsys, tmp_path, fmus, monkeypatch):
    """fmpy changes into the binary's folder and stays there when the binary does not load:
    the lock (and the folders made for -o a/b/c) are still found and removed."""
    broken = {}
    for name, src in fmus.items():
        broken[name] = tmp_path / src.name
        shutil.copy(src, broken[name])
        with zipfile.ZipFile(broken[name], "a") as z:
            z.writestr(f"binaries/linux64/{name}.so", b"\x7fELF not a library")
    topo = write(tmp_path, good_doc(broken))
    monkeypatch.chdir(tmp_path)
    (tmp_path / "old").mkdir()
    for out in ("old", "a/b/c"):
        code, _, err = cli(capsys, "run", topo, "-o", out)
        assert code == 2 and "cannot load" in err and "Failed to load shared library" in err
        assert Path.cwd() == tmp_path
    assert list((tmp_path / "old").iterdir()) == [] and not (tmp_path / "a").exists()
    code, _, err = cli(capsys, "run", topo, "-o", "old")
    assert "took over the lock" not in err


@pytest.mark.slow
def test_the_next_build_removes_what_a_killed_build_left(tmp_path):
    """SIGKILL during an FMU build leaves its ``.NAME-xxxx`` folder; the next build into the
    same cache (under the cache's lock) removes it."""
    import signal
    import subprocess
    import sys
    import time
    from cosim.teleop.builtin import fmu_path
    cache = tmp_path / "cache"
    code = f"from cosim.teleop.builtin import fmu_path; fmu_path('Environment', {str(cache)!r})"
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    t0 = time.monotonic()
    while not list(cache.glob(".Environment-*/src/*")) and time.monotonic() - t0 < 60:
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert list(cache.glob(".Environment-*")), "the build was not caught in the act"
    (cache / ".fmu_loader-0123456789abcdef.4242.tmp").write_bytes(b"half a compiler output")
    assert fmu_path("Environment", cache).is_file()
    assert not list(cache.glob(".Environment-*")) and not list(cache.glob("*.tmp"))


# --------------------------------------------------------------------------- full file systems
@pytest.fixture()
def tiny_fs(tmp_path):
    """A 1 MB tmpfs of 8 inodes (skipped where mounting is not permitted); unmounted after."""
    import subprocess
    mnt = tmp_path / "tiny"
    mnt.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1M,nr_inodes=8", "tmpfs", str(mnt)],
                          capture_output=True, text=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here (needs root): {done.stderr.strip() or done.returncode}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def test_out_of_inodes_leaves_no_parent_folders(capsys, tmp_path, fmus, tiny_fs):
    topo = write(tmp_path, good_doc(fmus))
    made = 0
    try:
        while True:                                   # use up the inodes
            (tiny_fs / f"f{made}").touch()
            made += 1
    except OSError:
        pass
    code, _, err = cli(capsys, "run", topo, "-o", tiny_fs / "a" / "b" / "c")
    assert code == 2 and "--output: cannot write" in err and "No space left on device" in err, err
    assert sorted(p.name for p in tiny_fs.iterdir()) == sorted(f"f{i}" for i in range(made))


def test_out_of_space_names_the_file(capsys, tmp_path, tiny_fs):
    from test_identify import model_force
    from cosim.teleop.reproduction.fig8 import multi_amplitude_path
    q = multi_amplitude_path()[::10]
    f = model_force(q, [10000.0, 1000.0], [1e-4, 8e-4])
    loop = tmp_path / "loop.csv"
    loop.write_text("joint.q1,controller.f_s\n" + "".join(f"{float(a)!r},{float(b)!r}\n" for a, b in zip(q, f)))
    with open(tiny_fs / "filler", "wb", buffering=0) as fill:      # use up the space
        try:
            while True:
                fill.write(b"\0" * 65536)
        except OSError:
            pass
    out = tiny_fs / "params.json"
    code, _, err = cli(capsys, "identify", loop, "-o", out)
    assert code == 3 and f"{out}: cannot write it: No space left on device" in err, err
    assert not out.exists()


def test_a_sweep_folder_holding_bytes_that_are_no_sweep_csv(capsys, tmp_path, fmus):
    topo = write(tmp_path, good_doc(fmus))
    out = tmp_path / "sweep"
    out.mkdir()
    for name, content in (("sweep.csv", bytes(range(128, 256))), ("sweep.json", b'{"a": 1, "a": 2}')):
        (out / name).write_bytes(content)
        code, _, err = cli(capsys, "sweep", topo, "--grid", "mass.c=0.1,0.2", "--workers", "0",
                           "--metrics", "none", "-o", out)
        assert code == 2 and str(out / name) in err, err
        assert sorted(p.name for p in out.iterdir()) == [name]          # nothing written
        (out / name).unlink()
