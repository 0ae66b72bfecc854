"""Atomic file writes: write to a temporary file in the same folder, fsync, then rename.

A crash at any moment leaves either the previous file or the new one, never half of it.

Temporary names carry their writer: ``.NAME.<random>.<host>-<pid>.tmp`` (``host`` is a short
hash of the host name). A process killed mid-write (SIGKILL, power loss) cannot remove its
temporary file, so :func:`clean_stale_temps` removes those whose writer is gone: the next
run of a command cleans up after the killed one, and never deletes a file that a live
process on this host is still writing.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import socket
import tempfile
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from chatter.errors import InvalidParameter

#: A temporary file of another host (whose writer cannot be checked) is stale after this.
FOREIGN_TEMP_AGE_S = 24 * 3600.0
#: A temporary file without a writer tag (written before tags existed) is stale after this.
UNTAGGED_TEMP_AGE_S = 600.0

_TAGGED = re.compile(r"^\..+\.(?P<host>[0-9a-f]{8})-(?P<pid>\d+)\.tmp$")
_UNTAGGED = re.compile(r"^\..+\.tmp$")


def host_tag() -> str:
    """Eight hex digits naming this host in temporary file names."""
    return hashlib.sha1(socket.gethostname().encode()).hexdigest()[:8]


def temp_suffix() -> str:
    """The ``.<host>-<pid>.tmp`` end of this process's temporary names."""
    return f".{host_tag()}-{os.getpid()}.tmp"


def atomic_write(path: str | os.PathLike, write: Callable[[str], None]) -> Path:
    """Call ``write(tmp_path)`` and move the result onto ``path`` atomically."""
    path = Path(path)
    if path.is_dir():
        raise InvalidParameter(f"{path}: is a folder; expected the name of a file to write")
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=temp_suffix(), dir=path.parent)
    os.close(fd)
    try:
        write(tmp)
        # mkstemp creates the file owner-only (0600); give it the mode a plain open() would,
        # so a dashboard or report can be read by the colleague it is forwarded to
        os.chmod(tmp, 0o666 & ~_umask())
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (UTF-8)."""

    def _write(tmp: str) -> None:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)

    return atomic_write(path, _write)


def atomic_write_json(path: str | os.PathLike, obj: Any) -> Path:
    """Write ``obj`` as indented JSON to ``path`` atomically."""
    return atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=False, default=str) + "\n")


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def is_stale_temp(path: Path, *, now: float | None = None) -> bool:
    """True for a temporary file or folder (``.NAME....tmp``) whose writer is gone.

    Tagged with this host: stale when its process no longer exists. Tagged with another
    host: stale after :data:`FOREIGN_TEMP_AGE_S`. Untagged: after :data:`UNTAGGED_TEMP_AGE_S`.
    """
    name = path.name
    if not _UNTAGGED.match(name):
        return False
    try:
        age = (time.time() if now is None else now) - path.lstat().st_mtime
    except OSError:
        return False
    m = _TAGGED.match(name)
    if m is None:
        return age > UNTAGGED_TEMP_AGE_S
    if m.group("host") != host_tag():
        return age > FOREIGN_TEMP_AGE_S
    pid = int(m.group("pid"))
    return pid != os.getpid() and not _pid_alive(pid)


def clean_stale_temps(folders: Iterable[str | os.PathLike], *, prefix: str = "") -> list[Path]:
    """Remove the stale temporary files and folders (:func:`is_stale_temp`) directly inside
    each of ``folders`` whose name starts with ``.`` + ``prefix``; return what was removed.
    Folders that do not exist or cannot be listed are skipped."""
    removed: list[Path] = []
    for folder in folders:
        try:
            entries = list(Path(folder).iterdir())
        except OSError:
            continue
        for p in entries:
            if not p.name.startswith("." + prefix) or not is_stale_temp(p):
                continue
            try:
                if p.is_dir() and not p.is_symlink():
                    shutil.rmtree(p)
                else:
                    p.unlink()
            except OSError:
                continue
            removed.append(p)
    return removed
