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
the others can still see it. Its stages go to its stderr (a log file); a peer that does not
report in time is asked for the stacks of its threads (``faulthandler``, SIGUSR1) and the
failure shows its process state, its stages and those stacks: a loaded machine's rare hang
(one mesh of about 16 beside two CPU hogs) says where it hung.
"""

from __future__ import annotations

import asyncio
import faulthandler
import json
import os
import select
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from etswarm.agents.runtime.bridge import LoopBridge, Presence
from etswarm.agents.transport.zenoh_config import make_config
from etswarm.agents.transport.zenoh_session import ZenohTransport
from etswarm.protocol.wire.keys import RUNNER, key

__all__ = ["form_mesh", "DeclareHangError", "START_S"]


class DeclareHangError(AssertionError):
    """A peer never got out of ``declare_token`` (its last stage is "session open"): Zenoh's
    runtime deadlock, eclipse-zenoh/zenoh#2581 (``RUNTIME_WORKERS`` in
    :mod:`etswarm.agents.transport.zenoh_config`), not the mesh's formation."""

#: how long the peers may take to start (interpreter, imports, session), beyond their timeout
START_S = 30.0


def _stage(what: str, t0: float = time.monotonic()) -> None:
    """A peer's progress on its stderr (a log file of the test), to tell where one got stuck."""
    print(f"{time.monotonic() - t0:8.3f} s  {what}", file=sys.stderr, flush=True)


async def _peer(endpoint: str, run_id: str, me: int, k: int, lowlatency: bool,
                timeout: float) -> None:
    _stage("opening the session")
    t = ZenohTransport.open(make_config(connect=[endpoint], lowlatency=lowlatency))
    _stage("session open")
    try:
        loop = asyncio.get_running_loop()
        presence = Presence()
        t.watch_presence(key(run_id, "alive", "*"), LoopBridge(loop).sink(presence.on_change))
        t.token(key(run_id, "alive", me))
        _stage("token declared, waiting for the others")
        want: set[int | str] = {RUNNER, *range(k)}
        t0 = time.monotonic()
        try:
            async with asyncio.timeout(timeout):
                await presence.wait_for("alive", want)
        except TimeoutError:
            pass
        print(json.dumps({"id": me, "missing": sorted(map(str, presence.missing("alive", want))),
                          "s": round(time.monotonic() - t0, 3)}), flush=True)
        _stage("reported")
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
    logs = Path(tempfile.mkdtemp(prefix="etswarm-mesh-"))
    try:
        rendezvous.token(key(run_id, "alive", RUNNER))
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(
            [str(Path(__file__).parent), os.environ.get("PYTHONPATH", "")]))
        for i in range(k):        # each peer's stderr: its stages (the post-mortem reads it)
            with (logs / f"peer-{i}.log").open("w") as log:
                peers.append(subprocess.Popen(
                    [sys.executable, __file__, endpoint, run_id, str(i), str(k),
                     str(int(lowlatency)), str(timeout)], stdin=subprocess.PIPE,
                    stdout=subprocess.PIPE, stderr=log, text=True, env=env))
        missing: dict[int, list[str]] = {}
        deadline = time.monotonic() + timeout + START_S
        for i, p in enumerate(peers):
            assert p.stdout is not None
            ready, _, _ = select.select([p.stdout], [], [], max(0.0, deadline - time.monotonic()))
            if not ready:
                log = logs / f"peer-{i}.log"
                stages = log.read_text(errors="replace")
                why = f"mesh peer {i} did not report within {timeout + START_S:g} s: " \
                      f"{_post_mortem(p, log)}"
                if "session open" in stages and "token declared" not in stages:
                    raise DeclareHangError(why)
                raise AssertionError(why)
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
        shutil.rmtree(logs, ignore_errors=True)


def _post_mortem(p: subprocess.Popen[str], log: Path) -> str:
    """What a peer that did not report was doing: its process state, its stages and the stacks
    of its Python threads (``faulthandler`` on SIGUSR1)."""
    try:
        state = next(ln for ln in Path(f"/proc/{p.pid}/status").read_text().splitlines()
                     if ln.startswith("State:"))
        os.kill(p.pid, signal.SIGUSR1)
        time.sleep(1.0)
    except (OSError, StopIteration):
        state = f"ended (exit {p.poll()})"
    return f"{state}\n{log.read_text(errors='replace')[-6000:]}"


if __name__ == "__main__":
    faulthandler.register(signal.SIGUSR1, all_threads=True)     # the test's post-mortem
    ep, rid, who, count, low, wait = sys.argv[1:7]
    asyncio.run(_peer(ep, rid, int(who), int(count), low == "1", float(wait)))
