"""The layers of docs/architecture.md hold in the code: the import graph obeys its table, has no cycle,
the generic engine names no teleoperator component or variable, and the command line starts light."""

from __future__ import annotations

import ast
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = {"cosim": ROOT / "orchestration" / "cosim", "teleop_models": ROOT / "src" / "teleop_models",
            "teleop_fmus": ROOT / "fmus"}
PROJECT = tuple(PACKAGES)


def _modules() -> dict[str, Path]:
    found = {}
    for top, folder in PACKAGES.items():
        for path in folder.rglob("*.py"):
            parts = path.relative_to(folder).with_suffix("").parts
            name = ".".join((top, *parts))
            found[name[: -len(".__init__")] if name.endswith(".__init__") else name] = path
    return found


def _imports(name: str, path: Path) -> set[str]:
    """Project modules imported anywhere in the file (module level or inside functions)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")
                anchor = anchor[: len(anchor) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            out.add(base)
            out |= {f"{base}.{a.name}" for a in node.names}
    return {m for m in out if m.split(".")[0] in PROJECT}


def _resolve(target: str, modules: dict) -> str | None:
    """The module a dotted import names (``from a.b import c``: ``a.b.c`` if a module, else ``a.b``)."""
    while target and target not in modules:
        target = target.rpartition(".")[0]
    return target or None


def _layer_table() -> list[tuple[str, tuple[str, ...]]]:
    text = (ROOT / "docs" / "architecture.md").read_text(encoding="utf-8")
    section = text.split("## Layers", 1)[1].split("\n## ", 1)[0]
    rows = []
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 3 and cells[0].startswith("`"):
            allowed = tuple(re.findall(r"`([\w.]+)`", cells[2]))
            rows.append((cells[0].strip("`"), allowed))
    return rows


def _graph():
    modules = _modules()
    return modules, {m: {t for t in (_resolve(i, modules) for i in _imports(m, p)) if t and t != m}
                     for m, p in modules.items()}


def _owner(module: str, rows) -> tuple[str, tuple[str, ...]] | None:
    best = None
    for package, allowed in rows:
        if module == package or module.startswith(package + "."):
            if best is None or len(package) > len(best[0]):
                best = (package, allowed)
    return best


def _allowed(target: str, allowed: tuple[str, ...]) -> bool:
    return any(target == a or target.startswith(a + ".") for a in allowed if a.split(".")[0] in PROJECT) \
        or (target == "cosim" and "cosim" in allowed)


def test_the_layer_table_covers_every_package():
    rows = _layer_table()
    assert {p for p, _ in rows} >= {"teleop_models", "teleop_fmus", "cosim.engine", "cosim.teleop", "cosim.cli"}
    modules, _ = _graph()
    unowned = [m for m in modules if m not in ("cosim", "cosim.__main__", "cosim.exit_codes")
               and _owner(m, rows) is None]
    assert not unowned


def test_every_import_is_allowed_by_the_layer_table():
    rows = _layer_table()
    modules, graph = _graph()
    wrong = []
    for module, targets in graph.items():
        owner = _owner(module, rows)
        if owner is None:
            continue
        for target in targets:
            if not (_allowed(target, owner[1]) or _owner(target, rows) == owner):
                wrong.append(f"{module} imports {target} (layer {owner[0]} may import {', '.join(owner[1])})")
    assert not wrong, "\n".join(wrong)


def test_no_import_cycle():
    _, graph = _graph()
    index, low, stack, on, cycles, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            # a package and its own submodule (``cosim.cli`` -> ``cosim.cli.main``) is no cycle of code
            if len(comp) > 1 and not all(c.startswith(min(comp, key=len)) for c in comp):
                cycles.append(sorted(comp))

    sys.setrecursionlimit(10000)
    for v in graph:
        if v not in index:
            visit(v)
    assert not cycles, cycles


def _teleop_names() -> set[str]:
    """Built-in FMU names and every ``component.variable`` the shipped topologies connect or record."""
    from cosim.teleop import builtin
    from cosim.teleop.catalog import topologies
    names = {n for n in builtin.BUILTIN_FMUS if n != "SignalSum"}   # SignalSum: a generic summing junction
    for path in topologies().values():
        doc = json.loads(path.read_text(encoding="utf-8"))
        names |= set(re.findall(r"\b[a-z_]+\.[A-Za-z_]\w*\b", json.dumps(doc.get("connections", []))))
        names |= set(re.findall(r"\b[a-z_]+\.[A-Za-z_]\w*\b", json.dumps(doc.get("outputs", {}))))
    return {n for n in names if not n.endswith((".fmu", ".json"))}


def test_the_engine_names_no_teleoperator_component_or_variable():
    names = _teleop_names()
    assert "TendonJoint" in names and any("." in n for n in names)
    pattern = re.compile(r"(?<![\w.])(" + "|".join(map(re.escape, sorted(names))) + r"|teleop\w*)(?![\w-])")
    hits = []
    for path in (PACKAGES["cosim"] / "engine").rglob("*"):
        if path.suffix in (".py", ".json"):
            for i, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
                for m in pattern.finditer(line):
                    hits.append(f"{path.relative_to(ROOT)}:{i}: {m.group(0)}")
    assert not hits, "\n".join(hits)


def _modules_after(code: str) -> set[str]:
    probe = f"import sys\n{code}\nprint(' '.join(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return set(out.stdout.split()[-1:] and out.stdout.splitlines()[-1].split())


HEAVY = ("control", "scipy", "dask", "distributed", "matplotlib", "fmpy")


def test_cosim_help_imports_nothing_heavy():
    loaded = _modules_after("from cosim.cli import main\nimport contextlib, io\n"
                            "with contextlib.redirect_stdout(io.StringIO()):\n    main(['--help'])")
    assert not {m.split(".")[0] for m in loaded} & set(HEAVY)


@pytest.mark.fmu
def test_cosim_run_and_check_import_neither_control_scipy_nor_dask(builtin_fmus, tmp_path):
    code = ("from cosim.cli import main\nimport contextlib, io\n"
            "with contextlib.redirect_stdout(io.StringIO()):\n"
            f"    assert main(['run', 'teleop_foam', '--stop', '0.01', '-o', r'{tmp_path / 'r'}']) == 0\n"
            f"    assert main(['check', 'teleop_foam', '--stop', '0.01']) in (0, 4)\n")
    loaded = {m.split(".")[0] for m in _modules_after(code)}
    assert not loaded & {"control", "scipy", "dask", "distributed"}


def test_a_closed_pipe_is_no_error():
    """``cosim schema | head -1``: the reader left before cosim wrote; exit 0, no traceback."""
    proc = subprocess.Popen([sys.executable, "-m", "cosim", "schema"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    proc.stdout.close()                      # the reader is gone before the first write
    stderr = proc.stderr.read()
    assert proc.wait(timeout=120) == 0, stderr
    assert "Traceback" not in stderr and "BrokenPipe" not in stderr
