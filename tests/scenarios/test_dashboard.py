"""The dashboard: the model's numbers against the run's own records, and rendering as a pure
function of a snapshot, into a recording console at 80x24, 120x40 and 200x60."""

from __future__ import annotations

import asyncio
import dataclasses
import io
import re

import numpy as np
import pytest
from dashkit import fed_model, library_problem, synthetic_snapshot, with_deviations
from rich.console import Console
from swarmkit import example3_problem, reference

from etswarm.agents.runner.inprocess import run_in_process_async
from etswarm.agents.runner.runner import RunConfig
from etswarm.agents.runtime.clock import VirtualTimeLoop
from etswarm.protocol.theory.bounds import theorem3_bound
from etswarm.scenarios.dashboard.live import LiveDashboard, bound_note
from etswarm.scenarios.dashboard.outliers import UNUSUAL, robust_z
from etswarm.scenarios.dashboard.render import COLUMNS, ViewOptions, render, sparkline
from etswarm.scenarios.dashboard.replay import load_replay
from etswarm.scenarios.dashboard.state import DashboardModel, Snapshot, report_verdict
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


@pytest.mark.parametrize(("w", "h"), SIZES)
def test_large_swarm_shows_what_matters_first(w, h):
    text = _text(synthetic_snapshot(), w, h)
    lines = text.rstrip("\n").split("\n")
    assert len(lines) <= h and max(len(x) for x in lines) <= w
    ids = [int(x.split()[0]) for x in lines if x.split()[:1] and x.split()[0].isdigit()
           and len(x.split()) > 5]
    assert ids[:3] == [42, 100, 8]                      # violation, dead, misses, then busiest
    assert "more followers not shown" in text


def test_views_help_filter_ascii_pause():
    s = synthetic_snapshot(120)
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


# -- issue 14: nothing cut at any size, attention that singles out, the end of a run ---------

SWARMS = [4, 20, 200, 1000]


@pytest.fixture(scope="module")
def swarm_frames():
    """One frame of a running swarm of each size (telemetry and broadcasts of every follower,
    deadline misses at every third)."""
    frames = {}
    for N in SWARMS:
        problem = library_problem(N)
        step = min(900, problem.steps)
        model = fed_model(problem, step=step, misses={i: 3 * (i % 3 == 0) for i in range(N + 1)})
        frames[N] = model.snapshot(10**18 + step * round(problem.h * 1e9) + 5 * 10**8)
    return frames


@pytest.mark.parametrize("N", SWARMS)
@pytest.mark.parametrize(("w", "h"), SIZES)
def test_nothing_is_cut_at_any_size(swarm_frames, N, w, h):
    """At 80x24 headers and values were cut ("marg…", "miss…", "p99 …", "ETA 0:21…"): now
    whole columns are left out, least important first, with a note, and header lines wrap."""
    text = _text(swarm_frames[N], w, h)
    lines = text.rstrip("\n").split("\n")
    assert len(lines) <= h and max(len(x) for x in lines) <= w
    cut = [x for x in lines if "…" in x and not x.startswith("… and ")]
    assert not cut, cut
    head = next(x for x in lines if x.split()[:2] == ["id", "state"])
    names = [c.name for c in COLUMNS]
    shown = [c for c in names if c in head]
    assert head.split() == " ".join(shown).split()            # whole names, in order
    if len(shown) < len(names):
        assert f"({len(names) - len(shown)} columns left out: " in text
    else:
        assert "left out" not in text
    assert re.search(r"ETA \d+:\d\d\.\d", text) and re.search(r"elapsed \d+:\d\d\.\d", text)
    assert "max |eta - v| " in text and "h help" in lines[-1]
    rows = [x for x in lines if x.split()[:1] and x.split()[0].isdigit()
            and x.split()[1:2] == ["run"]]
    assert 0 < len(rows) <= N
    if len(rows) < N:
        assert f"… and {N - len(rows)} more followers not shown" in text
    else:
        assert "more followers not shown" not in text


def _everyone_misses(N: int = 200, outlier: int = 77) -> Snapshot:
    s = synthetic_snapshot(N)
    rows = [dataclasses.replace(r, misses=20 + r.id % 5, violations=0, state="running",
                                margin=15.0) for r in s.rows]
    rows[outlier - 1] = dataclasses.replace(rows[outlier - 1], misses=400)
    return dataclasses.replace(s, rows=tuple(with_deviations(rows)), violations=0, dead=0)


def test_attention_singles_out_the_follower_unlike_the_rest():
    """Every follower with misses 'needed attention' (190 of 200): the order and the count now
    follow how far each is from the swarm's median (a robust z-score, .outliers)."""
    s = _everyone_misses()
    text = _text(s, 120, 40)
    ids = [int(x.split()[0]) for x in text.split("\n") if x.split()[:1]
           and x.split()[0].isdigit() and len(x.split()) > 5]
    assert ids[0] == 77
    assert "(no problem among them)" in text                  # not "199 need attention"
    only = _text(s, 120, 40, ViewOptions(problems_only=True))
    assert [int(x.split()[0]) for x in only.split("\n") if x.split()[:1]
            and x.split()[0].isdigit() and len(x.split()) > 5] == [77]
    z = robust_z(np.array([20.0, 21, 22, 23, 24, 400]))
    assert z[-1] > UNUSUAL > max(abs(z[:-1]))
    assert not robust_z(np.full(5, 3.0)).any()                # all alike: nobody stands out
    few = robust_z(np.array([0.0] * 9 + [2.0]))               # MAD 0: the mean deviation
    assert few[-1] == pytest.approx(2.0 / (1.2533 * 0.2)) and not few[:-1].any()


def test_after_f_the_caption_no_longer_says_press_f():
    s = synthetic_snapshot(300)
    rows = [dataclasses.replace(r, violations=1) for r in s.rows]   # all 300 critical
    s = dataclasses.replace(s, rows=tuple(rows))
    before = _text(s, 120, 24)
    assert "need attention: press f" in before
    after = _text(s, 120, 24, ViewOptions(problems_only=True))
    assert "press f" not in after and "more needing attention not shown" in after
    assert "f all" in after


def test_footer_says_resume_while_paused():
    s = synthetic_snapshot(10)
    assert "p pause" in _text(s, 80, 24) and "p resume" not in _text(s, 80, 24)
    paused = _text(s, 80, 24, ViewOptions(paused=True))
    assert "p resume" in paused and "p pause" not in paused and "PAUSED" in paused
    replay = _text(s, 120, 40, ViewOptions(replay=True))
    assert "+ - speed" in replay and "seek" in replay


def test_the_clock_stops_when_the_run_is_done():
    problem = library_problem(4)
    model = fed_model(problem, step=problem.steps)
    mon = model.monitor
    t0 = 10**18 + problem.steps * 10**6
    running = model.snapshot(t0)
    assert running.phase == "running"
    for i, t in list(mon.telemetry.items()):
        mon.telemetry[i] = dataclasses.replace(t, done=True)
    model.set_verdict("exact given its late deliveries", "3 broadcasts came late")
    done = model.snapshot(t0 + 10**9)
    later = model.snapshot(t0 + 60 * 10**9)
    assert done.phase == later.phase == "done"
    assert later.elapsed_s == done.elapsed_s and later.eta_s == 0.0
    assert later.verdict == "exact given its late deliveries"
    text = _text(later, 80, 24)
    assert "verdict: exact given its late deliveries — 3 broadcasts came late" in text
    assert running.verdict is None


def test_report_verdict_reads_the_keys_or_says_what_the_matches_say():
    assert report_verdict({"verdict": "differs", "verdict_reason": "r"}) == ("differs", "r")
    assert report_verdict({"matches_reference": True})[0] == "exact"
    assert report_verdict({"matches_reference": False, "matches_replay": True})[0] == \
        "exact given its late deliveries"
    assert report_verdict({"matches_reference": False, "matches_replay": False})[0] == "differs"
    assert report_verdict({}) == (None, None)


def test_a_saved_frame_goes_to_the_run_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    run_dir = tmp_path / "runs" / "r1"
    dash = LiveDashboard(library_problem(4), save_dir=run_dir,
                         console=Console(width=100, height=30, file=io.StringIO()))
    dash.frame = synthetic_snapshot(4)
    dash.on_key("s")
    txt = sorted(run_dir.glob("dashboard-*.txt"))
    assert txt and txt[0].with_suffix(".svg").is_file()
    assert not list(tmp_path.glob("dashboard-*"))
    assert dash.view.message == f"saved {txt[0].with_suffix('')}.txt and .svg"
    assert txt[0].is_absolute()
