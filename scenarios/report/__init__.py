"""etswarm.scenarios.report: the report of a swarm run — theory against what the processes measured.

* :mod:`.build` — the report, built once from the run's records;
* :mod:`.render` — the printed report; :mod:`.faults` — what faults and deaths did.
"""
