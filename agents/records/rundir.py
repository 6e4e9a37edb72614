"""Run records: the run directory of a swarm run, every file written atomically.

::

    RUN/scenario.toml          the scenario, overrides applied
    RUN/plan.npz               the plan the agents load (the Problem's serialisation)
    RUN/agents/agent-<i>.npz   agent i's trace (written by the agent on exit, and by the runner
                               from what it collected)
    RUN/agents/agent-<i>.log   agent i's log (stdout and stderr)
    RUN/telemetry.csv          every telemetry message the runner received, with its time
                               (and the messages the agent had refused so far: rejects)
    RUN/report.json ...        the report and its tables (written by the scenarios layer)

A file is written to a temporary name in the same directory and renamed into place, so a
reader (or a crash) never sees half a file. A run never writes into an existing run directory
unless asked (:meth:`RunDirectory.create` with ``overwrite``, ``etswarm run --overwrite``); then
the old run's files go first, so old and new records never sit side by side. A directory that
holds other files than a run's is never touched.
"""

from __future__ import annotations

import csv
import io
import re
import secrets
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from etswarm.agents.records.atomic import atomic_write
from etswarm.agents.records.validate import TraceSet, read_agent_records
from etswarm.protocol.archive import open_regular, read_regular
from etswarm.protocol.problem import Problem
from etswarm.protocol.wire.control import ControlKeyRecord
from etswarm.protocol.wire.messages import MessageError, TelemetryMessage

__all__ = ["RunDirectory", "RunDirectoryError", "atomic_write", "make_run_id", "RUN_FILES"]

#: the files of a run directory (besides agents/agent-<i>.npz and .log)
#: the run's control secret (written by the runner; ``agents.runtime.control``)
CONTROL_KEY_NAME = "control.key"
RUN_FILES = ("scenario.toml", "plan.npz", "report.json", "report.png", "events.csv", "error.csv",
             "wire.csv", "telemetry.csv", "faults.csv", "control.key",
             # what 'etswarm plot broadcasts|latency RUN_DIR' writes there without --out
             *(f"{fig}.{ext}" for fig in ("broadcasts", "latency")
               for ext in ("png", "svg", "csv")))
#: an agent's trace, journal or log, or a packed host's log (``host-<ids>.log``)
_AGENT_FILE = re.compile(r"(\.)?agent-\d+\.(npz|log)(\.journal|\.\d+\.(tmp|ckpt))?"
                         r"|host-[0-9,-]+\.log")


class RunDirectoryError(ValueError):
    """The run directory cannot be used (it holds another run, or other files)."""

_TELEMETRY_COLUMNS = ("recv_ns", "sender", "step", "events", "late", "done", "last_event",
                      "min_inter", "lat_p50_us", "lat_p99_us")
#: the longest row of ``telemetry.csv`` (n state values) a reader allows, in bytes
_TELEMETRY_ROW_BYTES = 4096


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
    def check_free(self, overwrite: bool = False) -> None:
        """Raise :class:`RunDirectoryError` unless this path is new or empty, or (``overwrite``)
        holds nothing but an earlier run's files."""
        p = self.path
        if not p.exists():
            return
        if not p.is_dir():
            raise RunDirectoryError(f"{p} exists and is not a directory; choose another --out")
        entries = [e for e in p.iterdir() if not e.name.startswith(".") and
                   not (e.is_dir() and not any(e.iterdir()))]   # empty sub-directories: free
        if not entries:
            return
        if not overwrite:
            raise RunDirectoryError(f"{p} already holds a run (or other files); choose another "
                                    "--out, or pass --overwrite to replace that run")
        foreign = [e.name for e in entries if e.name not in RUN_FILES and e.name != "agents"]
        if self.agents.is_dir():
            foreign += [f"agents/{e.name}" for e in self.agents.iterdir()
                        if not _AGENT_FILE.fullmatch(e.name)]
        if foreign:
            shown = ", ".join(foreign[:3]) + (", ..." if len(foreign) > 3 else "")
            raise RunDirectoryError(f"{p} holds files that are not a run's ({shown}); "
                                    "--overwrite only "
                                    "replaces a run directory; choose another --out")

    def clear(self) -> None:
        """Remove an earlier run's files (after :meth:`check_free` with ``overwrite``)."""
        for name in RUN_FILES:
            (self.path / name).unlink(missing_ok=True)
        if self.agents.is_dir():
            for e in self.agents.iterdir():
                if _AGENT_FILE.fullmatch(e.name):
                    e.unlink(missing_ok=True)

    def create(self, problem: Problem, scenario_toml: str | None, *,
               overwrite: bool = False) -> None:
        """Make the directory and write the plan (and the scenario text, when there is one);
        an existing run directory only with ``overwrite`` (its old files removed first)."""
        self.check_free(overwrite)
        if overwrite:
            self.clear()
        self.agents.mkdir(parents=True, exist_ok=True)
        if scenario_toml is not None:
            atomic_write(self.scenario, scenario_toml)
        atomic_write(self.plan, problem.to_npz_bytes())

    def write(self, name: str, data: bytes | str) -> Path:
        """Write ``RUN/<name>`` atomically."""
        return atomic_write(self.path / name, data)

    def write_trace(self, agent: int, data: bytes) -> Path:
        return atomic_write(self.trace(agent), data)

    def write_telemetry(self, rows: list[tuple[int, TelemetryMessage]]) -> Path:
        """``telemetry.csv``: one row per message, its receive time first (for a replay)."""
        n = max((len(m.state) for _, m in rows), default=0)
        out = io.StringIO()
        w = csv.writer(out)
        w.writerow([*_TELEMETRY_COLUMNS, "rejects", *(f"x{q}" for q in range(n))])
        for recv_ns, m in rows:
            w.writerow([recv_ns, m.sender, m.step, m.events, m.late, int(m.done), m.last_event,
                        m.min_inter, repr(m.lat_p50_us), repr(m.lat_p99_us), m.rejects,
                        *(repr(x) for x in m.state)])
        return atomic_write(self.path / "telemetry.csv", out.getvalue())

    # -- reading ------------------------------------------------------------------------------
    def load_telemetry(self, max_rows: int | None = None) -> list[tuple[int, TelemetryMessage]]:
        """The rows of ``telemetry.csv`` (empty if there is none), at most ``max_rows`` (the
        file is refused beyond them, before it is read whole). Raises ``ValueError`` naming
        the row and the column for a damaged file, ``OSError`` for one that cannot be read."""
        p = self.path / "telemetry.csv"
        if not (p.exists() or p.is_symlink()):
            return []
        rows = max_rows if max_rows is not None else 1 << 22
        out: list[tuple[int, TelemetryMessage]] = []
        with io.TextIOWrapper(open_regular(p, 64 + rows * _TELEMETRY_ROW_BYTES), newline="",
                              errors="replace") as f:
            last = [""]

            def lines() -> Iterator[str]:
                for text in f:
                    last[0] = text
                    yield text
            r = csv.reader(lines())
            try:
                header = next(r, None)
                if header is None or tuple(header[:len(_TELEMETRY_COLUMNS)]) != \
                        _TELEMETRY_COLUMNS:
                    raise ValueError("not an etswarm telemetry file (its header)")
                # a 'rejects' column after the fixed ones (older files have none)
                has_rej = len(header) > len(_TELEMETRY_COLUMNS) and \
                    header[len(_TELEMETRY_COLUMNS)] == "rejects"
                x0 = len(_TELEMETRY_COLUMNS) + has_rej
                for line, row in enumerate(r, start=2):
                    if len(out) >= rows:
                        raise ValueError(f"more than the {rows} rows the run can have")
                    if len(row) != len(header):
                        raise ValueError(f"row {line}: {len(row)} columns, but the header has "
                                         f"{len(header)} (a truncated or edited file?)")
                    out.append(_telemetry_row(row, has_rej, x0, line))
                if not last[0].endswith(("\n", "\r")):      # every row the runner writes ends
                    raise ValueError(f"row {len(out) + 1}: cut short (no line end): a "
                                     "truncated file")
            except csv.Error as exc:
                raise ValueError(f"not a CSV file ({exc})") from None
        return out

    def load_problem(self) -> Problem:
        return Problem.load(self.plan)

    def control_run_id(self) -> str | None:
        """The run id ``control.key`` names (``None``: no readable key file)."""
        try:
            line = read_regular(self.path / CONTROL_KEY_NAME, 4096).decode()
            return ControlKeyRecord.decode(line).run_id
        except (OSError, ValueError, UnicodeDecodeError):
            return None

    def read_traces(self, problem: Problem | None = None) -> TraceSet:
        """Every agent's record under ``agents/``, checked against the plan and the run
        (:func:`~etswarm.agents.records.validate.read_agent_records`): the valid ones, and one
        named line for each one refused."""
        problem = problem if problem is not None else self.load_problem()
        return read_agent_records(self.agents, problem, run_id=self.control_run_id())

    def load_traces(self, problem: Problem | None = None) -> dict[int, dict[str, Any]]:
        """Every valid agent trace, by agent id (:meth:`read_traces` says why the others are
        not)."""
        return self.read_traces(problem).traces


def _telemetry_row(row: list[str], has_rej: bool, x0: int, line: int
                   ) -> tuple[int, TelemetryMessage]:
    try:
        ints = [int(x) for x in row[:8]]
        msg = TelemetryMessage(ints[1], ints[2], ints[3], ints[4], bool(ints[5]), ints[6],
                               ints[7], float(row[8]), float(row[9]),
                               tuple(float(x) for x in row[x0:]),
                               int(row[10]) if has_rej else 0)
        return ints[0], msg
    except (ValueError, IndexError, TypeError, MessageError) as exc:
        raise ValueError(f"row {line}: not a telemetry row ({exc})") from None
