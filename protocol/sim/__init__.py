"""etswarm.protocol.sim: the exact simulators of the observer network.

* :mod:`.simulator` — the vectorised whole-network simulator (``simulate``);
* :mod:`.reference` — the same network as N per-agent state machines in a Python loop
  (``simulate_agents``): slow and obviously faithful; the simulator is checked against it.
"""
