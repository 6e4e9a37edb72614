"""etswarm.agents.records: what a run leaves on disk.

* :mod:`.rundir` — the run directory, every file written atomically;
* :mod:`.trace` — one agent's trace (``agent-<id>.npz``);
* :mod:`.journal` — a trace appended as it grows, for checkpoints and rejoins.
"""
