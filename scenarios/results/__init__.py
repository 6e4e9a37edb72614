"""etswarm.scenarios.results: what ``analyze`` and ``simulate`` compute, ready for JSON and print.

* :mod:`.analysis` — Theorem 1 and the gains of a problem; :mod:`.simulation` — an exact
  simulation checked against Theorem 3; :mod:`.verdict` — Theorem 1's verdict on a run's
  ``(h, mu)`` and the refusal of ``simulate`` and ``run``; :mod:`.costs` — what a command will
  cost; :mod:`.jsonout` — JSON-ready values.
"""
