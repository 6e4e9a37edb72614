"""The runner's view of agents that die during a run: :class:`Casualties`.

A run goes on when an agent dies (``docs/faults.md``): the runner notices it — its liveliness
token vanishes (at once for a dead process: its links close; after the lease, under a second,
for a frozen one), or its process exits — records an :class:`Incident`, launches a replacement
when the scenario's kill has a ``restart`` (``etswarm agent --rejoin``), and waits for everybody
else to finish. :meth:`Casualties.waiting_for` is who the run still waits for.
"""

from __future__ import annotations

import signal
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

from etswarm.agents.runner.monitor import SwarmMonitor
from etswarm.agents.runner.supervise import Launcher
from etswarm.agents.runtime.bridge import Presence
from etswarm.protocol.problem import Problem
from etswarm.protocol.wire.idranges import format_ids

__all__ = ["Incident", "Casualties", "describe_exit", "not_ready"]


def describe_exit(rc: int | None) -> str:
    """``"exited with code 3"``, ``"killed by SIGKILL"`` (``None``: still running or unknown)."""
    if rc is None:
        return "process state unknown"
    if rc < 0:
        try:
            return f"killed by {signal.Signals(-rc).name}"
        except ValueError:
            return f"killed by signal {-rc}"
    return f"exited with code {rc}"


def not_ready(problem: Problem, pres: Presence, want: set[int]) -> str:
    """Who is missing at the ready deadline, and what the half-ready ones wait for."""
    missing = sorted(int(i) for i in pres.missing("ready", want))
    never = [i for i in missing if not pres.has("alive", i)]
    half = [i for i in missing if pres.has("alive", i)]
    parts = []
    if never:
        parts.append(f"never joined: {', '.join(map(str, never))}")
    if half:
        waits = []
        for i in half:
            peers = sorted(pres.missing("alive", problem.out_neighbours(i)))
            waits.append(f"{i} (waits for {', '.join(map(str, peers))})" if peers else str(i))
        parts.append(f"joined but not ready: {', '.join(waits)}")
    return f"missing {', '.join(map(str, missing))} ({'; '.join(parts)})"


@dataclass
class Incident:
    """One agent's death as the runner saw it."""

    agent: int
    planned: bool                 # an injected kill of the scenario
    step: int                     # the last step it was heard of (telemetry)
    detected_unix_ns: int
    cause: str                    # how it was noticed, and how the process ended
    log_line: str = ""            # the last error line of its log, if any
    restart_planned: int | None = None
    restarted: bool = False       # a replacement was launched
    detection_ms: float | None = None   # from its recorded death to the runner noticing it
    #: the process it ran in (``None``: unknown, e.g. an in-process run) and every agent that
    #: process ran (a packed host's K agents die together when the process does)
    pid: int | None = None
    process_agents: list[int] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def describe(self) -> str:
        what = "killed as planned" if self.planned else "died"
        back = " (restart launched)" if self.restarted else ""
        line = f": {self.log_line}" if self.log_line else ""
        host = f" (host pid {self.pid} of agents {format_ids(self.process_agents)})" \
            if len(self.process_agents) > 1 else ""
        return f"agent {self.agent} {what} near step {self.step}, {self.cause}{host}{back}{line}"


#: how long the runner waits for the exit status of a local agent whose liveliness vanished
#: before it records the death without one: Zenoh's liveliness DELETE of a killed process can
#: arrive before the process is reaped (seen: "its liveliness vanished" of a SIGKILLed host,
#: without "killed by SIGKILL"); not for a planned kill of one agent of a packed host (the process
#: runs on)
EXIT_STATUS_WAIT_NS = 1_000_000_000


class Casualties:
    """Deaths and restarts of one run's agents (``ids``; ``remote`` ones are never
    relaunched: they run elsewhere)."""

    def __init__(self, problem: Problem, ids: list[int], *, launcher: Launcher,
                 relaunch: Callable[[int], None] | None, remote: tuple[int, ...] = (),
                 now_ns: Callable[[], int] = time.time_ns):
        self.problem, self.ids, self.launcher = problem, ids, launcher
        self.now_ns = now_ns           # the runner's clock (Unix ns), as the agents' traces
        self.relaunch, self.remote = relaunch, set(remote)
        self.incidents: list[Incident] = []
        self.dead: set[int] = set()          # dead for good
        self.returning: set[int] = set()     # dead, a replacement launched and not yet seen
        self._exits_seen: dict[int, int] = {}
        self._vanished_at: dict[int, int] = {}   # liveliness gone, exit status not yet known

    def waiting_for(self, watch: SwarmMonitor) -> set[int]:
        """Agents the run still waits for: alive (or coming back) and not done."""
        done = {i for i, t in watch.telemetry.items() if t.done}
        return set(self.ids) - self.dead - done

    def poll(self, watch: SwarmMonitor) -> list[Incident]:
        """New incidents since the last call (and the replacements launched for them)."""
        pres = watch.presence
        done = {i for i, t in watch.telemetry.items() if t.done}
        new: list[Incident] = []
        exited = self.launcher.exited()
        for i in list(self.returning):
            if exited.get(i) is not None:      # the replacement ended before it finished
                self.returning.discard(i)
                self.dead.add(i)
                inc = Incident(agent=i, planned=False, step=0, detected_unix_ns=self.now_ns(),
                               cause=f"its replacement {describe_exit(exited[i])}",
                               log_line=self.launcher.last_log_line(i))
                self.incidents.append(inc)
                new.append(inc)
            elif pres.has("alive", i):
                self.returning.discard(i)
        for i in self.ids:
            if i in self.dead or i in self.returning or i in done:
                continue
            gone = i in pres.left["alive"] and not pres.has("alive", i)
            rc = exited.get(i)
            if not gone and rc is None:
                continue
            if rc is None and i not in self.remote and not self._ends_alone(i):
                # its exit status is on its way
                first = self._vanished_at.setdefault(i, self.now_ns())
                if self.now_ns() - first < EXIT_STATUS_WAIT_NS:
                    continue
            new.append(self._record(i, watch, gone, rc, self._vanished_at.pop(i, None)))
        return new

    def _ends_alone(self, i: int) -> bool:
        """Agent ``i``'s planned kill ends it alone in a packed host: its process runs on, so
        no exit status is coming (waiting for one would delay its restart by
        :data:`EXIT_STATUS_WAIT_NS`)."""
        if self.problem.faults.kill_of(i) is None:
            return False
        where = getattr(self.launcher, "process_of", None)
        return where is not None and where(i) is not None

    def _record(self, i: int, watch: SwarmMonitor, gone: bool, rc: int | None,
                noticed_ns: int | None = None) -> Incident:
        """The incident of agent ``i``, noticed at ``noticed_ns`` (default: now)."""
        kill = self.problem.faults.kill_of(i)
        tel = watch.telemetry.get(i)
        how = "its liveliness vanished" if gone else "its process ended"
        rc_text = describe_exit(rc) if rc is not None else ""
        inc = Incident(agent=i, planned=kill is not None, step=tel.step if tel else 0,
                       detected_unix_ns=self.now_ns() if noticed_ns is None else noticed_ns,
                       cause=how + (f", {rc_text}" if rc_text else ""),
                       log_line=self.launcher.last_log_line(i) if rc is not None else "",
                       restart_planned=kill.restart if kill is not None else None)
        where = getattr(self.launcher, "process_of", None)
        proc = where(i) if where is not None else None
        if proc is not None:
            inc.pid, inc.process_agents = proc[0], list(proc[1])
        if kill is not None and kill.restart is not None and i not in self.remote \
                and self.relaunch is not None:
            self.relaunch(i)
            inc.restarted = True
            self.returning.add(i)
            watch.presence.left["alive"].discard(i)
        else:
            self.dead.add(i)
        self.incidents.append(inc)
        return inc
