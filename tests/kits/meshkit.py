"""Zenoh mesh formation as a swarm does it, without the swarm: K peer processes join one
rendezvous session, and each waits, with the agents' own readiness code, for the liveliness
token of everyone else.

Each peer (``python meshkit.py ENDPOINT RUN_ID ID K LOWLATENCY TIMEOUT``, started by
:func:`form_mesh`) opens a :class:`~etswarm.agents.transport.zenoh_session.ZenohTransport` from
:func:`~etswarm.agents.transport.zenoh_config.make_config` (the agents' config: it listens on
loopback and connects to the rendezvous, gossip links the peers), watches ``alive/*`` into a
:class:`~etswarm.agents.runtime.bridge.Presence` through a
:class:`~etswarm.agents.runtime.bridge.LoopBridge`, declares ``alive/<ID>`` and waits with
:meth:`~etswarm.agents.runtime.bridge.Presence.wait_for` — exactly what
:meth:`~etswarm.agents.runtime.process.AgentProcess.wait_ready` does. It prints one JSON line
(who it still misses after ``TIMEOUT`` s) and keeps its token until its stdin closes, so that
the others can still see it.
"""

from __future__ import annotations

import asyncio
import json
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

from etswarm.agents.runtime.bridge import LoopBridge, Presence
from etswarm.agents.transport.zenoh_config import make_config
from etswarm.agents.transport.zenoh_session import ZenohTransport
from etswarm.protocol.wire.keys import RUNNER, key

__all__ = ["form_mesh", "START_S"]

#: how long the peers may take to start (interpreter, imports, session), beyond their timeout
START_S = 30.0


async def _peer(endpoint: str, run_id: str, me: int, k: int, lowlatency: bool,
                timeout: float) -> None:
    t = ZenohTransport.open(make_config(connect=[endpoint], lowlatency=lowlatency))
    try:
        loop = asyncio.get_running_loop()
        presence = Presence()
        t.watch_presence(key(run_id, "alive", "*"), LoopBridge(loop).sink(presence.on_change))
        t.token(key(run_id, "alive", me))
        want: set[int | str] = {RUNNER, *range(k)}
        t0 = time.monotonic()
        try:
            async with asyncio.timeout(timeout):
                await presence.wait_for("alive", want)
        except TimeoutError:
            pass
        print(json.dumps({"id": me, "missing": sorted(map(str, presence.missing("alive", want))),
                          "s": round(time.monotonic() - t0, 3)}), flush=True)
        await loop.run_in_executor(None, sys.stdin.read)     # until the test closes stdin
    finally:
        t.close()


def form_mesh(k: int, *, lowlatency: bool, timeout: float = 10.0) -> dict[int, list[str]]:
    """One mesh of ``k`` peer processes around a rendezvous session of this process; who each
    peer still missed after ``timeout`` s (``{}``: everyone saw everyone). The peers are ended
    by their PIDs, whatever happens."""
    from etswarm.agents.runner.swarm import free_tcp_port

    run_id = f"mesh{os.getpid()}x{time.monotonic_ns() % 10**6}"
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    rendezvous = ZenohTransport.open(make_config(listen=[endpoint], lowlatency=lowlatency))
    peers: list[subprocess.Popen[str]] = []
    try:
        rendezvous.token(key(run_id, "alive", RUNNER))
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(
            [str(Path(__file__).parent), os.environ.get("PYTHONPATH", "")]))
        peers = [subprocess.Popen([sys.executable, __file__, endpoint, run_id, str(i), str(k),
                                   str(int(lowlatency)), str(timeout)],
                                  stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                                  env=env) for i in range(k)]
        missing: dict[int, list[str]] = {}
        deadline = time.monotonic() + timeout + START_S
        for i, p in enumerate(peers):
            assert p.stdout is not None
            ready, _, _ = select.select([p.stdout], [], [], max(0.0, deadline - time.monotonic()))
            assert ready, f"mesh peer {i} did not report within {timeout + START_S:g} s"
            line = p.stdout.readline()
            assert line, f"mesh peer {i} ended without a report (exit {p.wait()})"
            got = json.loads(line)
            if got["missing"]:
                missing[i] = got["missing"]
        return missing
    finally:
        for p in peers:
            if p.stdin is not None:
                p.stdin.close()
        deadline = time.monotonic() + 10
        for p in peers:
            try:
                p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                os.kill(p.pid, signal.SIGKILL)
                p.wait()
        rendezvous.close()


if __name__ == "__main__":
    ep, rid, who, count, low, wait = sys.argv[1:7]
    asyncio.run(_peer(ep, rid, int(who), int(count), low == "1", float(wait)))
