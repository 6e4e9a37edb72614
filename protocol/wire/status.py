"""The status record an agent answers on its ``status/<id>`` queryable (UTF-8 JSON), the
states it names, and the runner record a runner answers on ``runner`` (who runs the run).
Encoded and decoded here and nowhere else (``docs/swarm.md``)."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

from etswarm.protocol.wire.messages import MAX_FOLLOWERS, MessageError, check_u64

__all__ = ["AGENT_STATES", "StatusRecord", "RunnerRecord", "MAX_RECORD_BYTES"]

#: the largest status or runner record read (a few hundred bytes are one)
MAX_RECORD_BYTES = 1 << 16

AGENT_STATES = ("joining", "ready", "running", "done", "aborted", "killed", "rejoining")


@dataclass(frozen=True)
class StatusRecord:
    r"""What an agent answers on ``status/<id>``: who and where it is, which plan, how far.

    ``prediction`` (while running) is ``(at_step, last_event_step, values)``: the value
    :math:`\hat\eta_i(t_{at})` of its own predictor (the leader: :math:`v(t_{at})`), whose last
    broadcast was at ``last_event_step`` — what a restarted neighbour resumes from
    (``docs/faults.md``).
    """

    id: int
    role: str
    pid: int
    host: str
    run_id: str
    digest: int
    state: str
    step: int
    prediction: tuple[int, int, tuple[float, ...]] | None = None

    def __post_init__(self) -> None:
        if not (isinstance(self.id, int) and 0 <= self.id <= MAX_FOLLOWERS):
            raise MessageError(f"status id must be an agent id, got {self.id!r}")
        if self.role not in ("leader", "follower"):
            raise MessageError(f"status role must be leader or follower, got {self.role!r}")
        if self.state not in AGENT_STATES:
            raise MessageError(f"status state must be one of {', '.join(AGENT_STATES)}, got "
                               f"{self.state!r}")
        for name in ("pid", "step", "digest"):
            check_u64(name, getattr(self, name))
        for name in ("host", "run_id"):
            if not isinstance(getattr(self, name), str):
                raise MessageError(f"status {name} must be a string")
        if self.prediction is not None:
            at, last, values = self.prediction
            check_u64("prediction step", at)
            check_u64("prediction last event", last)
            if not (values and all(isinstance(x, float) and math.isfinite(x) for x in values)):
                raise MessageError("status prediction values must be finite floats")

    def encode(self) -> bytes:
        return json.dumps({"id": self.id, "role": self.role, "pid": self.pid,
                           "host": self.host, "run_id": self.run_id,
                           "digest": f"{self.digest:016x}", "state": self.state,
                           "step": self.step,
                           **({"prediction": [self.prediction[0], self.prediction[1],
                                              list(self.prediction[2])]}
                              if self.prediction is not None else {})}).encode()

    @classmethod
    def decode(cls, data: bytes | bytearray | memoryview) -> StatusRecord:
        if len(data) > MAX_RECORD_BYTES:
            raise MessageError(f"not a status record: {len(data)} bytes")
        try:
            raw = json.loads(bytes(data).decode())
            fields = {k: raw[k] for k in ("id", "role", "pid", "host", "run_id", "state",
                                          "step")}
            digest = int(raw["digest"], 16)
            pr = raw.get("prediction")
            pred = None if pr is None else (int(pr[0]), int(pr[1]),
                                            tuple(float(x) for x in pr[2]))
        except (ValueError, KeyError, TypeError, IndexError, RecursionError) as exc:
            raise MessageError(f"not a status record: {exc}") from None
        return cls(digest=digest, prediction=pred, **fields)


@dataclass(frozen=True)
class RunnerRecord:
    """What a runner answers on ``runner``: the run it runs, where it can be reached
    (``endpoint``: its rendezvous), its host and pid, and a random ``nonce`` that tells it from
    another runner on the same host (UTF-8 JSON)."""

    run_id: str
    endpoint: str
    host: str
    pid: int
    nonce: str

    def __post_init__(self) -> None:
        for name in ("run_id", "endpoint", "host", "nonce"):
            v = getattr(self, name)
            if not isinstance(v, str) or len(v) > 512:
                raise MessageError(f"runner record {name} must be a string")
        check_u64("pid", self.pid)

    def encode(self) -> bytes:
        return json.dumps({"run_id": self.run_id, "endpoint": self.endpoint, "host": self.host,
                           "pid": self.pid, "nonce": self.nonce}).encode()

    @classmethod
    def decode(cls, data: bytes | bytearray | memoryview) -> RunnerRecord:
        if len(data) > MAX_RECORD_BYTES:
            raise MessageError(f"not a runner record: {len(data)} bytes")
        try:
            raw = json.loads(bytes(data).decode())
            return cls(**{k: raw[k] for k in ("run_id", "endpoint", "host", "pid", "nonce")})
        except (ValueError, KeyError, TypeError, RecursionError) as exc:
            raise MessageError(f"not a runner record: {exc}") from None

    def describe(self) -> str:
        """``the runner at tcp/...:7447 (pid 123 on host)``."""
        where = self.endpoint or "an unknown endpoint"
        return f"the runner at {where} (pid {self.pid} on {self.host})"
