r"""Every message that crosses the wire of a swarm run: named, versioned types, pure encode/decode.

Messages start with the same 3-byte prefix ``magic (0xE7) | version | kind`` and are packed
little-endian with :mod:`struct` (binary floats, never JSON):

========================  ======================================================================
``VectorMessage``          ``<BBB H Q Q H`` + n × ``float64``: sender, step k, index l, n, values
  kind 1 ``ETA``           a follower's event broadcast :math:`(i, k, l, \eta_i(t_k))`, sender >= 1
  kind 2 ``SAMPLE``        the leader's sample :math:`v(t_k)` (sender 0, index = step)
``StartMessage`` kind 3    ``<BBB q Q d d Q``: epoch (Unix ns), steps, wall-clock period of a
                           step (ns), receive window (fraction of a step), plan digest
``StopMessage`` kind 4     ``<BBB B``: reason (0 done, 1 aborted)
``TelemetryMessage`` 5     ``<BBB H Q Q Q B Q Q d d Q H`` + n × ``float64``: sender, step
                           reached, broadcasts (t0's included), late messages, done, last event
                           step, smallest inter-event step (0: none yet), delivery latency p50
                           and p99 (µs, -1: none yet), messages rejected so far, n, the agent's
                           state at that step (:math:`\eta_i`, or :math:`v` for the leader)
========================  ======================================================================

Version 3 (this one) added ``rejects`` to telemetry; control messages (start, stop) travel
with an HMAC tag as their attachment (:mod:`.control`). The model's numbers (``h`` among them)
reach an agent once, in its plan (the :class:`~etswarm.protocol.problem.Problem`); the start
message carries only the pacing and the plan's digest. Beside the messages, small formats cross
the wire, each encoded and decoded in one place: the **send time** of a data publication, an
8-byte little-endian Unix time (ns) carried as its attachment (:func:`encode_send_time`,
:func:`decode_send_time`); the **chunk header** ``<II`` (index, count) of each query reply
that carries one part of a large payload such as a trace or a plan (:class:`ChunkHeader`,
:func:`split_chunks`, :func:`join_chunks`: :mod:`.chunks`, re-exported here); the status
record of the ``status`` queryable (:mod:`.status`); the control tag and key record
(:mod:`.control`).

:func:`decode` validates everything it reads and raises
:class:`~etswarm.protocol.wire.rejects.MessageError` with a
:class:`~etswarm.protocol.wire.rejects.Reason`, checking in this order: ``length`` (shorter than the
prefix), ``magic``, ``version``, ``kind``, ``length`` (the layout's size, ``n`` against the byte
count), ``dimension``, ``sender_range``, ``order`` (a sample's index is its step), ``field``,
``non_finite``, ``magnitude`` (vectors: :data:`~etswarm.protocol.wire.rejects.MAX_MAGNITUDE`). What
needs context — the key it came on, the run's last step, the sender's previous index — is
:mod:`.inbound`'s. A valid vector message of the expected ``n`` is decoded in one ``unpack`` and its
checks in a few comparisons (the fast path, 2 µs instead of 8 on this machine); anything it does not
accept goes through every check above, so a refusal names the same reason as before. The vector
messages are 23 + 8n bytes (39 B for Example 3's n = 2).
"""

from __future__ import annotations

import functools
import math
import struct
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from etswarm.protocol.observer import Broadcast
from etswarm.protocol.wire.chunks import ChunkHeader, join_chunks, split_chunks
from etswarm.protocol.wire.rejects import (
    MAX_FOLLOWERS,
    MAX_MAGNITUDE,
    U64_MAX,
    MessageError,
    Reason,
    check_u64,
)

__all__ = ["MAGIC", "VERSION", "Kind", "MessageError", "Reason", "VectorMessage",
           "StartMessage", "StopMessage", "TelemetryMessage", "Message", "decode",
           "vector_size", "MAX_FOLLOWERS", "MAX_MAGNITUDE", "encode_send_time",
           "decode_send_time", "SEND_TIME_SIZE", "ChunkHeader", "split_chunks", "join_chunks",
           "check_u64"]
_check_u64 = check_u64

MAGIC = 0xE7
VERSION = 3
_PREFIX = struct.Struct("<BBB")
_VEC = struct.Struct("<BBBHQQH")
_START = struct.Struct("<BBBqQddQ")
_STOP = struct.Struct("<BBBB")
_TELE = struct.Struct("<BBBHQQQBQQddQH")


class Kind(IntEnum):
    ETA = 1
    SAMPLE = 2
    START = 3
    STOP = 4
    TELEMETRY = 5


def vector_size(n: int) -> int:
    """Bytes on the wire of a vector message of dimension ``n``."""
    return _VEC.size + 8 * n


@dataclass(frozen=True)
class VectorMessage:
    """A follower's event broadcast (``Kind.ETA``) or the leader's sample (``Kind.SAMPLE``)."""

    kind: Kind
    sender: int
    step: int
    index: int
    values: tuple[float, ...]

    def __post_init__(self) -> None:
        v, k, sender = self.values, self.kind, self.sender
        if (type(sender) is int and ((k is Kind.ETA and 1 <= sender <= 0xFFFF) or
                                     (k is Kind.SAMPLE and sender == 0
                                      and self.index == self.step))
                and type(self.step) is int and 0 <= self.step <= U64_MAX
                and type(self.index) is int and 0 <= self.index <= U64_MAX
                and 1 <= len(v) <= 0xFFFF and math.isfinite(sum(v))):
            return            # the common case, valid: what the checks below would conclude
        self._check()

    def _check(self) -> None:
        if self.kind not in (Kind.ETA, Kind.SAMPLE):
            raise MessageError(f"a vector message is ETA or SAMPLE, not {self.kind!r}",
                               Reason.KIND)
        if not 0 <= self.sender <= MAX_FOLLOWERS:
            raise MessageError(f"sender must be in [0, {MAX_FOLLOWERS}], got {self.sender}",
                               Reason.SENDER_RANGE)
        if self.kind == Kind.SAMPLE and self.sender != 0:
            raise MessageError(f"a leader sample comes from sender 0, got {self.sender}",
                               Reason.SENDER_RANGE)
        if self.kind == Kind.ETA and self.sender == 0:
            raise MessageError("an event broadcast comes from a follower (sender >= 1), got 0",
                               Reason.SENDER_RANGE)
        _check_u64("step", self.step)
        _check_u64("index", self.index)
        if not 1 <= len(self.values) <= 0xFFFF:
            raise MessageError(f"vector length must be in [1, 65535], got {len(self.values)}",
                               Reason.DIMENSION)
        if self.kind == Kind.SAMPLE and self.index != self.step:
            raise MessageError(f"a leader sample has index == step, got {self.index} != "
                               f"{self.step}", Reason.ORDER)
        if not all(math.isfinite(x) for x in self.values):
            raise MessageError("vector values must be finite", Reason.NON_FINITE)

    @classmethod
    def from_broadcast(cls, b: Broadcast) -> VectorMessage:
        """Wrap a :class:`~etswarm.protocol.observer.Broadcast` (sender 0: a leader sample)."""
        kind = Kind.SAMPLE if b.sender == 0 else Kind.ETA
        values = tuple(np.asarray(b.eta, dtype=float).ravel().tolist())
        return cls(kind, int(b.sender), int(b.step), int(b.index), values)

    @classmethod
    def sendable(cls, b: Broadcast, max_magnitude: float = MAX_MAGNITUDE
                 ) -> VectorMessage | None:
        """:meth:`from_broadcast`, or ``None`` if a value is not finite or beyond
        ``max_magnitude`` (what a receiver refuses: ``non_finite``, ``magnitude``). The sender's
        per-event check, on the Python floats the message is made of anyway: a finite sum
        (no NaN, no infinity) and a max of the absolute values, no numpy reduction."""
        values = np.asarray(b.eta, dtype=float).ravel().tolist()
        if not (values and math.isfinite(sum(values))
                and max(map(abs, values)) <= max_magnitude):
            return None
        kind = Kind.SAMPLE if b.sender == 0 else Kind.ETA
        return cls(kind, int(b.sender), int(b.step), int(b.index), tuple(values))

    def to_broadcast(self) -> Broadcast:
        b = object.__new__(Broadcast)     # Broadcast(...) with fields that are already checked
        b.__dict__.update(sender=self.sender, step=self.step, index=self.index,
                          eta=np.array(self.values, dtype=float), forced=False)
        return b

    def encode(self) -> bytes:
        n = len(self.values)
        return _vec_layout(n).pack(MAGIC, VERSION, int(self.kind), self.sender, self.step,
                                   self.index, n, *self.values)


@functools.lru_cache(maxsize=64)
def _vec_layout(n: int) -> struct.Struct:
    """The whole vector message of dimension ``n`` as one struct (header + n doubles)."""
    return struct.Struct(f"<BBBHQQH{n}d")


@dataclass(frozen=True)
class StartMessage:
    """The runner's start: step k begins at ``epoch_ns + k * period_ns`` (Unix time, ns).

    ``period_ns`` is wall-clock time per step (the model's ``h`` times the run's time scale);
    ``digest`` names the plan every agent must hold.
    """

    epoch_ns: int
    steps: int
    period_ns: float
    window: float
    digest: int

    def __post_init__(self) -> None:
        if not isinstance(self.epoch_ns, (int, np.integer)) or not 0 < self.epoch_ns < 1 << 63:
            raise MessageError(f"epoch must be a positive Unix time in ns, got {self.epoch_ns!r}")
        _check_u64("steps", self.steps)
        _check_u64("digest", self.digest)
        if not (math.isfinite(self.period_ns) and self.period_ns > 0):
            raise MessageError(f"period must be a finite number of ns > 0, got "
                               f"{self.period_ns!r}")
        if not (math.isfinite(self.window) and 0 < self.window <= 1):
            raise MessageError(f"window must be a fraction of a step in (0, 1], got "
                               f"{self.window!r}")

    def encode(self) -> bytes:
        return _START.pack(MAGIC, VERSION, int(Kind.START), self.epoch_ns, self.steps,
                           self.period_ns, self.window, self.digest)


@dataclass(frozen=True)
class StopMessage:
    """The runner's stop: ``reason`` 0 = the run is over, 1 = aborted."""

    reason: int = 0

    def __post_init__(self) -> None:
        if self.reason not in (0, 1):
            raise MessageError(f"stop reason must be 0 (done) or 1 (aborted), got {self.reason}")

    def encode(self) -> bytes:
        return _STOP.pack(MAGIC, VERSION, int(Kind.STOP), self.reason)


@dataclass(frozen=True)
class TelemetryMessage:
    r"""An agent's progress, a few times a second: what a live view renders from.

    ``step`` steps completed; ``events`` broadcasts so far (t0's included); ``late`` deadline
    misses; ``done``; ``last_event`` the step of its last broadcast; ``min_inter`` its smallest
    inter-event step so far (0: none yet); ``lat_p50_us``, ``lat_p99_us`` the delivery latency
    of what it received recently (-1: nothing yet); ``state`` its estimate
    :math:`\eta_i(t_{\text{step}})` (the leader: :math:`v`), empty when unknown; ``rejects``
    the messages it refused so far (:mod:`.inbound`), all reasons together.
    """

    sender: int
    step: int
    events: int
    late: int
    done: bool = False
    last_event: int = 0
    min_inter: int = 0
    lat_p50_us: float = -1.0
    lat_p99_us: float = -1.0
    state: tuple[float, ...] = ()
    rejects: int = 0

    def __post_init__(self) -> None:
        if not 0 <= self.sender <= MAX_FOLLOWERS:
            raise MessageError(f"sender must be in [0, {MAX_FOLLOWERS}], got {self.sender}",
                               Reason.SENDER_RANGE)
        for name in ("step", "events", "late", "last_event", "min_inter", "rejects"):
            _check_u64(name, getattr(self, name))
        for name in ("lat_p50_us", "lat_p99_us"):
            x = getattr(self, name)
            if not (math.isfinite(x) and (x >= 0 or x == -1.0)):
                raise MessageError(f"{name} must be >= 0 or -1 (none), got {x!r}")
        if len(self.state) > 0xFFFF:
            raise MessageError(f"state length must be <= 65535, got {len(self.state)}",
                               Reason.DIMENSION)
        if not all(math.isfinite(x) for x in self.state):
            raise MessageError("telemetry state values must be finite", Reason.NON_FINITE)

    def encode(self) -> bytes:
        n = len(self.state)
        return _TELE.pack(MAGIC, VERSION, int(Kind.TELEMETRY), self.sender, self.step,
                          self.events, self.late, 1 if self.done else 0, self.last_event,
                          self.min_inter, self.lat_p50_us, self.lat_p99_us, self.rejects, n) + \
            struct.pack(f"<{n}d", *self.state)


Message = VectorMessage | StartMessage | StopMessage | TelemetryMessage


def decode(data: bytes | bytearray | memoryview, *, n: int | None = None,
           max_sender: int | None = None, kinds: tuple[Kind, ...] | None = None,
           max_magnitude: float = MAX_MAGNITUDE) -> Message:
    """Decode and validate one message (the checks and their order: the module docstring).

    ``n``: the expected vector dimension; ``max_sender``: the largest valid agent id (N);
    ``kinds``: the kinds acceptable here; ``max_magnitude``: the largest absolute value of a
    vector message. Raises :class:`MessageError` (with its ``reason``) on anything invalid.
    """
    buf = data if type(data) is bytes else bytes(data)
    if n is not None and len(buf) == _VEC.size + 8 * n and max_magnitude < math.inf:
        msg = _fast_vector(buf, n, max_sender, kinds, max_magnitude)
        if msg is not None:
            return msg
    return _decode_checked(buf, n, max_sender, kinds, max_magnitude)


def _decode_checked(buf: bytes, n: int | None, max_sender: int | None,
                    kinds: tuple[Kind, ...] | None, max_magnitude: float) -> Message:
    """:func:`decode` without its fast path: every check, in the documented order."""
    if len(buf) < _PREFIX.size:
        raise MessageError(f"message too short: {len(buf)} bytes", Reason.LENGTH)
    magic, version, kind_b = _PREFIX.unpack_from(buf)
    if magic != MAGIC:
        raise MessageError(f"bad magic byte 0x{magic:02x} (expected 0x{MAGIC:02x})",
                           Reason.MAGIC)
    if version != VERSION:
        raise MessageError(f"unsupported protocol version {version} (this is version "
                           f"{VERSION})", Reason.VERSION)
    try:
        kind = Kind(kind_b)
    except ValueError:
        raise MessageError(f"unknown message kind {kind_b}", Reason.KIND) from None
    if kinds is not None and kind not in kinds:
        raise MessageError(f"unexpected message kind {kind.name} here", Reason.KIND)
    if kind in (Kind.ETA, Kind.SAMPLE):
        return _decode_vector(kind, buf, n, max_sender, max_magnitude)
    if kind == Kind.TELEMETRY:
        return _decode_telemetry(buf, n, max_sender)
    layout = {Kind.START: _START, Kind.STOP: _STOP}[kind]
    if len(buf) != layout.size:
        raise MessageError(f"{kind.name} message must be {layout.size} bytes, got {len(buf)}",
                           Reason.LENGTH)
    fields = layout.unpack(buf)[3:]
    if kind == Kind.START:
        return StartMessage(*fields)
    return StopMessage(*fields)


_KIND_OF = {int(k): k for k in Kind}


def _fast_vector(buf: bytes, n: int, max_sender: int | None, kinds: tuple[Kind, ...] | None,
                 max_magnitude: float) -> VectorMessage | None:
    """A valid vector message of dimension ``n`` decoded in one ``unpack`` (the common case),
    or ``None``: then the full decoder runs and names what is wrong. Accepts exactly what the
    checks of :func:`decode` accept (``length`` = 23 + 8n, ``n``, ``magic``, ``version``,
    ``kind``, ``sender_range``, ``order``, and every value in [-max_magnitude, max_magnitude],
    which a finite limit makes finite)."""
    f = _vec_layout(n).unpack(buf)
    kind_b, sender, step, index = f[2], f[3], f[4], f[5]
    if f[0] != MAGIC or f[1] != VERSION or f[6] != n:
        return None
    if kind_b == 1:
        if sender == 0:
            return None
    elif kind_b != 2 or sender != 0 or index != step:
        return None
    if max_sender is not None and sender > max_sender:
        return None
    kind = _KIND_OF[kind_b]
    if kinds is not None and kind not in kinds:
        return None
    values = f[7:]
    for x in values:
        if not -max_magnitude <= x <= max_magnitude:
            return None
    msg = object.__new__(VectorMessage)   # what the constructor makes, its checks done above
    msg.__dict__.update(kind=kind, sender=sender, step=step, index=index, values=values)
    return msg


def _check_dimension(what: str, dim: int, n: int | None, *, empty_ok: bool = False) -> None:
    if dim == 0 and not empty_ok:
        raise MessageError(f"{what} has no values (n = 0)", Reason.DIMENSION)
    if n is not None and dim != n and not (empty_ok and dim == 0):
        raise MessageError(f"{what} dimension {dim} does not match the system's n = {n}",
                           Reason.DIMENSION)


def _check_sender(sender: int, max_sender: int | None) -> None:
    if max_sender is not None and sender > max_sender:
        raise MessageError(f"sender {sender} out of range: agents are 0..{max_sender}",
                           Reason.SENDER_RANGE)


def _decode_vector(kind: Kind, buf: bytes, n: int | None, max_sender: int | None,
                   max_magnitude: float) -> VectorMessage:
    if len(buf) < _VEC.size:
        raise MessageError(f"{kind.name} message too short: {len(buf)} bytes", Reason.LENGTH)
    _, _, _, sender, step, index, dim = _VEC.unpack_from(buf)
    if len(buf) != vector_size(dim):
        raise MessageError(f"{kind.name} message says n = {dim} ({vector_size(dim)} bytes) "
                           f"but has {len(buf)} bytes", Reason.LENGTH)
    _check_dimension("vector", dim, n)
    _check_sender(sender, max_sender)
    values = struct.unpack_from(f"<{dim}d", buf, _VEC.size)
    msg = VectorMessage(kind, sender, step, index, values)
    if max(abs(x) for x in values) > max_magnitude:
        raise MessageError(f"a value beyond the magnitude limit {max_magnitude:g}",
                           Reason.MAGNITUDE)
    return msg


def _decode_telemetry(buf: bytes, n: int | None, max_sender: int | None) -> TelemetryMessage:
    if len(buf) < _TELE.size:
        raise MessageError(f"TELEMETRY message too short: {len(buf)} bytes", Reason.LENGTH)
    (_, _, _, sender, step, events, late, done, last, min_inter, p50, p99, rejects,
     dim) = _TELE.unpack_from(buf)
    if len(buf) != _TELE.size + 8 * dim:
        raise MessageError(f"TELEMETRY message says n = {dim} ({_TELE.size + 8 * dim} bytes) "
                           f"but has {len(buf)} bytes", Reason.LENGTH)
    _check_dimension("telemetry state", dim, n, empty_ok=True)
    _check_sender(sender, max_sender)
    if done not in (0, 1):
        raise MessageError(f"telemetry 'done' flag must be 0 or 1, got {done}")
    state = struct.unpack_from(f"<{dim}d", buf, _TELE.size)
    return TelemetryMessage(sender, step, events, late, bool(done), last, min_inter, p50, p99,
                            state, rejects)


# -- the send-time attachment of a data publication ------------------------------------------
_SEND_TIME = struct.Struct("<q")
#: bytes of a data publication's attachment
SEND_TIME_SIZE = _SEND_TIME.size


def encode_send_time(unix_ns: int) -> bytes:
    """The 8-byte attachment of a data publication: its Unix send time in ns."""
    return _SEND_TIME.pack(int(unix_ns))


def decode_send_time(attachment: bytes | bytearray | memoryview | None) -> int:
    """The send time of a publication's attachment; 0 (unknown) if absent or not 8 bytes."""
    if attachment is None or len(attachment) != _SEND_TIME.size:
        return 0
    return int(_SEND_TIME.unpack(bytes(attachment))[0])
