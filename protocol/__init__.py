"""etswarm.protocol — the pure, transport-free core.

The system spec, graph to H, discretisation, the per-agent observer and trigger state machine,
triggering functions, the theory (sampling feasibility, gains, inter-event bounds), the exact
reference simulator, and the wire messages and key expressions. No sockets, no processes, no
printing, no asyncio, no Zenoh (``tests/test_cli.py`` checks).
"""

from .bounds import (
    BoundCheck,
    InterEventBound,
    TransientConstant,
    check_inter_event_steps,
    transient_constant,
)
from .discretize import phi1, zoh
from .errors import AssumptionError, DimensionError, SpecError
from .gains import OptimalGain, optimal_gain, property1_bound, rho_at
from .graph import Topology, topology_from_edges, topology_from_H, unreachable_followers
from .observer import Broadcast, FollowerObserver, LeaderGenerator
from .reference import simulate_agents
from .sampling import (
    SamplingReport,
    Spectra,
    analyze_sampling,
    continuous_time_gain_limit,
    feasible_mask,
    gain_interval,
    pair_geometry,
    sinusoidal_feasible_periods,
)
from .scaling import ScalingResult, fisher_fuller_scaling
from .simulator import NonFiniteStateError, SimulationResult, simulate
from .spec import Scenario, load_scenario, parse_scenario
from .spectra import robust_eigenvalues
from .sweep import PeriodSweep, sweep_periods
from .triggers import ExponentialEnvelope, Trigger, exponential_envelope

__all__ = [
    "AssumptionError", "BoundCheck", "Broadcast", "DimensionError", "ExponentialEnvelope",
    "FollowerObserver", "InterEventBound", "LeaderGenerator", "OptimalGain", "PeriodSweep",
    "SamplingReport", "ScalingResult", "Scenario", "SpecError", "Spectra", "Topology",
    "TransientConstant", "Trigger", "analyze_sampling", "check_inter_event_steps",
    "continuous_time_gain_limit", "exponential_envelope", "feasible_mask",
    "fisher_fuller_scaling", "gain_interval", "load_scenario", "optimal_gain", "pair_geometry",
    "parse_scenario", "phi1", "property1_bound", "rho_at", "robust_eigenvalues",
    "sinusoidal_feasible_periods", "sweep_periods", "topology_from_H", "topology_from_edges",
    "transient_constant", "unreachable_followers", "zoh", "simulate", "simulate_agents",
    "SimulationResult", "NonFiniteStateError",
]
