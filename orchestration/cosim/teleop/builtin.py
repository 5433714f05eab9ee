"""The built-in FMUs: their names, and building and caching them.

A built-in FMU is made by ``pythonfmu build`` (run in a subprocess with this
interpreter) from the script ``<teleop_fmus>/<Name>.py``, bundling the
``teleop_fmus`` and ``teleop_models`` packages into the FMU's resources so it
runs in a Python that has only its standard library. On Linux x86-64 the
FMU's ``binaries/linux64/<Name>.so`` is then the self-starting loader
(:mod:`cosim.teleop.fmu_loader`, compiled with the system C compiler), so the FMU
also loads into hosts that are not Python processes; without a compiler it
keeps pythonfmu's binary (a :class:`~cosim.teleop.fmu_loader.LoaderWarning` says so).

The build never imports those packages: it only *locates* their folders with
:func:`importlib.util.find_spec` (which does not execute them).

Caching: ``<build_dir>/<Name>.fmu`` carries, in ``resources/cosim_build.json``,
a SHA-256 of everything it was made from (the script, both packages' sources,
the pythonfmu version, the build options and the loader's
:func:`~cosim.teleop.fmu_loader.fingerprint`: its source, the C compiler found and
the recorded Python). :func:`fmu_path` rebuilds when
the FMU is missing or that hash differs from the current sources (stale).
Builds happen in a private temporary folder inside ``build_dir`` and end with
an atomic :func:`os.replace`, under an advisory lock on the build folder
(``flock`` of the folder itself, so no lock file is left), so two processes
building at once never see a half-written FMU. A relative
``build_dir`` or ``$COSIM_FMU_DIR`` is taken against the current directory at
the call (and made absolute before anything runs in another folder).

Progress: each build is announced on the logger :data:`BUILD_LOGGER`
(``cosim.build``, level INFO) as ``building FMU NAME (k/n)...`` before and
``built FMU NAME in S s`` after, where ``n`` counts the built-in FMUs not
yet built (or stale) when the first build of the process began; a library
user sees nothing unless that logger has a handler (the command line shows
these lines on stderr).
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.machinery
import json
import logging
import os
import shutil
import subprocess
import sys
import tempfile
import time
import zipfile
from pathlib import Path
from typing import Iterator

from cosim.teleop import fmu_loader

__all__ = ["BUILTIN_FMUS", "BUILD_LOGGER", "BuildError", "default_build_dir", "fmu_path", "build_all",
           "is_builtin", "source_hash", "announce"]

#: Names of the built-in FMUs (model identifiers = script file names). ``SignalSum``
#: (pure Python, a summing junction) stands in for summed connections in SSP exports.
BUILTIN_FMUS: tuple[str, ...] = ("FrictionCompensator", "TendonJoint", "TeleopController",
                                 "Environment", "Manipulator", "Operator", "SignalSum")

#: pythonfmu build options: get/set and serialise FMU state; no external tool needed.
BUILD_OPTIONS: tuple[str, ...] = ("--handle-state", "--serialize-state", "--no-external-tool")

#: Where build progress goes (module docstring).
BUILD_LOGGER = logging.getLogger("cosim.build")

_SCRIPTS_PACKAGE = "teleop_fmus"
_MODELS_PACKAGE = "teleop_models"
_STAMP = "cosim_build.json"


class BuildError(RuntimeError):
    """A built-in FMU could not be built (the message holds pythonfmu's output)."""


def is_builtin(name: str) -> bool:
    """True if ``name`` is one of :data:`BUILTIN_FMUS`."""
    return name in BUILTIN_FMUS


def default_build_dir() -> Path:
    """Folder where built FMUs are cached.

    ``$COSIM_FMU_DIR`` if set, else ``$XDG_CACHE_HOME/cosim/fmus`` (default
    ``~/.cache/cosim/fmus``; ``%LOCALAPPDATA%\\cosim\\fmus`` on Windows):
    outside any git checkout.
    """
    env = os.environ.get("COSIM_FMU_DIR")
    if env:
        return Path(env).expanduser().absolute()
    if sys.platform == "win32" and os.environ.get("LOCALAPPDATA"):
        return Path(os.environ["LOCALAPPDATA"]) / "cosim" / "fmus"
    cache = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(cache) / "cosim" / "fmus"


def _is_fmu_resources(entry: str) -> bool:
    """True for a ``sys.path`` entry that is an extracted FMU's resources folder."""
    return os.path.isfile(os.path.join(entry or ".", "slavemodule.txt"))


def _package_dir(name: str) -> Path:
    """Source folder of the installed package ``name``, without importing it.

    Uses the meta-path finders' ``find_spec`` (as :func:`importlib.util.find_spec`
    does) but skips ``sys.modules`` and the ``sys.path`` entries that pythonfmu
    FMUs loaded into this process have added (their bundled copies).
    """
    path = [p for p in sys.path if not _is_fmu_resources(p)]
    for finder in sys.meta_path:
        find = getattr(finder, "find_spec", None)
        if find is None:
            continue
        spec = find(name, path) if finder is importlib.machinery.PathFinder else find(name, None)
        if spec is not None and spec.submodule_search_locations:
            return Path(list(spec.submodule_search_locations)[0])
    raise BuildError(f"cannot locate the package {name!r} needed to build the built-in FMUs; "
                     f"install the project (pip install -e .)")


def _sources(folder: Path) -> list[Path]:
    return sorted(p for p in folder.rglob("*.py") if "__pycache__" not in p.parts)


def _check_name(name: str) -> None:
    if name not in BUILTIN_FMUS:
        import difflib
        near = difflib.get_close_matches(name, BUILTIN_FMUS, n=1)
        hint = f"; did you mean {near[0]!r}?" if near else ""
        raise KeyError(f"{name!r} is not a built-in FMU (built-ins: {', '.join(BUILTIN_FMUS)}){hint}")


def _package_files(name: str) -> tuple[Path, list[Path], list[Path]]:
    """The FMU script, the support files of ``teleop_fmus`` and the model sources."""
    scripts, models = _package_dir(_SCRIPTS_PACKAGE), _package_dir(_MODELS_PACKAGE)
    script = scripts / f"{name}.py"
    if not script.is_file():
        raise BuildError(f"FMU script {script} not found")
    support = [p for p in _sources(scripts) if p.parent == scripts and p.stem not in BUILTIN_FMUS]
    return script, support, _sources(models)


def source_hash(name: str) -> str:
    """SHA-256 (hex) of everything the FMU ``name`` is built from."""
    _check_name(name)
    script, support, models = _package_files(name)
    from importlib.metadata import PackageNotFoundError, version
    try:
        tool = f"pythonfmu {version('pythonfmu')}"
    except PackageNotFoundError:
        raise BuildError("pythonfmu is needed to build the built-in FMUs: pip install 'pythonfmu>=0.7,<0.8'") from None
    h = hashlib.sha256()
    h.update(f"{tool} {' '.join(BUILD_OPTIONS)}\n".encode())
    h.update(f"loader {fmu_loader.fingerprint(_package_dir(_SCRIPTS_PACKAGE))}\n".encode())
    models_root = _package_dir(_MODELS_PACKAGE)
    named = [(f"{_SCRIPTS_PACKAGE}/{f.name}", f) for f in (script, *support)]
    named += [(f"{_MODELS_PACKAGE}/{f.relative_to(models_root).as_posix()}", f) for f in models]
    for label, f in named:
        h.update(label.encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()


def _built_hash(fmu: Path) -> str | None:
    try:
        with zipfile.ZipFile(fmu) as zf:
            return json.loads(zf.read(f"resources/{_STAMP}"))["source_hash"]
    except (OSError, KeyError, ValueError, zipfile.BadZipFile):
        return None


@contextlib.contextmanager
def _lock(folder: Path) -> Iterator[bool]:
    """Advisory exclusive lock on the build folder itself (no lock file is left behind;
    a no-op where fcntl is missing); yields whether the lock is held."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - Windows: the atomic rename alone keeps builds safe
        yield False
        return
    fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield True
    finally:
        os.close(fd)             # drops the lock


def _stage(name: str, stage: Path, digest: str, loader: bool) -> list[Path]:
    """Copy the script and both packages into ``stage``; return pythonfmu's arguments.

    Also writes the two resources ``cosim_build.json`` (hash, whether the
    loader is installed) and ``cosim_python.json`` (the Python the loader starts).
    """
    script, support, _ = _package_files(name)
    shutil.copy2(script, stage / script.name)
    pkg = stage / _SCRIPTS_PACKAGE
    pkg.mkdir()
    for f in support:
        shutil.copy2(f, pkg / f.name)
    shutil.copytree(_package_dir(_MODELS_PACKAGE), stage / _MODELS_PACKAGE,
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    stamp = stage / _STAMP
    stamp.write_text(json.dumps({"fmu": name, "source_hash": digest, "loader": loader}))
    return [stage / script.name, pkg, stage / _MODELS_PACKAGE, stamp, fmu_loader.record(stage)]


def _remove_stale_builds(out: Path) -> None:
    """Remove the ``.NAME-xxxx`` build folders (and ``.fmu_loader-*.PID.tmp`` files) of
    builds that were killed (``kill -9``).

    Every build runs under the folder's lock (:func:`_lock`), so while this
    process holds it any such folder belongs to a build that ended without
    cleaning up.
    """
    for name in BUILTIN_FMUS:
        for stale in out.glob(f".{name}-*"):
            if stale.is_dir() and not stale.is_symlink():
                BUILD_LOGGER.debug("removing %s, left by a build that was killed", stale)
                shutil.rmtree(stale, ignore_errors=True)
    for stale in out.glob(".fmu_loader-*.tmp"):
        stale.unlink(missing_ok=True)


def _build(name: str, out: Path, digest: str) -> Path:
    loader = fmu_loader.compile_loader(_package_dir(_SCRIPTS_PACKAGE), out)
    with tempfile.TemporaryDirectory(prefix=f".{name}-", dir=out) as tmp:
        stage = Path(tmp) / "src"
        stage.mkdir()
        script, *files = _stage(name, stage, digest, loader is not None)
        dest = Path(tmp) / "out"
        cmd = [sys.executable, "-m", "pythonfmu", "build", "-f", str(script),
               *map(str, files), "-d", str(dest), *BUILD_OPTIONS]
        env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
        proc = subprocess.run(cmd, cwd=tmp, env=env, capture_output=True, text=True)
        built = dest / f"{name}.fmu"
        if proc.returncode != 0 or not built.is_file():
            raise BuildError(f"building FMU {name} failed (exit {proc.returncode}):\n"
                             f"$ {' '.join(cmd)}\n{proc.stdout[-4000:]}{proc.stderr[-4000:]}")
        if loader is not None:
            fmu_loader.install_loader(built, name, loader)
        target = out / f"{name}.fmu"
        os.replace(built, target)
        return target


def fmu_path(name: str, build_dir: str | os.PathLike | None = None, force: bool = False) -> Path:
    """Path of the built-in FMU ``name``, building it if missing or stale.

    Parameters
    ----------
    name : str
        One of :data:`BUILTIN_FMUS`.
    build_dir : path-like, optional
        Cache folder (default :func:`default_build_dir`); created if needed.
    force : bool
        Rebuild even if the cached FMU is up to date.

    Returns
    -------
    pathlib.Path
        ``<build_dir>/<name>.fmu``, current with the sources.

    Raises
    ------
    KeyError
        ``name`` is not a built-in FMU.
    BuildError
        pythonfmu failed (its output is in the message).
    """
    _check_name(name)
    out = Path(build_dir).expanduser().absolute() if build_dir is not None else default_build_dir()
    out.mkdir(parents=True, exist_ok=True)
    target = out / f"{name}.fmu"
    digest = source_hash(name)
    if not force and _built_hash(target) == digest:
        return target
    with _lock(out) as locked:
        if not force and _built_hash(target) == digest:  # another process built it meanwhile
            return target
        if locked:
            _remove_stale_builds(out)
        k, n = _build_number(out, force)
        BUILD_LOGGER.info("building FMU %s (%d/%d)...", name, k, n)
        t0 = time.perf_counter()
        built = _build(name, out, digest)
        BUILD_LOGGER.info("built FMU %s in %.1f s", name, time.perf_counter() - t0)
        return built


#: Build numbering per build folder: the FMUs to build when the first build began, and builds done.
_BUILDS: dict[Path, list] = {}


def _stale(out: Path, names, force: bool = False) -> list[str]:
    return [n for n in names if force or _built_hash(out / f"{n}.fmu") != source_hash(n)]


def announce(names, build_dir: str | os.PathLike | None = None) -> None:
    """The built-ins a topology is about to ask for (:meth:`cosim.engine.catalog.Catalog.announce`):
    the next builds into the cache are numbered ``k/n`` over the n of them that need one."""
    out = Path(build_dir).expanduser().absolute() if build_dir is not None else default_build_dir()
    stale = _stale(out, [n for n in dict.fromkeys(names) if n in BUILTIN_FMUS])
    if stale:
        _BUILDS[out] = [0, len(stale)]


def _build_number(out: Path, force: bool) -> tuple[int, int]:
    """``(k, n)``: this is the k-th build into ``out`` of the n built-ins that needed one (the
    announced ones, else every built-in)."""
    entry = _BUILDS.get(out)
    if entry is None or entry[0] >= entry[1]:
        entry = _BUILDS[out] = [0, max(len(_stale(out, BUILTIN_FMUS, force)), 1)]
    entry[0] += 1
    return entry[0], entry[1]


def build_all(build_dir: str | os.PathLike | None = None, force: bool = False) -> dict[str, Path]:
    """Build (or find up to date) all built-in FMUs; return {name: path}."""
    return {name: fmu_path(name, build_dir, force=force) for name in BUILTIN_FMUS}
