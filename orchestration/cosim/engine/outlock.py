"""One writer per output folder: a run holds an exclusive lock on its folder.

The lock is ``fcntl.flock`` on the file :data:`LOCK_NAME` in the folder,
which holds the PID of the run that owns it. The kernel drops a ``flock``
when its process ends however it ends (``kill -9`` included), so a lock file
left behind by a killed run is *stale*: the next run gets the lock, says
whose it was, and takes it over. A run that finds the lock held exits with
bad input (:class:`FolderBusyError`, naming the holder's PID), before it
loads any FMU or writes any file. The lock file is removed when the run
releases the lock. (``flock`` is advisory and local: two machines writing one
folder over NFS are not stopped.)
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

from cosim.engine.errors import ConfigurationError

__all__ = ["LOCK_NAME", "FolderLock", "FolderBusyError"]

#: The lock file inside a locked output folder.
LOCK_NAME = ".cosim.lock"


class FolderBusyError(ConfigurationError):
    """Another live run holds the folder's lock.

    Attributes
    ----------
    folder : Path
    pid : int or None
        The holder's PID (None when its lock file does not say).
    """

    def __init__(self, folder: Path, pid: int | None):
        self.folder, self.pid = Path(folder), pid
        who = f"PID {pid}" if pid is not None else "a process that did not write its PID"
        super().__init__(f"output folder {str(folder)!r} is being written by another cosim run "
                         f"({who}); wait for it to end, or choose another -o folder")


def _read_pid(fd: int) -> int | None:
    try:
        text = os.pread(fd, 64, 0).decode("ascii", "replace").strip()
        return int(text) if text else None
    except (OSError, ValueError):
        return None


class FolderLock:
    """The lock on one output folder (a context manager).

    Parameters
    ----------
    folder : path-like
        The output folder (created by :meth:`acquire` if missing).

    Attributes
    ----------
    stale_pid : int or None
        The PID found in a stale lock file that :meth:`acquire` took over.
    created : bool
        :meth:`acquire` created the folder.
    made : list of Path
        The folders :meth:`acquire` created (the folder and any missing parents,
        deepest first), which :meth:`remove_made` removes again when empty.
    """

    def __init__(self, folder):
        self.folder = Path(folder)
        self.path = self.folder.absolute() / LOCK_NAME     # whatever changes the working folder
        self.fd: int | None = None
        self.stale_pid: int | None = None
        self.created = False
        self.made: list[Path] = []

    def acquire(self) -> "FolderLock":
        """Take the lock; a stale one (its process is gone) is taken over with a warning.

        Raises
        ------
        FolderBusyError
            A live process holds it.
        OSError
            The folder cannot be created or written.
        """
        import fcntl
        target = self.folder.absolute()
        self.made = [q for q in (target, *target.parents) if not q.exists()]
        self.created = bool(self.made)
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
        except OSError:
            self.remove_made()           # a/b made, a/b/c refused (no inodes left): a/b goes
            raise
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                pid = _read_pid(fd)
                os.close(fd)
                raise FolderBusyError(self.folder, pid) from None
            if self._still_there(fd):
                break
            os.close(fd)       # the holder removed the file as we opened it: take the new one
        old = _read_pid(fd)
        if old is not None and old != os.getpid():
            self.stale_pid = old
            warnings.warn(f"output folder {str(self.folder)!r}: took over the lock of PID {old}, "
                          f"a run that ended without releasing it (its files may be incomplete; "
                          f"this run replaces them)")
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        except OSError:        # a full disk: the lock holds all the same, without the PID
            pass
        self.fd = fd
        return self

    def _still_there(self, fd: int) -> bool:
        try:
            st, now = os.fstat(fd), os.stat(self.path)
        except FileNotFoundError:
            return False
        return (st.st_dev, st.st_ino) == (now.st_dev, now.st_ino)

    def release(self) -> None:
        """Remove the lock file and drop the lock; idempotent."""
        fd, self.fd = self.fd, None
        if fd is None:
            return
        try:
            if self._still_there(fd):
                os.unlink(self.path)
        except OSError:
            pass
        finally:
            os.close(fd)

    def remove_made(self) -> None:
        """Remove the folders :meth:`acquire` created, deepest first, while they are empty."""
        for folder in self.made:
            try:
                folder.rmdir()
            except OSError:
                return

    def __enter__(self) -> "FolderLock":
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()
        self.remove_made()
