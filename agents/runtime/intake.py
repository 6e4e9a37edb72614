"""What arrives on the data path, received once per process: :class:`Inbox`, :class:`Intake`,
:class:`Mailbox`.

A packed host of K agents (:mod:`.host`) needs each neighbour's broadcasts (``obs/<j>/eta``) and
the leader's samples (``obs/0/v``) for every local agent that listens to them. The process
subscribes **once per key** (:meth:`Intake.listen`: one Zenoh subscriber for ``obs/<j>/eta``
however many local agents listen to ``j``), so a broadcast that reaches m agents of one process
costs one Zenoh-to-Python callback, not m; the loop decodes and filters it **once**
(:meth:`Intake.pump`: one :class:`~etswarm.protocol.wire.inbound.InboundFilter` per process) and
hands the accepted message to the :class:`Mailbox` of every local agent that listens to ``j``.
The network is unchanged (one put per event, the same subscriptions per session, so a secured
run's ACLs are too), and each agent still records the receive time of the one callback.

A lone agent (a process of one, or a :class:`~etswarm.agents.runtime.agent.FollowerAgent` built
without a host) is the case K = 1 of the same code: one intake with one mailbox; so is the
runner's :class:`~etswarm.agents.runner.monitor.SwarmMonitor` (one mailbox for every sender).

**Rejects.** The filter's decision depends only on the publication and on what was accepted
before on that key, which every listener of the key has seen alike; so a refused publication is
counted (by reason) once in the reject counts of **each local agent that listens to its key** —
what that agent would have counted had it received the publication alone. An agent's
``rejects`` (trace meta, telemetry, report) therefore do not depend on the packing; the
process's own count of refusals, each counted once, is :attr:`Intake.refused`.

**Counters** (:meth:`Intake.stats`, in every agent's trace meta as ``process_rx``):
``deliveries`` — transport callbacks on the data subscriptions (one per publication per
subscribed key, however many local listeners); ``decodes`` — payloads decoded and filtered
(each delivery once, so equal to ``deliveries`` once everything is pumped); ``handed`` —
accepted messages put in mailboxes (one per local listener: what K separate processes would
have received and decoded); ``refused`` — deliveries the filter refused; ``subscriptions`` —
data subscriptions declared (one per sender in ``senders``, the keys any local agent listened
to, as id ranges: ``"0-3,7"``), ``declared`` those still declared.
"""

from __future__ import annotations

import collections
import logging
from collections.abc import Callable
from typing import Any

from etswarm.agents.transport.base import Declared, Sink
from etswarm.protocol.wire.idranges import format_ids
from etswarm.protocol.wire.inbound import InboundFilter
from etswarm.protocol.wire.messages import VectorMessage, decode_send_time
from etswarm.protocol.wire.rejects import RejectCounts

__all__ = ["Inbox", "Intake", "Mailbox", "log_reject", "Received", "Accepted"]

log = logging.getLogger("etswarm.agents.runtime.agent")

#: ``(sender the key says, payload, attachment, recv_ns)``; sender ``None``: key unknown
Received = tuple[int | None, bytes, bytes | None, int]
#: ``(message, its step, send_unix_ns, recv_ns)``: what a mailbox holds (the step: when it is
#: due, unless a link fault delays it; the follower's pending list takes these as they are)
Accepted = tuple[VectorMessage, int, int, int]
#: ``subscribe(key_expr, sink)``: a transport's, e.g. a session's
Subscribe = Callable[[str, Sink], Declared]


def log_reject(who: str, counts: RejectCounts, inbound: InboundFilter) -> None:
    """Log a reject: the first of each reason, and the 10th, 100th, ... at warning level."""
    exc = inbound.last_error
    if exc is None:
        return
    c = counts[str(exc.reason)]
    level = logging.WARNING if c > 0 and 10 ** int(len(str(c)) - 1) == c else logging.DEBUG
    log.log(level, "%s: refused a message (%s, %d so far): %s", who, exc.reason, c, exc)


class Inbox:
    """Publications handed over from transport threads; the sinks are :meth:`sink_for` (bound
    to the agent whose key a subscription is on) and :meth:`put` (key unknown).

    A sink only appends (``deque.append`` is thread-safe and wakes nobody); the loop drains
    (:meth:`drain_raw`), and decodes and filters there, off the receive path.
    """

    def __init__(self) -> None:
        self._q: collections.deque[Received] = collections.deque()

    def __len__(self) -> int:
        return len(self._q)

    def sink_for(self, sender: int) -> Callable[[bytes, bytes | None, int], None]:
        """The sink of the subscription to agent ``sender``'s key."""
        append = self._q.append
        return lambda payload, attachment, recv_ns: append((sender, payload, attachment,
                                                            recv_ns))

    def put(self, payload: bytes, attachment: bytes | None, recv_ns: int,
            sender: int | None = None) -> None:
        """One publication; ``sender``: the agent whose key it came on (``None``: unknown)."""
        self._q.append((sender, payload, attachment, recv_ns))

    def drain_raw(self) -> list[Received]:
        """Everything received so far, oldest first."""
        out = []
        q = self._q
        while q:
            out.append(q.popleft())
        return out

    def drain(self) -> list[tuple[bytes, int, int]]:
        """Everything received so far as ``(payload, send_ns, recv_ns)``, oldest first."""
        return [(p, decode_send_time(a), r) for _, p, a, r in self.drain_raw()]


class Mailbox:
    """One agent's share of an :class:`Intake`: the accepted messages handed to it (oldest
    first) and its reject counts (``counts``, shared with its trace)."""

    __slots__ = ("id", "counts", "intake", "items")

    def __init__(self, agent_id: int, counts: RejectCounts, intake: Intake):
        self.id, self.counts, self.intake = agent_id, counts, intake
        self.items: list[Accepted] = []

    def take(self) -> list[Accepted]:
        """Pump the intake, then everything handed to this mailbox so far (and forget it)."""
        if self.intake.inbox._q:             # the quiet step: nothing arrived, no call
            self.intake.pump()
        out = self.items
        if out:
            self.items = []
        return out


class _Listening:
    """``mailbox`` listens to ``sender`` until :meth:`undeclare` (the last listener of a key
    undeclares its subscription)."""

    def __init__(self, intake: Intake, sender: int | None, box: Mailbox):
        self.intake, self.sender, self.box = intake, sender, box

    def undeclare(self) -> None:
        self.intake.leave(self.sender, self.box)


class Intake:
    """The data path of one process (see the module docstring): its subscriptions, its one
    :class:`InboundFilter` and the mailboxes it fills.

    ``subscribe``: the transport's (``None``: no transport, publications come by
    :attr:`inbox`'s sinks only, e.g. in tests, or the runner's monitor); ``who``: a name for
    log lines (``None``: refusals are not logged). ``n`` ``None``: any dimension. Call from the
    event loop (the sinks excepted).
    """

    def __init__(self, *, n: int | None, max_sender: int, run_id: str = "",
                 subscribe: Subscribe | None = None, who: str | None = "agent"):
        self.inbox = Inbox()
        self.filter = InboundFilter(n=n, max_sender=max_sender, run_id=run_id)
        self.who = who
        self._subscribe = subscribe
        self._routes: dict[int | None, list[Mailbox]] = {}
        self._subs: dict[int, Declared] = {}
        self.senders: set[int] = set()        # every sender ever subscribed to
        self.decodes = self.handed = 0

    @property
    def refused(self) -> int:
        return int(self.filter.counts.total())

    @property
    def deliveries(self) -> int:
        """Callbacks so far: those decoded, and those still waiting in the inbox."""
        return self.decodes + len(self.inbox)

    def listen(self, sender: int | None, box: Mailbox, key_expr: str | None = None
               ) -> _Listening:
        """``box`` gets ``sender``'s accepted messages (``None``: every sender's, the case of a
        lone agent's test inbox); the first listener of ``sender`` declares the subscription
        to ``key_expr`` (its key)."""
        boxes = self._routes.setdefault(sender, [])
        if box not in boxes:
            boxes.append(box)
        if sender is not None and sender not in self._subs and key_expr is not None \
                and self._subscribe is not None:
            self._subs[sender] = self._subscribe(key_expr, self.inbox.sink_for(sender))
            self.senders.add(sender)
        return _Listening(self, sender, box)

    def leave(self, sender: int | None, box: Mailbox) -> None:
        """``box`` no longer listens to ``sender``; nobody left: the subscription goes."""
        boxes = self._routes.get(sender, [])
        if box in boxes:
            boxes.remove(box)
        if not boxes:
            self._routes.pop(sender, None)
            sub = self._subs.pop(sender, None) if sender is not None else None
            if sub is not None:
                sub.undeclare()

    def pump(self) -> None:
        """Decode and filter what arrived (once each), and hand each accepted message to every
        mailbox listening to its sender; a refusal is counted for each of them (the rule of
        the module docstring). Cheap when nothing arrived: every agent's step calls it."""
        q = self.inbox._q
        if not q:
            return
        routes, anyone = self._routes, self._routes.get(None, ())
        check = self.filter.data
        n = 0
        while q:
            sender, payload, att, recv_ns = q.popleft()
            n += 1
            boxes = routes.get(sender, ()) if sender is not None else ()
            msg = check(payload, att, sender)
            if msg is None:
                reason = self.filter.last_error.reason  # type: ignore[union-attr]
                for box in (*boxes, *anyone):
                    box.counts.add(reason)
                if self.who is not None:
                    log_reject(self.who, self.filter.counts, self.filter)
                continue
            item = (msg, msg.step, decode_send_time(att), recv_ns)
            for box in boxes:
                box.items.append(item)
            for box in anyone:
                box.items.append(item)
            self.handed += len(boxes) + len(anyone)
        self.decodes += n

    def set_steps(self, steps: int) -> None:
        """The run's last step K is known: from now on a step beyond it is refused."""
        self.filter.steps = steps

    def stats(self) -> dict[str, Any]:
        """The process's data-path counters (see the module docstring)."""
        return {"deliveries": self.deliveries, "decodes": self.decodes,
                "handed": self.handed, "refused": self.refused,
                "subscriptions": len(self.senders), "declared": len(self._subs),
                "senders": format_ids(self.senders)}
