"""``etswarm watch``: a passive watcher sees every event broadcast and leaves the run undisturbed.

In process (virtual time, so two runs are exactly comparable): the report of a run with a
watcher attached equals the report of the same run without one. Over Zenoh: a watcher process
joins a run of separate processes and hears every broadcast the followers sent.
"""

from __future__ import annotations

import asyncio
import io
import json
import re
import subprocess
import sys
import time

import pytest
from ptykit import Terminal
from rich.console import Console
from swarmkit import ROOT, example3_problem

from etswarm.agents.runner.inprocess import run_in_process, run_in_process_async
from etswarm.agents.runner.monitor import join_run
from etswarm.agents.runner.runner import RunConfig
from etswarm.agents.runner.swarm import free_tcp_port
from etswarm.agents.runtime.clock import VirtualTimeLoop
from etswarm.agents.transport.memory import MemoryNetwork
from etswarm.protocol.theory.bounds import theorem3_bound
from etswarm.protocol.wire.keys import RUNNER
from etswarm.scenarios.commands.watch import WatchOptions, learn_start, watch_summary
from etswarm.scenarios.commands.watch import _dashboard as watch_dashboard
from etswarm.scenarios.dashboard.live import LiveDashboard
from etswarm.scenarios.dashboard.replay import ReplayClock, load_replay
from etswarm.scenarios.report.build import build_report, write_run_files

STEPS = 1500
CLI = "import sys; from etswarm.scenarios.commands.cli import main; sys.exit(main(sys.argv[1:]))"


def _run(tmp_path, name: str, *, watcher: bool):
    problem = example3_problem(STEPS)
    cfg = RunConfig(run_id="watched", ready_timeout=5.0)
    seen = {}

    async def main():
        net = MemoryNetwork(asyncio.get_running_loop(), delay=lambda k, p: 0.25e-3)
        task = None
        if watcher:
            async def watch():
                monitor, plan, _ = await join_run(net.session("watcher"), "watched", poll=0.01)
                seen["plan_digest"] = plan.digest
                seen["monitor"] = monitor
            task = asyncio.ensure_future(watch())
        run = await run_in_process_async(problem, cfg, out=tmp_path / name, network=net)
        if task is not None:
            await task
        return run

    with asyncio.Runner(loop_factory=VirtualTimeLoop) as r:
        run = r.run(main())
    return problem, run, seen


def _comparable(report: dict) -> dict:
    return {k: v for k, v in report.items() if k != "run"}


def test_a_watcher_changes_nothing_and_hears_everything(tmp_path):
    problem, alone, _ = _run(tmp_path, "alone", watcher=False)
    _, watched, seen = _run(tmp_path, "watched", watcher=True)
    a = build_report(alone)[0].to_json()
    b = build_report(watched)[0].to_json()
    assert a["matches_reference"] is True
    assert _comparable(a) == _comparable(b)
    assert seen["plan_digest"] == problem.digest
    summary = watch_summary(seen["monitor"], problem.N)
    for i in range(1, problem.N + 1):
        assert summary["events_heard"][str(i)] == watched.traces[i]["tx_step"].tolist()
    assert summary["done"] == {str(i): True for i in range(problem.N + 1)}


@pytest.mark.swarm
def test_a_watcher_process_over_zenoh(tmp_path):
    port = free_tcp_port()
    run_id = f"watch-{port}"
    runner = subprocess.Popen(
        [sys.executable, "-c", CLI, "run", "paper-example-3", "--steps", "1200", "--time-scale",
         "4", "--json", "--run-id", run_id, "--listen", f"tcp/127.0.0.1:{port}", "--lead", "8",
         "--out", str(tmp_path / "run")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    watcher = None
    try:
        deadline = time.monotonic() + 30
        while not (tmp_path / "run" / "plan.npz").exists():   # the runner is up
            assert runner.poll() is None and time.monotonic() < deadline, runner.stderr.read()
            time.sleep(0.05)
        # the watcher must join before t0 to hear the t0 broadcasts: the run waits --lead 8 s
        # after its agents are ready (a watcher's start took over 2 s on a loaded machine)
        watcher = subprocess.Popen(
            [sys.executable, "-c", CLI, "watch", "--run-id", run_id, "--connect",
             f"tcp/127.0.0.1:{port}", "--json", "--timeout", "20"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
        out, err = runner.communicate(timeout=90)
        assert runner.returncode == 0, err[-3000:]
        report = json.loads(out)
        w_out, w_err = watcher.communicate(timeout=60)
        assert watcher.returncode == 0, w_err[-3000:]
        seen = json.loads(w_out)
    finally:
        for p in (runner, watcher):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait(timeout=10)
    # (a late message on a loaded machine makes a legitimate difference; what this test is
    # about is below: the watcher heard every broadcast)
    assert report["matches_reference"] or report["deadline_misses"] > 0, \
        report["first_difference"]
    import numpy as np

    for i in range(1, 5):
        with np.load(tmp_path / "run" / "agents" / f"agent-{i}.npz") as z:
            assert seen["events_heard"][str(i)] == z["tx_step"].tolist(), i
    assert seen["broadcasts_heard"] == report["total_events"] + 4


# -- replays from the command line (issue 14: every replay failed on a --run-id check) ---------

@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A finished run directory, as 'etswarm run' leaves it (in process, in virtual time: the
    traces, telemetry.csv, report.json)."""
    problem = example3_problem(STEPS)
    out = tmp_path_factory.mktemp("replay") / "run"
    run = run_in_process(problem, RunConfig(run_id="recorded", ready_timeout=5.0), out=out,
                         delay=lambda k, p: 0.25e-3)
    report, bound = build_report(run)
    write_run_files(run, report, bound)
    return run


def _cli(*args: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-c", CLI, *args], capture_output=True, text=True,
                          cwd=ROOT, timeout=timeout)


def test_replay_json_and_no_dashboard_print_what_the_run_sent(recorded):
    got = _cli("watch", str(recorded.run_dir), "--json")
    assert got.returncode == 0, got.stderr
    seen = json.loads(got.stdout)
    assert seen["source"] == "replay" and seen["run_id"] == "recorded"
    for i in range(1, 5):
        assert seen["events_heard"][str(i)] == recorded.traces[i]["tx_step"].tolist()
    assert seen["done"] == {str(i): True for i in range(5)}
    assert seen["steps"] == {str(i): STEPS for i in range(5)}
    plain = _cli("watch", str(recorded.run_dir), "--no-dashboard")
    assert plain.returncode == 0, plain.stderr
    assert plain.stdout.startswith(f"replayed run recorded: {seen['broadcasts_heard']} event ")
    piped = _cli("watch", str(recorded.run_dir))            # stdout is a pipe: no dashboard
    assert piped.returncode == 0 and piped.stdout == plain.stdout, piped.stderr


def test_live_watch_still_checks_its_run_id():
    got = _cli("watch", "--run-id", "no spaces", "--connect", "tcp/127.0.0.1:7447")
    assert got.returncode == 2 and "--run-id" in got.stderr


def test_replay_in_a_terminal_plays_to_the_end_and_quits(recorded):
    argv = [sys.executable, "-c", CLI, "watch", str(recorded.run_dir), "--speed", "4"]
    with Terminal(argv, cols=100, rows=30, cwd=ROOT) as term:
        assert term.read_until("the end of the run", 60), term.text[-3000:]
        assert f"step {STEPS} / {STEPS}" in term.text and "done" in term.text
        assert "verdict:" in term.text
        term.send("s")
        assert term.read_until("saved ", 10), term.text[-2000:]
        term.send("q")
        assert term.wait(20) == 0, term.text[-2000:]
    saved = sorted(recorded.run_dir.glob("dashboard-*.txt"))
    assert saved and f"step {STEPS} / {STEPS}" in saved[-1].read_text()


def test_replay_clock_reaches_the_last_record(recorded):
    """Unix nanoseconds (~1.8e18) lose up to 128 ns in a float: a float clock stopped short of
    the run's last telemetry, and the replay ended 'running' at a step before the end."""
    rep = load_replay(recorded.run_dir)
    clock = ReplayClock(rep, speed=3.0)
    assert not clock.at_end
    for _ in range(100):
        clock.advance(0.05)
    assert clock.at_end and clock.t_ns == rep.t_last
    end = rep.snapshot_at(clock.t_ns)
    assert end.phase == "done" and end.step == STEPS
    assert clock.seek(-2.0) == rep.t_first and not clock.at_end
    assert clock.advance(10.0, paused=True) == rep.t_first


# -- the end of a watched run (issue 14) -------------------------------------------------------

def _watch_dashboard(tmp_path, *, until_done: bool, quit_after: float | None = None,
                     report: bool = False):
    """An in-process run (virtual time) watched by the dashboard of ``etswarm watch``
    (``until_done``: the one 'etswarm run' shows, with its run directory); ``quit_after``: press
    q that many seconds after the start. Returns the dashboard, what it printed, the run."""
    problem = example3_problem(STEPS)
    out = tmp_path / "run"
    console_file = io.StringIO()
    opts = WatchOptions(None, "watched", ["mem"], [], "peer", 1.0, 10.0, True, False, False,
                        until_done=until_done, save_dir=out if until_done else None)
    box = {}

    async def main():
        loop = asyncio.get_running_loop()
        net = MemoryNetwork(loop, delay=lambda k, p: 0.25e-3)
        dash = LiveDashboard(problem, console=Console(file=console_file, width=100, height=30),
                             keys=False, clock=lambda: round(loop.time() * 1e9),
                             source="live" if until_done else "watch",
                             bound=theorem3_bound(problem))   # (no thread in virtual time)
        box["dash"] = dash

        async def watch():
            session = net.session("watcher")
            monitor, _, _ = await join_run(session, "watched", poll=0.01)
            ended = monitor.presence.gone("alive", RUNNER)
            asyncio.ensure_future(learn_start(session, monitor, ended, poll=0.05))
            if quit_after is not None:
                async def press_q():
                    while monitor.start is None:
                        await asyncio.sleep(0.01)
                    await asyncio.sleep(quit_after)
                    dash.quit.set()
                asyncio.ensure_future(press_q())
            await watch_dashboard(opts, problem, monitor, ended, dash=dash)
            box["left_at"] = loop.time()

        task = asyncio.ensure_future(watch())
        run = await run_in_process_async(problem, RunConfig(run_id="watched", ready_timeout=5.0),
                                         out=out, network=net)
        box["run_ended_at"] = loop.time()
        if report:
            rep, bound = build_report(run)
            write_run_files(run, rep, bound)
        await task
        return run

    with asyncio.Runner(loop_factory=VirtualTimeLoop) as r:
        run = r.run(main())
    return box, console_file.getvalue(), run


def test_a_watch_stops_its_clock_and_exits_at_the_end_of_the_run(tmp_path):
    box, printed, run = _watch_dashboard(tmp_path, until_done=False)
    frame = box["dash"].frame
    assert frame.phase == "done" and frame.step == STEPS
    assert box["left_at"] - box["run_ended_at"] < 5.0          # it exits: no wait for q
    assert frame.elapsed_s < STEPS * run.problem.h + 2.0      # stopped at the end
    assert f"step {STEPS} / {STEPS}" in printed              # the final frame stays
    assert "the run has ended (this frame stays on the terminal)" in printed


def test_the_run_dashboard_shows_the_verdict_then_ends(tmp_path):
    box, _, run = _watch_dashboard(tmp_path, until_done=True, report=True)
    frame = box["dash"].frame
    report = json.loads((run.run_dir / "report.json").read_text())
    assert frame.verdict is not None
    assert frame.verdict == report.get("verdict", "exact")     # (before the report had one)
    assert box["left_at"] - box["run_ended_at"] < 10.0


def test_q_in_the_run_dashboard_says_the_run_goes_on(tmp_path, capsys):
    box, _, run = _watch_dashboard(tmp_path, until_done=True, quit_after=0.5)
    out = capsys.readouterr().out
    assert re.search(r"dashboard closed; the run goes on, \d+ s left; the report follows", out)
    assert box["left_at"] < box["run_ended_at"]
