"""etswarm.protocol — pure, transport-free core: spec, graph, discretisation, observer state
machine, triggers, theory (sampling feasibility, gains, inter-event bounds) and the exact
reference simulator. No sockets, no processes, no printing, no asyncio, no Zenoh."""
