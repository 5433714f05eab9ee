"""The self-starting FMU binary: compile the C loader and install it into a built FMU (Linux).

pythonfmu's ``binaries/linux64/<id>.so`` has no libpython dependency: it
expects the host process to run Python already, so on its own an FMU loads
only into a Python host (fmpy, ``cosim``). ``cosim build`` therefore compiles
``teleop_fmus/loader/fmu_loader.c`` with the system C compiler and makes it the
FMU's ``binaries/linux64/<id>.so``; pythonfmu's library becomes
``binaries/linux64/<id>.pythonfmu.so``, and ``resources/cosim_python.json``
records the building interpreter's shared libpython and home. In a process
without Python the loader finds a CPython 3.10+ (``$COSIM_FMU_PYTHON``, the
recorded one, ``python3`` on PATH, standard locations), starts it and forwards
every ``fmi2*`` call; in a Python process it uses the running interpreter.
See the C file's header and ``docs/fmus.md``.

Without a C compiler (or off Linux x86-64) the FMU keeps pythonfmu's binary:
:func:`compile_loader` then returns None with a :class:`LoaderWarning`
naming what is missing.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import platform
import shutil
import subprocess
import sys
import sysconfig
import warnings
import zipfile
from pathlib import Path

__all__ = ["LoaderWarning", "PYTHON_RECORD", "OVERRIDE_VAR", "loader_source", "find_compiler",
           "python_runtime", "fingerprint", "compile_loader", "install_loader", "record"]

#: The FMU resource naming the building interpreter's libpython (read by the loader).
PYTHON_RECORD = "cosim_python.json"
#: Environment variable that points an FMU at a Python (a python3 executable or a libpython).
OVERRIDE_VAR = "COSIM_FMU_PYTHON"
#: Compiler flags (the loader uses only libc, libdl and libpthread).
CFLAGS = ("-shared", "-fPIC", "-O2", "-fvisibility=hidden", "-Wall")
LIBS = ("-ldl", "-lpthread")


class LoaderWarning(UserWarning):
    """The FMU keeps pythonfmu's binary (loads only into a Python host); says why."""


def loader_source(scripts_dir: Path) -> Path:
    """``fmu_loader.c`` inside the ``teleop_fmus`` package folder ``scripts_dir``."""
    return scripts_dir / "loader" / "fmu_loader.c"


def _supported_platform() -> str | None:
    """None on Linux x86-64 (pythonfmu's ``linux64``), else why the loader is not built."""
    if not sys.platform.startswith("linux"):
        return f"the self-starting FMU binary is built on Linux only (this is {sys.platform})"
    if platform.machine() not in ("x86_64", "AMD64"):
        return f"pythonfmu ships linux64 (x86-64) binaries only (this machine is {platform.machine()})"
    return None


def find_compiler() -> str | None:
    """The C compiler: ``$CC`` if set (its first word), else ``cc``, ``gcc`` or ``clang`` on PATH."""
    cc = os.environ.get("CC", "").split()
    for name in ([cc[0]] if cc else []) + ["cc", "gcc", "clang"]:
        path = shutil.which(name)
        if path:
            return path
    return None


def python_runtime() -> dict[str, str]:
    """This interpreter's shared libpython, home and executable, as the loader needs them.

    ``library`` is empty when the interpreter has no shared library
    (``Py_ENABLE_SHARED`` is 0); the loader then searches at run time. The
    same rule as the loader's query of a ``python3`` on PATH.
    """
    g = sysconfig.get_config_var
    lib = ""
    if g("Py_ENABLE_SHARED"):
        libdir = g("LIBDIR") or ""
        for folder in (libdir, os.path.join(libdir, g("MULTIARCH") or "")):
            for name in (g("INSTSONAME") or "", g("LDLIBRARY") or ""):
                path = os.path.join(folder, name)
                if name.startswith("libpython") and ".so" in name and os.path.isfile(path) and not lib:
                    lib = path
    home = (sys.base_prefix if sys.base_prefix == sys.base_exec_prefix
            else f"{sys.base_prefix}:{sys.base_exec_prefix}")
    return {"library": lib, "home": home,
            "executable": getattr(sys, "_base_executable", "") or sys.executable,
            "version": f"{sys.version_info[0]}.{sys.version_info[1]}"}


def fingerprint(scripts_dir: Path) -> str:
    """What the installed binary depends on: loader source, compiler, platform, recorded Python.

    Part of :func:`cosim.teleop.builtin.source_hash`, so a new compiler (or a first
    one), an edited loader or another building Python rebuilds the FMUs.
    Computed once per process for the same source file, ``PATH`` and ``CC``.
    """
    src = loader_source(scripts_dir)
    try:
        st = src.stat()
        stamp = (st.st_mtime_ns, st.st_size)
    except OSError:
        stamp = None
    return _fingerprint(str(src), stamp, os.environ.get("PATH", ""), os.environ.get("CC", ""))


@functools.lru_cache(maxsize=16)
def _fingerprint(src: str, stamp, path_var: str, cc_var: str) -> str:
    h = hashlib.sha256()
    h.update(f"{_supported_platform()} {find_compiler()} {' '.join(CFLAGS + LIBS)}\n".encode())
    h.update(json.dumps(python_runtime(), sort_keys=True).encode())
    h.update(Path(src).read_bytes() if stamp is not None else b"<no loader source>")
    return h.hexdigest()


def compile_loader(scripts_dir: Path, out_dir: Path) -> Path | None:
    """The compiled loader ``out_dir/.fmu_loader-<hash>.so`` (compiled once, reused).

    Returns None, after a :class:`LoaderWarning` saying what is missing, when
    the platform is not Linux x86-64, no C compiler is found, or compiling fails.
    """
    reason = _supported_platform()
    src = loader_source(scripts_dir)
    cc = find_compiler()
    if reason is None and not src.is_file():
        reason = f"the loader source {src} is missing (reinstall the project)"
    if reason is None and cc is None:
        reason = ("no C compiler found (looked for $CC, cc, gcc, clang on PATH); install one "
                  "(Debian/Ubuntu: apt-get install gcc) and run 'cosim build --force'")
    if reason is None:
        target = out_dir / f".fmu_loader-{fingerprint(scripts_dir)[:16]}.so"
        if target.is_file():
            return target
        tmp = target.with_suffix(f".{os.getpid()}.tmp")
        cmd = [cc, *CFLAGS, "-o", str(tmp), str(src), *LIBS]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode == 0 and tmp.is_file():
            os.replace(tmp, target)
            return target
        tmp.unlink(missing_ok=True)
        reason = (f"compiling the loader failed (exit {proc.returncode}): $ {' '.join(cmd)}\n"
                  f"{(proc.stdout + proc.stderr)[-2000:]}")
    warnings.warn(f"built FMUs keep pythonfmu's binary, which loads only into a Python host "
                  f"(fmpy, cosim), not into a C/C++ FMI tool: {reason}", LoaderWarning, stacklevel=3)
    return None


def install_loader(fmu: Path, model_identifier: str, loader: Path) -> None:
    """Rewrite ``fmu`` in place: the loader as ``binaries/linux64/<id>.so``, pythonfmu's as
    ``<id>.pythonfmu.so`` next to it (every other entry unchanged)."""
    main = f"binaries/linux64/{model_identifier}.so"
    inner = f"binaries/linux64/{model_identifier}.pythonfmu.so"
    tmp = fmu.with_suffix(".loader.tmp")
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as dst:
        names = src.namelist()
        if main not in names:
            raise FileNotFoundError(f"{fmu} has no {main} (pythonfmu's output changed?)")
        for info in src.infolist():
            data = src.read(info)
            if info.filename == main:
                info.filename = inner
                dst.writestr(info, data)
                loader_info = zipfile.ZipInfo(main, date_time=info.date_time)
                loader_info.external_attr = 0o755 << 16
                loader_info.compress_type = zipfile.ZIP_DEFLATED
                dst.writestr(loader_info, loader.read_bytes())
            else:
                dst.writestr(info, data)
    os.replace(tmp, fmu)


def record(stage: Path) -> Path:
    """Write :data:`PYTHON_RECORD` (this interpreter's :func:`python_runtime`) into ``stage``."""
    path = stage / PYTHON_RECORD
    path.write_text(json.dumps(python_runtime(), indent=1, ensure_ascii=False) + "\n")
    return path
