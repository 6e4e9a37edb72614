"""etswarm: distributed mixed time- and event-triggered observers of linear systems.

The toolkit and runtime after Wang, Shu & Chen, *Distributed Time- and Event-Triggered
Observers for Linear Systems: Non-Pathological Sampling and Inter-Event Dynamics*. One
installed name, three layers:

* :mod:`etswarm.protocol` — pure: the scenario model, the :class:`Problem` of a run, the
  theory (Theorems 1-4, Corollaries 1-4, Properties 1-2), the exact simulators, the wire;
* :mod:`etswarm.agents` — the runtime: agent processes over Eclipse Zenoh, the runner;
* :mod:`etswarm.scenarios` — the face: the scenario library, the ``etswarm`` command,
  reports, plots.

For scripts and notebooks::

    import etswarm
    p = etswarm.load("paper-example-3")         # a scenario file or a library name
    a = etswarm.analyze(p)                      # is h pathological, and why; mu*; Theorem 3
    r = etswarm.simulate(p)                     # exact simulation: r.event_steps, r.error ...
    s = etswarm.run(p, out="runs/ex3", in_process=True)   # the swarm runtime, in process:
    s.verdict, s.report                         # ... its report.json, as etswarm run writes it
    rec = etswarm.open_run("runs/ex3")          # a finished run directory
    t = etswarm.experiment("paper-example-3", {"trigger.alpha": "0.05:2:40"})  # a grid

Names are imported on first use, so ``import etswarm.agents`` (an agent process) stays light.
"""

from __future__ import annotations

from etswarm.protocol.lazy import lazy_exports

#: public name -> module that defines it (``__version__``: pyproject.toml's, from the metadata)
_EXPORTS = {
    "__version__": "etswarm.scenarios.version",
    "load": "etswarm.scenarios.api",
    "analyze": "etswarm.scenarios.api",
    "sweep": "etswarm.scenarios.api",
    "simulate": "etswarm.scenarios.api",
    "check_bound": "etswarm.scenarios.api",
    "run": "etswarm.scenarios.api",
    "open_run": "etswarm.scenarios.api",
    "experiment": "etswarm.scenarios.api",
    "open_experiment": "etswarm.scenarios.api",
    "ExperimentTable": "etswarm.scenarios.experiments.table",
    "Analysis": "etswarm.scenarios.api",
    "Sweep": "etswarm.scenarios.api",
    "Table": "etswarm.protocol.sim.tables",
    "RunRecord": "etswarm.scenarios.api",
    "Problem": "etswarm.protocol.problem",
    "Scenario": "etswarm.protocol.spec.scenario",
    "SimulationResult": "etswarm.protocol.sim.result",
    "SpecError": "etswarm.protocol.errors",
    "RefusalError": "etswarm.scenarios.results.verdict",
    "SwarmReport": "etswarm.scenarios.report.model",
    "SwarmRun": "etswarm.agents.runner.runner",
}

__all__ = sorted(n for n in _EXPORTS if not n.startswith("__"))


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
