"""``etswarm run SCENARIO [--time-scale X] [--steps K] [--json] [--no-dashboard] [--out DIR]``.

Runs the scenario as a real swarm — the leader and N followers as separate processes over
Zenoh — checks it against the exact simulator, writes the run directory and prints the report
(``--json``: one JSON object). A full-screen live dashboard shows while it runs when stdout is
a terminal (not with ``--json`` or ``--no-dashboard``; see :mod:`.dashboard`). LAN options:
``--listen`` (rendezvous endpoint), ``--agent-listen`` (where local agents listen), ``--remote``
(agent ids you start yourself with ``etswarm agent``, e.g. on other hosts); see
``docs/swarm.md``. ``--secure [mtls|usrpwd]`` (default mtls) generates credentials into
``RUN/secure/`` and lets only the run's agents in, each sending only on its own keys; see
``docs/security.md``.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import math
import os
import subprocess
import sys
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from etswarm.agents.records.rundir import RunDirectory, RunDirectoryError, make_run_id
from etswarm.agents.runner.claim import RunIdTakenError
from etswarm.agents.runner.monitor import SwarmMonitor
from etswarm.agents.runner.runner import RunConfig, SwarmError, SwarmRun
from etswarm.agents.runner.swarm import (
    RendezvousError,
    RunInterruptedError,
    listen_problem,
    packing,
    run_swarm,
)
from etswarm.agents.transport.credentials import AUTH_KINDS, DEFAULT_AUTH, SECURE_DIR
from etswarm.protocol import budget
from etswarm.protocol.errors import SpecError
from etswarm.protocol.problem import Problem
from etswarm.protocol.theory.bound_io import bound_to_dict
from etswarm.protocol.theory.bounds import InterEventBound, theorem3_bound
from etswarm.protocol.wire.idranges import check_agent_ids, format_ids
from etswarm.scenarios.commands import argtypes as at
from etswarm.scenarios.commands.fault_options import add_fault_arguments, fault_overrides
from etswarm.scenarios.commands.interrupt import (
    EXIT_INTERRUPTED,
    check_interrupted,
    deferred_signals,
    in_child,
    interrupted_line,
    signal_name,
    signal_number,
)
from etswarm.scenarios.library import open_problem
from etswarm.scenarios.report.build import build_report, write_run_files
from etswarm.scenarios.report.model import SwarmReport
from etswarm.scenarios.report.render import render_report
from etswarm.scenarios.results.console import stdout_console
from etswarm.scenarios.results.costs import bound_costs, run_costs
from etswarm.scenarios.results.jsonout import dumps
from etswarm.scenarios.results.limits import machine_limits
from etswarm.scenarios.results.simulation import NO_BOUND
from etswarm.scenarios.results.verdict import refuse_or_force

__all__ = ["add_parser", "run", "parse_ids", "RunOptions", "EXIT_CODES"]

#: the exit codes of ``etswarm run`` (also in ``--help`` and docs/swarm.md)
EXIT_CODES = {
    0: "the run ended and matches the exact simulator (or had deadline misses, after which a "
       "difference is expected)",
    1: "the run failed (an agent died that the scenario did not kill, timed out, ran another "
       "scenario or left no usable record), it differs from the simulator without a deadline "
       "miss, or a file could not be written (the report is still printed); the report covers "
       "the survivors to the end",
    2: "bad input: the scenario or an option (one line names the file, the field and the fix), "
       "an output place that cannot be written or listened on, a run id another runner on the "
       "network already runs",
    130: "interrupted (SIGINT or SIGTERM alike, at any moment): the agents were stopped, and "
         "the report of the steps they made is written, marked partial unless every agent had "
         "made every step; one line says what there is",
}


def parse_ids(text: str) -> tuple[int, ...]:
    """``"3,4"`` or ``"2-5"`` -> agent ids (:data:`.argtypes.agent_ids`)."""
    try:
        return at.agent_ids(text)
    except argparse.ArgumentTypeError as exc:
        raise SpecError(str(exc), field="--remote") from None


@dataclass(frozen=True)
class RunOptions:
    scenario: str
    steps: int | None
    json: bool
    dashboard: bool
    ascii: bool
    config: RunConfig
    keepalive: int | None = None
    faults: dict[str, Any] | None = None
    h: float | None = None
    mu: float | None = None
    force: bool = False
    bound: bool = True
    beta_steps: int | None = None

    @classmethod
    def from_args(cls, a: argparse.Namespace) -> RunOptions:
        if a.secure == "usrpwd" and a.topology == "mesh":
            raise SpecError("--secure usrpwd runs as a star (in a mesh every agent would hold "
                            "every password): drop --topology mesh, or use --secure mtls",
                            field="--topology")
        if a.rendezvous and (a.secure or a.topology == "star"):
            raise SpecError("a shared rendezvous needs a plain mesh run (a star's agents meet "
                            "at the runner; a shared node holds no run's credentials): drop "
                            "--rendezvous, or --secure and --topology star", field="--rendezvous")
        cfg = RunConfig(time_scale=a.time_scale, window=a.window, out=a.out, run_id=a.run_id,
                        listen=a.listen, agent_listen=a.agent_listen, remote=tuple(a.remote),
                        ready_timeout=a.ready_timeout, lead=a.lead, lowlatency=a.lowlatency,
                        multicast=a.multicast, rt_priority=a.rt_priority,
                        topology=a.topology, overwrite=a.overwrite, secure=a.secure,
                        rendezvous=a.rendezvous, agents_per_process=a.agents_per_process)
        keepalive, faults = fault_overrides(a)
        return cls(a.scenario, a.steps, a.json,
                   not a.json and not a.no_dashboard and sys.stdout.isatty(), a.ascii, cfg,
                   keepalive=keepalive, faults=faults, h=a.h, mu=a.mu, force=a.force,
                   bound=not a.no_bound, beta_steps=a.beta_steps)


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "run", help="run a scenario as a swarm of processes over Zenoh and report",
        description="Spawn the leader and N followers as separate processes, start them at a "
                    "common epoch, collect their traces, compare with the exact simulator and "
                    "report the measures (events, bound check, latency, deadline misses).",
        epilog="exit codes: " + "; ".join(f"{k}: {v}" for k, v in EXIT_CODES.items()),
        allow_abbrev=False)
    p.add_argument("scenario", metavar="SCENARIO", help="scenario TOML or library name")
    p.add_argument("--time-scale", type=at.positive_float, default=1.0, metavar="X",
                   help="wall seconds per model second (1 = real time, 3 = three times slower)")
    at.add_model_options(p)
    at.add_bound_options(p)
    at.add_force_option(p)
    p.add_argument("--json", action="store_true", help="print the report as one JSON object")
    p.add_argument("--no-dashboard", action="store_true",
                   help="no live dashboard (it is off anyway with --json or when stdout is not a "
                        "terminal)")
    p.add_argument("--ascii", action="store_true",
                   help="draw the dashboard with ASCII only (NO_COLOR turns colours off)")
    p.add_argument("--out", type=at.output_dir, default=None, metavar="DIR",
                   help="run directory (default runs/<run-id>-<time>); never an existing run's "
                        "unless --overwrite")
    p.add_argument("--overwrite", action="store_true",
                   help="replace the run in --out (its old files are removed first)")
    p.add_argument("--window", type=at.fraction, default=1.0, metavar="W",
                   help="receive window as a fraction of a step (default 1: until the next "
                        "tick)")
    p.add_argument("--run-id", type=at.run_id, default=None,
                   help="run id (default <name>-<random>)")
    p.add_argument("--listen", type=at.listen_endpoint, default=None, metavar="EP",
                   help="rendezvous endpoint (default tcp/127.0.0.1:<free port>; on a LAN e.g. "
                        "tcp/10.0.0.5:7447)")
    p.add_argument("--rendezvous", type=at.connect_endpoint, default=None, metavar="EP",
                   help="meet at this existing Zenoh endpoint (e.g. a router shared by several "
                        "runs) instead of at the runner's own; mesh topology only")
    p.add_argument("--agent-listen", type=at.listen_endpoint, default="tcp/127.0.0.1:0",
                   metavar="EP",
                   help="where the spawned agents listen (on a LAN: tcp/<this host>:0)")
    p.add_argument("--remote", type=at.agent_ids, default=(), metavar="IDS",
                   help="agent ids not spawned here, e.g. 3-40,41 (start them with 'etswarm "
                        "host --ids' or 'etswarm agent --id')")
    p.add_argument("--agents-per-process", type=at.agents_per_process, default=1,
                   metavar="K|auto",
                   help="packed hosts: K agents in one process (one Zenoh session, one timer "
                        "for all; each agent keeps its own keys and traffic). Default 1; auto: "
                        "about one process per core (docs/swarm.md)")
    p.add_argument("--ready-timeout", type=at.timeout_seconds, default=30.0, metavar="S")
    p.add_argument("--lead", type=at.lead_seconds, default=0.5, metavar="S",
                   help="seconds from the start message to t0")
    p.add_argument("--lowlatency", action="store_true", help="Zenoh low-latency transport")
    p.add_argument("--multicast", action="store_true",
                   help="enable Zenoh multicast scouting (off by default)")
    p.add_argument("--topology", choices=("auto", "mesh", "star"), default="auto",
                   help="mesh: agents are Zenoh peers linked directly; star: the runner is a "
                        "Zenoh router and the agents its clients; auto: mesh up to 24 agents")
    p.add_argument("--rt-priority", type=at.rt_priority, default=None, metavar="P",
                   help="run the agents under SCHED_FIFO priority P, 1..99 (root or "
                        "CAP_SYS_NICE)")
    add_fault_arguments(p)
    p.add_argument("--secure", nargs="?", const=DEFAULT_AUTH, default=None, choices=AUTH_KINDS,
                   metavar="mtls|usrpwd",
                   help="a secured run: credentials in RUN/secure/ (0600), only the run's "
                        "agents join, each sends only on its own keys (Zenoh access control). "
                        "mtls (the default): a per-run CA and one certificate per agent; "
                        "usrpwd: user/password, as a star; see docs/security.md")
    p.set_defaults(func=run)


async def wait_readable(fd: int) -> None:
    """Until ``fd`` (a pipe) has a byte or is closed."""
    loop = asyncio.get_running_loop()
    done = loop.create_future()
    loop.add_reader(fd, lambda: done.done() or done.set_result(None))
    try:
        await done
    finally:
        loop.remove_reader(fd)


def spawn_dashboard(run_id: str, endpoint: str, *, listen: str, ascii: bool = False,
                    stdout: Any = None, bound: InterEventBound | None = None,
                    no_bound: bool = False, ready_fd: int | None = None,
                    credentials: Path | None = None,
                    run_dir: Path | None = None) -> subprocess.Popen[bytes]:
    """``etswarm watch`` of this run as a background child on this terminal (or ``stdout``):
    it joins as a passive watcher, shows the dashboard, and exits when the run ends (after
    showing the verdict of the report in ``run_dir`` a moment, once it is written; its ``s``
    saves frames there). ``bound`` (already computed here) is handed over in a file, so it is
    not computed twice (``no_bound``: there is none, ``--no-bound``)."""
    argv = [sys.executable, "-m", "etswarm", "watch", "--run-id", run_id, "--connect", endpoint,
            "--listen", listen, "--until-done", "--background"]
    if ascii:
        argv.append("--ascii")
    if run_dir is not None:
        argv += ["--save-dir", str(run_dir)]
    if credentials is not None:   # the path only: the secrets stay in the file
        argv += ["--credentials", str(credentials)]
    if bound is not None or no_bound:
        with tempfile.NamedTemporaryFile("w", suffix=".json", delete=False) as f:
            json.dump(None if bound is None else bound_to_dict(bound), f)
        argv += ["--bound-file", f.name]
    if ready_fd is not None:
        argv += ["--ready-fd", str(ready_fd)]
    return subprocess.Popen(argv, stdout=stdout, stderr=subprocess.DEVNULL if stdout else None,
                            pass_fds=() if ready_fd is None else (ready_fd,))


#: how long the dashboard has to give the terminal back once the report is written (it shows
#: the verdict for 2 s of it)
DASHBOARD_END_S = 6.0


def _end(children: list[subprocess.Popen[bytes]], timeout: float = 5.0) -> None:
    """Let the dashboard show the end and give the terminal back (or end it after ``timeout``)."""
    while children:
        p = children.pop()
        try:
            p.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            p.terminate()
            p.wait(timeout=5)


def _resolve_run_dir(opts: RunOptions, name: str) -> RunOptions:
    """The run id and directory fixed before the run, for a secured run (the dashboard and the
    remote agents are told where their credentials will be) and a run with a dashboard (its
    ``s`` saves frames there, and it shows the verdict of the report written there)."""
    cfg = opts.config
    if not cfg.secure and not opts.dashboard:
        return opts
    run_id = cfg.run_id or make_run_id(name)
    out = cfg.out or RunDirectory.default_path(run_id)
    return replace(opts, config=replace(cfg, run_id=run_id, out=out))
def _now(compute: Callable[[], InterEventBound | None]) -> InterEventBound | None:
    return compute()


def check_run(opts: RunOptions, problem: Problem) -> None:
    """The options that depend on the scenario (``--remote`` ids), the run's length and what it
    costs (:mod:`.costs`), before anything starts."""
    check_agent_ids(opts.config.remote, problem.N, field="--remote")
    field = "--steps" if opts.steps is not None else "run.steps"
    limits = machine_limits()
    budget.run_duration(problem.steps, problem.h, opts.config.time_scale, problem.N + 1, limits,
                        field="--time-scale" if opts.config.time_scale != 1.0 else field,
                        source=opts.scenario)
    local = problem.N + 1 - len(opts.config.remote)
    processes = math.ceil(local / packing(opts.config, local)) if local else 0
    budget.refuse_unless_fits(run_costs(problem, bound=opts.bound,
                                        beta_max_steps=opts.beta_steps, local_agents=processes,
                                        steps_field=field, check=not opts.force),
                              limits, source=opts.scenario)


def check_places(opts: RunOptions) -> None:
    """Where the run will write and listen, before anything starts: the run directory (free,
    writable, names that fit: ``--out``, else ``runs/``) and the endpoints (an address of this
    host, a free port: ``--listen``, ``--agent-listen``)."""
    cfg = opts.config
    if cfg.out is not None:
        try:
            RunDirectory(cfg.out).check_free(cfg.overwrite)
        except RunDirectoryError as exc:
            raise SpecError(str(exc), field="--out") from None
    else:
        try:
            at.check_writable(Path("runs") / "x", "runs/")
        except ValueError as exc:
            raise SpecError(f"{exc} (the default run directory is under runs/; or give --out)",
                            field="--out") from None
    for name, endpoint in (("--listen", cfg.listen), ("--agent-listen", cfg.agent_listen)):
        why = listen_problem(endpoint) if endpoint else None
        if why is not None:
            raise SpecError(f"{why}; give an address of this host and a free port (e.g. "
                            "tcp/127.0.0.1:0)", field=name)


def run(args: argparse.Namespace) -> int:
    """``etswarm run``: the exit code (``EXIT_CODES``); a signal at any moment ends it with one
    line and 130, and with the report of what was done if any step was."""
    try:
        prepared = _prepare(args)
    except KeyboardInterrupt as exc:
        print(f"{interrupted_line(exc)} before the run started: nothing was run or written",
              file=sys.stderr)
        return EXIT_INTERRUPTED
    opts, sc, problem, forced, bound = prepared
    secure_dir = opts.config.out / SECURE_DIR if opts.config.secure and opts.config.out else None
    dashboards: list[subprocess.Popen[bytes]] = []

    async def view(monitor: SwarmMonitor) -> None:
        # the dashboard is a watcher process at the lowest CPU priority, on this terminal;
        # it says (on a pipe) when it has joined, and the agents are launched then
        r, w = os.pipe()
        dashboards.append(spawn_dashboard(
            monitor.run_id, monitor.endpoint, listen=opts.config.agent_listen, ascii=opts.ascii,
            bound=bound, ready_fd=w, no_bound=not opts.bound,
            credentials=secure_dir / "watcher.json" if secure_dir else None,
            run_dir=opts.config.out))
        os.close(w)
        await wait_readable(r)
        os.close(r)
        monitor.viewer_ready.set()

    if opts.config.remote:
        print(f"etswarm: waiting for agents {format_ids(opts.config.remote)} to join "
              "(start them with 'etswarm host --ids' or 'etswarm agent --id')", file=sys.stderr)
        if secure_dir is not None:
            print(f"etswarm: their credentials: {secure_dir}/agent-<id>.json, and host-<ids>.json "
                  "for each range (copy each to its host, mode 0600; 'etswarm agent ... "
                  "--credentials FILE', 'etswarm host ... --credentials FILE')", file=sys.stderr)
    ran = False
    try:
        result = run_swarm(problem, opts.config, scenario_toml=sc.to_toml(),
                           view=view if opts.dashboard else None)
        ran = True
    except RunIdTakenError as exc:
        raise SpecError(str(exc), field="--run-id") from None
    except RendezvousError as exc:
        raise SpecError(str(exc), field="--rendezvous") from None
    except RunInterruptedError as exc:
        where = (f"; {exc.run_dir} holds the plan only" if exc.run_dir is not None
                 and exc.run_dir.is_dir() else "; nothing was written")
        print(f"{interrupted_line(signal_number(exc.signal))} before the start: no step was "
              f"made, nothing to report{where}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except SwarmError as exc:
        print(f"etswarm: error: {exc}", file=sys.stderr)
        return 1
    finally:
        if not ran:                 # else the dashboard shows the verdict first (_finish)
            _end(dashboards)
    return _finish(opts, result, bound, forced, dashboards)


def _prepare(args: argparse.Namespace) -> tuple[RunOptions, Any, Problem, Any,
                                                InterEventBound | None]:
    """Everything before the swarm: the options, the scenario, its checks, the places, the
    bound (interruptible: nothing is written yet)."""
    check_interrupted()             # a signal while the modules were imported
    opts = RunOptions.from_args(args)
    sc, problem = open_problem(opts.scenario, h=opts.h, mu=opts.mu, steps=opts.steps,
                               keepalive=opts.keepalive, faults=opts.faults)
    check_interrupted()
    check_run(opts, problem)
    forced = refuse_or_force(problem, force=opts.force, action="run", source=opts.scenario,
                             overridden={"observer.h": opts.h is not None,
                                         "observer.mu": opts.mu is not None})
    check_places(opts)
    opts = _resolve_run_dir(opts, problem.name)
    # Theorem 3's bound before the agents start: the dashboard shows it, the report checks it,
    # and its beta scan never competes with the swarm for the CPU
    # (in a child when it takes a while: Ctrl-C then acts at once, also inside LAPACK)
    bound = None
    if opts.bound:
        heavy = sum(c.seconds for c in bound_costs(problem, opts.beta_steps)) > 0.5
        bound = (in_child if heavy else _now)(
            lambda: theorem3_bound(problem, beta_max_steps=opts.beta_steps))
    check_interrupted()
    return opts, sc, problem, forced, bound


def _finish(opts: RunOptions, result: SwarmRun, bound: InterEventBound | None,
            forced: Any, dashboards: list[subprocess.Popen[bytes]]) -> int:
    """The report of a run that made steps: built, written, printed, with one line for what
    went wrong; a signal meanwhile is held back (the figure is then skipped) and a second one
    cuts it short — what is on disk stays, ``etswarm report RUN`` rebuilds the rest."""
    rebuild = f"'etswarm report {result.run_dir}' rebuilds it from the traces"
    with deferred_signals() as held:
        try:
            report, bound = build_report(result, bound=bound, secure=opts.config.secure or "off",
                                         forced=forced,
                                         bound_note=None if opts.bound else NO_BOUND)
            failures = result.write_errors + write_run_files(result, report, bound,
                                                            figure=not held.received)
            _end(dashboards, timeout=DASHBOARD_END_S)  # it shows the verdict, then ends
        except KeyboardInterrupt as exc:
            print(f"{interrupted_line(exc)} again while the report was made: it is not (all) "
                  f"written; the traces are; {rebuild}", file=sys.stderr)
            return EXIT_INTERRUPTED
        finally:
            _end(dashboards)            # whatever happened: the terminal is given back
        with contextlib.suppress(KeyboardInterrupt):     # a second signal: the rest is said
            _show(opts, result, report)
    if failures:
        more = f" (and {len(failures) - 1} more)" if len(failures) > 1 else ""
        print(f"etswarm: error: {failures[0]}{more}; the report is shown above, what could be "
              f"written is kept; {rebuild} once there is room", file=sys.stderr)
    if result.interrupted is None and held.signum is not None:
        result.interrupted = signal_name(held.signum)
        result.interrupted_phase = "writing"
    if result.interrupted is not None:
        print(_interrupted_summary(result, report, held.received), file=sys.stderr)
        return EXIT_INTERRUPTED
    if failures:
        return 1
    if result.partial is not None:
        print(f"etswarm: {result.partial}: the report covers the "
              f"{report.comparison.compared_steps} steps every agent made (partial)",
              file=sys.stderr)
        return 1                # overran
    if any(not x.planned for x in report.records.incidents) or report.records.left_out:
        return 1                # an agent died that the scenario did not kill, or no record
    return 0 if report.comparison.matches_reference or report.late else 1


def _show(opts: RunOptions, result: SwarmRun, report: SwarmReport) -> None:
    if opts.json:
        print(dumps(report.to_json()))
    else:
        stdout_console().print(render_report(report))
        print(f"run directory: {result.run_dir}")


def _interrupted_summary(result: SwarmRun, report: SwarmReport, figure_skipped: bool) -> str:
    """The one line of a run interrupted after its start."""
    name = result.interrupted or "a signal"
    during = {"running": "during the steps", "collecting": "while the traces were collected",
              "stopping": "while the agents were stopped",
              "writing": "while the report was written"}.get(result.interrupted_phase or "",
                                                             "at the end")
    head = f"etswarm: interrupted by {name} {during}"
    if result.partial is None:
        what = (f"every agent had made its {result.steps} steps: the report is whole")
    else:
        what = (f"the report covers the {report.comparison.compared_steps} steps every agent "
                "made (partial)")
    return f"{head}; {what}" + ("; report.png skipped" if figure_skipped else "")
