"""A work-around for pythonfmu 0.7's runtime library at process exit (Linux).

Every FMU made by PythonFMU carries pythonfmu's C++ library, which keeps a
static ``std::shared_ptr<PyState>`` (``PySlaveInstance.cpp``). The library
is never really unloaded before exit (its ``std::thread`` pins it), so at
exit two things release that pointer: the C++ static destructor, then the
library's ``__attribute__((destructor))`` ``onLibraryUnload``, which calls
``finalizePythonInterpreter()``, i.e. ``pyState = nullptr``, on the
already destroyed ``shared_ptr``. That second release reads (and may free)
the freed control block: valgrind reports the use after free in
``finalizePythonInterpreter``. Now and then the heap is corrupted badly
enough that glibc aborts the process after it has finished its work
("corrupted double-linked list", exit status 134), which fails a CI job or
a ``cosim`` command whose results are complete.

The fix is to call the exported ``finalizePythonInterpreter()`` ourselves
*before* exit: it drops the library's own reference (live instances keep
theirs, so this is safe at any time outside a call into that library), and
the two exit-time releases then find an empty pointer. :func:`release`
does it for one library (the engine calls it when it frees a PythonFMU
instance); :func:`release_all_loaded`, registered with :mod:`atexit` when
this module is imported, does it for every loaded FMU binary that exports
the function, including FMUs that other importers in this process (fmpy's
``simulate_fmu``, libcosim) loaded. Valgrind on a six-FMU system: the
invalid read in ``finalizePythonInterpreter`` is gone with the fix.

The FMUs ``cosim build`` makes on Linux carry the same fix in their own
binary (the loader of :mod:`cosim.teleop.fmu_loader`: an exit handler registered
after pythonfmu's static destructor calls ``finalizePythonInterpreter``
once), so they exit cleanly in any host, Python or not; the loader forwards
``finalizePythonInterpreter``, so this module's calls reach pythonfmu's
library through it. This module remains for FMUs with pythonfmu's binary
only (built without a C compiler, or made elsewhere).
"""

from __future__ import annotations

import atexit
import ctypes
import os

__all__ = ["release", "release_all_loaded", "SYMBOL"]

#: The function pythonfmu's library exports (``extern "C"``).
SYMBOL = "finalizePythonInterpreter"


def release(dll) -> bool:
    """Call ``finalizePythonInterpreter()`` of the loaded library ``dll`` if it has one.

    Parameters
    ----------
    dll : ctypes.CDLL
        A loaded FMU binary (for instance ``fmpy.fmi2.FMU2Slave.dll``).

    Returns
    -------
    bool
        True when the library is pythonfmu's and was released.
    """
    try:
        dll["fmi2Instantiate"]                  # an FMU binary ...
        f = dll[SYMBOL]                         # ... with pythonfmu's runtime
    except (AttributeError, OSError):
        return False
    f.restype = None
    f.argtypes = []
    f()
    return True


def loaded_fmu_binaries() -> list[str]:
    """Paths of the loaded shared libraries that sit in an FMU's ``binaries/`` folder.

    Read from ``/proc/self/maps``; empty where that does not exist (not Linux).
    A library whose extracted FMU folder was removed since is still listed
    (under the name it was loaded with): it stays loaded until exit.
    """
    try:
        with open("/proc/self/maps") as maps:
            lines = maps.readlines()
    except OSError:
        return []
    paths = {line.split(None, 5)[5].strip().removesuffix(" (deleted)")
             for line in lines if len(line.split(None, 5)) == 6}
    return sorted(p for p in paths if "/binaries/" in p and p.endswith(".so"))


def release_all_loaded() -> int:
    """:func:`release` every loaded FMU binary that exports ``finalizePythonInterpreter``.

    Returns the number released. Libraries already unloaded are skipped
    (``RTLD_NOLOAD``); nothing is loaded.
    """
    n = 0
    for path in loaded_fmu_binaries():
        try:
            dll = ctypes.CDLL(path, mode=getattr(os, "RTLD_NOLOAD", 4))
        except OSError:
            continue
        n += release(dll)
    return n


atexit.register(release_all_loaded)
