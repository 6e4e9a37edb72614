"""Files written whole or not at all: :func:`atomic_write`, and what a failed write says.

A file is written to a temporary name in its directory (``.<name>.<pid>.tmp``), synced and
renamed into place, so a reader (or a crash) never sees half a file. When the write fails (a
full disk: ``ENOSPC``; the file size limit, ``ulimit -f``: ``EFBIG``; a read-only directory)
the temporary file is removed before the error goes on, and :func:`write_failure` says in one
line which file and why. A process killed in the middle (SIGKILL) cannot remove its own:
:func:`remove_temporaries` removes those of processes that are gone.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
from collections.abc import Iterable
from pathlib import Path

__all__ = ["atomic_write", "write_failure", "remove_temporaries", "TEMPORARY"]

#: the name of a temporary file of :func:`atomic_write` (group 1: the writer's pid)
TEMPORARY = re.compile(r"\..+\.(\d+)\.tmp")

_HINTS = {errno.EFBIG: "the file size limit of this process (ulimit -f) is reached",
          errno.ENOSPC: "the disk is full", errno.EDQUOT: "the disk quota is exceeded",
          errno.EROFS: "the file system is read-only", errno.EACCES: "no permission to write there",
          errno.EPERM: "no permission to write there",
          errno.ENAMETOOLONG: "a name in the path is too long"}


def atomic_write(path: str | Path, data: bytes | str) -> Path:
    """Write ``data`` to ``path`` through a temporary file and a rename (atomic on POSIX); on
    any failure the temporary file is removed and the error raised."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    raw = data.encode() if isinstance(data, str) else data
    try:
        with open(tmp, "wb") as f:
            f.write(raw)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    return path


def write_failure(path: str | Path, exc: OSError) -> str:
    """``cannot write PATH: CAUSE`` in words (a full disk, the file size limit, ...)."""
    code = exc.errno
    name = errno.errorcode.get(code, str(code)) if code is not None else type(exc).__name__
    why = (_HINTS.get(code, os.strerror(code).lower()) if code is not None else str(exc))
    return f"cannot write {path}: {why} ({name})"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_temporaries(folders: Iterable[Path], *, pids: Iterable[int] = ()) -> list[Path]:
    """Remove the temporary files of :func:`atomic_write` in ``folders`` whose writer is one
    of ``pids`` (processes this caller started, now ended, or itself) or no longer runs; the
    paths removed."""
    mine = set(pids)
    out = []
    for folder in folders:
        try:
            entries = list(Path(folder).iterdir())
        except OSError:
            continue
        for p in entries:
            m = TEMPORARY.fullmatch(p.name)
            if m is None:
                continue
            pid = int(m.group(1))
            if pid in mine or not _alive(pid):
                with contextlib.suppress(OSError):
                    p.unlink()
                    out.append(p)
    return out
