"""etswarm.agents.runtime: one agent process, or several agents packed in one.

* :mod:`.agent` — the leader's and a follower's steps; :mod:`.clock` — timerfd and virtual
  clocks; :mod:`.steps` — one timer for every agent of a process;
* :mod:`.process` — one agent's lifecycle over an injected transport; :mod:`.host` and
  :mod:`.packed` — several agents in one process;
* :mod:`.bridge` — transport callbacks to the event loop; :mod:`.control` — the control
  channel; :mod:`.rejoin` — checkpoints and the rejoin of a restarted agent;
* :mod:`.lifecycle` — signals and "the first of"; :mod:`.oshooks` — OS hooks;
  :mod:`.options` — what one agent process is told.
"""
