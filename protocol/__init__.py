"""etswarm.protocol — the pure, transport-free core.

The system spec, graph to H, discretisation, the per-agent observer and trigger state machine,
triggering functions, the theory (sampling feasibility, gains, inter-event bounds), the exact
reference simulator, and the wire messages and key expressions. No sockets, no processes, no
printing, no asyncio, no Zenoh (``tests/scenarios/test_cli.py`` checks).

Names are imported lazily (PEP 562): an agent process that needs only
``etswarm.protocol.observer`` and ``etswarm.protocol.wire.messages`` does not pay for scipy and
pydantic.
"""

from __future__ import annotations

from etswarm.protocol.lazy import lazy_exports

#: public name -> submodule that defines it
_EXPORTS: dict[str, str] = {
    "AssumptionError": "errors",
    "BoundCheck": "theory.bound_check",
    "Broadcast": "observer",
    "DimensionError": "errors",
    "ExponentialEnvelope": "triggers",
    "FollowerObserver": "observer",
    "InterEventBound": "theory.bounds",
    "LeaderGenerator": "observer",
    "NonFiniteStateError": "sim.result",
    "OptimalGain": "theory.gains",
    "Problem": "problem",
    "PeriodSweep": "theory.sweep",
    "SamplingReport": "theory.sampling",
    "ScalingResult": "theory.scaling",
    "Scenario": "spec.scenario",
    "SimulationResult": "sim.result",
    "SpecError": "errors",
    "Spectra": "spectra",
    "Topology": "graph",
    "TransientConstant": "theory.transient",
    "Trigger": "triggers",
    "analyze_sampling": "theory.sampling",
    "check_inter_event_steps": "theory.bound_check",
    "continuous_time_gain_limit": "theory.sampling",
    "exponential_envelope": "triggers",
    "feasible_mask": "theory.sampling",
    "fisher_fuller_scaling": "theory.scaling",
    "gain_interval": "theory.sampling",
    "load_scenario": "spec.scenario",
    "optimal_gain": "theory.gains",
    "pair_geometry": "theory.sampling",
    "parse_scenario": "spec.scenario",
    "phi1": "discretize",
    "property1_bound": "theory.gains",
    "rho_at": "theory.gains",
    "robust_eigenvalues": "spectra",
    "simulate": "sim.simulator",
    "simulate_agents": "sim.reference",
    "sinusoidal_feasible_periods": "theory.sampling",
    "sweep_periods": "theory.sweep",
    "theorem3_bound": "theory.bounds",
    "beta_certified": "theory.bounds",
    "topology_from_H": "graph",
    "topology_from_edges": "graph",
    "transient_constant": "theory.transient",
    "unreachable_followers": "graph",
    "zoh": "discretize",
}

__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = lazy_exports(__name__, {k: f".{v}" for k, v in _EXPORTS.items()},
                                   globals())
