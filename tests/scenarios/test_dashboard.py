"""The dashboard: the model's numbers against the run's own records, and rendering as a pure
function of a snapshot, into a recording console at 80x24, 120x40 and 200x60."""

from __future__ import annotations

import asyncio
import dataclasses
import io

import numpy as np
import pytest
from rich.console import Console
from swarmkit import example3_problem, reference

from etswarm.agents.runner.inprocess import run_in_process_async
from etswarm.agents.runner.runner import RunConfig
from etswarm.agents.runtime.clock import VirtualTimeLoop
from etswarm.protocol.theory.bounds import theorem3_bound
from etswarm.scenarios.dashboard.live import bound_note
from etswarm.scenarios.dashboard.render import ViewOptions, render, sparkline
from etswarm.scenarios.dashboard.replay import load_replay
from etswarm.scenarios.dashboard.state import Alert, DashboardModel, FollowerRow, Snapshot
from etswarm.scenarios.report.build import build_report, write_run_files

SIZES = [(80, 24), (120, 40), (200, 60)]


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    """Example 3 in process (virtual time) with the dashboard model sampled 4 times a second."""
    problem = example3_problem(3000)
    bound = theorem3_bound(problem)
    frames: list[Snapshot] = []
    out = tmp_path_factory.mktemp("dash") / "run"

    async def main():
        async def view(monitor):
            model = DashboardModel(problem, monitor, bound=bound)
            model.set_bound(bound, bound_note(bound))
            loop = asyncio.get_running_loop()
            while True:
                frames.append(model.snapshot(round(loop.time() * 1e9)))
                await asyncio.sleep(0.25)

        return await run_in_process_async(problem, RunConfig(ready_timeout=5.0), out=out,
                                          view=view, delay=lambda k, p: 3e-4)

    with asyncio.Runner(loop_factory=VirtualTimeLoop) as r:
        run = r.run(main())
    report, b = build_report(run)
    write_run_files(run, report, b)
    return problem, bound, run, frames


def test_model_counts_what_the_run_did(live):
    problem, bound, run, frames = live
    ref = reference(problem, problem.steps)
    last = frames[-1]
    assert last.steps == 3000 and last.agents == 5
    for row, ev in zip(last.rows, ref.event_steps, strict=True):
        # every interval the model saw ended at an event of the run
        seen = [k for k in ev[1:] if k <= max(row.recent)]
        assert row.events == len(seen)
        inter = np.diff(ev[:len(seen) + 1])
        assert row.min_step == inter.min() and row.last_step == inter[-1]
        margin = (inter - bound.s(ev[1:len(seen) + 1].astype(float))).min()
        assert row.margin == pytest.approx(margin, rel=1e-12)
        assert row.violations == 0 and row.misses == 0
        # the error: the follower's reported state against v(t_k) = e^{Shk} v0
        eta = run.traces[row.id]["eta"][row.step]
        v = run.traces[0]["v"][row.step]
        assert row.error == pytest.approx(float(np.linalg.norm(eta - v)), rel=1e-9)
        assert row.threshold == pytest.approx(float(np.exp(-0.25 * row.step * problem.h)))
    assert last.broadcasts == sum(r.events for r in last.rows)
    assert len(last.error_trend) > 5 and last.error_trend[-1] < last.error_trend[0]


def test_replay_ends_where_the_run_ended(live):
    problem, bound, run, frames = live
    rep = load_replay(run.run_dir)
    rep.model.set_bound(bound, bound_note(bound))
    end = rep.snapshot_at(rep.t_last)
    ref = reference(problem, problem.steps)
    assert [r.events for r in end.rows] == [len(e) - 1 for e in ref.event_steps]
    mid = rep.snapshot_at(rep.t_first + rep.duration_ns // 3)
    assert mid.step < end.step and mid.broadcasts <= end.broadcasts
    back = rep.snapshot_at(rep.t_first)                  # a seek back starts over
    assert back.broadcasts == 0


def _text(s: Snapshot, w: int, h: int, view: ViewOptions | None = None) -> str:
    c = Console(width=w, height=h, record=True, color_system=None, file=io.StringIO())
    c.print(render(s, width=w, height=h, view=view))
    return c.export_text()


@pytest.mark.parametrize(("w", "h"), SIZES)
def test_render_fits_and_shows_the_run(live, w, h):
    s = live[3][-1]
    text = _text(s, w, h)
    lines = text.rstrip("\n").split("\n")
    assert len(lines) <= h and max(len(x) for x in lines) <= w
    assert "paper-example-3" in lines[0] and "step" in text and "ETA" in text
    assert "broadcasts" in text and "% saved" in text and "Theorem 3" in text
    for i in (1, 2, 3, 4):
        assert any(x.split()[:1] == [str(i)] for x in lines), f"row of follower {i}"
    assert "q quit" in text


def _synthetic(N: int = 300) -> Snapshot:
    rows = []
    for i in range(1, N + 1):
        rows.append(FollowerRow(i, events=i % 17, rate=0.5, last_step=20, min_step=10,
                                bound=4.6, margin=15.0, violations=0, error=1e-3,
                                threshold=0.2, misses=0, lat_p50_us=80, lat_p99_us=150,
                                state="running", step=900, recent=(100, 400, 880)))
    rows[41] = dataclasses.replace(rows[41], violations=2, margin=-0.5)        # critical
    rows[99] = dataclasses.replace(rows[99], state="dead")                      # critical
    rows[7] = dataclasses.replace(rows[7], misses=5)                            # warning
    return Snapshot(scenario="random-300", run_id="r-1", source="live", phase="running",
                    step=900, steps=1000, h=0.01, time_scale=1.0, elapsed_s=9.0, eta_s=1.0,
                    agents=N + 1, ready=N + 1, alive=N, broadcasts=sum(r.events for r in rows),
                    periodic=N * 900, message_bytes=39, rows=tuple(rows), violations=2,
                    misses=5, dead=1, error_trend=(1.0, 0.1, 0.01), broadcast_trend=(1, 5, 9),
                    bound_note="Theorem 3: s*(h) = 4.6",
                    alerts=(Alert(0.0, "critical", "follower 42: violation"),), wall=3.0)


@pytest.mark.parametrize(("w", "h"), SIZES)
def test_large_swarm_shows_what_matters_first(w, h):
    text = _text(_synthetic(), w, h)
    lines = text.rstrip("\n").split("\n")
    assert len(lines) <= h and max(len(x) for x in lines) <= w
    ids = [int(x.split()[0]) for x in lines if x.split()[:1] and x.split()[0].isdigit()
           and len(x.split()) > 5]
    assert ids[:3] == [42, 100, 8]                      # violation, dead, misses, then busiest
    assert "more followers not shown" in text


def test_views_help_filter_ascii_pause():
    s = _synthetic(120)
    assert "pause / resume" in _text(s, 120, 40, ViewOptions(help=True))
    only = _text(s, 120, 40, ViewOptions(problems_only=True))
    rows = [x for x in only.split("\n") if x.split()[:1] and x.split()[0].isdigit()
            and len(x.split()) > 5]
    assert sorted(int(x.split()[0]) for x in rows) == [8, 42, 100]
    s_unknown = dataclasses.replace(s, rows=(dataclasses.replace(s.rows[0], margin=None),
                                             *s.rows[1:]))
    ascii_text = _text(s_unknown, 120, 40, ViewOptions(ascii=True))
    assert all(ord(ch) < 128 for ch in ascii_text), {ch for ch in ascii_text if ord(ch) > 127}
    assert "PAUSED" in _text(s, 120, 40, ViewOptions(paused=True))
    by_id = _text(s, 120, 40, ViewOptions(sort="id", reverse=True))
    first = next(x for x in by_id.split("\n") if x.split()[:1] and x.split()[0].isdigit()
                 and len(x.split()) > 5)
    assert first.split()[0] == "120"


def test_sparkline():
    assert sparkline([1.0, 2.0, 3.0], 10) == "▁▅█"
    assert sparkline([1e-6, 1e-3, 1.0], 10, log=True) == "▁▅█"
    assert sparkline([5.0, 5.0], 10, ascii=True) == "__"
    assert sparkline([], 10) == ""
