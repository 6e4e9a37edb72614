"""Bounded reading of ``.npz`` archives: every member's declared size and shape is checked
before a byte of its data is read.

A plan (``plan.npz``) and an agent's trace (``agents/agent-<i>.npz``) are ``.npz`` files: zip
archives of ``.npy`` members, written by :func:`numpy.savez` (stored, not compressed). Read with
:func:`numpy.load`, a damaged or hostile one costs what it declares: a 3 MB archive holding a
deflated 2 GiB array of zeros takes 2 GiB of memory and a minute; a text file is handed to the
pickle reader (whose refusal talks about ``allow_pickle``); a FIFO blocks forever. An
:class:`NpzArchive` instead

* opens only a regular file (``O_NONBLOCK``: a FIFO or a device is refused, not waited on), no
  larger than the ``max_bytes`` its caller allows;
* refuses what is not a zip archive (by its signature), a truncated or damaged one, more than
  ``max_members`` members, a member that is not ``.npy``;
* reads each member's ``.npy`` header only (a few hundred bytes), and refuses an object dtype,
  a header whose shape and dtype do not add up to the member's declared size, a member larger
  than ``max_bytes``, and an archive whose members declare more than ``max_bytes`` together;
* so that the caller can check every member's shape against what it expects (the plan's size,
  the run's steps) before :meth:`NpzArchive.read` reads any data.

Every refusal is an :class:`ArchiveError` whose message names the member and the cause.
Pure: files and bytes only.
"""

from __future__ import annotations

import errno
import io
import os
import stat
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import IO

import numpy as np
from numpy.lib import format as npy_format

__all__ = ["ArchiveError", "Member", "NpzArchive", "open_npz", "open_regular", "read_regular",
           "file_kind", "describe_os_error", "MAX_HEADER"]

#: the largest ``.npy`` header read (numpy's own default limit)
MAX_HEADER = 10_000
_ZIP_MAGIC = (b"PK\x03\x04", b"PK\x05\x06")


class ArchiveError(ValueError):
    """An ``.npz`` that cannot be read within its limits; ``member`` names the part at fault
    (``None``: the file as a whole)."""

    def __init__(self, message: str, member: str | None = None):
        self.member = member
        super().__init__(message)


@dataclass(frozen=True)
class Member:
    """One ``.npy`` member as its header declares it."""

    name: str                  # without ``.npy``
    shape: tuple[int, ...]
    dtype: np.dtype
    size: int                  # declared bytes, header included (the zip entry's file size)
    stored: int                # bytes in the archive (compressed size)

    @property
    def nbytes(self) -> int:
        return int(np.prod(self.shape, dtype=object)) * self.dtype.itemsize


def file_kind(mode: int) -> str:
    """What a non-regular file is, in words (``a directory``, ``a FIFO``, ...)."""
    for test, name in ((stat.S_ISDIR, "a directory"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISFIFO, "a FIFO"),
                       (stat.S_ISSOCK, "a socket"), (stat.S_ISLNK, "a symbolic link")):
        if test(mode):
            return name
    return "not a regular file"


def describe_os_error(exc: OSError) -> str:
    """The cause of a failed open or read in words (``permission denied``, ``no such file``,
    ``too many levels of symbolic links`` ...), never "damaged"."""
    if exc.errno is not None:
        text = os.strerror(exc.errno).lower()
        if exc.errno == errno.ENOENT:
            text = "no such file (a missing file, or a link to one)"
        return f"{text} (errno {errno.errorcode.get(exc.errno, exc.errno)})"
    return str(exc) or type(exc).__name__


def _size(n: int) -> str:
    for unit, scale in (("GiB", 1 << 30), ("MiB", 1 << 20), ("kiB", 1 << 10)):
        if n >= scale:
            return f"{n / scale:.1f} {unit}"
    return f"{n} bytes"


class NpzArchive:
    """An opened ``.npz`` whose members' headers have been read and checked (module
    docstring); :meth:`read` reads one member's data. Use as a context manager."""

    def __init__(self, f: IO[bytes], *, max_bytes: int, max_members: int):
        self._f = f
        try:
            self._zip = zipfile.ZipFile(f)
            infos = self._zip.infolist()
        except (zipfile.BadZipFile, zlib.error, EOFError, ValueError, OSError,
                NotImplementedError) as exc:
            raise ArchiveError(f"is not a whole .npz archive (truncated or damaged: {exc})"
                               ) from None
        if len(infos) > max_members:
            raise ArchiveError(f"has {len(infos)} members, more than the {max_members} it can "
                               "have")
        self.members: dict[str, Member] = {}
        total = 0
        for info in infos:
            m = self._member(info, max_bytes)
            total += m.size
            if total > max_bytes:
                raise ArchiveError(f"its members declare {_size(total)} or more, more than "
                                   f"the {_size(max_bytes)} it can hold (a decompression bomb?)",
                                   m.name)
            self.members[m.name] = m

    def _member(self, info: zipfile.ZipInfo, max_bytes: int) -> Member:
        name = info.filename
        if not name.endswith(".npy") or "/" in name:
            raise ArchiveError(f"holds {name!r}, which is not an .npy member", name)
        key = name[:-4]
        if info.file_size > max_bytes:
            raise ArchiveError(f"member {key!r} declares {_size(info.file_size)}, more than "
                               f"the {_size(max_bytes)} it can be (a decompression bomb?)", key)
        try:
            with self._zip.open(info) as m:
                version = npy_format.read_magic(m)
                if version == (1, 0):
                    shape, fortran, dtype = npy_format.read_array_header_1_0(
                        m, max_header_size=MAX_HEADER)
                else:
                    shape, fortran, dtype = npy_format.read_array_header_2_0(
                        m, max_header_size=MAX_HEADER)
                header = m.tell()
        except (ValueError, zipfile.BadZipFile, zlib.error, EOFError, OSError,
                NotImplementedError, SyntaxError) as exc:
            raise ArchiveError(f"member {key!r} is not a readable .npy array ({exc})",
                               key) from None
        dtype = np.dtype(dtype)
        if dtype.hasobject:
            raise ArchiveError(f"member {key!r} holds Python objects (pickled data), which "
                               "no etswarm file holds", key)
        member = Member(key, tuple(int(x) for x in shape), dtype, int(info.file_size),
                        int(info.compress_size))
        if header + member.nbytes != info.file_size:
            raise ArchiveError(f"member {key!r} declares shape {member.shape} of {dtype} "
                               f"({_size(member.nbytes)}) but holds "
                               f"{_size(max(0, info.file_size - header))} of data", key)
        return member

    def __contains__(self, name: str) -> bool:
        return name in self.members

    def read(self, name: str) -> np.ndarray:
        """Member ``name``'s array (its header was checked when the archive was opened)."""
        if name not in self.members:
            raise ArchiveError(f"has no member {name!r}", name)
        try:
            with self._zip.open(name + ".npy") as m:
                return np.asarray(npy_format.read_array(m, allow_pickle=False,
                                                        max_header_size=MAX_HEADER))
        except (ValueError, zipfile.BadZipFile, zlib.error, EOFError, OSError) as exc:
            raise ArchiveError(f"member {name!r} cannot be read ({exc})", name) from None

    def close(self) -> None:
        try:
            self._zip.close()
        finally:
            self._f.close()

    def __enter__(self) -> NpzArchive:
        return self

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


def open_npz(source: str | Path | bytes, *, max_bytes: int, max_members: int = 64
             ) -> NpzArchive:
    """Open the ``.npz`` at ``source`` (a path, or the archive's bytes) within ``max_bytes``
    (the file's size, each member's and all members' declared sizes) and ``max_members``; raises
    :class:`ArchiveError` (module docstring), or ``OSError`` when the file cannot be opened."""
    if isinstance(source, (bytes, bytearray, memoryview)):
        data = bytes(source)
        if len(data) > max_bytes:
            raise ArchiveError(f"is {_size(len(data))}, more than the {_size(max_bytes)} it "
                               "can be")
        f: IO[bytes] = io.BytesIO(data)
    else:
        f = open_regular(source, max_bytes)
    try:
        head = f.read(4)
        if head[:4] not in _ZIP_MAGIC:
            raise ArchiveError("is not an .npz archive (no zip signature: "
                               + ("it is empty)" if not head else "another kind of file)"))
        f.seek(0)
        return NpzArchive(f, max_bytes=max_bytes, max_members=max_members)
    except BaseException:
        f.close()
        raise


def open_regular(path: str | Path, max_bytes: int) -> IO[bytes]:
    """``path`` opened for reading if it is a regular file (a link to one counts) of at most
    ``max_bytes``; else :class:`ArchiveError` (``is a FIFO, not a file``, ``is 1.0 GiB, more
    than ...``). Never blocks on a FIFO or a device (``O_NONBLOCK``); ``OSError`` when it
    cannot be opened at all (:func:`describe_os_error` says why)."""
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_NOCTTY", 0))
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise ArchiveError(f"is {file_kind(st.st_mode)}, not a file")
        if st.st_size > max_bytes:
            raise ArchiveError(f"is {_size(st.st_size)}, more than the {_size(max_bytes)} "
                               "it can be")
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def read_regular(path: str | Path, max_bytes: int) -> bytes:
    """The bytes of the regular file ``path`` (:func:`open_regular`), at most ``max_bytes``
    (a file that grows while it is read is cut there and refused)."""
    with open_regular(path, max_bytes) as f:
        data = f.read(max_bytes + 1)
    if len(data) > max_bytes:
        raise ArchiveError(f"grew beyond the {_size(max_bytes)} it can be while it was read")
    return data
