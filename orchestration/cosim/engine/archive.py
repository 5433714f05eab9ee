"""Safe extraction of the zip archives cosim reads (``.fmu``, ``.ssp``).

An archive is checked before a byte is written (:func:`check_archive`):

* every member name must be a plain relative path with forward slashes: no
  leading ``/``, no backslash, no drive or device letter (``:``), no ``..``
  part, no NUL character (FMI 2.0 section 2.3 and SSP 1.0 both say so; zip
  slip is refused);
* at most :data:`MAX_MEMBERS` members;
* the expanded size (the sum of the members' declared sizes) must not exceed
  :func:`max_expanded_bytes`, :data:`DEFAULT_MAX_MB` MiB unless the environment
  variable :data:`ENV_MAX_MB` (``COSIM_MAX_EXTRACT_MB``) says otherwise; a
  small archive that expands to gigabytes (a zip bomb) is refused.

:func:`extract` then writes the members one by one and counts the bytes it
writes against the same cap, so a member that holds more than it declares is
stopped too. Problems raise :class:`ArchiveError` (a ``ValueError``) naming
the archive and the member.
"""

from __future__ import annotations

import os
import zipfile
from pathlib import Path

__all__ = ["ArchiveError", "check_archive", "extract", "max_expanded_bytes", "ENV_MAX_MB",
           "DEFAULT_MAX_MB", "MAX_MEMBERS"]

#: The environment variable holding the largest expanded size of one archive (MiB).
ENV_MAX_MB = "COSIM_MAX_EXTRACT_MB"
#: Default of :data:`ENV_MAX_MB` (MiB).
DEFAULT_MAX_MB = 512
#: Most members an archive may hold.
MAX_MEMBERS = 100_000
_CHUNK = 1 << 20


class ArchiveError(ValueError):
    """An archive that cosim refuses to extract.

    Attributes
    ----------
    archive : str
        The archive file.
    member : str or None
        The offending member, when there is one.
    """

    def __init__(self, archive, message: str, member: str | None = None):
        self.archive, self.member, self.reason = str(archive), member, message
        where = f" (member {member!r})" if member is not None else ""
        super().__init__(f"{self.archive}: {message}{where}")


def max_expanded_bytes() -> int:
    """The cap on an archive's expanded size (bytes), from :data:`ENV_MAX_MB`.

    Raises
    ------
    ArchiveError
        When the variable is set but not a positive number.
    """
    text = os.environ.get(ENV_MAX_MB)
    if text is None or not text.strip():
        return DEFAULT_MAX_MB << 20
    try:
        mb = float(text)
    except ValueError:
        mb = -1.0
    if not (0 < mb < 1e9):
        raise ArchiveError(f"${ENV_MAX_MB}", f"must be a positive number of MiB, got {text!r}")
    return int(mb * (1 << 20))


def _unsafe(name: str) -> str | None:
    """Why a member name is unsafe, or None."""
    if not name or "\x00" in name:
        return "empty name or NUL character"
    if "\\" in name:
        return "backslash in the name (zip member names use '/')"
    if name.startswith("/"):
        return "absolute path"
    if ":" in name:
        return "drive or device letter (':') in the name"
    if ".." in name.split("/"):
        return "'..' in the path"
    return None


def check_archive(archive, limit: int | None = None) -> list[zipfile.ZipInfo]:
    """The members of ``archive`` after the checks of the module docstring.

    Parameters
    ----------
    archive : path-like
        A zip file.
    limit : int, optional
        Largest expanded size (bytes); default :func:`max_expanded_bytes`.

    Raises
    ------
    ArchiveError
        Not a readable zip file, an unsafe member name, too many members, or
        an expanded size above the cap.
    """
    limit = max_expanded_bytes() if limit is None else int(limit)
    try:
        with zipfile.ZipFile(archive) as zf:
            infos = zf.infolist()
    except (OSError, zipfile.BadZipFile, zipfile.LargeZipFile, ValueError, EOFError) as exc:
        raise ArchiveError(archive, f"not a readable zip archive ({exc})") from None
    if len(infos) > MAX_MEMBERS:
        raise ArchiveError(archive, f"{len(infos)} members, more than {MAX_MEMBERS}")
    total = 0
    for info in infos:
        why = _unsafe(info.filename)
        if why:
            raise ArchiveError(archive, f"unsafe member name: {why}", info.filename)
        total += info.file_size
    if total > limit:
        raise ArchiveError(archive, f"expands to {total / 2**20:.1f} MiB, more than the "
                           f"{limit / 2**20:.0f} MiB allowed (set {ENV_MAX_MB} to raise the "
                           f"cap if the archive is trusted)")
    return infos


def extract(archive, dest, limit: int | None = None) -> Path:
    """Extract ``archive`` into the folder ``dest`` (created) after :func:`check_archive`.

    Returns
    -------
    Path
        ``dest``.

    Raises
    ------
    ArchiveError
        As :func:`check_archive`, or when the members hold more bytes than the
        cap or are corrupt.
    OSError
        The folder cannot be written (disk full, permissions).
    """
    limit = max_expanded_bytes() if limit is None else int(limit)
    infos = check_archive(archive, limit)
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    budget = limit
    try:
        with zipfile.ZipFile(archive) as zf:
            for info in infos:
                target = dest.joinpath(*[p for p in info.filename.split("/") if p])
                if info.is_dir():
                    target.mkdir(parents=True, exist_ok=True)
                    continue
                target.parent.mkdir(parents=True, exist_ok=True)
                with zf.open(info) as src, open(target, "wb") as out:
                    while chunk := src.read(_CHUNK):
                        budget -= len(chunk)
                        if budget < 0:
                            raise ArchiveError(archive, f"holds more than the {limit / 2**20:.0f} "
                                               f"MiB allowed ({ENV_MAX_MB})", info.filename)
                        out.write(chunk)
    except (zipfile.BadZipFile, EOFError, NotImplementedError, RuntimeError) as exc:
        raise ArchiveError(archive, f"corrupt archive ({exc})") from None
    return dest
