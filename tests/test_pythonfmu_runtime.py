"""pythonfmu 0.7's exit-time double release of its ``PyState`` (``cosim.engine.fmi.pythonfmu_runtime``).

At exit, pythonfmu's library releases its static ``shared_ptr<PyState>`` twice
(the C++ static destructor, then ``onLibraryUnload`` -> ``finalizePythonInterpreter``);
the second release reads freed memory and now and then corrupts the heap so that
the process aborts after finishing its work (exit status 134). The engine calls
``finalizePythonInterpreter`` itself when it frees a PythonFMU instance, and an
``atexit`` hook does it for every loaded FMU binary.

* valgrind (skipped where it is not installed) on a short co-simulation in a
  child process: no invalid access inside ``finalizePythonInterpreter``; and the
  same child with the engine's release switched off shows it, so the check can fail;
* after a release, the same FMUs instantiate again (pythonfmu makes a new
  ``PyState``) and the run gives the same results.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from cosim.engine.fmi import pythonfmu_runtime
from cosim.engine.execution import RunOptions, simulate
from cosim.engine.structure.topology import load_topology

pytestmark = pytest.mark.fmu

CHILD = """
import sys
from pathlib import Path
import cosim.engine.fmi.pythonfmu_runtime as rt
if sys.argv[1] == "off":                    # the bug as pythonfmu ships it
    import atexit
    atexit.unregister(rt.release_all_loaded)
    rt.release = lambda dll: False
from cosim.engine.execution import RunOptions, simulate
from cosim.engine.structure.topology import load_topology
r = simulate(load_topology("teleop_foam", stop=0.003), RunOptions(out_dir=Path(sys.argv[2])))
print(r.status)
"""


def _valgrind(tmp_path: Path, mode: str) -> str:
    script = tmp_path / "child.py"
    script.write_text(CHILD)
    proc = subprocess.run(["valgrind", "--error-limit=no", sys.executable, str(script), mode,
                           str(tmp_path / mode)], capture_output=True, text=True, timeout=600,
                          env={**os.environ, "PYTHONMALLOC": "malloc"})
    assert proc.stdout.strip().endswith("ok"), proc.stdout + proc.stderr[-2000:]
    return proc.stderr


@pytest.mark.skipif(shutil.which("valgrind") is None, reason="valgrind not installed")
def test_no_use_after_free_at_exit_under_valgrind(builtin_fmus, tmp_path):
    """The exit-time read of freed memory in finalizePythonInterpreter: present with the
    work-around off, absent with it on."""
    off, on = _valgrind(tmp_path, "off"), _valgrind(tmp_path, "on")
    assert "finalizePythonInterpreter" in off        # valgrind sees the bug: the test can fail
    assert "finalizePythonInterpreter" not in on, on[-3000:]


def test_released_library_instantiates_again_with_the_same_results(builtin_fmus, tmp_path):
    """release_all_loaded() releases the loaded PythonFMU binaries; the same FMUs run again
    (a new PyState per library) and give byte-identical files."""
    system = load_topology("teleop_foam", stop=0.05)
    first = simulate(system, RunOptions(out_dir=tmp_path / "a"))
    assert first.status == "ok"
    # the engine released each library when it freed the instance, so all but the
    # first loaded (pinned by the C++ runtime's unique symbols) were unloaded
    binaries = pythonfmu_runtime.loaded_fmu_binaries()
    assert binaries and all(Path(p).parent.name == "linux64" for p in binaries)
    assert pythonfmu_runtime.release_all_loaded() == len(binaries)
    second = simulate(system, RunOptions(out_dir=tmp_path / "b"))
    assert second.status == "ok"
    for name in ("results.csv", "energy.csv"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()
