"""Faults injected into the real runtime (in process, virtual time): lost and delayed messages,
a follower killed and restarted, one killed for good, a keepalive — checked event for event
against the per-agent reference with the same faults; an interrupted runner's partial record;
run directories that are never overwritten by accident."""

from __future__ import annotations

import asyncio
import dataclasses
import json

import numpy as np
import pytest
from swarmkit import example3_problem

from etswarm.agents.records.rundir import RunDirectory, RunDirectoryError
from etswarm.agents.runner.inprocess import run_in_process, run_in_process_async
from etswarm.agents.runner.runner import RunConfig
from etswarm.agents.runtime.agent import RX_DROPPED
from etswarm.agents.runtime.clock import VirtualTimeLoop
from etswarm.protocol.faults import AgentKill, FaultPlan, LinkFault
from etswarm.protocol.wire.status import StatusRecord
from etswarm.scenarios.report.build import build_report, write_run_files

FAULTS = FaultPlan(links=(LinkFault(drop=0.2, delay=(0, 2)), LinkFault(src=0, dst=2, drop=0.5)),
                   kills=(AgentKill(2, 1000, 1800), AgentKill(3, 2000)), seed=2)


@pytest.fixture(scope="module")
def faulty_run(tmp_path_factory):
    p = dataclasses.replace(example3_problem(3000), faults=FAULTS, keepalive=150)
    out = tmp_path_factory.mktemp("faulty") / "run"
    run = run_in_process(p, RunConfig(ready_timeout=5.0), out=out)
    rep, bound = build_report(run)
    write_run_files(run, rep, bound)
    report = rep.to_json()
    return run, report


def test_a_faulty_run_matches_the_reference_with_the_same_faults(faulty_run):
    run, report = faulty_run
    assert report["matches_reference"] is True, report["first_difference"]
    assert report["reference"]["simulator"] == "per-agent"
    assert report["bound_violations"] == 0
    assert report["forced_broadcasts"] > 0 and report["bound_skipped_forced"] > 0


def test_the_killed_followers_are_recorded_and_nothing_is_lost(faulty_run):
    run, report = faulty_run
    assert sorted((x["agent"], x["planned"], x["restarted"]) for x in run.incidents) == \
        [(2, True, True), (3, True, False)]
    assert report["dead_agents"] == [3]
    t2, t3 = run.traces[2], run.traces[3]
    assert t2["meta"]["incarnations"] == [{"from": 0, "to": 1000}, {"from": 1800, "to": None}]
    assert t2["meta"]["rejoined_at_step"] == 1800 and t2["meta"]["completed"]
    assert np.all(np.isnan(t2["eta"][1001:1800])) and np.all(np.isfinite(t2["eta"][1800:]))
    assert 1800 in t2["tx_step"] and t2["tx_forced"][list(t2["tx_step"]).index(1800)]
    assert not np.any((t2["tx_step"] > 1000) & (t2["tx_step"] < 1800))
    # follower 3 died for good: its trace, written as it died, holds all it did, and its state
    assert t3["meta"]["killed_at_step"] == 2000 and t3["meta"]["steps_done"] == 2000
    assert np.all(np.isfinite(t3["eta"][:2001])) and "ckpt_eta" in t3
    assert int(t3["tx_step"].max()) < 2000
    assert set(run.traces) == set(range(5)) and set(run.trace_sources.values()) <= {"reply",
                                                                                     "file"}


def test_each_fault_is_listed_next_to_its_effect(faulty_run):
    run, report = faulty_run
    kinds = [f["kind"] for f in report["faults"]]
    assert kinds == ["link", "link", "kill", "kill", "total"]
    dropped = sum(int(np.sum(run.traces[i]["rx_applied_step"] == RX_DROPPED))
                  for i in range(1, 5))
    links = [f["effect"] for f in report["faults"] if f["kind"] == "link"]
    assert 0 < links[1]["dropped"] <= links[1]["messages"]
    assert links[0]["dropped"] + links[1]["dropped"] >= dropped * 0.99   # each drop is a rule's
    assert 0.15 < links[0]["dropped"] / links[0]["messages"] < 0.25
    assert 1.0 <= links[0]["mean_delay_steps"] <= 2.0
    kill2 = report["faults"][2]["effect"]
    assert (kill2["died_at_step"], kill2["rejoined_at_step"]) == (1000, 1800)
    saved = json.loads((run.run_dir / "report.json").read_text())
    assert saved["faults"] == report["faults"] and saved["incidents"] == report["incidents"]


def test_an_interrupted_runner_leaves_a_partial_record(tmp_path):
    async def main():
        task = asyncio.ensure_future(run_in_process_async(
            example3_problem(20000), RunConfig(ready_timeout=5.0), out=tmp_path / "run"))
        asyncio.get_running_loop().call_later(3.0, task.cancel)     # ~2.5 s into the run
        return await task

    with asyncio.Runner(loop_factory=VirtualTimeLoop) as r:
        run = r.run(main())
    assert run.partial == "interrupted"
    done = {i: t["meta"]["steps_done"] for i, t in run.traces.items()}
    assert all(1000 < d < 20000 for d in done.values()), done
    for i in range(1, 5):                           # steps_done says where the estimates stop
        eta = run.traces[i]["eta"]
        assert np.all(np.isfinite(eta[:done[i] + 1])) and np.all(np.isnan(eta[done[i] + 1:]))
    report = build_report(run)[0].to_json()
    assert report["partial"] == "interrupted"
    assert report["compared_steps"] == min(done.values())
    assert report["matches_reference"] is True, report["first_difference"]


def test_a_run_never_writes_into_an_existing_run(tmp_path):
    out = tmp_path / "run"
    p = example3_problem(200)
    first = run_in_process(p, RunConfig(ready_timeout=5.0), out=out)
    report, bound = build_report(first)
    write_run_files(first, report, bound)
    with pytest.raises(RunDirectoryError, match="already holds a run.*--overwrite"):
        run_in_process(p, RunConfig(ready_timeout=5.0), out=out)
    assert (out / "report.json").is_file()                       # untouched
    run_in_process(p, RunConfig(ready_timeout=5.0, overwrite=True), out=out)
    assert not (out / "report.json").exists()                    # the old run's report went
    (out / "notes.txt").write_text("mine")
    with pytest.raises(RunDirectoryError, match=r"not a run's \(notes\.txt\)"):
        RunDirectory(out).check_free(overwrite=True)


def test_status_records_carry_the_predictor_a_restarted_neighbour_needs():
    rec = StatusRecord(2, "follower", 10, "h", "r", 0xAB, "running", 42,
                       (42, 40, (0.1, -2.5e-300)))
    back = StatusRecord.decode(rec.encode())
    assert back == rec
    assert StatusRecord.decode(StatusRecord(2, "follower", 10, "h", "r", 1, "done", 3).encode()
                               ).prediction is None


def test_a_signal_while_collecting_leaves_a_whole_record(tmp_path, monkeypatch):
    """Interrupted after the last step, while the traces are asked for: the agents are stopped,
    each writes its trace as it ends, and the run is whole (``partial`` None), not labelled
    partial because of when the signal came."""
    from etswarm.agents.runner.runner import Runner

    asked = []
    original = Runner._query

    async def query(self, kind, *args, **kwargs):
        if kind == "trace" and not asked:       # the collection: a signal right now
            asked.append(self.phase)
            asyncio.current_task().cancel()
        return await original(self, kind, *args, **kwargs)

    monkeypatch.setattr(Runner, "_query", query)
    with asyncio.Runner(loop_factory=VirtualTimeLoop) as r:
        run = r.run(run_in_process_async(example3_problem(300), RunConfig(ready_timeout=5.0),
                                         out=tmp_path / "run"))
    assert asked == ["collecting"]
    assert run.partial is None
    assert all(t["meta"]["completed"] and t["meta"]["steps_done"] == 300
               for t in run.traces.values())
    assert set(run.trace_sources.values()) == {"file"}      # what the agents wrote on exit
    report, _ = build_report(run)
    assert report["partial"] is None and report["compared_steps"] == 300
    assert report["matches_reference"] is True, report["first_difference"]
