"""What one agent process is told (:class:`AgentOptions`, from ``etswarm agent``'s arguments:
:mod:`etswarm.agents.cli`) and what it answers with (its exit codes, :class:`AgentError`)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

from etswarm.agents.runtime.oshooks import EXIT_ABORTED

__all__ = ["AgentOptions", "AgentError", "EXIT_OK", "EXIT_FAILED", "EXIT_ABORTED",
           "EXIT_KILLED"]

EXIT_OK, EXIT_FAILED = 0, 1
#: an injected kill ended the agent (a real process dies of SIGKILL instead: code -9)
EXIT_KILLED = 137


class AgentError(RuntimeError):
    """The agent cannot take part (timeout, wrong scenario); the message says why."""


@dataclass
class AgentOptions:
    """Options of one agent (``etswarm agent``; see :mod:`etswarm.agents.cli`)."""

    agent_id: int
    run_id: str = "default"
    mode: str = "peer"               # "peer" (mesh) or "client" (star around a router runner)
    connect: list[str] = field(default_factory=list)
    listen: list[str] = field(default_factory=lambda: ["tcp/127.0.0.1:0"])
    multicast: bool = False
    multicast_interface: str | None = None
    lowlatency: bool = False
    parent_pid: int | None = None
    trace_out: Path | None = None
    ready_timeout: float = 30.0
    start_timeout: float = 120.0
    linger_timeout: float = 30.0
    telemetry_period: float = 0.25
    rt_priority: int | None = None   # SCHED_FIFO priority (needs root or CAP_SYS_NICE)
    rejoin: bool = False             # a restarted agent: resume from trace_out's checkpoint
    checkpoint_period: float = 2.0   # seconds between checkpoints to trace_out (0: none)
    on_kill: Callable[[], None] | None = None   # how an injected kill ends the process
    #: the run's control secret; ``None``: read ``control_key_file``, or ask the runner (trust
    #: on first use, see :mod:`etswarm.agents.runtime.control`)
    control_key: bytes | None = None
    control_key_file: Path | None = None   # ``--control-key-file``
    credentials: Path | None = None  # a secured run: this agent's file (docs/security.md)
    #: a packed host (``--ids``): every agent it runs, in one process (``agent_id``: the first)
    ids: tuple[int, ...] = ()
    trace_dir: Path | None = None    # ``--trace-dir``: agent i's trace is DIR/agent-<i>.npz

    def hosted(self) -> tuple[int, ...]:
        """The ids this process runs."""
        return self.ids or (self.agent_id,)

    def for_agent(self, i: int) -> AgentOptions:
        """The options of agent ``i`` of a packed host (its own trace file; an injected kill
        ends only that agent, not the process)."""
        trace = self.trace_dir / f"agent-{i}.npz" if self.trace_dir is not None \
            else self.trace_out
        return replace(self, agent_id=i, ids=(), trace_out=trace,
                       on_kill=self.on_kill if not self.ids else None)
