"""pythonfmu 0.7's exit-time double release of its ``PyState`` (``cosim.engine.fmi.pythonfmu_runtime``).

At exit, pythonfmu's library releases its static ``shared_ptr<PyState>`` twice
(the C++ static destructor, then ``onLibraryUnload`` -> ``finalizePythonInterpreter``);
the second release reads freed memory and now and then corrupts the heap so that
the process aborts after finishing its work (exit status 134). Two remedies, each
enough alone: the FMU's own binary (the loader, ``cosim.teleop.fmu_loader``) calls
``finalizePythonInterpreter`` once from an exit handler that runs before the
static destructor; and the engine calls it when it frees a PythonFMU instance,
with an ``atexit`` hook for every loaded FMU binary (for FMUs that carry
pythonfmu's binary only: built without a C compiler, or made elsewhere).

* valgrind (skipped where it is not installed) on a short co-simulation in a
  child process with the FMUs as built without a C compiler (pythonfmu's
  binary): an invalid access inside ``finalizePythonInterpreter`` with the
  engine's release switched off (so the check can fail), none with it (the
  loader's own fix is checked under valgrind in a C host, test_portable_fmus.py);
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
from cosim.teleop.builtin import build_all
from cosim.teleop.fmu_loader import LoaderWarning

pytestmark = pytest.mark.fmu

CHILD = """
import sys
from pathlib import Path
import cosim.engine.fmi.pythonfmu_runtime as rt
if sys.argv[1] == "off":                    # the engine's release switched off
    import atexit
    atexit.unregister(rt.release_all_loaded)
    rt.release = lambda dll: False
from cosim.engine.execution import RunOptions, simulate
from cosim.engine.structure.topology import load_topology
r = simulate(load_topology("teleop_foam", stop=0.003), RunOptions(out_dir=Path(sys.argv[2])))
print(r.status, flush=True)   # before an abort at exit can drop the pipe's buffer
"""


def _valgrind(tmp_path: Path, release: str, fmu_dir: Path, path: str) -> str:
    """stderr of valgrind on CHILD, with the FMUs of ``fmu_dir`` and ``PATH=path``."""
    script = tmp_path / "child.py"
    script.write_text(CHILD)
    out = tmp_path / f"{fmu_dir.name}-{release}"
    env = {**os.environ, "PYTHONMALLOC": "malloc", "COSIM_FMU_DIR": str(fmu_dir), "PATH": path}
    env.pop("CC", None)
    proc = subprocess.run([shutil.which("valgrind"), "--error-limit=no", sys.executable,
                           str(script), release, str(out)], capture_output=True, text=True,
                          timeout=900, env=env)
    own = "\n".join(line for line in proc.stderr.splitlines() if not line.startswith("=="))
    assert proc.stdout.strip().endswith("ok"), (proc.returncode, proc.stdout, own[-3000:])
    return proc.stderr


@pytest.fixture(scope="module")
def pythonfmu_binaries(tmp_path_factory) -> tuple[Path, str]:
    """The built-in FMUs as built without a C compiler (pythonfmu's binary), and the PATH
    (no compiler on it) under which their stamps are current."""
    root = tmp_path_factory.mktemp("plain")
    empty = root / "bin"
    empty.mkdir()
    with pytest.MonkeyPatch.context() as mp, pytest.warns(LoaderWarning):
        mp.setenv("PATH", str(empty))
        mp.delenv("CC", raising=False)
        build_all(root / "fmus")
    return root / "fmus", str(empty)


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("valgrind") is None, reason="valgrind not installed")
def test_no_use_after_free_at_exit_under_valgrind(pythonfmu_binaries, tmp_path):
    """The exit-time read of freed memory in finalizePythonInterpreter of pythonfmu's binary:
    present without a work-around, absent with the engine's release."""
    plain, no_cc = pythonfmu_binaries
    bug = _valgrind(tmp_path, "off", plain, no_cc)
    assert "finalizePythonInterpreter" in bug        # valgrind sees the bug: the test can fail
    engine = _valgrind(tmp_path, "on", plain, no_cc)
    assert "finalizePythonInterpreter" not in engine, engine[-3000:]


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
