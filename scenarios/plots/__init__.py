"""etswarm.scenarios.plots: the figures of ``etswarm plot`` and of the commands' ``--plot``.

* :mod:`.theory` — the (h, mu) map, rho(F(mu)); :mod:`.sim` — estimation errors, inter-event
  steps; :mod:`.swarm` — broadcasts, latency of a run; :mod:`.summary` — the figures of
  ``analyze --plot``, ``simulate --plot`` and ``report.png``; :mod:`.style` — the shared style.
"""
