"""Why a payload from the wire was refused: :class:`Reason`, :class:`MessageError`, counts.

Every decoder of :mod:`.messages`, :mod:`.status` and :mod:`.control` raises
:class:`MessageError` (a ``ValueError``) carrying one :class:`Reason`; the inbound filter
(:mod:`.inbound`) adds the reasons that need context (who the key says sent it, the run's last
step, what that sender sent before) and counts every reject by reason (:class:`RejectCounts`).
The reasons, their names in traces and reports, and what each means:

=====================  ===========================================================================
``length``             too short, or a size that does not match the layout (``n`` says more or
                       fewer bytes than there are; a fixed-size message of another size)
``magic``              the first byte is not ``0xE7``
``version``            another protocol version
``kind``               an unknown kind, or a kind that has no business on this key (a START on an
                       ``obs`` key, a vector on ``ctl``)
``dimension``          the vector's ``n`` is 0 or not the system's
``field``              a field out of its domain (a stop reason, a start window, a telemetry flag)
``non_finite``         a NaN or an infinity among the values
``magnitude``          a value beyond :data:`MAX_MAGNITUDE` in absolute value
``sender_range``       a sender id that is no agent of the run (or the leader on ``eta``, a
                       follower on ``v``)
``sender_key``         the sender field differs from the agent whose key it arrived on
``step_beyond_run``    a step after the run's last step K
``order``              the sender's event index repeats or goes backwards, its step does not
                       increase, the index exceeds the step, or a leader sample's index is not
                       its step
``attachment``         a data publication without its 8-byte send time
``control_signature``  a control message whose HMAC tag is missing or wrong (:mod:`.control`)
``reply``              a query reply (status record, trace, chunk) that does not parse, or names
                       another agent than the one it answers for
``reply_signature``    a status or trace reply whose HMAC tag is missing or wrong: not from an
                       agent that holds this runner's control key (:mod:`.control`)
=====================  ===========================================================================

Pure: no I/O.
"""

from __future__ import annotations

import operator
from collections import Counter
from enum import StrEnum

__all__ = ["Reason", "MessageError", "RejectCounts", "MAX_MAGNITUDE", "MAX_FOLLOWERS",
           "U64_MAX", "check_u64"]

#: sender ids are a u16 on the wire
MAX_FOLLOWERS = 0xFFFF
U64_MAX = (1 << 64) - 1

#: The largest absolute value a vector message may carry (``magnitude``). Chosen so that
#: legitimate divergent runs pass — the paper's pathological Example 1 reaches 1.6e97 in its
#: 500 steps, Example 2's 2.2e24 in 300 — while nothing an accepted message carries can
#: overflow what is computed from it: a norm :math:`\|x\|^2 \le n L^2` stays finite for
#: any :math:`n < 10^8` (the trigger's gap, the reported errors), and an update multiplies a
#: predictor by at most :math:`c = \|E\| + \|\Phi\|\mu d_i(\sum_j a_{ij} + 1)`, after a
#: late one was rolled forward by :math:`E^{k-m}`: finite while
#: :math:`c\,\max_{m\le K}\|E^m\| < 10^{158}` (the library's plans: below 1e18).
#: ``tests/protocol/test_wire_inbound.py`` checks both sides on the shipped scenarios.
MAX_MAGNITUDE = 1e150


class Reason(StrEnum):
    """Why a payload was refused (see the module docstring); the value is the name in traces
    and reports."""

    LENGTH = "length"
    MAGIC = "magic"
    VERSION = "version"
    KIND = "kind"
    DIMENSION = "dimension"
    FIELD = "field"
    NON_FINITE = "non_finite"
    MAGNITUDE = "magnitude"
    SENDER_RANGE = "sender_range"
    SENDER_KEY = "sender_key"
    STEP_BEYOND_RUN = "step_beyond_run"
    ORDER = "order"
    ATTACHMENT = "attachment"
    CONTROL_SIGNATURE = "control_signature"
    REPLY = "reply"
    REPLY_SIGNATURE = "reply_signature"


class MessageError(ValueError):
    """A byte string is not a valid message of this protocol version; ``reason`` says why."""

    def __init__(self, message: str, reason: Reason = Reason.FIELD):
        super().__init__(message)
        self.reason = Reason(reason)


class RejectCounts(Counter[str]):
    """Rejects by reason name (a :class:`~collections.Counter`: ``total()`` is all of them);
    :meth:`as_dict` for records."""

    def add(self, reason: Reason | str) -> None:
        self[str(reason)] += 1

    def as_dict(self) -> dict[str, int]:
        """The non-zero counts, by reason name, in the order of :class:`Reason`."""
        order = {r.value: i for i, r in enumerate(Reason)}
        return {k: int(v) for k, v in sorted(self.items(), key=lambda kv: order.get(kv[0], 99))
                if v}


def check_u64(name: str, x: object, reason: Reason = Reason.FIELD) -> None:
    """Raise :class:`MessageError` unless ``x`` is an integer in ``[0, 2^64)``."""
    try:
        v = operator.index(x)  # type: ignore[arg-type]
    except TypeError:
        v = -1
    if not 0 <= v <= U64_MAX:
        raise MessageError(f"{name} must be an integer in [0, 2^64), got {x!r}", reason)
