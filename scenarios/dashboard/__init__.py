"""etswarm.scenarios.dashboard: the live terminal dashboard of a run, and the replay of a finished
one.

* :mod:`.state` — what it shows, as data (a :class:`Snapshot`); :mod:`.render` — its look, a
  pure function of a snapshot; :mod:`.live` — the terminal loop, keys, pause, saved frames;
* :mod:`.replay` — a finished run played back through the same view.
"""
