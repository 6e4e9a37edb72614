"""The incident of a killed agent carries its exit status even when its liveliness DELETE
arrives first (issue 12: a SIGKILLed packed host was reported as "its liveliness vanished",
without "killed by SIGKILL", because Zenoh told the runner before the process was reaped).

The runner's clock and the launcher are fakes here, so each order of events is exact."""

from __future__ import annotations

from types import SimpleNamespace

from swarmkit import example3_problem

from etswarm.agents.runner.casualties import EXIT_STATUS_WAIT_NS, Casualties
from etswarm.agents.runtime.bridge import Presence


class _Launcher:
    def __init__(self) -> None:
        self.rc: dict[int, int] = {}

    def exited(self) -> dict[int, int]:
        return dict(self.rc)

    def last_log_line(self, agent_id: int) -> str:
        return ""


def _world(remote: tuple[int, ...] = ()):
    clock = [10**18]
    launcher = _Launcher()
    pres = Presence()
    for i in range(5):
        pres.members["alive"].add(i)
    watch = SimpleNamespace(presence=pres, telemetry={})
    cas = Casualties(example3_problem(100), list(range(5)), launcher=launcher, relaunch=None,
                     remote=remote, now_ns=lambda: clock[0])
    return clock, launcher, pres, watch, cas


def _vanish(pres: Presence, i: int) -> None:
    pres.members["alive"].discard(i)
    pres.left["alive"].add(i)


def test_the_exit_status_that_comes_after_the_liveliness_delete_is_in_the_incident():
    clock, launcher, pres, watch, cas = _world()
    _vanish(pres, 2)
    assert cas.poll(watch) == []                  # gone, no status yet: waited for
    noticed = clock[0]
    clock[0] += EXIT_STATUS_WAIT_NS // 4
    launcher.rc[2] = -9                           # reaped now
    (inc,) = cas.poll(watch)
    assert inc.agent == 2 and "killed by SIGKILL" in inc.cause, inc.cause
    assert inc.detected_unix_ns == noticed        # when the runner first noticed it
    assert cas.poll(watch) == []                  # recorded once


def test_a_vanished_agent_whose_process_lives_on_is_recorded_after_the_wait():
    clock, launcher, pres, watch, cas = _world()
    _vanish(pres, 3)
    assert cas.poll(watch) == []
    clock[0] += EXIT_STATUS_WAIT_NS
    (inc,) = cas.poll(watch)
    assert inc.cause == "its liveliness vanished"
    assert 3 in cas.dead


def test_a_remote_agent_has_no_exit_status_to_wait_for():
    clock, launcher, pres, watch, cas = _world(remote=(4,))
    _vanish(pres, 4)
    (inc,) = cas.poll(watch)
    assert inc.agent == 4 and inc.cause == "its liveliness vanished"


def test_an_agent_killed_alone_in_a_living_packed_host_is_recorded_at_once():
    clock, launcher, pres, watch, cas = _world()
    launcher.process_of = lambda i: (4242, (1, 2, 3, 4))
    _vanish(pres, 2)                              # its host lives on: no exit status comes
    (inc,) = cas.poll(watch)
    assert inc.agent == 2 and inc.pid == 4242 and inc.process_agents == [1, 2, 3, 4]


def test_a_whole_packed_host_that_vanishes_waits_for_its_exit_status():
    clock, launcher, pres, watch, cas = _world()
    launcher.process_of = lambda i: (4242, (1, 2, 3, 4))
    for i in (1, 2, 3, 4):
        _vanish(pres, i)
    assert cas.poll(watch) == []
    for i in (1, 2, 3, 4):
        launcher.rc[i] = -9
    incs = cas.poll(watch)
    assert sorted(x.agent for x in incs) == [1, 2, 3, 4]
    assert all("killed by SIGKILL" in x.cause for x in incs)


def test_a_planned_kill_in_a_packed_host_is_recorded_and_restarted_at_once():
    """The host runs on after one agent's injected kill: no exit status is coming, and waiting
    for one would delay the restart by a second (1000 steps of 1 ms: its neighbours may be
    gone by then)."""
    import dataclasses

    from etswarm.protocol.faults import AgentKill, FaultPlan

    clock = [10**18]
    launcher = _Launcher()
    launcher.process_of = lambda i: (1234, (0, 1, 2, 3, 4))   # type: ignore[attr-defined]
    pres = Presence()
    pres.members["alive"].update(range(5))
    watch = SimpleNamespace(presence=pres, telemetry={})
    relaunched: list[int] = []
    p = dataclasses.replace(example3_problem(100),
                            faults=FaultPlan(kills=(AgentKill(2, 40, 70),)))
    cas = Casualties(p, list(range(5)), launcher=launcher, relaunch=relaunched.append,
                     now_ns=lambda: clock[0])
    _vanish(pres, 2)
    (inc,) = cas.poll(watch)
    assert inc.agent == 2 and inc.planned and inc.restarted and relaunched == [2]
    assert inc.process_agents == [0, 1, 2, 3, 4]

