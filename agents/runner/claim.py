"""One runner per run id on a network: a runner finds out whether its run id is taken before it
declares anything of its run, and answers the same question for the next one.

Every key of a run lives under ``etswarm/<run-id>/`` (:mod:`etswarm.protocol.wire.keys`): two
runners of one run id on one Zenoh network (a shared ``--rendezvous``, multicast scouting)
would hear each other's agents, and one of them would report the other's run as its own. So a
runner

1. asks ``etswarm/<run>/runner`` right after its session opens (:func:`find_runner`: a
   query, answered by every runner of that run id that can be reached; asked again a few
   times within :data:`CLAIM_SETTLE_S` when the session joins an existing network, whose
   declarations take a moment to arrive), and refuses at once — :class:`RunIdTakenError`,
   naming the other runner's endpoint, host and pid — when one answers;
2. then serves the same queryable itself (:class:`RunnerRecord` with a random ``nonce``), and
   asks once more after it has declared it: of two runners that started at the same moment,
   each then sees the other, and both refuse rather than mix.

What the check cannot see: a runner on another Zenoh network (that is no conflict), or one
whose session has not yet joined when this one asks and that itself joins before this one has
declared its queryable (step 2 closes that window for both).
"""

from __future__ import annotations

import asyncio
import os
import secrets
import socket

from etswarm.agents.transport.base import Query, Transport
from etswarm.protocol.wire.keys import key
from etswarm.protocol.wire.rejects import MessageError
from etswarm.protocol.wire.status import RunnerRecord

__all__ = ["RunIdTakenError", "find_runner", "runner_record", "answer_runner", "CLAIM_SETTLE_S"]

#: how long a runner that joins an existing network keeps asking whether its run id is taken
CLAIM_SETTLE_S = 0.15


class RunIdTakenError(RuntimeError):
    """Another runner runs this run id on this network; ``other`` is its record."""

    def __init__(self, run_id: str, other: RunnerRecord):
        self.run_id, self.other = run_id, other
        super().__init__(f"run id {run_id!r} is taken on this Zenoh network: "
                         f"{other.describe()} runs it; choose another --run-id (or leave it "
                         "out: a fresh one is drawn)")


def runner_record(run_id: str, endpoint: str) -> RunnerRecord:
    """This runner's record (a fresh nonce)."""
    return RunnerRecord(run_id, endpoint, socket.gethostname(), os.getpid(),
                        secrets.token_hex(8))


def answer_runner(record: RunnerRecord, query: Query) -> None:
    """The ``runner`` queryable's handler (on the loop)."""
    try:
        query.reply(key(record.run_id, "runner"), record.encode())
    finally:
        query.drop()


async def find_runner(transport: Transport, run_id: str, *, mine: str | None = None,
                      settle: float = 0.0) -> RunnerRecord | None:
    """Another runner of ``run_id`` that answers on this network (not the one whose nonce is
    ``mine``), or ``None``; asked again until ``settle`` seconds have passed."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + settle
    pause = 0.05
    while True:
        # a query ends when every runner that serves the key has answered (at once when none
        # does): the timeout is only waited for one that is slow to answer, on a loaded host
        for r in await transport.query(key(run_id, "runner"), 2.0):
            try:
                rec = RunnerRecord.decode(r.payload)
            except MessageError:
                continue
            if rec.run_id == run_id and rec.nonce != mine:
                return rec
        if loop.time() >= deadline:
            return None
        await asyncio.sleep(min(pause, max(0.0, deadline - loop.time())))
        pause *= 2
