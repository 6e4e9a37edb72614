"""The inbound filter: every payload an agent or the runner receives passes here first.

:class:`InboundFilter` decides, for one receiver, whether a publication is accepted, and counts
each reject by :class:`~etswarm.protocol.wire.rejects.Reason` (:class:`RejectCounts`). Nothing it
refuses reaches an observer, a trace or a report, and it never raises on input. The checks, in
the order they apply (the first failing one names the reject):

**Data** (:meth:`InboundFilter.data`: an event broadcast on ``obs/<j>/eta`` or a leader sample
on ``obs/0/v``, from the subscription bound to agent ``j``):

1. :func:`~etswarm.protocol.wire.messages.decode` with the system's ``n`` and the run's ``N``:
   ``length``, ``magic``, ``version``, ``kind`` (ETA or SAMPLE only), ``length``, ``dimension``,
   ``sender_range``, ``order`` (a sample's index is its step), ``non_finite``, ``magnitude``
   (:data:`~etswarm.protocol.wire.rejects.MAX_MAGNITUDE`);
2. ``attachment``: the 8-byte send time is there;
3. ``sender_key``: the sender field is ``j``, the agent whose key it came on;
4. ``step_beyond_run``: the step is at most the run's last step K (decisions are made at
   :math:`t_0..t_K`);
5. ``order``: the index is at most the step, and both are strictly greater than those of the
   last message accepted from ``j``. A follower's broadcasts satisfy it by construction (its
   index ``l`` counts its events, one broadcast per step at most, ``l <= k``; a restarted
   follower resumes with index = its restart step), and the leader's samples have index = step.
   A message that repeats or goes back is a replay or a forgery; were it genuine, the observer
   would ignore it anyway (its predictor already holds a newer broadcast).

**Control** (:meth:`InboundFilter.control`, on ``ctl``): ``control_signature`` first — the HMAC
tag of :mod:`.control` over run id and payload, so nothing unauthenticated is even parsed —
then :func:`~etswarm.protocol.wire.messages.decode` (START or STOP only).

**Telemetry** (:meth:`InboundFilter.telemetry`, on ``telemetry/<i>``, at the runner and at
watchers): decode (TELEMETRY only, state dimension 0 or ``n``), then ``sender_key``.

Query replies that do not parse are counted with :meth:`InboundFilter.reject` (``reply``).
One filter per receiver; it is not thread-safe (call it from the receiver's event loop).
Pure: no I/O.
"""

from __future__ import annotations

from typing import cast

from etswarm.protocol.wire.control import verify_control
from etswarm.protocol.wire.messages import (
    SEND_TIME_SIZE,
    Kind,
    StartMessage,
    StopMessage,
    TelemetryMessage,
    VectorMessage,
    decode,
)
from etswarm.protocol.wire.rejects import MAX_MAGNITUDE, MessageError, Reason, RejectCounts

__all__ = ["InboundFilter", "RejectCounts", "Reason"]

_DATA = (Kind.ETA, Kind.SAMPLE)
_CONTROL = (Kind.START, Kind.STOP)
_TELEMETRY = (Kind.TELEMETRY,)


class InboundFilter:
    """Accept or refuse what one receiver gets (see the module docstring).

    ``n``: the system's dimension; ``max_sender``: the largest agent id ``N``; ``steps``: the
    run's last step K (``None`` until the start is known: then no ``step_beyond_run`` check);
    ``run_id`` and ``control_key``: to verify control tags (``control_key`` may be set later);
    ``counts``: where rejects are counted (shared, e.g. with a trace).
    """

    def __init__(self, *, n: int | None, max_sender: int, steps: int | None = None,
                 run_id: str = "", control_key: bytes | None = None,
                 counts: RejectCounts | None = None, max_magnitude: float = MAX_MAGNITUDE):
        self.n, self.max_sender, self.steps = n, int(max_sender), steps
        self.run_id, self.control_key = run_id, control_key
        self.counts = counts if counts is not None else RejectCounts()
        self.max_magnitude = float(max_magnitude)
        self.accepted = 0
        #: the last refusal, for a log line
        self.last_error: MessageError | None = None
        self._last: dict[int, tuple[int, int]] = {}   # sender -> (index, step) last accepted

    # -- the checks (raise MessageError) ------------------------------------------------------
    def check_data(self, payload: bytes, attachment: bytes | None,
                   expected_sender: int | None) -> VectorMessage:
        """The accepted vector message, or :class:`MessageError`; on success the sender's
        order state advances. ``expected_sender`` ``None``: the key is unknown (no check)."""
        msg = cast(VectorMessage, decode(payload, n=self.n, max_sender=self.max_sender,
                                         kinds=_DATA, max_magnitude=self.max_magnitude))
        if attachment is None or len(attachment) != SEND_TIME_SIZE:
            raise MessageError(f"a data publication without its {SEND_TIME_SIZE}-byte send "
                               "time", Reason.ATTACHMENT)
        if expected_sender is not None and msg.sender != expected_sender:
            raise MessageError(f"sender {msg.sender} on the key of agent {expected_sender}",
                               Reason.SENDER_KEY)
        if self.steps is not None and msg.step > self.steps:
            raise MessageError(f"step {msg.step} beyond the run's last step {self.steps}",
                               Reason.STEP_BEYOND_RUN)
        if msg.index > msg.step:
            raise MessageError(f"event index {msg.index} above its step {msg.step}",
                               Reason.ORDER)
        last = self._last.get(msg.sender)
        if last is not None and not (msg.index > last[0] and msg.step > last[1]):
            raise MessageError(f"agent {msg.sender}: index {msg.index} at step {msg.step} after "
                               f"index {last[0]} at step {last[1]} (a repeat or going back)",
                               Reason.ORDER)
        self._last[msg.sender] = (msg.index, msg.step)
        return msg

    def check_control(self, payload: bytes, attachment: bytes | None
                      ) -> StartMessage | StopMessage:
        verify_control(self.control_key, self.run_id, payload, attachment)
        return cast(StartMessage | StopMessage, decode(payload, kinds=_CONTROL))

    def check_telemetry(self, payload: bytes, expected_sender: int | None) -> TelemetryMessage:
        msg = cast(TelemetryMessage, decode(payload, n=self.n, max_sender=self.max_sender,
                                            kinds=_TELEMETRY))
        if expected_sender is not None and msg.sender != expected_sender:
            raise MessageError(f"telemetry of agent {msg.sender} on the key of agent "
                               f"{expected_sender}", Reason.SENDER_KEY)
        return msg

    # -- the filter (count, never raise) ------------------------------------------------------
    def data(self, payload: bytes, attachment: bytes | None,
             expected_sender: int | None) -> VectorMessage | None:
        """The message if accepted; ``None`` (and one reject counted) if not."""
        try:
            msg = self.check_data(payload, attachment, expected_sender)
        except MessageError as exc:
            self._refuse(exc)
            return None
        self.accepted += 1
        return msg

    def control(self, payload: bytes, attachment: bytes | None
                ) -> StartMessage | StopMessage | None:
        try:
            msg = self.check_control(payload, attachment)
        except MessageError as exc:
            self._refuse(exc)
            return None
        self.accepted += 1
        return msg

    def telemetry(self, payload: bytes, expected_sender: int | None) -> TelemetryMessage | None:
        try:
            msg = self.check_telemetry(payload, expected_sender)
        except MessageError as exc:
            self._refuse(exc)
            return None
        self.accepted += 1
        return msg

    def reject(self, reason: Reason, message: str = "") -> None:
        """Count a reject found elsewhere (e.g. a query reply that does not parse)."""
        self._refuse(MessageError(message or str(reason), reason))

    def _refuse(self, exc: MessageError) -> None:
        self.counts.add(exc.reason)
        self.last_error = exc
