"""etswarm.agents — the runtime: agents over Eclipse Zenoh and the runner (imports protocol only).

``python -m etswarm.agents SCENARIO --id I`` (or ``etswarm agent``) runs one agent: the leader
(0) or a follower (1..N) wrapping :class:`etswarm.protocol.observer.FollowerObserver`.

* transport: :mod:`.transport` (the protocol), :mod:`.zenoh_transport` (a Zenoh session),
  :mod:`.memory` (an in-memory network), :mod:`.zenoh_config` (the one config builder),
  :mod:`.bridge` (callbacks to the loop, presence);
* one agent: :mod:`.clock` (timerfd and virtual clocks), :mod:`.agent` (the step loops),
  :mod:`.process` (its lifecycle over a transport), :mod:`.trace`, :mod:`.oshooks`,
  :mod:`.cli` (its arguments and process entry);
* a run: :mod:`.runner` (rendezvous, start, watch, collect), :mod:`.records` (the run
  directory), :mod:`.supervise` (children by PID), :mod:`.swarm` (a real run: Zenoh and
  processes), :mod:`.inprocess` (the same runtime in one process, in virtual time),
  :mod:`.lifecycle` (signals, "the first of").

See ``docs/swarm.md``.
"""
