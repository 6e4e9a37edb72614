"""etswarm.agents.runner: one run of a swarm, from rendezvous to the collected record.

* :mod:`.runner` — rendezvous, start at a common epoch, watch, collect (over any transport);
* :mod:`.swarm` — a real run: one Zenoh session and one OS process per agent (or per host);
* :mod:`.inprocess` — the same runtime in one process over the in-memory network;
* :mod:`.supervise` — the runner's child processes, by PID; :mod:`.casualties` — agents that
  die during a run; :mod:`.collect` — every agent's trace at the end;
* :mod:`.monitor` — a passive view of a run, fed by transport sinks.
"""
