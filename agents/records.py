"""Run records: the run directory of a swarm run, every file written atomically.

::

    RUN/scenario.toml          the scenario, overrides applied
    RUN/plan.npz               the plan the agents load (the Problem's serialisation)
    RUN/agents/agent-<i>.npz   agent i's trace (written by the agent on exit, and by the runner
                               from what it collected)
    RUN/agents/agent-<i>.log   agent i's log (stdout and stderr)
    RUN/report.json ...        the report and its tables (written by the scenarios layer)

A file is written to a temporary name in the same directory and renamed into place, so a
reader (or a crash) never sees half a file.
"""

from __future__ import annotations

import os
import re
import secrets
import time
from pathlib import Path
from typing import Any

from etswarm.protocol.problem import Problem

from .trace import load_trace

__all__ = ["RunDirectory", "atomic_write", "make_run_id"]


def atomic_write(path: str | Path, data: bytes | str) -> Path:
    """Write ``data`` to ``path`` through a temporary file and a rename (atomic on POSIX)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    raw = data.encode() if isinstance(data, str) else data
    with open(tmp, "wb") as f:
        f.write(raw)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    return path


def make_run_id(name: str) -> str:
    """``<name>-<8 hex>``, restricted to the characters a key expression chunk allows."""
    base = re.sub(r"[^A-Za-z0-9_-]+", "-", name).strip("-")[:40] or "run"
    return f"{base}-{secrets.token_hex(4)}"


class RunDirectory:
    """The files of one run under ``path`` (see the module docstring)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)

    @classmethod
    def default_path(cls, run_id: str, root: str | Path = "runs") -> Path:
        return Path(root) / f"{run_id}-{time.strftime('%Y%m%d-%H%M%S')}"

    # -- names --------------------------------------------------------------------------------
    @property
    def scenario(self) -> Path:
        return self.path / "scenario.toml"

    @property
    def plan(self) -> Path:
        return self.path / "plan.npz"

    @property
    def agents(self) -> Path:
        return self.path / "agents"

    def trace(self, agent: int) -> Path:
        return self.agents / f"agent-{agent}.npz"

    def log(self, agent: int) -> Path:
        return self.agents / f"agent-{agent}.log"

    # -- writing ------------------------------------------------------------------------------
    def create(self, problem: Problem, scenario_toml: str | None) -> None:
        """Make the directory and write the plan (and the scenario text, when there is one)."""
        self.agents.mkdir(parents=True, exist_ok=True)
        if scenario_toml is not None:
            atomic_write(self.scenario, scenario_toml)
        atomic_write(self.plan, problem.to_npz_bytes())

    def write(self, name: str, data: bytes | str) -> Path:
        """Write ``RUN/<name>`` atomically."""
        return atomic_write(self.path / name, data)

    def write_trace(self, agent: int, data: bytes) -> Path:
        return atomic_write(self.trace(agent), data)

    # -- reading ------------------------------------------------------------------------------
    def load_problem(self) -> Problem:
        return Problem.load(self.plan)

    def load_traces(self) -> dict[int, dict[str, Any]]:
        """Every agent trace found, by agent id (unreadable ones are skipped)."""
        out: dict[int, dict[str, Any]] = {}
        for p in sorted(self.agents.glob("agent-*.npz")):
            m = re.fullmatch(r"agent-(\d+)\.npz", p.name)
            if m is None:
                continue
            try:
                out[int(m.group(1))] = load_trace(p)
            except (OSError, ValueError, KeyError):
                continue
        return out
