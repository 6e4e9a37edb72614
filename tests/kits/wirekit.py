"""Helpers for the wire tests: an independent oracle of what a receiver must accept, and a seeded
generator of random and mutated messages.

The oracle re-reads the bytes with :mod:`struct` alone — it shares no code with
``etswarm.protocol.wire.messages`` or ``etswarm.protocol.wire.inbound`` — and applies the documented
rules in the documented order (``protocol/wire/inbound.py``), so the filter's reasons can be
compared with it message for message.
"""

from __future__ import annotations

import hashlib
import hmac
import math
import random
import struct
from collections import Counter
from dataclasses import dataclass, field

MAGIC, VERSION = 0xE7, 3
LIMIT = 1e150                     # the documented magnitude limit
ETA, SAMPLE, START, STOP, TELEMETRY = 1, 2, 3, 4, 5
_VEC = struct.Struct("<HQQH")     # after the 3-byte prefix
_TELE = struct.Struct("<HQQQBQQddQH")
TELE_SIZE = 3 + _TELE.size


def tag(secret: bytes, run_id: str, payload: bytes) -> bytes:
    """The documented control tag, computed here from its definition."""
    return hmac.new(secret, b"etswarm-ctl-1\x00" + run_id.encode() + b"\x00" + payload,
                    hashlib.sha256).digest()


@dataclass
class Receiver:
    """What one receiver knows: the system's n, the run's N and K, the run id and key."""

    n: int
    N: int
    K: int
    run_id: str
    secret: bytes
    last: dict[int, tuple[int, int]] = field(default_factory=dict)
    counts: Counter = field(default_factory=Counter)
    accepted: list[tuple[int, int, int]] = field(default_factory=list)

    def see(self, topic: str, expected: int | None, payload: bytes,
            attachment: bytes | None) -> str | None:
        """Classify one delivery (``topic``: ``data``, ``ctl`` or ``telemetry``); count it."""
        why = {"data": self._data, "ctl": self._ctl, "telemetry": self._tele}[topic](
            expected, payload, attachment)
        if why is not None:
            self.counts[why] += 1
        return why

    def _prefix(self, p: bytes, kinds: tuple[int, ...]) -> str | None:
        if len(p) < 3:
            return "length"
        if p[0] != MAGIC:
            return "magic"
        if p[1] != VERSION:
            return "version"
        if p[2] not in kinds:
            return "kind"
        return None

    def _data(self, expected: int | None, p: bytes, att: bytes | None) -> str | None:
        why = self._prefix(p, (ETA, SAMPLE))
        if why:
            return why
        if len(p) < 3 + _VEC.size:
            return "length"
        sender, step, index, dim = _VEC.unpack_from(p, 3)
        if len(p) != 3 + _VEC.size + 8 * dim:
            return "length"
        if dim == 0 or dim != self.n:
            return "dimension"
        if sender > self.N or (p[2] == ETA and sender == 0) or (p[2] == SAMPLE and sender != 0):
            return "sender_range"
        if p[2] == SAMPLE and index != step:
            return "order"
        vals = struct.unpack_from(f"<{dim}d", p, 3 + _VEC.size)
        if not all(math.isfinite(v) for v in vals):
            return "non_finite"
        if any(abs(v) > LIMIT for v in vals):
            return "magnitude"
        if att is None or len(att) != 8:
            return "attachment"
        if expected is not None and sender != expected:
            return "sender_key"
        if step > self.K:
            return "step_beyond_run"
        if index > step:
            return "order"
        last = self.last.get(sender)
        if last is not None and not (index > last[0] and step > last[1]):
            return "order"
        self.last[sender] = (index, step)
        self.accepted.append((sender, step, index))
        return None

    def _ctl(self, expected: int | None, p: bytes, att: bytes | None) -> str | None:
        if att is None or len(att) != 32 or not hmac.compare_digest(
                att, tag(self.secret, self.run_id, p)):
            return "control_signature"
        why = self._prefix(p, (START, STOP))
        if why:
            return why
        if p[2] == STOP:
            if len(p) != 4:
                return "length"
            return None if p[3] in (0, 1) else "field"
        if len(p) != 43:
            return "length"
        epoch, _steps, period, window, _digest = struct.unpack_from("<qQddQ", p, 3)
        if epoch <= 0 or not (math.isfinite(period) and period > 0) or \
                not (math.isfinite(window) and 0 < window <= 1):
            return "field"
        return None

    def _tele(self, expected: int | None, p: bytes, att: bytes | None) -> str | None:
        why = self._prefix(p, (TELEMETRY,))
        if why:
            return why
        if len(p) < TELE_SIZE:
            return "length"
        (sender, _s, _e, _l, done, _le, _mi, p50, p99, _r, dim) = _TELE.unpack_from(p, 3)
        if len(p) != TELE_SIZE + 8 * dim:
            return "length"
        if dim not in (0, self.n):
            return "dimension"
        if sender > self.N:
            return "sender_range"
        if done not in (0, 1):
            return "field"
        for x in (p50, p99):
            if not (math.isfinite(x) and (x >= 0 or x == -1.0)):
                return "field"
        state = struct.unpack_from(f"<{dim}d", p, TELE_SIZE)
        if not all(math.isfinite(v) for v in state):
            return "non_finite"
        if expected is not None and sender != expected:
            return "sender_key"
        return None


# -- building and mutating messages ----------------------------------------------------------
def vector(kind: int, sender: int, step: int, index: int, values: list[float]) -> bytes:
    return struct.pack("<BBB", MAGIC, VERSION, kind) + _VEC.pack(sender, step, index,
                                                                 len(values)) + \
        struct.pack(f"<{len(values)}d", *values)


def telemetry(sender: int, step: int, state: list[float], *, done: int = 0,
              p50: float = 120.0) -> bytes:
    return struct.pack("<BBB", MAGIC, VERSION, TELEMETRY) + _TELE.pack(
        sender, step, 3, 0, done, 0, 0, p50, 300.0, 0, len(state)) + \
        struct.pack(f"<{len(state)}d", *state)


def stop(reason: int = 1) -> bytes:
    return bytes([MAGIC, VERSION, STOP, reason])


def start(epoch: int, steps: int, digest: int) -> bytes:
    return struct.pack("<BBBqQddQ", MAGIC, VERSION, START, epoch, steps, 1e6, 1.0, digest)


SPECIAL = [math.nan, math.inf, -math.inf, 1e250, -1.01e150, 1e150, 9e149, 0.0, -0.0, 5e-324]


class Fuzzer:
    """A seeded source of attacks on one run: ``next(step)`` -> ``(key kind, who, payload,
    attachment)``, with ``key kind`` one of ``eta``, ``v``, ``ctl``, ``telemetry``."""

    def __init__(self, seed: int, *, n: int, N: int, K: int, run_id: str, edges: list[int]):
        self.rng = random.Random(seed)
        self.n, self.N, self.K, self.run_id = n, N, K, run_id
        self.followers = edges             # followers someone listens to
        self.seen: list[tuple[str, int | None, bytes, bytes | None]] = []   # for replays
        self.other_secret = bytes(self.rng.randrange(256) for _ in range(32))

    def _values(self) -> list[float]:
        r = self.rng
        n = r.choice([0, 1, self.n + 1]) if r.random() < 0.04 else self.n   # wrong dimension
        return [r.choice(SPECIAL) if r.random() < 0.08 else r.uniform(-2, 2)
                for _ in range(n)]

    def _mutate(self, p: bytes) -> bytes:
        r = self.rng
        b = bytearray(p)
        op = r.randrange(8)
        if op == 0 and b:
            return bytes(b[:r.randrange(len(b))])                       # truncation
        if op == 1:
            return bytes(b) + bytes(r.randrange(256) for _ in range(r.randint(1, 16)))
        if op == 2 and b:
            for _ in range(r.randint(1, 3)):                            # bit flips
                i = r.randrange(len(b))
                b[i] ^= 1 << r.randrange(8)
            return bytes(b)
        if op == 3 and len(b) > 1:
            b[1] = r.choice([0, 1, 2, 4, 255])                          # wrong version
            return bytes(b)
        if op == 4 and len(b) > 2:
            b[2] = r.choice([0, 1, 2, 3, 4, 5, 6, 200])                 # wrong kind
            return bytes(b)
        if op == 5 and len(b) > 0:
            b[0] = r.randrange(256)                                     # magic
            return bytes(b)
        return bytes(b)

    def next(self, step: int) -> tuple[str, int | None, bytes, bytes | None]:
        r, K = self.rng, self.K
        att: bytes | None = struct.pack("<q", r.randrange(1, 2**62))
        choice = r.random()
        if choice < 0.05:                                                # pure garbage
            kind = r.choice(["eta", "v", "ctl", "telemetry"])
            who = r.choice(self.followers) if kind == "eta" else r.randint(0, self.N) \
                if kind == "telemetry" else None
            return kind, who, bytes(r.randrange(256) for _ in range(r.randint(0, 80))), \
                r.choice([None, att, b"x"])
        if choice < 0.10 and self.seen:                                  # an exact replay
            return self.seen[r.randrange(len(self.seen))]
        if choice < 0.22:                                                # control
            p = r.choice([stop(r.choice([0, 1])), start(2**40, K, r.randrange(2**64))])
            how = r.randrange(5)
            if how == 0:
                a = None                                                 # the 4-byte STOP
            elif how == 1:
                a = bytes(r.randrange(256) for _ in range(32))           # a random tag
            elif how == 2:
                a = tag(self.other_secret, self.run_id, p)               # another key
            else:
                a = tag(self.other_secret, self.run_id + "x", p)         # another run
            return "ctl", None, self._mutate(p) if r.random() < 0.3 else p, a
        if choice < 0.34:                                                # telemetry
            i = r.randint(0, self.N)
            sender = i if r.random() < 0.7 else r.randint(0, self.N + 2)
            bad = r.random() < 0.1                                       # fields out of domain
            p = telemetry(sender, step, self._values() if r.random() < 0.8 else [],
                          done=r.choice([2, 255]) if bad and r.random() < 0.5 else 0,
                          p50=r.choice([-5.0, math.nan, math.inf]) if bad else 120.0)
            return "telemetry", i, self._mutate(p) if r.random() < 0.6 else p, None
        # data: an event broadcast or a leader sample, near the current step
        if r.random() < 0.3:
            kind, who, sender = "v", 0, 0
            s = max(0, step + r.randint(-3, 3))
            idx = s
        else:
            who = r.choice(self.followers)
            kind, sender = "eta", who
            s = max(0, step + r.randint(-3, 3))
            idx = r.randint(0, s)
        if r.random() < 0.15:
            sender = r.randint(0, self.N + 3)                           # sender/key mismatch
        if r.random() < 0.05:
            s = r.choice([2**64 - 1, K + 1, K + r.randint(2, 10**6)])   # huge steps
        if r.random() < 0.05:
            idx = min(r.choice([s + 1, 2**64 - 1]), 2**64 - 1)
        p = vector(ETA if kind == "eta" else SAMPLE, sender, s, idx, self._values())
        if r.random() < 0.05:
            att = r.choice([None, b"", b"1234567", bytes(9)])
        out = (kind, who, self._mutate(p) if r.random() < 0.4 else p, att)
        self.seen.append(out)
        return out
