"""etswarm.agents.transport: what the runtime needs from the network, and its implementations.

* :mod:`.base` — the :class:`Transport` protocol (publish, subscribe, query, presence);
* :mod:`.zenoh_session` — over one Eclipse Zenoh session; :mod:`.zenoh_config` — the one
  function that builds every Zenoh configuration;
* :mod:`.memory` — an in-memory network on one event loop, for tests;
* :mod:`.credentials` — the certificates and passwords of a secured run.
"""
