"""The chunk header of a large payload sent as several query replies (a trace, a plan).

Each reply carries one part and, as its attachment, the header ``<II`` (index, count),
little-endian: :class:`ChunkHeader`, :func:`split_chunks`, :func:`join_chunks` (re-exported by
:mod:`.messages`, the wire's one entry point). Pure: no I/O.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from etswarm.protocol.wire.rejects import MessageError, Reason

__all__ = ["ChunkHeader", "split_chunks", "join_chunks"]

_CHUNK = struct.Struct("<II")


@dataclass(frozen=True)
class ChunkHeader:
    """Part ``index`` of ``count`` of a payload sent as several query replies."""

    index: int
    count: int

    def __post_init__(self) -> None:
        if not (isinstance(self.count, int) and 1 <= self.count < 1 << 32
                and isinstance(self.index, int) and 0 <= self.index < self.count):
            raise MessageError(f"chunk {self.index!r} of {self.count!r}: need 0 <= index < "
                               "count < 2^32", Reason.REPLY)

    def encode(self) -> bytes:
        return _CHUNK.pack(self.index, self.count)

    @classmethod
    def decode(cls, data: bytes | bytearray | memoryview | None) -> ChunkHeader:
        """The header of a reply; no attachment means a payload of one chunk."""
        if data is None:
            return cls(0, 1)
        if len(data) != _CHUNK.size:
            raise MessageError(f"chunk header must be {_CHUNK.size} bytes, got {len(data)}",
                               Reason.REPLY)
        return cls(*_CHUNK.unpack(bytes(data)))


def split_chunks(data: bytes, size: int) -> list[tuple[ChunkHeader, bytes]]:
    """``data`` as (header, part) pairs of at most ``size`` bytes (one part if empty)."""
    if size < 1:
        raise ValueError(f"chunk size must be >= 1, got {size}")
    parts = [data[i:i + size] for i in range(0, len(data), size)] or [b""]
    return [(ChunkHeader(i, len(parts)), part) for i, part in enumerate(parts)]


def join_chunks(parts: dict[int, bytes], count: int) -> bytes | None:
    """The payload from its parts by index, or ``None`` while any of ``0..count-1`` is missing."""
    if len(parts) != count or any(i not in parts for i in range(count)):
        return None
    return b"".join(parts[i] for i in range(count))
