"""Process supervision: the runner's agent processes, spawned and signalled only by their PIDs.

:class:`ChildSet` is the runner's :class:`Launcher` for real runs: each agent is ``python -m
etswarm.agents ...`` in a new session (the terminal's Ctrl-C goes to the runner, which stops the
agents), logging to its own file. Ending a run sends SIGTERM to the children that are still
alive, SIGKILL after a grace period, and reaps them all; nothing else is ever signalled.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import signal
import subprocess
import time
from pathlib import Path
from typing import IO, Protocol

__all__ = ["Launcher", "ChildSet", "last_error_line"]


class Launcher(Protocol):
    """What the runner needs from whatever starts its agents (processes, or tasks in tests)."""

    def exited(self) -> dict[int, int]:
        """Agents that have ended, with their exit codes."""
        ...

    def exit_codes(self) -> dict[int, int | None]:
        """Every agent started, with its exit code (``None`` while it runs)."""
        ...

    def last_log_line(self, agent_id: int) -> str: ...

    async def wait_all(self, timeout: float) -> bool: ...

    def close(self) -> None: ...


_LEVELS = (" ERROR ", " CRITICAL ", " WARNING ")


def last_error_line(lines: list[str]) -> str:
    """The line that says what went wrong, from the end of a log: an exception's message
    (``Name: text`` after a ``Traceback``) or a record at WARNING or above; ``""`` if none."""
    tb = max((j for j, line in enumerate(lines) if "Traceback (most recent call last)" in line),
             default=len(lines))
    for j in range(len(lines) - 1, -1, -1):
        line = lines[j].strip()
        if any(lv in f" {line} " for lv in _LEVELS) or (
                j > tb and line and not line.startswith(("File ", "^", "~")) and ":" in line):
            return line
    return ""


class ChildSet:
    """The runner's agent processes, signalled only by their own PIDs. A packed host is one
    process for several agents (:meth:`spawn_group`): each of its agents maps to it, so its
    exit is every one of its agents' exit."""

    def __init__(self) -> None:
        self.procs: dict[int, subprocess.Popen[bytes]] = {}
        self._logs: dict[Path, IO[bytes]] = {}
        self.log_paths: dict[int, Path] = {}
        self.history: dict[int, list[int | None]] = {}   # exit codes of earlier incarnations
        self.groups: dict[int, tuple[int, ...]] = {}     # agent -> the agents of its process
        self._started: list[subprocess.Popen[bytes]] = []

    def spawn(self, agent_id: int, argv: list[str], log_path: Path) -> None:
        """Start agent ``agent_id`` alone (again: a restart appends to its log and keeps the
        exit code of the one before in ``history``)."""
        self.spawn_group((agent_id,), argv, log_path)

    def spawn_group(self, ids: tuple[int, ...], argv: list[str], log_path: Path) -> None:
        """Start one process that runs the agents ``ids`` (a packed host, logging to
        ``log_path``)."""
        for i in ids:
            old = self.procs.get(i)
            if old is not None:
                self.history.setdefault(i, []).append(old.poll())
        log = self._logs.get(log_path)
        if log is None:
            log = self._logs[log_path] = open(log_path, "ab")  # noqa: SIM115 - closed in close()
        proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=log,
                                stderr=subprocess.STDOUT, env=dict(os.environ),
                                start_new_session=True, close_fds=True)
        self._started.append(proc)
        for i in ids:
            self.procs[i] = proc
            self.log_paths[i] = log_path
            self.groups[i] = tuple(ids)

    def process_of(self, agent_id: int) -> tuple[int, tuple[int, ...]] | None:
        """The PID of agent ``agent_id``'s (current) process and every agent it runs."""
        p = self.procs.get(agent_id)
        return None if p is None else (p.pid, self.groups.get(agent_id, (agent_id,)))

    def pids(self) -> list[int]:
        """Every process started, earlier incarnations' included."""
        return sorted({p.pid for p in self._started})

    def exited(self) -> dict[int, int]:
        return {i: rc for i, p in self.procs.items() if (rc := p.poll()) is not None}

    def exit_codes(self) -> dict[int, int | None]:
        return {i: p.poll() for i, p in self.procs.items()}

    def last_log_line(self, agent_id: int) -> str:
        """The last error line of the agent's log (a traceback's last line, or a line logged
        at WARNING or above), or ``""``: never an unrelated progress line."""
        try:
            lines = self.log_paths[agent_id].read_text(errors="replace").strip().splitlines()
        except (KeyError, OSError):
            return ""
        return last_error_line(lines)

    def _unique(self) -> list[subprocess.Popen[bytes]]:
        return list({p.pid: p for p in self.procs.values()}.values())

    async def wait_all(self, timeout: float) -> bool:
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout
        while loop.time() < deadline:
            if all(p.poll() is not None for p in self._unique()):
                return True
            await asyncio.sleep(0.02)
        return all(p.poll() is not None for p in self._unique())

    def terminate(self, grace: float = 3.0) -> None:
        """SIGTERM every live child, SIGKILL what is left after ``grace`` s; reap all."""
        live = [p for p in self._unique() if p.poll() is None]
        for p in live:
            with contextlib.suppress(ProcessLookupError):
                os.kill(p.pid, signal.SIGTERM)
        deadline = time.monotonic() + grace
        for p in live:
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(timeout=max(0.0, deadline - time.monotonic()))
        for p in live:
            if p.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(p.pid, signal.SIGKILL)
                p.wait(timeout=5)

    def close(self) -> None:
        self.terminate()
        for f in self._logs.values():
            f.close()
        self._logs.clear()
