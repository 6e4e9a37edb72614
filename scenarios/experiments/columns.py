"""The columns of an experiment's tables, each with its one-line definition.

``points.csv`` has one row per point x seed: ``point``, ``seed``, one column per ``--vary``
field (named by the field), then :data:`POINT_COLUMNS`; ``followers.csv`` one row per point x
seed x follower: ``point``, ``seed``, then :data:`FOLLOWER_COLUMNS`. ``docs/experiments.md``
prints these lists (a test keeps it true). Events are counted as ``etswarm simulate`` counts
them: the broadcasts after :math:`t_0` (every follower's 0-th event at step 0 is not counted).
"""

from __future__ import annotations

__all__ = ["POINT_COLUMNS", "FOLLOWER_COLUMNS", "SWARM_COLUMNS", "KEY_COLUMNS",
           "NONDETERMINISTIC", "STATUSES"]

#: what became of a point
STATUSES = {
    "ok": "simulated",
    "pathological": "not simulated: h is pathological (Theorem 1), see reason",
    "infeasible_mu": "not simulated: mu is outside the feasible interval (13), see reason",
    "invalid": "not simulated: the point's scenario is invalid, see reason",
    "diverged": "simulated (--force) until the state overflowed, see reason",
}

KEY_COLUMNS = ("point", "seed")

POINT_COLUMNS: dict[str, str] = {
    "status": "ok, pathological, infeasible_mu, invalid or diverged (see STATUSES)",
    "reason": "why a point was not simulated, or was forced: Theorem 1's failing condition, "
              "the invalid field; empty when ok",
    "forced": "1 when a refused point ran with --force",
    "h": "sampling period",
    "mu": "observer gain (mu* when observer.mu=optimal)",
    "mu_optimal": "the optimal gain mu* at this h (Property 2)",
    "followers": "N",
    "steps": "K, the horizon in steps",
    "run_seed": "run.seed of the point (seed added)",
    "graph_seed": "graph.seed of a generated graph (seed added), else empty",
    "rho": "rho(F(mu)) at this h and mu (Theorem 1: < 1 iff the error converges)",
    "gamma": "gamma = rho(F) of Theorem 3",
    "beta": "beta = sup_k ||F^k|| / gamma^k",
    "beta_certified": "1 when beta is the converged sup (not cut by the scan's cap)",
    "gamma_e_alpha_h": "gamma e^(alpha h): < 1 slow trigger (s* exists), >= 1 fast trigger "
                       "(s(k,h) -> 0; Remark after Corollary 4)",
    "s_star": "Theorem 3's s*(h), the limit of s(k,h) (empty when gamma e^(alpha h) >= 1)",
    "rate_bound": "1/s*(h): the largest broadcast rate per follower and step the asymptotic "
                  "bound allows (empty without s*)",
    "total_events": "broadcasts of all followers after t0 (as etswarm simulate's total_events)",
    "events_mean": "total_events / N",
    "events_min": "fewest events of one follower",
    "events_max": "most events of one follower",
    "rate": "total_events / (N K): broadcasts per follower and step",
    "broadcast_saving": "1 - total_events / (N K), against broadcasting at every step",
    "min_step": "smallest inter-event step s^i_l over all followers",
    "mean_step": "mean inter-event step (intervals from t0 included)",
    "max_step": "largest inter-event step",
    "bound_checked": "intervals checked against s(k,h)",
    "bound_violations": "intervals with NOT s^i_l > s(k,h) (Theorem 3 says 0: a violation is a "
                        "finding)",
    "bound_min_margin": "min over intervals of s^i_l - s(k_{l+1},h)",
    "tightness": "min over intervals of s^i_l / s(k_{l+1},h) (> 1 by Theorem 3; near 1: tight)",
    "s_events_max": "largest s(k,h) at an event (k the step of the event)",
    "s_events_min": "smallest s(k,h) at an event",
    "final_error": "max_i ||eta_i(t_K) - v(t_K)||",
    "error_integral": "trapezoid integral over [0, K h] of e(t) = max_i ||eta_i - v||",
    "settle_time": "first t_k from which e <= tolerance up to the horizon (empty: not reached)",
    "tolerance": "the tolerance of settle_time (--tolerance)",
    "baseline_period": "M = max(1, round(N K / total_events)): the periodic baseline has "
                       "every follower broadcast every M steps",
    "baseline_broadcasts": "broadcasts of the periodic baseline after t0 (N floor(K / M))",
    "baseline_final_error": "final_error of the periodic baseline (empty: it overflowed)",
    "baseline_error_integral": "error_integral of the periodic baseline (inf: it overflowed)",
    "baseline_settle_time": "settle_time of the periodic baseline",
    "baseline_diverged_step": "the step at which the periodic baseline overflowed, else empty",
    "wall_time_s": "seconds to simulate and check this point (not the baseline; machine "
                   "dependent)",
}

#: filled for the points run as real swarms (--swarm), empty elsewhere
SWARM_COLUMNS: dict[str, str] = {
    "swarm_total_events": "total_events of the real swarm (etswarm run)",
    "swarm_events_equal": "1 when the swarm's event steps equal the simulator's, follower by "
                          "follower",
    "swarm_matches_reference": "the run report's matches_reference",
    "swarm_deadline_misses": "broadcasts and samples applied after their step",
    "swarm_matches_replay": "the report's matches_replay (when messages came late): the swarm "
                            "against the reference fed the observed deliveries",
    "swarm_bound_violations": "bound_violations of the swarm's own inter-event steps",
    "swarm_run_dir": "the run directory",
    "swarm_error": "why the swarm could not be run to the end (empty: it was)",
}

FOLLOWER_COLUMNS: dict[str, str] = {
    "follower": "follower id i (1..N)",
    "events": "its broadcasts after t0",
    "min_step": "its smallest inter-event step",
    "mean_step": "its mean inter-event step",
    "max_step": "its largest inter-event step",
    "bound_violations": "its intervals with NOT s^i_l > s(k,h)",
    "bound_min_margin": "its min s^i_l - s(k,h)",
    "tightness": "its min s^i_l / s(k,h)",
    "s_first_event": "s(k,h) at its first event after t0",
    "s_last_event": "s(k,h) at its last event",
    "late_min_step": "its smallest step over intervals ending in the last 10% of the horizon",
    "final_error": "||eta_i(t_K) - v(t_K)||",
    "error_integral": "trapezoid integral of ||eta_i - v|| over [0, K h]",
}

#: columns that differ between two runs of the same grid (everything else is equal, row for row)
NONDETERMINISTIC = ("wall_time_s", "swarm_run_dir")
