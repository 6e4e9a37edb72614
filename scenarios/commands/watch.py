"""``etswarm watch``: the live dashboard of a run started elsewhere, or a finished run replayed.

* ``etswarm watch --run-id ID --connect ENDPOINT`` joins the run as a passive Zenoh subscriber
  (its broadcasts, telemetry and liveliness; the plan and the start asked once from the runner)
  — from another terminal or another host, late or early — and leaves the run undisturbed: it
  declares no token and publishes nothing. A secured run (``etswarm run --secure``) needs
  ``--credentials RUN/secure/watcher.json`` (or that directory): a watcher may only read.
* ``etswarm watch RUN_DIR [--speed X]`` replays a run directory through the same dashboard
  (``p`` pause, ``+``/``-`` speed, ``←``/``→`` seek 5 %).

With ``--no-dashboard`` (or when stdout is not a terminal) a live watch waits for the end of the
run and prints what it saw (``--json``: one object: events heard per follower, ...); a replay
prints the same of the recorded run at once.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from etswarm.agents.runner.monitor import SwarmMonitor, join_run
from etswarm.agents.runtime.lifecycle import run_until_signal, wait_first
from etswarm.agents.transport.base import Transport
from etswarm.agents.transport.credentials import Credentials
from etswarm.agents.transport.credentials import load as load_credentials
from etswarm.agents.transport.queries import fetch_start
from etswarm.agents.transport.zenoh_config import LOOPBACK_ANY_PORT, make_config
from etswarm.protocol.errors import SpecError
from etswarm.protocol.problem import Problem
from etswarm.protocol.theory.bound_io import bound_from_dict
from etswarm.protocol.wire.acl import WATCHER_IDENTITY
from etswarm.protocol.wire.keys import RUNNER, valid_run_id
from etswarm.scenarios.commands import argtypes as at
from etswarm.scenarios.dashboard.state import Snapshot
from etswarm.scenarios.report.rebuild import open_plan
from etswarm.scenarios.results.jsonout import dumps

if TYPE_CHECKING:
    from etswarm.scenarios.dashboard.live import LiveDashboard

__all__ = ["add_parser", "run", "WatchOptions", "watch_summary", "replay_summary",
           "check_run_dir", "learn_start"]


@dataclass(frozen=True)
class WatchOptions:
    run_dir: Path | None
    run_id: str | None
    connect: list[str]
    listen: list[str]
    mode: str
    speed: float
    timeout: float
    dashboard: bool
    json: bool
    ascii: bool
    until_done: bool = False
    background: bool = False
    bound_file: Path | None = None
    ready_fd: int | None = None
    credentials: Path | None = None
    save_dir: Path | None = None       # where 's' saves: the run directory when known

    @classmethod
    def from_args(cls, a: argparse.Namespace) -> WatchOptions:
        if a.run_dir is None:
            if not a.run_id or not a.connect:
                raise SpecError("give a run directory to replay, or --run-id ID and --connect "
                                "ENDPOINT to watch a live run", field="watch")
            if not valid_run_id(a.run_id):       # a live watch names the run it joins
                raise SpecError(f"must be 1-64 characters of [A-Za-z0-9_-], got {a.run_id!r}",
                                field="--run-id")
        else:
            check_run_dir(a.run_dir)
            if a.run_id or a.connect:
                raise SpecError("give a run directory to replay, or --run-id and --connect to "
                                "watch a live run, not both", field="--run-id" if a.run_id
                                else "--connect")
        return cls(Path(a.run_dir) if a.run_dir else None, a.run_id, list(a.connect or []),
                   list(a.listen or [LOOPBACK_ANY_PORT]), a.mode, a.speed, a.timeout,
                   not a.json and not a.no_dashboard and sys.stdout.isatty(), a.json, a.ascii,
                   a.until_done, a.background, Path(a.bound_file) if a.bound_file else None,
                   a.ready_fd, a.credentials,
                   Path(a.run_dir) if a.run_dir else Path(a.save_dir) if a.save_dir else None)


def check_run_dir(text: str) -> Path:
    """A run directory of 'etswarm run' (it has the plan the agents ran), or SpecError."""
    p = Path(text)
    if not text or not p.exists():
        raise SpecError("no such run directory; give the directory 'etswarm run' wrote",
                        source=text or "RUN_DIR")
    if not p.is_dir():
        raise SpecError("is not a directory; give the run directory 'etswarm run' wrote",
                        source=text)
    open_plan(p)        # a damaged plan: one line naming it and the cause
    return p


def replay_notes(run_dir: Path) -> list[str]:
    """One line per record a replay of ``run_dir`` cannot use (a follower then shows no
    broadcasts), naming the file and the cause; :class:`SpecError` when none is usable."""
    from etswarm.agents.records.rundir import RunDirectory
    from etswarm.scenarios.report.rebuild import read_telemetry, usable_records

    problem, ts = usable_records(run_dir, "replay")
    notes = [f"{ts.reason(i)}; agent {i} is not replayed"
             for i in range(problem.N + 1) if i not in ts.traces]
    read_telemetry(RunDirectory(run_dir), problem, ts, notes)      # a damaged one: a line
    return [f"{run_dir}/{line}" for line in notes]


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("watch", help="the live dashboard of a running swarm, or a replay",
                       description=__doc__.split("\n\n")[0] if __doc__ else None,
                       allow_abbrev=False)
    p.add_argument("run_dir", nargs="?", metavar="RUN_DIR",
                   help="a finished run's directory to replay (else --run-id and --connect)")
    p.add_argument("--run-id", type=at.run_id, default=None, help="the run to watch live")
    p.add_argument("--connect", action="append", type=at.connect_endpoint, default=None,
                   metavar="EP",
                   help="a Zenoh endpoint of the run (the runner's rendezvous endpoint, e.g. "
                        "tcp/10.0.0.5:7447)")
    p.add_argument("--listen", action="append", type=at.listen_endpoint, default=None,
                   metavar="EP",
                   help=f"where this watcher listens (default {LOOPBACK_ANY_PORT}; from another "
                        "host: an address of this host, e.g. tcp/10.0.0.7:0)")
    p.add_argument("--mode", choices=("peer", "client"), default="peer",
                   help="peer (a mesh run, the default) or client (a star run, via its router)")
    p.add_argument("--speed", type=at.positive_float, default=1.0, metavar="X",
                   help="replay speed (default 1: as fast as it ran)")
    p.add_argument("--timeout", type=at.timeout_seconds, default=30.0, metavar="S",
                   help="seconds to wait for the run's runner to answer")
    p.add_argument("--credentials", type=Path, default=None, metavar="FILE",
                   help="a secured run: the watcher's credentials (RUN/secure/watcher.json "
                        "from 'etswarm run --secure', or the directory holding it)")
    p.add_argument("--no-dashboard", action="store_true", help="no live view: print a summary")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.add_argument("--ascii", action="store_true", help="draw with ASCII only")
    # set by 'etswarm run' when it shows its dashboard through a watcher process
    p.add_argument("--until-done", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--background", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--bound-file", default=None, help=argparse.SUPPRESS)
    p.add_argument("--ready-fd", type=at.file_descriptor, default=None, help=argparse.SUPPRESS)
    # the run directory: 's' saves there, and the report's verdict is read from it at the end
    p.add_argument("--save-dir", default=None, help=argparse.SUPPRESS)
    p.set_defaults(func=run)


def watch_summary(monitor: SwarmMonitor, N: int) -> dict[str, Any]:
    """What a watcher saw: the event broadcasts heard per follower, the steps reached."""
    monitor.poll()
    heard: dict[str, list[int]] = {str(i): [] for i in range(1, N + 1)}
    for e in monitor.events:
        heard.setdefault(str(e.sender), []).append(e.step)
    return {"run_id": monitor.run_id, "events_heard": {k: sorted(v) for k, v in heard.items()},
            "broadcasts_heard": len(monitor.events), "telemetry_messages":
            len(monitor.telemetry_log), "invalid": monitor.invalid,
            "steps": {str(i): t.step for i, t in sorted(monitor.telemetry.items())},
            "done": {str(i): t.done for i, t in sorted(monitor.telemetry.items())}}


def replay_summary(run_dir: Path) -> dict[str, Any]:
    """What a watcher would have printed at the end of the recorded run: the
    :func:`watch_summary` of the replay fed to its last record (``source``: ``"replay"``)."""
    from etswarm.scenarios.dashboard.replay import load_replay

    rep = load_replay(run_dir)
    rep.feed_to(rep.t_last)
    return {**watch_summary(rep.monitor, rep.problem.N), "source": "replay",
            "run_dir": str(run_dir)}


async def _watch_live(opts: WatchOptions) -> dict[str, Any]:
    from etswarm.agents.transport.zenoh_session import ZenohTransport

    cred = _watcher_credentials(opts)
    # a usrpwd run is a star: its watchers are clients of the runner (the router)
    mode = "client" if cred is not None and cred.kind == "usrpwd" else opts.mode
    listen = [] if mode == "client" else opts.listen
    transport = ZenohTransport.open(make_config(listen=listen, connect=opts.connect,
                                                mode=mode, credentials=cred))
    try:
        assert opts.run_id is not None
        monitor, problem, _ = await join_run(transport, opts.run_id, timeout=opts.timeout)
        ended = monitor.presence.gone("alive", RUNNER)
        if opts.ready_fd is not None:          # 'etswarm run' waits for its dashboard
            with contextlib.suppress(OSError):
                os.write(opts.ready_fd, b"1")
                os.close(opts.ready_fd)

        starter = asyncio.ensure_future(learn_start(transport, monitor, ended))
        try:
            if opts.dashboard:
                await _dashboard(opts, problem, monitor, ended)
            else:
                await wait_first(ended)
                await asyncio.sleep(0.2)   # the last telemetry and broadcasts in flight
        finally:
            starter.cancel()
        return watch_summary(monitor, problem.N)
    finally:
        transport.close()


#: how long the dashboard of 'etswarm run' waits for the run's report.json after the run
REPORT_WAIT_S = 120.0
#: how long it then shows the verdict before it gives the terminal back
VERDICT_SHOW_S = 2.0


async def _dashboard(opts: WatchOptions, problem: Problem, monitor: SwarmMonitor,
                     ended: asyncio.Event, dash: LiveDashboard | None = None) -> None:
    """The live dashboard until ``q`` or the end of the run. ``etswarm run``'s (``until_done``)
    then shows the report's verdict a moment, when the report comes, and gives the terminal
    back; after a ``q`` it says how long the run goes on. A watch from elsewhere stops its
    clock at the end and leaves the final frame on the terminal."""
    from etswarm.scenarios.dashboard.live import LiveDashboard

    dash = dash or LiveDashboard(problem, source="live" if opts.until_done else "watch",
                                 ascii=opts.ascii, bound=_read_bound(opts.bound_file),
                                 save_dir=opts.save_dir)
    view = asyncio.ensure_future(dash.run(monitor))
    await wait_first(dash.quit, view, ended)  # type: ignore[arg-type]
    if ended.is_set() and not dash.quit.is_set():
        if opts.until_done and opts.save_dir is not None:
            dash.finish("the run has ended: its report is being written ...")
            report = await _report_of(opts.save_dir, REPORT_WAIT_S)
            if report is not None:
                dash.show_verdict(report)
                dash.finish("the run has ended; the report follows")
                await asyncio.sleep(VERDICT_SHOW_S)
        else:
            dash.finish("the run has ended" if opts.until_done else
                        "the run has ended (this frame stays on the terminal)")
            await asyncio.sleep(0.5)           # the final frame, then give the terminal back
    view.cancel()
    with contextlib.suppress(asyncio.CancelledError):
        await view
    if ended.is_set() and not opts.until_done:
        dash.print_final()
    elif dash.quit.is_set() and opts.until_done and not ended.is_set():
        left = dash.frame.eta_s if dash.frame is not None else None
        print("etswarm: dashboard closed; the run goes on"
              + (f", {left:.0f} s left" if left is not None else "")
              + "; the report follows", flush=True)


async def _report_of(run_dir: Path, timeout: float) -> dict[str, Any] | None:
    """The run's ``report.json`` once it is written (None: not within ``timeout`` s)."""
    path = run_dir / "report.json"
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout
    while loop.time() < deadline:
        with contextlib.suppress(OSError, ValueError):
            report = json.loads(path.read_text())
            if isinstance(report, dict):
                return report
        await asyncio.sleep(0.1)
    return None


async def learn_start(transport: Transport, monitor: SwarmMonitor, ended: asyncio.Event,
                      poll: float = 0.5) -> None:
    """Ask the runner for the run's start until it has one (a watcher may join before it)."""
    while monitor.start is None and not ended.is_set():
        await asyncio.sleep(poll)
        monitor.start = await fetch_start(transport, monitor.run_id)


def _watcher_credentials(opts: WatchOptions) -> Credentials | None:
    if opts.credentials is None:
        return None
    cred = load_credentials(opts.credentials, WATCHER_IDENTITY)
    assert opts.run_id is not None
    cred.check(run_id=opts.run_id, identity=WATCHER_IDENTITY)
    return cred


async def _replay(opts: WatchOptions) -> None:
    from etswarm.scenarios.dashboard.live import LiveDashboard
    from etswarm.scenarios.dashboard.replay import ReplayClock, load_replay

    assert opts.run_dir is not None
    rep = load_replay(opts.run_dir)
    dash = LiveDashboard(rep.problem, source="replay", ascii=opts.ascii, save_dir=opts.run_dir)
    at_end = [False]
    clock = ReplayClock(rep, opts.speed)
    wall = [time.monotonic()]

    def faster(f: float) -> None:
        clock.speed *= f

    dash.handlers.update({"right": lambda: clock.seek(0.05), "left": lambda: clock.seek(-0.05),
                          "+": lambda: faster(2.0), "-": lambda: faster(0.5)})

    def snap() -> Snapshot:
        now = time.monotonic()
        t_ns = clock.advance(now - wall[0], paused=dash.view.paused)
        wall[0] = now
        frame = rep.snapshot_at(t_ns, f"replay x{clock.speed:g}")
        dash.model = rep.model         # a seek back starts a new model
        if clock.at_end != at_end[0]:
            at_end[0] = clock.at_end
            dash.say("the end of the run: q quit, left arrow seek back" if clock.at_end else "",
                     None)
        return frame

    await dash.run(rep.monitor, model=rep.model, snap=snap, bound_sink=rep.set_bound)


def _read_bound(path: Path | None) -> Any:
    """The bound handed over by 'etswarm run' (the file is removed), or "compute"."""
    if path is None:
        return "compute"
    try:
        data = json.loads(path.read_text())
        path.unlink()
        return None if data is None else bound_from_dict(data)   # null: 'run --no-bound'

    except (OSError, ValueError, TypeError):
        return "compute"


def _background() -> None:
    """Yield the CPU to the swarm: the lowest priority there is (a live view must never make an
    agent miss a deadline)."""
    with contextlib.suppress(OSError, AttributeError):
        os.nice(19)
    with contextlib.suppress(OSError, AttributeError):
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))


def run(args: argparse.Namespace) -> int:
    opts = WatchOptions.from_args(args)
    if opts.background:
        _background()
    if opts.credentials is not None and opts.run_dir is None:
        _watcher_credentials(opts)        # bad credentials: one line, before any session
    if opts.run_dir is not None:
        for line in replay_notes(opts.run_dir):
            print(f"etswarm: {line}", file=sys.stderr)
        if opts.dashboard:
            _, sig = run_until_signal(lambda: _replay(opts))
            return 130 if sig is not None else 0
        out = replay_summary(opts.run_dir)
    else:
        try:
            out, sig = run_until_signal(lambda: _watch_live(opts))
        except TimeoutError as exc:
            print(f"etswarm: error: {exc}", file=sys.stderr)
            return 1
        if sig is not None:
            return 130
    if opts.json:
        print(dumps(out))
    elif not opts.dashboard:
        verb = "replayed" if opts.run_dir is not None else "watched"
        print(f"{verb} run {out['run_id']}: {out['broadcasts_heard']} event broadcasts heard, "
              f"{out['telemetry_messages']} telemetry messages")
    return 0
