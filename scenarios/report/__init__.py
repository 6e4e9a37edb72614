"""etswarm.scenarios.report: the report of a swarm run — theory against what the processes measured.

* :mod:`.model` — the report, one typed object (:class:`~.model.SwarmReport`), made of
  :mod:`.parts`; :mod:`.build` — built once from the run's records;
* :mod:`.verdict` — its verdict in one word and one sentence; :mod:`.render` — the printed
  report; :mod:`.faults` — what faults and deaths did.
"""
