"""``etswarm run SCENARIO [--time-scale X] [--steps K] [--json] [--no-dashboard] [--out DIR]``.

Runs the scenario as a real swarm — the leader and N followers as separate processes over
Zenoh — checks it against the exact simulator, writes the run directory and prints the report
(``--json``: one JSON object). A live progress bar shows while it runs when stdout is a
terminal (not with ``--json`` or ``--no-dashboard``). LAN options: ``--listen`` (rendezvous
endpoint), ``--agent-listen`` (where local agents listen), ``--remote`` (agent ids you start
yourself with ``etswarm agent``, e.g. on other hosts); see ``docs/swarm.md``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from etswarm.protocol.errors import SpecError

from .argtypes import positive_float

__all__ = ["add_parser", "run", "parse_ids"]


def parse_ids(text: str) -> tuple[int, ...]:
    """``"3,4"`` or ``"2-5"`` -> agent ids."""
    out: list[int] = []
    for part in filter(None, (p.strip() for p in text.split(","))):
        a, _, b = part.partition("-")
        try:
            lo, hi = int(a), int(b or a)
        except ValueError:
            raise SpecError(f"expected agent ids like '3,4' or '2-5', got {text!r}",
                            field="--remote") from None
        out.extend(range(lo, hi + 1))
    return tuple(sorted(set(out)))


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "run", help="run a scenario as a swarm of processes over Zenoh and report",
        description="Spawn the leader and N followers as separate processes, start them at a "
                    "common epoch, collect their traces, compare with the exact simulator and "
                    "report the measures (events, bound check, latency, deadline misses).")
    p.add_argument("scenario", metavar="SCENARIO", help="scenario TOML or library name")
    p.add_argument("--time-scale", type=positive_float, default=1.0, metavar="X",
                   help="wall seconds per model second (1 = real time, 3 = three times slower)")
    p.add_argument("--steps", type=int, default=None, metavar="K", help="override run.steps")
    p.add_argument("--json", action="store_true", help="print the report as one JSON object")
    p.add_argument("--no-dashboard", action="store_true", help="no live progress display")
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="run directory (default runs/<run-id>-<time>)")
    p.add_argument("--window", type=float, default=1.0, metavar="W",
                   help="receive window as a fraction of a step (default 1: until the next "
                        "tick)")
    p.add_argument("--run-id", default=None, help="run id (default <name>-<random>)")
    p.add_argument("--listen", default=None, metavar="EP",
                   help="rendezvous endpoint (default tcp/127.0.0.1:<free port>; on a LAN e.g. "
                        "tcp/10.0.0.5:7447)")
    p.add_argument("--agent-listen", default="tcp/127.0.0.1:0", metavar="EP",
                   help="where the spawned agents listen (on a LAN: tcp/<this host>:0)")
    p.add_argument("--remote", type=parse_ids, default=(), metavar="IDS",
                   help="agent ids not spawned here (start them with 'etswarm agent')")
    p.add_argument("--ready-timeout", type=positive_float, default=30.0, metavar="S")
    p.add_argument("--lead", type=float, default=0.5, metavar="S",
                   help="seconds from the start message to t0")
    p.add_argument("--lowlatency", action="store_true", help="Zenoh low-latency transport")
    p.add_argument("--multicast", action="store_true",
                   help="enable Zenoh multicast scouting (off by default)")
    p.add_argument("--topology", choices=("auto", "mesh", "star"), default="auto",
                   help="mesh: agents are Zenoh peers linked directly; star: the runner is a "
                        "Zenoh router and the agents its clients; auto: mesh up to 24 agents")
    p.add_argument("--rt-priority", type=int, default=None, metavar="P",
                   help="run the agents under SCHED_FIFO priority P (root or CAP_SYS_NICE)")
    p.set_defaults(func=run)


def _progress_display(enabled: bool) -> tuple[Any, Any]:
    """``(callback, context manager)`` of a rich progress bar, or no-ops."""
    import contextlib

    if not enabled:
        return None, contextlib.nullcontext()
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    prog = Progress(TextColumn("[bold]{task.fields[phase]:<10}"), BarColumn(),
                    TextColumn("step {task.completed:.0f}/{task.total:.0f}"),
                    TextColumn("t = {task.fields[t]:.3f}"),
                    TextColumn("broadcasts {task.fields[bc]}"),
                    TextColumn("ready {task.fields[ready]}"), TimeElapsedColumn(),
                    transient=True)
    task = prog.add_task("swarm", total=1, phase="starting", t=0.0, bc=0, ready="")

    def cb(s: Any) -> None:
        prog.update(task, total=s.steps, completed=s.step, phase=s.phase, t=s.model_time,
                    bc=s.broadcasts, ready=f"{s.ready}/{s.agents}")

    return cb, prog


def run(args: argparse.Namespace) -> int:
    from .library import open_scenario
    from .report import build_report, render_report, write_run_files
    from .runner import RunConfig, SwarmError, run_swarm

    scenario = open_scenario(args.scenario)
    if args.steps is not None and args.steps < 1:
        raise SpecError(f"must be an integer >= 1, got {args.steps}", field="--steps")
    if not 0 < args.window <= 1:
        raise SpecError(f"must be in (0, 1], got {args.window}", field="--window")
    cfg = RunConfig(time_scale=args.time_scale, steps=args.steps, window=args.window,
                    out=args.out, run_id=args.run_id, listen=args.listen,
                    agent_listen=args.agent_listen, remote=tuple(args.remote),
                    ready_timeout=args.ready_timeout, lead=args.lead,
                    lowlatency=args.lowlatency, multicast=args.multicast,
                    rt_priority=args.rt_priority, topology=args.topology)
    show = not args.json and not args.no_dashboard and sys.stdout.isatty()
    cb, display = _progress_display(show)
    if args.remote:
        print(f"etswarm: waiting for agents {', '.join(map(str, args.remote))} to join "
              "(start them with 'etswarm agent')", file=sys.stderr)
    try:
        with display:
            result = run_swarm(scenario, cfg, progress=cb)
    except SwarmError as exc:
        print(f"etswarm: error: {exc}", file=sys.stderr)
        return 1
    sc = scenario.with_overrides(steps=args.steps) if args.steps else scenario
    report = build_report(result, sc)
    write_run_files(result, report, sc)
    if args.json:
        print(json.dumps(report))
    else:
        from rich.console import Console

        console = Console() if sys.stdout.isatty() else Console(width=110)
        console.print(render_report(report))
        print(f"run directory: {result.run_dir}")
    return 0 if report["matches_reference"] or report["deadline_misses"] else 1
